"""ASF/AMC reading: the real CMU and HDM05 files, agreement with the BVH conversions, synthetic
skeletons checked against an independent formula (scipy), and malformed input."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vrfighter.motion import asf_amc
from vrfighter.motion.asf_amc import (AsfSkeleton, fps_from_name, load_asf_amc, parse_amc, parse_asf, read_amc,
                            read_asf)
from vrfighter.motion.errors import MotionFormatError
from vrfighter.motion.fk import forward_kinematics

CMU_TO_M = 0.0254 / 0.45


@pytest.fixture(scope="session")
def data_dir(mocap_dir) -> Path:
    """The real data (see conftest.mocap_dir; skips when absent)."""
    return mocap_dir


CMU_TAKES = ["13_17", "13_18"] + [f"135_{n:02d}" for n in range(2, 12)]
HDM05_ACTORS = {"bd": range(1, 7), "bk": range(7, 13), "dg": range(13, 19), "mm": range(19, 25),
                "tr": range(25, 30)}
HDM05_TAKES = [(actor, f"HDM_{actor}_kickLFront1Reps_{i:03d}_120") for actor, r in HDM05_ACTORS.items()
               for i in r]
PAIRS = ([(f"cmu-mocap/asf_amc/{t}.amc", f"cmu-mocap/asf_amc/{t.split('_')[0]}.asf") for t in CMU_TAKES]
         + [(f"hdm05/asf_amc/{t}.amc", f"hdm05/asf_amc/HDM_{a}.asf") for a, t in HDM05_TAKES])

# ASF bone -> BVH joint, from the CMU README (left side; the right side follows by symmetry).
_LEFT_NAMES = {"root": "Hips", "lhipjoint": "LHipJoint", "lfemur": "LeftUpLeg", "ltibia": "LeftLeg",
               "lfoot": "LeftFoot", "ltoes": "LeftToeBase", "lowerback": "LowerBack", "upperback": "Spine",
               "thorax": "Spine1", "lowerneck": "Neck", "upperneck": "Neck1", "head": "Head",
               "lclavicle": "LeftShoulder", "lhumerus": "LeftArm", "lradius": "LeftForeArm",
               "lwrist": "LeftHand", "lhand": "LeftFingerBase", "lfingers": "LeftHandIndex1",
               "lthumb": "LThumb"}


def asf_to_bvh_names() -> dict[str, str]:
    """ASF joint name -> BVH joint name, End Sites included (``ltoes_end`` -> ``LeftToeBase_end``)."""
    names = {}
    for asf, bvh in _LEFT_NAMES.items():
        names[asf] = bvh
        if asf.startswith("l") and asf not in ("lowerback", "lowerneck"):
            names["r" + asf[1:]] = bvh.replace("Left", "Right").replace("LHip", "RHip").replace("LThumb", "RThumb")
    names.update({f"{a}_end": f"{b}_end" for a, b in list(names.items())})
    return names


def asf_bone_lengths(text: str) -> dict[str, float]:
    """Bone name -> length, read from ASF text with a plain regex (independent of the reader)."""
    blocks = re.findall(r"begin(.*?)end", text.split(":bonedata")[1].split(":hierarchy")[0], re.S)
    return {re.search(r"name\s+(\S+)", b).group(1): float(re.search(r"length\s+(\S+)", b).group(1))
            for b in blocks}


# --------------------------------------------------------------------------------------------
# 1. every real pair loads; FK keeps the ASF bone lengths


def test_data_folder_holds_exactly_the_listed_pairs(data_dir):
    found = {str(p.relative_to(data_dir)) for p in data_dir.glob("*/asf_amc/*.amc")}
    assert found == {amc for amc, _ in PAIRS}


@pytest.mark.parametrize("amc, asf", PAIRS, ids=[Path(a).stem for a, _ in PAIRS])
def test_real_pair_loads_and_keeps_bone_lengths(data_dir, amc, asf):
    motion = load_asf_amc(data_dir / amc, data_dir / asf)
    skeleton = motion.skeleton
    assert motion.n_frames > 100 and motion.fps == 120.0
    assert skeleton.units == "cmu" and skeleton.scale_to_m == pytest.approx(0.056444, abs=1e-6)
    assert skeleton.n_joints == 38 and sum(skeleton.end_site) == 7
    rot = motion.rotations
    assert np.allclose(rot @ np.swapaxes(rot, -1, -2), np.eye(3), atol=1e-12)

    lengths = asf_bone_lengths((data_dir / asf).read_text(encoding="latin-1"))
    assert len(lengths) == 30
    frames = np.unique(np.r_[np.arange(0, motion.n_frames, 25), motion.n_frames - 1])
    positions, _ = forward_kinematics(motion, metres=False)
    positions = positions[frames]
    for j in range(1, skeleton.n_joints):
        parent = skeleton.parents[j]
        if parent == 0:  # children of root start at the root
            assert np.allclose(positions[:, j], positions[:, 0], atol=1e-9)
            continue
        measured = np.linalg.norm(positions[:, j] - positions[:, parent], axis=-1)
        assert np.abs(measured - lengths[skeleton.names[parent]]).max() < 1e-6, skeleton.names[j]


def test_hdm05_header_bytes_are_not_utf8_but_load(data_dir):
    amc = data_dir / "hdm05/asf_amc/HDM_bd_kickLFront1Reps_001_120.amc"
    with pytest.raises(UnicodeDecodeError):
        amc.read_bytes().decode("utf-8")
    motion = read_amc(amc, read_asf(data_dir / "hdm05/asf_amc/HDM_bd.asf"))
    assert motion.n_frames == 161
    assert "fps 120 from the file name" in motion.notes


def test_skeleton_layout_of_cmu_135(data_dir):
    skeleton = read_asf(data_dir / "cmu-mocap/asf_amc/135.asf")
    assert isinstance(skeleton, AsfSkeleton)
    assert skeleton.names[:7] == ("root", "lhipjoint", "lfemur", "ltibia", "lfoot", "ltoes", "ltoes_end")
    assert skeleton.channels[0] == ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
    assert skeleton.channels[skeleton.index("lhipjoint")] == ()
    assert skeleton.channels[skeleton.index("lfoot")] == ("Xrotation", "Zrotation")
    assert skeleton.end_site[skeleton.index("head_end")] and not skeleton.channels[skeleton.index("head_end")]
    # lfemur starts at the end of lhipjoint: direction 0.710188 -0.616876 0.339259, length 2.5669
    expected = np.array([0.710188, -0.616876, 0.339259]) * 2.5669
    assert np.allclose(skeleton.offsets[skeleton.index("lfemur")], expected, atol=1e-5)
    assert np.allclose(skeleton.offsets[skeleton.index("ltoes_end")], [0, 0, 1.09427], atol=1e-9)
    assert skeleton.name == "135"


# --------------------------------------------------------------------------------------------
# 2. the key check: FK of ASF/AMC equals FK of the BVH conversion of the same take


@pytest.mark.parametrize("take", CMU_TAKES)
def test_fk_matches_bvh_conversion(data_dir, take):
    bvh = pytest.importorskip("vrfighter.motion.bvh", reason="motion.bvh (read_bvh) is not there yet")
    bvh_path = data_dir / "cmu-mocap/bvh" / f"{take}.bvh"
    asf_motion = load_asf_amc(data_dir / f"cmu-mocap/asf_amc/{take}.amc",
                              data_dir / f"cmu-mocap/asf_amc/{take.split('_')[0]}.asf")
    bvh_motion = bvh.read_bvh(bvh_path)
    assert bvh_motion.n_frames == asf_motion.n_frames
    names = asf_to_bvh_names()
    columns = [bvh_motion.skeleton.index(names[n]) for n in asf_motion.skeleton.names]
    assert sorted(columns) == list(range(bvh_motion.skeleton.n_joints))  # a one-to-one joint map
    ours, _ = forward_kinematics(asf_motion, metres=False)
    theirs, _ = forward_kinematics(bvh_motion, metres=False)
    error_m = np.linalg.norm(ours - theirs[:, columns], axis=-1) * CMU_TO_M
    assert error_m.max() < 1e-3, f"max {error_m.max():.2e} m at joint {asf_motion.skeleton.names[error_m.max(0).argmax()]}"


# --------------------------------------------------------------------------------------------
# synthetic skeleton: the maths written out against scipy

SYN_ASF = """# synthetic skeleton for tests
:version 1.10
:name synthetic
:units
  mass 1.0
  length 0.45
  angle deg
