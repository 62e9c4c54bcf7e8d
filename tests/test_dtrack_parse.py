"""drivers.dtrack.parse: the manual's example lines field by field, real-controller quirks,
malformed lines (line, column, reason), and fuzzing (never raises, never hangs)."""

from __future__ import annotations

import locale
import math
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vrfighter.drivers.dtrack import (Body, CameraStatus, Finger, Flystick, FlystickV1, Frame, Hand, Human,
                            InertialBody, Joint, Marker, ParseError, Reference, SystemStatus, Tool,
                            Ts2, parse)

# The DTrack2 manual's examples (Technical Appendix B), as in ../shared/docs/dtrack.md §4.
MANUAL = [
    "fr 21753",
    "ts 39596.024831",
    "6d 1 [0 1.000][326.848 -187.216 109.503 -160.4704 -3.6963 -7.0913][-0.940508 -0.339238 "
    "-0.019025 0.333599 -0.932599 0.137735 -0.064467 0.123194 0.990286]",
    "6df 1 [0 1.000 2][261.103 116.520 41.085 19.6522 -57.3530 116.5992][-0.241543 0.968868 "
    "-0.054332 -0.482366 -0.168461 -0.859619 -0.842010 -0.181427 0.508039]",
    "6dmt2 1 1 [0 1.000 4 2.000][326.848 -187.216 109.503][0.911812 -0.038421 0.408806 0.095040 "
    "0.988324 -0.119094 -0.399457 0.147444 0.904817][0][8.178e-04 9.166e-04 1.084e-03 4.463e-02 "
    "9.025e-03 1.286e-02]",
    "6dmtr 1 1 [0 1.000][-485.245 -67.217 -38.328][0.681257 -0.315034 0.660790 -0.477531 -0.875410 "
    "0.074967 0.554845 -0.366620 -0.746817]",
    "6di 2 [0 1 2.135][326.848 -187.216 109.503][-0.940508 -0.339238 -0.019025 0.333599 -0.932599 "
    "0.137735 -0.064467 0.123194 0.990286] [1 0 0.000][0.000 0.000 0.000][0.000000 0.000000 "
    "0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000]",
]
DOC = Path(__file__).resolve().parents[2] / "shared" / "docs" / "dtrack.md"

ROT_6D = (-0.940508, -0.339238, -0.019025, 0.333599, -0.932599, 0.137735, -0.064467, 0.123194, 0.990286)
ROT_6DF = (-0.241543, 0.968868, -0.054332, -0.482366, -0.168461, -0.859619, -0.842010, -0.181427, 0.508039)
ROT_6DMT2 = (0.911812, -0.038421, 0.408806, 0.095040, 0.988324, -0.119094, -0.399457, 0.147444, 0.904817)
ROT_6DMTR = (0.681257, -0.315034, 0.660790, -0.477531, -0.875410, 0.074967, 0.554845, -0.366620, -0.746817)

EXPECTED = Frame(
    fr=21753,
    ts=39596.024831,
    bodies=(Body(0, 1.0, (326.848, -187.216, 109.503), (-160.4704, -3.6963, -7.0913), ROT_6D),),
    flysticks_v1=(FlystickV1(0, 1.0, 2, (261.103, 116.520, 41.085), (19.6522, -57.3530, 116.5992), ROT_6DF),),
    tools_calibrated=1,
    tools=(Tool(0, 1.0, 2.0, (326.848, -187.216, 109.503), ROT_6DMT2, (False, False, False, False),
                (8.178e-04, 9.166e-04, 1.084e-03, 4.463e-02, 9.025e-03, 1.286e-02)),),
    references_defined=1,
    references=(Reference(0, 1.0, (-485.245, -67.217, -38.328), ROT_6DMTR),),
    inertial_bodies=(InertialBody(0, 1, 2.135, (326.848, -187.216, 109.503), ROT_6D),
                     InertialBody(1, 0, 0.0, (0.0, 0.0, 0.0), (0.0,) * 9)),
)


def _datagram(lines, eol="\r\n") -> bytes:
    return "".join(line + eol for line in lines).encode("ascii")


