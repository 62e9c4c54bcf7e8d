"""Retrieval: the morphology-aware Search of the method (``../shared/docs/method.md``, "Retrieval").

Given the fighter's current pose (a frame of the morphology-independent representation, on the
floor) with its :class:`~vrfighter.motion.characters.Character`, and a :class:`Request` (which limb strikes,
and the target in the fighter's **root frame**: origin on the floor under the pelvis, Y up, Z the
facing direction, X the fighter's left, metres), :meth:`Retriever.search` returns a
:class:`Selection`: the clip, actor, start and hit frames, the alignment that fits the clip onto
the current pose, the predicted hit-point position, every score term and the time per stage.

The stages (the keys of :attr:`Selection.stages_ms`):

1. ``retarget``: the current pose decoded onto every actor that has candidates (``q_i``: the
   actor's canonical points :data:`~vrfighter.motion.clustering.POSE_POINTS` in the pose's root frame, by
   :class:`~vrfighter.motion.mirep.PoseDecoder`), and onto the reference body of the clustering features;
2. ``normalize``: the constraint per actor, paper eq. 1: ``c_i = c_v * size_i / size_character``,
   ``size`` the bone path from the pelvis to the hit point (``chain_lengths``: the wrist for a
   punch, the ankle for a kick);
3. ``cluster``: in place of the paper's clusters, **groups** of a few consecutive poses
   (:mod:`vrfighter.motion.bounds`) of the requested kind, before their clip's hit, each with a
   lower bound of the score of its poses (the triangle inequality of the Kovar distance about
   the group's middle pose; where any fit can put the constraint, for the filter and ``d_cr``)
   and an estimate (the middle pose's own fit). The groups that can pass the filter are scored
   exactly, in doubling batches, lowest estimate first, until no group's bound (times ``1 +
   tolerance``) is below the best score found: the result is then the exhaustive search's
   within ``tolerance`` (relative regret), unless ``max_rows`` poses were scored first
   (``capped``). The paper's k-means clusters stay in the database (``db info``, ``db report``);
4. ``pose_distance``: ``d_qr``, the Kovar-Gleicher distance (closed form with ``atan2``; m^2
   over the 21 points) between ``q_i`` and each candidate, with the alignment (rotation about
   Y, floor translation) that fits it: :func:`vrfighter.motion.alignment.kovar_align` in the exhaustive
   search, the same closed form as one matrix product over precomputed clouds in the fast one
   (:class:`CloudIndex`; equal to 1e-12);
5. ``filter``: the constraint brought into the clip's start root frame through the alignment
   must lie in the clip's hit-trajectory bounding box grown by ``margin`` (the paper's filter);
6. ``constraint_distance``: ``d_cr``, the minimum distance between the aligned hit-point
   trajectory (every frame from the candidate's frame to the clip's hit) and ``c_i``, metres;
   the frame of that minimum is the selection's ``hit_frame``;
7. ``select``: ``score = w_pose * d_qr + w_constraint * d_cr``; the best per actor (the paper's
   ``D``), then the global minimum;
8. ``finish``: the chosen clip decoded onto the *character* at its start and hit frames and
   aligned onto the current pose on the character: the selection's ``alignment`` and
   ``predicted_hit``.

No candidate passes the filter: the **fallback**: among the candidates whose hit trajectory
comes nearest the target (``d_cr`` within ``fallback_slack`` of the smallest), the best score;
the fast path finds the nearest approach best-first by the groups' ``d_cr`` bounds, then the
best score among the groups that could come that near, as above. The Selection says so
(``fallback``, ``reason``). A search never returns nothing and never a clip of another kind.
Mirrored clips (:mod:`vrfighter.motion.mirror`) are searched like captured ones
(``Selection.mirrored``).

:meth:`Retriever.exhaustive` scores every pose of every clip of the requested kind (the reference
the fast path is measured against); the fast path scores its groups the same way, so it gives
up only what its bounds allow (``tolerance``) or its cap cuts. Both are deterministic: the same request on the same database gives
the same Selection (ties go to the lowest pose row).

Bad input raises :class:`RequestError` (a ValueError) naming what is wrong: an unknown limb, a
target that is not three finite numbers, absurdly far (over :data:`MAX_TARGET_DISTANCE_M`) or
below the floor, an unknown character name, a current pose that is not a usable frame, a kind
the database has no clip of.

Frames follow :mod:`vrfighter.motion.database`: yaw about +Y, 0 along +Z; a clip's ``trajectory`` is in
its start root frame; ``Clip.root_yaw[f]``/``root_position[f]`` place frame f's root frame in
it; ``pose_points`` are in each pose's own root frame; an alignment maps a pose's root frame onto
the fighter's: ``p -> R_y(theta) p + (x0, 0, z0)``.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from .alignment import kovar_align
from .bounds import GroupBounds
from .characters import Character, build_skeleton
from .clustering import POSE_POINTS, reference_layout
from .mirep import BodyLayout, MIClip, PoseDecoder, encode, layout_of, pack
from .model import Motion
from .morphology import measure
from .strikes import HIT_POINT, KINDS

LIMBS: Mapping[str, str] = {"left_hand": "left_punch", "right_hand": "right_punch",
                            "left_foot": "left_kick", "right_foot": "right_kick"}
"""Request limb -> the strike kind it asks for (the kind names are accepted as limbs too)."""
KIND_LIMB: Mapping[str, str] = {kind: limb for limb, kind in LIMBS.items()}

MAX_TARGET_DISTANCE_M = 5.0
"""A target farther than this from the fighter's root is refused as absurd (metres)."""
MIN_TARGET_HEIGHT_M = -0.25
"""A target lower than this (below the floor) is refused (metres)."""

STAGES = ("retarget", "normalize", "cluster", "pose_distance", "filter", "constraint_distance",
          "select", "finish")
"""The stages timed in :attr:`Selection.stages_ms`, in order."""

_FALLBACK_FIRST = 8  # the exhaustive fallback's d_cr: these nearest candidates first
_CHUNK = 2048        # rows scored at once by the exhaustive search (memory)


class RequestError(ValueError):
    """A request (limb, target, character, current pose) that cannot be searched; the message
    names the field and the accepted values."""


# ----------------------------------------------------------------------------- the request

def kind_of_limb(limb: str) -> str:
    """The strike kind of a limb name (``right_foot`` -> ``right_kick``; kinds map to
    themselves; case and ``-`` are forgiven). RequestError otherwise."""
    if not isinstance(limb, str):
        raise RequestError(f"limb must be a string, one of {', '.join(LIMBS)}; got {limb!r}")
    key = limb.strip().lower().replace("-", "_")
    if key in LIMBS:
        return LIMBS[key]
    if key in KINDS:
        return key
    raise RequestError(f"unknown limb {limb!r}; expected one of {', '.join(LIMBS)} "
                       f"(or a strike kind: {', '.join(KINDS)})")


