"""Rigid geometry for the rig: transforms, the Kabsch fit, planes, and float quaternion kernels.

Conventions: column vectors (``p' = R @ p + t``), right-handed, metres unless a name says ``_mm``.
Batch functions take numpy arrays ``(n, 3)``; the ``quat_*`` kernels work on plain 4-tuples
``(w, x, y, z)`` (scalar first, unit length) because they run once per tracker frame, where
NumPy on scalars is slower than Python floats (``anchors.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

Quat = tuple[float, float, float, float]


# ---------------------------------------------------------------------------------------------
# rigid transforms

@dataclass(frozen=True, eq=False)
class RigidTransform:
    """``p_to = rotation @ p_from + translation``: a proper rotation (3, 3) and a translation (3,).

    Used for the tracker-to-room transform and the glasses frame within the tracker's body frame.
    Arrays are read-only; build a new transform instead of editing one.
    """

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        r = np.array(self.rotation, dtype=np.float64).reshape(3, 3)
        t = np.array(self.translation, dtype=np.float64).reshape(3)
        r.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)

    def __eq__(self, other):
        if not isinstance(other, RigidTransform):
            return NotImplemented
        return bool(np.array_equal(self.rotation, other.rotation)
                    and np.array_equal(self.translation, other.translation))

    __hash__ = None

    @classmethod
    def identity(cls) -> "RigidTransform":
        return cls()

    @classmethod
    def from_matrix(cls, m) -> "RigidTransform":
        """From a (4, 4) homogeneous matrix."""
        m = np.asarray(m, dtype=np.float64)
        return cls(m[:3, :3], m[:3, 3])

    def matrix(self) -> np.ndarray:
        """The (4, 4) homogeneous matrix (row-major, column vectors)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m

    def apply(self, points) -> np.ndarray:
        """Transform points ``(..., 3)``."""
        return np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation

    def apply_rotation(self, rotation) -> np.ndarray:
        """A frame's orientation ``(..., 3, 3)`` expressed in the target frame: ``R @ rotation``."""
        return self.rotation @ np.asarray(rotation, dtype=np.float64)

    def inverse(self) -> "RigidTransform":
        rt = self.rotation.T
        return RigidTransform(rt, -(rt @ self.translation))

    def compose(self, inner: "RigidTransform") -> "RigidTransform":
        """``self ∘ inner``: first ``inner``, then ``self``."""
        return RigidTransform(self.rotation @ inner.rotation,
                              self.rotation @ inner.translation + self.translation)

    def is_proper(self, tol: float = 1e-6) -> bool:
        """True when the rotation is orthonormal with determinant +1 (within ``tol``)."""
        r = self.rotation
        return bool(np.allclose(r @ r.T, np.eye(3), atol=tol) and abs(np.linalg.det(r) - 1.0) < tol)


def rotation_angle_deg(a, b=None) -> float:
    """The angle in degrees of the rotation ``a`` (or of ``a^T b`` when ``b`` is given)."""
    a = np.asarray(a, dtype=np.float64)
    r = a if b is None else a.T @ np.asarray(b, dtype=np.float64)
    c = (float(np.trace(r)) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def nearest_rotation(m) -> np.ndarray:
    """The proper rotation closest to a 3x3 matrix (Frobenius norm), via SVD."""
    u, _, vt = np.linalg.svd(np.asarray(m, dtype=np.float64))
    d = 1.0 if np.linalg.det(u @ vt) >= 0.0 else -1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


# ---------------------------------------------------------------------------------------------
# Kabsch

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


# ---------------------------------------------------------------------------------------------
# float quaternion kernels (w, x, y, z), unit length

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
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalize(q: Quat) -> Quat:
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