def _fields(frame: Frame) -> dict:
    return {k: v for k, v in frame._asdict().items() if v not in (None, ())}


# ---- the manual's examples ---------------------------------------------------------------

def test_manual_lines_match_the_protocol_notes():
    if not DOC.is_file():
        pytest.skip(f"{DOC} not present")
    block = DOC.read_text().split("## 4. Example packets")[1].split("```")[1].strip().splitlines()
    assert block == MANUAL


def test_manual_datagram_decodes_every_field():
    frame = parse(_datagram(MANUAL))
    assert frame == EXPECTED
    assert frame.errors == () and frame.unknown == ()


@pytest.mark.parametrize("line", MANUAL)
def test_each_manual_line_alone(line):
    frame = parse(_datagram([line]))
    assert frame.errors == ()
    ident = line.split()[0]
    expected_fields = {
        "fr": ["fr"], "ts": ["ts"], "6d": ["bodies"], "6df": ["flysticks_v1"],
        "6dmt2": ["tools_calibrated", "tools"], "6dmtr": ["references_defined", "references"],
        "6di": ["inertial_bodies"]}[ident]
    assert _fields(frame) == {k: getattr(EXPECTED, k) for k in expected_fields}


def test_manual_6d_body_accessors():
    body = parse(_datagram(MANUAL)).body(0)
    assert body.id == 0 and body.quality == 1.0 and body.tracked
    assert body.pos_mm == (326.848, -187.216, 109.503)
    np.testing.assert_array_equal(body.pos_m, np.array([326.848, -187.216, 109.503]) / 1000)
    assert body.euler_deg == (-160.4704, -3.6963, -7.0913)
    r = body.rot_matrix
    # column-major: the first three values are the first column
    np.testing.assert_array_equal(r[:, 0], [-0.940508, -0.339238, -0.019025])
    np.testing.assert_array_equal(r[0], [-0.940508, 0.333599, -0.064467])
    assert body.rot_rows == ((-0.940508, 0.333599, -0.064467), (-0.339238, -0.932599, 0.123194),
                             (-0.019025, 0.137735, 0.990286))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=3e-6)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=3e-6)


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_manual_6df_matrix_is_rx_ry_rz_of_its_angles():
    """dtrack.md §1: for the manual's 6df example R = Rx(a1)·Ry(a2)·Rz(a3) (print precision)."""
    stick = parse(_datagram(MANUAL)).flysticks_v1[0]
    a1, a2, a3 = np.radians(stick.euler_deg)
    np.testing.assert_allclose(stick.rot_matrix, _rx(a1) @ _ry(a2) @ _rz(a3), atol=2e-6)
    assert stick.buttons == (False, True, False, False, False, False, False, False)
    assert stick.joysticks == (0.0, 0.0)


def test_manual_6dmt2_covariance_matrix():
    tool = parse(_datagram(MANUAL)).tools[0]
    np.testing.assert_array_equal(tool.covariance_matrix_mm2, [
        [8.178e-04, 9.166e-04, 1.084e-03], [9.166e-04, 4.463e-02, 9.025e-03],
        [1.084e-03, 9.025e-03, 1.286e-02]])


def test_manual_6di_untracked_body_appears():
    bodies = parse(_datagram(MANUAL)).inertial_bodies
    assert [b.tracked for b in bodies] == [True, False]
    assert bodies[0].state == 1 and bodies[0].drift_deg == 2.135


# ---- the other line types ----------------------------------------------------------------

def test_flystick_6df2_real_output():
    # as published from a real controller (Flystick2: 6 buttons, 2 joystick values)
    line = ("6df2 1 1 [0 1.000 6 2][-48.603 -122.146 -389.220][0.175884 0.118374 -0.977268 0.887803 "
            "0.409816 0.209422 0.425290 -0.904455 -0.033013][0 0.00 0.00]")
    frame = parse(_datagram(["fr 24981717", line]))
    assert frame.errors == ()
    assert frame.flysticks_calibrated == 1
    assert frame.flysticks == (Flystick(0, 1.0, (-48.603, -122.146, -389.220), (
        0.175884, 0.118374, -0.977268, 0.887803, 0.409816, 0.209422, 0.425290, -0.904455, -0.033013),
        (False,) * 6, (0.0, 0.0)),)


