"""Lower bounds of the search's score over groups of poses: what lets the fast search prove it
has the best clip without scoring every pose (issue 20).

The search's score of a candidate pose ``p`` (a pose row of the database) for the current pose
``q_i`` (decoded onto p's actor) and the constraint ``c_i`` (fighter root frame, metres) is
``w_pose * d_qr + w_constraint * d_cr`` among the poses whose aligned hit box holds ``c_i``
(:mod:`vrfighter.motion.retrieval`). The poses before the hit of every clip are cut into
**groups** of a few consecutive rows (:data:`GROUP_ROWS`, about 0.13 s of clip); per group:

- **pose term**: ``sqrt(d_qr)`` is a distance (the Kovar-Gleicher distance is the Euclidean
  distance between clouds minimised over rotations about Y and floor translations, which act as
  isometries), so it obeys the triangle inequality: with the group's middle pose ``m`` and its
  radius ``r = max sqrt(d(m, p))`` over the group,
  ``d_qr(q, p) >= max(0, sqrt(d(q, m)) - r)^2`` for every pose of the group;
- **where the alignment can put the constraint**: the fit's floor translation is
  ``t = mean(q) - R mean(p)`` (horizontal means, root frames), so ``|t| <= tau = |mean q| +
  |mean p|``, and the constraint brought into the clip's start frame lies at the horizontal
  distance ``rho = |c_h - t|``, within ``[|c_h| - tau, |c_h| + tau]``, of the pose's root, at
  the height ``c_y`` (heights survive any alignment);
- **filter**: a pose can pass only if ``c_y`` is within the clip's box (grown by the margin)
  and that ring of radii meets the box's floor rectangle (distances from the roots of the
  group's poses to the rectangle, nearest and farthest);
- **constraint term**: ``d_cr`` is at least the distance from that ring at height ``c_y`` to
  the box of the rest of the approach (from the group's first pose to the clip's hit):
  ``sqrt(gap_y^2 + gap_h^2)``.

Both bounds hold for every pose of the group, so scoring groups best-first and stopping when the
next group's bound reaches the best score found proves the result (within a relative tolerance
when one is allowed). Units: metres, m^2 for ``d_qr``; frames as in :mod:`vrfighter.motion.database`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .alignment import kovar_align

GROUP_ROWS = 4
"""Consecutive pose rows per group (about 0.13 s of clip at 30 poses per second)."""
_CHUNK = 1 << 16


def _rect_distances(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest and farthest distances ``(M,)`` from floor points ``(M, 2)`` to rectangles
    ``lo``/``hi`` ``(M, 2)`` (the floor coordinates x, z of a box)."""
    near = np.maximum(0.0, np.maximum(lo - points, points - hi))
    far = np.maximum(np.abs(points - lo), np.abs(points - hi))
    return np.sqrt((near * near).sum(1)), np.sqrt((far * far).sum(1))


