"""Pose features, k-means over every pose of the database, and each pose's similar poses.

Step 3 of the search (``../shared/docs/method.md``): the poses of all clips are grouped by k-means
into typical poses (the centroids); a search first finds the centroid nearest the fighter's
current pose, then looks at the poses of that cluster and at their **similar poses** (links to
the most similar poses of *other* clips, precomputed here, so the search can jump between clips).

**Features.** Poses of different actors must be comparable, so a pose's feature is its point
cloud *on one reference skeleton*: the clip (morphology-independent representation) decoded onto
:func:`reference_layout` (a 1.75 m character of average proportions), the points
:data:`POSE_POINTS` expressed in the pose's own **root frame** (:func:`root_frames`: origin on the
floor under the pelvis, Y up, Z the facing direction, X the body's left), flattened to ``3 P``
floats. Root-frame coordinates remove exactly what the Kovar-Gleicher alignment removes (a
rotation about the vertical and a floor translation) and keep the rest (pelvis height, lean), so
the Euclidean feature distance is a close upper bound of the Kovar distance on the reference body.

**k-means** (Lloyd): k-means++ seeding, then assign/update until no pose changes cluster or the
centroids stop moving (``tol``), with empty clusters re-seeded on the worst-fitted poses. All
arithmetic is batched (``|x|^2 - 2 x.c + |c|^2`` through one matrix product per chunk, centroid
sums through one sparse product), in float32. Default ``k``: :func:`default_k`, one cluster per
:data:`POSES_PER_CLUSTER` poses (the paper found about 100 clusters best for about 1,400 poses).

Deterministic: the same features, ``k`` and ``seed`` give the same clustering.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import sparse

from .characters import build_skeleton, character_from_spec
from .mirep import BodyLayout, MIClip, canonical_targets, layout_of

POSE_POINTS: tuple[str, ...] = (
    "pelvis", "spine_base", "chest", "neck_base", "head",
    *(f"{side}_{p}" for side in ("left", "right")
      for p in ("shoulder", "elbow", "wrist", "hand", "hip", "knee", "ankle", "toe")))
"""The canonical body points of a pose's point cloud (same order for every skeleton)."""

POSES_PER_CLUSTER = 14.0
"""Default poses per cluster: the paper's best setting, about 100 clusters for about 1,400 poses."""
REFERENCE_HEIGHT_M = 1.75
"""Stature of the reference skeleton the features are computed on."""
DEFAULT_LINKS = 8
"""Similar poses kept per pose."""

UP = np.array([0.0, 1.0, 0.0])


# ----------------------------------------------------------------------------- pose geometry

@lru_cache(maxsize=1)
def reference_layout() -> BodyLayout:
    """The reference body of the features: average proportions (``DEFAULT_RATIOS``), 1.75 m."""
    character = character_from_spec("reference", {"height_m": REFERENCE_HEIGHT_M})
    return layout_of(build_skeleton(character))


def facing(pelvis_frames: np.ndarray) -> np.ndarray:
    """Horizontal unit facing directions ``(F, 3)`` from anatomical pelvis frames ``(F, 3, 3)``.

    The pelvis Z axis projected on the floor plus the forward direction implied by its lateral X
    axis (``X x Y``); the sum stays well defined when either is near vertical (a deep lean, a
    leg raised high).
    """
    z = pelvis_frames[..., :, 2].copy()
    x = pelvis_frames[..., :, 0]
    z[..., 1] = 0.0
    from_x = np.stack([-x[..., 2], np.zeros_like(x[..., 0]), x[..., 0]], axis=-1)  # x cross up
    f = z / np.maximum(np.linalg.norm(z, axis=-1, keepdims=True), 1e-12) + \
        from_x / np.maximum(np.linalg.norm(from_x, axis=-1, keepdims=True), 1e-12)
    n = np.linalg.norm(f, axis=-1, keepdims=True)
    fallback = np.broadcast_to(np.array([0.0, 0.0, 1.0]), f.shape)
    return np.where(n > 1e-9, f / np.maximum(n, 1e-12), fallback)