def test_flystick_6df2_untracked_keeps_buttons_and_joysticks():
    line = "6df2 2 2 [0 -1.000 8 3][0.000 0.000 0.000][" + " ".join(["0.000000"] * 9) + \
           "][37 -0.50 1.00 0.25] [1 1.000 0 0][1.000 2.000 3.000][" + " ".join(["1.000000"] * 9) + "][]"
    sticks = parse(_datagram(["fr 1", line])).flysticks
    assert not sticks[0].tracked
    assert sticks[0].buttons == (True, False, True, False, False, True, False, False)  # 37 = 0b100101
    assert sticks[0].joysticks == (-0.5, 1.0, 0.25)
    np.testing.assert_array_equal(sticks[0].rot_matrix, np.zeros((3, 3)))
    assert sticks[1].buttons == () and sticks[1].joysticks == ()


def test_flystick_6df2_more_than_32_buttons_uses_two_words():
    line = ("6df2 1 1 [0 1.000 40 0][0.000 0.000 0.000][1 0 0 0 1 0 0 0 1][2147483649 255]")
    stick = parse(_datagram(["fr 1", line])).flysticks[0]
    expected = [False] * 40
    expected[0] = expected[31] = True
    for i in range(32, 40):
        expected[i] = True
    assert stick.buttons == tuple(expected)


def test_6df_hat_switch_bits():
    rot = " ".join(["0"] * 9)
    line = f"6df 2 [0 1.000 160][0 0 0 0 0 0][{rot}][1 1.000 80][0 0 0 0 0 0][{rot}]"
    a, b = parse(_datagram(["fr 1", line])).flysticks_v1
    assert a.joysticks == (-1.0, 0.0)      # 0x20 + 0x80: -1 wins as in the SDK
    assert b.joysticks == (0.0, -1.0)      # 0x40 + 0x10
    assert a.buttons[5] and a.buttons[7] and not a.buttons[0]


def test_3d_markers_and_6dcal():
    frame = parse(_datagram(["fr 7", "6dcal 3", "3d 2 [12 1.000][1.000 2.000 3.000][13 1.000][-4.500 0.000 1e3]"]))
    assert frame.bodies_calibrated == 3
    assert frame.markers == (Marker(12, 1.0, (1.0, 2.0, 3.0)), Marker(13, 1.0, (-4.5, 0.0, 1000.0)))
    np.testing.assert_array_equal(frame.markers[1].pos_m, [-0.0045, 0.0, 1.0])


def test_ts2():
    frame = parse(_datagram(["fr 1", "ts2 1700000000 250000 1200"]))
    assert frame.ts2 == Ts2(1700000000, 250000, 1200)
    assert frame.seconds_of_day == (1700000000 % 86400) + 0.25
    assert frame.ts is None


def test_gl_hand_with_three_fingers():
    rot = " ".join(["1.000000", "0.000000", "0.000000", "0.000000", "1.000000", "0.000000",
                    "0.000000", "0.000000", "1.000000"])
    fingers = "".join(f"[{i}.000 2.000 3.000][{rot}][7.000 20.000 10.000 25.000 15.000 30.000]" for i in range(3))
    frame = parse(_datagram(["fr 1", "glcal 2", f"gl 1 [1 1.000 1 3][100.000 200.000 300.000][{rot}]{fingers}"]))
    assert frame.errors == ()
    assert frame.hands_calibrated == 2
    identity = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    assert frame.hands == (Hand(1, 1.0, 1, (100.0, 200.0, 300.0), identity, tuple(
        Finger((float(i), 2.0, 3.0), identity, 7.0, 20.0, 10.0, 25.0, 15.0, 30.0) for i in range(3))),)


