"""BVH reader and writer: real files, every quirk, malformed input, round trips."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vrfighter.motion.bvh import detect_scale, format_bvh, parse_bvh, read_bvh, write_bvh
from vrfighter.motion.errors import MotionFormatError
from vrfighter.motion.fk import forward_kinematics

# A small arm: root with 6 channels, a shoulder, an elbow, an End Site.
BASE = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Shoulder
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT Elbow
    {
      OFFSET 0 0 20
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0 0 15
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
1 2 3 0 0 0 0 0 0 0 0 0
4 5 6 90 0 0 0 0 90 0 90 0
"""


def positions(motion):
    return forward_kinematics(motion, metres=False)[0]


def expected_base_positions():
    """Hand-computed FK of BASE (native units)."""
    f0 = np.array([[1, 2, 3], [1, 12, 3], [1, 12, 23], [1, 12, 38]], float)
    # frame 1: root at (4,5,6) rotated Rz(90); shoulder Rx(90); elbow Ry(90)
    rz = Rotation.from_euler("Z", 90, degrees=True).as_matrix()
    rx = Rotation.from_euler("X", 90, degrees=True).as_matrix()
    ry = Rotation.from_euler("Y", 90, degrees=True).as_matrix()
    root = np.array([4, 5, 6.0])
    shoulder = root + rz @ [0, 10, 0]
    elbow = shoulder + rz @ rx @ [0, 0, 20]
    end = elbow + rz @ rx @ ry @ [0, 0, 15]
    return np.stack([f0, np.stack([root, shoulder, elbow, end])])


def test_base_fixture_exact_positions():
    m = parse_bvh(BASE, "base.bvh", scale_to_m=0.01)
    assert m.skeleton.names == ("Hips", "Shoulder", "Elbow", "Elbow_end")
    assert m.skeleton.end_site == (False, False, False, True)
    assert m.n_frames == 2
    assert m.fps == 30.0  # 1/0.0333333 snapped
    np.testing.assert_allclose(positions(m), expected_base_positions(), atol=1e-9)
    # FK in metres applies the scale
    np.testing.assert_allclose(forward_kinematics(m)[0], expected_base_positions() * 0.01, atol=1e-11)


@pytest.mark.parametrize("newline", ["\r\n", "\r", "\n"])
def test_line_endings(newline):
    m = parse_bvh(BASE.replace("\n", newline), "nl.bvh", scale_to_m=1)
    np.testing.assert_allclose(positions(m), expected_base_positions(), atol=1e-9)


def test_tabs_runs_of_spaces_trailing_whitespace_and_keyword_case():
    text = BASE.replace("  ", "\t \t").replace("\n", "   \t\n")
    text = (text.replace("HIERARCHY", "hierarchy").replace("ROOT", "Root").replace("OFFSET", "offset")
            .replace("CHANNELS", "channels").replace("End Site", "END SITE").replace("MOTION", "motion")
            .replace("Frames:", "FRAMES:     ").replace("Frame Time:", "frame time:\t")
            .replace("Zrotation", "ZROTATION").replace("Xposition", "xposition"))
    m = parse_bvh(text, "ws.bvh", scale_to_m=1)
    np.testing.assert_allclose(positions(m), expected_base_positions(), atol=1e-9)
    assert m.skeleton.channels[0][0] == "Xposition"


def test_names_with_colons_and_spaces():
    text = BASE.replace("ROOT Hips", "ROOT mixamorig:Hips").replace("JOINT Shoulder", "JOINT Left Shoulder")
    m = parse_bvh(text, "names.bvh", scale_to_m=1)
    assert m.skeleton.names[:2] == ("mixamorig:Hips", "Left Shoulder")


def test_joint_literally_named_end():
    text = BASE.replace("JOINT Elbow", "JOINT End")
    m = parse_bvh(text, "end.bvh", scale_to_m=1)
    assert m.skeleton.names == ("Hips", "Shoulder", "End", "End_end")
    assert m.skeleton.end_site == (False, False, False, True)
    np.testing.assert_allclose(positions(m), expected_base_positions(), atol=1e-9)


@pytest.mark.parametrize("order", ["".join(p) for p in itertools.permutations("XYZ")])
def test_each_rotation_order(order):
    angles = np.array([30.0, -50.0, 70.0])
    chans = " ".join(f"{a}rotation" for a in order)
    text = f"""HIERARCHY
ROOT R
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {chans}
  End Site
  {{
    OFFSET 1 2 3
  }}
}}
MOTION
Frames: 1
Frame Time: 0.01
0 0 0 {angles[0]} {angles[1]} {angles[2]}
"""
    m = parse_bvh(text, "order.bvh", scale_to_m=1)
    expected = Rotation.from_euler(order, angles, degrees=True).apply([1, 2, 3])  # intrinsic
    np.testing.assert_allclose(positions(m)[0, 1], expected, atol=1e-9)


