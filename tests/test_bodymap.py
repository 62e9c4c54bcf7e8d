"""The body map: exact mappings on the real conventions (CMU ASF and BVH, Bandai, Boxing_Toes) and
on synthetic skeletons named the Mixamo, L_Femur, Thigh_L, LThigh and spaced-name ways; the
error for an unknown skeleton; override files and their errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vrfighter.motion.bodymap import (CANONICAL_POINTS, EXTRA_POINTS, BodyMap, BodyMapOverrideError,
                            find_body_map, joint_path, load_body_map_override, path_length,
                            split_name)
from vrfighter.motion.errors import BodyMapError
from vrfighter.motion.model import Skeleton

# ---------------------------------------------------------------------------------------------
# Synthetic skeletons: an upright humanoid (metres, Y up, facing +Z) whose joints are named per
# convention. Rows are (role, parent role, offset); a role missing from a naming is left out and
# its offset folded into its children, so the body keeps its shape.

_SIDE_ROWS = [
    ("clavicle", "chest", (0.02, 0.18, 0.0)),
    ("shoulder", "clavicle", (0.15, 0.0, 0.0)),
    ("elbow", "shoulder", (0.30, 0.0, 0.0)),
    ("wrist", "elbow", (0.25, 0.0, 0.0)),
    ("hand", "wrist", (0.08, 0.0, 0.0)),
    ("hand_end", "hand", (0.10, 0.0, 0.0)),
    ("hipdrop", "pelvis", (0.0, 0.0, 0.0)),
    ("hip", "hipdrop", (0.10, -0.05, 0.0)),
    ("knee", "hip", (0.0, -0.42, 0.0)),
    ("ankle", "knee", (0.0, -0.42, 0.0)),
    ("toe", "ankle", (0.0, -0.06, 0.14)),
    ("toe_tip", "toe", (0.0, 0.0, 0.05)),
]
TEMPLATE = [("pelvis", None, (0.0, 1.0, 0.0)),
            ("spine_base", "pelvis", (0.0, 0.10, 0.0)),
            ("spine2", "spine_base", (0.0, 0.10, 0.0)),
            ("chest", "spine2", (0.0, 0.12, 0.0)),
            ("neck_base", "chest", (0.0, 0.18, 0.0)),
            ("neck2", "neck_base", (0.0, 0.05, 0.0)),
            ("head", "neck2", (0.0, 0.06, 0.0)),
            ("head_top", "head", (0.0, 0.18, 0.0))]
for _side, _sign in (("left", 1.0), ("right", -1.0)):
    for _role, _parent, (_x, _y, _z) in _SIDE_ROWS:
        _p = _parent if _parent in ("chest", "pelvis") else f"{_side}_{_parent}"
        TEMPLATE.append((f"{_side}_{_role}", _p, (_sign * _x, _y, _z)))
END_ROLES = {"head_top", "left_hand_end", "right_hand_end", "left_toe_tip", "right_toe_tip"}


def build(rows: list[tuple[str, str | None, tuple[float, float, float], bool]], name: str = "synthetic"
          ) -> Skeleton:
    """A skeleton from (joint name, parent name, offset, is End Site) rows, parents first."""
    names = [r[0] for r in rows]
    parents = [-1 if r[1] is None else names.index(r[1]) for r in rows]
    channels = [() if r[3] else (("Xposition", "Yposition", "Zposition") if r[1] is None else ())
                + ("Zrotation", "Xrotation", "Yrotation") for r in rows]
    return Skeleton(tuple(names), np.array(parents), np.array([r[2] for r in rows], float),
                    tuple(channels), tuple(r[3] for r in rows), units="m", scale_to_m=1.0, name=name)


def humanoid(naming: dict[str, str], extra: list[tuple[str, str, tuple, bool]] = (),
             name: str = "synthetic") -> Skeleton:
    """The template humanoid with roles named by ``naming`` (role -> joint name); unnamed roles
    are left out; ``extra`` rows (joint name, parent joint name, offset, End Site) are added."""
    present: dict[str, str] = {}
    carried: dict[str, np.ndarray] = {}
    rows = []
    for role, parent, offset in TEMPLATE:
        offset = np.array(offset) + carried.get(role, 0.0)
        up = parent
        while up is not None and up not in present:  # left out: hand the offset down
            up = next(p for r, p, _ in TEMPLATE if r == up)
        if role not in naming:  # its children hang from the nearest present ancestor
            for child, cparent, _ in TEMPLATE:
                if cparent == role:
                    carried[child] = carried.get(child, 0.0) + offset
            continue
        present[role] = naming[role]
        rows.append((naming[role], present.get(up) if up else None, tuple(offset), role in END_ROLES))
    rows += list(extra)
    return build(rows, name)


def expected(naming: dict[str, str], **changes: str) -> dict[str, str]:
    """The canonical part of a naming, with some points changed."""
    out = {p: naming[p] for p in CANONICAL_POINTS if p in naming}
    out.update(changes)
    return out


def sided(left: dict[str, str]) -> dict[str, str]:
    """Role -> name for both sides from the left side's names (Left->Right, L->R, _l->_r ...)."""
    out = {}
    for role, nm in left.items():
        out[f"left_{role}"] = nm
        out[f"right_{role}"] = (nm.replace("Left", "Right").replace("LEFT", "RIGHT")
                                .replace("L_", "R_").replace("_L", "_R").replace("_l", "_r")
                                .replace("lCollar", "rCollar").replace("lShldr", "rShldr")
                                .replace("lForeArm", "rForeArm").replace("lHand", "rHand")
                                .replace("LThigh", "RThigh").replace("LShin", "RShin")
                                .replace("LFoot", "RFoot").replace("LToe", "RToe")
                                .replace("LHip", "RHip"))
    return out


