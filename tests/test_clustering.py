"""k-means, similar-pose links and the pose features of motion.clustering."""

from __future__ import annotations

import numpy as np
import pytest

from vrfighter.motion.clustering import (POSE_POINTS, Clustering, cluster_poses, default_k, facing, kmeans,
                               pose_features, pose_points, reference_layout, root_frames, similar_poses,
                               yaw_of)
from vrfighter.motion.io import load_motion
from vrfighter.motion.mirep import encode, layout_of


def blobs(n_per: int, centres: np.ndarray, spread: float, seed: int = 1):
    rng = np.random.default_rng(seed)
    x = np.concatenate([c + spread * rng.standard_normal((n_per, centres.shape[1])) for c in centres])
    truth = np.repeat(np.arange(len(centres)), n_per)
    return x.astype(np.float32), truth


def test_default_k_follows_the_papers_ratio():
    assert default_k(1400) == 100
    assert default_k(1) == 1 and default_k(5) == 1
    assert default_k(30) == 2
    assert default_k(100_000) == round(100_000 / 14)


def test_kmeans_recovers_separated_clusters_and_converges():
    centres = np.random.default_rng(0).uniform(-10, 10, (6, 9))
    x, truth = blobs(80, centres, 0.3)
    result = kmeans(x, 6, seed=3)
    assert result.converged and result.iterations < 50
    # each found cluster is exactly one true cluster (up to relabelling)
    pairs = {(int(a), int(b)) for a, b in zip(result.labels, truth)}
    assert len(pairs) == 6
    np.testing.assert_allclose(np.sort(result.centroids[:, 0]), np.sort(centres[:, 0]), atol=0.15)
    inertia = ((x - result.centroids[result.labels]) ** 2).sum()
    assert result.inertia == pytest.approx(inertia, rel=1e-4)


def test_kmeans_is_deterministic_for_a_seed():
    x, _ = blobs(50, np.random.default_rng(4).normal(size=(5, 4)) * 3, 1.0)
    a, b = kmeans(x, 7, seed=11), kmeans(x, 7, seed=11)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.centroids, b.centroids)


def test_kmeans_every_row_is_at_its_nearest_centroid():
    x = np.random.default_rng(5).normal(size=(600, 12)).astype(np.float32)
    result = kmeans(x, 40, seed=0, max_iter=300)
    d = ((x[:, None] - result.centroids[None]) ** 2).sum(-1)
    assert result.converged
    np.testing.assert_array_equal(result.labels, d.argmin(1))


def test_kmeans_with_duplicates_and_k_above_the_row_count():
    x = np.repeat(np.array([[0.0, 0], [1, 1], [5, 5]], dtype=np.float32), 10, axis=0)
    result = kmeans(x, 8, seed=0)
    assert len(result.centroids) == 8 and np.isfinite(result.centroids).all()
    assert result.inertia == pytest.approx(0.0, abs=1e-6)
    small = kmeans(x[:3], 10)
    assert len(small.centroids) == 3
    with pytest.raises(ValueError):
        kmeans(np.zeros((0, 3)), 2)


def test_similar_poses_match_brute_force_and_skip_the_own_group():
    rng = np.random.default_rng(7)
    x = rng.normal(size=(300, 6)).astype(np.float32)
    groups = rng.integers(0, 20, 300)
    index, dist = similar_poses(x, 5, groups)
    full = np.linalg.norm(x[:, None] - x[None], axis=-1)
    full[groups[:, None] == groups[None]] = np.inf
    expected = np.sort(full, axis=1)[:, :5]
    np.testing.assert_allclose(dist, expected, rtol=1e-4, atol=1e-4)
    assert not np.any(groups[index] == groups[:, None])
    assert np.all(np.diff(dist, axis=1) >= 0)
    # no groups: only the row itself is excluded
    index, _ = similar_poses(x, 3)
    assert not np.any(index == np.arange(300)[:, None])


def test_similar_poses_with_too_few_candidates_pad_with_minus_one():
    x = np.arange(8, dtype=np.float32).reshape(4, 2)
    index, dist = similar_poses(x, 6, np.array([0, 0, 1, 1]))
    assert (index[:, 2:] == -1).all() and np.isinf(dist[:, 2:]).all()
    assert set(index[0, :2].tolist()) == {2, 3}


