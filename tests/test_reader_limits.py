"""The readers keep their promise on hostile input: only MotionFormatError (file and line), and
never more memory than 50x the input plus a constant (issue 17)."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from vrfighter.bench.bench_fuzz import SMALL_ASF, small_amc, small_bvh
from vrfighter.motion import asf_amc, bvh
from vrfighter.motion.asf_amc import parse_amc, parse_asf, read_amc
from vrfighter.motion.bodymap import BodyMapOverrideError, load_body_map_override
from vrfighter.motion.characters import CharacterError, load_characters
from vrfighter.motion.errors import MotionFormatError
from vrfighter.motion.io import load_motion
from vrfighter.motion.limits import MAX_HIERARCHY_DEPTH, memory_bound


def peak_bytes(fn):
    """(peak traced bytes, exception or None) of ``fn()``."""
    tracemalloc.start()
    try:
        fn()
        err = None
    except Exception as exc:  # noqa: BLE001 - the tests look at it
        err = exc
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak, err


def line_of(data: bytes, needle: bytes) -> int:
    return data[:data.index(needle)].count(b"\n") + 1


# ----------------------------------------------------------------------------- BVH


def nested_bvh(depth: int) -> bytes:
    head = b"HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
    body = b"".join(b"JOINT j%d\n{\nOFFSET 0 1 0\nCHANNELS 1 Xrotation\n" % i for i in range(depth))
    tail = b"}\n" * (depth + 1) + b"MOTION\nFrames: 1\nFrame Time: 0.01\n" + b"0 " * (3 + depth) + b"\n"
    return head + body + tail


def test_deep_bvh_hierarchy_is_a_format_error_at_the_joint(tmp_path):
    path = tmp_path / "deep.bvh"
    data = nested_bvh(496)  # RecursionError before the depth limit
    path.write_bytes(data)
    with pytest.raises(MotionFormatError, match="nested more than") as info:
        load_motion(path)
    assert info.value.file == str(path)
    assert info.value.line == line_of(data, b"JOINT j%d\n" % MAX_HIERARCHY_DEPTH)


def test_bvh_as_deep_as_the_limit_reads():
    motion = bvh.parse_bvh(nested_bvh(MAX_HIERARCHY_DEPTH).decode(), "ok.bvh")
    assert motion.skeleton.n_joints == MAX_HIERARCHY_DEPTH + 1  # the root and 128 below it


@pytest.mark.parametrize("value", ["1e-310", "5e-324", "1e-7", "1e300", "0", "-0.01", "nan", "inf"])
def test_bvh_frame_time_out_of_range_is_a_format_error(value):
    data = small_bvh().replace(b"Frame Time: 0.0083333", f"Frame Time: {value}".encode())
    with pytest.raises(MotionFormatError, match="frame time") as info:
        bvh.parse_bvh(data.decode(), "t.bvh")
    assert info.value.line == line_of(data, b"Frame Time")


@pytest.mark.parametrize("value", ["1e400", "inf", "nan", "2.5", "99999999999999999999999", "-3", "x"])
def test_bvh_frame_count_that_does_not_fit_is_a_format_error(value):
    data = small_bvh().replace(b"Frames: 4", f"Frames: {value}".encode())
    with pytest.raises(MotionFormatError, match="frame count") as info:
        bvh.parse_bvh(data.decode(), "t.bvh")
    assert info.value.line == line_of(data, b"Frames:")


def test_bvh_frame_count_written_as_a_float_still_reads():
    data = small_bvh().replace(b"Frames: 4", b"Frames: 4.0")
    assert bvh.parse_bvh(data.decode(), "t.bvh").n_frames == 4


def test_non_utf8_bvh_reads_as_latin1_or_is_a_format_error(tmp_path):
    named = small_bvh().replace(b"Spine", b"Sp\xefne")
    path = tmp_path / "latin1.bvh"
    path.write_bytes(named)
    assert "Sp\u00efne" in bvh.read_bvh(path).skeleton.names
    path.write_bytes(bytes(range(256)) * 40)
    with pytest.raises(MotionFormatError):
        bvh.read_bvh(path)


def wide_bvh(n_joints: int = 1000, n_rows: int = 1000) -> bytes:
    """The issue's amplifier: a thousand channel-less joints, a thousand one-value rows (~41 KB)."""
    parts = ["HIERARCHY", "ROOT root", "{", "\tOFFSET 0.000 0.000 0.000", "\tCHANNELS 1 Xrotation"]
    for i in range(n_joints - 1):
        parts += [f"\tJOINT joint{i:04d}", "\t{", "\t\tOFFSET 0 0 0", "\t}"]
    parts += ["}", "MOTION", f"Frames: {n_rows}", "Frame Time: 0.01"] + ["0"] * n_rows
    return ("\n".join(parts) + "\n").encode()


def test_bvh_amplifier_is_refused_within_50x_its_size(tmp_path):
    data = wide_bvh()
    assert 38_000 < len(data) < 45_000
    path = tmp_path / "wide.bvh"
    path.write_bytes(data)
    peak, err = peak_bytes(lambda: bvh.read_bvh(path))  # took 96 MB (x2,354)
    assert isinstance(err, MotionFormatError), err
    assert "memory" in str(err) and str(path) in str(err)
    assert peak < 50 * len(data)


