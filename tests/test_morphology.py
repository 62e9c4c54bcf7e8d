"""Morphology: hand-computed segment and chain lengths on a synthetic skeleton, invariance to the
rest pose, the documented estimates, and the real performers against the README figures."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vrfighter.motion.bodymap import find_body_map
from vrfighter.motion.model import Skeleton
from vrfighter.motion.morphology import (ANKLE_HEIGHT_PER_SHANK, CHAIN_END_POINTS, HAND_PER_FOREARM,
                               HEAD_PER_LEG, Morphology, measure, morphology_table)


def build(rows, name="synthetic", scale_to_m=1.0) -> Skeleton:
    """A skeleton from (joint name, parent name, offset, is End Site) rows, parents first."""
    names = [r[0] for r in rows]
    parents = [-1 if r[1] is None else names.index(r[1]) for r in rows]
    channels = [() if r[3] else ("Zrotation", "Xrotation", "Yrotation") for r in rows]
    return Skeleton(tuple(names), np.array(parents), np.array([r[2] for r in rows], float),
                    tuple(channels), tuple(r[3] for r in rows), units="m",
                    scale_to_m=scale_to_m, name=name)


# Boxing_Toes-style names; offsets chosen from Pythagorean triples so lengths are exact.
ROWS = [
    ("Hips", None, (0.0, 1.0, 0.0), False),
    ("Ab", "Hips", (0.0, 0.12, 0.05), False),            # 0.13
    ("Chest", "Ab", (0.0, 0.24, -0.07), False),          # 0.25
    ("Neck", "Chest", (0.0, 0.15, 0.08), False),         # 0.17
    ("Head", "Neck", (0.0, 0.10, 0.0), False),           # 0.10
    ("Head_end", "Head", (0.0, 0.20, 0.0), True),        # 0.20
    ("LeftCollar", "Chest", (0.03, 0.04, 0.0), False),   # 0.05
    ("LeftShoulder", "LeftCollar", (0.12, 0.05, 0.0), False),  # 0.13
    ("LeftElbow", "LeftShoulder", (0.28, 0.0, 0.21), False),   # 0.35
    ("LeftWrist", "LeftElbow", (0.24, -0.07, 0.0), False),     # 0.25
    ("LeftWrist_end", "LeftWrist", (0.09, 0.0, 0.12), True),   # 0.15
    ("RightCollar", "Chest", (-0.03, 0.04, 0.0), False),
    ("RightShoulder", "RightCollar", (-0.12, 0.05, 0.0), False),
    ("RightElbow", "RightShoulder", (-0.28, 0.0, 0.21), False),
    ("RightWrist", "RightElbow", (-0.20, 0.0, 0.21), False),   # 0.29 (asymmetric forearm)
    ("RightWrist_end", "RightWrist", (-0.09, 0.0, 0.12), True),
    ("LeftHip", "Hips", (0.09, -0.12, 0.0), False),      # 0.15
    ("LeftKnee", "LeftHip", (0.0, -0.40, 0.09), False),  # 0.41
    ("LeftAnkle", "LeftKnee", (0.0, -0.40, -0.09), False),  # 0.41
    ("LeftToes", "LeftAnkle", (0.0, -0.06, 0.08), False),   # 0.10, 0.06 below the ankle
    ("LeftToes_end", "LeftToes", (0.0, 0.0, 0.05), True),
    ("RightHip", "Hips", (-0.09, -0.12, 0.0), False),
    ("RightKnee", "RightHip", (0.0, -0.40, 0.09), False),
    ("RightAnkle", "RightKnee", (0.0, -0.40, -0.09), False),
    ("RightToes", "RightAnkle", (0.0, -0.06, 0.08), False),
    ("RightToes_end", "RightToes", (0.0, 0.0, 0.05), True),
]


def synthetic(rows=ROWS, **kw) -> tuple[Skeleton, Morphology]:
    sk = build(rows, **kw)
    return sk, measure(sk, find_body_map(sk))


def test_segments_equal_hand_computed_sums():
    _, m = synthetic()
    want = {"left_clavicle": 0.13, "right_clavicle": 0.13, "left_upper_arm": 0.35,
            "right_upper_arm": 0.35, "left_forearm": 0.25, "right_forearm": 0.29,
            "forearm": 0.27, "left_hand": 0.15, "hand": 0.15, "left_arm": 0.60, "right_arm": 0.64,
            "arm": 0.62, "thigh": 0.41, "shank": 0.41, "foot": 0.10, "leg": 0.82,
            "spine": 0.13 + 0.25 + 0.17, "neck": 0.10, "head": 0.20, "ankle_height": 0.06,
            "shoulder_width": 0.30, "hip_width": 0.18}
    for key, value in want.items():
        assert getattr(m, key) == pytest.approx(value, abs=1e-12), key
    up = np.array([0.0, 0.12 + 0.24 + 0.15, 0.05 - 0.07 + 0.08])
    hip_drop = 0.12 * up[1] / np.linalg.norm(up)
    assert m.hip_drop == pytest.approx(hip_drop, abs=1e-12)
    assert m.height_m == pytest.approx(0.06 + 0.41 + 0.41 + hip_drop + 0.55 + 0.10 + 0.20,
                                       abs=1e-12)
    assert m.estimated == ()


def test_chain_lengths_equal_hand_computed_sums():
    _, m = synthetic()
    to_chest = 0.13 + 0.25
    want = {"left_wrist": to_chest + 0.05 + 0.13 + 0.35 + 0.25,
            "left_hand": to_chest + 0.05 + 0.13 + 0.35 + 0.25 + 0.15,
            "right_wrist": to_chest + 0.05 + 0.13 + 0.35 + 0.29,
            "right_hand": to_chest + 0.05 + 0.13 + 0.35 + 0.29 + 0.15,
            "left_ankle": 0.15 + 0.41 + 0.41, "left_toe": 0.15 + 0.41 + 0.41 + 0.10,
            "right_ankle": 0.97, "right_toe": 1.07,
            "head": to_chest + 0.17 + 0.10, "head_top": to_chest + 0.17 + 0.10 + 0.20}
    assert set(m.chain_lengths) == set(CHAIN_END_POINTS) | {"head_top"}
    for key, value in want.items():
        assert m.chain_lengths[key] == pytest.approx(value, abs=1e-12), key


def test_native_units_are_scaled_to_metres():
    cm_rows = [(n, p, tuple(100.0 * np.array(o)), e) for n, p, o, e in ROWS]
    _, m_cm = synthetic(cm_rows, scale_to_m=0.01)
    _, m = synthetic()
    for key, value in m.as_dict().items():
        assert getattr(m_cm, key) == pytest.approx(value, abs=1e-12), key
    for key, value in m.chain_lengths.items():
        assert m_cm.chain_lengths[key] == pytest.approx(value, abs=1e-12)


@pytest.mark.parametrize("rotation", [
    Rotation.from_euler("z", -90, degrees=True),  # upright -> spine along +X, as Bandai's data
    Rotation.from_euler("xyz", [31, -47, 112], degrees=True),
])
def test_rigidly_turned_rest_pose_measures_the_same(rotation):
    _, upright = synthetic()
    turned = [(n, p, tuple(rotation.apply(o)) if p is not None else o, e) for n, p, o, e in ROWS]
    _, m = synthetic(turned)
    for key, value in upright.as_dict().items():
        assert getattr(m, key) == pytest.approx(value, abs=1e-9), key
    assert m.estimated == ()


def test_bandai_like_mirrored_frames_estimate_the_width():
    """Right-arm bones along -X in their own frames: the rest-pose distance means nothing."""
    rows = [r for r in ROWS if "Collar" not in r[0] and "Shoulder" not in r[0]]
    i = next(k for k, r in enumerate(rows) if r[0] == "LeftElbow")
    rows[i:i] = [("Shoulder_L", "Chest", (0.13, 0.0, 0.05), False),
                 ("UpperArm_L", "Shoulder_L", (0.053, 0.0, 0.0), False)]
    i = next(k for k, r in enumerate(rows) if r[0] == "RightElbow")
    rows[i:i] = [("Shoulder_R", "Chest", (0.13, 0.0, -0.05), False),
                 ("UpperArm_R", "Shoulder_R", (-0.053, 0.0, 0.0), False)]
    rows = [(n, {"LeftShoulder": "UpperArm_L", "RightShoulder": "UpperArm_R"}.get(p, p), o, e)
            for n, p, o, e in rows]
    sk, m = synthetic(rows)
    assert find_body_map(sk).name("left_shoulder") == "UpperArm_L"
    assert m.shoulder_width == pytest.approx(0.10 + 2 * 0.053, abs=1e-12)
    assert "shoulder_width" in m.estimated and "hip_width" not in m.estimated


def test_estimates_when_the_skeleton_has_no_head_top_hand_or_visible_ankle_height():
    rows = []
    for n, p, o, e in ROWS:
        if n == "Head_end" or n.endswith("Wrist_end"):
            o = (0.0, 0.0, 0.0)  # zero-length End Sites, as in Bandai
        if n.endswith("Toes"):
            o = (0.0, -0.10, 0.0)  # the foot continues the leg line
        rows.append((n, p, o, e))
    _, m = synthetic(rows)
    assert m.head == pytest.approx(HEAD_PER_LEG * 0.82)
    assert m.left_hand == pytest.approx(HAND_PER_FOREARM * 0.25)
    assert m.right_hand == pytest.approx(HAND_PER_FOREARM * 0.29)
    assert m.ankle_height == pytest.approx(ANKLE_HEIGHT_PER_SHANK * 0.41)
    assert {"head", "left_hand", "right_hand", "hand", "ankle_height", "height_m"} <= set(m.estimated)
    assert "head_top" not in m.chain_lengths
    assert m.chain_lengths["left_hand"] == pytest.approx(m.chain_lengths["left_wrist"])


def test_as_dict_is_json_metres():
    _, m = synthetic()
    d = m.as_dict()
    assert json.loads(json.dumps(d)) == d
    assert all(isinstance(v, float) for v in d.values())
    for key in ("upper_arm", "forearm", "hand", "thigh", "shank", "foot", "spine", "neck", "head",
                "shoulder_width", "hip_width", "height_m", "left_upper_arm", "right_shank"):
        assert key in d
    assert "chain_lengths" not in d
    assert "height_m" in morphology_table({"synthetic": m})


# ---------------------------------------------------------------------------------------------
# The real performers (README figures: ../shared/mocap/*/README.md)

# (label, kind, file, femur+tibia L/R, upper+fore arm L/R, README sole-to-head-top chain)
REAL = [
    ("cmu13-asf", "asf", "cmu-mocap/asf_amc/13.asf", (0.888, 0.882), (0.513, 0.550), 1.67),
    ("cmu13-bvh", "bvh", "cmu-mocap/bvh/13_17.bvh", (0.888, 0.882), (0.513, 0.550), 1.67),
    ("cmu135-asf", "asf", "cmu-mocap/asf_amc/135.asf", (0.830, 0.845), (0.485, 0.482), 1.63),
    ("cmu135-bvh", "bvh", "cmu-mocap/bvh/135_09.bvh", (0.830, 0.845), (0.485, 0.482), 1.63),
    ("hdm05-bd", "asf", "hdm05/asf_amc/HDM_bd.asf", (0.808, 0.822), (0.442, 0.425), 1.63),
    ("hdm05-bk", "asf", "hdm05/asf_amc/HDM_bk.asf", (0.921, 0.931), (0.526, 0.507), 1.80),
    ("hdm05-dg", "asf", "hdm05/asf_amc/HDM_dg.asf", (0.820, 0.805), (0.453, 0.444), 1.72),
    ("hdm05-mm", "asf", "hdm05/asf_amc/HDM_mm.asf", (0.789, 0.787), (0.452, 0.453), 1.65),
    ("hdm05-tr", "asf", "hdm05/asf_amc/HDM_tr.asf", (0.852, 0.857), (0.457, 0.460), 1.71),
    ("boxing", "bvh", "assimp-boxing-toes/Boxing_Toes.bvh", (0.857, 0.857), (0.490, 0.490), 1.73),
]


def load(mocap_dir: Path, kind: str, rel: str) -> Skeleton:
    path = mocap_dir / rel
    if not path.is_file():
        pytest.skip(f"{path} not present")
    if kind == "asf":
        return pytest.importorskip("vrfighter.motion.asf_amc").read_asf(path)
    from vrfighter.motion.bvh import read_bvh
    return read_bvh(path).skeleton


def real(mocap_dir: Path, kind: str, rel: str) -> Morphology:
    sk = load(mocap_dir, kind, rel)
    return measure(sk, find_body_map(sk))


@pytest.mark.parametrize("label, kind, rel, leg, arm, chain", REAL, ids=[r[0] for r in REAL])
def test_real_performers_match_the_readme(mocap_dir, label, kind, rel, leg, arm, chain):
    m = real(mocap_dir, kind, rel)
    assert m.left_leg == pytest.approx(leg[0], abs=0.0015)
    assert m.right_leg == pytest.approx(leg[1], abs=0.0015)
    assert m.left_arm == pytest.approx(arm[0], abs=0.0015)
    assert m.right_arm == pytest.approx(arm[1], abs=0.0015)
    # README chain (rounded to 0.01 m): left leg, world-vertical drops; ours: drops along the
    # spine/leg directions, a few mm more on splayed CMU-style rest legs
    assert m.left_height_m == pytest.approx(chain, abs=0.015)
    assert m.height_m == pytest.approx(chain, abs=0.02)
    assert m.estimated == ()
    assert 0.25 < m.shoulder_width < 0.55 and 0.10 < m.hip_width < 0.30


def test_boxing_toes_details(mocap_dir):
    m = real(mocap_dir, "bvh", "assimp-boxing-toes/Boxing_Toes.bvh")
    assert m.thigh == pytest.approx(0.42224, abs=1e-4)
    assert m.shank == pytest.approx(0.43434, abs=1e-3)
    assert m.upper_arm == pytest.approx(0.25590, abs=1e-4)
    assert m.forearm == pytest.approx(0.23452, abs=1e-4)
    assert m.shoulder_width == pytest.approx(0.40, abs=1e-3)
    assert m.hip_width == pytest.approx(0.24, abs=1e-3)
    assert m.ankle_height == pytest.approx(0.065, abs=1e-3)
    assert m.chain_lengths["head_top"] == pytest.approx(0.811, abs=1e-3)  # Hips -> head top
    assert m.height_m == pytest.approx(1.733, abs=2e-3)


@pytest.mark.parametrize("subject, take", [("13", "13_17"), ("135", "135_09")])
def test_cmu_asf_and_bvh_measure_the_same(mocap_dir, subject, take):
    a = real(mocap_dir, "asf", f"cmu-mocap/asf_amc/{subject}.asf")
    b = real(mocap_dir, "bvh", f"cmu-mocap/bvh/{take}.bvh")
    for key, value in a.as_dict().items():
        assert getattr(b, key) == pytest.approx(value, abs=1e-3), key
    for key, value in a.chain_lengths.items():
        assert b.chain_lengths[key] == pytest.approx(value, abs=1e-3), key


def test_bandai(mocap_dir):
    rel = "bandai-namco-research-motiondataset/dataset-1_punch_normal_001.bvh"
    path = mocap_dir / rel
    if not path.is_file():
        pytest.skip(f"{path} not present")
    from vrfighter.motion.bvh import read_bvh
    from vrfighter.motion.fk import forward_kinematics
    motion = read_bvh(path)
    sk = motion.skeleton
    bm = find_body_map(sk)
    m = measure(sk, bm)
    assert m.leg == pytest.approx(0.80, abs=0.005)  # README: femur+tibia 0.80 m
    assert m.arm == pytest.approx(0.47, abs=0.005)  # README: upper+fore arm 0.47 m
    assert m.left_leg == pytest.approx(m.right_leg, abs=1e-4)
    assert {"head", "hand", "ankle_height", "shoulder_width", "height_m"} <= set(m.estimated)
    assert "hip_width" not in m.estimated
    # the estimated widths against the posed skeleton of the take
    pos = forward_kinematics(motion)[0]
    for width, p in (("shoulder_width", "shoulder"), ("hip_width", "hip")):
        posed = np.median(np.linalg.norm(pos[:, bm[f"left_{p}"]] - pos[:, bm[f"right_{p}"]], axis=1))
        assert getattr(m, width) == pytest.approx(posed, abs=0.01), width
    # hip drop: the hips sit 2.2 cm below the pelvis along the spine, whatever the rest frame
    assert m.hip_drop == pytest.approx(0.0219, abs=5e-4)
    assert 1.45 < m.height_m < 1.65
    assert math.isclose(m.chain_lengths["left_hand"], m.chain_lengths["left_wrist"])
