"""Issue 17 from the command line: one error contract (exit 2 and one ``error:`` line naming what
and where for bad input, exit 1 and no traceback for an internal error unless ``--debug``), never
a file overwritten that is not ours, never a silent failure. Each case is an item of the issue;
the commands run in-process through :func:`vrfighter.runtime.cli.main`."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from vrfighter.runtime import cli

SMALL_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0083333
0 90 0 0 0 0 0 0 0
0 90 0 0 0 0 0 0 0
"""

NOT_UTF8 = b"\xff\xfe\x00\x81 not text \xc3\x28\n"


def run(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def digest(path: Path) -> tuple[str, int]:
    return hashlib.sha256(path.read_bytes()).hexdigest(), os.stat(path).st_mode


@pytest.fixture
def data_dir(tmp_path, mocap_dir):
    """A one-take data directory (a copy of a real CMU take)."""
    d = tmp_path / "data" / "cmu"
    d.mkdir(parents=True)
    shutil.copy(mocap_dir / "cmu-mocap" / "bvh" / "135_04.bvh", d)
    return tmp_path / "data"


@pytest.fixture
def victim(tmp_path, mocap_dir):
    """A user's file given as a cache path: a copy of 135_04.bvh, mode 0644."""
    path = tmp_path / "mine.npz"
    shutil.copy(mocap_dir / "cmu-mocap" / "bvh" / "135_04.bvh", path)
    os.chmod(path, 0o644)
    return path


@pytest.fixture(autouse=True)
def own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.delenv("VRFIGHTER_DEBUG", raising=False)


# ------------------------------------------------------------------------- never overwrite

@pytest.mark.parametrize("argv", [
    ["db", "info", "--db", "{victim}"],
    ["db", "report", "--db", "{victim}", "--out", "{tmp}/rep"],
    ["db", "query", "--db", "{victim}", "--character", "man", "--limb", "right_hand", "--target", "0", "1.5", "0.6"],
    ["motion", "strike", "--cache", "{victim}", "--character", "man", "--limb", "right_hand",
     "--target", "0", "1.5", "0.6"],
])
def test_a_cache_path_holding_a_users_file_is_refused_untouched(capsys, tmp_path, data_dir, victim, argv):
    before = digest(victim)
    argv = [a.format(victim=victim, tmp=tmp_path) for a in argv]
    code, _, err = run(capsys, "--data", data_dir, *argv)
    assert code == 2
    assert "not a vrfighter database cache" in err and str(victim) in err and "untouched" in err
    assert digest(victim) == before
    assert not (tmp_path / "rep").exists()


@pytest.mark.parametrize("group", [["db", "info"], ["db", "query", "--character", "man", "--limb", "right_hand",
                                                    "--target", "0", "1.5", "0.6"]])
def test_a_missing_db_is_not_built(capsys, tmp_path, data_dir, group):
    nope = tmp_path / "nope.npz"
    code, _, err = run(capsys, "--data", data_dir, *group[:2], "--db", nope, *group[2:])
    assert code == 2 and "no database cache" in err and "db build" in err
    assert not nope.exists()


# ------------------------------------------------------------------------- bad arguments

@pytest.mark.parametrize("argv, words", [
    (["tracker", "listen", "--port", "70000"], "0-65535"),
    (["tracker", "listen", "--port=-1"], "0-65535"),
    (["tracker", "record", "--port", "70000", "--out", "{tmp}/r.jsonl"], "0-65535"),
    (["sim-tracker", "--port", "70000", "--duration", "0.1"], "0-65535"),
    (["run", "--sim", "--stereo", "3d"], "anaglyph"),
    (["motion", "info", "{bvh}", "--scale", "-1"], "> 0"),
    (["motion", "info", "{bvh}", "--scale", "0"], "> 0"),
    (["motion", "info", "{bvh}", "--scale", "nan"], "finite"),
    (["motion", "strike", "--character", "man", "--limb", "right_hand", "--target", "0", "inf", "0"], "finite"),
])
def test_bad_arguments_exit_2_at_the_edge(capsys, tmp_path, argv, words):
    bvh = tmp_path / "s.bvh"
    bvh.write_text(SMALL_BVH)
    argv = [a.format(tmp=tmp_path, bvh=bvh) for a in argv]
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    err = capsys.readouterr().err
    assert stop.value.code == 2 and words in err and "Traceback" not in err
    assert not (tmp_path / "r.jsonl").exists()


def test_render_still_size_says_the_limit(capsys, tmp_path):
    code, _, err = run(capsys, "render-still", "--size", "100000x100000", "--out", tmp_path / "x.png")
    assert code == 2 and "8192" in err and not (tmp_path / "x.png").exists()


def test_asf_units_and_truncated_amc_from_the_command_line(capsys, tmp_path, mocap_dir):
    """`:units length 5e-324` is refused with its line; a truncated AMC is read with a note."""
    src = mocap_dir / "cmu-mocap" / "asf_amc"
    asf = tmp_path / "135.asf"
    asf.write_text((src / "135.asf").read_text().replace("length 0.45", "length 5e-324"))
    amc = tmp_path / "135_04.amc"
    lines = (src / "135_04.amc").read_text().splitlines(keepends=True)
    amc.write_text("".join(lines[:2000]) + lines[2000][:7])
    code, _, err = run(capsys, "motion", "info", amc, "--asf", asf)
    assert code == 2 and "135.asf" in err and "length" in err.lower()
    shutil.copy(src / "135.asf", asf)
    code, out, _ = run(capsys, "motion", "info", amc, "--asf", asf)
    assert code == 0 and "note:" in out and "trunc" in out.lower()


# ------------------------------------------------------------------------- bad files

@pytest.fixture
def binary(tmp_path):
    path = tmp_path / "bin.toml"
    path.write_bytes(NOT_UTF8)
    return path


@pytest.mark.parametrize("argv", [
    ["calibrate", "room", "--rig", "wall", "--points", "{bin}", "--recording", "{bin}", "--dry-run"],
    ["calibrate", "screens", "--rig", "wall", "--corners", "{bin}", "--dry-run"],
    ["sim-tracker", "--layout", "{bin}", "--duration", "0.1", "--quiet"],
    ["characters", "--file", "{bin}"],
    ["devices", "--rig", "{bin}"],
    ["motion", "info", "{bvh}", "--body-map", "{bin}"],
    ["report", "{bin}", "--out", "{tmp}/rep"],
])
def test_non_utf8_files_exit_2_naming_the_file(capsys, tmp_path, binary, argv):
    bvh = tmp_path / "s.bvh"
    bvh.write_text(SMALL_BVH)
    before = digest(binary)
    code, _, err = run(capsys, *[a.format(bin=binary, bvh=bvh, tmp=tmp_path) for a in argv])
    assert code == 2 and "bin.toml" in err
    assert digest(binary) == before


@pytest.mark.parametrize("text, words", [
    ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n"
     + "JOINT j\n{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Yrotation Xrotation\n" * 496
     + "End Site\n{\nOFFSET 0 1 0\n}\n" + "}\n" * 497 + "MOTION\nFrames: 1\nFrame Time: 0.01\n"
     + " ".join(["0"] * (3 + 3 * 496)) + "\n", "deep"),
    (SMALL_BVH.replace("Frame Time: 0.0083333", "Frame Time: 1e-310"), "Frame Time"),
    (SMALL_BVH.replace("Frames: 2", "Frames: 1e400"), "frame count"),
])
def test_motion_info_on_hostile_bvh_exits_2_with_the_line(capsys, tmp_path, text, words):
    path = tmp_path / "h.bvh"
    path.write_text(text)
    code, _, err = run(capsys, "motion", "info", path)
    assert code == 2 and "h.bvh" in err and words.lower() in err.lower()


