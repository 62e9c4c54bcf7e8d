"""The control messages between the master and its nodes (msgpack maps, validated on decode).

Node -> master (DEALER -> ROUTER), one map per message:

- ``hello``: the node started (``node`` its name, ``inst`` a random number new at every start,
  ``screens`` the screens it drives);
- ``ready``: frame ``frame`` is drawn and waits for its swap; it carries the fan-out latency of
  that frame's state (``lat``, seconds from the master's send to the node's receive, measured on
  one machine's monotonic clock; meaningless across machines) and what the node presented last
  (``shown``: ``[frame shown, swap frame that released it, monotonic time of the swap, s]``);
- ``hb``: a heartbeat (also carries ``shown``), sent when nothing else was sent for a heartbeat
  period; ``bye``: the node is leaving.

Master -> nodes: the states on PUB, :data:`TOPIC_STATE` ``[topic, send time (float64 LE, the
master's monotonic clock, s), state]``; the swaps on ROUTER -> DEALER, one frame each:
``{"frame": N, "late": [names], "why": "all" | "deadline" | "lost" | "superseded"}``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from .wire import StateError, unpack_limited

TOPIC_STATE = b"S"
KINDS = ("hello", "ready", "hb", "bye")
MAX_NAME = 64
_TIME = struct.Struct("<d")


@dataclass(frozen=True)
class NodeMessage:
    """A decoded node -> master message (see the module docstring for the fields)."""

    kind: str
    node: str
    inst: int
    frame: int | None = None
    screens: tuple[str, ...] = ()
    latency_s: float | None = None
    shown: tuple[int, int, float] | None = None


@dataclass(frozen=True)
class Swap:
    """The master's release of frame ``frame``: ``late`` nodes missed its deadline; ``why`` says
    what released it (``all`` ready, the ``deadline``, the last missing node ``lost``, or the next
    frame arriving first: ``superseded``)."""

    frame: int
    late: tuple[str, ...] = ()
    why: str = "all"
    #: the nodes the barrier waited for (master side only, not sent; None: not known)
    expected: tuple[str, ...] | None = field(default=None, compare=False)


def encode_node(msg: NodeMessage) -> bytes:
    import msgpack

    doc = {"k": msg.kind, "node": msg.node, "inst": msg.inst}
    if msg.frame is not None:
        doc["frame"] = msg.frame
    if msg.screens:
        doc["screens"] = list(msg.screens)
    if msg.latency_s is not None:
        doc["lat"] = msg.latency_s
    if msg.shown is not None:
        doc["shown"] = list(msg.shown)
    return msgpack.packb(doc, use_bin_type=True)


def _int(value, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise StateError(where, "expected an integer >= 0")
    return value


def _float(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value:
        raise StateError(where, "expected a number")
    return float(value)


def _name(value, where: str) -> str:
    if not isinstance(value, str) or not 0 < len(value) <= MAX_NAME:
        raise StateError(where, f"expected a name of 1..{MAX_NAME} characters")
    return value


def decode_node(data: bytes) -> NodeMessage:
    """Bytes from a node -> :class:`NodeMessage`; raises :class:`StateError` if malformed."""
    doc = unpack_limited(data)
    if not isinstance(doc, dict):
        raise StateError("", "a node message is a map")
    kind = doc.get("k")
    if kind not in KINDS:
        raise StateError("k", f"expected one of {', '.join(KINDS)}, got {kind!r}")
    node = _name(doc.get("node"), "node")
    inst = _int(doc.get("inst"), "inst")
    frame = None if doc.get("frame") is None else _int(doc["frame"], "frame")
    if kind == "ready" and frame is None:
        raise StateError("frame", "a ready message names its frame")
    screens = doc.get("screens", [])
    if not isinstance(screens, list) or len(screens) > 16:
        raise StateError("screens", "expected a list of at most 16 names")
    screens = tuple(_name(s, "screens") for s in screens)
    latency = None if doc.get("lat") is None else _float(doc["lat"], "lat")
    shown = doc.get("shown")
    if shown is not None:
        if not isinstance(shown, list) or len(shown) != 3:
            raise StateError("shown", "expected [frame, swap frame, time]")
        shown = (_int(shown[0], "shown[0]"), _int(shown[1], "shown[1]"), _float(shown[2], "shown[2]"))
    return NodeMessage(kind, node, inst, frame, screens, latency, shown)


def encode_swap(swap: Swap) -> bytes:
    import msgpack

    return msgpack.packb({"frame": swap.frame, "late": list(swap.late), "why": swap.why}, use_bin_type=True)


def decode_swap(data: bytes) -> Swap:
    doc = unpack_limited(data)
    if not isinstance(doc, dict):
        raise StateError("", "a swap is a map")
    late = doc.get("late", [])
    if not isinstance(late, list):
        raise StateError("late", "expected a list of names")
    why = doc.get("why", "all")
    if not isinstance(why, str):
        raise StateError("why", "expected a word")
    return Swap(_int(doc.get("frame"), "frame"), tuple(_name(n, "late") for n in late), why)


def pack_time(t: float) -> bytes:
    """A monotonic time, s, as 8 bytes (the state's send-time frame)."""
    return _TIME.pack(t)


def unpack_time(data: bytes) -> float:
    if len(data) != _TIME.size:
        raise StateError("sent", "expected 8 bytes of float64")
    return _TIME.unpack(data)[0]