def mapped(skeleton: Skeleton, override=None) -> dict[str, str]:
    bm = find_body_map(skeleton, override)
    return {p: bm.name(p) for p in CANONICAL_POINTS}


# ---------------------------------------------------------------------------------------------
# Names


@pytest.mark.parametrize("name, side, core", [
    ("mixamorig:LeftUpLeg", "left", "upleg"),
    ("Character1:RightForeArm", "right", "forearm"),
    ("L_Femur", "left", "femur"),
    ("l_thigh", "left", "thigh"),
    ("Thigh_L", "left", "thigh"),
    ("thigh.R", "right", "thigh"),
    ("LThigh", "left", "thigh"),
    ("Left Shoulder", "left", "shoulder"),
    ("LEFT SHOULDER", "left", "shoulder"),
    ("lfemur", "left", "femur"),
    ("rhipjoint", "right", "hipjoint"),
    ("RHipJoint", "right", "hipjoint"),
    ("lowerback", None, "lowerback"),
    ("lowerneck", None, "lowerneck"),
    ("root", None, "root"),
    ("Hips", None, "hips"),
    ("Bip01 L Thigh", "left", "thigh"),
    ("leftforearm", "left", "forearm"),
    ("Spine1", None, "spine1"),
])
def test_split_name(name, side, core):
    parts = split_name(name)
    assert (parts.side, parts.core) == (side, core)


# ---------------------------------------------------------------------------------------------
# Synthetic conventions (run without the data)

CMU_BVH = {"pelvis": "Hips", "spine_base": "LowerBack", "spine2": "Spine", "chest": "Spine1",
           "neck_base": "Neck", "neck2": "Neck1", "head": "Head", "head_top": "Head_end",
           **sided({"hipdrop": "LHipJoint", "hip": "LeftUpLeg", "knee": "LeftLeg",
                    "ankle": "LeftFoot", "toe": "LeftToeBase", "toe_tip": "LeftToeBase_end",
                    "clavicle": "LeftShoulder", "shoulder": "LeftArm", "elbow": "LeftForeArm",
                    "wrist": "LeftHand", "hand": "LeftFingerBase",
                    "hand_end": "LeftFingerBase_end"})}
