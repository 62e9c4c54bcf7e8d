"""Simulated user head motion: where the glasses are, as a pure function of time.

Every model answers ``pose(t) -> HeadPose`` for ``t`` in seconds since the start of the run and is
deterministic for a given seed; calling ``pose`` in any order gives the same answers.

Frames and units: the room frame of ``architecture.md`` (metres, right-handed, Y up, origin on the
floor at the middle of the wall's bottom edge, X to the right along the wall, Z out of the wall
towards the user). A pose is the glasses *body* frame in the room: ``position`` is the body origin
(the centroid of the glasses markers for the default layout) and ``rotation`` maps body coordinates
to room coordinates (``p_room = rotation @ p_body + position``). The body frame has X to the
wearer's right, Y up and Z out of the back of the head, so the wearer looks along body -Z and the
identity rotation is a user facing the wall.

Models: :class:`StandingSway` (postural sway of a standing user), :class:`ScriptedDodge` (dodges
left/right and ducks on a schedule, on top of sway), :class:`RandomWalk` (a smooth bounded random
walk inside a box) and :class:`HeadTrack` (replay of a recorded head-pose CSV file, see
:func:`read_head_csv` for the format).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Protocol, Sequence

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

#: Where a standing user's glasses are by default: 2 m from the wall, eyes at about 1.65 m.
STANDING_HEAD_M = (0.0, 1.65, 2.0)

HEAD_CSV_COLUMNS = ("time_s", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz")


@dataclass(frozen=True, eq=False)
class HeadPose:
    """The glasses body in the room at one instant.

    ``position``: (3,) metres, room frame. ``rotation``: (3, 3) body-to-room rotation matrix.
    """

    position: np.ndarray
    rotation: np.ndarray


class HeadMotion(Protocol):
    """Anything with ``pose(t)``: the head pose at ``t`` seconds since the start of the run."""

    def pose(self, t: float) -> HeadPose: ...


class HeadTrackError(ValueError):
    """A head-pose CSV file that cannot be read; the message names the file and the 1-based line."""

    def __init__(self, message: str, file: str | None = None, line: int | None = None):
        self.file = file
        self.line = line
        self.reason = message
        where = file or "<text>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: {message}")


# ---------------------------------------------------------------------------------------------
# small rotation kernels (column vectors, right-handed, radians)

def rot_x(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about X (positive raises the nose of a wearer looking along -Z)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about Y (positive turns a wearer looking along -Z to the left)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about Z (positive tilts the top of the head towards -X, the left)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def head_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Body-to-room rotation from head angles in radians: ``Ry(yaw) @ Rx(pitch) @ Rz(roll)``.

    Yaw turns about the vertical, pitch nods (positive = nose up), roll tilts (positive = to the
    wearer's left); zero angles face the wall.
    """
    return rot_y(yaw) @ rot_x(pitch) @ rot_z(roll)


def smootherstep(u: float) -> float:
    """0 for u <= 0, 1 for u >= 1, and the C2-continuous quintic ``6u^5 - 15u^4 + 10u^3`` between."""
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return u * u * u * (u * (6.0 * u - 15.0) + 10.0)


# ---------------------------------------------------------------------------------------------
# standing sway

@dataclass(frozen=True)
class SwayComponent:
    """One sinusoid: amplitude (m or rad), frequency (Hz), phase (rad)."""

    amplitude: float
    frequency_hz: float
    phase: float

    def value(self, t: float) -> float:
        return self.amplitude * math.sin(2.0 * math.pi * self.frequency_hz * t + self.phase)


def sway_components(rng: np.random.Generator, rms: float, band_hz: tuple[float, float],
                    count: int) -> tuple[SwayComponent, ...]:
    """``count`` sinusoids with frequencies drawn in ``band_hz`` whose sum has RMS ``rms``.

    A sum of sinusoids of amplitude ``A_i`` has mean square ``sum(A_i^2) / 2``; random weights are
    normalised to that.
    """
    if rms == 0.0 or count == 0:
        return ()
    weights = rng.uniform(0.5, 1.0, count)
    amplitudes = weights * rms * math.sqrt(2.0) / math.sqrt(float(np.sum(weights ** 2)))
    freqs = rng.uniform(band_hz[0], band_hz[1], count)
    phases = rng.uniform(0.0, 2.0 * math.pi, count)
    return tuple(SwayComponent(float(a), float(f), float(p))
                 for a, f, p in zip(amplitudes, freqs, phases))


