"""Mirrored clips (issue 20): the mirror of every strike, left and right swapped."""

from __future__ import annotations

import numpy as np
import pytest

from vrfighter.motion.clustering import POSE_POINTS, cloud, reference_layout
from vrfighter.motion.database import Database, build_database
from vrfighter.motion.mirep import MIClip, canonical_targets
from vrfighter.motion.mirror import (mirror_box, mirror_features, mirror_frames, mirror_mi, mirror_points,
                                     mirror_vectors, mirrored_kind, point_swap)
from vrfighter.motion.strikes import HIT_POINT, KINDS

_FIELDS = ("root", "pelvis", "chest", "spine", "neck", "clavicle", "limb_n", "swivel", "hand", "foot", "toe",
           "head_top")


@pytest.fixture(scope="module")
def db(mocap_dir) -> Database:
    return build_database(mocap_dir)


def _original(db: Database, clip):
    return db.clips[clip.mirror_of]


def test_every_clip_has_its_mirror_after_the_captured_ones(db):
    n_clips = len(db.clips) // 2
    assert db.has_mirrors and db.n_mirrored == n_clips and len(db.clips) == 2 * n_clips
    for c in db.clips[n_clips:]:
        o = _original(db, c)
        assert c.mirrored and not o.mirrored and o.index == c.index - n_clips
        assert c.kind == mirrored_kind(o.kind) and c.side != o.side and c.limb == o.limb
        assert c.actor == o.actor and c.take == o.take and (c.start, c.hit_frame, c.stop) == (o.start, o.hit_frame, o.stop)
        assert c.name.endswith("~mirror") and f":{c.kind}@" in c.name
        assert (db.pose_clip[c.poses] == c.index).all() and (db.pose_actor[c.poses] == c.actor).all()
        np.testing.assert_array_equal(db.pose_frame[c.poses], db.pose_frame[o.poses])
        np.testing.assert_array_equal(db.pose_before_hit[c.poses], db.pose_before_hit[o.poses])