CMU_ASF = {"pelvis": "root", "spine_base": "lowerback", "spine2": "upperback", "chest": "thorax",
           "neck_base": "lowerneck", "neck2": "upperneck", "head": "head", "head_top": "head_end",
           "left_hipdrop": "lhipjoint", "left_hip": "lfemur", "left_knee": "ltibia",
           "left_ankle": "lfoot", "left_toe": "ltoes", "left_toe_tip": "ltoes_end",
           "left_clavicle": "lclavicle", "left_shoulder": "lhumerus", "left_elbow": "lradius",
           "left_wrist": "lwrist", "left_hand": "lhand", "left_hand_end": "lhand_end",
           "right_hipdrop": "rhipjoint", "right_hip": "rfemur", "right_knee": "rtibia",
           "right_ankle": "rfoot", "right_toe": "rtoes", "right_toe_tip": "rtoes_end",
           "right_clavicle": "rclavicle", "right_shoulder": "rhumerus", "right_elbow": "rradius",
           "right_wrist": "rwrist", "right_hand": "rhand", "right_hand_end": "rhand_end"}
BOXING = {"pelvis": "Hips", "spine_base": "Ab", "chest": "Chest", "neck_base": "Neck",
          "head": "Head", "head_top": "Head_end",
          **sided({"hip": "LeftHip", "knee": "LeftKnee", "ankle": "LeftAnkle", "toe": "LeftToes",
                   "toe_tip": "LeftToes_end", "clavicle": "LeftCollar", "shoulder": "LeftShoulder",
                   "elbow": "LeftElbow", "wrist": "LeftWrist", "hand_end": "LeftWrist_end"})}
BANDAI = {"pelvis": "Hips", "spine_base": "Spine", "chest": "Chest", "neck_base": "Neck",
          "head": "Head", "head_top": "Head_end",
          **sided({"hip": "UpperLeg_L", "knee": "LowerLeg_L", "ankle": "Foot_L", "toe": "Toes_L",
                   "toe_tip": "Toes_L_end", "clavicle": "Shoulder_L", "shoulder": "UpperArm_L",
                   "elbow": "LowerArm_L", "wrist": "Hand_L", "hand_end": "Hand_L_end"})}


def mixamo(ns: str) -> tuple[dict[str, str], list]:
    naming = {"pelvis": f"{ns}Hips", "spine_base": f"{ns}Spine", "spine2": f"{ns}Spine1",
              "chest": f"{ns}Spine2", "neck_base": f"{ns}Neck", "head": f"{ns}Head",
              "head_top": f"{ns}HeadTop_End",
              **{k: ns + v for k, v in sided({"hip": "LeftUpLeg", "knee": "LeftLeg",
                                              "ankle": "LeftFoot", "toe": "LeftToeBase",
                                              "toe_tip": "LeftToe_End", "clavicle": "LeftShoulder",
                                              "shoulder": "LeftArm", "elbow": "LeftForeArm",
                                              "wrist": "LeftHand"}).items()}}
    extra = []
    for side, sign in (("Left", 1), ("Right", -1)):
        for finger, z in (("Thumb", 0.03), ("Index", 0.02), ("Middle", 0.0), ("Ring", -0.02)):
            extra.append((f"{ns}{side}Hand{finger}1", f"{ns}{side}Hand", (sign * 0.09, 0, z), False))
            extra.append((f"{ns}{side}Hand{finger}1_end", f"{ns}{side}Hand{finger}1",
                          (sign * 0.04, 0, 0), True))
    return naming, extra


@pytest.mark.parametrize("naming, changes", [
    (CMU_BVH, {}),
    (CMU_ASF, {}),
    (BOXING, {"left_hand": "LeftWrist_end", "right_hand": "RightWrist_end"}),
    (BANDAI, {"left_hand": "Hand_L_end", "right_hand": "Hand_R_end"}),
], ids=["cmu-bvh", "cmu-asf", "boxing", "bandai"])
def test_synthetic_real_conventions(naming, changes):
    assert mapped(humanoid(naming)) == expected(naming, **changes)


