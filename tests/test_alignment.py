"""Kovar-Gleicher closed form against a brute-force search over the angle."""

from __future__ import annotations

import numpy as np

from vrfighter.motion.alignment import apply_alignment, kovar_align, rotation_y


def brute_force(target, cloud, w, n=200001):
    """Minimum over a fine angle grid, translation solved exactly for each angle."""
    thetas = np.linspace(-np.pi, np.pi, n)
    c, s = np.cos(thetas)[:, None], np.sin(thetas)[:, None]
    x = c * cloud[:, 0] + s * cloud[:, 2]
    z = -s * cloud[:, 0] + c * cloud[:, 2]
    total = w.sum()
    x0 = ((target[:, 0] - x) * w).sum(1) / total
    z0 = ((target[:, 2] - z) * w).sum(1) / total
    d = (w * ((target[:, 0] - x - x0[:, None]) ** 2 + (target[:, 1] - cloud[:, 1]) ** 2
              + (target[:, 2] - z - z0[:, None]) ** 2)).sum(1)
    best = int(np.argmin(d))
    # refine around the grid minimum
    local = np.linspace(thetas[max(best - 1, 0)], thetas[min(best + 1, n - 1)], 20001)
    c, s = np.cos(local)[:, None], np.sin(local)[:, None]
    x = c * cloud[:, 0] + s * cloud[:, 2]
    z = -s * cloud[:, 0] + c * cloud[:, 2]
    x0 = ((target[:, 0] - x) * w).sum(1) / total
    z0 = ((target[:, 2] - z) * w).sum(1) / total
    d = (w * ((target[:, 0] - x - x0[:, None]) ** 2 + (target[:, 1] - cloud[:, 1]) ** 2
              + (target[:, 2] - z - z0[:, None]) ** 2)).sum(1)
    return local[np.argmin(d)], d.min()


def test_closed_form_equals_brute_force_on_random_clouds():
    rng = np.random.default_rng(7)
    flipped = 0
    for _ in range(40):
        cloud = rng.normal(size=(25, 3))
        theta = rng.uniform(-np.pi, np.pi)
        target = apply_alignment(cloud, theta, *rng.normal(size=2)) + rng.normal(scale=0.05, size=(25, 3))
        w = rng.uniform(0.2, 2.0, size=25)
        fit = kovar_align(target, cloud, w)
        bf_theta, bf_distance = brute_force(target, cloud, w)
        assert abs(fit.distance - bf_distance) < 1e-6
        assert abs(np.angle(np.exp(1j * (fit.theta - bf_theta)))) < 1e-3
        # where arctan of the ratio would land on theta + pi (denominator negative)
        num = np.arctan(np.tan(fit.theta))
        flipped += abs(np.angle(np.exp(1j * (num - fit.theta)))) > 1
        # the reported distance is the distance of the reported transform
        moved = apply_alignment(cloud, fit.theta, fit.x0, fit.z0)
        assert abs((w * ((target - moved) ** 2).sum(1)).sum() - fit.distance) < 1e-9
    assert flipped >= 5  # the set contains the cases the ratio form gets wrong


def test_batched_over_a_database_and_exact_recovery():
    rng = np.random.default_rng(3)
    base = rng.normal(size=(20, 3))
    thetas = rng.uniform(-np.pi, np.pi, 100)
    shifts = rng.normal(size=(100, 2))
    # database poses = base moved by the inverse transform, so aligning recovers it exactly
    clouds = np.stack([(rotation_y(-t) @ (base - [sx, 0, sz]).T).T for t, (sx, sz) in zip(thetas, shifts)])
    fit = kovar_align(base, clouds)
    assert fit.distance.shape == (100,)
    np.testing.assert_allclose(fit.distance, 0.0, atol=1e-18 + 1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (fit.theta - thetas))), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.stack([fit.x0, fit.z0], 1), shifts, atol=1e-12)
