"""Unit quaternions ``(w, x, y, z)`` (scalar first) in plain floats.

They run once per tracker frame (head fit, One Euro orientation filter), where NumPy on scalars is
slower than Python floats. Rotations act on column vectors; rotation vectors are axis * angle in
radians.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

Quat = tuple[float, float, float, float]


def quat_from_matrix(m) -> Quat:
    """Unit quaternion of a rotation matrix (nested sequences or an array), ``w >= 0``."""
    if isinstance(m, np.ndarray):
        m = m.tolist()
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2.0
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2.0
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2.0
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    q = quat_normalize(q)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def quat_to_rows(q: Quat) -> tuple[tuple[float, float, float], ...]:
    """The rotation matrix of a unit quaternion as three row tuples."""
    w, x, y, z = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return ((1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)),
            (2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)),
            (2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)))


def quat_to_matrix(q: Quat) -> np.ndarray:
    """The (3, 3) rotation matrix of a unit quaternion."""
    return np.array(quat_to_rows(q))


def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a * b`` (rotation ``b`` first, then ``a``)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def quat_conj(q: Quat) -> Quat:
    """The conjugate (the inverse rotation of a unit quaternion)."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalize(q: Quat) -> Quat:
    """``q / |q|``."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def quat_to_rotvec(q: Quat) -> tuple[float, float, float]:
    """Rotation vector (axis * angle, radians) of a unit quaternion, angle in [0, pi]."""
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(s, w) / s
    return (k * x, k * y, k * z)


def quat_from_rotvec(v: Sequence[float]) -> Quat:
    """Unit quaternion of a rotation vector (axis * angle, radians)."""
    x, y, z = v
    a = math.sqrt(x * x + y * y + z * z)
    if a < 1e-12:
        return quat_normalize((1.0, 0.5 * x, 0.5 * y, 0.5 * z))
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), s * x, s * y, s * z)


def quat_slerp(a: Quat, b: Quat, u: float) -> Quat:
    """Spherical interpolation from ``a`` (u=0) to ``b`` (u=1) along the shorter arc."""
    d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    if d < 0.0:
        b, d = (-b[0], -b[1], -b[2], -b[3]), -d
    if d > 0.9995:
        return quat_normalize(tuple(a[i] + u * (b[i] - a[i]) for i in range(4)))
    theta = math.acos(d)
    s = math.sin(theta)
    wa, wb = math.sin((1.0 - u) * theta) / s, math.sin(u * theta) / s
    return (wa * a[0] + wb * b[0], wa * a[1] + wb * b[1], wa * a[2] + wb * b[2], wa * a[3] + wb * b[3])