@pytest.mark.parametrize("ns", ["mixamorig:", "Character1:", ""])
def test_mixamo_with_any_namespace(ns):
    naming, extra = mixamo(ns)
    bm = find_body_map(humanoid(naming, extra))
    assert {p: bm.name(p) for p in CANONICAL_POINTS} == expected(
        naming, left_hand=f"{ns}LeftHandMiddle1", right_hand=f"{ns}RightHandMiddle1")
    assert bm.name("head_top") == f"{ns}HeadTop_End"
    assert bm.name("left_toe_tip") == f"{ns}LeftToe_End"


def test_l_femur_style():
    naming = {"pelvis": "Pelvis", "spine_base": "Spine", "chest": "Thorax", "neck_base": "Neck",
              "head": "Head",
              **sided({"hip": "L_Femur", "knee": "L_Tibia", "ankle": "L_Foot", "toe": "L_Toe",
                       "clavicle": "L_Clavicle", "shoulder": "L_Humerus", "elbow": "L_Radius",
                       "wrist": "L_Wrist", "hand": "L_Hand"})}
    assert mapped(humanoid(naming)) == expected(naming)


def test_thigh_l_style_with_twist_bones_and_fingers():
    naming = {"pelvis": "pelvis", "spine_base": "spine_01", "spine2": "spine_02",
              "chest": "spine_03", "neck_base": "neck_01", "head": "head",
              **sided({"hip": "thigh_l", "knee": "calf_l", "ankle": "foot_l", "toe": "ball_l",
                       "clavicle": "clavicle_l", "shoulder": "upperarm_l", "elbow": "lowerarm_l",
                       "wrist": "hand_l"})}
    extra = []
    for s, sign in (("l", 1), ("r", -1)):
        extra += [(f"upperarm_twist_01_{s}", f"upperarm_{s}", (sign * 0.1, 0, 0), False),
                  (f"thigh_twist_01_{s}", f"thigh_{s}", (0, -0.2, 0), False),
                  (f"index_01_{s}", f"hand_{s}", (sign * 0.09, 0, 0.02), False),
                  (f"middle_01_{s}", f"hand_{s}", (sign * 0.09, 0, 0), False)]
    assert mapped(humanoid(naming, extra)) == expected(naming, left_hand="middle_01_l",
                                                       right_hand="middle_01_r")


def test_titlecase_suffix_style():
    naming = {"pelvis": "Hips", "spine_base": "Spine", "chest": "Chest", "neck_base": "Neck",
              "head": "Head",
              **sided({"hip": "Thigh_L", "knee": "Shin_L", "ankle": "Foot_L", "toe": "Toe_L",
                       "clavicle": "Clavicle_L", "shoulder": "UpperArm_L", "elbow": "ForeArm_L",
                       "wrist": "Hand_L", "hand_end": "Hand_L_end"})}
    assert mapped(humanoid(naming)) == expected(naming, left_hand="Hand_L_end",
                                                right_hand="Hand_R_end")


def test_lthigh_poser_style():
    naming = {"pelvis": "hip", "spine_base": "abdomen", "chest": "chest", "neck_base": "neck",
              "head": "head",
              **sided({"hip": "LThigh", "knee": "LShin", "ankle": "LFoot", "toe": "LToe",
                       "clavicle": "lCollar", "shoulder": "lShldr", "elbow": "lForeArm",
                       "wrist": "lHand", "hand_end": "lHand_end"})}
    assert mapped(humanoid(naming)) == expected(naming, left_hand="lHand_end",
                                                right_hand="rHand_end")


