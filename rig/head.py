"""The user's head from tracker frames: identify the glasses, fit their pose, filter, predict.

Per tracker frame (all in the room frame of ``architecture.md``, metres):

1. **Measure** (:meth:`HeadSolver.measure`, pure): from the glasses' ``6d`` body when the tracker
   sends it, else from the raw ``3d`` markers. Marker ids are not persistent, so the five-marker
   constellation is identified by its *distance signature*: every pair of seen markers whose
   distance matches a pair of the layout (within ``match_tolerance_mm``) constrains which layout
   markers the two can be; a small interpretation-tree search finds the largest consistent
   labelling (stray reflections match nothing and are left out). The pose is the least-squares
   rigid fit (Kabsch) of the labelled layout markers (at least ``min_markers``); a marker further
   than ``max_residual_mm`` from the fit is dropped and the fit redone.
   The **target** is the centroid of *all* layout markers under the fitted pose, so an occluded
   marker does not shift it; the eyes are ``eye_centre_mm`` +- ``ipd_mm / 2`` along the glasses'
   X axis.
2. **Filter and predict** (:class:`HeadTracker`, a small state machine fed with times): a One
   Euro filter on the target and one on the orientation (:mod:`vrfighter.rig.filters`), then
   constant-velocity prediction ``prediction_s`` ahead. Status: ``tracked`` (a fit this frame),
   ``coasting`` (no fit for at most ``coast_s``: the last filtered state extrapolated), ``lost``
   (longer: the state frozen where coasting ended; the filters restart on the next fit).

Frames: the glasses frame has X to the wearer's right, Y up, Z out of the back of the head; the
``6d`` body frame is mapped onto it with ``glasses.in_body``; tracker coordinates go to the room
with ``tracker.to_room``. Per-frame code uses plain floats (NumPy only for the 3x3 SVD).
"""

from __future__ import annotations

import bisect
import enum
import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from vrfighter.geom.fit_unrolled import kabsch_small
from vrfighter.geom.mat3 import rows_mm, rows_mv, rows_of
from vrfighter.geom.quat import Quat, quat_from_matrix, quat_to_rows

from .filters import OneEuroOrientation, OneEuroPoint, predict_orientation, predict_point
from .geometry import RigidTransform
from .rigfile import Glasses, HeadConfig, Rig, TrackerConfig

Vec3 = tuple[float, float, float]
Rows = tuple[Vec3, Vec3, Vec3]


class HeadStatus(str, enum.Enum):
    TRACKED = "tracked"
    COASTING = "coasting"
    LOST = "lost"


class Measurement(NamedTuple):
    """One fitted glasses pose from one tracker frame, room frame, plain floats.

    ``target``: centroid of the layout under the pose (m). ``rotation``: glasses-to-room, three
    row tuples. ``source``: "6d" or "3d". ``markers``: markers used in the fit (0 for 6d).
    ``residual_mm``: RMS distance of the used markers from the fitted layout (None for 6d).
    ``labels``: for each input marker, the layout index it was identified as, or -1 (3d only).
    """

    target: Vec3
    rotation: Rows
    source: str
    markers: int = 0
    residual_mm: float | None = None
    labels: tuple[int, ...] = ()


# ---------------------------------------------------------------------------------------------
# constellation identification

