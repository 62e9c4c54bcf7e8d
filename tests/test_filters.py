"""One Euro filters (scalar, point, orientation), prediction, and the float quaternion kernels."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vrfighter.rig.filters import (OneEuro, OneEuroConfig, OneEuroOrientation, OneEuroPoint, predict_orientation,
                         predict_point, smoothing_factor)
from vrfighter.geom.quat import (quat_conj, quat_from_matrix, quat_from_rotvec, quat_mul, quat_slerp,
                          quat_to_matrix, quat_to_rotvec)

DT = 1.0 / 60.0


def test_constant_input_stays_put():
    f = OneEuroPoint(OneEuroConfig(1.0, 0.5, 1.0))
    for k in range(100):
        out = f((1.0, 2.0, 3.0), k * DT)
    assert out == pytest.approx((1.0, 2.0, 3.0))
    assert f.v == pytest.approx((0.0, 0.0, 0.0))


def test_first_order_step_with_beta_zero():
    f = OneEuro(OneEuroConfig(2.0, 0.0, 1.0))
    f(0.0, 0.0)
    y = f(1.0, DT)
    assert y == pytest.approx(smoothing_factor(2.0, DT))
    r = 2 * math.pi * 2.0 * DT
    assert smoothing_factor(2.0, DT) == pytest.approx(r / (r + 1))


def test_ramp_velocity_is_unbiased_and_lag_is_v_times_lag_s():
    v = np.array([0.3, -0.1, 0.05])
    f = OneEuroPoint(OneEuroConfig(2.0, 0.0, 5.0))
    for k in range(600):
        t = k * DT
        out = f(tuple(v * t), t)
    assert np.allclose(f.v, v, rtol=1e-6)
    lag = v * (599 * DT) - np.array(out)
    assert np.allclose(lag, v * f.lag_s, rtol=1e-6)
    assert f.lag_s == pytest.approx(1.0 / (2 * math.pi * 2.0))


def test_beta_cuts_lag_at_speed():
    def lag(beta):
        f = OneEuroPoint(OneEuroConfig(1.0, beta, 5.0))
        for k in range(300):
            out = f((1.0 * k * DT, 0.0, 0.0), k * DT)
        return 299 * DT - out[0]
    assert lag(50.0) < lag(5.0) / 5 < lag(0.0) / 5


def test_noise_reduction_at_rest_matches_first_order_theory():
    rng = np.random.default_rng(1)
    cfg = OneEuroConfig(2.0, 0.0, 1.0)
    f = OneEuro(cfg)
    noise = rng.normal(0.0, 1.0, 20000)
    out = np.array([f(x, k * DT) for k, x in enumerate(noise)])[200:]
    a = smoothing_factor(2.0, DT)
    assert out.std() == pytest.approx(math.sqrt(a / (2 - a)), rel=0.05)


def test_repeated_time_stamp_is_ignored_and_disabled_passes_through():
    f = OneEuroPoint()
    f((0.0, 0.0, 0.0), 1.0)
    first = f((1.0, 0.0, 0.0), 1.1)
    assert f((5.0, 5.0, 5.0), 1.1) == first
    assert f((5.0, 5.0, 5.0), 1.05) == first
    g = OneEuroPoint(OneEuroConfig(enabled=False))
    g((0.0, 0.0, 0.0), 0.0)
    assert g((1.0, 2.0, 3.0), 0.1) == (1.0, 2.0, 3.0)
    assert g.v[0] > 0.0


def test_scalar_and_point_agree_on_one_axis():
    cfg = OneEuroConfig(1.5, 2.0, 3.0)
    s, p = OneEuro(cfg), OneEuroPoint(cfg)
    rng = np.random.default_rng(2)
    xs = np.cumsum(rng.normal(0, 0.01, 500))
    for k, x in enumerate(xs):
        a = s(float(x), k * DT)
        b = p((float(x), 0.0, 0.0), k * DT)[0]
        assert a == pytest.approx(b, abs=1e-12)


def test_orientation_filter_estimates_angular_velocity_and_prediction_catches_up():
    w = np.array([0.0, 1.2, 0.3])       # rad/s, room frame
    f = OneEuroOrientation(OneEuroConfig(5.0, 5.0, 5.0))
    for k in range(240):
        q_true = quat_from_rotvec(tuple(w * k * DT))
        q = f(q_true, k * DT)
    assert np.allclose(f.w, w, rtol=1e-3, atol=1e-6)
    lag_deg = math.degrees(np.linalg.norm(quat_to_rotvec(quat_mul(q_true, quat_conj(q)))))
    assert 0.0 < lag_deg < 5.0
    ahead = predict_orientation(q_true, f.w, 0.05)
    expected = quat_from_rotvec(tuple(w * (239 * DT + 0.05)))
    assert abs(sum(a * b for a, b in zip(ahead, expected))) == pytest.approx(1.0, abs=1e-9)


def test_orientation_filter_handles_sign_flips():
    f = OneEuroOrientation(OneEuroConfig(5.0, 5.0, 5.0))
    q = quat_from_rotvec((0.0, 0.5, 0.0))
    for k in range(20):
        sample = q if k % 2 else tuple(-c for c in q)
        out = f(sample, k * DT)
    assert abs(sum(a * b for a, b in zip(out, q))) == pytest.approx(1.0, abs=1e-9)
    assert np.allclose(f.w, 0.0, atol=1e-9)


def test_predict_point():
    assert predict_point((1.0, 2.0, 3.0), (0.5, 0.0, -1.0), 0.02) == pytest.approx((1.01, 2.0, 2.98))


@pytest.mark.parametrize("kwargs", [dict(min_cutoff_hz=0.0), dict(d_cutoff_hz=-1.0), dict(beta=-0.1),
                                    dict(beta=float("nan"))])
def test_bad_config_is_an_error(kwargs):
    with pytest.raises(ValueError):
        OneEuroConfig(**kwargs)


def test_quaternion_kernels_match_scipy():
    for seed in range(200):
        rot = Rotation.random(random_state=seed)
        m = rot.as_matrix()
        q = quat_from_matrix(m)
        assert q[0] >= 0.0
        x, y, z, w = rot.as_quat()
        assert np.allclose(np.abs(q), np.abs([w, x, y, z]), atol=1e-12)
        assert np.allclose(quat_to_matrix(q), m, atol=1e-12)
        assert np.allclose(quat_to_rotvec(q), Rotation.from_matrix(m).as_rotvec(), atol=1e-9)
        assert np.allclose(quat_to_matrix(quat_from_rotvec(rot.as_rotvec())), m, atol=1e-12)
        other = Rotation.random(random_state=seed + 1000)
        prod = quat_mul(q, quat_from_matrix(other.as_matrix()))
        assert np.allclose(quat_to_matrix(prod), m @ other.as_matrix(), atol=1e-12)
        half = quat_slerp(q, quat_from_matrix(other.as_matrix()), 0.5)
        rel = Rotation.from_matrix(m).inv() * other
        expected = Rotation.from_matrix(m) * Rotation.from_rotvec(rel.as_rotvec() / 2)
        assert np.allclose(quat_to_matrix(half), expected.as_matrix(), atol=1e-9)