@pytest.mark.parametrize("upper", [False, True])
def test_spaced_names_without_clavicles(upper):
    naming = {"pelvis": "Hips", "spine_base": "Spine", "chest": "Chest", "neck_base": "Neck",
              "head": "Head",
              **sided({"hip": "Left Hip", "knee": "Left Knee", "ankle": "Left Ankle",
                       "toe": "Left Toe", "shoulder": "Left Shoulder", "elbow": "Left Elbow",
                       "wrist": "Left Wrist", "hand_end": "Left Wrist_end"})}
    if upper:
        naming = {k: v.upper() for k, v in naming.items()}
    bm = find_body_map(humanoid(naming))
    want = expected(naming, left_hand=naming["left_hand_end"], right_hand=naming["right_hand_end"],
                    left_clavicle=naming["chest"], right_clavicle=naming["chest"])
    assert {p: bm.name(p) for p in CANONICAL_POINTS} == want
    assert any("no clavicle joint" in n for n in bm.notes)


def test_body_map_api():
    sk = humanoid(CMU_BVH)
    bm = find_body_map(sk)
    assert isinstance(bm, BodyMap)
    assert bm["left_wrist"] == sk.index("LeftHand")
    assert bm.name("left_wrist") == "LeftHand"
    assert "head_top" in bm and bm.name("head_top") == "Head_end"
    assert list(bm.joints) == list(CANONICAL_POINTS)
    assert set(bm.extras) <= set(EXTRA_POINTS)
    d = bm.as_dict()
    assert list(d)[:len(CANONICAL_POINTS)] == list(CANONICAL_POINTS)
    assert d["head_top"] == "Head_end"
    with pytest.raises(TypeError):
        bm.joints["pelvis"] = 3  # read-only
    assert bm == find_body_map(sk)


def test_zero_length_head_end_is_no_head_top():
    sk = humanoid(BANDAI)
    offsets = sk.offsets.copy()
    offsets[sk.index("Head_end")] = 0.0
    sk = Skeleton(sk.names, sk.parents, offsets, sk.channels, sk.end_site, sk.units, sk.scale_to_m)
    assert "head_top" not in find_body_map(sk)


def test_joint_path_and_length():
    sk = humanoid(CMU_BVH)
    path = joint_path(sk, sk.index("LeftHand"), sk.index("RightHand"))
    assert set(sk.names[j] for j in path) == {"LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
                                              "RightShoulder", "RightArm", "RightForeArm",
                                              "RightHand"}
    clav = np.hypot(0.02, 0.18)
    assert path_length(sk, sk.index("LeftHand"), sk.index("RightHand")) == pytest.approx(
        2 * (clav + 0.15 + 0.30 + 0.25))
    assert joint_path(sk, 3, 3) == []


# ---------------------------------------------------------------------------------------------
# Unknown skeletons


def test_unknown_skeleton_lists_every_missing_point_and_the_joints():
    rows = [("a", None, (0, 1, 0), False), ("b", "a", (0, 0.5, 0), False),
            ("c", "b", (0.2, 0, 0), False), ("d", "a", (0.1, -0.5, 0), False),
            ("d_end", "d", (0, -0.4, 0), True)]
    with pytest.raises(BodyMapError) as err:
        find_body_map(build(rows, "blob"))
    assert err.value.missing == list(CANONICAL_POINTS)
    msg = str(err.value)
    for point in CANONICAL_POINTS:
        assert point in msg
    assert "joints: a, b, c, d, d_end" in msg and "'blob'" in msg


def test_partly_unknown_skeleton_lists_only_what_is_missing():
    naming, extra = mixamo("mixamorig:")
    for role in ("clavicle", "shoulder", "elbow", "wrist"):
        naming[f"left_{role}"] = f"bone_{role[:2]}"
    extra = [e for e in extra if "LeftHand" not in e[0]]
    with pytest.raises(BodyMapError) as err:
        find_body_map(humanoid(naming, extra))
    assert err.value.missing == ["left_clavicle", "left_shoulder", "left_elbow", "left_wrist",
                                 "left_hand"]


# ---------------------------------------------------------------------------------------------
# Overrides


