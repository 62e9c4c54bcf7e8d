"""The three procedures end to end: measurements -> result -> a new rig -> the rig file on disk.

``room_from_*``, ``glasses_from_frames`` and ``screens_from_*`` compute results (pure, from
arrays or frames); ``apply_*`` put a result into a copy of the rig; :func:`write_rig` writes it
atomically with the previous file kept as ``<file>.bak`` and refuses when the result has
problems (residuals over the thresholds) unless ``force``.

Measurement files (TOML), for points measured by hand or by another program:

- room points (``calibrate room --points FILE``)::

    [[points]]
    name = "wall lower left"
    room_m = [-1.5, 0.0, 0.0]          # where the point is in the room
    tracker_mm = [-1498.7, 2.1, 3.4]   # optional: where the tracker saw it (else measured)

- screen corners (``calibrate screens --corners FILE``), four corners in the order lower-left,
  lower-right, upper-right, upper-left, either as the tracker saw them or in the room::

    [[screens]]
    name = "wall"
    corners_tracker_mm = [[...], [...], [...], [...]]    # or corners_room_m
"""

from __future__ import annotations

import datetime as _dt
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from vrfighter.rig.rigfile import Rig, RigFileError, save_rig

from .errors import CalibrationError
from .glasses import GlassesCalibration
from .measure import StillPeriod
from .room import RoomCalibration, match_points, register_room
from .screens import ScreenCalibration, fit_rectangle


class Refused(Exception):
    """A result with problems was not written (``problems`` lists them)."""

    def __init__(self, problems: Sequence[str]):
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


# ---------------------------------------------------------------------------------------------
# measurement files

@dataclass(frozen=True)
class KnownPoint:
    name: str
    room_m: tuple[float, float, float]
    tracker_m: tuple[float, float, float] | None = None


def _triple(value, where: str, scale: float = 1.0) -> tuple[float, float, float]:
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise CalibrationError(f"{where}: expected [x, y, z], got {value!r}")
    return tuple(float(v) * scale for v in value)