:documentation
  three bones, tilted axes
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name hip
     direction 0 1 0
     length 2
     axis 0 0 30 XYZ
     dof rx ry rz
     limits (-180.0 180.0)
            (-180.0 180.0)
            (-180.0 180.0)
  end
  begin
     id 2
     name knee
     direction 1 0 0
     length 3
     axis 10 20 30 XYZ
     dof rx rz
  end
  begin
     id 3
     name arm
     direction 0 0 1
     length 1.5
     axis 0 0 0 XYZ
  end
:hierarchy
  begin
    root hip arm
    hip knee
  end
"""

SYN_AMC = """#!OML:ASF synthetic.asf
:FULLY-SPECIFIED
:DEGREES
1
root 1 2 3 10 20 30
hip 5 -10 15
knee 30 -40
2
root 1.5 2.5 3.5 11 21 31
hip 6 -11 16
knee 45 -41
3
root 0.25 -2 4 400 -685 12.5
hip 7 -12 17
knee 50 -42
"""

SYN_VALUES = {  # frame -> bone -> values, as in SYN_AMC
    0: {"root": [1, 2, 3, 10, 20, 30], "hip": [5, -10, 15], "knee": [30, -40]},
    1: {"root": [1.5, 2.5, 3.5, 11, 21, 31], "hip": [6, -11, 16], "knee": [45, -41]},
    2: {"root": [0.25, -2, 4, 400, -685, 12.5], "hip": [7, -12, 17], "knee": [50, -42]},
}


def scipy_local(axis_xyz_deg, dof_letters, dof_deg):
    """C M C^T with scipy: lower-case (extrinsic) sequences apply the first letter first."""
    c = Rotation.from_euler("xyz", axis_xyz_deg, degrees=True)
    m = Rotation.from_euler(dof_letters, dof_deg, degrees=True)
    return (c * m * c.inv()).as_matrix()


def test_synthetic_skeleton_layout():
    skeleton = parse_asf(SYN_ASF, "synthetic.asf")
    assert skeleton.names == ("root", "hip", "knee", "knee_end", "arm", "arm_end")
    assert list(skeleton.parents) == [-1, 0, 1, 2, 0, 4]
    assert np.allclose(skeleton.offsets, [[0, 0, 0], [0, 0, 0], [0, 2, 0], [3, 0, 0], [0, 0, 0], [0, 0, 1.5]])
    assert skeleton.channels[2] == ("Xrotation", "Zrotation") and skeleton.channels[4] == ()
    assert skeleton.end_site == (False, False, False, True, False, True)
    assert skeleton.name == "synthetic"


def test_synthetic_rotations_match_scipy():
    motion = parse_amc(SYN_AMC, parse_asf(SYN_ASF, "synthetic.asf"), "synthetic.amc")
    assert motion.n_frames == 3 and motion.fps == 120.0
    for f, bones in SYN_VALUES.items():
        root = bones["root"]
        assert np.allclose(motion.translations[f, 0], root[:3])
        assert np.allclose(motion.rotations[f, 0], scipy_local([0, 0, 0], "xyz", root[3:]), atol=1e-12)
        assert np.allclose(motion.rotations[f, 1], scipy_local([0, 0, 30], "xyz", bones["hip"]), atol=1e-12)
        assert np.allclose(motion.rotations[f, 2], scipy_local([10, 20, 30], "xz", bones["knee"]), atol=1e-12)
        for j in (3, 4, 5):  # End Sites and the dof-less arm
            assert np.array_equal(motion.rotations[f, j], np.eye(3))
        assert np.array_equal(motion.translations[f, 1:], motion.skeleton.offsets[1:])


def test_root_position_and_orientation_presets():
    asf = SYN_ASF.replace("position 0 0 0", "position 1 2 3").replace(
        "orientation 0 0 0", "orientation 0 90 0")
    motion = parse_amc(SYN_AMC, parse_asf(asf, "s.asf"), "s.amc")
    assert np.allclose(motion.translations[0, 0], [2, 4, 6])  # position + TX TY TZ
    assert np.allclose(motion.rotations[0, 0], scipy_local([0, 90, 0], "xyz", [10, 20, 30]), atol=1e-12)


def test_bone_translation_dofs_move_the_bone_start_in_its_axis_frame():
    asf = SYN_ASF.replace("dof rx rz", "dof tx ty tz rx rz")
    amc = (SYN_AMC.replace("knee 30 -40", "knee 1 2 3 30 -40").replace("knee 45 -41", "knee 0 0 0 45 -41")
           .replace("knee 50 -42", "knee 0 0 0 50 -42"))
    skeleton = parse_asf(asf, "s.asf")
    assert skeleton.channels[2] == ("Xposition", "Yposition", "Zposition", "Xrotation", "Zrotation")
    motion = parse_amc(amc, skeleton, "s.amc")
    c = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    assert np.allclose(motion.translations[0, 2], [0, 2, 0] + c @ [1, 2, 3])
    assert np.allclose(motion.translations[1, 2], [0, 2, 0])
    assert np.allclose(motion.rotations[0, 2], scipy_local([10, 20, 30], "xz", [30, -40]), atol=1e-12)


def test_bones_absent_from_a_frame_get_zero():
    amc = SYN_AMC.replace("hip 6 -11 16\n", "")
    motion = parse_amc(amc, parse_asf(SYN_ASF, "s.asf"), "s.amc")
    assert np.allclose(motion.rotations[1, 1], scipy_local([0, 0, 30], "xyz", [0, 0, 0]), atol=1e-12)
    assert np.allclose(motion.rotations[1, 2], scipy_local([10, 20, 30], "xz", [45, -41]), atol=1e-12)


def test_bones_in_another_order_per_frame():
    amc = SYN_AMC.replace("hip 6 -11 16\nknee 45 -41\n", "knee 45 -41\nhip 6 -11 16\n")
    skeleton = parse_asf(SYN_ASF, "s.asf")
    a = parse_amc(amc, skeleton, "s.amc")
    b = parse_amc(SYN_AMC, skeleton, "s.amc")
    assert np.array_equal(a.rotations, b.rotations) and np.array_equal(a.translations, b.translations)


def test_amc_needs_the_asf_skeleton():
    plain = parse_asf(SYN_ASF, "s.asf").with_scale(1.0, "m")
    with pytest.raises(TypeError):
        parse_amc(SYN_AMC, plain, "s.amc")


def test_fps():
    skeleton = parse_asf(SYN_ASF, "s.asf")
    assert parse_amc(SYN_AMC, skeleton, "HDM_bd_kickLFront1Reps_001_60.amc").fps == 60.0
    assert parse_amc(SYN_AMC, skeleton, "135_02.amc").fps == 120.0
    assert parse_amc(SYN_AMC, skeleton, "HDM_x_y_001_120.amc", fps=30).fps == 30.0
    assert fps_from_name("HDM_tr_kickLFront1Reps_029_120.amc") == 120.0
    assert fps_from_name("13_17.amc") is None and fps_from_name("135_24.amc") is None
    assert fps_from_name("walk_01_17.amc") is None  # 17 is no capture rate


# --------------------------------------------------------------------------------------------
# 3. malformed input: MotionFormatError with the right file and line


def mutate(text: str, old: str, new: str) -> tuple[str, int]:
    """``text`` with the single occurrence of ``old`` replaced; returns it and ``old``'s 1-based line."""
    assert text.count(old) == 1, old
    return text.replace(old, new), text[:text.index(old)].count("\n") + 1


