"""geom: the small float kernels (exact values, Rodrigues vs scipy, Kabsch on a known transform,
the unrolled Kabsch against the NumPy one, atomic writes that leave the old file on failure)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vrfighter.geom.atomic import backup_copy, write_atomic, write_text_atomic
from vrfighter.geom.fit import fit_plane, fit_residuals, kabsch, pairwise_distances
from vrfighter.geom.fit_unrolled import kabsch_small
from vrfighter.geom.mat3 import IDENTITY, det3, mm, mtm, mtv, mv, rows_mm, rows_mv, rows_of, transpose
from vrfighter.geom.quat import quat_from_matrix, quat_to_matrix
from vrfighter.geom.rotation import axis_angle, nearest_rotation, rotation_angle_deg
from vrfighter.geom.smooth import smoothstep
from vrfighter.geom.vec3 import add, cross, dot, norm, normalize, sub, unit


def _rotations(n: int, seed: int = 0) -> np.ndarray:
    return Rotation.random(n, random_state=seed).as_matrix()


# ---------------------------------------------------------------------------------------------
# vec3

def test_vec3_exact_values():
    a, b = (1.0, 2.0, 3.0), (4.0, -5.0, 6.0)
    assert sub(a, b) == (-3.0, 7.0, -3.0)
    assert add(a, b) == (5.0, -3.0, 9.0)
    assert dot(a, b) == 12.0
    assert cross((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)) == (0.0, 0.0, 1.0)      # right-handed
    assert cross(a, b) == (27.0, 6.0, -13.0)
    assert norm((3.0, 4.0, 12.0)) == 13.0
    assert unit((0.0, 0.0, 2.0)) == (0.0, 0.0, 1.0)
    assert unit((0.0, 0.0, 0.0)) is None


def test_vec3_matches_numpy():
    rng = np.random.default_rng(1)
    for a, b in rng.normal(size=(20, 2, 3)):
        assert np.allclose(cross(a, b), np.cross(a, b), rtol=0, atol=1e-12)
        assert dot(a, b) == pytest.approx(float(np.dot(a, b)), abs=1e-12)
        assert norm(a) == pytest.approx(float(np.linalg.norm(a)), abs=1e-12)


def test_normalize_batches_and_leaves_zero_at_zero():
    v = np.array([[3.0, 0.0, 4.0], [0.0, 0.0, 0.0]])
    out = normalize(v)
    assert np.array_equal(out[0], [0.6, 0.0, 0.8]) and np.array_equal(out[1], [0.0, 0.0, 0.0])
    assert normalize(np.array([[1e-10, 0.0, 0.0]]), 1e-9)[0, 0] == pytest.approx(0.1)


# ---------------------------------------------------------------------------------------------
# mat3

def test_flat_matrices_match_numpy():
    r = _rotations(2, seed=2)
    a, b = tuple(r[0].ravel()), tuple(r[1].ravel())
    v = (0.3, -1.2, 2.0)
    assert np.allclose(mv(a, v), r[0] @ v, atol=1e-15)
    assert np.allclose(mtv(a, v), r[0].T @ v, atol=1e-15)
    assert np.allclose(mm(a, b), (r[0] @ r[1]).ravel(), atol=1e-15)
    assert np.allclose(mtm(a, b), (r[0].T @ r[1]).ravel(), atol=1e-15)
    assert transpose(a) == tuple(r[0].T.ravel())
    assert mm(IDENTITY, a) == a and mv(IDENTITY, v) == v


def test_rows_match_numpy_and_det3():
    r = _rotations(2, seed=3)
    a, b = rows_of(r[0]), rows_of(r[1])
    assert all(type(x) is float for row in a for x in row)
    assert np.allclose(rows_mm(a, b), r[0] @ r[1], atol=1e-15)
    assert np.allclose(rows_mv(a, (1.0, 2.0, 3.0)), r[0] @ [1.0, 2.0, 3.0], atol=1e-15)
    m = np.array([[2.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 4.0]])
    assert det3(*m.ravel()) == 18.0
    assert det3(*r[0].ravel()) == pytest.approx(1.0, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# rotation

def test_axis_angle_exact_quarter_turn():
    r = axis_angle((0.0, 0.0, 1.0), math.pi / 2)
    assert np.allclose(mv(r, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0), atol=1e-15)  # X onto Y about Z
    assert axis_angle((1.0, 0.0, 0.0), 0.0) == IDENTITY


def test_axis_angle_matches_scipy():
    rng = np.random.default_rng(4)
    for _ in range(50):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = float(rng.uniform(-math.pi, math.pi))
        ref = Rotation.from_rotvec(axis * angle).as_matrix()
        assert np.allclose(np.reshape(axis_angle(tuple(axis), angle), (3, 3)), ref, rtol=0, atol=1e-14)


def test_rotation_angle_and_nearest_rotation():
    r = Rotation.from_rotvec([0.0, 0.4, 0.0]).as_matrix()
    assert rotation_angle_deg(r) == pytest.approx(math.degrees(0.4))
    assert rotation_angle_deg(r, r) == pytest.approx(0.0, abs=1e-6)
    noisy = r + 1e-3 * np.random.default_rng(5).normal(size=(3, 3))
    near = nearest_rotation(noisy)
    assert np.allclose(near @ near.T, np.eye(3), atol=1e-12) and np.linalg.det(near) == pytest.approx(1.0)
    assert rotation_angle_deg(near, r) < 0.5


def test_quat_round_trip():
    for m in _rotations(20, seed=6):
        assert np.allclose(quat_to_matrix(quat_from_matrix(m)), m, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# smoothstep

def test_smoothstep_exact_values():
    assert smoothstep(-1.0) == 0.0 and smoothstep(0.0) == 0.0
    assert smoothstep(0.5) == 0.5 and smoothstep(1.0) == 1.0 and smoothstep(2.0) == 1.0
    assert smoothstep(0.25) == 0.15625
    u = np.linspace(0.0, 1.0, 101)
    s = [smoothstep(float(x)) for x in u]
    assert all(b >= a for a, b in zip(s, s[1:]))


# ---------------------------------------------------------------------------------------------
# fits

def test_kabsch_recovers_a_known_transform():
    rng = np.random.default_rng(7)
    model = rng.normal(size=(6, 3))
    r = Rotation.from_rotvec([0.3, -0.8, 1.1]).as_matrix()
    t = np.array([0.5, 1.7, -2.0])
    seen = model @ r.T + t
    r_fit, t_fit = kabsch(model, seen)
    assert np.allclose(r_fit, r, atol=1e-12) and np.allclose(t_fit, t, atol=1e-12)
    assert fit_residuals(model, seen, r_fit, t_fit).max() < 1e-12
    w = np.array([1.0, 2.0, 0.5, 1.0, 3.0, 1.0])
    r_w, t_w = kabsch(model, seen, w)
    assert np.allclose(r_w, r, atol=1e-12) and np.allclose(t_w, t, atol=1e-12)


def test_kabsch_refuses_a_reflection():
    model = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    r, _ = kabsch(model, model * [1.0, 1.0, -1.0])
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_unrolled_kabsch_matches_numpy_kabsch():
    rng = np.random.default_rng(8)
    for r in _rotations(30, seed=9):
        model = rng.normal(scale=0.05, size=(5, 3))
        seen = model @ r.T + rng.normal(size=3) + rng.normal(scale=1e-4, size=(5, 3))
        r1, t1 = kabsch(model, seen)
        r2, t2 = kabsch_small([tuple(p) for p in model], [tuple(p) for p in seen])
        assert np.allclose(r2, r1, atol=1e-9) and np.allclose(t2, t1, atol=1e-9)


def test_unrolled_kabsch_falls_back_on_collinear_points():
    line = [(0.0, 0.0, 0.0), (0.0, 0.1, 0.0), (0.0, 0.2, 0.0)]
    r, t = kabsch_small(line, [(1.0, 1.0, 1.0), (1.0, 1.1, 1.0), (1.0, 1.2, 1.0)])
    assert np.allclose(rows_mv(r, (0.0, 0.1, 0.0)), (0.0, 0.1, 0.0), atol=1e-9)
    assert np.allclose(t, (1.0, 1.0, 1.0), atol=1e-9)


def test_plane_and_distances():
    pts = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [0.0, 3.0, 1.0], [2.0, 3.0, 1.0]])
    c, n, d = fit_plane(pts)
    assert np.allclose(c, [1.0, 1.5, 1.0]) and abs(abs(n[2]) - 1.0) < 1e-12 and np.allclose(d, 0.0)
    dist = pairwise_distances(pts)
    assert dist[0, 3] == pytest.approx(math.sqrt(13.0)) and np.array_equal(np.diag(dist), np.zeros(4))


# ---------------------------------------------------------------------------------------------
# atomic writes

def test_write_atomic_text_and_binary(tmp_path):
    path = tmp_path / "sub" / "a.txt"
    assert write_text_atomic(path, "one\ntwo\n") == path
    assert path.read_bytes() == b"one\ntwo\n"
    write_atomic(path, lambda fh: fh.write(b"\x00\x01"), binary=True)
    assert path.read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in path.parent.iterdir()) == ["a.txt"]


def test_write_atomic_leaves_the_old_file_when_the_write_fails(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("old")

    def half_then_fail(fh):
        fh.write("new, but only ha")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        write_atomic(path, half_then_fail)
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]       # no temporary file behind


def test_write_atomic_leaves_the_old_file_when_the_rename_fails(tmp_path, monkeypatch):
    path = tmp_path / "a.txt"
    path.write_text("old")

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        write_text_atomic(path, "new")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_backup_copy(tmp_path):
    path = tmp_path / "rig.toml"
    assert backup_copy(path) is None
    path.write_text("first")
    bak = backup_copy(path)
    assert bak == tmp_path / "rig.toml.bak" and bak.read_text() == "first"
