"""drivers.dtrack.encode: byte-exact lines (the manual's examples), and the round trip
encode -> parse reproducing any Frame (hypothesis)."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vrfighter.drivers.dtrack import (Body, CameraStatus, Finger, Flystick, FlystickV1, Frame, Hand, Human,
                            InertialBody, Joint, Marker, Reference, SystemStatus, Tool, ToolV1, Ts2,
                            button_words, encode, encode_lines, parse)
from test_dtrack_parse import EXPECTED, MANUAL


def test_manual_lines_are_reproduced_byte_for_byte():
    frame = parse("".join(line + "\r\n" for line in MANUAL).encode())
    lines = encode_lines(frame)
    # the encoder's order is the manual's; the 6di example separates records with a space
    by_ident = {line.split()[0]: line for line in lines}
    for line in MANUAL:
        ident = line.split()[0]
        if ident == "6di":
            assert encode_lines(Frame(inertial_bodies=frame.inertial_bodies), record_sep=" ") == [line]
        else:
            assert by_ident[ident] == line


def test_manual_datagram_bytes():
    frame = parse("".join(line + "\r\n" for line in MANUAL).encode())
    # every manual line but 6di holds one record, so record_sep=" " only changes 6di
    order = ["fr", "ts", "6d", "6di", "6df", "6dmt2", "6dmtr"]
    expected = "".join(line + "\r\n" for ident in order for line in MANUAL if line.split()[0] == ident)
    assert encode(frame, record_sep=" ") == expected.encode("ascii")
    assert encode(EXPECTED, record_sep=" ") == expected.encode("ascii")


def test_typical_simulator_frame_bytes():
    frame = Frame(fr=17, ts=3600.5, bodies_calibrated=1,
                  bodies=(Body(0, 1.0, (10.0, -2.5, 1500.0), (0.0, 0.0, 90.0),
                               (0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0)),),
                  markers=(Marker(1, 1.0, (1.0, 2.0, 3.0)), Marker(2, 1.0, (-0.0004, 0.0, 1e4))))
    assert encode(frame) == (
        b"fr 17\r\nts 3600.500000\r\n6dcal 1\r\n"
        b"6d 1 [0 1.000][10.000 -2.500 1500.000 0.0000 0.0000 90.0000]"
        b"[0.000000 1.000000 0.000000 -1.000000 0.000000 0.000000 0.000000 0.000000 1.000000]\r\n"
        b"3d 2 [1 1.000][1.000 2.000 3.000][2 1.000][-0.000 0.000 10000.000]\r\n")
    assert encode(frame, eol="\n").count(b"\r") == 0
    assert encode(frame, eol=" \r\n").endswith(b"10000.000] \r\n")
    assert parse(encode(frame, eol=" \r\n", record_sep=" ")) == parse(encode(frame))


def test_every_line_type_and_unknown_lines():
    rot = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    frame = Frame(
        fr=1, ts2=Ts2(1700000000, 5, 900),
        flysticks_calibrated=1, flysticks=(Flystick(0, -1.0, (0.0, 0.0, 0.0), (0.0,) * 9,
                                                     (True, False, True), (0.5, -1.0)),),
        tools_v1=(ToolV1(0, 1.0, 0, (1.0, 2.0, 3.0), rot),),
        hands_calibrated=1, hands=(Hand(0, 1.0, 0, (1.0, 2.0, 3.0), rot, (
            Finger((1.0, 2.0, 3.0), rot, 8.0, 20.0, 30.5, 25.0, 40.25, 30.0),)),),
        humans_calibrated=2, humans=(Human(1, (Joint(0, 1.0, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0), rot),)),),
        status=SystemStatus((4, 1, 5), None, (CameraStatus(1, 2, 3, 4),)),
        unknown=("6dcov 0",))
    r = "1.000000 0.000000 0.000000 0.000000 1.000000 0.000000 0.000000 0.000000 1.000000"
    assert encode_lines(frame) == [
        "fr 1", "ts2 1700000000 5 900",
        "6df2 1 1 [0 -1.000 3 2][0.000 0.000 0.000][" + " ".join(["0.000000"] * 9) + "][5 0.50 -1.00]",
        f"6dmt 1 [0 1.000 0][1.000 2.000 3.000][{r}]",
        "glcal 1",
        f"gl 1 [0 1.000 0 1][1.000 2.000 3.000][{r}][1.000 2.000 3.000][{r}]"
        "[8.000 20.000 30.500 25.000 40.250 30.000]",
        f"6dj 2 1 [1 1][0 1.000][1.0000 2.0000 3.0000 4.0000 5.0000 6.0000][{r}]",
        "st 2 [0 3][4 1 5] [2 1 4][1 2 3 4]",
        "6dcov 0",
    ]
    assert parse(encode(frame)) == frame


def test_button_words():
    assert button_words(()) == []
    assert button_words((True, False, True)) == [5]
    assert button_words([False] * 31 + [True]) == [2 ** 31]
    assert button_words([True] + [False] * 32 + [True]) == [1, 2]


def test_non_finite_values_are_refused_with_the_record_named():
    with pytest.raises(ValueError, match="3d marker 4 pos_mm: cannot encode a non-finite number"):
        encode(Frame(fr=1, markers=(Marker(4, 1.0, (1.0, math.nan, 2.0)),)))
    with pytest.raises(ValueError, match="6d body 2 quality"):
        encode(Frame(bodies=(Body(2, math.inf, (0.0,) * 3, (0.0,) * 3, (0.0,) * 9),)))


# ---- round trip property -----------------------------------------------------------------

def _printed(fmt: str, lo: float, hi: float):
    """Floats already at the print precision ``fmt`` (what parse returns)."""
    return st.floats(lo, hi, allow_nan=False).map(lambda x: float(fmt % x))


ids = st.integers(0, 10_000)
qu = st.one_of(st.just(1.0), st.just(-1.0), _printed("%.3f", -1, 1))
mm = st.tuples(*[_printed("%.3f", -1e5, 1e5)] * 3)
mm4 = st.tuples(*[_printed("%.4f", -1e5, 1e5)] * 3)
deg = st.tuples(*[_printed("%.4f", -180, 180)] * 3)
rot = st.tuples(*[_printed("%.6f", -1, 1)] * 9)
buttons = st.lists(st.booleans(), max_size=70).map(tuple)
joys = st.lists(_printed("%.2f", -1, 1), max_size=8).map(tuple)
cov = st.tuples(*[_printed("%.3e", -1e6, 1e6)] * 6)
small = st.integers(0, 100)


def _section(records, max_size=4):
    return st.one_of(st.none(), st.lists(records, max_size=max_size).map(tuple))


def _counted(records, max_size=4):
    """(count, records) for lines with two counts; both None when the line is absent."""
    return st.one_of(st.just((None, None)), st.tuples(small, st.lists(records, max_size=max_size).map(tuple)))


bodies = st.builds(Body, ids, qu, mm, deg, rot)
inertial = st.builds(InertialBody, ids, st.integers(0, 3), _printed("%.3f", 0, 360), mm, rot)
markers = st.builds(Marker, ids, qu, mm)
flysticks = st.builds(Flystick, ids, qu, mm, rot, buttons, joys)
flysticks_v1 = st.builds(FlystickV1, ids, qu, st.integers(0, 255), mm, deg, rot)
tools = st.builds(Tool, ids, qu, _printed("%.3f", 0, 100), mm, rot, buttons, cov)
tools_v1 = st.builds(ToolV1, ids, qu, st.integers(0, 15), mm, rot)
references = st.builds(Reference, ids, qu, mm, rot)
fingers = st.builds(Finger, mm, rot, *[_printed("%.3f", -1000, 1000)] * 6)
hands = st.builds(Hand, ids, qu, st.integers(0, 1), mm, rot, st.lists(fingers, max_size=5).map(tuple))
joints = st.builds(Joint, ids, qu, mm4, deg, rot)
humans = st.builds(Human, ids, st.lists(joints, max_size=4).map(tuple))
status = st.builds(SystemStatus,
                   st.one_of(st.none(), st.tuples(small, small, small)),
                   st.one_of(st.none(), st.tuples(small, small, small, small, small)),
                   st.one_of(st.none(), st.lists(st.builds(CameraStatus, small, small, small, st.integers(0, 255)),
                                                 max_size=4).map(tuple)))
unknown_line = st.tuples(st.sampled_from(["6dcov", "6dh", "xyz9", "future2"]),
                         st.text(st.characters(min_codepoint=33, max_codepoint=126, blacklist_characters="_"),
                                 max_size=30)).map(lambda t: f"{t[0]} {t[1]}".rstrip())


@st.composite
def frames(draw):
    fc, fs = draw(_counted(flysticks))
    tc, ts_ = draw(_counted(tools))
    rc, rs = draw(_counted(references))
    hc, hs = draw(_counted(humans, 2))
    return Frame(
        fr=draw(st.one_of(st.none(), st.integers(0, 2 ** 32 - 1))),
        ts=draw(st.one_of(st.none(), _printed("%.6f", 0, 86399.999999))),
        ts2=draw(st.one_of(st.none(), st.builds(Ts2, st.integers(0, 2 ** 32), st.integers(0, 999_999),
                                                st.integers(0, 10 ** 6)))),
        bodies_calibrated=draw(st.one_of(st.none(), small)),
        bodies=draw(_section(bodies)),
        inertial_bodies=draw(_section(inertial)),
        markers=draw(_section(markers, 8)),
        flysticks_calibrated=fc, flysticks=fs,
        flysticks_v1=draw(_section(flysticks_v1)),
        tools_calibrated=tc, tools=ts_,
        tools_v1=draw(_section(tools_v1)),
        references_defined=rc, references=rs,
        hands_calibrated=draw(st.one_of(st.none(), small)),
        hands=draw(_section(hands, 2)),
        humans_calibrated=hc, humans=hs,
        status=draw(st.one_of(st.none(), status)),
        unknown=tuple(draw(st.lists(unknown_line, max_size=3))),
    )


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames(), st.sampled_from(["\r\n", "\n", " \r\n"]), st.sampled_from(["", " ", "  ", "\t"]))
def test_round_trip_encode_parse_reproduces_the_frame(frame, eol, sep):
    data = encode(frame, eol=eol, record_sep=sep)
    back = parse(data)
    if frame == Frame(unknown=frame.unknown):  # nothing DTrack in it: an error frame by design
        assert back.errors and back.errors[0].reason.startswith(("empty datagram", "not a DTrack"))
        return
    assert back == frame
    assert encode(back, eol=eol, record_sep=sep) == data
    # a non-ASCII line sends every line through the careful path: same frame, one error more
    careful = parse(data + b"\xff\r\n")
    assert careful._replace(errors=()) == frame
    assert [e.reason for e in careful.errors] == ["non-ASCII byte 0xff"]


def test_every_finite_float_it_writes_reads_back():
    """The largest floats in every number format: none reads back as inf or as an error."""
    from vrfighter.drivers.dtrack import Tool, Flystick, InertialBody, Marker
    big = 1.7976931348623157e308
    for x in (big, -big, 1e308, 9.9995e307, 5e-324, -0.0):
        rot = (x,) * 9
        frame = Frame(fr=1, ts=abs(x), markers=(Marker(1, x, (x, x, x)),),
                      inertial_bodies=(InertialBody(0, 1, x, (x, x, x), rot),),
                      tools_calibrated=1, tools=(Tool(0, x, x, (x, x, x), rot, (), (x,) * 6),),
                      flysticks_calibrated=1, flysticks=(Flystick(0, x, (x, x, x), rot, (), (x,)),))
        back = parse(encode(frame))
        assert back.errors == (), (x, back.errors)
        assert back.tools[0].covariance_mm2[0] == float("%.3e" % x) if abs(x) < 1e308 else x
        assert back.markers[0].pos_mm[0] == float("%.3f" % x)


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_any_finite_float_in_any_format_reads_back_finite(x):
    rot = (x,) * 9
    frame = Frame(fr=1, ts=abs(x), markers=(Marker(1, x, (x, x, x)),),
                  bodies=(Body(0, x, (x, x, x), (x, x, x), rot),),
                  tools_calibrated=1, tools=(Tool(0, x, x, (x, x, x), rot, (True,), (x,) * 6),),
                  flysticks_calibrated=1, flysticks=(Flystick(0, x, (x, x, x), rot, (False,), (x,)),))
    back = parse(encode(frame))
    assert back.errors == (), back.errors
    for value in back.tools[0].covariance_mm2 + back.bodies[0].euler_deg + back.markers[0].pos_mm:
        assert math.isfinite(value)