def line_of(text: str, needle: str) -> int:
    assert text.count(needle) == 1, needle
    return text[:text.index(needle)].count("\n") + 1


# (id, old, new, line of the error: "old" = the mutated line, an int offset from it, or a needle)
ASF_CASES = [
    ("length-not-number", "length 0.45", "length abc", "old"),
    ("length-negative", "length 0.45", "length -1", "old"),
    ("angle-unit", "angle deg", "angle grad", "old"),
    ("unknown-unit", "mass 1.0", "weight 1.0", "old"),
    ("root-order", "order TX TY TZ RX RY RZ", "order TX TY TZ RX RY RW", "old"),
    ("root-axis", "axis XYZ", "axis XYQ", "old"),
    ("root-position", "position 0 0 0", "position 0 0 x", "old"),
    ("direction-count", "direction 1 0 0", "direction 1 0", "old"),
    ("length-word", "length 3\n", "length three\n", "old"),
    ("bone-axis-order", "axis 10 20 30 XYZ", "axis 10 20 30 XYQ", "old"),
    ("bone-axis-count", "axis 10 20 30 XYZ", "axis 10 20 XYZ", "old"),
    ("dof-length", "dof rx rz", "dof rx l", "old"),
    ("dof-unknown", "dof rx rz", "dof rx rw", "old"),
    ("dof-twice", "dof rx rz", "dof rx rx", "old"),
    ("missing-length", "     length 3\n", "", "  begin\n     id 2"),  # reported at the block's "begin"
    ("duplicate-bone", "name arm", "name knee", "old"),
    ("bone-called-root", "name arm", "name root", "old"),
    ("hierarchy-unknown", "    hip knee", "    hip kneex", "old"),
    ("hierarchy-two-parents", "    hip knee\n", "    hip knee\n    arm knee\n", 1),
    ("hierarchy-orphan", "    root hip arm", "    root hip", "name arm"),
    ("hierarchy-cycle", "    root hip arm\n    hip knee", "    root arm\n    hip knee\n    knee hip", "name hip"),
    ("block-without-end", "  end\n:hierarchy", ":hierarchy", "  begin\n     id 3"),
    ("stray-text", ":version 1.10", "hello\n:version 1.10", "old"),
    ("field-outside-block", "  begin\n     id 3", "     id 3\n  begin", "old"),
]


