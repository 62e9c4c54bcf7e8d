"""Rigid and plane fits to corresponding points, in NumPy (the readable versions).

Points are ``(m, 3)`` arrays in any one unit (the results are in it too); rotations act on column
vectors, ``seen ≈ R @ model + t``. :mod:`vrfighter.geom.fit_unrolled` has the same Kabsch fit in
plain floats for the per-frame head fit, tested against :func:`kabsch`.
"""

from __future__ import annotations

import numpy as np


def kabsch(model, seen, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid fit: ``(R, t)`` minimising ``sum w_i |R model_i + t - seen_i|^2``.

    ``model`` and ``seen`` are corresponding points ``(m, 3)``, m >= 3 and not collinear (the
    caller checks); ``weights`` optional ``(m,)``. ``R`` is proper (det +1): a reflection that
    would fit better is refused, as a rigid body cannot be mirrored.
    """
    a = np.asarray(model, dtype=np.float64)
    b = np.asarray(seen, dtype=np.float64)
    if weights is None:
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        h = (a - ca).T @ (b - cb)
    else:
        w = np.asarray(weights, dtype=np.float64)
        w = w / w.sum()
        ca, cb = w @ a, w @ b
        h = ((a - ca) * w[:, None]).T @ (b - cb)
    u, _, vt = np.linalg.svd(h)
    d = 1.0 if np.linalg.det(vt.T @ u.T) >= 0.0 else -1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, cb - r @ ca


def fit_residuals(model, seen, rotation, translation) -> np.ndarray:
    """Per-point distances ``|R model_i + t - seen_i|`` ``(m,)``, in the units of the points."""
    a = np.asarray(model, dtype=np.float64)
    b = np.asarray(seen, dtype=np.float64)
    return np.linalg.norm(a @ np.asarray(rotation).T + np.asarray(translation) - b, axis=1)


def pairwise_distances(points) -> np.ndarray:
    """The (n, n) matrix of distances between points ``(n, 3)``."""
    p = np.asarray(points, dtype=np.float64)
    return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)


def fit_plane(points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares plane through points ``(n, 3)``, n >= 3.

    Returns ``(centroid (3,), unit normal (3,), signed distances (n,))``; the normal's sign is
    arbitrary (the caller orients it).
    """
    p = np.asarray(points, dtype=np.float64)
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c)
    n = vt[2]
    return c, n, (p - c) @ n