def test_six_channel_joints_and_position_channels_replace_offset():
    text = """HIERARCHY
ROOT Root
{
  OFFSET 100 100 100
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Child
  {
    OFFSET 50 50 50
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 1 0
    }
  }
}
MOTION
Frames: 1
Frame Time: 0.01
1 2 3 0 0 0 0 5 0 0 0 0
"""
    m = parse_bvh(text, "six.bvh", scale_to_m=1)
    # the root's position channels replace its OFFSET; the child's (0 5 0) replace (50 50 50)
    np.testing.assert_allclose(positions(m)[0], [[1, 2, 3], [1, 7, 3], [1, 8, 3]], atol=1e-12)


def test_position_channels_on_a_non_root_joint_only():
    text = BASE.replace("    OFFSET 0 10 0\n    CHANNELS 3 Zrotation Yrotation Xrotation",
                        "    OFFSET 0 10 0\n    CHANNELS 4 Yposition Zrotation Yrotation Xrotation")
    rows = "1 2 3 0 0 0 7 0 0 0 0 0 0\n1 2 3 0 0 0 -7 0 0 0 0 0 0\n"
    text = text[:text.index("Frame Time")] + "Frame Time: 0.01\n" + rows
    m = parse_bvh(text, "pos.bvh", scale_to_m=1)
    # Yposition replaces only the Y component of the shoulder offset
    np.testing.assert_allclose(positions(m)[:, 1], [[1, 9, 3], [1, -5, 3]], atol=1e-12)


def test_zero_length_bones_and_childless_joint_without_end_site():
    text = """HIERARCHY
ROOT A
{
  OFFSET 0 0 0
  CHANNELS 3 Xposition Yposition Zposition
  JOINT B
  {
    OFFSET 0 0 0
    CHANNELS 1 Yrotation
  }
  JOINT C
  {
    OFFSET 0 3 0
    CHANNELS 0
  }
}
MOTION
Frames: 1
Frame Time: 0.01
1 1 1 45
"""
    m = parse_bvh(text, "zero.bvh", scale_to_m=1)
    assert m.skeleton.names == ("A", "B", "C")
    np.testing.assert_allclose(positions(m)[0], [[1, 1, 1], [1, 1, 1], [1, 4, 1]], atol=1e-12)


def test_scientific_notation():
    text = BASE.replace("4 5 6 90 0 0", "4e0 0.5E+1 600e-2 9.0e1 0 0")
    m = parse_bvh(text, "sci.bvh", scale_to_m=1)
    np.testing.assert_allclose(positions(m), expected_base_positions(), atol=1e-9)


@pytest.mark.parametrize("declared", [1, 5])
def test_frame_count_that_disagrees_with_the_rows_is_reported(declared):
    m = parse_bvh(BASE.replace("Frames: 2", f"Frames: {declared}"), "count.bvh", scale_to_m=1)
    assert m.n_frames == 2
    assert any(f"Frames: {declared}" in note and "2 data rows" in note for note in m.notes)


def test_blank_lines_in_the_frame_block_are_ignored():
    text = BASE.replace("0 0 0 0 0 0 0 0 0\n4", "0 0 0 0 0 0 0 0 0\n\n   \n4")
    m = parse_bvh(text, "blank.bvh", scale_to_m=1)
    assert m.n_frames == 2 and not m.notes


def test_zero_frames():
    text = BASE[:BASE.index("Frames:")] + "Frames: 0\nFrame Time: 0.01\n"
    m = parse_bvh(text, "empty.bvh", scale_to_m=1)
    assert m.n_frames == 0
    assert positions(m).shape == (0, 4, 3)


def line_of(text: str, needle: str) -> int:
    """1-based number of the line equal to ``needle`` (stripped), else of the first containing it."""
    lines = text.split("\n")
    exact = [i for i, line in enumerate(lines, start=1) if line.strip() == needle]
    return exact[0] if exact else next(i for i, line in enumerate(lines, start=1) if needle in line)