@pytest.mark.parametrize("old, new, where", [c[1:] for c in ASF_CASES], ids=[c[0] for c in ASF_CASES])
def test_malformed_asf(tmp_path, old, new, where):
    text, old_line = mutate(SYN_ASF, old, new)
    if where == "old":
        line = old_line
    elif isinstance(where, int):
        line = old_line + where
    else:
        line = line_of(SYN_ASF, where)
    path = tmp_path / "bad.asf"
    path.write_text(text)
    with pytest.raises(MotionFormatError) as info:
        read_asf(path)
    assert info.value.file == str(path)
    assert info.value.line == line, str(info.value)


def test_bone_named_like_an_end_site(tmp_path):
    text = SYN_ASF.replace("name arm", "name knee_end").replace("root hip arm", "root hip knee_end")
    path = tmp_path / "bad.asf"
    path.write_text(text)
    with pytest.raises(MotionFormatError, match="knee_end") as info:
        read_asf(path)
    assert info.value.line == line_of(text, "name knee_end")


@pytest.mark.parametrize("section", [":bonedata", ":hierarchy", ":root"])
def test_asf_missing_section_names_the_file(tmp_path, section):
    text = SYN_ASF.replace(section + "\n", ":skipped\n")
    path = tmp_path / "bad.asf"
    path.write_text(text)
    with pytest.raises(MotionFormatError, match=f"no {section} section") as info:
        read_asf(path)
    assert info.value.file == str(path) and info.value.line is None