def root_frames(pelvis_positions: np.ndarray, pelvis_frames: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Root frames of poses: ``(origins (F, 3), axes (F, 3, 3))``.

    Origin on the floor (y = 0) under the pelvis; axes as columns: X the body's left, Y up, Z the
    facing direction (:func:`facing`). A point ``p`` (world) in root coordinates is
    ``axes.T @ (p - origin)``.
    """
    z = facing(pelvis_frames)
    y = np.broadcast_to(UP, z.shape)
    x = np.cross(y, z)
    origin = pelvis_positions.copy()
    origin[..., 1] = 0.0
    return origin, np.stack([x, y, z], axis=-1)


def to_root(points: np.ndarray, origins: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """World points ``(F, P, 3)`` into each frame's root coordinates."""
    return np.einsum("fba,fpb->fpa", axes, points - origins[:, None])


def yaw_of(directions: np.ndarray) -> np.ndarray:
    """Angle about +Y of horizontal directions, 0 along +Z, pi/2 along +X: ``atan2(x, z)``."""
    return np.arctan2(directions[..., 0], directions[..., 2])


def cloud(layout: BodyLayout, clip: MIClip) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pose point clouds of ``clip`` decoded onto ``layout``.

    Returns ``(world (F, P, 3), origins (F, 3), axes (F, 3, 3))``: the points of
    :data:`POSE_POINTS` in the clip's (world) frame and each frame's root frame.
    """
    targets = canonical_targets(layout, clip)
    index = [layout.points[p] for p in POSE_POINTS]
    world = np.stack([targets[j] for j in index], axis=1)
    origins, axes = root_frames(world[:, 0], clip.pelvis)
    return world, origins, axes


def pose_points(layout: BodyLayout, clip: MIClip) -> np.ndarray:
    """Each frame's point cloud on ``layout`` in its own root frame, ``(F, P, 3)`` metres."""
    world, origins, axes = cloud(layout, clip)
    return to_root(world, origins, axes)


def pose_features(clip: MIClip, layout: BodyLayout | None = None) -> np.ndarray:
    """Clustering features ``(F, 3 P)`` float32: :func:`pose_points` on the reference body
    (or on ``layout``), flattened. What a search computes for the current pose too; the clip's
    world y = 0 must be the floor (as in every database clip)."""
    points = pose_points(layout or reference_layout(), clip)
    return points.reshape(points.shape[0], -1).astype(np.float32)


# ----------------------------------------------------------------------------- k-means

def default_k(n_poses: int) -> int:
    """Number of clusters for ``n_poses`` poses: one per :data:`POSES_PER_CLUSTER`, at least 1."""
    return max(1, min(n_poses, int(round(n_poses / POSES_PER_CLUSTER))))


def _sq_norms(x: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", x, x)


def squared_distances(x: np.ndarray, c: np.ndarray, x2: np.ndarray | None = None,
                      c2: np.ndarray | None = None) -> np.ndarray:
    """``|x_i - c_j|^2`` for all pairs, ``(N, K)``, clipped at 0 (float rounding)."""
    x2 = _sq_norms(x) if x2 is None else x2
    c2 = _sq_norms(c) if c2 is None else c2
    d = x @ c.T
    d *= -2.0
    d += x2[:, None]
    d += c2[None, :]
    return np.maximum(d, 0.0, out=d)


def _chunk_rows(n: int, k: int, budget: int = 1 << 23) -> int:
    return max(1, min(n, budget // max(k, 1)))


def assign(x: np.ndarray, c: np.ndarray, x2: np.ndarray | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """Nearest centroid of every row: ``(labels (N,) int32, squared distance (N,))``."""
    x2 = _sq_norms(x) if x2 is None else x2
    c2 = _sq_norms(c)
    labels = np.empty(len(x), dtype=np.int32)
    best = np.empty(len(x), dtype=x.dtype)
    step = _chunk_rows(len(x), len(c))
    for a in range(0, len(x), step):
        d = squared_distances(x[a:a + step], c, x2[a:a + step], c2)
        labels[a:a + step] = np.argmin(d, axis=1)
        best[a:a + step] = d[np.arange(len(d)), labels[a:a + step]]
    return labels, best


def kmeans_plus_plus(x: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeds: indices ``(k,)`` of rows of ``x``, each drawn with probability
    proportional to its squared distance from the seeds so far."""
    n = len(x)
    chosen = np.empty(k, dtype=np.int64)
    chosen[0] = rng.integers(n)
    closest = _sq_norms(x - x[chosen[0]]).astype(np.float64)
    draws = rng.random(k)
    for i in range(1, k):
        total = closest.sum()
        if total <= 0:  # fewer distinct poses than k: take unused rows
            unused = np.setdiff1d(np.arange(n), chosen[:i])
            chosen[i:] = unused[:k - i]
            break
        cumulative = np.cumsum(closest)
        pick = int(np.searchsorted(cumulative, draws[i] * total, side="right"))
        chosen[i] = min(pick, n - 1)
        np.minimum(closest, _sq_norms(x - x[chosen[i]]), out=closest)
    return chosen


@dataclass
class KMeansResult:
    """Centroids ``(k, D)``, labels ``(N,)``, iterations run, whether it converged, and the
    inertia (sum of squared distances to the assigned centroids)."""

    centroids: np.ndarray
    labels: np.ndarray
    iterations: int
    converged: bool
    inertia: float


def kmeans(x: np.ndarray, k: int, *, seed: int = 0, max_iter: int = 100, tol: float = 1e-5
           ) -> KMeansResult:
    """Lloyd's k-means on rows of ``x`` (float32 used inside).

    Stops when no row changes cluster, or when no centroid moves more than ``tol`` times the
    data's RMS spread. Raises ValueError for an empty ``x`` or ``k < 1``.
    """
    x = np.ascontiguousarray(x, dtype=np.float32)
    n = len(x)
    if n == 0 or k < 1:
        raise ValueError(f"k-means needs at least one row and k >= 1 (got {n} rows, k={k})")
    k = min(int(k), n)
    rng = np.random.default_rng(seed)
    mean = x.mean(axis=0)
    x = x - mean  # smaller norms: less float32 cancellation in the distances
    x2 = _sq_norms(x)
    spread = float(np.sqrt(max(np.mean(_sq_norms(x - x.mean(axis=0))), 1e-30)))
    centroids = x[kmeans_plus_plus(x, k, rng)].copy()
    labels = np.full(n, -1, dtype=np.int32)
    rows = np.arange(n)
    converged = False
    iteration = 0
    for iteration in range(1, max_iter + 1):
        new_labels, dist = assign(x, centroids, x2)
        if np.array_equal(new_labels, labels):
            converged = True
            break
        labels = new_labels
        counts = np.bincount(labels, minlength=k)
        membership = sparse.csr_matrix((np.ones(n, dtype=np.float32), (labels, rows)), shape=(k, n))
        sums = np.asarray(membership @ x)
        new_centroids = centroids.copy()
        filled = counts > 0
        new_centroids[filled] = sums[filled] / counts[filled, None]
        empty = np.flatnonzero(~filled)
        if len(empty):  # re-seed on the poses farthest from their centroid
            worst = np.argsort(-dist, kind="stable")[:len(empty)]
            new_centroids[empty] = x[worst]
        shift = float(np.sqrt(_sq_norms(new_centroids - centroids).max()))
        centroids = new_centroids
        if len(empty) == 0 and shift <= tol * spread:
            labels, dist = assign(x, centroids, x2)
            converged = True
            break
    else:
        labels, dist = assign(x, centroids, x2)
    return KMeansResult(centroids + mean, labels, iteration, converged, float(dist.sum()))


# ----------------------------------------------------------------------------- similar poses

def similar_poses(x: np.ndarray, n_links: int, groups: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The ``n_links`` nearest rows of every row, nearest first: ``(indices (N, L) int32,
    distances (N, L) float32)`` (Euclidean). With ``groups`` (N,), rows of the same group (the
    same clip) are never linked. Missing links (too few candidates) are -1 with distance inf.
    Exact brute force in chunks.
    """
    x = np.ascontiguousarray(x, dtype=np.float32)
    n = len(x)
    if n:
        x = x - x.mean(axis=0)  # smaller norms: less float32 cancellation in |a|^2 - 2 a.b + |b|^2
    links = max(0, int(n_links))
    index = np.full((n, links), -1, dtype=np.int32)
    dist = np.full((n, links), np.inf, dtype=np.float32)
    if n == 0 or links == 0:
        return index, dist
    x2 = _sq_norms(x)
    take = min(links, n)
    step = _chunk_rows(n, n, budget=1 << 24)
    for a in range(0, n, step):
        b = min(n, a + step)
        d = squared_distances(x[a:b], x, x2[a:b], x2)
        if groups is not None:
            d[groups[a:b, None] == groups[None, :]] = np.inf
        else:
            d[np.arange(b - a), np.arange(a, b)] = np.inf
        part = np.argpartition(d, take - 1, axis=1)[:, :take] if take < n else \
            np.broadcast_to(np.arange(n), (b - a, n)).copy()
        pd = np.take_along_axis(d, part, axis=1)
        finite = np.isfinite(pd)
        exact = np.einsum("ijk,ijk->ij", *(2 * [x[part].astype(np.float64) - x[a:b, None].astype(np.float64)]))
        pd = np.where(finite, exact, np.inf)  # the chosen few, exactly
        order = np.argsort(pd, axis=1, kind="stable")
        part = np.take_along_axis(part, order, axis=1)
        pd = np.take_along_axis(pd, order, axis=1)
        ok = np.isfinite(pd)
        index[a:b, :take] = np.where(ok, part, -1)
        dist[a:b, :take] = np.where(ok, np.sqrt(np.where(ok, pd, 0.0)), np.inf)
    return index, dist


# ----------------------------------------------------------------------------- the clustering

@dataclass
class Clustering:
    """The clusters of the database's poses and the poses' similar-pose links.

    - ``centroids`` ``(k, D)`` float32: typical poses, in feature space (:func:`pose_features`);
    - ``labels`` ``(N,)`` int32: cluster of each pose;
    - ``order`` ``(N,)`` int32 and ``offsets`` ``(k + 1,)``: the poses of cluster ``c`` are
      ``order[offsets[c]:offsets[c + 1]]`` (:meth:`members`);
    - ``links`` ``(N, L)`` int32 and ``link_distances`` ``(N, L)`` float32: each pose's most
      similar poses of other clips, nearest first (-1 / inf where there are fewer);
    - ``iterations``, ``converged``, ``inertia``: how k-means went; ``seed`` it used.
    """

    centroids: np.ndarray
    labels: np.ndarray
    order: np.ndarray
    offsets: np.ndarray
    links: np.ndarray
    link_distances: np.ndarray
    iterations: int = 0
    converged: bool = True
    inertia: float = 0.0
    seed: int = 0

    @property
    def k(self) -> int:
        return int(len(self.centroids))

    @property
    def n_poses(self) -> int:
        return int(len(self.labels))

    def members(self, cluster: int) -> np.ndarray:
        """Indices of the poses of ``cluster``."""
        return self.order[self.offsets[cluster]:self.offsets[cluster + 1]]

    def sizes(self) -> np.ndarray:
        """Poses per cluster, ``(k,)``."""
        return np.diff(self.offsets)

    def nearest(self, features: np.ndarray) -> np.ndarray | int:
        """Nearest centroid of one feature vector ``(D,)`` (an int) or of rows ``(M, D)``."""
        f = np.asarray(features, dtype=np.float32)
        if f.ndim == 1:
            d = _sq_norms(self.centroids - f)
            return int(np.argmin(d))
        return assign(f, self.centroids)[0]


def members_index(labels: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``(order, offsets)`` so that cluster ``c``'s poses are ``order[offsets[c]:offsets[c+1]]``."""
    order = np.argsort(labels, kind="stable").astype(np.int32)
    offsets = np.zeros(k + 1, dtype=np.int64)
    np.cumsum(np.bincount(labels, minlength=k), out=offsets[1:])
    return order, offsets


def cluster_poses(features: np.ndarray, k: int | None = None, *, n_links: int = DEFAULT_LINKS,
                  groups: np.ndarray | None = None, seed: int = 0, max_iter: int = 100,
                  tol: float = 1e-5) -> Clustering:
    """Cluster pose features ``(N, D)`` and link each pose to its most similar poses.

    ``k`` defaults to :func:`default_k`; ``groups`` (e.g. each pose's clip) keeps links out of a
    pose's own clip. Raises ValueError without poses.
    """
    n = len(features)
    k = default_k(n) if k is None else int(k)
    if k < 1:
        raise ValueError(f"the number of clusters must be at least 1, got {k}")
    result = kmeans(features, k, seed=seed, max_iter=max_iter, tol=tol)
    order, offsets = members_index(result.labels, len(result.centroids))
    links, link_d = similar_poses(features, n_links, groups)
    return Clustering(result.centroids, result.labels, order, offsets, links, link_d,
                      result.iterations, result.converged, result.inertia, seed)


__all__ = ["POSE_POINTS", "POSES_PER_CLUSTER", "REFERENCE_HEIGHT_M", "DEFAULT_LINKS", "Clustering",
           "KMeansResult", "reference_layout", "facing", "root_frames", "to_root", "yaw_of", "cloud",
           "pose_points", "pose_features", "default_k", "squared_distances", "assign",
           "kmeans_plus_plus", "kmeans", "similar_poses", "members_index", "cluster_poses"]
