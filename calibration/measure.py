"""Measurements out of tracker frames: a pointer's tip, still periods, averaged marker clouds.

Pure: :class:`vrfighter.drivers.dtrack.Frame` values (and their times) in, numpy out, tracker frame, metres.
The calibration commands get frames from a recording (``vrfighter tracker record``) or live from
the tracker and hand them to these functions.

Pointers (``--pointer``): ``tool:ID`` an ART measurement tool (its ``6dmt2``/``6dmt`` position is
the tip), ``body:ID`` a ``6d`` body with the tip at ``tip_mm`` in the body frame, ``flystick:ID``
likewise for a Flystick, ``marker`` a single ``3d`` marker (the one nearest the previous sample).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from .errors import CalibrationError

POINTER_KINDS = ("tool", "body", "flystick", "marker")


class Pointer(NamedTuple):
    kind: str
    id: int = 0
    tip_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def describe(self) -> str:
        return "a single 3d marker" if self.kind == "marker" else f"{self.kind} {self.id}"


def parse_pointer(text: str, tip_mm: Sequence[float] | None = None) -> Pointer:
    """``"tool:0"``, ``"body:2"``, ``"flystick:0"`` or ``"marker"``; ``tip_mm`` for body/flystick."""
    kind, _, ident = text.strip().partition(":")
    kind = kind.lower()
    if kind not in POINTER_KINDS:
        raise CalibrationError(f"pointer {text!r}: expected tool:ID, body:ID, flystick:ID or marker")
    if kind == "marker":
        if ident:
            raise CalibrationError("pointer 'marker' takes no id (marker ids are not persistent)")
        return Pointer("marker")
    try:
        number = int(ident)
    except ValueError:
        raise CalibrationError(f"pointer {text!r}: the id must be an integer, e.g. {kind}:0") from None
    tip = tuple(float(v) / 1000.0 for v in (tip_mm or (0.0, 0.0, 0.0)))
    if len(tip) != 3:
        raise CalibrationError("tip offset: three numbers in mm, e.g. 0,0,-120")
    return Pointer(kind, number, tip)


def _pose_point(pos_mm, rot, tip_m) -> np.ndarray:
    r = np.array(rot, dtype=np.float64).reshape(3, 3).T
    return np.array(pos_mm, dtype=np.float64) / 1000.0 + r @ np.asarray(tip_m)


def pointer_track(frames: Sequence, times: Sequence[float], pointer: Pointer) -> tuple[np.ndarray, np.ndarray]:
    """``(times (m,), tip positions (m, 3))`` for the frames in which the pointer was tracked."""
    ts, ps = [], []
    last = None
    for frame, t in zip(frames, times):
        p = None
        if pointer.kind == "tool":
            for rec in (frame.tools or ()) + (frame.tools_v1 or ()):
                if rec.id == pointer.id and rec.quality >= 0:
                    p = np.array(rec.pos_mm) / 1000.0
                    break
        elif pointer.kind == "body":
            for rec in frame.bodies or ():
                if rec.id == pointer.id and rec.quality >= 0:
                    p = _pose_point(rec.pos_mm, rec.rot, pointer.tip_m)
                    break
        elif pointer.kind == "flystick":
            for rec in (frame.flysticks or ()) + (frame.flysticks_v1 or ()):
                if rec.id == pointer.id and rec.quality >= 0:
                    p = _pose_point(rec.pos_mm, rec.rot, pointer.tip_m)
                    break
        else:
            markers = [np.array(m.pos_mm) / 1000.0 for m in frame.markers or ()]
            if len(markers) == 1 or (markers and last is not None):
                p = markers[0] if last is None else min(markers, key=lambda q: float(np.linalg.norm(q - last)))
        if p is not None:
            ts.append(float(t))
            ps.append(p)
            last = p
    return np.array(ts), np.array(ps).reshape(-1, 3)


@dataclass(frozen=True)
class StillPeriod:
    """A stretch of time the pointer rested: ``start``/``end`` (s), mean position (m), the RMS
    scatter about it (mm) and the number of samples."""

    start: float
    end: float
    position: np.ndarray
    scatter_mm: float
    samples: int

    @property
    def duration(self) -> float:
        return self.end - self.start


def still_periods(times, positions, radius_mm: float = 3.0, min_duration_s: float = 0.5) -> list[StillPeriod]:
    """Maximal runs of samples that stay within ``radius_mm`` of the run's first sample and last at
    least ``min_duration_s``, in time order."""
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    radius = radius_mm / 1000.0
    out: list[StillPeriod] = []
    i, n = 0, len(t)
    while i < n:
        j = i + 1
        while j < n and np.linalg.norm(p[j] - p[i]) <= radius:
            j += 1
        if t[j - 1] - t[i] >= min_duration_s:
            seg = p[i:j]
            mean = seg.mean(axis=0)
            scatter = float(np.sqrt(np.mean(np.sum((seg - mean) ** 2, axis=1)))) * 1000.0
            out.append(StillPeriod(float(t[i]), float(t[j - 1]), mean, scatter, j - i))
            i = j
        else:
            i += 1
    return out


def marker_frames(frames: Sequence) -> list[np.ndarray]:
    """Each frame's ``3d`` markers as ``(k, 3)`` metres (frames without a 3d line give (0, 3))."""
    return [np.array([m.pos_mm for m in f.markers or ()], dtype=np.float64).reshape(-1, 3) / 1000.0
            for f in frames]