AMC_CASES = [
    ("unknown-bone", "knee 30 -40", "kneex 30 -40", "old"),
    ("too-few-values", "knee 45 -41", "knee 45", "old"),
    ("too-many-values", "hip 6 -11 16", "hip 6 -11 16 3", "old"),
    ("not-a-number", "hip 7 -12 17", "hip 7 -1x2 17", "old"),
    ("nan", "hip 7 -12 17", "hip 7 nan 17", "old"),
    ("frame-not-whole", "\n2\n", "\n2.5\n", 1),
    ("frame-not-number", "\n2\n", "\nframe\n", 1),
    ("frame-not-alone", "\n2\nroot 1.5", "\n2 root 1.5", 1),
    ("frame-skipped", "\n3\n", "\n4\n", 1),
    ("bone-twice", "knee 45 -41\n", "knee 45 -41\nknee 1 2\n", 1),
    ("bone-before-first-frame", ":DEGREES\n1\n", ":DEGREES\n", 1),
    ("frame-number-huge", "\n3\n", "\n99999999999999999999\n", 1),
]


@pytest.mark.parametrize("old, new, where", [c[1:] for c in AMC_CASES], ids=[c[0] for c in AMC_CASES])
def test_malformed_amc(tmp_path, old, new, where):
    text, old_line = mutate(SYN_AMC, old, new)
    line = old_line if where == "old" else old_line + where
    path = tmp_path / "bad.amc"
    path.write_text(text)
    with pytest.raises(MotionFormatError) as info:
        read_amc(path, parse_asf(SYN_ASF, "s.asf"))
    assert info.value.file == str(path)
    assert info.value.line == line, str(info.value)