@dataclass(frozen=True)
class StandingSway:
    """Postural sway of a user standing still: a few slow sinusoids per axis and per angle.

    ``centre``: mean body position, room frame, metres. ``sway_rms_m``: RMS displacement along room
    X, Y, Z (lateral, vertical, fore-aft; quiet standing sways about 5-10 mm, breathing moves the head
    a few mm). ``angle_rms_deg``: RMS of yaw, pitch, roll in degrees. ``band_hz``: frequency band of
    the sway (quiet stance: about 0.05-0.5 Hz). Deterministic for a ``seed``.
    """

    centre: tuple[float, float, float] = STANDING_HEAD_M
    sway_rms_m: tuple[float, float, float] = (0.008, 0.002, 0.006)
    angle_rms_deg: tuple[float, float, float] = (2.0, 1.5, 1.0)
    band_hz: tuple[float, float] = (0.05, 0.5)
    components: int = 4
    seed: int = 0
    _terms: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        rng = np.random.default_rng([self.seed, 0x5_3A7])
        terms = tuple(sway_components(rng, float(r), self.band_hz, self.components)
                      for r in (*self.sway_rms_m, *(math.radians(a) for a in self.angle_rms_deg)))
        object.__setattr__(self, "_terms", terms)

    def offsets(self, t: float) -> tuple[np.ndarray, tuple[float, float, float]]:
        """Displacement from the centre (3,) in metres and (yaw, pitch, roll) in radians at ``t``."""
        values = [sum(c.value(t) for c in terms) for terms in self._terms]
        return np.array(values[:3]), (values[3], values[4], values[5])

    def pose(self, t: float) -> HeadPose:
        """The sway pose at ``t`` seconds."""
        offset, (yaw, pitch, roll) = self.offsets(t)
        return HeadPose(np.asarray(self.centre, dtype=np.float64) + offset,
                        head_rotation(yaw, pitch, roll))


# ---------------------------------------------------------------------------------------------
# scripted dodges

DODGE_KINDS = ("left", "right", "duck")


@dataclass(frozen=True)
class Dodge:
    """One evasive movement: ``kind`` left, right or duck, starting at ``start_s``.

    The head moves out over ``rise_s``, holds for ``hold_s`` and comes back over ``return_s``
    (quintic ease, so velocity and acceleration are continuous). ``distance_m`` is the lateral
    displacement of a left/right dodge or the drop of a duck.
    """

    kind: str
    start_s: float
    distance_m: float = 0.25
    rise_s: float = 0.25
    hold_s: float = 0.4
    return_s: float = 0.5

    def __post_init__(self):
        if self.kind not in DODGE_KINDS:
            raise ValueError(f"dodge kind {self.kind!r}: expected one of {', '.join(DODGE_KINDS)}")
        if min(self.rise_s, self.return_s) <= 0.0 or self.hold_s < 0.0 or self.distance_m < 0.0:
            raise ValueError("dodge durations must be positive and the distance non-negative")

    @property
    def end_s(self) -> float:
        return self.start_s + self.rise_s + self.hold_s + self.return_s

    def amount(self, t: float) -> float:
        """How far into the dodge the head is at ``t``: 0 (neutral) to 1 (fully out)."""
        u = t - self.start_s
        if u <= 0.0 or t >= self.end_s:
            return 0.0
        if u < self.rise_s:
            return smootherstep(u / self.rise_s)
        if u < self.rise_s + self.hold_s:
            return 1.0
        return 1.0 - smootherstep((u - self.rise_s - self.hold_s) / self.return_s)


def default_dodges() -> tuple[Dodge, ...]:
    """Left at 0.5 s, right at 2.5 s, duck at 4.5 s (each over by 1.7 s); repeats with ``cycle_s=6``."""
    return (Dodge("left", 0.5), Dodge("right", 2.5), Dodge("duck", 4.5, distance_m=0.30))