def test_a_missing_or_unusable_body_map_exits_2(capsys, tmp_path):
    bvh = tmp_path / "s.bvh"
    bvh.write_text(SMALL_BVH)
    code, _, err = run(capsys, "motion", "info", bvh, "--body-map", tmp_path / "none.toml")
    assert code == 2 and "none.toml" in err
    bad = tmp_path / "bm.toml"
    bad.write_text('[body_map]\nleft_wrist = "NoSuchJoint"\n')
    code, _, err = run(capsys, "motion", "info", bvh, "--body-map", bad)
    assert code == 2 and "bm.toml" in err


def test_devices_takes_rig_names_and_refuses_bad_files(capsys, tmp_path):
    code, out, _ = run(capsys, "devices", "--json", "--rig", "wall")
    assert code == 0 and '"configured"' in out
    code, _, err = run(capsys, "devices", "--rig", tmp_path / "BADFILE")
    assert code == 2 and "BADFILE" in err and "shipped rig" in err


def test_a_misnamed_sidecar_is_named(capsys, tmp_path, data_dir):
    (data_dir / "cmu" / "135_04.strikes.toml").write_text('mode = "replace"\n')
    code, _, err = run(capsys, "--data", data_dir, "db", "build", "--no-progress")
    assert code == 0 and "135_04.strikes.toml" in err and "135_04.bvh.strikes.toml" in err
    assert "warnings.warn" not in err and ".py:" not in err   # one line, no source line leaked