def test_6dj_human_model():
    # joint layout as published (ART-Human): [id nj] then per joint [jid qu][x y z a b c][b0..b8]
    rot = "0.994524 -0.104505 0.000000 0.104505 0.994524 -0.000000 0.000000 0.000000 1.000000"
    line = (f"6dj 1 1 [0 2][0 1.000][-8.0677 -173.6933 995.9617 -0.0000 0.0000 -5.9987][{rot}]"
            f"[1 -1.000][0.0000 0.0000 0.0000 0.0000 0.0000 0.0000][{rot}]")
    frame = parse(_datagram(["fr 1", line]))
    assert frame.errors == ()
    r = (0.994524, -0.104505, 0.0, 0.104505, 0.994524, -0.0, 0.0, 0.0, 1.0)
    assert frame.humans_calibrated == 1
    assert frame.humans == (Human(0, (
        Joint(0, 1.0, (-8.0677, -173.6933, 995.9617), (-0.0, 0.0, -5.9987), r),
        Joint(1, -1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), r))),)


def test_st_system_status():
    frame = parse(_datagram(["fr 1", "st 3 [0 3][4 1 5] [1 5][0 1 2 3 4] [2 2 4][1 10 8 200][2 12 7 190]"]))
    assert frame.errors == ()
    assert frame.status == SystemStatus((4, 1, 5), (0, 1, 2, 3, 4),
                                        (CameraStatus(1, 10, 8, 200), CameraStatus(2, 12, 7, 190)))


def test_zero_counts_are_present_but_empty():
    frame = parse(_datagram(["fr 5", "6d 0", "3d 0", "6df2 1 0", "6dmtr 2 0", "gl 0", "6dj 1 0"]))
    assert frame.errors == ()
    assert frame.bodies == () and frame.markers == () and frame.flysticks == ()
    assert frame.flysticks_calibrated == 1 and frame.references_defined == 2
    assert frame.hands == () and frame.humans == () and frame.humans_calibrated == 1
    assert frame.inertial_bodies is None  # absent, not empty


def test_unknown_identifiers_are_kept_verbatim():
    frame = parse(_datagram(["fr 1", "6dcov 1 [0 1.0 2.0 3.0][" + " ".join(["0"] * 21) + "]", "6dh 0"]))
    assert frame.errors == ()
    assert frame.unknown == ("6dcov 1 [0 1.0 2.0 3.0][" + " ".join(["0"] * 21) + "]", "6dh 0")


# ---- what real controllers send ----------------------------------------------------------

def test_line_ends_crlf_lf_cr_and_dtrack1_trailing_space_are_equal():
    crlf = parse(_datagram(MANUAL, "\r\n"))
    assert parse(_datagram(MANUAL, "\n")) == crlf
    assert parse(_datagram(MANUAL, "\r")) == crlf
    assert parse(_datagram(MANUAL, " \r\n")) == crlf  # DTrack1 writes '] \r\n'
    assert parse(_datagram(MANUAL, "\r\n\r\n")) == crlf  # blank lines
    assert parse(_datagram(MANUAL, "\r\n")[:-2]) == crlf  # no end on the last line
    assert crlf == EXPECTED


def test_space_between_records_and_blocks():
    spaced = [line.replace("][", "] [") for line in MANUAL]
    assert parse(_datagram(spaced)) == EXPECTED
    tight = [line.replace("] [", "][") for line in MANUAL]
    assert parse(_datagram(tight)) == EXPECTED


def test_extra_blanks_and_tabs_inside_blocks():
    line = "6d 1  [ 0  1.000 ]\t[326.848 -187.216\t109.503 -160.4704 -3.6963 -7.0913 ][" + \
           " ".join(str(v) for v in ROT_6D) + "]"
    assert parse(_datagram(["fr 1", line])).bodies == EXPECTED.bodies


def test_empty_blocks_after_the_last_record_are_ignored():
    frame = parse(_datagram(["fr 1", MANUAL[2] + "[]", "3d 0 []", "6dmtr 1 0 [] []"]))
    assert frame.errors == ()
    assert frame.bodies == EXPECTED.bodies and frame.markers == () and frame.references == ()


def test_extra_values_in_a_block_are_ignored():
    line = MANUAL[2].replace("[0 1.000]", "[0 1.000 7 8]").replace("0.990286]", "0.990286 5.5]")
    assert parse(_datagram(["fr 1", line])).bodies == EXPECTED.bodies


def test_nul_ends_the_datagram():
    frame = parse(_datagram(MANUAL) + b"\0\xff garbage [[[")
    assert frame == EXPECTED