@dataclass(frozen=True)
class ScriptedDodge:
    """Dodges on a schedule on top of standing sway.

    A left/right dodge is a lean from the hips: the head swings on a circle of radius ``lean_radius_m``
    about a pivot below it, so it moves sideways by ``distance_m``, drops a little and rolls towards
    the side of the dodge. A duck drops the head by ``distance_m`` and pitches it down by
    ``duck_pitch_deg``. Overlapping dodges add. With ``cycle_s`` the schedule repeats (``t`` is taken
    modulo ``cycle_s``); without, the user stands after the last dodge.
    """

    dodges: tuple[Dodge, ...] = field(default_factory=default_dodges)
    cycle_s: float | None = 6.0
    base: StandingSway = field(default_factory=StandingSway)
    lean_radius_m: float = 0.9
    duck_pitch_deg: float = 12.0

    def __post_init__(self):
        if self.cycle_s is not None:
            late = [d for d in self.dodges if d.start_s < 0.0 or d.end_s > self.cycle_s]
            if late:
                raise ValueError(f"dodge {late[0].kind} at {late[0].start_s} s does not fit in the "
                                 f"{self.cycle_s} s cycle (it would jump at the wrap)")

    def pose(self, t: float) -> HeadPose:
        """The pose at ``t`` seconds: the base sway displaced and rotated by the active dodges."""
        base = self.base.pose(t)
        local = t % self.cycle_s if self.cycle_s else t
        lean = 0.0      # roll of the lean, radians, positive to the wearer's left
        drop = 0.0      # metres down
        pitch = 0.0     # radians, positive nose up
        for dodge in self.dodges:
            a = dodge.amount(local)
            if a == 0.0:
                continue
            if dodge.kind == "duck":
                drop += a * dodge.distance_m
                pitch -= a * math.radians(self.duck_pitch_deg)
            else:
                side = -1.0 if dodge.kind == "left" else 1.0
                ratio = min(a * dodge.distance_m / self.lean_radius_m, 1.0)
                lean -= side * math.asin(ratio)
        r = self.lean_radius_m
        offset = np.array([-r * math.sin(lean), r * (math.cos(lean) - 1.0) - drop, 0.0])
        rotation = rot_z(lean) @ base.rotation @ rot_x(pitch)
        return HeadPose(base.position + offset, rotation)


# ---------------------------------------------------------------------------------------------
# random walk in a box

@dataclass(frozen=True)
class Volume:
    """An axis-aligned box in the room frame, metres: ``low`` and ``high`` corners."""

    low: tuple[float, float, float] = (-0.5, 1.50, 1.5)
    high: tuple[float, float, float] = (0.5, 1.75, 2.5)

    def __post_init__(self):
        if any(h < lo for lo, h in zip(self.low, self.high)):
            raise ValueError(f"volume high {self.high} below low {self.low}")

    def contains(self, p: np.ndarray, tol: float = 0.0) -> bool:
        p = np.asarray(p)
        return bool(np.all(p >= np.asarray(self.low) - tol) and np.all(p <= np.asarray(self.high) + tol))