def test_cluster_poses_members_partition_and_nearest():
    x, _ = blobs(40, np.random.default_rng(2).normal(size=(10, 5)) * 4, 0.5)
    c = cluster_poses(x, groups=np.arange(len(x)) // 8)
    assert isinstance(c, Clustering) and c.k == default_k(len(x)) and c.n_poses == len(x)
    members = np.concatenate([c.members(i) for i in range(c.k)])
    assert sorted(members.tolist()) == list(range(len(x)))
    assert all((c.labels[c.members(i)] == i).all() for i in range(c.k))
    assert c.sizes().sum() == len(x)
    assert c.nearest(c.centroids[3]) == 3
    np.testing.assert_array_equal(c.nearest(x), c.labels)
    assert c.links.shape == (len(x), 8)


# ----------------------------------------------------------------------------- pose features

def yaw_matrix(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def test_root_frames_are_right_handed_and_face_along_z():
    frames = np.stack([yaw_matrix(t) for t in (0.0, 0.5, -2.0)])
    origins, axes = root_frames(np.array([[1.0, 0.9, 2.0]] * 3), frames)
    np.testing.assert_allclose(origins[:, 1], 0.0)
    np.testing.assert_allclose(np.linalg.det(axes), 1.0)
    np.testing.assert_allclose(axes[:, :, 1], [[0, 1, 0]] * 3, atol=1e-12)
    np.testing.assert_allclose(yaw_of(facing(frames)), [0.0, 0.5, -2.0], atol=1e-12)
    # X is the body's left: the pelvis frame's X axis, made horizontal
    np.testing.assert_allclose(axes[:, :, 0], frames[:, :, 0], atol=1e-12)


def test_facing_is_defined_when_the_pelvis_tilts_far_forward():
    tilt = np.array([[1.0, 0, 0], [0, 0.05, -1], [0, 1, 0.05]])  # Z axis almost straight up
    f = facing(tilt[None])
    assert np.isfinite(f).all() and abs(np.linalg.norm(f) - 1) < 1e-9 and f[0, 2] > 0.9


@pytest.fixture(scope="module")
def clip_135_04(mocap_dir):
    motion = load_motion(mocap_dir / "cmu-mocap/bvh/135_04.bvh")
    return encode(motion, layout_of(motion.skeleton)).frames(slice(300, 420))


def test_features_ignore_heading_and_floor_position(clip_135_04):
    clip = clip_135_04
    base = pose_features(clip)
    assert base.shape == (clip.n_frames, 3 * len(POSE_POINTS)) and base.dtype == np.float32
    r = yaw_matrix(1.1)
    moved = clip.frames(slice(None))
    moved.pelvis = r @ clip.pelvis
    moved.root = clip.root @ r.T + np.array([0.7, 0.0, -2.0])
    np.testing.assert_allclose(pose_features(moved), base, atol=2e-5)
    # but a pose raised off the floor is a different pose
    raised = clip.frames(slice(None))
    raised.root = clip.root + np.array([0.0, 0.2, 0.0])
    assert np.abs(pose_features(raised) - base).max() > 0.1


def test_features_compare_the_same_capture_across_file_formats(mocap_dir):
    """The BVH and the ASF/AMC of one CMU take are different skeletons (other joints and rest
    poses) of one performer: on the reference body their features agree to millimetres."""
    bvh = load_motion(mocap_dir / "cmu-mocap/bvh/135_07.bvh")
    amc = load_motion(mocap_dir / "cmu-mocap/asf_amc/135_07.amc")
    a = pose_features(encode(bvh, layout_of(bvh.skeleton)).frames(slice(0, 400, 10)))
    b = pose_features(encode(amc, layout_of(amc.skeleton)).frames(slice(0, 400, 10)))
    assert np.abs(a - b).max() < 0.01


def test_pose_points_on_the_reference_stand_on_the_floor(clip_135_04):
    points = pose_points(reference_layout(), clip_135_04)
    pelvis = points[:, POSE_POINTS.index("pelvis")]
    np.testing.assert_allclose(pelvis[:, [0, 2]], 0.0, atol=1e-9)
    assert 0.6 < np.median(pelvis[:, 1]) < 1.1
    assert reference_layout().skeleton.name == "reference"
