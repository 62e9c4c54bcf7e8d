"""Mirrored clips: every strike seen in a mirror, left and right swapped (issue 20).

A capture of a left front kick is, seen in a mirror, a right front kick by the mirror image of
the actor. Mirroring doubles the database's strikes at no capture cost and gives every actor
both sides (HDM05's five actors only kick with the left leg).

The mirror is the reflection ``S = diag(-1, 1, 1)``: the capture's X negated, a reflection
through a vertical plane. Every quantity the database keeps changes as follows (``D = diag(-1, 1,
1)`` as well, acting on body-frame coordinates; derivation in the comments below):

- a world point ``p`` -> ``S p``; a world frame (columns X left, Y up, Z facing) ``F`` ->
  ``S F D`` (the mirrored body's left is the image of the original's right, so its X column is
  ``-S X``; Y and Z are the images of Y and Z: still a proper rotation);
- a vector in a body or root frame (pelvis, chest, start root frame) ``v`` -> ``D v``: its X
  (left) coordinate negated. So the hit trajectory, its box, the root path and the pose clouds
  in root frames have X negated, and yaws (about +Y, 0 along +Z) change sign;
- anything sided (limbs, clavicles, hands, feet, toes, left/right body points, the strike kind)
  swaps left and right;
- a limb's swivel changes sign: its references ("down", "forward") have no X component, so
  ``r_hat -> D r_hat`` while ``u x r_hat -> -D (u x r_hat)`` (a cross product of reflected
  vectors is the reflected cross product, negated).

Mirroring twice is the identity (``S S = D D = I``, two swaps, two sign changes).
The mirrored clip keeps its actor: the search compares it on the actor's body, whose left and
right differ by millimetres at most, and the adaptation replays it on the character anyway.
Units: metres, radians; frames as in :mod:`vrfighter.motion.database`.
"""

from __future__ import annotations

import numpy as np

from .clustering import POSE_POINTS, Clustering
from .mirep import MIClip
from .strikes import KINDS

MIRROR = np.diag([-1.0, 1.0, 1.0])
"""``S`` (world) and ``D`` (body-frame coordinates): X negated."""

_SIDED = ("clavicle", "hand", "foot", "toe")     # (F, 2, 3): left, right
_LIMB_SWAP = np.array([1, 0, 3, 2])              # left arm, right arm, left leg, right leg


def mirrored_kind(kind: str) -> str:
    """``left_kick`` -> ``right_kick`` and so on (ValueError for an unknown kind)."""
    if kind not in KINDS:
        raise ValueError(f"unknown strike kind {kind!r}; expected one of {', '.join(KINDS)}")
    side, limb = kind.split("_")
    return f"{'right' if side == 'left' else 'left'}_{limb}"


def point_swap(points: tuple[str, ...] = POSE_POINTS) -> np.ndarray:
    """The permutation of named body points that swaps left and right (``left_wrist`` <->
    ``right_wrist``; central points stay)."""
    index = {p: i for i, p in enumerate(points)}

    def other(p: str) -> str:
        if p.startswith("left_"):
            return "right_" + p[5:]
        if p.startswith("right_"):
            return "left_" + p[6:]
        return p

    return np.array([index[other(p)] for p in points], dtype=np.int64)


def mirror_vectors(v: np.ndarray) -> np.ndarray:
    """Vectors ``(..., 3)`` (world points or body-frame coordinates) with X negated (a copy)."""
    out = np.array(v, dtype=np.result_type(v, np.float32), copy=True)
    out[..., 0] *= -1.0
    return out


def mirror_frames(frames: np.ndarray) -> np.ndarray:
    """World frames ``(..., 3, 3)`` (columns X left, Y up, Z facing) of a body -> those of its
    mirror image: ``S F D``."""
    return MIRROR @ np.asarray(frames, dtype=np.float64) @ MIRROR


def mirror_points(points: np.ndarray, swap: np.ndarray | None = None) -> np.ndarray:
    """Point clouds ``(..., P, 3)`` of :data:`~vrfighter.motion.clustering.POSE_POINTS` (in a root
    frame or the world): X negated and left/right points swapped."""
    swap = point_swap() if swap is None else swap
    return mirror_vectors(np.asarray(points)[..., swap, :])


def mirror_features(features: np.ndarray) -> np.ndarray:
    """Clustering features ``(..., 3 P)`` (flattened root-frame clouds) of the mirrored poses."""
    f = np.asarray(features)
    p = len(POSE_POINTS)
    return mirror_points(f.reshape(f.shape[:-1] + (p, 3))).reshape(f.shape).astype(f.dtype)


def mirror_box(box: np.ndarray) -> np.ndarray:
    """An axis-aligned box ``(2, 3)`` (min, max corners) in a root frame -> its mirror image."""
    b = np.array(box, dtype=np.float64, copy=True)
    b[0, 0], b[1, 0] = -box[1, 0], -box[0, 0]
    return b


def mirror_mi(clip: MIClip) -> MIClip:
    """The morphology-independent clip of the mirrored motion (see the module docstring): root
    ``S r``; pelvis frame ``S F D``; chest frame relative to the pelvis ``D C D``; spine, neck and
    head-top polylines (body-frame coordinates) ``D v``; sided segments swapped and ``D v``; limb
    vectors swapped and ``D n``, swivels swapped and negated."""
    d = MIRROR
    return MIClip(
        root=mirror_vectors(clip.root).astype(np.float64),
        pelvis=mirror_frames(clip.pelvis),
        chest=d @ np.asarray(clip.chest, dtype=np.float64) @ d,
        spine=mirror_vectors(clip.spine).astype(np.float64),
        neck=mirror_vectors(clip.neck).astype(np.float64),
        head_top=mirror_vectors(clip.head_top).astype(np.float64),
        limb_n=mirror_vectors(clip.limb_n[:, _LIMB_SWAP]).astype(np.float64),
        swivel=-np.asarray(clip.swivel, dtype=np.float64)[:, _LIMB_SWAP],
        **{k: mirror_vectors(getattr(clip, k)[:, ::-1]).astype(np.float64) for k in _SIDED},
        fps=clip.fps)


def mirror_clustering(base: Clustering, n_rows: int) -> Clustering:
    """The clustering of ``2 n_rows`` pose rows, the last ``n_rows`` mirroring the first (row
    ``r + n_rows`` is row ``r`` mirrored), from the clustering ``base`` of the first ones: every
    cluster twice (centroid and its mirror; mirrored rows in the mirrored cluster), links of a
    mirrored row the mirrors of its original's links. Exact (the pose distance and the features
    are mirror-invariant), and free: no second k-means."""
    k = base.k
    labels = np.concatenate([base.labels, base.labels + k]).astype(base.labels.dtype)
    order = np.concatenate([base.order, base.order + n_rows]).astype(base.order.dtype)
    offsets = np.concatenate([base.offsets, base.offsets[1:] + base.offsets[-1]])
    links = np.concatenate([base.links, np.where(base.links >= 0, base.links + n_rows, -1)]).astype(base.links.dtype)
    centroids = np.concatenate([base.centroids, mirror_features(base.centroids)]).astype(base.centroids.dtype)
    return Clustering(centroids, labels, order, offsets, links,
                      np.concatenate([base.link_distances, base.link_distances]),
                      base.iterations, base.converged, 2.0 * base.inertia, base.seed)


__all__ = ["MIRROR", "mirrored_kind", "point_swap", "mirror_vectors", "mirror_frames", "mirror_points",
           "mirror_features", "mirror_box", "mirror_mi", "mirror_clustering"]