@dataclass(frozen=True)
class Request:
    """What the supervisor asked for: ``limb`` (:data:`LIMBS`: ``left_hand``, ``right_hand``,
    ``left_foot``, ``right_foot``) and ``target`` (x, y, z) in the fighter's root frame, metres.
    Build with :meth:`make` (validates); the searches validate again."""

    limb: str
    target: tuple[float, float, float]

    @property
    def kind(self) -> str:
        return LIMBS[self.limb]

    @classmethod
    def make(cls, limb: str, target: Sequence[float], *,
             max_distance: float = MAX_TARGET_DISTANCE_M) -> "Request":
        """A validated request (limb name normalised, target as three floats). RequestError for
        an unknown limb, a target that is not three finite numbers, farther than
        ``max_distance`` metres or below the floor."""
        kind = kind_of_limb(limb)
        if isinstance(target, (str, bytes)):
            raise RequestError(f"target must be three numbers (x y z, metres), got {target!r}")
        try:
            values = [float(v) for v in target]
        except (TypeError, ValueError):
            raise RequestError(f"target must be three numbers (x y z, metres), got {target!r}") from None
        if len(values) != 3:
            raise RequestError(f"target must be three numbers (x y z, metres), got {len(values)}")
        if not all(math.isfinite(v) for v in values):
            raise RequestError(f"target must be finite, got {values}")
        distance = math.sqrt(sum(v * v for v in values))
        if distance > max_distance:
            raise RequestError(f"target {values} is {distance:.1f} m from the fighter: absurd "
                               f"(limit {max_distance:g} m)")
        if values[1] < MIN_TARGET_HEIGHT_M:
            raise RequestError(f"target height {values[1]:.2f} m is below the floor "
                               f"(limit {MIN_TARGET_HEIGHT_M:g} m)")
        return cls(KIND_LIMB[kind], (values[0], values[1], values[2]))


@dataclass(frozen=True)
class Weights:
    """The score ``pose * d_qr + constraint * d_cr`` (``d_qr`` in m^2 summed over the 21 points,
    ``d_cr`` in m), set at start-up.

    The paper found its pose distances about 30 times its constraint distances "in an average
    scale" and set its two weights at initialisation to balance them. Ours come out about 4.7
    times (the mean ``d_qr`` over the mean ``d_cr`` of the candidates that pass the filter, over
    ``vrfighter.bench.bench_retrieval``'s request set; ``retrieval_raw_ratio``), so the default
    ``constraint = 4.5`` gives both terms the same weight on average, as the paper's weights do.
    :meth:`pose_dominant` is the other reading of the paper's remark (the weighted pose term 30
    times the constraint term): it picks smoother starts but strikes that land farther off.
    """

    pose: float = 1.0
    constraint: float = 4.5

    @classmethod
    def pose_dominant(cls) -> "Weights":
        """Weights that keep the weighted pose term about 30 times the constraint term."""
        return cls(1.0, 4.65 / 30.0)


@dataclass(frozen=True)
class SearchParams:
    """Settings of the search, fixed at start-up.

    ``margin``: metres the hit boxes grow by in the filter. The fast path scores groups of
    :data:`~vrfighter.motion.bounds.GROUP_ROWS` consecutive poses best-first by a lower bound of
    their score (:mod:`vrfighter.motion.bounds`) and stops when the next bound, times ``1 +
    tolerance``, reaches the best score found: its regret against the exhaustive search is then
    at most ``tolerance`` (relative), unless it scored ``max_rows`` poses first (a cap on the
    time; the Selection says ``capped``). ``first_groups``: groups scored in the first batch
    (batches then double). ``fallback_slack``: when nothing passes the filter, the candidates
    whose nearest approach is within this (m) of the nearest of all compete on the score.
    ``max_target_distance``: requests farther away are refused.
    """

    weights: Weights = Weights()
    margin: float = 0.10
    tolerance: float = 0.002
    first_groups: int = 64
    max_rows: int = 4000
    fallback_slack: float = 0.05
    max_target_distance: float = MAX_TARGET_DISTANCE_M


# ----------------------------------------------------------------------------- the result

@dataclass(frozen=True)
class Fit:
    """Rotation about +Y (``theta``, rad) and floor translation (``x0``, ``z0``, m) taking a
    pose's root frame onto the fighter's: ``p -> R_y(theta) p + (x0, 0, z0)``."""

    theta: float
    x0: float
    z0: float

    def apply(self, points) -> np.ndarray:
        """The transform applied to points ``(..., 3)``."""
        p = np.asarray(points, dtype=np.float64)
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.stack([c * p[..., 0] + s * p[..., 2] + self.x0, p[..., 1],
                         -s * p[..., 0] + c * p[..., 2] + self.z0], axis=-1)


@dataclass(frozen=True)
class ActorBest:
    """The best candidate of one actor (an element of the paper's ``D``)."""

    actor: str
    clip: str
    start_frame: int
    score: float
    passed_filter: bool


@dataclass(frozen=True)
class Selection:
    """What a search chose (see the module docstring for the stages).

    Frames: ``start_frame`` (play from here), ``hit_frame`` (where the hit point passes nearest
    the target) and ``clip_hit_frame`` (the clip's annotated hit) count from the clip's first
    frame (``Clip.mi`` index). ``alignment`` fits the clip, retargeted to the character, at
    ``start_frame`` onto the current pose; ``predicted_hit`` is where the character's hit point
    is at ``hit_frame`` after that alignment, in the fighter's root frame (m).
    ``search_alignment``, ``constraint`` (``c_i``) and ``actor_hit`` are the same in the actor's
    body, where the score is computed. ``pose_distance`` (``d_qr``, m^2), ``constraint_distance``
    (``d_cr``, m), the weighted ``pose_term`` and ``constraint_term`` and ``score`` (their sum);
    ``mean_terms``: the mean weighted pose and constraint terms of the candidates that passed
    the filter (the balance of the weights); ``per_actor``: the best of each actor that had
    candidates, best first. ``fallback``: no candidate passed the bounding-box filter (then
    ``reason`` says so and the clip is the one whose hit point comes nearest the target).
    ``candidates``: poses scored; ``clusters_probed``; ``stages_ms`` and ``search_ms`` (wall time of the whole call).
    ``mirrored``: the clip is the mirror image of a captured one (:mod:`vrfighter.motion.mirror`).
    """

    method: str
    request: Request
    character: str
    kind: str
    clip: str
    clip_index: int
    take: str
    actor: str
    actor_index: int
    start_frame: int
    hit_frame: int
    clip_hit_frame: int
    alignment: Fit
    predicted_hit: tuple[float, float, float]
    search_alignment: Fit
    constraint: tuple[float, float, float]
    actor_hit: tuple[float, float, float]
    pose_distance: float
    constraint_distance: float
    pose_term: float
    constraint_term: float
    score: float
    mean_terms: tuple[float, float]
    fallback: bool
    reason: str
    per_actor: tuple[ActorBest, ...]
    candidates: int
    passed_filter: int
    clusters_probed: int
    stages_ms: Mapping[str, float]
    search_ms: float
    mirrored: bool = False
    capped: bool = False

    @property
    def hit_error(self) -> float:
        """Distance from the predicted hit to the target (m): what the IK has to correct."""
        return float(np.linalg.norm(np.subtract(self.predicted_hit, self.request.target)))

    def to_json(self) -> dict:
        """The ``db query --json`` object (plain JSON types)."""
        def r(v, n=6):
            return round(float(v), n)

        return {
            "clip": self.clip, "actor": self.actor, "kind": self.kind, "limb": self.request.limb,
            "take": self.take, "clip_index": self.clip_index, "mirrored": bool(self.mirrored),
            "start_frame": self.start_frame, "hit_frame": self.hit_frame,
            "clip_hit_frame": self.clip_hit_frame,
            "score": r(self.score), "pose_distance": r(self.pose_distance),
            "constraint_distance": r(self.constraint_distance), "pose_term": r(self.pose_term),
            "constraint_term": r(self.constraint_term),
            "predicted_hit": [r(v) for v in self.predicted_hit],
            "target": [r(v) for v in self.request.target],
            "hit_error": r(self.hit_error),
            "alignment": {"theta": r(self.alignment.theta), "x0": r(self.alignment.x0),
                          "z0": r(self.alignment.z0)},
            "constraint": [r(v) for v in self.constraint],
            "fallback": bool(self.fallback), "reason": self.reason,
            "character": self.character, "method": self.method,
            "candidates": self.candidates, "passed_filter": self.passed_filter,
            "clusters_probed": self.clusters_probed,
            "per_actor": [{"actor": a.actor, "clip": a.clip, "start_frame": a.start_frame,
                           "score": r(a.score), "passed_filter": a.passed_filter} for a in self.per_actor],
            "stages_ms": {k: round(float(v), 4) for k, v in self.stages_ms.items()},
            "search_ms": round(float(self.search_ms), 4),
        }


