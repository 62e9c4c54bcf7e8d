"""Retargeting with feet correction, on every take, and the `motion retarget` command."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from vrfighter.calibration.library import CHARACTERS_FILE
from vrfighter.motion.bvh import read_bvh
from vrfighter.motion.characters import build_skeleton, load_characters
from vrfighter.motion.fk import forward_kinematics
from vrfighter.motion.io import load_motion
from vrfighter.motion.mirep import layout_of
from vrfighter.motion.retarget import detect_contacts, floor_height, retarget


@pytest.fixture(scope="module")
def characters():
    library = load_characters(CHARACTERS_FILE)
    return {name: layout_of(build_skeleton(c)) for name, c in library.items()}


def takes(mocap_dir):
    return sorted(p for p in mocap_dir.rglob("*") if p.suffix.lower() in (".bvh", ".amc"))


def test_feet_stay_planted_and_above_the_floor_on_every_take(mocap_dir, characters):
    worst_slide, lowest, uncorrected = 0.0, 0.0, 0.0
    for path in takes(mocap_dir):
        motion = load_motion(path)
        source = layout_of(motion.skeleton, reference_motion=motion)
        for name in ("child", "tall", "short-legs"):
            result = retarget(motion, characters[name], source=source)
            assert result.report.contacts > 0, path.name
            worst_slide = max(worst_slide, result.report.max_slide)
            lowest = min(lowest, result.report.min_height)
        uncorrected = max(uncorrected, retarget(motion, characters["tall"], source=source, feet=False).report.max_slide)
    assert worst_slide < 0.01
    assert lowest > -0.005
    assert uncorrected > 0.05  # without the correction the feet do slide: the test can see it


def test_contacts_of_front_kicks_and_of_standing(mocap_dir):
    # CMU 135_04: front kicks right @3.12 s, left @4.86 s, right @6.77 s (README); 135_08 stands
    motion = load_motion(mocap_dir / "cmu-mocap/bvh/135_04.bvh")
    layout = layout_of(motion.skeleton)
    positions = forward_kinematics(motion)[0]
    contacts = detect_contacts(positions, layout, motion.fps)
    for seconds, kicking in ((3.12, 1), (4.86, 0), (6.77, 1)):
        frame = int(seconds * motion.fps)
        assert not contacts.mask[frame, kicking] and contacts.mask[frame, 1 - kicking], seconds
    standing = load_motion(mocap_dir / "cmu-mocap/bvh/135_08.bvh")
    layout = layout_of(standing.skeleton)
    positions = forward_kinematics(standing)[0]
    assert detect_contacts(positions, layout, standing.fps).mask.all()
    assert 0.0 < floor_height(positions, layout) < 0.05


def test_retargeted_bones_have_the_characters_lengths(mocap_dir, characters):
    motion = load_motion(mocap_dir / "cmu-mocap/bvh/135_11.bvh")
    layout = characters["long-arms"]
    positions = retarget(motion, layout).decoded.positions
    skeleton = layout.skeleton
    bones = np.arange(1, skeleton.n_joints)
    measured = np.linalg.norm(positions[:, bones] - positions[:, skeleton.parents[bones]], axis=-1)
    np.testing.assert_allclose(measured, np.broadcast_to(np.linalg.norm(skeleton.offsets[bones], axis=-1),
                                                         measured.shape), rtol=1e-9)


def test_retarget_command_writes_a_bvh_both_readers_agree_on(mocap_dir, tmp_path):
    bvhio = pytest.importorskip("bvhio")
    out = tmp_path / "child.bvh"
    proc = subprocess.run([sys.executable, "-m", "vrfighter", "motion", "retarget",
                           str(mocap_dir / "cmu-mocap/bvh/135_09.bvh"), "--character", "child", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    ours = read_bvh(out)
    assert ours.n_frames == 2150 and ours.skeleton.scale_to_m == 1.0
    positions = forward_kinematics(ours)[0]
    root = bvhio.readAsHierarchy(str(out))
    for frame in (0, 700, 2149):
        root.loadPose(frame)
        for joint, _, _ in root.layout():
            j = ours.skeleton.index(joint.Name)
            np.testing.assert_allclose(list(joint.PositionWorld), positions[frame, j], atol=1e-5)
    # the child stands 1.20 m tall: its head top never exceeds that much above the floor
    assert positions[..., 1].max() < 1.25 and positions[..., 1].min() > -0.005


def test_retarget_command_rejects_an_unknown_character(mocap_dir, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "vrfighter", "motion", "retarget",
                           str(mocap_dir / "cmu-mocap/bvh/135_09.bvh"), "--character", "giant",
                           "--out", str(tmp_path / "x.bvh")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "giant" in proc.stderr and "Traceback" not in proc.stderr
