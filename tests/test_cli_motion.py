"""`vrfighter motion info|export`, `run --sim` and `bench` through the real command line."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from vrfighter.motion.bvh import read_bvh
from vrfighter.motion.fk import forward_kinematics


def vrfighter(*args, check=True):
    """Run the command line in a child process; returns the CompletedProcess."""
    proc = subprocess.run([sys.executable, "-m", "vrfighter", *map(str, args)],
                          capture_output=True, text=True, timeout=300)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\nstdout:{proc.stdout}\nstderr:{proc.stderr}")
    return proc


def test_info_json_of_a_cmu_bvh(mocap_dir):
    info = json.loads(vrfighter("motion", "info", mocap_dir / "cmu-mocap/bvh/135_02.bvh", "--json").stdout)
    assert info["frames"] == 5202 and info["fps"] == 120.0 and info["joints"] == 31
    assert info["format"] == "bvh"
    assert info["units"].startswith("cmu") and info["scale_to_m"] == pytest.approx(0.056444, rel=1e-4)
    assert info["body_map"]["left_wrist"] == "LeftHand" and info["body_map"]["right_shoulder"] == "RightArm"
    # CMU README: subject 135 femur+tibia 0.830 / 0.845 m
    assert info["morphology"]["left_leg"] == pytest.approx(0.830, abs=0.002)
    assert info["morphology"]["right_leg"] == pytest.approx(0.845, abs=0.002)
    assert 1.55 < info["height_m"] < 1.75


def test_info_of_an_amc_finds_its_asf_and_agrees_with_the_bvh(mocap_dir):
    amc = json.loads(vrfighter("motion", "info", mocap_dir / "cmu-mocap/asf_amc/13_17.amc", "--json").stdout)
    bvh = json.loads(vrfighter("motion", "info", mocap_dir / "cmu-mocap/bvh/13_17.bvh", "--json").stdout)
    assert amc["format"] == "asf/amc" and amc["frames"] == bvh["frames"] == 4840
    assert amc["height_m"] == pytest.approx(bvh["height_m"], abs=1e-3)
    explicit = json.loads(vrfighter("motion", "info", mocap_dir / "hdm05/asf_amc/HDM_bk_kickLFront1Reps_007_120.amc",
                                    "--asf", mocap_dir / "hdm05/asf_amc/HDM_bk.asf", "--json").stdout)
    assert explicit["frames"] == 293
    assert explicit["morphology"]["left_leg"] == pytest.approx(0.921, abs=0.002)


def test_info_text_output(mocap_dir):
    out = vrfighter("motion", "info", mocap_dir / "assimp-boxing-toes/Boxing_Toes.bvh").stdout
    assert "3070 at 100 fps" in out
    assert "header says Frames: 3069" in out
    assert "left_wrist" in out and "LeftWrist" in out


UNKNOWN = """HIERARCHY
ROOT a
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT b
  {
    OFFSET 0 50 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 50 0
    }
  }
}
MOTION
Frames: 1
Frame Time: 0.01
0 90 0 0 0 0 0 0 0
"""


def test_info_of_an_unknown_skeleton_lists_missing_points(tmp_path):
    path = tmp_path / "blob.bvh"
    path.write_text(UNKNOWN)
    info = json.loads(vrfighter("motion", "info", path, "--json").stdout)
    assert info["body_map"] is None and info["morphology"] is None
    assert "left_wrist" in info["body_map_missing"] and "pelvis" in info["body_map_error"]


def test_malformed_file_exits_2_naming_file_and_line(tmp_path):
    path = tmp_path / "bad.bvh"
    path.write_text(UNKNOWN.replace("0 90 0 0 0 0 0 0 0", "0 90 0 0 zero 0 0 0 0"))
    proc = vrfighter("motion", "info", path, check=False)
    assert proc.returncode == 2
    assert f"{path}:19: not a number: 'zero'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_export_csv_in_metres_and_native(mocap_dir, tmp_path):
    src = mocap_dir / "cmu-mocap/bvh/135_08.bvh"
    motion = read_bvh(src)
    expected_m = forward_kinematics(motion)[0]
    out = tmp_path / "pos.csv"
    vrfighter("motion", "export", src, "--csv", out)
    with out.open() as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert header[:5] == ["frame", "time", "Hips_x", "Hips_y", "Hips_z"]
    assert "LeftToeBase_end_x" in header and len(header) == 2 + 3 * motion.skeleton.n_joints
    table = np.array(rows[1:], dtype=float)
    assert table.shape[0] == motion.n_frames == 291
    np.testing.assert_array_equal(table[:, 0], np.arange(291))
    np.testing.assert_allclose(table[:, 1], np.arange(291) / 120.0, atol=1e-6)
    np.testing.assert_allclose(table[:, 2:].reshape(291, -1, 3), expected_m, atol=1e-6)

    native = tmp_path / "native.csv"
    vrfighter("motion", "export", src, "--csv", native, "--units", "native")
    values = np.loadtxt(native, delimiter=",", skiprows=1)
    np.testing.assert_allclose(values[:, 2:].reshape(291, -1, 3), expected_m / motion.skeleton.scale_to_m, atol=1e-5)


def test_data_survey_lists_every_take(mocap_dir):
    out = json.loads(vrfighter("--data", mocap_dir, "data", "survey", "--json").stdout)
    files = {t["file"] for t in out["takes"]}
    assert len(files) == len(list(mocap_dir.rglob("*.bvh"))) + len(list(mocap_dir.rglob("*.amc")))
    assert out["errors"] == []
    assert all("height_m" in t for t in out["takes"])


def test_bench_json_has_figures_and_units(mocap_dir):
    # the suite whose figures are checked (every suite in one child took over the 300 s budget at load)
    out = json.loads(vrfighter("--data", mocap_dir, "bench", "--quick", "--only", "io", "--json").stdout)
    for name in ("bvh_parse_fps", "bvh_read_fps", "fk_fps", "bvhio_parse_fps"):
        assert out[name] > 0 and out["units"][name] == "frames/s"


def test_run_sim_without_any_data_says_how_to_get_it(tmp_path, monkeypatch, capsys):
    import vrfighter.runtime.data.datadir
    from vrfighter.runtime import cli

    monkeypatch.delenv("VRFIGHTER_DATA", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(vrfighter.runtime.data.datadir, "checkout_data_dir", lambda root: None)
    assert cli.main(["run", "--sim", "--no-fetch"]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "cache" / "vrfighter" / "mocap") in err and "vrfighter data fetch" in err
