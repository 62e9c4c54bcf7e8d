"""Room registration: tracker points on known room points -> the tracker-to-room transform.

Markers (all at once) or a tracked pointer (one point after another) are placed on at least three
points whose room coordinates are known (wall corners, floor marks). The least-squares rigid fit
(Kabsch) of the measured tracker coordinates onto the room coordinates is ``tracker.to_room``:
``p_room = R p_tracker + t``. Each point's residual says how well it fits; the result is refused
when a residual exceeds the threshold (default :data:`MAX_RESIDUAL_MM`).

When markers are placed all at once their ids say nothing (DTrack ids are not persistent), so
:func:`match_points` finds which marker sits on which point: every assignment whose pairwise
distances agree with the known points' within a tolerance is fitted, the best wins, and the
result is *ambiguous* when a second assignment fits almost as well (a symmetric set of points,
such as the four corners of a wall: add an asymmetric point, or use the pointer).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from vrfighter.geom.fit import fit_residuals, kabsch
from vrfighter.rig.geometry import RigidTransform
from vrfighter.rig.rigfile import MODE_UP

from .errors import CalibrationError

MAX_RESIDUAL_MM = 5.0
MIN_SPREAD_M = 0.05       # the points must span at least this much in two directions


@dataclass(frozen=True)
class PointResidual:
    """One known point: its name, room coordinates, where the fit puts the measurement, and the
    distance between the two (mm)."""

    name: str
    room_m: tuple[float, float, float]
    fitted_m: tuple[float, float, float]
    residual_mm: float


@dataclass(frozen=True)
class RoomCalibration:
    """The fitted transform and its quality. ``mode`` is the DTrack calibration mode whose up
    axis the transform maps closest to room Y, with the angle between them (``up_error_deg``)."""

    to_room: RigidTransform
    points: tuple[PointResidual, ...]
    mode: str
    up_error_deg: float

    @property
    def rms_mm(self) -> float:
        return float(np.sqrt(np.mean([p.residual_mm ** 2 for p in self.points])))

    @property
    def max_mm(self) -> float:
        return max(p.residual_mm for p in self.points)

    def problems(self, max_residual_mm: float = MAX_RESIDUAL_MM, max_up_deg: float = 15.0) -> list[str]:
        """Why this result should not be written (empty when it is fine)."""
        out = [f"point {p.name!r}: residual {p.residual_mm:.2f} mm > {max_residual_mm:g} mm"
               for p in self.points if p.residual_mm > max_residual_mm]
        if self.up_error_deg > max_up_deg:
            out.append(f"the tracker's up axis is {self.up_error_deg:.1f}° from room Y in the nearest "
                       f"calibration mode ({self.mode}): is the room calibration of DTrack Normal or Powerwall?")
        return out

    def to_json(self) -> dict:
        return {"rotation": self.to_room.rotation.tolist(), "translation_m": self.to_room.translation.tolist(),
                "mode": self.mode, "up_error_deg": self.up_error_deg, "rms_mm": self.rms_mm,
                "max_mm": self.max_mm,
                "points": [{"name": p.name, "room_m": list(p.room_m), "fitted_m": list(p.fitted_m),
                            "residual_mm": p.residual_mm} for p in self.points]}


def detect_mode(rotation) -> tuple[str, float]:
    """The calibration mode whose tracker up axis ``rotation`` maps nearest to room +Y, and the angle."""
    r = np.asarray(rotation, dtype=np.float64)
    best = None
    for mode, up in MODE_UP.items():
        y = float((r @ np.array(up))[1])
        angle = math.degrees(math.acos(max(-1.0, min(1.0, y))))
        if best is None or angle < best[1]:
            best = (mode, angle)
    return best


def _check_spread(points: np.ndarray, what: str) -> None:
    if len(points) < 3:
        raise CalibrationError(f"{what}: need at least 3 points, got {len(points)}")
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if s[1] / math.sqrt(len(points)) < MIN_SPREAD_M / 2:
        raise CalibrationError(f"{what}: the points are (nearly) collinear, so the rotation about their "
                               "line is undetermined; use points that span a plane")


def register_room(room_m, tracker_m, names: Sequence[str] | None = None) -> RoomCalibration:
    """Fit ``p_room = R p_tracker + t`` to corresponding points ``(n, 3)`` in metres, n >= 3."""
    room = np.asarray(room_m, dtype=np.float64).reshape(-1, 3)
    tracker = np.asarray(tracker_m, dtype=np.float64).reshape(-1, 3)
    if room.shape != tracker.shape:
        raise CalibrationError(f"{len(room)} known points but {len(tracker)} measurements")
    if not (np.all(np.isfinite(room)) and np.all(np.isfinite(tracker))):
        raise CalibrationError("points must be finite")
    _check_spread(room, "known room points")
    names = list(names) if names is not None else [f"p{i + 1}" for i in range(len(room))]
    r, t = kabsch(tracker, room)
    fitted = tracker @ r.T + t
    res = np.linalg.norm(fitted - room, axis=1) * 1000.0
    mode, up = detect_mode(r)
    points = tuple(PointResidual(n, tuple(map(float, p)), tuple(map(float, f)), float(e))
                   for n, p, f, e in zip(names, room, fitted, res))
    return RoomCalibration(RigidTransform(r, t), points, mode, up)


@dataclass(frozen=True)
class PointMatch:
    """Which measured marker sits on each known point: ``order[i]`` = index of the marker on
    known point i. ``rms_mm`` of the best fit; ``runner_up_mm``: of the second-best assignment
    (inf if none); ``ambiguous`` when the two are too close to tell apart."""

    order: tuple[int, ...]
    rms_mm: float
    runner_up_mm: float
    ambiguous: bool


def match_points(room_m, tracker_m, tolerance_mm: float = 20.0) -> PointMatch:
    """Assign unlabelled measured markers ``(k, 3)`` to known points ``(n, 3)``, k >= n (extra
    markers are left over); see the module docstring. Raises :class:`CalibrationError` when no
    assignment is consistent."""
    room = np.asarray(room_m, dtype=np.float64).reshape(-1, 3)
    meas = np.asarray(tracker_m, dtype=np.float64).reshape(-1, 3)
    n, k = len(room), len(meas)
    if k < n:
        raise CalibrationError(f"{n} known points but only {k} markers seen")
    _check_spread(room, "known room points")
    tol = tolerance_mm / 1000.0
    dr = np.linalg.norm(room[:, None] - room[None], axis=-1)
    dm = np.linalg.norm(meas[:, None] - meas[None], axis=-1)
    fits: list[tuple[float, tuple[int, ...]]] = []
    assign: list[int] = []

    def dfs(i: int, used: int) -> None:
        if len(fits) > 10000:
            raise CalibrationError("too many consistent assignments: the known points are too regular")
        if i == n:
            r, t = kabsch(meas[assign], room)
            rms = float(np.sqrt(np.mean(fit_residuals(meas[assign], room, r, t) ** 2)))
            fits.append((rms * 1000.0, tuple(assign)))
            return
        for m in range(k):
            if used >> m & 1:
                continue
            if all(abs(dm[m, assign[j]] - dr[i, j]) <= tol for j in range(i)):
                assign.append(m)
                dfs(i + 1, used | (1 << m))
                assign.pop()

    dfs(0, 0)
    if not fits:
        raise CalibrationError(f"no assignment of the {k} markers to the {n} known points has distances "
                               f"within {tolerance_mm:g} mm of the known ones: check the room coordinates")
    fits.sort()
    best_rms, order = fits[0]
    runner = fits[1][0] if len(fits) > 1 else math.inf
    ambiguous = runner < max(3.0 * best_rms, 2.0)
    return PointMatch(order, best_rms, runner, ambiguous)
