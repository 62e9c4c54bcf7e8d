"""DTrack measurement frames as plain immutable data (no parsing, no sockets).

One :class:`Frame` per UDP datagram. Every record keeps the values exactly as the protocol
prints them: positions in **millimetres** in the tracker's room frame, angles in **degrees**,
rotations as the nine numbers ``b0 … b8`` in the order sent, which is **column-major**::

    R = [[b0 b3 b6],
         [b1 b4 b7],
         [b2 b5 b8]]      (R maps body coordinates to room coordinates)

Converted accessors on each record: ``pos_m`` (numpy (3,), metres), ``rot_matrix`` (numpy (3, 3),
built column-major as above) and ``rot_rows`` (the same matrix as three row tuples, row-major, for
JSON). ``tracked`` is ``quality >= 0`` (DTrack sends -1.000 for "not tracked"); for
:class:`InertialBody` it is ``state != 0``. Untracked 6df2 Flysticks carry a zero matrix, so
``rot_matrix`` is then all zeros, not a rotation.

Records are ``NamedTuple`` subclasses (cheap to build at 1 kHz, compare with ``==``):

==================  ===========  ==========================================================
record              line         fields
==================  ===========  ==========================================================
:class:`Body`       ``6d``       id, quality, pos_mm, euler_deg, rot
:class:`InertialBody` ``6di``    id, state (0 none/1 inertial/2 optical/3 both), drift_deg,
                                 pos_mm, rot
:class:`Marker`     ``3d``       id, quality, pos_mm
:class:`Flystick`   ``6df2``     id, quality, pos_mm, rot, buttons (tuple[bool], one per
                                 button), joysticks (tuple[float] in -1..1)
:class:`FlystickV1` ``6df``      id, quality, button_bits (int), pos_mm, euler_deg, rot;
                                 ``buttons``/``joysticks`` derived from the bits
:class:`Tool`       ``6dmt2``    id, quality, tip_radius_mm, pos_mm, rot, buttons,
                                 covariance_mm2 (c11 c12 c13 c22 c23 c33)
:class:`ToolV1`     ``6dmt``     id, quality, button_bits, pos_mm, rot
:class:`Reference`  ``6dmtr``    id, quality, pos_mm, rot
:class:`Hand`       ``gl``       id, quality, right (0 left, 1 right), pos_mm, rot,
                                 fingers (tuple[:class:`Finger`], thumb first)
:class:`Human`      ``6dj``      id, joints (tuple[:class:`Joint`])
:class:`Ts2`        ``ts2``      unix_s, us, latency_us
:class:`SystemStatus` ``st``     general, messages, cameras (each None when absent)
==================  ===========  ==========================================================

:class:`Frame` (also a NamedTuple) has one field per line type. A field is ``None`` when its
line was absent and an empty tuple when the line was present with a count of 0 (``6d 0``), so the
encoder can reproduce the datagram. Lines with two counts keep the first one separately:
``flysticks_calibrated`` (6df2), ``tools_calibrated`` (6dmt2), ``references_defined`` (6dmtr),
``humans_calibrated`` (6dj). ``unknown`` keeps lines with identifiers this module does not know
(e.g. ``6dcov``) verbatim; ``errors`` lists each malformed line as a :class:`ParseError`
(1-based line, 1-based column, reason); a malformed line contributes nothing else.
The encoder writes the present lines in :data:`LINE_ORDER`, then the unknown lines.

Build a frame for the simulator like::

    Frame(fr=17, ts=3600.5, bodies_calibrated=1,
          bodies=(Body(0, 1.0, (x, y, z), (a1, a2, a3), rot_from_matrix(R)),),
          markers=tuple(Marker(i, 1.0, p) for i, p in enumerate(points, 1)))
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

Vec3 = tuple[float, float, float]
Rot9 = tuple[float, float, float, float, float, float, float, float, float]

#: Line identifiers in the order the encoder writes them (the order of the protocol notes' table).
LINE_ORDER = ("fr", "ts", "ts2", "6dcal", "6d", "6di", "3d", "6df2", "6df", "6dmt2", "6dmt",
              "6dmtr", "glcal", "gl", "6dj", "st")


def rot_matrix(rot: Rot9) -> np.ndarray:
    """3x3 rotation from DTrack's nine values, column-major: column j is ``rot[3j:3j+3]``."""
    return np.array(rot, dtype=np.float64).reshape(3, 3).T