def test_amc_without_frames(tmp_path):
    path = tmp_path / "empty.amc"
    path.write_text(":FULLY-SPECIFIED\n:DEGREES\n")
    with pytest.raises(MotionFormatError, match="no frames") as info:
        read_amc(path, parse_asf(SYN_ASF, "s.asf"))
    assert info.value.file == str(path)


def test_missing_file_is_a_format_error(tmp_path):
    with pytest.raises(MotionFormatError) as info:
        read_asf(tmp_path / "nope.asf")
    assert info.value.file == str(tmp_path / "nope.asf")


@pytest.fixture(scope="module")
def cmu_135(data_dir):
    skeleton = read_asf(data_dir / "cmu-mocap/asf_amc/135.asf")
    text = (data_dir / "cmu-mocap/asf_amc/135_08.amc").read_bytes().decode("latin-1")
    return skeleton, text


@pytest.mark.parametrize("bad", ["rtibia 1x", "rtibia", "rtibiax 3.5", "rtibia 1 2", "9999"])
def test_error_deep_in_a_real_file_is_located(tmp_path, cmu_135, bad):
    """The fast path sees the fault, the exact path names the line."""
    skeleton, text = cmu_135
    lines = text.split("\n")
    target = [i for i, line in enumerate(lines) if line.startswith("rtibia ")][200]
    lines[target] = bad
    path = tmp_path / "135_08.amc"
    path.write_text("\n".join(lines))
    with pytest.raises(MotionFormatError) as info:
        read_amc(path, skeleton)
    assert (info.value.file, info.value.line) == (str(path), target + 1)


def test_fast_and_exact_frame_readers_agree(cmu_135):
    skeleton, text = cmu_135
    data = text.encode("latin-1")
    _unit, first_line, block = asf_amc._split_amc_header(data)
    slots, n_columns = asf_amc._amc_slots(skeleton)
    fast = asf_amc._frame_values_fast(block, slots, n_columns)
    exact = asf_amc._frame_values_exact(block, first_line, slots, n_columns, "135_08.amc")
    assert fast is not None
    assert np.array_equal(fast[0], exact[0]) and np.array_equal(fast[1], exact[1])
    assert fast[1].shape == (291, sum(len(c) for c in skeleton.channels))


def test_irregular_real_file_takes_the_exact_path(cmu_135):
    """A blank line and a bone dropped from one frame: still read, the bone is zero there."""
    skeleton, text = cmu_135
    lines = text.split("\n")
    target = [i for i, line in enumerate(lines) if line.startswith("rtibia ")][100]
    regular = parse_amc(text, skeleton, "135_08.amc")
    irregular = parse_amc("\n".join(lines[:target] + ["", "  "] + lines[target + 1:]), skeleton, "135_08.amc")
    j = skeleton.index("rtibia")
    assert np.allclose(irregular.rotations[100, j], np.eye(3), atol=1e-15)
    mask = np.ones(regular.n_frames, bool)
    mask[100] = False
    assert np.array_equal(irregular.rotations[mask], regular.rotations[mask])
    assert np.array_equal(irregular.rotations[100, :j], regular.rotations[100, :j])


# --------------------------------------------------------------------------------------------
# 4. degrees vs radians, CRLF vs LF


def to_radians(amc_text: str, skeleton) -> str:
    """The AMC with every angle converted to radians (``repr`` keeps all digits) and :RADIANS."""
    rotation_mask = {n: [c.endswith("rotation") for c in ch] for n, ch in zip(skeleton.names, skeleton.channels)}
    out = []
    for line in amc_text.split("\n"):
        tokens = line.split()
        if line.strip() == ":DEGREES":
            out.append(":RADIANS")
        elif len(tokens) > 1 and tokens[0] in rotation_mask:
            values = [repr(math.radians(float(v))) if rot else v
                      for v, rot in zip(tokens[1:], rotation_mask[tokens[0]])]
            out.append(" ".join([tokens[0]] + values))
        else:
            out.append(line)
    return "\n".join(out)


def test_radians_equal_degrees_synthetic():
    skeleton = parse_asf(SYN_ASF, "s.asf")
    degrees = parse_amc(SYN_AMC, skeleton, "s.amc")
    radians = parse_amc(to_radians(SYN_AMC, skeleton), skeleton, "s.amc")
    assert np.allclose(radians.rotations, degrees.rotations, atol=1e-12)
    assert np.array_equal(radians.translations, degrees.translations)


