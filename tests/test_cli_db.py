"""`vrfighter db build|info|report` through the real command line."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from vrfighter.motion.strikes import KINDS

# the real entry point, with `db` registered if runtime/cli.py does not list it (yet)
ENTRY = ("import sys\nfrom vrfighter.runtime import cli, cmd_db\n"
         "if cmd_db not in cli.COMMANDS:\n    cli.COMMANDS = tuple(cli.COMMANDS) + (cmd_db,)\n"
         "sys.exit(cli.main(sys.argv[1:]))\n")
INFO_KEYS = {"clips", "mirrored_clips", "actors", "kinds", "poses", "clusters", "build_seconds"}


def vrfighter(*args, check=True, env=None):
    """Run the command line in a child process; returns the CompletedProcess."""
    proc = subprocess.run([sys.executable, "-c", ENTRY, *map(str, args)], capture_output=True, text=True,
                          timeout=600, env={**os.environ, **(env or {})})
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\nstdout:{proc.stdout}\nstderr:{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def full(mocap_dir, tmp_path_factory):
    """The database of all the real takes, built once through `db build`."""
    cache = tmp_path_factory.mktemp("clidb") / "db.npz"
    proc = vrfighter("--data", mocap_dir, "db", "build", "--out", cache, "--rebuild", "--json")
    return cache, json.loads(proc.stdout)


@pytest.fixture
def small(mocap_dir, tmp_path):
    """Two HDM05 kicks and their ASF in a writable data directory."""
    root = tmp_path / "data"
    (root / "hdm05").mkdir(parents=True)
    for name in ("HDM_bd.asf", "HDM_bd_kickLFront1Reps_001_120.amc", "HDM_bd_kickLFront1Reps_002_120.amc"):
        shutil.copyfile(mocap_dir / "hdm05/asf_amc" / name, root / "hdm05" / name)
    return root


def test_build_summary(full):
    cache, out = full
    assert cache.is_file() and out["cache"] == str(cache) and out["status"] == "built"
    assert out["clips"] >= 90 and out["skeletons"] >= 9 and out["rebuilt_takes"] == out["takes"] == 45
    assert all(out["kinds"][k] > 0 for k in KINDS)
    assert out["build_seconds"] < 60 and out["skipped"] == []


def test_info_json_has_exactly_the_issue_fields(full, mocap_dir):
    cache, built = full
    info = json.loads(vrfighter("--data", mocap_dir, "db", "info", "--db", cache, "--json").stdout)
    assert set(info) == INFO_KEYS
    assert set(info["kinds"]) == set(KINDS) and sum(info["kinds"].values()) == info["clips"]
    assert {k: info[k] for k in INFO_KEYS} == {k: built[k] for k in INFO_KEYS}
    names = {a["name"] for a in info["actors"]}
    assert {"cmu:13", "cmu:135", "hdm05:HDM_bk", "assimp:Boxing_Toes", "bandai:dataset-1"} <= names
    assert all(set(a) == {"name", "height_m", "clips", "mirrored_clips"} and 1.4 < a["height_m"] < 1.95 for a in info["actors"])
    assert info["poses"] > info["clusters"] > 0


def test_info_text_and_an_up_to_date_build(full, mocap_dir):
    cache, _ = full
    text = vrfighter("db", "info", "--data", mocap_dir, "--db", cache).stdout
    assert "(loaded)" in text and "hdm05:HDM_mm" in text and "clusters:" in text and "left_kick" in text
    again = vrfighter("db", "build", "--data", mocap_dir, "--out", cache, "--no-progress").stdout
    assert "up to date" in again


def test_report_writes_the_pictures(full, mocap_dir, tmp_path):
    pytest.importorskip("matplotlib")
    cache, out = full
    proc = vrfighter("--data", mocap_dir, "db", "report", "--db", cache, "--out", tmp_path / "report")
    files = [line for line in proc.stdout.splitlines() if line.endswith(".png")]
    trajectories = [f for f in files if "trajectories_" in f]
    sheets = [f for f in files if "hit_poses_" in f]
    assert len(trajectories) == len(out["actors"]) and len(sheets) >= 2
    for f in files:
        data = open(f, "rb").read()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_default_cache_is_in_the_user_cache(small, tmp_path):
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    proc = vrfighter("--data", small, "db", "build", env=env)  # progress bar on stderr
    assert "db" in proc.stderr
    caches = list((tmp_path / "xdg" / "vrfighter" / "db").glob("*.npz"))
    assert len(caches) == 1 and caches[0].name.startswith("data-")
    info = json.loads(vrfighter("--data", small, "db", "info", "--json", env=env).stdout)
    # two left kicks, and their mirrors: two right kicks (issue 20)
    assert info["clips"] == 4 and info["kinds"]["left_kick"] == 2 and info["kinds"]["right_kick"] == 2
    assert info["mirrored_clips"] == 2
    assert info["actors"] == [{"name": "hdm05:HDM_bd", "height_m": info["actors"][0]["height_m"], "clips": 4,
                               "mirrored_clips": 2}]


def test_a_truncated_cache_is_rebuilt_with_a_warning(small, tmp_path):
    cache = tmp_path / "db.npz"
    first = json.loads(vrfighter("--data", small, "db", "build", "--out", cache, "--json").stdout)
    cache.write_bytes(cache.read_bytes()[:5000])
    proc = vrfighter("--data", small, "db", "info", "--db", cache, "--json")
    assert "warning" in proc.stderr and "rebuilding" in proc.stderr and "Traceback" not in proc.stderr
    info = json.loads(proc.stdout)
    assert info["clips"] == first["clips"] and info["poses"] == first["poses"]


def test_a_bad_sidecar_exits_2_naming_the_file_and_field(small, tmp_path):
    sidecar = small / "hdm05" / "HDM_bd_kickLFront1Reps_001_120.amc.strikes.toml"
    sidecar.write_text('format = 1\n[[strike]]\nkind = "left_kick"\nhit_time = 0.6\nstart = "soon"\n')
    proc = vrfighter("--data", small, "db", "build", "--out", tmp_path / "db.npz", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "HDM_bd_kickLFront1Reps_001_120.amc.strikes.toml" in proc.stderr and "strike[0].start" in proc.stderr


def test_an_annotation_directory_from_the_command_line(small, tmp_path):
    notes = tmp_path / "notes" / "hdm05"
    notes.mkdir(parents=True)
    (notes / "HDM_bd_kickLFront1Reps_002_120.amc.strikes.toml").write_text(
        'format = 1\nmode = "replace"\n[[strike]]\nkind = "right_punch"\nhit_time = 0.9\n')
    out = json.loads(vrfighter("--data", small, "db", "build", "--out", tmp_path / "db.npz", "--json",
                               "--annotations", tmp_path / "notes").stdout)
    # and their mirrors (issue 20): a left punch and a right kick
    assert out["kinds"] == {"left_punch": 1, "right_punch": 1, "left_kick": 1, "right_kick": 1}


def test_missing_data_directory_exits_2(tmp_path):
    proc = vrfighter("--data", tmp_path / "nowhere", "db", "info", check=False)
    assert proc.returncode == 2 and "does not exist" in proc.stderr and "Traceback" not in proc.stderr


def test_no_clips_exits_2(tmp_path):
    (tmp_path / "empty").mkdir()
    proc = vrfighter("--data", tmp_path / "empty", "db", "build", "--out", tmp_path / "db.npz", check=False)
    assert proc.returncode == 2 and "no strike clips" in proc.stderr
