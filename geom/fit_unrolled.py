"""Kabsch on a few points unrolled in plain floats: the per-frame head fit.

The same fit as :func:`vrfighter.geom.fit.kabsch` (the readable NumPy version; the tests check
the two agree), written out for five markers at tracker rate, where a NumPy 3x3 SVD costs more
than all of this. Points are sequences of 3-tuples in one unit; rotations come as three row
tuples acting on column vectors (``seen ≈ R model + t``).
"""

from __future__ import annotations

import math
from typing import Sequence

from .fit import kabsch
from .mat3 import det3, rows_mv, rows_of
from .quat import quat_to_rows

Vec3 = tuple[float, float, float]
Rows = tuple[Vec3, Vec3, Vec3]


def kabsch_small(model: Sequence[Vec3], seen: Sequence[Vec3]) -> tuple[Rows, Vec3]:
    """Kabsch on a few corresponding points, plain floats: ``(R rows, t)`` with ``seen ≈ R model + t``.

    Horn's quaternion form: the rotation is the eigenvector of the largest eigenvalue of a 4x4
    symmetric matrix built from the cross-covariance ``S``. That eigenvalue is found by Newton's
    method on the characteristic polynomial ``x^4 + c2 x^2 + c1 x + c0`` from an upper bound (the
    QCP method, Theobald 2005), the eigenvector from the adjugate of ``N - x I``. A 3x3 SVD in
    NumPy costs more than all of this; degenerate inputs (collinear points) fall back to NumPy.
    """
    m = len(model)
    ax = ay = az = bx = by = bz = 0.0
    for (px, py, pz), (qx, qy, qz) in zip(model, seen):
        ax += px
        ay += py
        az += pz
        bx += qx
        by += qy
        bz += qz
    ax /= m
    ay /= m
    az /= m
    bx /= m
    by /= m
    bz /= m
    sxx = sxy = sxz = syx = syy = syz = szx = szy = szz = e = 0.0
    for (px, py, pz), (qx, qy, qz) in zip(model, seen):
        px -= ax
        py -= ay
        pz -= az
        qx -= bx
        qy -= by
        qz -= bz
        sxx += px * qx
        sxy += px * qy
        sxz += px * qz
        syx += py * qx
        syy += py * qy
        syz += py * qz
        szx += pz * qx
        szy += pz * qy
        szz += pz * qz
        e += px * px + py * py + pz * pz + qx * qx + qy * qy + qz * qz
    # Horn's N (symmetric, trace 0); its top eigenvector is the quaternion (w, x, y, z)
    n00, n01, n02, n03 = sxx + syy + szz, syz - szy, szx - sxz, sxy - syx
    n11, n12, n13 = sxx - syy - szz, sxy + syx, szx + sxz
    n22, n23 = -sxx + syy - szz, syz + szy
    n33 = -sxx - syy + szz
    c2 = -2.0 * (sxx * sxx + sxy * sxy + sxz * sxz + syx * syx + syy * syy + syz * syz
                 + szx * szx + szy * szy + szz * szz)
    c1 = -8.0 * det3(sxx, sxy, sxz, syx, syy, syz, szx, szy, szz)
    # det(N) by cofactors along the first row
    c0 = (n00 * det3(n11, n12, n13, n12, n22, n23, n13, n23, n33)
          - n01 * det3(n01, n12, n13, n02, n22, n23, n03, n23, n33)
          + n02 * det3(n01, n11, n13, n02, n12, n23, n03, n13, n33)
          - n03 * det3(n01, n11, n12, n02, n12, n22, n03, n13, n23))
    lam = 0.5 * e
    for _ in range(50):
        l2 = lam * lam
        f = (l2 + c2) * l2 + c1 * lam + c0
        df = 4.0 * l2 * lam + 2.0 * c2 * lam + c1
        if df == 0.0:
            break
        step = f / df
        lam -= step
        if abs(step) <= 1e-13 * abs(lam) + 1e-300:
            break
    a00, a11, a22, a33 = n00 - lam, n11 - lam, n22 - lam, n33 - lam
    # adj(N - lam I) = k v v^T: take the column through the largest diagonal cofactor
    d0 = det3(a11, n12, n13, n12, a22, n23, n13, n23, a33)
    d1 = det3(a00, n02, n03, n02, a22, n23, n03, n23, a33)
    d2 = det3(a00, n01, n03, n01, a11, n13, n03, n13, a33)
    d3 = det3(a00, n01, n02, n01, a11, n12, n02, n12, a22)
    big = max(abs(d0), abs(d1), abs(d2), abs(d3))
    scale = e * e * e if e > 0.0 else 0.0
    if not big > 1e-18 * scale:
        r, t = kabsch(model, seen)
        return rows_of(r), tuple(float(v) for v in t)
    if big == abs(d0):
        q = (d0,
             -det3(n01, n12, n13, n02, a22, n23, n03, n23, a33),
             det3(n01, a11, n13, n02, n12, n23, n03, n13, a33),
             -det3(n01, a11, n12, n02, n12, a22, n03, n13, n23))
    elif big == abs(d1):
        q = (-det3(n01, n02, n03, n12, a22, n23, n13, n23, a33),
             d1,
             -det3(a00, n02, n03, n01, n12, n13, n03, n23, a33),
             det3(a00, n02, n03, n01, n12, n13, n02, a22, n23))
    elif big == abs(d2):
        q = (det3(n01, n02, n03, a11, n12, n13, n13, n23, a33),
             -det3(a00, n02, n03, n01, n12, n13, n03, n23, a33),
             d2,
             -det3(a00, n01, n03, n01, a11, n13, n02, n12, n23))
    else:
        q = (-det3(n01, n02, n03, a11, n12, n13, n12, a22, n23),
             det3(a00, n02, n03, n01, n12, n13, n02, a22, n23),
             -det3(a00, n01, n03, n01, a11, n13, n02, n12, n23),
             d3)
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    rows = quat_to_rows((q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm))
    rc = rows_mv(rows, (ax, ay, az))
    return rows, (bx - rc[0], by - rc[1], bz - rc[2])