def write(tmp_path: Path, text: str, name: str = "override.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_override_file_maps_an_unknown_skeleton(tmp_path):
    naming = {role: f"j{i}" for i, (role, _, _) in enumerate(TEMPLATE)}
    sk = humanoid(naming)
    lines = ["# my character", "[body_map]"] + [f'{p} = "{naming[p]}"' for p in CANONICAL_POINTS]
    lines.append(f'head_top = "{naming["head_top"]}"')
    path = write(tmp_path, "\n".join(lines))
    assert load_body_map_override(path) == {**expected(naming), "head_top": naming["head_top"]}
    bm = find_body_map(sk, path)
    assert {p: bm.name(p) for p in CANONICAL_POINTS} == expected(naming)
    assert bm.name("head_top") == naming["head_top"]


def test_override_entries_win_and_the_rest_is_found(tmp_path):
    naming, extra = mixamo("mixamorig:")
    sk = humanoid(naming, extra)
    path = write(tmp_path, '[body_map]\nchest = "mixamorig:Spine1"\nleft_hand = "mixamorig:lefthandindex1"\n')
    got = mapped(sk, path)
    assert got["chest"] == "mixamorig:Spine1"
    assert got["left_hand"] == "mixamorig:LeftHandIndex1"  # case-insensitive joint name
    assert got["right_hand"] == "mixamorig:RightHandMiddle1"
    assert got["spine_base"] == "mixamorig:Spine"
    # as a mapping, without a file
    assert mapped(sk, {"chest": "mixamorig:Spine1"})["chest"] == "mixamorig:Spine1"


def test_override_completes_a_partly_unknown_skeleton():
    naming, extra = mixamo("mixamorig:")
    for role in ("clavicle", "shoulder", "elbow", "wrist"):
        naming[f"left_{role}"] = f"bone_{role[:2]}"
    extra = [e for e in extra if "LeftHand" not in e[0]]
    sk = humanoid(naming, extra)
    fix = {"left_clavicle": "bone_cl", "left_shoulder": "bone_sh", "left_elbow": "bone_el",
           "left_wrist": "bone_wr", "left_hand": "bone_wr"}
    assert {k: v for k, v in mapped(sk, fix).items() if k in fix} == fix


@pytest.mark.parametrize("text, key, words", [
    ('[body_map]\nleft_wirst = "Hips"\n', "left_wirst", ["unknown canonical point", "left_wrist"]),
    ('[body_map]\nleft_wrist = "LeftPaw"\n', "left_wrist", ["no joint named 'LeftPaw'", "LeftHand"]),
    ('[body_map]\nleft_wrist = 3\n', "left_wrist", ["joint name string"]),
    ('[body_map]\nleft_wrist = "Left\n', None, ["not valid TOML", "line"]),
    ('[bodymap]\nleft_wrist = "LeftHand"\n', None, ["no [body_map] table"]),
])
def test_override_errors_name_file_and_key(tmp_path, text, key, words):
    path = write(tmp_path, text)
    sk = humanoid(CMU_BVH)
    with pytest.raises(BodyMapOverrideError) as err:
        find_body_map(sk, path)
    msg = str(err.value)
    assert str(path) in msg and err.value.file == str(path)
    assert err.value.key == key
    if key:
        assert f"[body_map] {key}" in msg
    for w in words:
        assert w in msg
    assert isinstance(err.value, BodyMapError)


def test_override_file_errors_without_skeleton(tmp_path):
    with pytest.raises(BodyMapOverrideError, match="cannot read file"):
        load_body_map_override(tmp_path / "missing.toml")
    path = write(tmp_path, '[body_map]\nnose = "Head"\n')
    with pytest.raises(BodyMapOverrideError, match=r"override\.toml: \[body_map\] nose: unknown"):
        load_body_map_override(path)
    # joint names are only checked once a skeleton is given
    assert load_body_map_override(write(tmp_path, '[body_map]\nhead = "Nope"\n')) == {"head": "Nope"}


def test_override_mapping_errors_name_the_key():
    with pytest.raises(BodyMapOverrideError, match=r"\[body_map\] head: no joint named 'Kopf'"):
        find_body_map(humanoid(CMU_BVH), {"head": "Kopf"})


# ---------------------------------------------------------------------------------------------
# The real skeletons

REAL_CMU_BVH = {
    "pelvis": "Hips", "spine_base": "LowerBack", "chest": "Spine1", "neck_base": "Neck",
    "head": "Head", "left_clavicle": "LeftShoulder", "left_shoulder": "LeftArm",
    "left_elbow": "LeftForeArm", "left_wrist": "LeftHand", "left_hand": "LeftFingerBase",
    "left_hip": "LeftUpLeg", "left_knee": "LeftLeg", "left_ankle": "LeftFoot",
    "left_toe": "LeftToeBase", "right_clavicle": "RightShoulder", "right_shoulder": "RightArm",
    "right_elbow": "RightForeArm", "right_wrist": "RightHand", "right_hand": "RightFingerBase",
    "right_hip": "RightUpLeg", "right_knee": "RightLeg", "right_ankle": "RightFoot",
    "right_toe": "RightToeBase", "head_top": "Head_end", "left_toe_tip": "LeftToeBase_end",
    "right_toe_tip": "RightToeBase_end"}
REAL_CMU_ASF = {
    "pelvis": "root", "spine_base": "lowerback", "chest": "thorax", "neck_base": "lowerneck",
    "head": "head", "left_clavicle": "lclavicle", "left_shoulder": "lhumerus",
    "left_elbow": "lradius", "left_wrist": "lwrist", "left_hand": "lhand", "left_hip": "lfemur",
    "left_knee": "ltibia", "left_ankle": "lfoot", "left_toe": "ltoes",
    "right_clavicle": "rclavicle", "right_shoulder": "rhumerus", "right_elbow": "rradius",
    "right_wrist": "rwrist", "right_hand": "rhand", "right_hip": "rfemur", "right_knee": "rtibia",
    "right_ankle": "rfoot", "right_toe": "rtoes", "head_top": "head_end",
    "left_toe_tip": "ltoes_end", "right_toe_tip": "rtoes_end"}
REAL_BANDAI = {
    "pelvis": "Hips", "spine_base": "Spine", "chest": "Chest", "neck_base": "Neck", "head": "Head",
    "left_clavicle": "Shoulder_L", "left_shoulder": "UpperArm_L", "left_elbow": "LowerArm_L",
    "left_wrist": "Hand_L", "left_hand": "Hand_L_end", "left_hip": "UpperLeg_L",
    "left_knee": "LowerLeg_L", "left_ankle": "Foot_L", "left_toe": "Toes_L",
    "right_clavicle": "Shoulder_R", "right_shoulder": "UpperArm_R", "right_elbow": "LowerArm_R",
    "right_wrist": "Hand_R", "right_hand": "Hand_R_end", "right_hip": "UpperLeg_R",
    "right_knee": "LowerLeg_R", "right_ankle": "Foot_R", "right_toe": "Toes_R"}
REAL_BOXING = {
    "pelvis": "Hips", "spine_base": "Ab", "chest": "Chest", "neck_base": "Neck", "head": "Head",
    "left_clavicle": "LeftCollar", "left_shoulder": "LeftShoulder", "left_elbow": "LeftElbow",
    "left_wrist": "LeftWrist", "left_hand": "LeftWrist_end", "left_hip": "LeftHip",
    "left_knee": "LeftKnee", "left_ankle": "LeftAnkle", "left_toe": "LeftToes",
    "right_clavicle": "RightCollar", "right_shoulder": "RightShoulder",
    "right_elbow": "RightElbow", "right_wrist": "RightWrist", "right_hand": "RightWrist_end",
    "right_hip": "RightHip", "right_knee": "RightKnee", "right_ankle": "RightAnkle",
    "right_toe": "RightToes", "head_top": "Head_end", "left_toe_tip": "LeftToes_end",
    "right_toe_tip": "RightToes_end"}

CMU_BVH_FILES = ["13_17", "13_18", "135_02", "135_03", "135_04", "135_05", "135_06", "135_07",
                 "135_08", "135_09", "135_10", "135_11"]
ASF_FILES = ["cmu-mocap/asf_amc/13.asf", "cmu-mocap/asf_amc/135.asf"] + [
    f"hdm05/asf_amc/HDM_{a}.asf" for a in ("bd", "bk", "dg", "mm", "tr")]
BANDAI_FILES = ["dataset-1_kick_normal_001", "dataset-1_punch_normal_001",
                "dataset-1_punch_normal_002"]


def bvh_skeleton(path: Path) -> Skeleton:
    from vrfighter.motion.bvh import read_bvh
    if not path.is_file():
        pytest.skip(f"{path} not present")
    return read_bvh(path).skeleton


def asf_skeleton(path: Path) -> Skeleton:
    asf_amc = pytest.importorskip("vrfighter.motion.asf_amc")
    if not path.is_file():
        pytest.skip(f"{path} not present")
    return asf_amc.read_asf(path)


@pytest.mark.parametrize("take", CMU_BVH_FILES)
def test_real_cmu_bvh(mocap_dir, take):
    sk = bvh_skeleton(mocap_dir / "cmu-mocap" / "bvh" / f"{take}.bvh")
    assert find_body_map(sk).as_dict() == REAL_CMU_BVH


@pytest.mark.parametrize("rel", ASF_FILES)
def test_real_cmu_style_asf(mocap_dir, rel):
    assert find_body_map(asf_skeleton(mocap_dir / rel)).as_dict() == REAL_CMU_ASF


@pytest.mark.parametrize("take", BANDAI_FILES)
def test_real_bandai(mocap_dir, take):
    sk = bvh_skeleton(mocap_dir / "bandai-namco-research-motiondataset" / f"{take}.bvh")
    bm = find_body_map(sk)
    assert bm.as_dict() == REAL_BANDAI  # zero-length Head_end: no head_top
    assert any("zero length" in n for n in bm.notes)


def test_real_boxing_toes(mocap_dir):
    sk = bvh_skeleton(mocap_dir / "assimp-boxing-toes" / "Boxing_Toes.bvh")
    assert find_body_map(sk).as_dict() == REAL_BOXING


@pytest.mark.parametrize("subject, take", [("13", "13_17"), ("135", "135_09")])
def test_cmu_asf_and_bvh_points_coincide(mocap_dir, subject, take):
    """The BVH files were converted from the ASF: every body point sits at the same rest place."""
    asf = asf_skeleton(mocap_dir / "cmu-mocap" / "asf_amc" / f"{subject}.asf")
    bvh = bvh_skeleton(mocap_dir / "cmu-mocap" / "bvh" / f"{take}.bvh")
    ma, mb = find_body_map(asf), find_body_map(bvh)
    pa, pb = asf.rest_positions() * asf.scale_to_m, bvh.rest_positions() * bvh.scale_to_m
    for point in list(CANONICAL_POINTS) + list(ma.extras):
        np.testing.assert_allclose(pa[ma[point]], pb[mb[point]], atol=2e-4, err_msg=point)


def test_cmu_asf_and_bvh_points_coincide_in_motion(mocap_dir):
    """Same body points on the same frames of 135_04 read as ASF/AMC and as BVH (metres)."""
    asf_amc = pytest.importorskip("vrfighter.motion.asf_amc")
    from vrfighter.motion.bvh import read_bvh
    from vrfighter.motion.fk import forward_kinematics
    amc = mocap_dir / "cmu-mocap" / "asf_amc" / "135_04.amc"
    ma = asf_amc.load_asf_amc(amc, mocap_dir / "cmu-mocap" / "asf_amc" / "135.asf")
    mb = read_bvh(mocap_dir / "cmu-mocap" / "bvh" / "135_04.bvh")
    frames = np.arange(0, min(ma.n_frames, mb.n_frames), 97)
    pa = forward_kinematics(ma)[0][frames]
    pb = forward_kinematics(mb)[0][frames]
    ba, bb = find_body_map(ma.skeleton), find_body_map(mb.skeleton)
    for point in CANONICAL_POINTS:
        np.testing.assert_allclose(pa[:, ba[point]], pb[:, bb[point]], atol=1e-4, err_msg=point)