def reflect_into(x: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Fold ``x`` back into ``[low, high]`` per component (mirror at each wall)."""
    span = high - low
    safe = np.where(span > 0.0, span, 1.0)
    u = np.mod(x - low, 2.0 * safe)
    u = np.where(u > safe, 2.0 * safe - u, u)
    return np.where(span > 0.0, low + u, low)


def bspline_point(p0, p1, p2, p3, u: float):
    """Uniform cubic B-spline on four control points at ``u`` in [0, 1).

    The weights are non-negative and sum to 1, so the curve stays in the convex hull of the
    control points: a walk whose knots are inside a box stays inside it.
    """
    u2 = u * u
    u3 = u2 * u
    b0 = (1.0 - u) ** 3 / 6.0
    b1 = (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0
    b2 = (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0
    b3 = u3 / 6.0
    return b0 * p0 + b1 * p1 + b2 * p2 + b3 * p3


class RandomWalk:
    """A smooth random walk of the head inside a box, with a wandering gaze.

    Knots every ``knot_s`` seconds take Gaussian steps (``step_m`` per axis, ``step_deg`` per angle),
    reflected at the walls of ``volume`` and at ``angle_limit_deg`` (yaw, pitch, roll); the pose is
    the uniform cubic B-spline through them (C2, and inside the box). ``pose(t)`` is a pure function
    of ``t`` and ``seed``: knots are generated in order from one seeded generator and kept.
    """

    def __init__(self, volume: Volume | None = None, *, knot_s: float = 0.5, step_m: float = 0.06,
                 step_deg: float = 6.0, angle_limit_deg: tuple[float, float, float] = (30.0, 15.0, 8.0),
                 start: Sequence[float] | None = None, seed: int = 0):
        if knot_s <= 0.0:
            raise ValueError("knot_s must be positive")
        self.volume = volume or Volume()
        self.knot_s = float(knot_s)
        self.step_m = float(step_m)
        self.step = math.radians(step_deg)
        self.seed = seed
        self._low = np.concatenate([np.asarray(self.volume.low, float),
                                    -np.radians(angle_limit_deg)])
        self._high = np.concatenate([np.asarray(self.volume.high, float),
                                     np.radians(angle_limit_deg)])
        centre = (np.asarray(self.volume.low) + np.asarray(self.volume.high)) / 2.0
        first = np.concatenate([np.asarray(start, float) if start is not None else centre, np.zeros(3)])
        self._rng = np.random.default_rng([seed, 0x3A1C])
        self._knots = [reflect_into(first, self._low, self._high)]

    def _knot(self, i: int) -> np.ndarray:
        while len(self._knots) <= i:
            steps = self._rng.normal(0.0, 1.0, 6) * np.array([self.step_m] * 3 + [self.step] * 3)
            self._knots.append(reflect_into(self._knots[-1] + steps, self._low, self._high))
        return self._knots[i]

    def state(self, t: float) -> np.ndarray:
        """(x, y, z, yaw, pitch, roll) at ``t`` seconds: metres in the room frame, radians."""
        s = max(t, 0.0) / self.knot_s
        i = int(s)
        u = s - i
        return bspline_point(self._knot(i), self._knot(i + 1), self._knot(i + 2), self._knot(i + 3), u)

    def pose(self, t: float) -> HeadPose:
        """The pose at ``t`` seconds."""
        x = self.state(t)
        return HeadPose(x[:3].copy(), head_rotation(x[3], x[4], x[5]))


# ---------------------------------------------------------------------------------------------
# replay of a recorded head-pose file

@dataclass(frozen=True, eq=False)
class HeadTrack:
    """A recorded head-pose track, replayed by interpolation.

    ``times``: (n,) seconds, strictly increasing. ``positions``: (n, 3) metres, room frame.
    ``rotations``: (n, 3, 3) body-to-room. Position is linear and orientation spherical-linear
    between samples; before the first and after the last sample the end pose holds, unless ``loop``,
    in which case the track repeats with period ``duration`` (time from the first to the last sample).
    ``t`` = 0 is the first sample.
    """

    times: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    loop: bool = False
    source: str | None = None
    _slerp: Slerp | None = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        times = np.asarray(self.times, dtype=np.float64)
        if times.ndim != 1 or times.size == 0:
            raise ValueError("a head track needs at least one sample")
        if np.any(np.diff(times) <= 0.0):
            raise ValueError("head track times must be strictly increasing")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "positions", np.asarray(self.positions, dtype=np.float64).reshape(-1, 3))
        object.__setattr__(self, "rotations", np.asarray(self.rotations, dtype=np.float64).reshape(-1, 3, 3))
        slerp = Slerp(times, Rotation.from_matrix(self.rotations)) if times.size > 1 else None
        object.__setattr__(self, "_slerp", slerp)

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample."""
        return float(self.times[-1] - self.times[0])

    def pose(self, t: float) -> HeadPose:
        """The interpolated pose ``t`` seconds after the first sample."""
        if self._slerp is None:
            return HeadPose(self.positions[0].copy(), self.rotations[0].copy())
        d = self.duration
        t = t % d if self.loop else min(max(t, 0.0), d)
        s = self.times[0] + t
        position = np.array([np.interp(s, self.times, self.positions[:, k]) for k in range(3)])
        return HeadPose(position, self._slerp([s]).as_matrix()[0])


def sample(motion: HeadMotion, times: Iterable[float]) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 3) and rotations (n, 3, 3) of ``motion`` at each of ``times`` (seconds)."""
    poses = [motion.pose(float(t)) for t in times]
    return (np.array([p.position for p in poses]).reshape(-1, 3),
            np.array([p.rotation for p in poses]).reshape(-1, 3, 3))


def format_head_csv(times, positions, rotations) -> str:
    """The text of a head-pose CSV file (see :func:`read_head_csv`) for the given samples.

    ``times`` (n,) seconds, ``positions`` (n, 3) metres in the room frame, ``rotations`` (n, 3, 3)
    body-to-room. Quaternions are written scalar-first with ``qw >= 0``.
    """
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    quats = Rotation.from_matrix(np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)).as_quat()
    quats = np.roll(quats, 1, axis=1)  # scipy is scalar-last
    quats *= np.where(quats[:, :1] < 0.0, -1.0, 1.0)
    out = io.StringIO()
    out.write("# vrfighter head-pose track: room frame (Y up, Z out of the wall), metres, seconds;\n")
    out.write("# orientation = body-to-room unit quaternion, scalar first\n")
    out.write(",".join(HEAD_CSV_COLUMNS) + "\n")
    for t, p, q in zip(times, positions, quats):
        out.write(f"{t:.6f},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},{q[0]:.8f},{q[1]:.8f},{q[2]:.8f},{q[3]:.8f}\n")
    return out.getvalue()


def write_head_csv(path: str | Path, times, positions, rotations) -> None:
    """Write a head-pose CSV file (see :func:`format_head_csv`)."""
    Path(path).write_text(format_head_csv(times, positions, rotations), encoding="utf-8")


def parse_head_csv(text: str, source: str | None = None, loop: bool = False) -> HeadTrack:
    """Read the text of a head-pose CSV file into a :class:`HeadTrack`.

    Format: comma-separated, UTF-8; lines starting with ``#`` and blank lines are ignored; the first
    other line is the header and must name the columns ``time_s, x_m, y_m, z_m, qw, qx, qy, qz`` (in
    any order; other columns, e.g. ``fr``, are ignored). ``time_s`` in seconds (any origin, strictly
    increasing), position of the glasses body in metres in the room frame, orientation as a
    body-to-room quaternion, scalar first (normalised on reading; it must not be zero).
    Raises :class:`HeadTrackError` naming the line.
    """
    header: list[str] | None = None
    rows: list[list[float]] = []
    last_t = -math.inf
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = [c.strip() for c in next(csv.reader([stripped]))]
        if header is None:
            header = [c.lower() for c in cells]
            missing = [c for c in HEAD_CSV_COLUMNS if c not in header]
            if missing:
                raise HeadTrackError(f"header lacks column(s) {', '.join(missing)}; expected "
                                     f"{','.join(HEAD_CSV_COLUMNS)}", source, lineno)
            index = [header.index(c) for c in HEAD_CSV_COLUMNS]
            continue
        if len(cells) != len(header):
            raise HeadTrackError(f"{len(cells)} values, the header has {len(header)}", source, lineno)
        try:
            values = [float(cells[i]) for i in index]
        except ValueError as err:
            raise HeadTrackError(f"not a number: {err}", source, lineno) from None
        if not all(math.isfinite(v) for v in values):
            raise HeadTrackError("values must be finite", source, lineno)
        if values[0] <= last_t:
            raise HeadTrackError(f"time {values[0]} does not increase", source, lineno)
        if math.sqrt(sum(v * v for v in values[4:])) < 1e-9:
            raise HeadTrackError("zero quaternion", source, lineno)
        last_t = values[0]
        rows.append(values)
    if header is None:
        raise HeadTrackError("no header line", source)
    if not rows:
        raise HeadTrackError("no samples", source)
    table = np.array(rows)
    quats = table[:, [5, 6, 7, 4]]  # scipy wants scalar last
    rotations = Rotation.from_quat(quats / np.linalg.norm(quats, axis=1, keepdims=True)).as_matrix()
    return HeadTrack(table[:, 0] - table[0, 0], table[:, 1:4], rotations, loop=loop, source=source)


def read_head_csv(path: str | Path, loop: bool = False) -> HeadTrack:
    """Read a head-pose CSV file (format in :func:`parse_head_csv`); errors name the file and line."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise HeadTrackError(f"not UTF-8 text: {err}", str(path)) from None
    return parse_head_csv(text, source=str(path), loop=loop)


def motion_from_name(name: str, seed: int = 0, loop: bool = True) -> HeadMotion:
    """``sway``, ``dodge`` or ``walk`` with the given seed, else the path of a head-pose CSV file.

    A file is looped by default so a long run keeps moving. Raises :class:`HeadTrackError` for a bad
    file and :class:`FileNotFoundError` when the name is neither a model nor a file.
    """
    if name == "sway":
        return StandingSway(seed=seed)
    if name == "dodge":
        return ScriptedDodge(base=StandingSway(seed=seed))
    if name == "walk":
        return RandomWalk(seed=seed)
    path = Path(name)
    if not path.is_file():
        raise FileNotFoundError(f"--motion {name!r}: not sway, dodge, walk or an existing head-pose CSV file")
    return read_head_csv(path, loop=loop)
