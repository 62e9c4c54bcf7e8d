"""drivers.dtrack.parse: the fast paths (whole datagram, per line) give exactly the careful
parser's Frame (compared by repr, so -0.0 vs 0.0 and int vs float count) on well-formed and
mutated datagrams."""

from __future__ import annotations

import sys

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import drivers.dtrack  # noqa: F401 - loads the module
from drivers.dtrack import encode, parse
from test_dtrack_encode import frames
from test_dtrack_parse import GOOD, INSERTS

P = sys.modules["drivers.dtrack.parse"]


def _same(data: bytes):
    fast = parse(data)
    whole = P._whole(data)
    lines = P._parse(data, whole=False)
    careful = P._parse(data, whole=False, lines=False)
    assert repr(lines) == repr(careful), data
    assert repr(fast) == repr(careful), data
    if whole is not None:
        assert repr(whole) == repr(careful), data
        assert careful.errors == ()
    return whole


TYPICAL = (b"fr 123456\r\nts 39596.024831\r\n6dcal 1\r\n6d 1 [0 1.000][326.848 -187.216 1609.503 "
           b"-160.4704 -3.6963 -7.0913][0.911812 -0.038421 0.408806 0.095040 0.988324 -0.119094 "
           b"-0.399457 0.147444 0.904817]\r\n3d 2 [1 1.000][325.500 -180.250 1601.125][2 1.000]"
           b"[351.000 -180.250 1602.125]\r\n")


def test_typical_datagram_takes_the_whole_datagram_path():
    assert _same(TYPICAL) is not None
    assert _same(TYPICAL.replace(b"\r\n", b"\n")) is not None
    assert _same(TYPICAL.replace(b"]\r\n", b"] \r\n")) is not None  # DTrack1
    assert _same(TYPICAL.replace(b"][2", b"] [2")) is not None


def test_values_outside_blocks_are_not_misread():
    for data in [b"fr 1\n3d 1 [1 ]7[2.0 3.0 4.0]\n", b"fr 1\n3d 1 [1 ] 7[2.0 3.0 4.0]\n",
                 b"fr 1\n3d 1 [1 ]7 [2.0 3.0 4.0]\n", b"fr 1\n3d 1 [1 1.0][2.0 3.0 ]7\n",
                 b"fr 1\n3d 1 5[1 ][2.0 3.0 4.0]\n", b"fr 1\n3d 1 [1 1.0][2.0 3.0 4.0]\n5",
                 b"fr\n3d 1 [1 ][1.0 2.0 3.0]\n", b"fr 1\n3d 1 [1 1.0][2.0  3.0]\n7",
                 b"fr 1 \r5\n", b"fr  1\n", b" fr 1\n", b"fr 1\n\n6dcal 2\n", b"fr 01\n6d 01\n",
                 b"fr 1\n3d 1 [1 1.0][2.0 3.0 4.0]] \r\n", b"fr 1\n3d 1 [1 1.0][2.0 3.0 4.0] 7\r\n",
                 b"fr 1\n3d 1 [+1 1.0][2.0 3.0 4.0]\n", b"fr 1\n3d 1 [-0 1.0][2.0 3.0 4.0]\n",
                 b"fr 1\n3d 1 [1 -0][2.0 3.0 4.0]\n", b"fr 99999999999999999999\n",
                 b"fr 1\nts 1e400\n", b"fr 1\nts nan\n", b"fr 1\nts 1e308\n6dcal 1\n3d 1 [1 1e308][1 2 3]\n",
                 b"fr 1\nfr 2\n", b"fr 1\n6d 0\n3d 0\n", b"fr 1\n6d 1\n", b"fr 1\x00\n3d 0\n"]:
        _same(data)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames(), st.sampled_from(["\r\n", "\n", " \r\n"]), st.sampled_from(["", " "]))
def test_fast_paths_equal_careful_on_well_formed_datagrams(frame, eol, sep):
    _same(encode(frame._replace(unknown=()), eol=eol, record_sep=sep))


@st.composite
def common_datagrams(draw):
    """Datagrams of the whole-datagram line types only (so the mutations hit that path)."""
    frame = draw(frames())
    keep = ("fr", "ts", "ts2", "bodies_calibrated", "bodies", "inertial_bodies", "markers",
            "flysticks_v1", "tools_v1", "references_defined", "references", "hands_calibrated")
    frame = frame.__class__(**{k: getattr(frame, k) for k in keep})
    eol = draw(st.sampled_from(["\r\n", "\n", " \r\n", "\r"]))
    return encode(frame, eol=eol, record_sep=draw(st.sampled_from(["", " "])))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(common_datagrams(), st.just(GOOD), st.just(TYPICAL)), st.data())
@example(TYPICAL, None)
def test_fast_paths_equal_careful_on_mutated_datagrams(data, draw):
    buf = bytearray(data)
    if draw is not None:
        for _ in range(draw.draw(st.integers(0, 4))):
            op = draw.draw(st.sampled_from(["insert", "delete", "flip", "swap"]))
            pos = draw.draw(st.integers(0, max(0, len(buf) - 1)))
            if op == "insert":
                buf[pos:pos] = draw.draw(st.sampled_from(INSERTS[:-4] + [b"7", b"0", b"-0", b"e5", b"] ", b" ["]))
            elif op == "delete":
                del buf[pos:pos + draw.draw(st.integers(1, 3))]
            elif op == "flip" and buf:
                buf[pos] = draw.draw(st.sampled_from(b" []\r\n0179.-e+_\t"))
            elif op == "swap" and pos + 1 < len(buf):
                buf[pos], buf[pos + 1] = buf[pos + 1], buf[pos]
    _same(bytes(buf))