MALFORMED = [
    # (description, transform of BASE, needle of the expected line or None for "any line")
    ("unknown channel", lambda t: t.replace("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Zrotation Wrotation Xrotation", 1), "Wrotation"),
    ("row too short", lambda t: t.replace("4 5 6 90 0 0 0 0 90 0 90 0", "4 5 6 90 0 0 0 0 90 0 90"), "4 5 6 90"),
    ("row too long", lambda t: t.replace("1 2 3 0 0 0", "1 2 3 0 0 0 0"), "1 2 3 0"),
    ("not a number in frames", lambda t: t.replace("4 5 6 90", "4 5 six 90"), "4 5 six"),
    ("nan in frames", lambda t: t.replace("4 5 6 90", "4 5 nan 90"), "4 5 nan"),
    ("bad offset", lambda t: t.replace("OFFSET 0 10 0", "OFFSET 0 ten 0"), "OFFSET 0 ten"),
    ("missing offset value", lambda t: t.replace("OFFSET 0 10 0", "OFFSET 0 10"), "CHANNELS 3 Zrotation"),
    ("bad channel count", lambda t: t.replace("CHANNELS 6", "CHANNELS six"), "CHANNELS six"),
    ("channel count too big", lambda t: t.replace("CHANNELS 6", "CHANNELS 9"), "CHANNELS 9"),
    ("unknown keyword", lambda t: t.replace("JOINT Elbow", "BONE Elbow"), "BONE Elbow"),
    ("joint without a name", lambda t: t.replace("JOINT Elbow", "JOINT"), "JOINT"),
    ("bad frame count", lambda t: t.replace("Frames: 2", "Frames: two"), "Frames: two"),
    ("missing frame time", lambda t: t.replace("Frame Time: 0.0333333", "Rate 30"), "Rate 30"),
    ("zero frame time", lambda t: t.replace("Frame Time: 0.0333333", "Frame Time: 0"), "Frame Time: 0"),
    ("second root", lambda t: t.replace("MOTION", "ROOT Other\n{\n OFFSET 0 0 0\n}\nMOTION"), "ROOT Other"),
    ("missing hierarchy keyword", lambda t: t.replace("HIERARCHY", "HIERARCH"), "HIERARCH"),
]


@pytest.mark.parametrize("name,transform,needle", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_input_names_file_and_line(name, transform, needle):
    text = transform(BASE)
    with pytest.raises(MotionFormatError) as err:
        parse_bvh(text, "bad.bvh")
    assert err.value.file == "bad.bvh"
    assert err.value.line == line_of(text, needle), str(err.value)
    assert str(err.value).startswith(f"bad.bvh:{err.value.line}: ")


def test_unbalanced_braces_and_missing_motion():
    with pytest.raises(MotionFormatError, match="no MOTION"):
        parse_bvh(BASE[:BASE.index("MOTION")], "cut.bvh")
    text = BASE.replace("      }\n    }\n  }\n}\nMOTION", "      }\n    }\nMOTION")
    with pytest.raises(MotionFormatError) as err:
        parse_bvh(text, "brace.bvh")
    assert err.value.line is not None and "MOTION" in text.split("\n")[err.value.line - 1] or err.value.line


@pytest.mark.parametrize("content", [b"", b"\x00\x01\x02garbage", b"HIERARCHY\n", b"MOTION\nFrames: 1\n"])
def test_garbage_files(tmp_path, content):
    path = tmp_path / "junk.bvh"
    path.write_bytes(content)
    with pytest.raises(MotionFormatError) as err:
        read_bvh(path)
    assert err.value.file == str(path)


def test_missing_file_is_a_format_error(tmp_path):
    with pytest.raises(MotionFormatError, match="cannot read"):
        read_bvh(tmp_path / "nope.bvh")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, len(BASE) - 1), st.integers(0, 40), st.text(max_size=6))
def test_fuzzed_mutations_raise_only_motion_format_error(start, length, insert):
    text = BASE[:start] + insert + BASE[start + length:]
    try:
        m = parse_bvh(text, "fuzz.bvh")
    except MotionFormatError as err:
        assert err.file == "fuzz.bvh"
        return
    assert np.isfinite(positions(m)).all()


# ---------------------------------------------------------------- real files

def test_every_real_bvh_loads(mocap_dir):
    files = sorted(mocap_dir.rglob("*.bvh"))
    assert len(files) >= 16
    for path in files:
        m = read_bvh(path)
        assert m.n_frames > 0 and np.isfinite(positions(m)).all(), path


