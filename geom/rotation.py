"""Rotations as 3x3 matrices: Rodrigues' formula and a few NumPy helpers.

Angles in radians unless a name says ``_deg``; axes are unit vectors; matrices act on column
vectors (``p' = R p``).
"""

from __future__ import annotations

import math

import numpy as np


def axis_angle(axis, angle):
    """Rotation matrix (flat row-major 9-tuple) of ``angle`` (rad) about the unit ``axis``:
    Rodrigues' ``R = c I + s [k]x + (1 - c) k k^T``, written out in plain floats."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return (c + x * x * t, x * y * t - z * s, x * z * t + y * s,
            y * x * t + z * s, c + y * y * t, y * z * t - x * s,
            z * x * t - y * s, z * y * t + x * s, c + z * z * t)


def rotation_angle_deg(a, b=None) -> float:
    """The angle in degrees of the rotation ``a`` (or of ``a^T b`` when ``b`` is given)."""
    a = np.asarray(a, dtype=np.float64)
    r = a if b is None else a.T @ np.asarray(b, dtype=np.float64)
    c = (float(np.trace(r)) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def nearest_rotation(m) -> np.ndarray:
    """The proper rotation (3, 3) closest to a 3x3 matrix (Frobenius norm), via SVD."""
    u, _, vt = np.linalg.svd(np.asarray(m, dtype=np.float64))
    d = 1.0 if np.linalg.det(u @ vt) >= 0.0 else -1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt
