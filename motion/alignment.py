"""Kovar-Gleicher point-cloud alignment: the rotation about the vertical and floor translation
that best fit one pose onto another, in closed form (Kovar & Gleicher 2002).

For point clouds ``p_i`` and ``p'_i`` (world, metres, Y up) with weights ``w_i``, the transform
``T(p') = R_y(theta) p' + (x0, 0, z0)`` with ``R_y(theta) = [[c, 0, s], [0, 1, 0], [-s, 0, c]]``
minimising ``D = sum_i w_i |p_i - T p'_i|^2`` is

    theta = atan2(sum w (x z' - x' z) - (X Z' - X' Z) / W,  sum w (x x' + z z') - (X X' + Z Z') / W)
    x0 = (X - X' cos(theta) - Z' sin(theta)) / W,   z0 = (Z + X' sin(theta) - Z' cos(theta)) / W

with ``W = sum w`` and ``X = sum w x`` etc. ``atan2`` (never ``arctan`` of the ratio, which picks
the worst alignment, theta + pi, about half of the time). The minimum itself is closed form too:
``D = sum w (y - y')^2 + Var(xz) + Var'(xz) - 2 sqrt(S_c^2 + S_s^2)``.
Everything is batched over leading axes of the second cloud (the database).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Alignment:
    """Best fit of clouds ``p'`` onto ``p``: ``theta`` (rad), ``x0``, ``z0`` (m) and the weighted
    squared distance ``distance`` (m^2) after alignment; arrays over the batch."""

    theta: np.ndarray
    x0: np.ndarray
    z0: np.ndarray
    distance: np.ndarray


def kovar_align(target: np.ndarray, clouds: np.ndarray, weights: np.ndarray | None = None) -> Alignment:
    """Align every cloud of ``clouds (..., P, 3)`` onto ``target (P, 3)`` (or ``(..., P, 3)``).

    ``weights (P,)`` default to 1. Returns an :class:`Alignment` with the batch shape ``...``.
    """
    target = np.asarray(target, dtype=np.float64)
    clouds = np.asarray(clouds, dtype=np.float64)
    w = np.ones(clouds.shape[-2]) if weights is None else np.asarray(weights, dtype=np.float64)
    total = w.sum()
    x, y, z = target[..., 0], target[..., 1], target[..., 2]
    xp, yp, zp = clouds[..., 0], clouds[..., 1], clouds[..., 2]
    sx, sz = (w * x).sum(-1), (w * z).sum(-1)
    sxp, szp = (w * xp).sum(-1), (w * zp).sum(-1)
    s_sin = (w * (x * zp - xp * z)).sum(-1) - (sx * szp - sxp * sz) / total
    s_cos = (w * (x * xp + z * zp)).sum(-1) - (sx * sxp + sz * szp) / total
    theta = np.arctan2(s_sin, s_cos)
    c, s = np.cos(theta), np.sin(theta)
    x0 = (sx - sxp * c - szp * s) / total
    z0 = (sz + sxp * s - szp * c) / total
    spread = (w * (x * x + z * z)).sum(-1) - (sx * sx + sz * sz) / total
    spread_p = (w * (xp * xp + zp * zp)).sum(-1) - (sxp * sxp + szp * szp) / total
    distance = (w * (y - yp) ** 2).sum(-1) + spread + spread_p - 2 * np.hypot(s_sin, s_cos)
    return Alignment(theta, x0, z0, np.maximum(distance, 0.0))


def rotation_y(theta: np.ndarray) -> np.ndarray:
    """``R_y(theta)`` matrices ``(..., 3, 3)`` of the convention above."""
    c, s = np.cos(theta), np.sin(theta)
    out = np.zeros(np.shape(theta) + (3, 3))
    out[..., 0, 0], out[..., 0, 2] = c, s
    out[..., 1, 1] = 1.0
    out[..., 2, 0], out[..., 2, 2] = -s, c
    return out


def apply_alignment(points: np.ndarray, theta, x0, z0) -> np.ndarray:
    """``R_y(theta) p + (x0, 0, z0)`` for points ``(..., 3)`` (theta, x0, z0 broadcast)."""
    points = np.asarray(points, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    return np.stack([c * x + s * z + x0, y + 0 * x0, -s * x + c * z + z0], axis=-1)