def test_real_bvh_reads_within_the_bound(mocap_dir):
    path = mocap_dir / "cmu-mocap" / "bvh" / "135_08.bvh"
    peak, err = peak_bytes(lambda: bvh.read_bvh(path))
    assert err is None
    assert peak < memory_bound(path.stat().st_size)


# ----------------------------------------------------------------------------- ASF / AMC


@pytest.mark.parametrize("value", ["5e-324", "1e-300", "1e300"])
def test_asf_length_unit_out_of_range_is_a_format_error(value):
    data = SMALL_ASF.replace(b"length 0.45", f"length {value}".encode())
    with pytest.raises(MotionFormatError, match="units length") as info:
        parse_asf(data, "u.asf")  # 5e-324 gave scale_to_m = inf
    assert info.value.line == line_of(data, b"length " + value.encode())


def test_asf_scale_is_finite_for_accepted_units():
    for value in (b"1e-6", b"0.45", b"1e6"):
        skeleton = parse_asf(SMALL_ASF.replace(b"length 0.45", b"length " + value), "u.asf")
        assert np.isfinite(skeleton.scale_to_m) and skeleton.scale_to_m > 0


def chain_asf(depth: int) -> bytes:
    bones = b"".join(b"begin\nname b%d\ndirection 0 1 0\nlength 1\ndof rx\nend\n" % i for i in range(depth))
    links = b"root b0\n" + b"".join(b"b%d b%d\n" % (i, i + 1) for i in range(depth - 1))
    return (b":units\nlength 1\n:root\norder TX TY TZ RX RY RZ\n:bonedata\n" + bones
            + b":hierarchy\nbegin\n" + links + b"end\n")


def test_deep_asf_hierarchy_is_a_format_error():
    with pytest.raises(MotionFormatError, match="nested more than") as info:
        parse_asf(chain_asf(496), "deep.asf")
    assert info.value.line is not None
    assert parse_asf(chain_asf(MAX_HIERARCHY_DEPTH - 1), "ok.asf").n_joints == MAX_HIERARCHY_DEPTH + 1


def test_amc_cut_at_a_line_end_drops_the_last_frame_with_a_note():
    skeleton = parse_asf(SMALL_ASF, "s.asf")
    data = small_amc(4)
    cut = data[:data.index(b"hip 5 -10 4")]  # frame 4 has its root line only
    motion = parse_amc(cut, skeleton, "cut.amc")  # was accepted whole, knee and hip zero
    assert motion.n_frames == 3
    note = next(n for n in motion.notes if "truncated" in n)
    frame_line = line_of(cut, b"4\nroot")
    assert f"cut.amc:{frame_line}" in note and "frame 4" in note


def test_amc_cut_mid_line_drops_the_last_frame_with_a_note():
    skeleton = parse_asf(SMALL_ASF, "s.asf")
    data = small_amc(4)
    cut = data[:data.index(b"hip 5 -10 4") + len(b"hip 5 -1")]  # 'hip 5 -1': two values of three
    motion = parse_amc(cut, skeleton, "cut.amc")
    assert motion.n_frames == 3
    assert any("truncated" in n and "cut short" in n for n in motion.notes)


def test_amc_only_frame_cut_short_is_a_format_error():
    skeleton = parse_asf(SMALL_ASF, "s.asf")
    data = small_amc(1)
    with pytest.raises(MotionFormatError, match="incomplete"):
        parse_amc(data[:-4], skeleton, "cut.amc")


def test_amc_complete_file_has_no_truncation_note():
    motion = parse_amc(small_amc(4), parse_asf(SMALL_ASF, "s.asf"), "ok.amc")
    assert motion.n_frames == 4 and not any("truncated" in n for n in motion.notes)


def test_real_amc_cut_at_a_line_end_is_reported(mocap_dir):
    skeleton = asf_amc.read_asf(mocap_dir / "cmu-mocap" / "asf_amc" / "135.asf")
    data = (mocap_dir / "cmu-mocap" / "asf_amc" / "135_08.amc").read_bytes()
    whole = parse_amc(data, skeleton, "135_08.amc")
    lines = data.split(b"\n")
    cut = b"\n".join(lines[:len(lines) - 12]) + b"\n"
    motion = parse_amc(cut, skeleton, "135_08.amc")
    assert motion.n_frames == whole.n_frames - 1
    assert any("truncated" in n for n in motion.notes)


def frame_numbers_amc(n_frames: int = 20_000) -> bytes:
    """The issue's amplifier: an AMC of frame numbers only (~109 KB)."""
    return b":FULLY-SPECIFIED\n:DEGREES\n" + b"".join(b"%d\n" % i for i in range(1, n_frames + 1))