def test_number_forms_python_accepts_in_the_c_locale():
    frame = parse(b"fr 0021753\r\n3d 1 [1 +1][1e2 -.5 5.]\r\n")
    assert frame.errors == ()
    assert frame.fr == 21753  # leading zeros are decimal, never octal
    assert frame.markers == (Marker(1, 1.0, (100.0, -0.5, 5.0)),)


def test_independent_of_the_process_locale():
    for name in ("de_DE.UTF-8", "de_DE.utf8", "fr_FR.UTF-8", "de_DE"):
        try:
            old = locale.setlocale(locale.LC_NUMERIC)
            locale.setlocale(locale.LC_ALL, name)
            break
        except locale.Error:
            continue
    else:
        old = None
    try:
        assert parse(_datagram(MANUAL)) == EXPECTED
        comma = parse(b"fr 1\r\nts 39596,024831\r\n")
        assert comma.ts is None and comma.errors[0].line == 2
    finally:
        if old is not None:
            locale.setlocale(locale.LC_ALL, "C")
    if old is None:
        pytest.skip("no decimal-comma locale installed; checked in the C locale only")


# ---- malformed lines ---------------------------------------------------------------------

def _one_error(lines, bad_index):
    """Parse, check that only line ``bad_index`` failed and every other line was kept."""
    frame = parse(_datagram(lines))
    assert len(frame.errors) == 1, frame.errors
    good = parse(_datagram([l for i, l in enumerate(lines) if i != bad_index]))
    assert frame._replace(errors=()) == good
    return frame.errors[0]


def test_bad_number_names_line_and_column():
    bad = MANUAL[2].replace("109.503", "1O9.503")
    err = _one_error(MANUAL[:2] + [bad] + MANUAL[3:], 2)
    assert err == ParseError(3, bad.index("1O9.503") + 1, "6d: not a number: '1O9.503'")


def test_count_larger_than_the_records():
    bad = MANUAL[2].replace("6d 1", "6d 2")
    err = _one_error(MANUAL[:2] + [bad], 2)
    assert err == ParseError(3, len(bad) + 1, "6d: line ends early: fewer blocks than its counts need")


def test_more_blocks_than_the_count():
    bad = "3d 1 [1 1.000][1 2 3][2 1.000][4 5 6]"
    err = _one_error(["fr 1", bad], 1)
    assert err == ParseError(2, bad.index("[2 ") + 1, "3d: more blocks than its counts say")


def test_missing_closing_bracket():
    bad = MANUAL[2][:-1]  # truncated: the matrix block never closes
    err = _one_error(["fr 1", bad], 1)
    assert err == ParseError(2, bad.rindex("[") + 1, "6d: block not closed: missing ']'")


def test_too_few_values_in_a_block():
    bad = "3d 1 [1 1.000][1.0 2.0]"
    err = _one_error(["fr 1", bad], 1)
    assert err == ParseError(2, len(bad), "3d: block has 2 values, 3 needed")


def test_text_between_blocks():
    bad = "3d 1 [1 1.000]x[1.0 2.0 3.0]"
    err = _one_error(["fr 1", bad], 1)
    assert err == ParseError(2, bad.index("x") + 1, "3d: unexpected text 'x' after ']'")


def test_bad_header_values():
    assert _one_error(["fr 1", "6d x"], 1) == ParseError(2, 4, "6d: number of bodies is not an integer: 'x'")
    assert _one_error(["fr 1", "6d -1"], 1) == ParseError(2, 4, "6d: number of bodies is negative: '-1'")
    assert _one_error(["fr 1", "6d"], 1) == ParseError(2, 3, "6d: missing number of bodies")
    assert _one_error(["ts 1.5", "fr 1 2"], 1) == ParseError(2, 6, "fr: unexpected value '2' after the frame counter")
    assert _one_error(["fr 1", "ts 12:00"], 1) == ParseError(2, 4, "ts: not a number: '12:00'")


def test_non_finite_and_out_of_range_numbers():
    for text in ("nan", "inf", "-Infinity", "1e400"):
        bad = f"3d 1 [1 1.000][1.0 {text} 3.0]"
        err = _one_error(["fr 1", bad], 1)
        assert err == ParseError(2, bad.index(text) + 1, f"3d: not a finite number: {text!r}")