def rot_rows(rot: Rot9) -> tuple[tuple[float, float, float], ...]:
    """The same matrix as three rows (row-major), as plain floats: ``((b0, b3, b6), ...)``."""
    return ((rot[0], rot[3], rot[6]), (rot[1], rot[4], rot[7]), (rot[2], rot[5], rot[8]))


def rot_from_matrix(matrix) -> Rot9:
    """DTrack's nine values (column-major) from a 3x3 matrix-like; inverse of :func:`rot_matrix`."""
    m = np.asarray(matrix, dtype=np.float64).reshape(3, 3)
    return tuple(float(v) for v in m.T.reshape(9))


def buttons_from_bits(bits: int, count: int) -> tuple[bool, ...]:
    """Button states from an integer bit field: button ``i`` is bit ``i``."""
    return tuple(bool((bits >> i) & 1) for i in range(count))


def _pos_m(self) -> np.ndarray:
    """Position in metres, room frame of the tracker, shape (3,)."""
    return np.array(self.pos_mm, dtype=np.float64) / 1000.0


def _rot_matrix(self) -> np.ndarray:
    """Orientation as a 3x3 matrix (body to room), built column-major from ``rot``."""
    return rot_matrix(self.rot)


def _rot_rows(self):
    """Orientation as three row tuples (row-major)."""
    return rot_rows(self.rot)


def _tracked(self) -> bool:
    """DTrack's rule: quality >= 0 means tracked (untracked records carry -1)."""
    return self.quality >= 0


def _pose(cls):
    """Add ``pos_m``, ``rot_matrix``, ``rot_rows`` and (unless defined) ``tracked`` to a record.

    NamedTuples cannot take mixins, so the shared accessors are attached here.
    """
    cls.pos_m = property(_pos_m)
    if "rot" in cls._fields:
        cls.rot_matrix = property(_rot_matrix)
        cls.rot_rows = property(_rot_rows)
    if "quality" in cls._fields and "tracked" not in cls.__dict__:
        cls.tracked = property(_tracked)
    return cls


@_pose
class Body(NamedTuple):
    """A standard 6DOF body (``6d``): pose in mm, Euler angles in degrees, column-major rot."""

    id: int
    quality: float
    pos_mm: Vec3
    euler_deg: Vec3
    rot: Rot9


@_pose
class InertialBody(NamedTuple):
    """A hybrid optical-inertial body (``6di``); ``state`` 0 none, 1 inertial, 2 optical, 3 both;
    ``drift_deg`` is DTrack's drift estimate. Untracked bodies appear too (state 0)."""

    id: int
    state: int
    drift_deg: float
    pos_mm: Vec3
    rot: Rot9

    @property
    def tracked(self) -> bool:
        """State 0 means neither inertial nor optical tracking."""
        return self.state != 0


@_pose
class Marker(NamedTuple):
    """A single marker (``3d``); ids are not persistent across frames."""

    id: int
    quality: float
    pos_mm: Vec3


@_pose
class Flystick(NamedTuple):
    """A Flystick (``6df2``). Untracked: quality -1, zero position and a zero matrix, but
    ``buttons`` (one bool per button) and ``joysticks`` (floats in -1..1) stay valid."""

    id: int
    quality: float
    pos_mm: Vec3
    rot: Rot9
    buttons: tuple[bool, ...]
    joysticks: tuple[float, ...]