def test_an_empty_data_directory_hints_data_fetch(capsys, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run(capsys, "--data", empty, "run", "--sim", "--no-render", "--duration", "0.2", "--no-report")
    assert code == 2 and "no strike clips" in err and "vrfighter data fetch" in err and "--data" in err


def test_an_offline_fetch_says_why_and_what_next(capsys, tmp_path):
    code, out, err = run(capsys, "data", "fetch", "--dest", tmp_path / "d", "--mirror", "http://127.0.0.1:9/",
                         "--timeout", "2", "--only", "cmu-mocap")
    assert code == 1
    assert "first failure" in out and "Connection refused" in out and "--data" in out and "--mirror" in out


# ------------------------------------------------------------------------- internal errors

@pytest.fixture
def broken_characters(monkeypatch):
    from vrfighter.runtime.cli import cmd_characters

    def boom(*_a, **_k):
        raise RuntimeError("a bug")

    monkeypatch.setattr(cmd_characters, "collect", boom)


def test_an_internal_error_exits_1_without_traceback(capsys, broken_characters):
    code, _, err = run(capsys, "characters")
    assert code == 1 and "internal error: RuntimeError: a bug" in err and "--debug" in err


def test_debug_shows_the_traceback(capsys, broken_characters, monkeypatch):
    assert cli.main(["--debug", "characters"]) == 1
    assert "Traceback" in capsys.readouterr().err
    monkeypatch.setenv("VRFIGHTER_DEBUG", "1")
    assert cli.main(["characters"]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_the_installed_command_keeps_the_contract(tmp_path):
    """A subprocess, as a user runs it: one line on stderr, exit 2."""
    proc = subprocess.run([sys.executable, "-m", "vrfighter", "tracker", "listen", "--port", "70000"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "0-65535" in proc.stderr


# ------------------------------------------------------------------------- progress

def test_a_long_build_shows_a_status_line_when_not_on_a_terminal():
    """Issue 17: `run`, `db query`, `motion strike` showed nothing during a cold build; the
    callback they now pass prints a start and an end line on a non-terminal (a bar on one)."""
    import io
    import time

    from vrfighter.runtime.data.progress import BuildProgress

    stream = io.StringIO()
    with BuildProgress("db query", stream=stream, delay=0.01) as progress:
        time.sleep(0.2)           # no callback yet: the first take is long
        progress(1, 3, "b.bvh")
        progress(3, 3, "c.bvh")
    lines = stream.getvalue().splitlines()
    assert len(lines) == 2 and lines[0].startswith("db query: building the motion database (reading")
    assert lines[1].startswith("db query: database ready (3/3 takes)")
    quiet = io.StringIO()
    with BuildProgress("run", stream=quiet) as progress:   # a cache load: quick, nothing shown
        progress(3, 3, "c.bvh")
    assert quiet.getvalue() == ""


def test_motion_strike_on_a_cold_cache_says_it_is_building(capsys, tmp_path, data_dir, monkeypatch):
    monkeypatch.setattr("vrfighter.runtime.data.progress.DELAY_S", 0.0)   # however fast this machine is
    code, _, err = run(capsys, "--data", data_dir, "motion", "strike", "--character", "man", "--limb", "right_foot",
                       "--target", "0", "1.0", "0.8", "--cache", tmp_path / "c.npz")
    assert code == 0 and "building the motion database" in err and (tmp_path / "c.npz").exists()


def test_run_logs_its_stop_reason_and_where_it_listens(capsys, tmp_path, data_dir):
    log = tmp_path / "s.jsonl"
    code, out, err = run(capsys, "--data", data_dir, "run", "--sim", "--no-render", "--duration", "0.3",
                         "--no-devices", "--log", log, "--report", tmp_path / "rep")
    assert "tracker: listening on UDP port" in err, err      # stdin under pytest has no fileno
    code, out, err = run(capsys, "--data", data_dir, "run", "--sim", "--no-render", "--duration", "0.3",
                         "--no-devices", "--log", log, "--report", tmp_path / "rep", "--json")
    assert code == 0, err
    import json

    last = json.loads(log.read_text().splitlines()[-1])
    assert last["event"] == "end" and last["reason"] == "duration"
    assert json.loads((tmp_path / "rep" / "summary.json").read_text())["stop"] == "duration"