def test_underscore_digit_separators_are_rejected():
    err = _one_error(["fr 1", "3d 1 [1 1.000][1_000.0 2.0 3.0]"], 1)
    assert err == ParseError(2, 17, "'_' is not allowed in DTrack output")


def test_non_ascii_bytes_are_an_error_on_their_line_only():
    frame = parse(b"fr 1\r\n3d 1 [1 1.000][1.0 2.0 \xff3.0]\r\n6dcal 2\r\n")
    assert frame.fr == 1 and frame.bodies_calibrated == 2 and frame.markers is None
    assert frame.errors == (ParseError(2, 24, "non-ASCII byte 0xff"),)


def test_duplicate_line_is_an_error():
    err = _one_error(["fr 1", "6dcal 1", "fr 2"], 2)
    assert err == ParseError(3, 1, "fr: second 'fr' line in one datagram")


def test_garbage_line_inside_a_dtrack_datagram():
    err = _one_error(["fr 1", "### hello", "6dcal 1"], 1)
    assert err == ParseError(2, 1, "line does not start with an identifier: '### hello'")


@pytest.mark.parametrize("data, reason", [
    (b"", "empty datagram"),
    (b"\r\n \r\n", "empty datagram"),
    (b"GET / HTTP/1.1\r\nHost: x\r\n\r\n",
     "not a DTrack datagram: no line starts with a DTrack identifier (fr, ts, 6d, 3d, ...)"),
    (b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR",
     "not a DTrack datagram: no line starts with a DTrack identifier (fr, ts, 6d, 3d, ...)"),
])
def test_not_dtrack_is_an_error_frame(data, reason):
    assert parse(data) == Frame(errors=(ParseError(1, 1, reason),))


def test_error_list_is_bounded():
    frame = parse(b"fr 1\n" + b"6d x\n" * 500)
    assert len(frame.errors) == 101
    assert frame.errors[-1].reason == "400 further errors not listed"


# ---- fuzzing -----------------------------------------------------------------------------

def _check_total(data: bytes) -> Frame:
    frame = parse(data)
    assert isinstance(frame, Frame)
    for err in frame.errors:
        assert "internal parser error" not in err.reason, (data, err)
        assert err.line >= 1 and err.column >= 1
    return frame


GOOD = _datagram(MANUAL + [
    "6dcal 4", "3d 2 [1 1.000][1.0 2.0 3.0][2 1.000][4.0 5.0 6.0]",
    "6df2 1 1 [0 1.000 6 2][-48.603 -122.146 -389.220][0.175884 0.118374 -0.977268 0.887803 0.409816 "
    "0.209422 0.425290 -0.904455 -0.033013][5 0.50 -1.00]",
    "gl 1 [1 1.000 1 1][1 2 3][1 0 0 0 1 0 0 0 1][1 2 3][1 0 0 0 1 0 0 0 1][1 2 3 4 5 6]",
    "6dj 1 1 [0 1][0 1.000][1 2 3 4 5 6][1 0 0 0 1 0 0 0 1]",
    "st 3 [0 3][4 1 5] [1 5][0 1 2 3 4] [2 1 4][1 10 8 200]", "ts2 1 2 3"])
INSERTS = [b"[", b"]", b"][", b" ", b"\r\n", b"\n", b"nan", b"inf", b"-inf", b"1e999", b"9" * 5000,
           b"-", b".", b"\xff", b"\xc3\x28", b"\xe2\x82", b"\0", b"_", b"\t", b"]]]]", b"[[[["]


def test_good_fuzz_seed_parses_cleanly():
    assert _check_total(GOOD).errors == ()