def test_a_mirrored_clips_hit_trajectory_is_the_mirror_of_the_originals(db):
    """X (the fighter's left) negated in the start root frame; the box is the trajectory's box
    and the mirror of the original's; the root path mirrored too."""
    for c in db.clips[len(db.clips) // 2::5]:
        o = _original(db, c)
        np.testing.assert_allclose(c.trajectory[:, 0], -o.trajectory[:, 0], atol=1e-12)
        np.testing.assert_allclose(c.trajectory[:, 1:], o.trajectory[:, 1:], atol=1e-12)
        np.testing.assert_allclose(c.box, [c.trajectory.min(0), c.trajectory.max(0)], atol=1e-12)
        np.testing.assert_allclose(c.box, mirror_box(o.box), atol=1e-12)
        np.testing.assert_allclose(c.root_position, o.root_position * [-1, 1, 1], atol=1e-12)
        np.testing.assert_allclose(c.root_yaw, -o.root_yaw, atol=1e-12)
        np.testing.assert_allclose(c.axes.T @ c.axes, np.eye(3), atol=1e-9)
        assert np.linalg.det(c.axes) == pytest.approx(1.0)


def test_the_mirrored_representation_replays_the_mirrored_strike(db):
    """Decoded onto a left/right symmetric body, the mirrored clip's hit point in its start root
    frame (recomputed from the decoded pelvis) is the original's, X negated; every pose cloud is
    the original's with left and right swapped and X negated."""
    body = reference_layout()
    swap = point_swap()
    for c in db.clips_of("right_kick")[-3:] + db.clips_of("left_punch")[-3:]:
        assert c.mirrored
        o = _original(db, c)
        world_o, origins_o, axes_o = cloud(body, o.mi)
        world_m, origins_m, axes_m = cloud(body, c.mi)
        hit = POSE_POINTS.index(HIT_POINT[c.kind])
        hit_o = POSE_POINTS.index(HIT_POINT[o.kind])
        traj_o = (world_o[:, hit_o] - origins_o[0]) @ axes_o[0]
        traj_m = (world_m[:, hit] - origins_m[0]) @ axes_m[0]
        np.testing.assert_allclose(traj_m, mirror_vectors(traj_o), atol=1e-6)
        local_o = np.einsum("fba,fpb->fpa", axes_o, world_o - origins_o[:, None])
        local_m = np.einsum("fba,fpb->fpa", axes_m, world_m - origins_m[:, None])
        np.testing.assert_allclose(local_m, mirror_points(local_o, swap), atol=1e-6)
        # the database's mirrored rows are the mirrored clouds of the original rows
        np.testing.assert_allclose(db.pose_points[c.poses], mirror_points(db.pose_points[o.poses]), atol=1e-6)
        np.testing.assert_allclose(db.pose_features[c.poses], mirror_features(db.pose_features[o.poses]), atol=1e-6)
        # and on the actor's own body, up to its left/right differences (a few cm at most)
        actor = db.actors[c.actor]
        full = canonical_targets(actor.layout, c.mi)[actor.layout.points[c.hit_point]]
        assert np.abs((full - c.origin) @ c.axes - c.trajectory).max() < 0.05


def test_mirroring_twice_is_the_identity(db):
    rng = np.random.default_rng(3)
    for o in db.clips[:: 17]:
        twice = mirror_mi(mirror_mi(o.mi))
        for k in _FIELDS:
            np.testing.assert_allclose(getattr(twice, k), getattr(o.mi, k), atol=1e-12, err_msg=k)
        np.testing.assert_allclose(mirror_box(mirror_box(o.box)), o.box)
        np.testing.assert_allclose(mirror_frames(mirror_frames(o.axes)), o.axes, atol=1e-12)
    points = rng.normal(size=(5, len(POSE_POINTS), 3))
    np.testing.assert_allclose(mirror_points(mirror_points(points)), points)
    feats = rng.normal(size=(4, 3 * len(POSE_POINTS))).astype(np.float32)
    np.testing.assert_allclose(mirror_features(mirror_features(feats)), feats)
    assert all(mirrored_kind(mirrored_kind(k)) == k for k in KINDS)
    with pytest.raises(ValueError):
        mirrored_kind("uppercut")
    assert isinstance(mirror_mi(db.clips[0].mi), MIClip)


def test_hdm05_left_kicks_give_right_kicks_of_five_more_actors(db):
    def kickers(database, kind):
        return {database.actors[c.actor].name for c in database.clips if c.kind == kind}

    captured = db.without_mirrors()
    hdm = {a.name for a in db.actors if a.name.startswith("hdm05:")}
    assert len(hdm) == 5 and hdm <= kickers(captured, "left_kick")
    assert not hdm & kickers(captured, "right_kick")
    assert kickers(db, "right_kick") - kickers(captured, "right_kick") == hdm
    assert len(kickers(db, "right_kick")) == len(kickers(captured, "right_kick")) + 5


def test_the_mirror_clustering_is_the_captured_ones_twice(db):
    base, c = db.base_clustering, db.clustering
    n = db.n_poses // 2
    assert c.k == 2 * base.k and c.n_poses == db.n_poses
    np.testing.assert_array_equal(c.labels[n:], base.labels + base.k)
    np.testing.assert_allclose(c.centroids[base.k:], mirror_features(base.centroids), atol=1e-6)
    assert sorted(np.concatenate([c.members(i) for i in range(c.k)]).tolist()) == list(range(db.n_poses))
    valid = c.links[n:] >= 0
    np.testing.assert_array_equal(np.where(valid, c.links[n:] - n, -1), base.links)


def test_the_mirrors_can_be_turned_off(db, mocap_dir):
    captured = db.without_mirrors()
    assert not captured.has_mirrors and captured.n_mirrored == 0 and not captured.config.mirror
    assert len(captured.clips) == len(db.clips) // 2 and captured.n_poses == db.n_poses // 2
    assert captured.clustering is db.base_clustering and captured.without_mirrors() is captured
    info, plain = db.info(), captured.info()
    assert info["mirrored_clips"] == len(captured.clips) and plain["mirrored_clips"] == 0
    assert info["clips"] == 2 * plain["clips"]
    off = build_database(mocap_dir, takes=["hdm05/asf_amc/HDM_bk_kickLFront1Reps_010_120.amc"], mirror=False)
    on = build_database(mocap_dir, takes=["hdm05/asf_amc/HDM_bk_kickLFront1Reps_010_120.amc"])
    assert off.n_mirrored == 0 and {c.kind for c in off.clips} == {"left_kick"}
    assert on.n_mirrored == len(off.clips) and {c.kind for c in on.clips} == {"left_kick", "right_kick"}
    np.testing.assert_array_equal(on.without_mirrors().pose_points, off.pose_points)