@_pose
class FlystickV1(NamedTuple):
    """A Flystick in the old format (``6df``): 8 button bits, the hat switch in bits 4..7."""

    id: int
    quality: float
    button_bits: int
    pos_mm: Vec3
    euler_deg: Vec3
    rot: Rot9

    @property
    def buttons(self) -> tuple[bool, ...]:
        """Eight button states, bit i = button i."""
        return buttons_from_bits(self.button_bits, 8)

    @property
    def joysticks(self) -> tuple[float, float]:
        """The hat switch as two axes: 0x20 -> joy0 -1, 0x80 -> +1; 0x10 -> joy1 -1, 0x40 -> +1."""
        b = self.button_bits
        joy0 = -1.0 if b & 0x20 else (1.0 if b & 0x80 else 0.0)
        joy1 = -1.0 if b & 0x10 else (1.0 if b & 0x40 else 0.0)
        return (joy0, joy1)


@_pose
class Tool(NamedTuple):
    """A measurement tool (``6dmt2``): tip radius in mm, buttons, position covariance in mm²
    as the upper triangle ``(c11, c12, c13, c22, c23, c33)``."""

    id: int
    quality: float
    tip_radius_mm: float
    pos_mm: Vec3
    rot: Rot9
    buttons: tuple[bool, ...]
    covariance_mm2: tuple[float, float, float, float, float, float]

    @property
    def covariance_matrix_mm2(self) -> np.ndarray:
        """The symmetric 3x3 position covariance in mm²."""
        c11, c12, c13, c22, c23, c33 = self.covariance_mm2
        return np.array([[c11, c12, c13], [c12, c22, c23], [c13, c23, c33]], dtype=np.float64)


@_pose
class ToolV1(NamedTuple):
    """A measurement tool in the old format (``6dmt``); ``button_bits`` is 0 in practice."""

    id: int
    quality: float
    button_bits: int
    pos_mm: Vec3
    rot: Rot9


@_pose
class Reference(NamedTuple):
    """A measurement-tool reference body (``6dmtr``)."""

    id: int
    quality: float
    pos_mm: Vec3
    rot: Rot9


@_pose
class Finger(NamedTuple):
    """One finger of a ``gl`` hand, in hand coordinates: tip position (mm) and orientation,
    tip radius, phalanx lengths (mm) and the angles between them (degrees)."""

    pos_mm: Vec3
    rot: Rot9
    tip_radius_mm: float
    outer_length_mm: float
    outer_middle_deg: float
    middle_length_mm: float
    middle_inner_deg: float
    inner_length_mm: float



@_pose
class Hand(NamedTuple):
    """A Fingertracking hand (``gl``): ``right`` is 0 for a left, 1 for a right hand;
    ``fingers`` start with the thumb (3 or 5 of them)."""

    id: int
    quality: float
    right: int
    pos_mm: Vec3
    rot: Rot9
    fingers: tuple[Finger, ...]


@_pose
class Joint(NamedTuple):
    """One joint of an ART-Human model (``6dj``): pose in mm, angles in degrees, rot."""

    id: int
    quality: float
    pos_mm: Vec3
    angles_deg: Vec3
    rot: Rot9


class Human(NamedTuple):
    """An ART-Human model (``6dj``): its id and joints."""

    id: int
    joints: tuple[Joint, ...]


class Ts2(NamedTuple):
    """The ``ts2`` time stamp: Unix seconds, microseconds, and the latency from exposure to
    sending in microseconds."""

    unix_s: int
    us: int
    latency_us: int

    @property
    def seconds_of_day(self) -> float:
        """Seconds since 00:00 UTC, comparable with ``ts``."""
        return self.unix_s % 86400 + self.us * 1e-6


class CameraStatus(NamedTuple):
    """Per-camera status in ``st`` group 2."""

    id: int
    reflections: int
    reflections_used: int
    max_intensity: int


