"""The frame state: everything a render node needs to draw one frame, and its msgpack codec.

The master builds one :class:`FrameState` per frame from the session (head, fighter, HUD) and
publishes it; every node draws its screens from it and nothing else (nodes never simulate: the
same state in gives the same picture out).

Frames and units: positions are in the **room frame** (metres, Y up, Z out of the main wall;
``architecture.md``); ``t`` is the session time the frame is for (seconds since the session
started, the master's clock).

Wire format (version :data:`VERSION`): a msgpack map with short keys; joint positions travel as
little-endian float64 bytes ``(J, 3)`` and parents as little-endian int16 bytes ``(J,)``, so a
node reproduces the master's floats bit for bit. :func:`decode_state` validates every field
(types, finiteness, sizes) and raises :class:`StateError` naming the field; a node drops such a
message and counts it. :data:`MAX_MESSAGE_BYTES` bounds a message before msgpack reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .wire import MAX_MESSAGE_BYTES, MAX_TEXT, StateError, unpack_limited

__all__ = ["VERSION", "MAX_MESSAGE_BYTES", "FrameState", "Hud", "StateError", "encode_state", "decode_state",
           "to_wire", "from_wire", "from_session"]

#: The wire format's version; a message of another version is dropped (and counted).
VERSION = 1
#: Most joints a fighter may have.
MAX_JOINTS = 256
#: Most entries in the scene map.
MAX_SCENE_ITEMS = 32

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Hud:
    """The HUD text state (:class:`vrfighter.runtime.render.hud.HudState`'s fields): frame time
    in ms, tracker and fighter status words, character name, last strike error in metres."""

    frame_time_ms: float | None = None
    tracker: str = "n/a"
    fighter: str = "n/a"
    character: str = "n/a"
    strike_error_m: float | None = None


@dataclass(frozen=True)
class FrameState:
    """One frame. ``frame_id`` counts the master's frames (0, 1, ...); ``t`` is the session time
    the frame is for, s. ``left_eye``/``right_eye``: the user's eyes, room frame, m.
    ``joints``: the fighter's joint positions ``(J, 3)`` float64, room frame, m; ``parents``:
    ``(J,)`` int (-1 for the root); ``character``: its name; ``colour``: its RGB in [0, 1] (None:
    the renderer's pick for the name). ``head_target``/``strike_target``: room points, m (None
    when unknown). ``hud``: the HUD text state; ``scene``: small named flags and words (paused,
    fighter state...), str -> bool | int | float | str."""

    frame_id: int
    t: float
    left_eye: Vec3
    right_eye: Vec3
    joints: np.ndarray
    parents: np.ndarray
    character: str = ""
    colour: Vec3 | None = None
    head_target: Vec3 | None = None
    strike_target: Vec3 | None = None
    hud: Hud = field(default_factory=Hud)
    scene: Mapping[str, object] = field(default_factory=dict)

    def __eq__(self, other) -> bool:
        if not isinstance(other, FrameState):
            return NotImplemented
        return to_wire(self) == to_wire(other)

    __hash__ = None  # type: ignore[assignment]


def from_session(frame_id: int, t: float, eyes, positions, parents, character: str, *, colour=None,
                 head_target=None, strike_target=None, hud=None, scene: Mapping[str, object] | None = None
                 ) -> FrameState:
    """The state of one session frame, from what the session's frame loop has at its render
    step: ``eyes`` = ``(left, right)`` (room, m; ``render.live.eyes_or_rest``), the animator's
    ``positions (J, 3)``/``parents``, the character's name and colour, the head and strike
    targets (room, m, or None), a ``render.hud.HudState`` (or None) and small scene flags."""
    left, right = eyes
    h = Hud() if hud is None else Hud(hud.frame_time_ms, str(hud.tracker), str(hud.fighter), str(hud.character),
                                      hud.strike_error_m)
    vec = (lambda v: None if v is None else tuple(float(x) for x in v))
    return FrameState(int(frame_id), float(t), vec(left), vec(right), np.asarray(positions, dtype=np.float64),
                      np.asarray(parents), str(character or ""), vec(colour), vec(head_target), vec(strike_target),
                      h, dict(scene or {}))


# ---------------------------------------------------------------------------------------------
# encoding

def _vec(v) -> list[float] | None:
    return None if v is None else [float(x) for x in v]


def to_wire(state: FrameState) -> dict:
    """The state as the plain map that is msgpacked (keys are the wire names)."""
    joints = np.ascontiguousarray(state.joints, dtype="<f8").reshape(-1, 3)
    parents = np.ascontiguousarray(state.parents, dtype="<i2").reshape(-1)
    h = state.hud
    return {
        "v": VERSION, "id": int(state.frame_id), "t": float(state.t),
        "le": _vec(state.left_eye), "re": _vec(state.right_eye),
        "j": joints.tobytes(), "p": parents.tobytes(),
        "ch": str(state.character), "co": _vec(state.colour),
        "ht": _vec(state.head_target), "st": _vec(state.strike_target),
        "hud": [h.frame_time_ms, h.tracker, h.fighter, h.character, h.strike_error_m],
        "sc": dict(state.scene),
    }


def encode_state(state: FrameState) -> bytes:
    """The state as msgpack bytes (needs msgpack)."""
    import msgpack

    return msgpack.packb(to_wire(state), use_bin_type=True)


# ---------------------------------------------------------------------------------------------
# decoding and validation

def _finite(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise StateError(where, f"expected a number, got {type(value).__name__}")
    x = float(value)
    if not math.isfinite(x):
        raise StateError(where, f"must be finite, got {x}")
    return x


def _vec3(value, where: str, optional: bool = False) -> Vec3 | None:
    if value is None and optional:
        return None
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise StateError(where, "expected three numbers")
    return tuple(_finite(v, f"{where}[{i}]") for i, v in enumerate(value))  # type: ignore[return-value]


def _text(value, where: str) -> str:
    if not isinstance(value, str):
        raise StateError(where, f"expected a string, got {type(value).__name__}")
    if len(value) > MAX_TEXT:
        raise StateError(where, f"longer than {MAX_TEXT} characters")
    return value


def _optional_number(value, where: str) -> float | None:
    return None if value is None else _finite(value, where)


def from_wire(doc) -> FrameState:
    """Validate a decoded map and build the state; raises :class:`StateError`."""
    if not isinstance(doc, dict):
        raise StateError("", "a frame state is a map")
    version = doc.get("v")
    if version != VERSION:
        raise StateError("v", f"this node reads version {VERSION}, the message says {version!r}")
    known = {"v", "id", "t", "le", "re", "j", "p", "ch", "co", "ht", "st", "hud", "sc"}
    extra = set(doc) - known
    if extra:
        raise StateError(sorted(map(str, extra))[0], "unknown field")
    frame_id = doc.get("id")
    if isinstance(frame_id, bool) or not isinstance(frame_id, int) or frame_id < 0:
        raise StateError("id", "expected a frame number >= 0")
    t = _finite(doc.get("t"), "t")
    left = _vec3(doc.get("le"), "le")
    right = _vec3(doc.get("re"), "re")
    j, p = doc.get("j"), doc.get("p")
    if not isinstance(j, bytes) or len(j) % 24:
        raise StateError("j", "expected float64 bytes, 24 per joint")
    if not isinstance(p, bytes) or len(p) % 2:
        raise StateError("p", "expected int16 bytes, 2 per joint")
    n = len(j) // 24
    if n > MAX_JOINTS or len(p) // 2 != n:
        raise StateError("p", f"{len(p) // 2} parents for {n} joints (at most {MAX_JOINTS})")
    joints = np.frombuffer(j, dtype="<f8").reshape(n, 3).astype(np.float64)
    if not np.isfinite(joints).all():
        raise StateError("j", "joint positions must be finite")
    parents = np.frombuffer(p, dtype="<i2").astype(np.int64)
    if n and (parents[0] != -1 or (parents[1:] < 0).any() or (parents[1:] >= np.arange(1, n)).any()):
        raise StateError("p", "parents must be -1 for the root and an earlier joint for the others")
    hud = doc.get("hud")
    if not isinstance(hud, (list, tuple)) or len(hud) != 5:
        raise StateError("hud", "expected [frame_time_ms, tracker, fighter, character, strike_error_m]")
    hud_state = Hud(_optional_number(hud[0], "hud.frame_time_ms"), _text(hud[1], "hud.tracker"),
                    _text(hud[2], "hud.fighter"), _text(hud[3], "hud.character"),
                    _optional_number(hud[4], "hud.strike_error_m"))
    scene = doc.get("sc")
    if not isinstance(scene, dict) or len(scene) > MAX_SCENE_ITEMS:
        raise StateError("sc", f"expected a map of at most {MAX_SCENE_ITEMS} entries")
    for key, value in scene.items():
        _text(key, "sc")
        if isinstance(value, str):
            _text(value, f"sc.{key}")
        elif isinstance(value, (bool, int)):
            pass
        elif isinstance(value, float):
            _finite(value, f"sc.{key}")
        else:
            raise StateError(f"sc.{key}", "expected a bool, number or string")
    return FrameState(frame_id, t, left, right, joints, parents, _text(doc.get("ch"), "ch"),
                      _vec3(doc.get("co"), "co", optional=True), _vec3(doc.get("ht"), "ht", optional=True),
                      _vec3(doc.get("st"), "st", optional=True), hud_state, dict(scene))


def decode_state(data: bytes) -> FrameState:
    """msgpack bytes -> :class:`FrameState`; raises :class:`StateError` for anything malformed."""
    return from_wire(unpack_limited(data))