def _load_toml(path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as err:
        raise CalibrationError(f"{path}: not valid TOML: {err}") from None
    except UnicodeDecodeError as err:
        raise CalibrationError(f"{path}: not UTF-8 text (byte {err.start}); save it as UTF-8") from None
    except OSError as err:
        raise CalibrationError(f"{path}: {err.strerror or err}") from None


def read_points(path) -> list[KnownPoint]:
    """The ``[[points]]`` of a room-points file (see the module docstring)."""
    doc = _load_toml(path)
    items = doc.get("points")
    if not isinstance(items, list) or not items:
        raise CalibrationError(f"{path}: no [[points]] tables")
    out = []
    for i, p in enumerate(items):
        where = f"{path}: points[{i}]"
        if not isinstance(p, dict) or "room_m" not in p:
            raise CalibrationError(f"{where}: needs room_m = [x, y, z]")
        name = str(p.get("name", f"p{i + 1}"))
        tracker = _triple(p["tracker_mm"], f"{where}.tracker_mm", 0.001) if "tracker_mm" in p else None
        out.append(KnownPoint(name, _triple(p["room_m"], f"{where}.room_m"), tracker))
    return out


def read_corners(path) -> dict[str, tuple[str, np.ndarray]]:
    """``{screen name: ("tracker" | "room", corners (4, 3) metres)}`` from a corners file."""
    doc = _load_toml(path)
    items = doc.get("screens")
    if not isinstance(items, list) or not items:
        raise CalibrationError(f"{path}: no [[screens]] tables")
    out = {}
    for i, s in enumerate(items):
        where = f"{path}: screens[{i}]"
        if not isinstance(s, dict) or "name" not in s:
            raise CalibrationError(f"{where}: needs name = \"...\"")
        if "corners_tracker_mm" in s:
            frame, key, scale = "tracker", "corners_tracker_mm", 0.001
        elif "corners_room_m" in s:
            frame, key, scale = "room", "corners_room_m", 1.0
        else:
            raise CalibrationError(f"{where}: needs corners_tracker_mm or corners_room_m (four [x, y, z])")
        corners = s[key]
        if not isinstance(corners, list) or len(corners) != 4:
            raise CalibrationError(f"{where}.{key}: four corners: lower-left, lower-right, upper-right, upper-left")
        out[str(s["name"])] = (frame, np.array([_triple(c, f"{where}.{key}[{j}]", scale)
                                               for j, c in enumerate(corners)]))
    return out


# ---------------------------------------------------------------------------------------------
# room

def room_from_points(points: Sequence[KnownPoint]) -> RoomCalibration:
    """From known points that all carry their tracker measurement."""
    missing = [p.name for p in points if p.tracker_m is None]
    if missing:
        raise CalibrationError(f"no tracker measurement for {', '.join(missing)} (give tracker_mm, or measure "
                               "them with --recording/--live)")
    return register_room([p.room_m for p in points], [p.tracker_m for p in points], [p.name for p in points])


def room_from_markers(points: Sequence[KnownPoint], markers_m: np.ndarray,
                      tolerance_mm: float = 20.0) -> tuple[RoomCalibration, object]:
    """From markers placed on all the points at once (unlabelled); refuses an ambiguous match."""
    room = np.array([p.room_m for p in points])
    match = match_points(room, markers_m, tolerance_mm)
    if match.ambiguous:
        raise CalibrationError(f"the markers fit the known points in more than one way (best {match.rms_mm:.2f} mm, "
                               f"next {match.runner_up_mm:.2f} mm RMS): the points are too symmetric; add a point "
                               "off the symmetry, or place the pointer on them one at a time")
    measured = np.asarray(markers_m)[list(match.order)]
    return register_room(room, measured, [p.name for p in points]), match


def room_from_pointer(points: Sequence[KnownPoint], periods: Sequence[StillPeriod]) -> RoomCalibration:
    """From a pointer held still on each point in turn (the still periods in order)."""
    if len(periods) != len(points):
        raise CalibrationError(f"found {len(periods)} still periods of the pointer, expected {len(points)} "
                               f"(one per point, in the order of the points file)")
    return register_room([p.room_m for p in points], [s.position for s in periods], [p.name for p in points])


def apply_room(rig: Rig, result: RoomCalibration) -> Rig:
    """The rig with the new tracker-to-room transform and the calibration mode it implies."""
    tracker = replace(rig.tracker, to_room=result.to_room, calibration=result.mode)
    return replace(rig, tracker=tracker)


# ---------------------------------------------------------------------------------------------
# glasses

def apply_glasses(rig: Rig, result: GlassesCalibration) -> Rig:
    g = replace(rig.glasses, markers_mm=np.round(result.markers_mm, 4),
                in_body=result.in_body if result.in_body is not None else rig.glasses.in_body)
    return replace(rig, glasses=g)


# ---------------------------------------------------------------------------------------------
# screens

def screens_from_corners(rig: Rig, corners: dict[str, tuple[str, np.ndarray]]) -> dict[str, ScreenCalibration]:
    """Fit every screen of a corners file; tracker-frame corners go through ``tracker.to_room``."""
    out = {}
    for name, (frame, c) in corners.items():
        if name not in {s.name for s in rig.screens}:
            _no_screen(rig, name)
        room = rig.tracker.to_room.apply(c) if frame == "tracker" else c
        out[name] = fit_rectangle(room)
    return out


def screens_from_pointer(rig: Rig, names: Sequence[str], periods: Sequence[StillPeriod]) -> dict[str, ScreenCalibration]:
    """Four still periods per screen, screens in the order given, corners LL, LR, UR, UL."""
    for n in names:
        if n not in {s.name for s in rig.screens}:
            _no_screen(rig, n)
    if len(periods) != 4 * len(names):
        raise CalibrationError(f"found {len(periods)} still periods of the pointer, expected {4 * len(names)} "
                               f"(4 corners x {len(names)} screen(s): lower-left, lower-right, upper-right, upper-left)")
    out = {}
    for i, n in enumerate(names):
        tracker = np.array([p.position for p in periods[4 * i:4 * i + 4]])
        out[n] = fit_rectangle(rig.tracker.to_room.apply(tracker))
    return out


def _no_screen(rig: Rig, name: str):
    raise CalibrationError(f"the rig has no screen {name!r} (screens: {', '.join(s.name for s in rig.screens)}); "
                           "add a [[screens]] table with its pixels and output first")


def apply_screens(rig: Rig, results: dict[str, ScreenCalibration]) -> Rig:
    screens = []
    for s in rig.screens:
        r = results.get(s.name)
        if r is None:
            screens.append(s)
            continue
        screens.append(replace(s, lower_left=_r(r.lower_left), lower_right=_r(r.lower_right),
                               upper_left=_r(r.upper_left), upper_right_measured=None))
    return replace(rig, screens=tuple(screens))


def _r(v):
    return tuple(round(float(x), 6) for x in v)


# ---------------------------------------------------------------------------------------------
# writing

def write_rig(rig: Rig, path, what: str, problems: Sequence[str] = (), force: bool = False) -> Path | None:
    """Write ``rig`` to ``path`` unless there are problems (then :class:`Refused`), or ``force``.

    Atomic (temporary file, then rename); an existing file is kept as ``<path>.bak``. Returns the
    backup's path or None. A header comment records what was calibrated and when.
    """
    if problems and not force:
        raise Refused(problems)
    stamp = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
    header = (f"vrfighter rig file, written by `vrfighter calibrate {what}` on {stamp}"
              + (" (FORCED despite: " + "; ".join(problems) + ")" if problems else "")
              + "\nRoom frame: metres, Y up, origin on the floor at the middle of the main wall's bottom edge.")
    try:
        return save_rig(rig, path, header=header)
    except RigFileError as err:
        raise CalibrationError(f"the calibrated rig would not be a valid rig file:\n{err}") from None
