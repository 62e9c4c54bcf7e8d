"""Rigid transforms of the rig: the tracker-to-room transform, the glasses in the tracker's body.

Conventions: column vectors (``p' = R @ p + t``), right-handed, metres unless a name says ``_mm``.
The kernels these are built from (Kabsch, plane fits, quaternions, rotation helpers) live in
:mod:`vrfighter.geom`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