def test_radians_equal_degrees_real(cmu_135):
    skeleton, text = cmu_135
    degrees = parse_amc(text, skeleton, "135_08.amc")
    radians = parse_amc(to_radians(text, skeleton), skeleton, "135_08.amc")
    assert np.allclose(radians.rotations, degrees.rotations, atol=1e-12)
    assert np.array_equal(radians.translations, degrees.translations)


def test_asf_angle_rad_gives_the_same_skeleton():
    rad = SYN_ASF.replace("angle deg", "angle rad").replace(
        "axis 10 20 30 XYZ", f"axis {math.radians(10)!r} {math.radians(20)!r} {math.radians(30)!r} XYZ").replace(
        "axis 0 0 30 XYZ", f"axis 0 0 {math.radians(30)!r} XYZ")
    assert np.allclose(parse_asf(rad, "r.asf").axes, parse_asf(SYN_ASF, "d.asf").axes, atol=1e-12)
    # without :DEGREES/:RADIANS the AMC follows the ASF unit
    no_unit = SYN_AMC.replace(":DEGREES\n", "")
    assert np.allclose(parse_amc(no_unit, parse_asf(SYN_ASF, "d.asf"), "d.amc").rotations,
                       parse_amc(SYN_AMC, parse_asf(SYN_ASF, "d.asf"), "d.amc").rotations)


@pytest.mark.parametrize("newline", ["\r\n", "\r"])
def test_line_ends_do_not_matter(cmu_135, newline):
    skeleton, text = cmu_135
    lf = parse_amc(text, skeleton, "135_08.amc")
    other = parse_amc(text.replace("\n", newline), skeleton, "135_08.amc")
    assert np.array_equal(lf.rotations, other.rotations) and np.array_equal(lf.translations, other.translations)
    crlf_skeleton = parse_asf(SYN_ASF.replace("\n", newline), "s.asf")
    assert crlf_skeleton.names == parse_asf(SYN_ASF, "s.asf").names


def test_crlf_real_file_equals_its_lf_copy(data_dir, tmp_path):
    amc = data_dir / "cmu-mocap/asf_amc/13_18.amc"
    assert b"\r\n" in amc.read_bytes()[:200]
    lf_copy = tmp_path / "13_18.amc"
    lf_copy.write_bytes(amc.read_bytes().replace(b"\r\n", b"\n"))
    skeleton = read_asf(data_dir / "cmu-mocap/asf_amc/13.asf")
    a, b = read_amc(amc, skeleton), read_amc(lf_copy, skeleton)
    assert np.array_equal(a.rotations, b.rotations) and np.array_equal(a.translations, b.translations)


def test_error_lines_count_crlf_lines(tmp_path):
    text, line = mutate(SYN_AMC, "knee 45 -41", "knee 45")
    path = tmp_path / "bad.amc"
    path.write_bytes(text.replace("\n", "\r\n").encode())
    with pytest.raises(MotionFormatError) as info:
        read_amc(path, parse_asf(SYN_ASF, "s.asf"))
    assert info.value.line == line


# --------------------------------------------------------------------------------------------
# fuzzing: damaged text never raises anything but MotionFormatError

_EDITS = st.lists(st.tuples(st.integers(0, 10_000), st.sampled_from(["replace", "delete", "insert"]),
                            st.sampled_from(list(" \n\r\t:#()-.,e0123456789xXZa_\x00\xff")
                                            + ["begin", "end", "root", "dof", "l", "tx", "1e400", "nan"])),
                  min_size=1, max_size=4)


def damage(text: str, edits) -> str:
    chars = list(text)
    for position, op, piece in edits:
        i = position % len(chars)
        if op == "replace":
            chars[i] = piece
        elif op == "delete":
            del chars[i]
        else:
            chars.insert(i, piece)
    return "".join(chars)


@settings(max_examples=300, deadline=None)
@given(_EDITS)
def test_fuzzed_asf_raises_only_format_errors(edits):
    try:
        parse_asf(damage(SYN_ASF, edits), "fuzz.asf")
    except MotionFormatError:
        pass


@settings(max_examples=300, deadline=None)
@given(_EDITS)
def test_fuzzed_amc_raises_only_format_errors(edits):
    try:
        parse_amc(damage(SYN_AMC, edits), parse_asf(SYN_ASF, "s.asf"), "fuzz.amc")
    except MotionFormatError:
        pass