class SystemStatus(NamedTuple):
    """The ``st`` line. ``general`` = (cameras, tracked bodies, tracked markers);
    ``messages`` = (camera errors, camera warnings, other errors, other warnings, infos);
    ``cameras`` = per-camera status. Each is None when its group was not sent."""

    general: tuple[int, int, int] | None = None
    messages: tuple[int, int, int, int, int] | None = None
    cameras: tuple[CameraStatus, ...] | None = None


class ParseError(NamedTuple):
    """One malformed line: 1-based ``line`` and ``column`` of the offending text, and why."""

    line: int
    column: int
    reason: str

    def __str__(self) -> str:
        return f"line {self.line}, column {self.column}: {self.reason}"


class Frame(NamedTuple):
    """One DTrack datagram. See the module docstring for units and the None/() convention.

    Immutable; ``frame._replace(fr=...)`` gives a modified copy.
    """

    fr: int | None = None                       # frame counter
    ts: float | None = None                     # s since 00:00 UTC
    ts2: Ts2 | None = None
    bodies_calibrated: int | None = None        # 6dcal (Flysticks and tools included)
    bodies: tuple[Body, ...] | None = None      # 6d: tracked bodies only
    inertial_bodies: tuple[InertialBody, ...] | None = None   # 6di
    markers: tuple[Marker, ...] | None = None   # 3d
    flysticks_calibrated: int | None = None     # 6df2 first count
    flysticks: tuple[Flystick, ...] | None = None              # 6df2
    flysticks_v1: tuple[FlystickV1, ...] | None = None         # 6df
    tools_calibrated: int | None = None         # 6dmt2 first count
    tools: tuple[Tool, ...] | None = None       # 6dmt2
    tools_v1: tuple[ToolV1, ...] | None = None  # 6dmt
    references_defined: int | None = None       # 6dmtr first count
    references: tuple[Reference, ...] | None = None            # 6dmtr
    hands_calibrated: int | None = None         # glcal
    hands: tuple[Hand, ...] | None = None       # gl
    humans_calibrated: int | None = None        # 6dj first count
    humans: tuple[Human, ...] | None = None     # 6dj
    status: SystemStatus | None = None          # st
    unknown: tuple[str, ...] = ()               # lines with unknown identifiers, verbatim
    errors: tuple[ParseError, ...] = ()

    @property
    def ok(self) -> bool:
        """True when every line parsed."""
        return not self.errors

    def body(self, body_id: int) -> Body | None:
        """The tracked ``6d`` body with this id, or None (untracked bodies are not sent)."""
        for b in self.bodies or ():
            if b.id == body_id:
                return b
        return None

    @property
    def seconds_of_day(self) -> float | None:
        """``ts`` if present, else ``ts2`` converted, else None."""
        if self.ts is not None:
            return self.ts
        return self.ts2.seconds_of_day if self.ts2 is not None else None


def to_json_dict(frame: Frame) -> dict:
    """The ``tracker listen --json`` object: fr, ts, bodies, markers, flysticks, errors.

    Positions stay in mm (``pos_mm``); ``rot`` is the row-major 3x3 as nested lists; flysticks
    merge ``6df2`` and ``6df`` records, ``buttons`` as booleans.
    """
    def rows(rot):
        return [list(r) for r in rot_rows(rot)]

    flysticks = [{"id": f.id, "quality": f.quality, "pos_mm": list(f.pos_mm), "rot": rows(f.rot),
                  "buttons": list(f.buttons), "joysticks": list(f.joysticks)}
                 for f in (frame.flysticks or ()) + (frame.flysticks_v1 or ())]
    return {
        "fr": frame.fr,
        "ts": frame.seconds_of_day,
        "bodies": [{"id": b.id, "quality": b.quality, "pos_mm": list(b.pos_mm), "rot": rows(b.rot)}
                   for b in frame.bodies or ()],
        "markers": [{"id": m.id, "quality": m.quality, "pos_mm": list(m.pos_mm)}
                    for m in frame.markers or ()],
        "flysticks": flysticks,
        "errors": [{"line": e.line, "column": e.column, "reason": e.reason} for e in frame.errors],
    }