class MarkerMatcher:
    """Identifies a known point layout among unlabelled points by pairwise distances.

    ``layout``: (n, 3) points (any unit; ``tolerance`` in the same unit). :meth:`match` returns,
    for each given point, the layout index it is, or -1 (stray / unidentified). The labelling is
    the largest set of points whose every pairwise distance matches the layout's within
    ``tolerance``; ties go to the smallest total distance error. Also used by the room
    calibration to match markers to known room points.
    """

    def __init__(self, layout, tolerance: float):
        pts = [tuple(float(v) for v in p) for p in np.asarray(layout, dtype=np.float64).reshape(-1, 3)]
        self.layout = tuple(pts)
        self.n = len(pts)
        self.tolerance = float(tolerance)
        self.dist = [[math.dist(a, b) for b in pts] for a in pts]
        pairs = sorted((self.dist[a][b], a, b) for a in range(self.n) for b in range(a + 1, self.n))
        self._pair_d = [p[0] for p in pairs]
        self._pairs = [(p[1], p[2]) for p in pairs]

    def match(self, points: Sequence[Vec3]) -> list[int]:
        k = len(points)
        n = self.n
        tol = self.tolerance
        pd, pairs = self._pair_d, self._pairs
        dist = [[0.0] * k for _ in range(k)]
        votes = [[0] * n for _ in range(k)]
        any_match = False
        for i in range(k):
            pi = points[i]
            vi = votes[i]
            row = dist[i]
            for j in range(i + 1, k):
                d = math.dist(pi, points[j])
                row[j] = d
                dist[j][i] = d
                lo = bisect.bisect_left(pd, d - tol)
                hi = bisect.bisect_right(pd, d + tol, lo)
                if hi > lo:
                    any_match = True
                    vj = votes[j]
                    for a, b in pairs[lo:hi]:
                        vi[a] += 1
                        vi[b] += 1
                        vj[a] += 1
                        vj[b] += 1
        if not any_match:
            return [-1] * k
        fast = self._by_votes(votes, dist)
        return fast if fast is not None else self._search(votes, dist)

    def _by_votes(self, votes, dist) -> list[int] | None:
        """The usual case: each real marker's label is the one its partners vote for (a marker
        of label a seen with m-1 partners gets m-1 votes for a, strays and other labels about 1)."""
        k = len(votes)
        labels = [-1] * k
        used = 0
        chosen = []
        for i in range(k):
            v = votes[i]
            best = max(v)
            if best < 2:
                continue
            a = v.index(best)
            if used >> a & 1 or v.count(best) > 1:
                return None
            used |= 1 << a
            labels[i] = a
            chosen.append(i)
        if len(chosen) < 3:
            return None
        model, tol = self.dist, self.tolerance
        for x in range(len(chosen)):
            i = chosen[x]
            mi = model[labels[i]]
            di = dist[i]
            for y in range(x + 1, len(chosen)):
                j = chosen[y]
                if abs(di[j] - mi[labels[j]]) > tol:
                    return None
        return labels

    def _search(self, votes, dist) -> list[int]:
        """Interpretation tree: the largest consistent labelling, ties to the smallest error."""
        k = len(votes)
        tol = self.tolerance
        order = sorted((i for i in range(k) if max(votes[i]) > 0), key=lambda i: -sum(votes[i]))
        cand_lists = {i: [a for a in range(self.n) if votes[i][a] > 0] for i in order}
        model = self.dist
        best = {"n": 0, "err": math.inf, "labels": None}
        assign = [-1] * k
        chosen: list[int] = []
        m = len(order)
        full = min(self.n, m)

        def dfs(pos: int, used: int, err: float) -> None:
            n_now = len(chosen)
            room = n_now + (m - pos)
            if room < best["n"] or (room == best["n"] and err >= best["err"]):
                return
            if pos == m or n_now == self.n:
                if n_now > best["n"] or (n_now == best["n"] and err < best["err"]):
                    best["n"], best["err"], best["labels"] = n_now, err, list(assign)
                return
            i = order[pos]
            di = dist[i]
            for a in cand_lists[i]:
                if used >> a & 1:
                    continue
                e = err
                ma = model[a]
                for j in chosen:
                    dd = abs(di[j] - ma[assign[j]])
                    if dd > tol:
                        break
                    e += dd
                else:
                    assign[i] = a
                    chosen.append(i)
                    dfs(pos + 1, used | (1 << a), e)
                    chosen.pop()
                    assign[i] = -1
                    if best["n"] == full and best["err"] <= e:
                        return
            dfs(pos + 1, used, err)

        dfs(0, 0, 0.0)
        return best["labels"] if best["labels"] is not None else [-1] * k


# ---------------------------------------------------------------------------------------------
# one frame -> a measurement