def body_poses(frames: Sequence, body_id: int) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """Per frame the tracked ``6d`` body ``(R, t_m)`` with this id, or None."""
    out = []
    for f in frames:
        b = f.body(body_id) if f.bodies else None
        out.append(None if b is None or b.quality < 0 else (b.rot_matrix, b.pos_m))
    return out


def persistent_points(arrays: Sequence[np.ndarray], radius_m: float = 0.01,
                      min_fraction: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points that stay put across frames (markers lying still), clustered over the frames.

    Each point joins the nearest cluster (by its running mean) within ``radius_m`` or starts a new
    one; clusters seen in at least ``min_fraction`` of the frames are kept, most often seen first.
    Returns ``(means (k, 3), counts (k,), scatter_mm (k,) RMS)``.
    """
    means: list[np.ndarray] = []
    members: list[list[np.ndarray]] = []
    frames = [np.asarray(a, dtype=np.float64).reshape(-1, 3) for a in arrays]
    for a in frames:
        taken: set[int] = set()
        for p in a:
            best, best_d = -1, radius_m
            for c, m in enumerate(means):
                if c in taken:
                    continue
                d = float(np.linalg.norm(p - m))
                if d <= best_d:
                    best, best_d = c, d
            if best < 0:
                means.append(p.copy())
                members.append([p])
                taken.add(len(means) - 1)
            else:
                members[best].append(p)
                means[best] = np.mean(members[best], axis=0)
                taken.add(best)
    n = max(len(frames), 1)
    keep = sorted((c for c in range(len(means)) if len(members[c]) >= min_fraction * n),
                  key=lambda c: -len(members[c]))
    out = np.array([means[c] for c in keep]).reshape(-1, 3)
    counts = np.array([len(members[c]) for c in keep], dtype=int)
    scatter = np.array([np.sqrt(np.mean(np.sum((np.array(members[c]) - means[c]) ** 2, axis=1))) * 1000.0
                        for c in keep])
    return out, counts, scatter


def marker_cloud(frames: Sequence, match_radius_mm: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Markers lying still (e.g. placed on room points), averaged over the frames: ``(means (k, 3)
    m, scatter (k,) mm RMS)``; markers seen in fewer than half the frames (strays) are dropped."""
    arrays = [a for a in marker_frames(frames) if len(a)]
    if not arrays:
        raise CalibrationError("no 3d markers in the frames: is 3d output switched on in DTrack?")
    means, _, scatter = persistent_points(arrays, match_radius_mm / 1000.0)
    return means, scatter