@dataclass
class GroupBounds:
    """The groups of one database (arrays over groups, sorted by kind then actor then row).

    ``start``/``stop``: the group's pose rows ``start:stop``; ``clip``, ``actor``, ``kind``
    (index into :data:`~vrfighter.motion.strikes.KINDS`); ``centre`` its middle row; ``radius``
    (m, of ``sqrt(d_qr)``); ``spread`` the largest ``|mean p|`` of its poses (m); ``box_y``
    ``(G, 2)`` the clip box's height range grown by the margin and ``box_near``/``box_far`` the
    distances from its poses' roots to the grown box's floor rectangle (least, greatest);
    ``appr_y``, ``appr_near``, ``appr_far`` the same for the rest of the approach (ungrown);
    ``slices``: (kind, actor) -> the groups' slice; ``group_of`` ``(N,)`` each pose row's group
    (-1 for the rows after a hit); ``appr_lo``/``appr_hi`` and ``box_lo``/``box_hi`` ``(G, 3)``:
    the rest of the approach's box and the grown clip box (clip start frame).
    """

    start: np.ndarray
    stop: np.ndarray
    clip: np.ndarray
    actor: np.ndarray
    kind: np.ndarray
    centre: np.ndarray
    radius: np.ndarray
    spread: np.ndarray
    box_y: np.ndarray
    box_near: np.ndarray
    box_far: np.ndarray
    appr_y: np.ndarray
    appr_near: np.ndarray
    appr_far: np.ndarray
    slices: dict
    group_of: np.ndarray
    appr_lo: np.ndarray
    appr_hi: np.ndarray
    box_lo: np.ndarray
    box_hi: np.ndarray

    @property
    def n(self) -> int:
        return int(len(self.start))

    @classmethod
    def build(cls, *, pose_points: np.ndarray, pose_clip: np.ndarray, pose_frame: np.ndarray,
              usable: np.ndarray, row_root: np.ndarray, clip_kind: np.ndarray, clip_actor: np.ndarray,
              boxes: np.ndarray, approach: np.ndarray, margin: float, group_rows: int = GROUP_ROWS
              ) -> "GroupBounds":
        """Groups of the ``usable`` rows (each clip's rows before its hit, a prefix of its rows)
        from the retriever's arrays: ``pose_points (N, P, 3)`` in each pose's root frame,
        ``row_root (N, 2)`` each pose's root on the floor of its clip's start frame,
        ``boxes (C, 2, 3)``, ``approach (C, L, 3)`` (frames 0 .. hit, padded with inf)."""
        rows = np.flatnonzero(usable)
        clip = pose_clip[rows]
        # rank of each usable row within its clip -> group number within the clip
        first = np.concatenate(([True], clip[1:] != clip[:-1]))
        run_start = np.maximum.accumulate(np.where(first, np.arange(len(rows)), 0))
        rank = np.arange(len(rows)) - run_start
        new_group = first | (rank % group_rows == 0)
        gstart_idx = np.flatnonzero(new_group)
        gstop_idx = np.append(gstart_idx[1:], len(rows))
        start, stop = rows[gstart_idx], rows[gstop_idx - 1] + 1
        gclip = pose_clip[start].astype(np.int64)
        order = np.lexsort((start, clip_actor[gclip], clip_kind[gclip]))
        start, stop, gclip = start[order], stop[order], gclip[order]
        centre = start + (stop - start - 1) // 2
        # per row: its group's centre, the radius term and |mean p|
        sizes = stop - start
        member = np.repeat(start, sizes) + (np.arange(int(sizes.sum())) - np.repeat(np.cumsum(sizes) - sizes, sizes))
        of = np.repeat(np.arange(len(start)), sizes)
        dist = np.empty(len(member))
        for a in range(0, len(member), _CHUNK):
            m = member[a:a + _CHUNK]
            dist[a:a + _CHUNK] = kovar_align(pose_points[centre[of[a:a + _CHUNK]]], pose_points[m]).distance
        radius = np.zeros(len(start))
        np.maximum.at(radius, of, np.sqrt(dist))
        mean_h = np.asarray(pose_points[member][:, :, [0, 2]], dtype=np.float64).mean(axis=1)
        spread = np.zeros(len(start))
        np.maximum.at(spread, of, np.sqrt((mean_h * mean_h).sum(1)))
        # the clip box grown by the margin and the rest of the approach from the group's first pose
        box = boxes[gclip]
        grown_lo, grown_hi = box[:, 0] - margin, box[:, 1] + margin
        # per clip and frame f: the box of its approach frames f .. hit (suffix minima, maxima)
        finite = np.isfinite(approach[..., :1])
        suffix_lo = np.minimum.accumulate(approach[:, ::-1], axis=1)[:, ::-1]
        suffix_hi = np.maximum.accumulate(np.where(finite, approach, -np.inf)[:, ::-1], axis=1)[:, ::-1]
        first_frame = pose_frame[start].astype(np.int64)
        appr_lo = suffix_lo[gclip, first_frame].astype(np.float64)
        appr_hi = suffix_hi[gclip, first_frame].astype(np.float64)
        del suffix_lo, suffix_hi
        roots = row_root[member]
        near_b, far_b = _rect_distances(roots, grown_lo[of][:, [0, 2]], grown_hi[of][:, [0, 2]])
        near_a, far_a = _rect_distances(roots, appr_lo[of][:, [0, 2]], appr_hi[of][:, [0, 2]])
        g = len(start)
        box_near, app_near = np.full(g, np.inf), np.full(g, np.inf)
        box_far, app_far = np.zeros(g), np.zeros(g)
        np.minimum.at(box_near, of, near_b)
        np.maximum.at(box_far, of, far_b)
        np.minimum.at(app_near, of, near_a)
        np.maximum.at(app_far, of, far_a)
        kind, actor = clip_kind[gclip].astype(np.int64), clip_actor[gclip].astype(np.int64)
        slices = {}
        keys = kind * (int(actor.max()) + 1 if len(actor) else 1) + actor
        edges = np.flatnonzero(np.concatenate(([True], keys[1:] != keys[:-1], [True])))
        for a, b in zip(edges[:-1], edges[1:]):
            slices[(int(kind[a]), int(actor[a]))] = slice(int(a), int(b))
        group_of = np.full(len(pose_clip), -1, dtype=np.int64)
        group_of[member] = of
        return cls(start, stop, gclip, actor, kind, centre, radius, spread,
                   np.stack([grown_lo[:, 1], grown_hi[:, 1]], axis=1), box_near, box_far,
                   np.stack([appr_lo[:, 1], appr_hi[:, 1]], axis=1), app_near, app_far, slices, group_of,
                   appr_lo, appr_hi, grown_lo, grown_hi)

    def of_rows(self, rows: np.ndarray) -> np.ndarray:
        """The groups of pose rows (usable rows only)."""
        return self.group_of[rows]

    def rows(self, groups: np.ndarray) -> np.ndarray:
        """The pose rows of ``groups``, in the groups' order."""
        s, e = self.start[groups], self.stop[groups]
        sizes = e - s
        return np.repeat(s, sizes) + (np.arange(int(sizes.sum())) - np.repeat(np.cumsum(sizes) - sizes, sizes))

    def pose_bound(self, groups, centre_distance: np.ndarray) -> np.ndarray:
        """The ``d_qr`` bound (m^2) of every pose of ``groups`` from ``centre_distance``
        (``d_qr`` of the group's actor's query to its centre, m^2): ``max(0, sqrt d - r)^2``."""
        return np.maximum(0.0, np.sqrt(centre_distance) - self.radius[groups]) ** 2

    def ring_bounds(self, groups, query_mean: np.ndarray, constraint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For ``groups``: ``(d_cr bound (m), can pass the filter)`` from ``query_mean``
        (``|mean q|`` of each group's actor's query, m) and ``constraint`` ``(G, 3)`` (the
        actor's ``c_i``), one per group; no alignment needed."""
        tau = query_mean + self.spread[groups]
        h = np.hypot(constraint[:, 0], constraint[:, 2])
        rho_lo, rho_hi = np.maximum(0.0, h - tau), h + tau
        y = constraint[:, 1]
        by = self.box_y[groups]
        can = (y >= by[:, 0]) & (y <= by[:, 1]) & (rho_lo <= self.box_far[groups]) & (rho_hi >= self.box_near[groups])
        ay = self.appr_y[groups]
        gap_y = np.maximum(0.0, np.maximum(ay[:, 0] - y, y - ay[:, 1]))
        gap_h = np.maximum(0.0, np.maximum(rho_lo - self.appr_far[groups], self.appr_near[groups] - rho_hi))
        return np.sqrt(gap_y * gap_y + gap_h * gap_h), can

    def lower_bounds(self, groups, centre_distance: np.ndarray, query_mean: np.ndarray,
                     constraint: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(d_qr bound (m^2), d_cr bound (m), can pass the filter)``: :meth:`pose_bound` and
        :meth:`ring_bounds` together."""
        cr, can = self.ring_bounds(groups, query_mean, constraint)
        return self.pose_bound(groups, centre_distance), cr, can


__all__ = ["GROUP_ROWS", "GroupBounds"]