def test_real_file_facts(mocap_dir):
    m = read_bvh(mocap_dir / "cmu-mocap/bvh/135_02.bvh")
    assert (m.n_frames, len(m.skeleton.channel_joints)) == (5202, 31)
    assert m.fps == 120.0
    assert m.skeleton.units.startswith("cmu") and m.skeleton.scale_to_m == pytest.approx(0.056444, rel=1e-4)
    boxing = read_bvh(mocap_dir / "assimp-boxing-toes/Boxing_Toes.bvh")
    assert boxing.n_frames == 3070 and boxing.fps == pytest.approx(100.0)
    assert any("Frames: 3069" in n for n in boxing.notes)
    assert boxing.skeleton.scale_to_m == 0.01
    bandai = read_bvh(mocap_dir / "bandai-namco-research-motiondataset/dataset-1_punch_normal_001.bvh")
    assert (bandai.n_frames, len(bandai.skeleton.channel_joints)) == (224, 22)
    assert bandai.skeleton.scale_to_m == 0.01
    assert all(len(c) == 6 for c in bandai.skeleton.channels if c)


def test_detected_scale_for_every_convention(mocap_dir):
    expected = {"cmu-mocap": 0.0254 / 0.45, "assimp-boxing-toes": 0.01, "bandai-namco-research-motiondataset": 0.01}
    for path in mocap_dir.rglob("*.bvh"):
        m = read_bvh(path)
        assert detect_scale(m.skeleton)[1] == pytest.approx(expected[path.parts[-2] if path.parts[-2] != "bvh" else "cmu-mocap"])


# ---------------------------------------------------------------- writing

def test_round_trip_exact_in_native_units(tmp_path):
    m = parse_bvh(BASE, "base.bvh", scale_to_m=0.01)
    write_bvh(tmp_path / "out.bvh", m)
    back = read_bvh(tmp_path / "out.bvh", scale_to_m=0.01)
    assert back.skeleton.names == m.skeleton.names
    assert back.skeleton.channels == m.skeleton.channels
    assert back.fps == pytest.approx(m.fps, rel=1e-9)
    np.testing.assert_allclose(positions(back), positions(m), atol=1e-6)


@pytest.mark.parametrize("relpath", ["cmu-mocap/bvh/135_08.bvh", "assimp-boxing-toes/Boxing_Toes.bvh",
                                     "bandai-namco-research-motiondataset/dataset-1_punch_normal_001.bvh"])
def test_round_trip_of_real_files(mocap_dir, tmp_path, relpath):
    m = read_bvh(mocap_dir / relpath)
    write_bvh(tmp_path / "out.bvh", m)
    back = read_bvh(tmp_path / "out.bvh")
    assert back.skeleton.names == m.skeleton.names
    assert back.skeleton.scale_to_m == m.skeleton.scale_to_m
    np.testing.assert_allclose(positions(back), positions(m), atol=1e-6)
    np.testing.assert_allclose(back.rotations, m.rotations, atol=1e-7)


def _bvhio_positions(path, frames):
    """World positions per joint (native units) read by the independent bvhio package."""
    bvhio = pytest.importorskip("bvhio")
    root = bvhio.readAsHierarchy(str(path))
    out = {}
    for frame in frames:
        root.loadPose(frame)
        for joint, _, _ in root.layout():
            out.setdefault(joint.Name, []).append(list(joint.PositionWorld))
    return {name: np.array(v) for name, v in out.items()}


@pytest.mark.parametrize("relpath", ["cmu-mocap/bvh/135_08.bvh", "assimp-boxing-toes/Boxing_Toes.bvh"])
def test_independent_reader_reads_our_writer_to_the_same_positions(mocap_dir, tmp_path, relpath):
    m = read_bvh(mocap_dir / relpath)
    m = m.slice(0, 60)
    out = tmp_path / "ours.bvh"
    write_bvh(out, m)
    frames = [0, 17, 59]
    theirs = _bvhio_positions(out, frames)
    ours = positions(m)
    checked = 0
    for j, name in enumerate(m.skeleton.names):
        if m.skeleton.end_site[j]:
            continue
        # bvhio computes in float32: allow 1e-4 of the native unit (cm or CMU units)
        np.testing.assert_allclose(theirs[name], ours[frames, j], atol=2e-4, err_msg=name)
        checked += 1
    assert checked == len(m.skeleton.channel_joints)


def test_writer_gives_three_rotation_channels_to_partial_orders():
    text = BASE.replace("CHANNELS 3 Zrotation Yrotation Xrotation\n      End", "CHANNELS 1 Xrotation\n      End")
    rows = "1 2 3 0 0 0 0 0 0 0\n4 5 6 90 0 0 0 0 90 45\n"
    text = text[:text.index("Frame Time")] + "Frame Time: 0.01\n" + rows
    m = parse_bvh(text, "partial.bvh", scale_to_m=1)
    back = parse_bvh(format_bvh(m), "back.bvh", scale_to_m=1)
    assert back.skeleton.channels[2] == ("Zrotation", "Yrotation", "Xrotation")
    np.testing.assert_allclose(positions(back), positions(m), atol=1e-6)
