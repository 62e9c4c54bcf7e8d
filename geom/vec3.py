"""3-vectors: plain-float kernels on 3-tuples (the per-frame path) and one NumPy batch helper.

The plain-float functions take any sequences of three floats and return 3-tuples (or a float);
they are written out by hand because on one vector Python floats are many times faster than
NumPy. Units are those of the arguments (metres in the rig and the motion core); no frame is
implied, both arguments must be in the same one.
"""

from __future__ import annotations

import math

import numpy as np


def sub(a, b):
    """``a - b``."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def add(a, b):
    """``a + b``."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def dot(a, b):
    """``a . b``."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    """``a x b`` (right-handed)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(a):
    """``|a|``."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def unit(v):
    """``v / |v|``, or None when ``|v| <= 1e-12`` (no direction)."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return (v[0] / n, v[1] / n, v[2] / n) if n > 1e-12 else None


def normalize(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """Vectors ``(..., 3)`` scaled to unit length along the last axis; a vector shorter than
    ``eps`` is divided by ``eps`` instead (so zero stays zero, nothing is NaN)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps)
