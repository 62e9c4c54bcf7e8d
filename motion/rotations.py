"""Rotation matrices from and to Euler angles, vectorised over any leading shape.

Conventions: column vectors (``p' = R @ p``), right-handed, angles in radians. An Euler order
such as ``"ZYX"`` is *intrinsic* and read left to right, as BVH channel orders are:
``R = Rz(a0) @ Ry(a1) @ Rx(a2)``. (Applied to a point, the last axis acts first.)
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

AXES = "XYZ"


def axis_matrices(axis: str, angle: np.ndarray) -> np.ndarray:
    """Elementary rotations about one coordinate axis.

    Takes an axis letter (X, Y or Z) and angles in radians of any shape ``S``; returns ``S + (3, 3)``.
    """
    angle = np.asarray(angle, dtype=np.float64)
    c = np.cos(angle)
    s = np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i = AXES.index(axis.upper())
    j, k = (i + 1) % 3, (i + 2) % 3
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., j, k] = -s
    out[..., k, j] = s
    return out


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles to rotation matrices.

    Takes ``angles`` of shape ``S + (n,)`` in radians, one column per letter of ``order``
    (0 to 3 letters of X/Y/Z, e.g. ``"ZYX"`` or ``"X"``); returns ``S + (3, 3)`` with
    ``R = R_order[0](angles[..., 0]) @ R_order[1](angles[..., 1]) @ ...``. The result may be a
    non-contiguous view (copy it with ``np.ascontiguousarray`` if that matters); assigning it into
    a larger array is then the only copy.
    """
    angles = np.asarray(angles, dtype=np.float64)
    if angles.shape[-1] != len(order):
        raise ValueError(f"{angles.shape[-1]} angle columns for order {order!r}")
    shape = angles.shape[:-1]
    m = np.zeros((3, 3) + shape)  # component-major: each element a contiguous array
    m[0, 0] = m[1, 1] = m[2, 2] = 1.0
    for n, axis in enumerate(order):
        # m = m @ R_axis(a): only the two columns orthogonal to the axis mix
        i = AXES.index(axis.upper())
        j, k = (i + 1) % 3, (i + 2) % 3
        c = np.cos(angles[..., n])
        s = np.sin(angles[..., n])
        col_j = m[:, j].copy()
        col_k = m[:, k]
        m[:, j] = col_j * c + col_k * s
        m[:, k] = col_k * c - col_j * s
    return np.moveaxis(m, (0, 1), (-2, -1))


def matrix_to_euler(matrices: np.ndarray, order: str) -> np.ndarray:
    """Rotation matrices ``S + (3, 3)`` to intrinsic Euler angles ``S + (3,)`` in radians.

    ``order`` is a permutation of ``"XYZ"``; the inverse of :func:`euler_to_matrix` (up to the
    usual equivalent angle triples near gimbal lock).
    """
    matrices = np.asarray(matrices, dtype=np.float64)
    shape = matrices.shape[:-2]
    flat = Rotation.from_matrix(matrices.reshape(-1, 3, 3))
    with warnings.catch_warnings():
        # at gimbal lock scipy sets the third angle to zero: still an exact representation
        warnings.simplefilter("ignore", UserWarning)
        angles = flat.as_euler(order.upper(), degrees=False)
    return angles.reshape(shape + (3,))