class HeadSolver:
    """Pure per-frame solve: a tracker frame (or raw markers) -> :class:`Measurement` or None."""

    def __init__(self, glasses: Glasses, head: HeadConfig | None = None,
                 tracker: TrackerConfig | None = None):
        self.glasses = glasses
        self.config = head or HeadConfig()
        self.tracker = tracker or TrackerConfig()
        layout_m = glasses.markers_m
        self.layout: tuple[Vec3, ...] = tuple(tuple(float(v) for v in p) for p in layout_m)
        self.centroid: Vec3 = tuple(float(v) for v in layout_m.mean(axis=0))
        self.matcher = MarkerMatcher(layout_m, self.config.match_tolerance_mm / 1000.0)
        self.body_id = self.tracker.glasses_body_id
        to_room = self.tracker.to_room
        self._room_r: Rows = rows_of(to_room.rotation)
        self._room_t: Vec3 = tuple(float(v) for v in to_room.translation)
        self._ib_r: Rows = rows_of(glasses.in_body.rotation)
        self._ib_t: Vec3 = tuple(float(v) for v in glasses.in_body.translation)
        self._max_res = self.config.max_residual_mm / 1000.0
        self._use_6d = self.config.source in ("auto", "6d")
        self._use_3d = self.config.source in ("auto", "3d")

    @classmethod
    def from_rig(cls, rig: Rig) -> "HeadSolver":
        return cls(rig.glasses, rig.head, rig.tracker)

    # -- public ------------------------------------------------------------------------------
    def measure(self, frame) -> Measurement | None:
        """The glasses from a :class:`vrfighter.drivers.dtrack.Frame` (6d body first if allowed, else 3d)."""
        if self._use_6d and frame.bodies:
            for body in frame.bodies:
                if body.id == self.body_id and body.quality >= 0.0:
                    return self.from_body(body.pos_mm, body.rot)
        if self._use_3d and frame.markers:
            return self.from_markers_mm([m.pos_mm for m in frame.markers])
        return None

    def from_body(self, pos_mm: Sequence[float], rot: Sequence[float]) -> Measurement:
        """From a ``6d`` body: position (mm) and DTrack's nine column-major values, tracker frame."""
        b = rot
        rb: Rows = ((b[0], b[3], b[6]), (b[1], b[4], b[7]), (b[2], b[5], b[8]))
        tb = (pos_mm[0] * 0.001, pos_mm[1] * 0.001, pos_mm[2] * 0.001)
        r = rows_mm(rb, self._ib_r)
        o = rows_mv(rb, self._ib_t)
        t = (o[0] + tb[0], o[1] + tb[1], o[2] + tb[2])
        rows, target = self._to_room(r, t)
        return Measurement(target, rows, "6d")

    def from_markers_mm(self, points_mm: Sequence[Sequence[float]]) -> Measurement | None:
        """From raw ``3d`` marker positions in mm, tracker frame, any order, strays allowed."""
        pts = [(p[0] * 0.001, p[1] * 0.001, p[2] * 0.001) for p in points_mm]
        return self.from_markers(pts)

    def from_markers(self, points_m: Sequence[Vec3]) -> Measurement | None:
        """From raw marker positions in metres, tracker frame."""
        if len(points_m) < self.config.min_markers:
            return None
        labels = self.matcher.match(points_m)
        used = [i for i, a in enumerate(labels) if a >= 0]
        layout = self.layout
        limit = self._max_res * self._max_res
        while len(used) >= self.config.min_markers:
            model = [layout[labels[i]] for i in used]
            seen = [points_m[i] for i in used]
            r, (tx, ty, tz) = kabsch_small(model, seen)
            (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
            worst, worst_d, sq = -1, -1.0, 0.0
            for idx in range(len(model)):
                px, py, pz = model[idx]
                qx, qy, qz = seen[idx]
                dx = r00 * px + r01 * py + r02 * pz + tx - qx
                dy = r10 * px + r11 * py + r12 * pz + ty - qy
                dz = r20 * px + r21 * py + r22 * pz + tz - qz
                d2 = dx * dx + dy * dy + dz * dz
                sq += d2
                if d2 > worst_d:
                    worst, worst_d = idx, d2
            if worst_d <= limit:
                rows, target = self._to_room(r, (tx, ty, tz))
                return Measurement(target, rows, "3d", len(used), 1000.0 * math.sqrt(sq / len(used)),
                                   tuple(labels))
            labels[used[worst]] = -1
            del used[worst]
        return None

    # -- internals ---------------------------------------------------------------------------
    def _to_room(self, r: Rows, t: Vec3) -> tuple[Rows, Vec3]:
        """Glasses pose in the tracker frame -> (room rotation rows, room target)."""
        rr = rows_mm(self._room_r, r)
        c = rows_mv(r, self.centroid)
        p = (c[0] + t[0], c[1] + t[1], c[2] + t[2])
        q = rows_mv(self._room_r, p)
        rt = self._room_t
        return rr, (q[0] + rt[0], q[1] + rt[1], q[2] + rt[2])


# ---------------------------------------------------------------------------------------------
# filtered, predicted state

@dataclass(frozen=True)
class HeadState:
    """The head as the fighter and the renderer use it, room frame, metres.

    ``t``: the time this state is for (measurement time + prediction). ``target``: the head
    target (glasses layout centroid), filtered and predicted. ``rotation``: glasses-to-room (3, 3).
    ``position``: the glasses-frame origin. ``centre_eye``/``left_eye``/``right_eye``: the eyes.
    ``velocity`` (m/s) and ``angular_velocity`` (rad/s, room frame): filtered estimates.
    ``measured``: this update had a fit; ``raw_target``: that fit's unfiltered target, or None.
    ``source``: "6d"/"3d"/None; ``markers``/``residual_mm``: of the fit. ``since_fit_s``: seconds
    since the last fit (0 when measured; inf before the first).
    """

    t: float
    status: HeadStatus
    target: np.ndarray
    rotation: np.ndarray
    position: np.ndarray
    centre_eye: np.ndarray
    left_eye: np.ndarray
    right_eye: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    measured: bool = False
    raw_target: np.ndarray | None = None
    source: str | None = None
    markers: int = 0
    residual_mm: float | None = None
    since_fit_s: float = math.inf

    @property
    def tracked(self) -> bool:
        return self.status is HeadStatus.TRACKED

    @property
    def eyes(self) -> tuple[np.ndarray, np.ndarray]:
        """``(left_eye, right_eye)``."""
        return self.left_eye, self.right_eye


class HeadTracker:
    """Tracker frames in, :class:`HeadState` out; no clock of its own (pass the time in).

    ``update(frame, t)``: ``frame`` a :class:`vrfighter.drivers.dtrack.Frame` (or None when a frame was
    expected but did not come), ``t`` its time in seconds (arrival time on a monotonic clock, or
    the frame's own time stamp). Returns the state for ``t + prediction_s``.
    """

    def __init__(self, glasses: Glasses, head: HeadConfig | None = None,
                 tracker: TrackerConfig | None = None):
        self.solver = HeadSolver(glasses, head, tracker)
        self.config = self.solver.config
        g = glasses
        self._centroid = self.solver.centroid
        self._eye = tuple(float(v) for v in g.eye_centre_m)
        self._half_ipd = g.ipd_m / 2.0
        self._pos = OneEuroPoint(self.config.filter)
        self._rot = OneEuroOrientation(self.config.orientation_filter)
        self.reset()

    @classmethod
    def from_rig(cls, rig: Rig) -> "HeadTracker":
        return cls(rig.glasses, rig.head, rig.tracker)

    def reset(self) -> None:
        """Forget everything: the next fit starts the filters afresh."""
        self._pos.reset()
        self._rot.reset()
        self.t_fit: float | None = None
        self.status = HeadStatus.LOST
        self.state = self._state(-math.inf, HeadStatus.LOST, tuple(self.config.rest_position_m),
                                 (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), None)

    def update(self, frame, t: float) -> HeadState:
        """Feed one tracker frame (or None) taken at ``t`` seconds; returns the new state."""
        m = self.solver.measure(frame) if frame is not None else None
        return self.update_measurement(m, t)

    def update_measurement(self, m: Measurement | None, t: float) -> HeadState:
        """Feed a measurement (or None = no fit) taken at ``t``; returns the new state."""
        c = self.config
        if m is not None:
            if self.status is HeadStatus.LOST:
                self._pos.reset()
                self._rot.reset()
            if self.t_fit is not None and t <= self.t_fit:
                return self.state     # a repeated or out-of-order time stamp
            p = self._pos(m.target, t)
            q = self._rot(_quat_of_rows(m.rotation, self._rot.q if self._rot.t is not None else None), t)
            self.t_fit = t
            self.status = HeadStatus.TRACKED
            self.state = self._predicted(t, c.prediction_s, HeadStatus.TRACKED, p, q, m)
            return self.state
        if self.t_fit is None:
            self.status = HeadStatus.LOST
            self.state = self._state(t, HeadStatus.LOST, tuple(c.rest_position_m), (1.0, 0.0, 0.0, 0.0),
                                     (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), None)
            return self.state
        gap = t - self.t_fit
        status = HeadStatus.COASTING if gap <= c.coast_s else HeadStatus.LOST
        self.status = status
        self.state = self._predicted(t, min(gap, c.coast_s) + c.prediction_s, status,
                                     self._pos.x, self._rot.q, None, since=gap, t_base=self.t_fit)
        return self.state

    def predict(self, t: float) -> HeadState:
        """The state extrapolated to time ``t`` (e.g. the expected display time) from the last
        filtered fit, with the same coasting limit; does not change the tracker."""
        if self.t_fit is None:
            return self.state
        gap = max(0.0, t - self.t_fit)
        return self._predicted(t, min(gap, self.config.coast_s + self.config.prediction_s), self.status,
                               self._pos.x, self._rot.q, None, since=gap, t_base=self.t_fit)

    # -- internals ---------------------------------------------------------------------------
    def _predicted(self, t, ahead, status, p, q, m, since=0.0, t_base=None) -> HeadState:
        v, w = self._pos.v, self._rot.w
        pp = predict_point(p, v, ahead)
        qq = predict_orientation(q, w, ahead)
        base = t if t_base is None else t_base
        return self._state(base + ahead, status, pp, qq, v, w, m, since)

    def _state(self, t, status, target, q: Quat, v, w, m: Measurement | None, since=math.inf) -> HeadState:
        r = quat_to_rows(q)
        c = rows_mv(r, self._centroid)
        origin = (target[0] - c[0], target[1] - c[1], target[2] - c[2])
        e = rows_mv(r, self._eye)
        centre = (origin[0] + e[0], origin[1] + e[1], origin[2] + e[2])
        h = self._half_ipd
        xr = (r[0][0] * h, r[1][0] * h, r[2][0] * h)     # glasses X axis in the room, scaled
        return HeadState(
            t=t, status=status, target=np.array(target), rotation=np.array(r), position=np.array(origin),
            centre_eye=np.array(centre),
            left_eye=np.array((centre[0] - xr[0], centre[1] - xr[1], centre[2] - xr[2])),
            right_eye=np.array((centre[0] + xr[0], centre[1] + xr[1], centre[2] + xr[2])),
            velocity=np.array(v), angular_velocity=np.array(w), measured=m is not None,
            raw_target=None if m is None else np.array(m.target), source=None if m is None else m.source,
            markers=0 if m is None else m.markers, residual_mm=None if m is None else m.residual_mm,
            since_fit_s=0.0 if m is not None else since)


def _quat_of_rows(rows: Rows, near: Quat | None) -> Quat:
    q = quat_from_matrix(rows)
    if near is not None and q[0] * near[0] + q[1] * near[1] + q[2] * near[2] + q[3] * near[3] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    return q


def eyes_of(target, rotation, glasses: Glasses) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(left, centre, right)`` eye positions for a glasses pose given by its target and rotation."""
    r = np.asarray(rotation, dtype=np.float64)
    origin = np.asarray(target, dtype=np.float64) - r @ (glasses.centroid_mm / 1000.0)
    centre = origin + r @ glasses.eye_centre_m
    half = r[:, 0] * glasses.ipd_m / 2.0
    return centre - half, centre, centre + half


def pose_of_state(state: HeadState) -> RigidTransform:
    """The glasses frame in the room as a :class:`RigidTransform` (glasses -> room)."""
    return RigidTransform(state.rotation, state.position)
