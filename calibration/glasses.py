"""Glasses calibration: frames of the glasses' markers -> the marker layout, with a rigidity check.

Procedure: hold the glasses as a user wears them, facing the main wall, level, for a second or two
(a few hundred frames); small movements do not matter. Each frame's markers are identified
against a reference frame by their distances (:class:`vrfighter.rig.head.MarkerMatcher`), aligned to it with
a rigid fit, and averaged; this is repeated once with the average as the reference.

The layout is written in the glasses frame: the room's axes at the time of the recording (X to
the right along the wall = the wearer's right, Y up, Z towards the back of the head) with the
origin at the markers' centroid, sorted left to right. With ``keep_frame`` it is written in the
frame of an existing layout instead (so an eye offset measured for it stays valid).

Rigidity: after alignment, every marker's scatter about its mean (RMS, mm) and the standard
deviation of every marker-to-marker distance; a loose or wobbling marker shows up in both. If the
tracker also sent the glasses' ``6d`` body, the glasses frame's pose in that body frame is
estimated too (``glasses.in_body``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from vrfighter.geom.fit import kabsch
from vrfighter.geom.rotation import nearest_rotation
from vrfighter.rig.geometry import RigidTransform
from vrfighter.rig.head import MarkerMatcher

from .errors import CalibrationError
from .measure import persistent_points

MAX_RIGIDITY_MM = 1.5         # per-marker RMS scatter after alignment
MIN_FRAMES = 10


@dataclass(frozen=True)
class GlassesCalibration:
    """``markers_mm`` (n, 3) in the glasses frame; ``marker_rms_mm`` (n,) each marker's scatter;
    ``pair_std_mm``: largest standard deviation of a marker-to-marker distance; ``seen`` (n,)
    frames each marker was seen in; ``frames_used``/``frames_total``; ``signature_gap_mm``: the
    smallest difference between two marker distances (identification needs a few mm);
    ``in_body``: the glasses frame in the 6d body frame (None without 6d data)."""

    markers_mm: np.ndarray
    marker_rms_mm: np.ndarray
    pair_std_mm: float
    seen: np.ndarray
    frames_used: int
    frames_total: int
    signature_gap_mm: float
    in_body: RigidTransform | None = None

    def problems(self, max_rigidity_mm: float = MAX_RIGIDITY_MM, expected: int | None = None,
                 tolerance_mm: float = 4.0) -> list[str]:
        out = []
        for i, rms in enumerate(self.marker_rms_mm):
            if rms > max_rigidity_mm:
                out.append(f"marker {i}: scatter {rms:.2f} mm RMS > {max_rigidity_mm:g} mm (loose marker, "
                           "or the glasses flexed?)")
        if expected is not None and len(self.markers_mm) != expected:
            out.append(f"found {len(self.markers_mm)} markers, expected {expected}")
        if self.signature_gap_mm < 2.0 * tolerance_mm:
            out.append(f"two marker distances differ by only {self.signature_gap_mm:.1f} mm (< 2 x "
                       f"{tolerance_mm:g} mm): the glasses cannot be identified reliably from raw markers")
        if self.frames_used < MIN_FRAMES:
            out.append(f"only {self.frames_used} usable frames (need {MIN_FRAMES})")
        return out

    def to_json(self) -> dict:
        return {"markers_mm": np.round(self.markers_mm, 4).tolist(),
                "marker_rms_mm": np.round(self.marker_rms_mm, 4).tolist(), "pair_std_mm": self.pair_std_mm,
                "seen": self.seen.tolist(), "frames_used": self.frames_used, "frames_total": self.frames_total,
                "signature_gap_mm": self.signature_gap_mm,
                "in_body": None if self.in_body is None else {
                    "rotation": self.in_body.rotation.tolist(),
                    "translation_mm": (self.in_body.translation * 1000).tolist()}}


def _align(points: np.ndarray, matcher: MarkerMatcher, reference: np.ndarray):
    labels = np.array(matcher.match([tuple(p) for p in points]))
    ok = labels >= 0
    if ok.sum() < 3:
        return None
    r, t = kabsch(reference[labels[ok]], points[ok])     # points ≈ r ref + t
    return labels, ok, r, t


def calibrate_glasses(marker_frames: Sequence[np.ndarray], to_room: RigidTransform | None = None, *,
                      count: int | None = None, bodies: Sequence | None = None,
                      keep_frame_mm=None, tolerance_mm: float = 4.0) -> GlassesCalibration:
    """The layout from per-frame marker positions ``(k_i, 3)`` in metres, tracker frame.

    ``to_room``: the rig's tracker-to-room transform (its rotation orients the layout; default
    identity). ``count``: the number of glasses markers (default: the most common count per
    frame). ``bodies``: per frame the 6d body ``(R, t_m)`` in the tracker frame or None.
    ``keep_frame_mm``: an existing layout (n, 3) to express the result in.
    """
    frames = [np.asarray(f, dtype=np.float64).reshape(-1, 3) for f in marker_frames]
    total = len(frames)
    if total == 0:
        raise CalibrationError("no frames with markers: is the tracker sending 3d marker output?")
    # the reference: markers that persist across the frames (strays come and go)
    persistent, seen_counts, _ = persistent_points([f for f in frames if len(f)], 0.015)
    if count is None:
        count = len(persistent)
    if count < 3 or len(persistent) < count:
        raise CalibrationError(f"found {len(persistent)} markers that stay with the glasses, expected exactly "
                               f"{count} (were the glasses held still, and all markers visible?)")
    reference = persistent[:count]
    tol = tolerance_mm / 1000.0
    for _ in range(2):
        matcher = MarkerMatcher(reference, tol)
        sums = np.zeros((count, 3))
        sq = [[] for _ in range(count)]
        seen = np.zeros(count, dtype=int)
        poses: dict[int, tuple] = {}
        used = 0
        for idx, pts in enumerate(frames):
            got = _align(pts, matcher, reference)
            if got is None:
                continue
            labels, ok, r, t = got
            aligned = (pts[ok] - t) @ r          # back into the reference frame
            for lab, p in zip(labels[ok], aligned):
                sums[lab] += p
                sq[lab].append(p)
                seen[lab] += 1
            poses[idx] = (r, t)
            used += 1
        if np.any(seen == 0):
            raise CalibrationError(f"marker(s) {np.flatnonzero(seen == 0).tolist()} of the reference frame were "
                                   "never identified again")
        reference = sums / seen[:, None]
    scatter = np.array([np.sqrt(np.mean(np.sum((np.array(s) - reference[i]) ** 2, axis=1))) * 1000.0
                        for i, s in enumerate(sq)])
    pair_std = _pair_std_mm(frames, MarkerMatcher(reference, tol), count)
    # the glasses frame: p_ref = a @ p_g + b
    if keep_frame_mm is not None:
        existing = np.asarray(keep_frame_mm, dtype=np.float64).reshape(-1, 3) / 1000.0
        if len(existing) != count:
            raise CalibrationError(f"keep_frame: the existing layout has {len(existing)} markers, found {count}")
        labels = MarkerMatcher(reference, tol * 3).match([tuple(p) for p in existing])
        if sorted(labels) != list(range(count)):
            raise CalibrationError("keep_frame: the new markers do not match the existing layout "
                                   "(different glasses?)")
        a, b = kabsch(existing, reference[labels])     # reference[labels] ≈ a existing + b
        layout = (reference[labels] - b) @ a
    else:
        # orient by the mean pose over the frames, not by the (noisy) reference frame's
        r_mean = nearest_rotation(np.mean([r for r, _ in poses.values()], axis=0))
        r_room = to_room.rotation if to_room is not None else np.eye(3)
        a = (r_room @ r_mean).T
        b = reference.mean(axis=0)
        layout = (reference - b) @ a                   # rows of R_room R_mean (p_ref - centroid)
        order = np.lexsort((layout[:, 1], layout[:, 0]))
        layout, scatter, seen = layout[order], scatter[order], seen[order]
    in_body = _in_body(bodies, poses, a, b) if bodies is not None else None
    d = np.linalg.norm(layout[:, None] - layout[None], axis=-1)
    i, j = np.triu_indices(count, 1)
    sig = np.sort(d[i, j]) * 1000.0
    gap = float(np.diff(sig).min()) if len(sig) > 1 else float("inf")
    return GlassesCalibration(layout * 1000.0, scatter, pair_std, seen, used, total, gap, in_body)


def _pair_std_mm(frames, matcher: MarkerMatcher, count: int) -> float:
    dists: dict[tuple[int, int], list[float]] = {}
    for pts in frames:
        labels = matcher.match([tuple(p) for p in pts])
        idx = [(lab, p) for lab, p in zip(labels, pts) if lab >= 0]
        for x in range(len(idx)):
            for y in range(x + 1, len(idx)):
                key = tuple(sorted((idx[x][0], idx[y][0])))
                dists.setdefault(key, []).append(float(np.linalg.norm(idx[x][1] - idx[y][1])))
    stds = [np.std(v) for v in dists.values() if len(v) > 1]
    return float(max(stds) * 1000.0) if stds else 0.0


def _in_body(bodies, poses, a, b) -> RigidTransform | None:
    """The glasses frame in the 6d body frame, averaged over the frames that have both."""
    rots, trans = [], []
    for idx, (r, t) in poses.items():
        body = bodies[idx] if idx < len(bodies) else None
        if body is None:
            continue
        rb, tb = (np.asarray(x, dtype=np.float64) for x in body)
        # glasses -> tracker: p = r (a p_g + b) + t ; body -> tracker: p = rb p_b + tb
        rots.append(rb.T @ r @ a)
        trans.append(rb.T @ (r @ b + t - tb))
    if not rots:
        return None
    return RigidTransform(nearest_rotation(np.mean(rots, axis=0)), np.mean(trans, axis=0))