# ----------------------------------------------------------------------------- alignment helpers

def fit_pair(target: Sequence[Sequence[float]], cloud: Sequence[Sequence[float]]) -> Fit:
    """The Kovar-Gleicher alignment of ``cloud`` onto ``target`` (unit weights) in plain floats:
    :func:`vrfighter.motion.alignment.kovar_align`'s closed form for the one pair a search aligns at the
    end, where NumPy's cost per call would be most of the time (tests check they agree)."""
    n = len(target)
    sx = sz = sxp = szp = s_sin = s_cos = 0.0
    for (x, _, z), (xp, _, zp) in zip(target, cloud):
        sx += x
        sz += z
        sxp += xp
        szp += zp
        s_sin += x * zp - xp * z
        s_cos += x * xp + z * zp
    s_sin -= (sx * szp - sxp * sz) / n
    s_cos -= (sx * sxp + sz * szp) / n
    theta = math.atan2(s_sin, s_cos)
    c, s = math.cos(theta), math.sin(theta)
    return Fit(theta, (sx - sxp * c - szp * s) / n, (sz + sxp * s - szp * c) / n)


class CloudIndex:
    """Point clouds ``(K, P, 3)`` laid out so that the Kovar-Gleicher fit of a query cloud to
    many of them is one matrix product (unit weights).

    :func:`vrfighter.motion.alignment.kovar_align`'s closed form with the query centred on the floor
    (``x~ = x - X / P``): ``s_cos = sum(x~ x' + z~ z')``, ``s_sin = sum(x~ z' - x' z~)``,
    ``D = sum (y - y')^2 + spread + spread' - 2 hypot(s_sin, s_cos)``. What does not depend on
    the query (``spread' + sum y'^2``, ``X'``, ``Z'``) is computed once; the three sums that do
    are ``clouds (K, 3P) @ (3P, 3)``, that matrix a fixed linear map of the query. Equals
    ``kovar_align`` (tests check it). The fast search fits its groups' middle poses
    on the reference body with it, and fits its candidates on the actors' bodies, where NumPy's
    cost per call would make ``kovar_align`` most of the search's time.
    """

    def __init__(self, clouds: np.ndarray):
        clouds = np.asarray(clouds)
        if clouds.dtype not in (np.float32, np.float64):
            clouds = clouds.astype(np.float64)
        self.n, self.p = clouds.shape[0], clouds.shape[1]
        p = self.p
        self.flat = clouds.reshape(self.n, 3 * p)  # interleaved x, y, z per point (a view)
        c = clouds.astype(np.float64)
        x, y, z = c[..., 0], c[..., 1], c[..., 2]
        sx, sz = x.sum(1), z.sum(1)
        # per cloud: spread' + sum y'^2 (the part of D that does not depend on the query), X', Z'
        self.own = np.stack([(x * x + z * z).sum(1) - (sx ** 2 + sz ** 2) / p + (y * y).sum(1), sx, sz], axis=1)
        # the query side as linear maps of the flattened query q (3P): the sums' matrix q @ lift
        # (3P, 3), spread + sum y^2 = q . (q @ quad), and (X, Z) = q @ plain
        centre = np.eye(p) - 1.0 / p
        lift = np.zeros((p, 3, p, 3, 3))  # (query point, coordinate, cloud point, coordinate, sum)
        for i in range(p):
            lift[:, 0, i, 0, 0] = centre[i]   # s_cos: x~ x'
            lift[:, 2, i, 2, 0] = centre[i]   #        z~ z'
            lift[:, 0, i, 2, 1] = centre[i]   # s_sin: x~ z'
            lift[:, 2, i, 0, 1] = -centre[i]  #       -z~ x'
            lift[i, 1, i, 1, 2] = 1.0         # sum y y'
        self._lift = lift.reshape(3 * p, 9 * p)
        quad = np.zeros((p, 3, p, 3))
        quad[:, 0, :, 0] = quad[:, 2, :, 2] = centre
        quad[:, 1, :, 1] = np.eye(p)
        self._quad = quad.reshape(3 * p, 3 * p)
        plain = np.zeros((p, 3, 2))
        plain[:, 0, 0] = plain[:, 2, 1] = 1.0
        self._plain = plain.reshape(3 * p, 2)

    def _sums(self, queries: np.ndarray, rows, which):
        """Per cloud (or row of ``rows``): the sums ``(M, 3)`` (``s_cos``, ``s_sin``,
        ``sum y y'``) against its query (``queries (P, 3)``, or ``(A, P, 3)`` with ``which`` the
        query of each row), the query's ``spread + sum y^2`` and ``(X, Z)``, and the cloud's own
        terms ``(M, 3)``."""
        q = np.asarray(queries, dtype=np.float64).reshape(-1, 3 * self.p)
        lifted = (q @ self._lift).reshape(len(q), 3 * self.p, 3)
        fixed = np.einsum("ai,ai->a", q @ self._quad, q)
        plain = q @ self._plain
        flat, own = (self.flat, self.own) if rows is None else (self.flat[rows], self.own[rows])
        if len(q) == 1 or which is None:
            return flat @ lifted[0], fixed[0], plain[0], own
        # each row against its own query: rows grouped by query, one product per query
        which = np.asarray(which)
        sums = np.empty((len(flat), 3))
        if np.all(which[1:] >= which[:-1]):  # sorted by query (the search's groups): slices, no gather
            edges = np.flatnonzero(np.concatenate(([True], which[1:] != which[:-1], [True])))
            for a, b in zip(edges[:-1].tolist(), edges[1:].tolist()):
                sums[a:b] = flat[a:b] @ lifted[which[a]]
        else:
            order = np.argsort(which, kind="stable")
            cuts = np.flatnonzero(np.diff(which[order])) + 1
            for part in np.split(order, cuts):
                if len(part):
                    sums[part] = flat[part] @ lifted[which[part[0]]]
        return sums, fixed[which], plain[which], own

    def distances(self, queries: np.ndarray, rows=None, which=None) -> np.ndarray:
        """Kovar-Gleicher distance (m^2) of every cloud (or ``rows``) to its query
        (``(P, 3)``, or ``(A, P, 3)`` with ``which``: the query of each row)."""
        s, fixed, _, own = self._sums(queries, rows, which)
        d = (fixed + own[:, 0]) - 2.0 * (s[:, 2] + np.hypot(s[:, 1], s[:, 0]))
        return np.maximum(d, 0.0, out=d)

    def align(self, queries: np.ndarray, rows=None, which=None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(distance, theta, x0, z0)`` fitting every cloud (or ``rows``) onto its query, as
        :func:`vrfighter.motion.alignment.kovar_align` (``queries``/``which`` as in :meth:`distances`)."""
        s, fixed, plain, own = self._sums(queries, rows, which)
        d = (fixed + own[:, 0]) - 2.0 * (s[:, 2] + np.hypot(s[:, 1], s[:, 0]))
        theta = np.arctan2(s[:, 1], s[:, 0])
        c, sn = np.cos(theta), np.sin(theta)
        plain = plain.T if plain.ndim == 2 else plain
        x0 = (plain[0] - own[:, 1] * c - own[:, 2] * sn) / self.p
        z0 = (plain[1] + own[:, 1] * sn - own[:, 2] * c) / self.p
        return np.maximum(d, 0.0, out=d), theta, x0, z0

    def ranked(self, query: np.ndarray):
        """Indices of the clouds, nearest ``query`` first, in batches (the nearest few sorted
        first, so that a search that needs few does not sort them all)."""
        d = self.distances(query)
        done = np.zeros(0, dtype=np.int64)
        for size in (16, 256):
            if size * 4 >= len(d):
                break
            near = np.argpartition(d, size - 1)[:size]
            near = near[np.lexsort((near, d[near]))]
            yield near[len(done):]
            done = near
        rest = np.lexsort((np.arange(len(d)), d))
        yield rest[len(done):]


def _root_axes(m) -> tuple[float, float]:
    """The facing direction (zx, zz) of the root frame of a pelvis frame given row-major (9
    floats): :func:`vrfighter.motion.clustering.facing` in plain floats."""
    zx, zz = m[2], m[8]            # the pelvis Z axis on the floor
    fx, fz = -m[6], m[0]           # X x up: the forward direction its lateral axis implies
    nz = max(math.sqrt(zx * zx + zz * zz), 1e-12)
    nf = max(math.sqrt(fx * fx + fz * fz), 1e-12)
    x, z = zx / nz + fx / nf, zz / nz + fz / nf
    n = math.sqrt(x * x + z * z)
    if n > 1e-9:
        return x / n, z / n
    return 0.0, 1.0


# ----------------------------------------------------------------------------- bodies and poses

class _Body:
    """A skeleton the search decodes poses onto: its decoder and where its canonical points are."""

    def __init__(self, layout: BodyLayout):
        self.layout = layout
        self.decoder = PoseDecoder(layout)
        self.index = [layout.points[p] for p in POSE_POINTS]
        self.leg_scale = layout.leg_scale

    def local(self, row: list[float], n_spine: int, n_neck: int, facing: tuple[float, float],
              origin_row: list[float] | None = None) -> list[tuple[float, float, float]]:
        """The pose points of one packed frame (:func:`vrfighter.motion.mirep.pack`) in a root frame: its
        own (origin on the floor under its pelvis, ``facing``) or that of ``origin_row``'s pose."""
        pos = self.decoder.positions_from_row(row, n_spine, n_neck)
        ls = self.leg_scale
        src = row if origin_row is None else origin_row
        ox, oz = src[0] * ls, src[2] * ls
        fx, fz = facing
        out = []
        for j in self.index:
            x, y, z = pos[j]
            dx, dz = x - ox, z - oz
            out.append((dx * fz - dz * fx, y, dx * fx + dz * fz))
        return out


@dataclass
class _Character:
    """What the search keeps per character: its body and chain lengths."""

    character: Character
    body: _Body
    chain: Mapping[str, float]


@dataclass
class _Current:
    """The current pose of one request: its packed row and root facing."""

    row: list[float]
    n_spine: int
    n_neck: int
    facing: tuple[float, float]

    def local(self, body: _Body) -> list[tuple[float, float, float]]:
        return body.local(self.row, self.n_spine, self.n_neck, self.facing)


def _proportional_bodies(bodies: Sequence[_Body]) -> list[tuple[int, float]]:
    """Per body ``(base, scale)``: an earlier body of which it is an exact scaled copy (its
    clouds are the base's times ``scale``; checked on a bent and turned test pose to 1e-6
    m), else itself and 1. Decoding the current pose onto the base then serves both (actors of
    one performer retargeted to other sizes)."""
    out: list[tuple[int, float]] = []
    signatures: list[np.ndarray] = []
    rng = np.random.default_rng(0)
    rows = None
    for i, body in enumerate(bodies):
        lay = body.layout
        if rows is None:
            probe = _probe_pose(rng)
            rows = pack(probe)[0].tolist(), probe.spine.shape[1], probe.neck.shape[1], _root_axes(pack(probe)[0][3:12])
        cloud = np.array(body.local(*rows))
        found = (i, 1.0)
        for j, (base, _) in enumerate(out):
            if base != j:
                continue
            scale = lay.leg_scale / bodies[j].layout.leg_scale
            if np.abs(cloud - scale * signatures[j]).max() < 1e-6:
                found = (j, float(scale))
                break
        out.append(found)
        signatures.append(cloud)
    return out


def _probe_pose(rng: np.random.Generator) -> MIClip:
    """A one-frame representation pose with every limb bent and turned (for
    :func:`_proportional_bodies`; upright pelvis, spine and neck straight up)."""
    eye = np.eye(3)[None]
    limb = rng.normal(0.0, 0.4, (1, 4, 3)) + np.array([[0, -0.7, 0.1]])
    sided = rng.normal(0.0, 1.0, (1, 2, 3))
    sided /= np.linalg.norm(sided, axis=-1, keepdims=True)
    up = np.array([[[0.0, 0.5, 0.02], [0.0, 1.0, 0.05]]])
    return MIClip(root=np.array([[0.1, 1.0, 0.2]]), pelvis=eye.copy(), chest=eye.copy(),
                  spine=np.concatenate([np.zeros((1, 1, 3)), up], axis=1), neck=np.concatenate([np.zeros((1, 1, 3)), up], axis=1),
                  clavicle=sided.copy(), limb_n=limb, swivel=rng.uniform(-1, 1, (1, 4)), hand=sided.copy(),
                  foot=sided.copy(), toe=sided.copy(), head_top=np.array([[0.0, 1.0, 0.0]]), fps=30.0)


# ----------------------------------------------------------------------------- the searcher

@dataclass
class _Scored:
    """Evaluated candidate rows and their terms (arrays over rows)."""

    rows: np.ndarray
    theta: np.ndarray
    x0: np.ndarray
    z0: np.ndarray
    d_qr: np.ndarray
    passed: np.ndarray
    d_cr: np.ndarray      # inf where not computed
    hit: np.ndarray       # clip frame where d_cr is reached (-1 where not computed)
    local_c: np.ndarray   # the constraint in the clip's start root frame, (M, 3)


def _empty_scored() -> _Scored:
    z = np.zeros(0)
    return _Scored(np.zeros(0, np.int64), z, z, z, z, np.zeros(0, bool), z, np.zeros(0, np.int64),
                   np.zeros((0, 3)))


def _concat(parts: list[_Scored]) -> _Scored:
    parts = [p for p in parts if len(p.rows)]
    if not parts:
        return _empty_scored()
    if len(parts) == 1:
        return parts[0]
    return _Scored(*(np.concatenate([getattr(p, f) for p in parts]) for f in _Scored.__dataclass_fields__))


class Retriever:
    """The search over one :class:`~vrfighter.motion.database.Database` (arrays prepared once).

    ``characters``: name -> Character, so that the searches accept a character by name (the
    supervisor's library); ``params``: :class:`SearchParams`. It caches per character, so use
    one retriever per search thread.
    """

    def __init__(self, db, characters: Mapping[str, Character] | None = None,
                 params: SearchParams | None = None):
        if not db.clips or db.n_poses == 0:
            raise ValueError("the database has no clips to search")
        self.db = db
        self.characters = dict(characters or {})
        self.params = params or SearchParams()
        clips = db.clips
        n = db.n_poses
        kind_index = {k: i for i, k in enumerate(KINDS)}
        self.clip_kind = np.array([kind_index[c.kind] for c in clips], dtype=np.int8)
        self.clip_actor = np.array([c.actor for c in clips], dtype=np.int64)
        self.boxes = np.stack([c.box for c in clips]).astype(np.float64)          # (C, 2, 3)
        self.pose_clip = np.asarray(db.pose_clip, dtype=np.int64)
        self.pose_frame = np.asarray(db.pose_frame, dtype=np.int64)
        self.pose_actor = np.asarray(db.pose_actor, dtype=np.int64)
        self.pose_points = np.asarray(db.pose_points)
        self.row_kind = self.clip_kind[self.pose_clip]
        self.row_usable = np.asarray(db.pose_before_hit, dtype=bool)
        # each row's root frame in its clip's start root frame
        self.row_yaw = np.empty(n)
        self.row_root = np.empty((n, 2))
        for c in clips:
            f = self.pose_frame[c.poses]
            self.row_yaw[c.poses] = c.root_yaw[f]
            self.row_root[c.poses] = c.root_position[f][:, [0, 2]]
        # the approach of every hit trajectory (frames 0 .. hit), padded with inf, and its box
        # (the distance to it bounds d_cr from below, for the fallback)
        length = max(c.hit_index for c in clips) + 1
        self.approach = np.full((len(clips), length, 3), np.inf, dtype=np.float32)
        self.approach_box = np.empty((len(clips), 2, 3))
        for i, c in enumerate(clips):
            part = c.trajectory[:c.hit_index + 1]
            self.approach[i, :len(part)] = part
            self.approach_box[i] = part.min(axis=0), part.max(axis=0)
        self.frame_index = np.arange(length)
        self.clip_hit = np.array([c.hit_index for c in clips], dtype=np.int64)
        self.kind_rows = {kind: np.flatnonzero((self.row_kind == i) & self.row_usable)
                          for kind, i in kind_index.items()}
        self.kind_clips = {kind: np.flatnonzero(self.clip_kind == i) for kind, i in kind_index.items()}
        self.clip_rows = [np.arange(c.poses.start, c.poses.stop)[self.row_usable[c.poses]] for c in clips]
        # groups of consecutive poses with the bounds of their score (motion.bounds), their
        # middle poses' clouds for the pose term, and per kind its (actor, groups) slices
        self.groups = GroupBounds.build(pose_points=self.pose_points, pose_clip=self.pose_clip,
                                        pose_frame=self.pose_frame, usable=self.row_usable, row_root=self.row_root,
                                        clip_kind=self.clip_kind, clip_actor=self.clip_actor, boxes=self.boxes,
                                        approach=self.approach, margin=self.params.margin)
        self.centres = CloudIndex(self.pose_points[self.groups.centre].astype(np.float64))  # no cast per search
        self.kind_groups = {kind: [(a, sl) for (k, a), sl in sorted(self.groups.slices.items()) if k == i]
                            for kind, i in kind_index.items()}
        self.points = CloudIndex(self.pose_points)
        self.reference = _Body(reference_layout())
        self.actor_bodies = [_Body(a.layout) for a in db.actors]
        self.actor_scale = _proportional_bodies(self.actor_bodies)
        self.actor_chains = [dict(a.chain_lengths) for a in db.actors]
        self._characters: OrderedDict[Character, _Character] = OrderedDict()
        self._pack_cache: OrderedDict[int, tuple[MIClip, np.ndarray]] = OrderedDict()
        for character in list(self.characters.values())[:16]:  # a switch costs nothing at search time
            self.character(character)

    # ------------------------------------------------------------------ inputs

    def character(self, character: Character | str) -> _Character:
        """The search's data of a character (cached; a name is looked up in ``characters``)."""
        if isinstance(character, str):
            if character not in self.characters:
                known = ", ".join(self.characters) or "none given"
                raise RequestError(f"unknown character {character!r}; known: {known}")
            character = self.characters[character]
        if not isinstance(character, Character):
            raise RequestError(f"character must be a Character or a name, got {type(character).__name__}")
        cached = self._characters.get(character)
        if cached is None:
            skeleton = build_skeleton(character)
            layout = layout_of(skeleton)
            cached = _Character(character, _Body(layout), dict(measure(skeleton, layout.body_map).chain_lengths))
            self._characters[character] = cached
            while len(self._characters) > 16:  # a morph makes a new character every frame
                self._characters.popitem(last=False)
        else:
            self._characters.move_to_end(character)
        return cached

    def _current(self, pose: MIClip, frame) -> _Current:
        if not isinstance(pose, MIClip):
            raise RequestError(f"the current pose must be an MIClip frame, got {type(pose).__name__}")
        if isinstance(frame, bool) or not isinstance(frame, (int, np.integer)) \
                or not 0 <= int(frame) < pose.n_frames:
            raise RequestError(f"current pose frame {frame!r} is not a frame of the clip "
                               f"(0..{pose.n_frames - 1})")
        frame = int(frame)
        try:
            row = pack(pose.frames(slice(frame, frame + 1)))[0]
        except (ValueError, IndexError, AttributeError) as err:
            raise RequestError(f"the current pose is not a usable MIClip frame: {err}") from None
        if not np.all(np.isfinite(row)):
            raise RequestError(f"current pose frame {frame} has non-finite values")
        row = row.tolist()
        return _Current(row, pose.spine.shape[1], pose.neck.shape[1], _root_axes(row[3:12]))

    def _request(self, request) -> Request:
        if isinstance(request, Request):
            return Request.make(request.limb, request.target, max_distance=self.params.max_target_distance)
        if isinstance(request, tuple) and len(request) == 2:
            return Request.make(*request, max_distance=self.params.max_target_distance)
        raise RequestError(f"request must be a Request or (limb, target), got {request!r}")

    def reach(self, pose: MIClip, character: Character | str, request, *, frame: int = 0) -> tuple[float, float]:
        """How far the request's target is for the character: ``(distance, limb length)`` in
        metres, the distance from the striking limb's proximal joint (shoulder for a punch, hip
        for a kick) of the current pose on the character to the target (fighter root frame),
        and that limb's length (upper + lower segment). The target is **within reach** when
        the distance is at most the length: the limb alone can touch it without a step."""
        request = self._request(request)
        char = self.character(character)
        current = self._current(pose, frame)
        side, limb = request.kind.split("_")
        proximal = POSE_POINTS.index(f"{side}_{'shoulder' if limb == 'punch' else 'hip'}")
        point = current.local(char.body)[proximal]
        k = ("left_punch", "right_punch", "left_kick", "right_kick").index(request.kind)
        layout = char.body.layout
        return (math.dist(point, request.target), float(layout.limb_a[k] + layout.limb_b[k]))

    def within_reach(self, pose: MIClip, character: Character | str, request, *, frame: int = 0) -> bool:
        """The target is within reach of the striking limb (:meth:`reach`)."""
        distance, length = self.reach(pose, character, request, frame=frame)
        return distance <= length

    # ------------------------------------------------------------------ the searches

    def search(self, pose: MIClip, character: Character | str, request, *, frame: int = 0) -> Selection:
        """The fast search for ``request`` (a :class:`Request` or ``(limb, target)``) from frame
        ``frame`` of ``pose`` (on the floor), performed by ``character`` (a Character or a name
        of ``characters``). RequestError for bad input."""
        return self._run(pose, frame, character, request, exhaustive=False)

    def exhaustive(self, pose: MIClip, character: Character | str, request, *, frame: int = 0) -> Selection:
        """The reference search: every pose before the hit of every clip of the requested kind,
        scored exactly as :meth:`search` scores its candidates."""
        return self._run(pose, frame, character, request, exhaustive=True)

    def _run(self, pose, frame, character, request, *, exhaustive: bool) -> Selection:
        started = time.perf_counter()
        stages = dict.fromkeys(STAGES, 0.0)
        clock = [started]

        def lap(stage: str) -> None:
            now = time.perf_counter()
            stages[stage] += (now - clock[0]) * 1e3
            clock[0] = now

        request = self._request(request)
        char = self.character(character)
        current = self._current(pose, frame)
        kind = request.kind
        if len(self.kind_rows[kind]) == 0:
            raise RequestError(f"the database has no {kind} clip to serve a {request.limb} request")
        lap("retarget")  # validating and packing the pose count with the retargeting
        hit_point = HIT_POINT[kind]
        scale = np.array([chain[hit_point] for chain in self.actor_chains]) / char.chain[hit_point]
        constraints = scale[:, None] * np.array(request.target)[None, :]
        lap("normalize")
        search = _Search(self, current, constraints, lap, exhaustive)
        probed = 0
        if exhaustive:
            rows = self.kind_rows[kind]
            for a in range(0, len(rows), _CHUNK):
                search.evaluate(rows[a:a + _CHUNK])
        else:
            probed = self._fast(kind, search)
        fallback = not search.any_passed()
        if fallback:
            probed += self._fallback(kind, search, exhaustive)
        scored = search.result()
        w = self.params.weights
        score = w.pose * scored.d_qr + w.constraint * scored.d_cr
        if fallback:  # the nearest reachable clips (d_cr within the slack of the least), best score
            eligible = scored.d_cr <= scored.d_cr.min() + self.params.fallback_slack
        else:
            eligible = scored.passed
        pick = int(np.lexsort((scored.rows, np.where(eligible, score, np.inf)))[0])
        per_actor = self._per_actor(scored, score, fallback)
        passing = scored.passed
        mean_terms = (float(w.pose * scored.d_qr[passing].mean()), float(w.constraint * scored.d_cr[passing].mean())) \
            if passing.any() else (math.nan, math.nan)
        lap("select")
        return self._finish(request, char, current, scored, pick, score, constraints, per_actor, fallback,
                            mean_terms, probed, exhaustive, lap, stages, started, search.capped)

    # ------------------------------------------------------------------ stages

    def _bounds(self, kind: str, search: "_Search") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every group of ``kind``: ``(groups, d_cr bound, can pass the filter)``
        (:meth:`vrfighter.motion.bounds.GroupBounds.ring_bounds`, alignment-free), and the score
        bounds and estimates of those that can pass (:meth:`_centre_terms`)."""
        parts = self.kind_groups[kind]
        if not parts:
            z = np.zeros(0)
            search.score_bound = search.estimate = z
            return np.zeros(0, np.int64), z, np.zeros(0, bool)
        whole = slice(parts[0][1].start, parts[-1][1].stop)
        actors = self.groups.actor[whole]
        queries, which = search._queries(actors)                              # (A, P, 3), (G,)
        means = np.hypot(queries[:, :, 0].mean(1), queries[:, :, 2].mean(1))[which]
        constraints = search.constraints[actors]
        cr_b, can = self.groups.ring_bounds(whole, means, constraints)
        n = whole.stop - whole.start
        search.kind_groups = (whole, queries, which, constraints, cr_b)
        search.score_bound, search.estimate = np.full(n, np.nan), np.full(n, np.nan)
        self._centre_terms(search, np.flatnonzero(can))
        return np.arange(whole.start, whole.stop), cr_b, can

    def _centre_terms(self, search: "_Search", idx: np.ndarray) -> None:
        """The score bound and the estimated score of the groups ``idx`` (positions in the
        kind's groups) not done yet: the centre pose fitted onto its actor's query; the bound
        ``w_pose (sqrt d - radius)^2 + w_constraint d_cr bound``; the estimate (the likely
        order): the centre's own pose term, its d_cr estimated by the distance from the
        constraint (through the centre's fit) to the rest of the approach's box, and groups
        whose centre would fail the filter after the others."""
        idx = idx[np.isnan(search.score_bound[idx])]
        if not len(idx):
            return
        whole, queries, which, constraints, cr_b = search.kind_groups
        groups = whole.start + idx
        centre, theta, x0, z0 = self.centres.align(queries, rows=groups, which=which[idx])
        g, w = self.groups, self.params.weights
        qr_b = g.pose_bound(groups, centre)
        search.score_bound[idx] = w.pose * qr_b + w.constraint * cr_b[idx]
        rows = g.centre[groups]
        local = _into_clip(constraints[idx], theta - self.row_yaw[rows], x0, z0, self.row_root[rows])
        out_a = np.maximum(0.0, np.maximum(g.appr_lo[groups] - local, local - g.appr_hi[groups]))
        out_b = np.maximum(0.0, np.maximum(g.box_lo[groups] - local, local - g.box_hi[groups]))
        search.estimate[idx] = (w.pose * centre + w.constraint * np.sqrt(np.einsum("ij,ij->i", out_a, out_a))
                                + 10.0 * np.sqrt(np.einsum("ij,ij->i", out_b, out_b)))

    def _best_first(self, search: "_Search", groups: np.ndarray, bound: np.ndarray, best,
                    estimate: np.ndarray | None = None) -> int:
        """Score ``groups``, lowest ``estimate`` (default: the bound) first, in doubling batches,
        until no group's ``bound`` times ``1 + tolerance`` is below ``best()`` (the best score
        found so far) or ``max_rows`` poses are scored. Returns the groups scored."""
        p = self.params
        estimate = bound if estimate is None else estimate
        alive = np.ones(len(groups), dtype=bool)
        done, batch = 0, max(1, p.first_groups)
        while True:
            cand = np.flatnonzero(alive & (bound < best() / (1.0 + p.tolerance)))
            if not len(cand):
                break
            if search.rows_scored >= p.max_rows:
                search.capped = True
                break
            if len(cand) > batch:
                cand = np.sort(cand[np.argpartition(estimate[cand], batch - 1)[:batch]])
            search.evaluate(self.groups.rows(groups[cand]))
            alive[cand] = False
            done += len(cand)
            batch *= 2
        return done

    def _fast(self, kind: str, search: "_Search") -> int:
        """Groups that can pass the filter, best-first by their score bound, until the bound
        proves the best (within the tolerance). Returns the groups scored."""
        groups, cr_bound, can = self._bounds(kind, search)
        search.bounds = (groups, cr_bound)
        search.lap("cluster")
        w = self.params.weights
        probed = self._best_first(search, groups[can], search.score_bound[can], lambda: search.best_passing(w),
                                  search.estimate[can])
        search.lap("select")
        return probed

    def _fallback(self, kind: str, search: "_Search", exhaustive: bool) -> int:
        """No candidate passed the filter: the nearest approach ``d_cr`` of the candidates, and
        among those within ``fallback_slack`` of the nearest, the best score. The exhaustive
        search computes ``d_cr`` for every pose; the fast one scores groups best-first by the
        bound of ``d_cr`` until it proves the nearest approach, then the groups whose ``d_cr``
        bound is within the slack of it best-first by the score bound (as :meth:`_fast`)."""
        if exhaustive:
            search.constraint_all()
            search.lap("constraint_distance")
            return 0
        groups, cr_bound = search.bounds
        seen = np.zeros(self.groups.n, dtype=bool)
        seen[self.groups.of_rows(search.result().rows)] = True
        todo = ~seen[groups]

        def nearest() -> float:
            search.constraint_all()
            return search.best_d_cr()

        probed = self._best_first(search, groups[todo], cr_bound[todo], nearest)
        reach = nearest() + self.params.fallback_slack
        seen[self.groups.of_rows(search.result().rows)] = True
        todo = ~seen[groups] & (cr_bound <= reach)
        self._centre_terms(search, np.flatnonzero(todo))
        w = self.params.weights

        def best() -> float:
            search.constraint_all()
            return search.best_near(w, reach)

        probed += self._best_first(search, groups[todo], search.score_bound[todo], best, search.estimate[todo])
        search.constraint_all()
        search.lap("constraint_distance")
        return probed

    def _per_actor(self, scored: _Scored, score: np.ndarray, fallback: bool) -> tuple[ActorBest, ...]:
        """The best candidate of each actor, as the global choice is made (among those that pass
        the filter, or in a fallback those within the slack of the actor's nearest approach),
        best first."""
        actors = self.pose_actor[scored.rows]
        if fallback:
            least = np.full(len(self.db.actors), np.inf)
            np.minimum.at(least, actors, scored.d_cr)
            eligible = scored.d_cr <= least[actors] + self.params.fallback_slack
        else:
            eligible = scored.passed
        order = np.lexsort((scored.rows, score, ~eligible, actors))
        sorted_actors = actors[order]
        first = order[np.concatenate(([True], sorted_actors[1:] != sorted_actors[:-1]))]
        out = []
        for i in first.tolist():
            if not math.isfinite(score[i]):  # an actor none of whose strikes can come near
                continue
            row = int(scored.rows[i])
            out.append(ActorBest(self.db.actors[int(actors[i])].name, self.db.clips[self.pose_clip[row]].name,
                                 int(self.pose_frame[row]), float(score[i]), bool(scored.passed[i])))
        return tuple(sorted(out, key=lambda b: (not b.passed_filter, b.score, b.actor)))

    def _finish(self, request, char, current, scored, pick, score, constraints, per_actor, fallback,
                mean_terms, probed, exhaustive, lap, stages, started, capped=False) -> Selection:
        row = int(scored.rows[pick])
        clip = self.db.clips[self.pose_clip[row]]
        actor = int(self.pose_actor[row])
        start, hit = int(self.pose_frame[row]), int(scored.hit[pick])
        theta, x0, z0 = float(scored.theta[pick]), float(scored.x0[pick]), float(scored.z0[pick])
        # the hit point in the actor's body, aligned: R_y(phi) (traj - root_f) + t
        phi = theta - float(self.row_yaw[row])
        p = clip.trajectory[hit]
        rx, rz = self.row_root[row]
        dx, dz = p[0] - rx, p[2] - rz
        actor_hit = (math.cos(phi) * dx + math.sin(phi) * dz + x0, float(p[1]),
                     -math.sin(phi) * dx + math.cos(phi) * dz + z0)
        fit, predicted = self._on_character(char, current, clip, start, hit)
        lap("finish")
        w = self.params.weights
        d_qr, d_cr = float(scored.d_qr[pick]), float(scored.d_cr[pick])
        reason = ""
        if fallback:
            reason = (f"no hit box (grown by {self.params.margin:g} m) holds the target, among "
                      f"{len(scored.rows)} candidates; the nearest approach is {d_cr:.3f} m (actor scale)")
        return Selection(
            method="exhaustive" if exhaustive else "fast", request=request, character=char.character.name,
            kind=clip.kind, clip=clip.name, clip_index=clip.index, take=clip.take,
            actor=self.db.actors[actor].name, actor_index=actor, start_frame=start, hit_frame=hit,
            clip_hit_frame=clip.hit_index, alignment=fit, predicted_hit=predicted,
            search_alignment=Fit(theta, x0, z0), constraint=tuple(float(v) for v in constraints[actor]),
            actor_hit=tuple(float(v) for v in actor_hit), pose_distance=d_qr, constraint_distance=d_cr,
            pose_term=w.pose * d_qr, constraint_term=w.constraint * d_cr, score=float(score[pick]),
            mean_terms=mean_terms, fallback=fallback, reason=reason, per_actor=per_actor,
            candidates=int(len(scored.rows)), passed_filter=int(scored.passed.sum()),
            clusters_probed=int(probed), stages_ms=stages,
            search_ms=(time.perf_counter() - started) * 1e3, mirrored=bool(getattr(clip, "mirrored", False)),
            capped=bool(capped))

    def _on_character(self, char: _Character, current: _Current, clip, start: int, hit: int
                      ) -> tuple[Fit, tuple[float, float, float]]:
        """The clip retargeted to the character at ``start``, aligned onto the current pose on
        the character (Kovar-Gleicher), and its hit point at ``hit`` in the fighter's root frame."""
        body = char.body
        packed = self._packed(clip)
        row_s, row_h = packed[start].tolist(), packed[hit].tolist()
        ns, nn = clip.mi.spine.shape[1], clip.mi.neck.shape[1]
        facing = _root_axes(row_s[3:12])
        start_cloud = body.local(row_s, ns, nn, facing)
        hx, hy, hz = body.local(row_h, ns, nn, facing, origin_row=row_s)[POSE_POINTS.index(HIT_POINT[clip.kind])]
        fit = fit_pair(current.local(body), start_cloud)
        c, s = math.cos(fit.theta), math.sin(fit.theta)
        return fit, (c * hx + s * hz + fit.x0, hy, -s * hx + c * hz + fit.z0)

    def _packed(self, clip) -> np.ndarray:
        """The clip's frames packed for the per-pose decoder (cached per representation clip)."""
        key = id(clip.mi)
        packed = self._pack_cache.get(key)
        if packed is None or packed[0] is not clip.mi:
            packed = (clip.mi, pack(clip.mi))
            self._pack_cache[key] = packed
            while len(self._pack_cache) > 512:
                self._pack_cache.popitem(last=False)
        return packed[1]


def _into_clip(c: np.ndarray, phi: np.ndarray, x0: np.ndarray, z0: np.ndarray, root: np.ndarray) -> np.ndarray:
    """Constraints ``c (M, 3)`` (fighter root frame) into the clips' start root frames through
    alignments ``p -> R_y(theta) p + t`` of the candidates' root frames and the candidates' root
    frames in their clips (``phi = theta - yaw_f``, ``root`` (M, 2) the floor position):
    ``R_y(-phi) (c - t) + root``."""
    cos, sin = np.cos(phi), np.sin(phi)
    vx, vz = c[:, 0] - x0, c[:, 2] - z0
    return np.stack([cos * vx - sin * vz + root[:, 0], c[:, 1], sin * vx + cos * vz + root[:, 1]], axis=1)


class _Search:
    """The candidates one request has scored exactly so far: pose distance on the actor's body,
    filter, constraint distance."""

    def __init__(self, retriever: Retriever, current: _Current, constraints: np.ndarray, lap,
                 exhaustive: bool = False):
        self.r = retriever
        self.exhaustive = exhaustive
        self.current = current
        self.constraints = constraints
        self.lap = lap
        self.clouds: dict[int, list] = {}
        self.parts: list[_Scored] = []
        self.rows_scored = 0
        self.capped = False
        self.bounds = None
        self.estimate = None
        self.score_bound = None
        self.kind_groups = None
        self._stack = None

    def cloud(self, actor: int) -> list:
        """``q_i``: the current pose decoded onto ``actor``, in its root frame (once per request)."""
        if actor not in self.clouds:
            base, scale = self.r.actor_scale[actor]
            if base == actor:
                self.clouds[actor] = self.current.local(self.r.actor_bodies[actor])
            else:  # the same body scaled: the same cloud scaled (motion.mirep decodes linearly in lengths)
                self.clouds[actor] = [(scale * x, scale * y, scale * z) for x, y, z in self.cloud(base)]
        return self.clouds[actor]

    def _scores(self, w: "Weights") -> tuple[_Scored, np.ndarray]:
        part = self.result()
        return part, w.pose * part.d_qr + w.constraint * part.d_cr

    def best_passing(self, w: "Weights") -> float:
        """The best score among the candidates that passed the filter (inf without)."""
        part, score = self._scores(w)
        return float(score[part.passed].min()) if part.passed.any() else math.inf

    def best_near(self, w: "Weights", reach: float) -> float:
        """The best score among the candidates whose ``d_cr`` is at most ``reach`` (inf without)."""
        part, score = self._scores(w)
        near = part.d_cr <= reach
        return float(score[near].min()) if near.any() else math.inf

    def any_passed(self) -> bool:
        return any(bool(p.passed.any()) for p in self.parts)

    def best_d_cr(self) -> float:
        return min((float(p.d_cr.min()) for p in self.parts if len(p.rows)), default=math.inf)

    def result(self) -> _Scored:
        if len(self.parts) > 1:
            self.parts = [_concat(self.parts)]
        return self.parts[0] if self.parts else _empty_scored()

    def unscored(self, clips: np.ndarray) -> np.ndarray:
        """The usable rows of ``clips`` not scored yet."""
        r = self.r
        if len(clips) == 0:
            return np.zeros(0, np.int64)
        rows = np.concatenate([r.clip_rows[c] for c in clips.tolist()])
        return rows[~np.isin(rows, self.result().rows)]

    def _queries(self, actors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``q_i``: the current pose decoded onto each candidate's actor, in its root frame
        (each actor once per request), as ``(clouds (A, P, 3), which (M,))``."""
        r = self.r
        for a in set(actors.tolist()):
            self.cloud(a)
        if self._stack is None or self._stack[0] != len(self.clouds):  # stacked again only when it grew
            keys = sorted(self.clouds)
            slot = np.zeros(len(r.actor_bodies), dtype=np.int64)
            slot[keys] = np.arange(len(keys))
            self._stack = (len(self.clouds), np.array([self.clouds[a] for a in keys]), slot)
        _, clouds, slot = self._stack
        return clouds, slot[actors]

    def evaluate(self, rows: np.ndarray) -> None:
        """Score candidate rows exactly: Kovar-Gleicher fit and distance on the actor's body,
        the filter, and ``d_cr`` of those that pass."""
        if len(rows) == 0:
            return
        self.rows_scored += len(rows)
        r = self.r
        actors = r.pose_actor[rows]
        clouds, which = self._queries(actors)
        self.lap("retarget")
        if self.exhaustive:  # the reference: motion.alignment itself
            fit = kovar_align(clouds[which], r.pose_points[rows])
            d_qr, theta, x0, z0 = fit.distance, fit.theta, fit.x0, fit.z0
        else:                # the same closed form as one product over the precomputed clouds
            d_qr, theta, x0, z0 = r.points.align(clouds, rows, which)
        self.lap("pose_distance")
        local = _into_clip(self.constraints[actors], theta - r.row_yaw[rows], x0, z0, r.row_root[rows])
        box = r.boxes[r.pose_clip[rows]]
        m = r.params.margin
        passed = np.all((local >= box[:, 0] - m) & (local <= box[:, 1] + m), axis=1)
        self.lap("filter")
        part = _Scored(rows, theta, x0, z0, d_qr, passed,
                       np.full(len(rows), np.inf), np.full(len(rows), -1, dtype=np.int64), local)
        self._constraint(part, np.flatnonzero(passed))
        self.lap("constraint_distance")
        self.parts.append(part)

    def nearest(self, slack: float) -> float:
        """``d_cr`` of the candidates that may come within ``slack`` of the nearest approach
        (the distance from the constraint to the clip's approach box bounds it from below);
        returns the nearest approach found."""
        r = self.r
        part = self.result()
        todo = np.flatnonzero(part.hit < 0)
        if len(todo) == 0:
            return self.best_d_cr()
        box = r.approach_box[r.pose_clip[part.rows[todo]]]
        outside = np.maximum(0.0, np.maximum(box[:, 0] - part.local_c[todo], part.local_c[todo] - box[:, 1]))
        bound = np.sqrt(np.einsum("ij,ij->i", outside, outside))
        order = np.argsort(bound, kind="stable")
        self._constraint(part, todo[order[:_FALLBACK_FIRST]])
        rest = order[_FALLBACK_FIRST:]
        best = self.best_d_cr()
        self._constraint(part, todo[rest[bound[rest] <= best + slack]])
        return self.best_d_cr()

    def constraint_all(self) -> None:
        """``d_cr`` of every scored candidate (the fallback ranks by it)."""
        for part in self.parts:
            self._constraint(part, np.flatnonzero(part.hit < 0))

    def _constraint(self, part: _Scored, which: np.ndarray) -> None:
        """``d_cr`` and its frame for candidates ``which`` of ``part``: the approach frame (from
        the candidate's frame to the clip's hit) nearest the constraint."""
        r = self.r
        for a in range(0, len(which), _CHUNK):
            idx = which[a:a + _CHUNK]
            rows = part.rows[idx]
            clips = r.pose_clip[rows]
            length = int(r.clip_hit[clips].max()) + 1  # the approaches of these clips only
            diff = r.approach[clips, :length] - part.local_c[idx, None, :].astype(np.float32)
            d2 = np.einsum("mtk,mtk->mt", diff, diff)
            d2[r.frame_index[None, :length] < r.pose_frame[rows, None]] = np.inf
            best = np.argmin(d2, axis=1)
            part.d_cr[idx] = np.sqrt(d2[np.arange(len(idx)), best].astype(np.float64))
            part.hit[idx] = best


# ----------------------------------------------------------------------------- current poses

def guard_pose(db) -> MIClip:
    """A guard (neutral) pose of the database as a one-frame clip: the first frame of the clip
    whose first pose is nearest the mean of all clips' first poses (reference-body features), a
    typical stance of the performers; deterministic."""
    first = np.array([c.poses.start for c in db.clips])
    feats = np.asarray(db.pose_features[first], dtype=np.float64)
    d = ((feats - feats.mean(axis=0)) ** 2).sum(axis=1)
    clip = db.clips[int(np.lexsort((np.arange(len(d)), d))[0])]
    return clip.mi.frames(slice(0, 1))


def pose_of_clip(clip, frame: int = 0) -> MIClip:
    """Frame ``frame`` of a database clip as a one-frame clip (a current pose)."""
    if not 0 <= frame < clip.n_frames:
        raise RequestError(f"frame {frame} is not a frame of {clip.name} (0..{clip.n_frames - 1})")
    return clip.mi.frames(slice(frame, frame + 1))


def pose_of_motion(motion: Motion, frame: int) -> MIClip:
    """Frame ``frame`` of any take as a one-frame current pose: encoded on its own skeleton
    (:func:`vrfighter.motion.mirep.encode`) and put on the floor as the database puts its clips
    (:func:`vrfighter.motion.retarget.floor_height` of the whole take). RequestError for a frame outside
    the take."""
    from .fk import forward_kinematics
    from .retarget import floor_height

    if not 0 <= frame < motion.n_frames:
        raise RequestError(f"frame {frame} is not a frame of {motion.source or 'the take'} "
                           f"(0..{motion.n_frames - 1})")
    layout = layout_of(motion.skeleton, reference_motion=motion)
    clip = encode(motion, layout)
    positions, _ = forward_kinematics(motion)
    floor = floor_height(positions, layout)
    one = clip.frames(slice(frame, frame + 1))
    one.root = one.root - np.array([0.0, floor / layout.leg_scale, 0.0])
    return one


__all__ = ["LIMBS", "KIND_LIMB", "MAX_TARGET_DISTANCE_M", "MIN_TARGET_HEIGHT_M", "STAGES", "RequestError",
           "kind_of_limb", "Request", "Weights", "SearchParams", "Fit", "ActorBest", "Selection", "fit_pair",
           "CloudIndex", "Retriever", "guard_pose", "pose_of_clip", "pose_of_motion"]
