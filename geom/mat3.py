"""3x3 matrices in plain floats, for per-frame code on a few joints.

Two layouts, because two callers grew up with them and converting per frame costs more than the
product: **flat** row-major 9-tuples ``(m00, m01, m02, m10, ..., m22)`` (the motion core's body
frames: the columns of a frame matrix are its axes in world coordinates, so ``mv`` takes frame to
world and ``mtv`` world to frame), and **rows**, three row 3-tuples (the head fit's rotations,
``p_to = R p_from``). Column vectors throughout; units are those of the arguments.
"""

from __future__ import annotations

import numpy as np

IDENTITY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
"""The flat identity."""


# ---------------------------------------------------------------------------------------------
# flat row-major 9-tuples

def mv(m, v):
    """``m @ v`` (m row-major 9 floats)."""
    x, y, z = v
    return (m[0] * x + m[1] * y + m[2] * z, m[3] * x + m[4] * y + m[5] * z, m[6] * x + m[7] * y + m[8] * z)


def mtv(m, v):
    """``m.T @ v`` (world -> frame coordinates for a frame ``m``)."""
    x, y, z = v
    return (m[0] * x + m[3] * y + m[6] * z, m[1] * x + m[4] * y + m[7] * z, m[2] * x + m[5] * y + m[8] * z)


def mm(a, b):
    """``a @ b`` for row-major 9-tuples."""
    return (a[0] * b[0] + a[1] * b[3] + a[2] * b[6], a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
            a[0] * b[2] + a[1] * b[5] + a[2] * b[8], a[3] * b[0] + a[4] * b[3] + a[5] * b[6],
            a[3] * b[1] + a[4] * b[4] + a[5] * b[7], a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
            a[6] * b[0] + a[7] * b[3] + a[8] * b[6], a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
            a[6] * b[2] + a[7] * b[5] + a[8] * b[8])


def mtm(a, b):
    """``a.T @ b``."""
    return mm((a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]), b)


def transpose(m):
    """``m.T`` of a row-major 9-tuple."""
    return (m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8])


def det3(a00, a01, a02, a10, a11, a12, a20, a21, a22) -> float:
    """The determinant of the matrix with those nine entries (row by row)."""
    return a00 * (a11 * a22 - a12 * a21) - a01 * (a10 * a22 - a12 * a20) + a02 * (a10 * a21 - a11 * a20)


# ---------------------------------------------------------------------------------------------
# rows: three row 3-tuples

def rows_mv(r, v):
    """``r @ v`` for ``r`` given as three rows."""
    return (r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
            r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
            r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2])


def rows_mm(a, b):
    """``a @ b`` for matrices given as three rows each."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = b
    return ((a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22),
            (a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22),
            (a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22))


def rows_of(m):
    """A (3, 3) array (or nested sequences) as three row tuples of Python floats."""
    return tuple(tuple(float(x) for x in row) for row in np.asarray(m, dtype=np.float64))
