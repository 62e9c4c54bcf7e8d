"""The cluster's frame state and control messages: round trips bit for bit, and every malformed
or oversized message is refused with a StateError (a node drops and counts it, never crashes)."""

from __future__ import annotations

import numpy as np
import pytest

msgpack = pytest.importorskip("msgpack")
from hypothesis import given, settings, strategies as st  # noqa: E402

from vrfighter.runtime.cluster.protocol import (NodeMessage, Swap, decode_node, decode_swap, encode_node,  # noqa: E402
                                                encode_swap)
from vrfighter.runtime.cluster.state import (MAX_MESSAGE_BYTES, FrameState, Hud, StateError, decode_state,  # noqa: E402, I001
                                             encode_state, from_session, to_wire)


def _state(**kw) -> FrameState:
    rng = np.random.default_rng(3)
    joints = rng.normal(size=(22, 3))
    parents = np.array([-1] + list(range(21)))
    base = dict(frame_id=7, t=1.25, left_eye=(-0.03, 1.6, 1.5), right_eye=(0.03, 1.6, 1.5), joints=joints,
                parents=parents, character="Bruce", colour=(0.9, 0.4, 0.1), head_target=(0.0, 1.65, 1.5),
                strike_target=None, hud=Hud(16.7, "ok", "guard", "Bruce", 0.012), scene={"paused": False, "n": 3})
    base.update(kw)
    return FrameState(**base)


def test_round_trip_is_bit_exact():
    s = _state()
    back = decode_state(encode_state(s))
    assert back == s
    assert back.joints.tobytes() == np.asarray(s.joints, "<f8").tobytes()
    assert back.parents.tolist() == s.parents.tolist()
    assert back.hud == s.hud and back.scene == {"paused": False, "n": 3} and back.strike_target is None


def test_a_22_joint_state_is_small():
    assert len(encode_state(_state())) < 1200


def _wire_with(**changes) -> bytes:
    doc = to_wire(_state())
    doc.update(changes)
    return msgpack.packb(doc, use_bin_type=True)


@pytest.mark.parametrize("changes, field", [
    ({"v": 2}, "v"),
    ({"id": -1}, "id"),
    ({"id": True}, "id"),
    ({"t": float("nan")}, "t"),
    ({"le": [0.0, 1.0]}, "le"),
    ({"re": [0.0, float("inf"), 1.0]}, "re[1]"),
    ({"j": b"\x00" * 23}, "j"),
    ({"p": b"\x00\x00"}, "p"),
    ({"j": np.full((22, 3), np.nan).tobytes()}, "j"),
    ({"p": np.array([-1] + [5] * 21, "<i2").tobytes()}, "p"),
    ({"ch": 5}, "ch"),
    ({"ch": "x" * 500}, "ch"),
    ({"hud": [1.0, "ok"]}, "hud"),
    ({"sc": {"k": [1, 2]}}, "sc.k"),
    ({"extra": 1}, "extra"),
])
def test_malformed_fields_are_named(changes, field):
    with pytest.raises(StateError) as err:
        decode_state(_wire_with(**changes))
    assert err.value.field == field


def test_oversized_and_garbage_messages_are_refused():
    with pytest.raises(StateError, match="at most"):
        decode_state(b"\x00" * (MAX_MESSAGE_BYTES + 1))
    for junk in (b"", b"\xc1", b"\x91\x01", msgpack.packb([1, 2, 3]), msgpack.packb({1: 2})):
        with pytest.raises(StateError):
            decode_state(junk)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_crash_the_decoder(data):
    try:
        decode_state(data)
    except StateError:
        pass
    try:
        decode_node(data)
    except StateError:
        pass


def test_control_messages_round_trip_and_validate():
    m = NodeMessage("ready", "front", 12345, frame=9, screens=("front",), latency_s=0.0004, shown=(8, 8, 12.5))
    assert decode_node(encode_node(m)) == m
    assert decode_swap(encode_swap(Swap(9, ("left",), "deadline"))) == Swap(9, ("left",), "deadline")
    for bad in ({"k": "ready", "node": "a", "inst": 1}, {"k": "nope", "node": "a", "inst": 1},
                {"k": "hb", "node": "", "inst": 1}, {"k": "hb", "node": "a", "inst": -2}):
        with pytest.raises(StateError):
            decode_node(msgpack.packb(bad))


def test_from_session_takes_the_render_steps_values():
    from vrfighter.runtime.render.hud import HudState

    s = from_session(3, 0.05, (np.array([-0.03, 1.6, 1.5]), np.array([0.03, 1.6, 1.5])), np.zeros((2, 3)),
                     np.array([-1, 0]), "Bruce", head_target=np.array([0.0, 1.65, 1.5]),
                     hud=HudState(16.0, "ok", "guard", "Bruce", None), scene={"paused": True})
    back = decode_state(encode_state(s))
    assert back == s and back.hud.tracker == "ok" and back.strike_target is None and back.scene == {"paused": True}