def test_amc_amplifier_is_refused_within_50x_its_size(tmp_path, mocap_dir):
    skeleton = asf_amc.read_asf(mocap_dir / "cmu-mocap" / "asf_amc" / "135.asf")
    data = frame_numbers_amc()
    assert 100_000 < len(data) < 115_000
    path = tmp_path / "numbers.amc"
    path.write_bytes(data)
    peak, err = peak_bytes(lambda: read_amc(path, skeleton))  # took 146 MB (x1,345)
    assert isinstance(err, MotionFormatError), err
    assert "memory" in str(err) and str(path) in str(err)
    assert peak < 50 * len(data)


def test_amc_amplifier_on_the_exact_path_is_refused_too():
    """A comment line sends the reader down the line-by-line path: same bound."""
    skeleton = parse_asf(SMALL_ASF, "s.asf")
    data = frame_numbers_amc(200_000).replace(b"\n5\n", b"\n# a comment\n5\n")
    peak, err = peak_bytes(lambda: parse_amc(data, skeleton, "numbers.amc"))
    assert isinstance(err, MotionFormatError) and "memory" in str(err), err
    assert peak < 50 * len(data)


def test_real_amc_reads_within_the_bound(mocap_dir):
    asf = mocap_dir / "cmu-mocap" / "asf_amc" / "135.asf"
    amc = mocap_dir / "cmu-mocap" / "asf_amc" / "135_08.amc"
    skeleton = asf_amc.read_asf(asf)
    peak, err = peak_bytes(lambda: read_amc(amc, skeleton))
    assert err is None
    assert peak < memory_bound(amc.stat().st_size)


# ----------------------------------------------------------------------------- TOML readers


def test_non_utf8_body_map_is_its_typed_error(tmp_path):
    path = tmp_path / "map.toml"
    path.write_bytes(b'[body_map]\nleft_wrist = "Left\xffHand"\n')  # UnicodeDecodeError
    with pytest.raises(BodyMapOverrideError, match="UTF-8") as info:
        load_body_map_override(path)
    assert info.value.file == str(path)


def test_non_utf8_character_library_is_its_typed_error(tmp_path):
    path = tmp_path / "chars.toml"
    path.write_bytes(b'[characters.m\xe9n]\nheight_m = 1.75\n')
    with pytest.raises(CharacterError, match="UTF-8"):
        load_characters(path)


@pytest.mark.parametrize("loader,error", [(load_body_map_override, BodyMapOverrideError),
                                          (load_characters, CharacterError)])
def test_deeply_nested_toml_is_its_typed_error(tmp_path, loader, error):
    path = tmp_path / "deep.toml"
    path.write_bytes(b"a = " + b"[" * 5000 + b"]" * 5000 + b"\n")  # RecursionError in tomllib
    with pytest.raises(error):
        loader(path)


# ----------------------------------------------------------------------------- magnitudes and scales


@pytest.mark.parametrize("old,new", [(b"OFFSET 0 10 0", b"OFFSET 0 1e308 0"),
                                     (b"1 90 -1 10", b"1 90 -1e300 10")])
def test_bvh_numbers_that_overflow_positions_are_format_errors(old, new):
    data = small_bvh().replace(old, new)
    with pytest.raises(MotionFormatError, match="out of range") as info:
        bvh.parse_bvh(data.decode(), "big.bvh")  # gave non-finite positions
    assert info.value.line == line_of(data, new)


def test_asf_bone_length_that_overflows_is_a_format_error():
    data = SMALL_ASF.replace(b"length 3\n", b"length 1e308\n")
    with pytest.raises(MotionFormatError, match="out of range"):
        parse_asf(data, "big.asf")


@pytest.mark.parametrize("scale", [-1.0, 0.0, float("nan"), float("inf")])
def test_a_given_scale_must_be_positive(tmp_path, scale):
    path = tmp_path / "s.bvh"
    path.write_bytes(small_bvh())
    with pytest.raises(ValueError, match="scale_to_m"):
        load_motion(path, scale_to_m=scale)  # -1 gave a -30 m skeleton
    with pytest.raises(ValueError, match="scale_to_m"):
        bvh.parse_bvh(small_bvh().decode(), "s.bvh", scale_to_m=scale)


def test_asf_with_a_long_documentation_reads_within_the_bound():
    data = SMALL_ASF.replace(b"  three bones\n", b"x\n" * 500_000)  # took 131x its size
    peak, err = peak_bytes(lambda: parse_asf(data, "doc.asf"))
    assert err is None
    assert peak < 50 * len(data)


@pytest.mark.parametrize("reader", [bvh.read_bvh, asf_amc.read_asf])
def test_a_device_is_not_read(reader):
    if not Path("/dev/zero").exists():
        pytest.skip("no /dev/zero")
    with pytest.raises(MotionFormatError, match="regular file"):
        reader("/dev/zero")  # never ends


def test_a_folder_named_like_a_take_is_a_format_error(tmp_path):
    folder = tmp_path / "take.bvh"
    folder.mkdir()
    with pytest.raises(MotionFormatError, match="regular file"):
        load_motion(folder)


@pytest.mark.parametrize("loader,error", [(load_body_map_override, BodyMapOverrideError),
                                          (load_characters, CharacterError)])
def test_a_device_is_not_read_as_toml(loader, error):
    if Path("/dev/zero").exists():
        with pytest.raises(error, match="regular file"):
            loader("/dev/zero")