@settings(max_examples=400, deadline=1000, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzz_mutations_of_a_real_datagram(data):
    buf = bytearray(GOOD)
    for _ in range(data.draw(st.integers(1, 6))):
        op = data.draw(st.sampled_from(["truncate", "insert", "delete", "flip", "replace_number"]))
        pos = data.draw(st.integers(0, max(0, len(buf) - 1)))
        if op == "truncate":
            del buf[pos:]
        elif op == "insert":
            buf[pos:pos] = data.draw(st.sampled_from(INSERTS))
        elif op == "delete":
            del buf[pos:pos + data.draw(st.integers(1, 20))]
        elif op == "flip" and buf:
            buf[pos] = data.draw(st.integers(0, 255))
        elif op == "replace_number":
            text = bytes(buf)
            start = text.find(b" ", pos)
            if start >= 0:
                end = start + 1
                while end < len(text) and text[end:end + 1] not in b" []\r\n":
                    end += 1
                buf[start + 1:end] = data.draw(st.sampled_from(
                    [b"nan", b"inf", b"1e400", b"-0", b"99999999999999999999999", b"1,5", b"0x1f",
                     b"", b"1e", b"--1", b"\xff\xfe"]))
    _check_total(bytes(buf))


@settings(max_examples=300, deadline=1000)
@given(st.binary(max_size=2000))
def test_fuzz_random_bytes(data):
    _check_total(data)


@settings(max_examples=200, deadline=1000)
@given(st.text(alphabet="fr ts6d3ilmjcalg2[]0123456789.-e \r\n", max_size=400))
def test_fuzz_dtrack_alphabet(text):
    _check_total(text.encode("ascii"))


def test_32_kib_garbage_and_huge_counts_finish_quickly():
    rng = np.random.default_rng(7)
    cases = [
        rng.integers(0, 256, 32768, dtype=np.uint8).tobytes(),
        bytes(rng.choice(list(b"[] 0123456789.\r\n"), 32768).astype(np.uint8)),
        b"fr 1\r\n" + b"[" * 32000,
        b"fr 1\r\n6d 99999999999999999999 " + b"[0 1][1 2 3 4 5 6][1 2 3 4 5 6 7 8 9]" * 500,
        b"fr 1\r\n3d 1000000000 [1 1.0][1 2 3]\r\n",
        b"fr 1\r\n6df2 1 1 [0 1.000 999999999 999999999][0 0 0][0 0 0 0 0 0 0 0 0][1]\r\n",
        b"fr 1\r\ngl 1 [1 1.000 1 999999999][1 2 3][1 0 0 0 1 0 0 0 1]\r\n",
        b"fr 1\r\n6d 1 [0 1.000][" + b"1 " * 16000 + b"]\r\n",
        b"fr " + b"9" * 32000,
        (b"fr 1\r\n" + b"3d 1 [1 1.0][1 2 3]\r\n" * 1500)[:32768],
    ]
    for data in cases:
        start = time.perf_counter()
        _check_total(data)
        assert time.perf_counter() - start < 1.0, data[:40]


@pytest.mark.parametrize("kind", ["3d", "6d"])
@pytest.mark.parametrize("bad", ["x", "nan", "-1", "1" * 19, "", "1e999"])
def test_a_flaw_in_a_long_line_is_located_as_in_a_short_one(kind, bad):
    """The careful path converts a long line's columns in bulk and finds a flaw in chunks: the
    error it reports is the one for the same records read up to the flawed one."""
    rec = {"3d": ["1", "1.0", "|", "1", "2", "3", "|"],
           "6d": ["0", "1", "|"] + ["1"] * 6 + ["|"] + ["0.5"] * 9 + ["|"]}[kind]
    values = [k for k, t in enumerate(rec) if t != "|"]

    def line(records, count):
        text = ""
        for r in records:
            text += "".join("[" + b.strip() + "]" for b in " ".join(r).split("|")[:-1])
        return f"fr 1\r\n{kind} {count} {text}\r\n".encode()

    for at in (100, 127, 128, 129, 299):
        for column in (values[0], values[1], values[-1]):
            records = [list(rec) for _ in range(300)]
            records[at][column] = bad
            records[min(at + 5, 299)][values[-1]] = "y"  # a later flaw is not the one reported
            long = parse(line(records, 300))
            short = parse(line(records[:at + 1], at + 1))
            if not short.errors:  # a valid value here (-1 as a quality): the later flaw counts
                short = parse(line(records[:at + 6], at + 6))
            assert long.errors and long.errors[0] == short.errors[0], (at, column)
