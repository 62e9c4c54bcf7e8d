"""The motion database built from the real takes: actors, clips, trajectories, poses, clusters."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from vrfighter.motion.clustering import POSE_POINTS, default_k, pose_features
from vrfighter.motion.database import (Database, TakeFile, actor_label, build_database, discover_takes, pose_stride,
                             skeleton_signature)
from vrfighter.motion.fk import forward_kinematics
from vrfighter.motion.io import load_motion
from vrfighter.motion.mirep import PoseDecoder, canonical_targets
from vrfighter.motion.retarget import floor_height
from vrfighter.motion.strikes import HIT_POINT, KINDS

EXPECTED_ACTORS = {"cmu:13", "cmu:135", "hdm05:HDM_bd", "hdm05:HDM_bk", "hdm05:HDM_dg", "hdm05:HDM_mm",
                   "hdm05:HDM_tr", "assimp:Boxing_Toes", "bandai:dataset-1"}


@pytest.fixture(scope="module")
def db(mocap_dir) -> Database:
    return build_database(mocap_dir)


def test_enough_clips_of_every_kind_from_nine_skeletons(db):
    """Issue 4: at least 90 strike clips from at least 9 distinct skeletons, all four kinds."""
    assert len(db.clips) >= 90
    assert len({a.signature for a in db.actors}) >= 9
    assert {a.name for a in db.actors} >= EXPECTED_ACTORS
    counts = db.kind_counts()
    assert set(counts) == set(KINDS) and all(counts[k] > 0 for k in KINDS)
    per_actor = defaultdict(int)
    for c in db.clips:
        per_actor[db.actors[c.actor].name] += 1
    assert all(per_actor[name] > 0 for name in EXPECTED_ACTORS)
    assert db.skipped == []


def test_each_capture_is_used_once(db, mocap_dir):
    takes = [t.take for t in db.clips]
    assert not any(t.startswith("cmu-mocap/asf_amc/") and t.endswith(".amc") for t in takes)
    assert any(t.startswith("cmu-mocap/bvh/") for t in takes)
    left_out = dict(db.left_out)
    assert "cmu-mocap/asf_amc/135_04.amc" in left_out
    assert not any(rel.startswith("hdm05/") for rel in left_out)  # HDM05 exists as AMC only
    assert len(db.take_data) == 45


def test_actors_are_distinct_skeletons_with_their_measurements(db):
    by_name = {a.name: a for a in db.actors}
    assert len({a.signature for a in db.actors}) == len(db.actors)
    # README: HDM05 bk femur+tibia 0.921 / 0.931 m, mm 0.789 / 0.787 m; CMU 135 0.830 / 0.845 m
    assert by_name["hdm05:HDM_bk"].morphology.left_leg == pytest.approx(0.921, abs=0.003)
    assert by_name["hdm05:HDM_mm"].morphology.right_leg == pytest.approx(0.787, abs=0.003)
    assert by_name["cmu:135"].morphology.left_leg == pytest.approx(0.830, abs=0.003)
    assert len(by_name["cmu:135"].takes) == 10 and len(by_name["bandai:dataset-1"].takes) == 3
    for a in db.actors:
        assert 1.4 < a.height_m < 1.95
        assert a.chain_lengths["right_wrist"] > a.morphology.arm
        # the actor as a character: canonical topology, the same segment lengths
        assert a.character_layout.skeleton.names[0] == "Hips"
        assert a.character.segments["thigh"] == pytest.approx(a.morphology.thigh)
    # Bandai's rest pose lies along +X: its frames are aligned on a standing frame of its first take
    assert by_name["bandai:dataset-1"].reference_key != "rest"
    assert by_name["cmu:13"].reference_key == "rest"


def test_actor_labels():
    assert actor_label("135", ["cmu-mocap/asf_amc/135_02.amc"]) == "cmu:135"
    assert actor_label("135_02", ["cmu-mocap/bvh/135_02.bvh", "cmu-mocap/bvh/135_04.bvh"]) == "cmu:135"
    assert actor_label("Boxing_Toes", ["assimp-boxing-toes/Boxing_Toes.bvh"]) == "assimp:Boxing_Toes"
    assert actor_label("x_1", ["x_1.bvh"]) == "x_1"


def test_clip_fields_are_consistent(db):
    names = [c.name for c in db.clips]
    assert len(set(names)) == len(names)
    for i, c in enumerate(db.clips):
        assert c.index == i and c.kind in KINDS and c.hit_point == HIT_POINT[c.kind]
        assert 0 <= c.start <= c.hit_frame < c.stop
        n = c.n_frames
        assert c.mi.n_frames == n and c.trajectory.shape == (n, 3)
        assert c.root_position.shape == (n, 3) and c.root_yaw.shape == (n,)
        # the start root frame is the clip's own root frame at its first frame
        np.testing.assert_allclose(c.root_position[0], 0.0, atol=1e-9)
        assert abs(c.root_yaw[0]) < 1e-9
        np.testing.assert_allclose(c.root_position[:, 1], 0.0, atol=1e-9)
        np.testing.assert_allclose(c.axes.T @ c.axes, np.eye(3), atol=1e-9)
        assert c.origin[1] == 0.0
        # the box is the trajectory's axis-aligned bounding box
        np.testing.assert_allclose(c.box, [c.trajectory.min(0), c.trajectory.max(0)])
        np.testing.assert_array_equal(c.hit_position, c.trajectory[c.hit_index])
        assert c.fps in (30.0, 100.0, 120.0) and c.source in ("auto", "annotation")
        assert c.strike().kind == c.kind


def test_trajectories_are_the_captured_hit_point_in_the_start_root_frame(db, mocap_dir):
    """Recompute the hit point of several clips from the take file (forward kinematics, the take's
    floor) and the start root frame from the pelvis: the stored trajectory is that, exactly."""
    checked = 0
    for take in ("cmu-mocap/bvh/135_04.bvh", "hdm05/asf_amc/HDM_bk_kickLFront1Reps_010_120.amc",
                 "assimp-boxing-toes/Boxing_Toes.bvh"):
        clips = [c for c in db.clips if c.take == take and not c.mirrored]
        assert clips, take
        actor = db.actors[clips[0].actor]
        motion = load_motion(mocap_dir / take)
        positions, rotations = forward_kinematics(motion)
        floor = floor_height(positions, actor.layout)
        pelvis = actor.body_map["pelvis"]
        for c in clips:
            hit = positions[c.start:c.stop, actor.body_map[c.hit_point]] - [0, floor, 0]
            # root frame from the capture: pelvis on the floor, facing = anatomical pelvis Z, horizontal
            frame = rotations[c.start, pelvis] @ actor.layout.a_pelvis
            origin = positions[c.start, pelvis] * [1, 0, 1]
            z = frame[:, 2] * [1, 0, 1]
            z_from_x = np.array([-frame[2, 0], 0.0, frame[0, 0]])
            z = z / np.linalg.norm(z) + z_from_x / np.linalg.norm(z_from_x)
            z /= np.linalg.norm(z)
            axes = np.stack([np.cross([0, 1, 0], z), [0, 1, 0], z], axis=1)
            np.testing.assert_allclose((hit - origin) @ axes, c.trajectory, atol=1e-6)
            checked += 1
    assert checked >= 5


def test_hit_points_are_where_strikes_land(db):
    punches = [c for c in db.clips if c.limb == "punch"]
    kicks = [c for c in db.clips if c.limb == "kick"]
    # fists at the hit: in front of the pelvis (along the strike, not necessarily the pelvis' facing)
    # and between chest and above-head height; kicked feet well above the floor
    reach = np.array([np.hypot(c.hit_position[0] - c.root_position[c.hit_index, 0],
                               c.hit_position[2] - c.root_position[c.hit_index, 2]) for c in punches])
    height = np.array([c.hit_position[1] for c in punches])
    assert np.median(reach) > 0.35 and np.mean((height > 0.7) & (height < 2.1)) > 0.95
    assert np.median([c.hit_position[1] for c in kicks]) > 0.6
    # the floor is at y = 0 in every clip: the supporting foot stays near it
    for c in db.clips[::7]:
        ankles = [db.pose_points[c.poses][:, POSE_POINTS.index(f"{s}_ankle"), 1] for s in ("left", "right")]
        assert min(a.min() for a in ankles) < 0.2


def test_pose_rows_match_the_clips(db):
    n = db.n_poses
    assert db.pose_points.shape == (n, len(POSE_POINTS), 3) and db.pose_points.dtype == np.float32
    assert db.pose_features.shape == (n, 3 * len(POSE_POINTS)) and np.isfinite(db.pose_features).all()
    covered = np.zeros(n, dtype=bool)
    for c in db.clips:
        rows = np.arange(n)[c.poses]
        assert len(rows) > 0 and not covered[rows].any()
        covered[rows] = True
        assert (db.pose_clip[rows] == c.index).all() and (db.pose_actor[rows] == c.actor).all()
        frames = db.pose_frame[rows]
        assert frames[0] == 0 and (np.diff(frames) > 0).all() and frames[-1] < c.n_frames
        np.testing.assert_array_equal(db.pose_before_hit[rows], frames <= c.hit_index)
        # about 30 poses per second of clip: every 4th frame at 120 fps, 3rd at 100, each at 30
        stride = pose_stride(c.fps, db.config.pose_rate)
        assert stride == {120.0: 4, 100.0: 3, 30.0: 1}[c.fps]
        np.testing.assert_array_equal(frames, np.arange(0, c.n_frames, stride))
    assert covered.all()
    # each pose cloud is the pose in its own root frame: pelvis right above the origin
    np.testing.assert_allclose(db.pose_points[:, 0, [0, 2]], 0.0, atol=1e-5)


def test_pose_points_are_what_the_search_decodes_for_the_actor(db):
    """The current pose "retargeted to an actor" is a decode onto ``actor.layout``: for a pose of
    the database it gives back exactly the stored cloud and features."""
    c = db.clips_of("right_punch")[3]
    actor = db.actors[c.actor]
    row = c.poses.start + 2
    frame = int(db.pose_frame[row])
    decoded = PoseDecoder(actor.layout).positions(c.mi, frame)
    world = np.array([decoded[actor.layout.points[p]] for p in POSE_POINTS])
    axes_origin = c.mi.frames(slice(frame, frame + 1))
    from vrfighter.motion.clustering import cloud
    _, origins, axes = cloud(actor.layout, axes_origin)
    np.testing.assert_allclose((world - origins[0]) @ axes[0], db.pose_points[row], atol=1e-5)
    np.testing.assert_allclose(pose_features(axes_origin)[0], db.pose_features[row], atol=1e-5)
    np.testing.assert_allclose(db.features_of(axes_origin)[0], db.pose_features[row], atol=1e-5)
    full = canonical_targets(actor.layout, c.mi)[actor.layout.points[c.hit_point]]
    np.testing.assert_allclose((full - c.origin) @ c.axes, c.trajectory, atol=1e-9)


def test_clustering_of_all_poses(db):
    c = db.clustering
    # the captured poses clustered with the default k, then mirrored (tests/test_mirror.py)
    assert c.k == 2 * default_k(db.n_poses // 2) and c.n_poses == db.n_poses and c.converged
    assert sorted(np.concatenate([c.members(i) for i in range(c.k)]).tolist()) == list(range(db.n_poses))
    valid = c.links >= 0
    assert valid[:, 0].all()
    assert not np.any((db.pose_clip[np.where(valid, c.links, 0)] == db.pose_clip[:, None]) & valid)
    # a pose's first link is at least as close as any pose of another clip in its cluster
    for row in range(0, db.n_poses, 397):
        mates = c.members(c.labels[row])
        mates = mates[db.pose_clip[mates] != db.pose_clip[row]]
        if len(mates):
            nearest = np.linalg.norm(db.pose_features[mates] - db.pose_features[row], axis=1).min()
            assert c.link_distances[row, 0] <= nearest + 1e-4


def test_queries_subsets_and_reclustering(db):
    lefts = db.clips_of("left_kick")
    assert lefts and all(c.kind == "left_kick" for c in lefts)
    mm = db.clips_of("left_kick", "hdm05:HDM_mm")
    assert len(mm) == 6 and all(db.actors[c.actor].name == "hdm05:HDM_mm" for c in mm)
    with pytest.raises(ValueError):
        db.clips_of("uppercut")
    with pytest.raises(KeyError, match="no actor"):
        db.actor_index("nobody")
    assert db.clip(db.clips[5].name) is db.clips[5]

    small = db.select(range(0, len(db.clips), 4), k=20)
    assert len(small.clips) == len(range(0, len(db.clips), 4)) and small.clustering.k == 20
    assert small.n_poses == sum(c.poses.stop - c.poses.start for c in small.clips)
    for i, c in enumerate(small.clips):
        assert c.index == i and (small.pose_clip[c.poses] == i).all()
        original = db.clip(c.name)
        np.testing.assert_array_equal(small.pose_points[c.poses], db.pose_points[original.poses])
    again = db.recluster(50)  # 50 clusters of the captured poses, 50 mirrored ones
    assert again.base_clustering.k == 50 and again.clustering.k == 100 and again.clips is db.clips
    assert db.base_clustering.k != 50
    assert small.subset and not again.subset


def test_info_has_exactly_the_issue_fields(db):
    info = db.info()
    assert set(info) == {"clips", "mirrored_clips", "actors", "kinds", "poses", "clusters", "build_seconds"}
    assert info["clips"] == len(db.clips) and info["poses"] == db.n_poses
    assert set(info["kinds"]) == set(KINDS) and sum(info["kinds"].values()) == info["clips"]
    assert sum(a["clips"] for a in info["actors"]) == info["clips"]
    assert all(set(a) == {"name", "height_m", "clips", "mirrored_clips"} for a in info["actors"])
    assert sum(a["mirrored_clips"] for a in info["actors"]) == info["mirrored_clips"] == db.n_mirrored
    assert 0 < info["build_seconds"] < 60


def test_discovery_prefers_bvh_and_finds_asf(mocap_dir):
    takes, left_out = discover_takes(mocap_dir)
    rels = [t.rel for t in takes]
    assert rels == sorted(rels) and "cmu-mocap/bvh/13_17.bvh" in rels
    amc = next(t for t in takes if t.rel.endswith("HDM_bd_kickLFront1Reps_001_120.amc"))
    assert isinstance(amc, TakeFile) and amc.asf.name == "HDM_bd.asf" and amc.sidecar is None
    assert len(left_out) == 12 and all(reason.startswith("the same capture") for _, reason in left_out)


def test_skeleton_signature_tells_performers_apart(mocap_dir):
    a = load_motion(mocap_dir / "cmu-mocap/bvh/135_04.bvh").skeleton
    b = load_motion(mocap_dir / "cmu-mocap/bvh/135_07.bvh").skeleton
    c = load_motion(mocap_dir / "cmu-mocap/bvh/13_18.bvh").skeleton
    assert skeleton_signature(a) == skeleton_signature(b) != skeleton_signature(c)
