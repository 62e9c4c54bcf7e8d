"""Morphology-independent representation: exact round trips, exact lengths on other skeletons."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vrfighter.motion.fk import forward_kinematics
from vrfighter.motion.io import load_motion
from vrfighter.motion.mirep import (PoseDecoder, chain_walk, decode, encode, encode_positions, layout_of,
                          limb_decode, limb_encode, swing)

AXIAL = {"pelvis", "spine_base", "chest", "neck_base", "head", "head_top"}


def takes(mocap_dir):
    return sorted(p for p in mocap_dir.rglob("*") if p.suffix.lower() in (".bvh", ".amc"))


def test_swing_maps_a_to_b_including_opposite_vectors():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(500, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = rng.normal(size=(500, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    b[:5] = -a[:5]
    b[5:10] = a[5:10]
    r = swing(a, b)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", r, a), b, atol=1e-12)
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)


def test_limb_round_trip_and_known_geometry():
    # upper 0.3 along -y, forearm 0.25 along +z: a right-angled elbow
    p0 = np.zeros((1, 4, 3))
    p1 = np.array([[[0, -0.3, 0]] * 4])
    p2 = p1 + [0, 0, 0.25]
    n, sw = limb_encode(p0, p1, p2, np.full(4, 0.55))
    np.testing.assert_allclose(n[0, 0], [0, -0.3, 0.25] / np.float64(0.55))
    q1, q2 = limb_decode(p0, n, sw, np.full(4, 0.3), np.full(4, 0.25))
    np.testing.assert_allclose(q1, p1, atol=1e-12)
    np.testing.assert_allclose(q2, p2, atol=1e-12)
    # onto longer bones: same direction, exact lengths, middle joint on the same side
    q1, q2 = limb_decode(p0, n, sw, np.full(4, 0.45), np.full(4, 0.375))
    np.testing.assert_allclose(np.linalg.norm(q1, axis=-1), 0.45, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(q2 - q1, axis=-1), 0.375, atol=1e-12)
    np.testing.assert_allclose(q2 / 0.825, n, atol=1e-12)


def test_chain_walk_resamples_onto_any_count():
    rng = np.random.default_rng(2)
    steps = rng.normal(size=(50, 4, 3)) * 0.02 + [0, 0.1, 0]
    curve = np.concatenate([np.zeros((50, 1, 3)), np.cumsum(steps, axis=1)], axis=1)
    own = np.linalg.norm(steps, axis=-1)
    # with its own lengths the vertices come back
    single = chain_walk(curve[:1], own[0])
    np.testing.assert_allclose(single[0], curve[0], atol=1e-12)
    # another count: consecutive distances equal the new lengths
    lengths = np.full(6, own[0].sum() / 6)
    joints = chain_walk(curve[:1], lengths)
    np.testing.assert_allclose(np.linalg.norm(np.diff(joints[0], axis=0), axis=-1), lengths, atol=1e-12)


def test_round_trip_on_the_same_skeleton_every_take(mocap_dir):
    checked = 0
    for path in takes(mocap_dir):
        motion = load_motion(path)
        layout = layout_of(motion.skeleton, reference_motion=motion)
        decoded = decode(layout, encode(motion, layout))
        source = forward_kinematics(motion)[0]
        for point, joint in layout.points.items():
            err = np.linalg.norm(decoded.positions[:, joint] - source[:, joint], axis=-1).max()
            assert err < (0.005 if point in AXIAL else 0.001), (path.name, point, err)
        checked += 1
    assert checked >= 57


TARGETS = ["cmu-mocap/bvh/13_17.bvh", "assimp-boxing-toes/Boxing_Toes.bvh", "hdm05/asf_amc/HDM_bk.asf",
           "bandai-namco-research-motiondataset/dataset-1_kick_normal_001.bvh"]


@pytest.mark.parametrize("target", TARGETS)
def test_decode_onto_another_skeleton_keeps_its_lengths_and_the_normalized_limbs(mocap_dir, target):
    source = load_motion(mocap_dir / "cmu-mocap/bvh/135_09.bvh")
    clip = encode(source)
    other = load_motion(mocap_dir / target)
    layout = layout_of(other.skeleton, reference_motion=other if other.n_frames else None)
    decoded = decode(layout, clip)
    skeleton = other.skeleton
    # every bone below the pelvis keeps exactly the target's length
    above = set()
    j = layout.points["pelvis"]
    while j >= 0:
        above.add(j)
        j = skeleton.parents[j]
    bones = [k for k in range(1, skeleton.n_joints) if k not in above and np.linalg.norm(skeleton.offsets[k]) > 0]
    measured = np.linalg.norm(decoded.positions[:, bones] - decoded.positions[:, skeleton.parents[bones]], axis=-1)
    rest = np.linalg.norm(skeleton.offsets[bones], axis=-1) * skeleton.scale_to_m
    np.testing.assert_allclose(measured, np.broadcast_to(rest, measured.shape), rtol=1e-9)
    # the normalized limb vectors and the swivel of bent limbs are the source's
    again = encode_positions(layout, decoded.positions, decoded.world_rotations)
    np.testing.assert_allclose(again.limb_n, clip.limb_n, atol=1e-9)
    bent = np.linalg.norm(clip.limb_n, axis=-1) < 0.995
    dsw = np.angle(np.exp(1j * (again.swivel - clip.swivel)))
    assert np.abs(dsw[bent]).max() < 1e-9
    np.testing.assert_allclose(again.pelvis, clip.pelvis, atol=1e-9)
    np.testing.assert_allclose(again.chest, clip.chest, atol=1e-9)


def test_decoded_motion_reproduces_positions_by_forward_kinematics(mocap_dir):
    source = load_motion(mocap_dir / "cmu-mocap/bvh/135_04.bvh")
    target = load_motion(mocap_dir / "assimp-boxing-toes/Boxing_Toes.bvh")
    layout = layout_of(target.skeleton)
    decoded = decode(layout, encode(source))
    motion = decoded.to_motion(source.fps)
    np.testing.assert_allclose(forward_kinematics(motion)[0], decoded.positions, atol=1e-9)
    rotations = motion.rotations.reshape(-1, 3, 3)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-9)


def test_pose_decoder_agrees_with_the_clip_decoder(mocap_dir):
    for name in ("cmu-mocap/bvh/135_07.bvh", "assimp-boxing-toes/Boxing_Toes.bvh"):
        motion = load_motion(mocap_dir / name)
        layout = layout_of(motion.skeleton)
        clip = encode(motion, layout)
        decoded = decode(layout, clip)
        pose = PoseDecoder(layout)
        for frame in range(0, clip.n_frames, 97):
            positions = pose.positions(clip, frame)
            assert set(layout.points.values()) <= set(positions)
            for joint, p in positions.items():
                np.testing.assert_allclose(p, decoded.positions[frame, joint], atol=1e-12)


def test_representation_is_invariant_to_where_the_actor_stands(mocap_dir):
    motion = load_motion(mocap_dir / "cmu-mocap/bvh/135_09.bvh").slice(0, 200)
    layout = layout_of(motion.skeleton)
    clip = encode(motion, layout)
    turned = motion.slice(0, 200)
    spin = Rotation.from_euler("y", 70, degrees=True).as_matrix()
    turned.rotations[:, 0] = spin @ turned.rotations[:, 0]
    turned.translations[:, 0] = turned.translations[:, 0] @ spin.T + [10, 0, -5]
    other = encode(turned, layout)
    for field in ("chest", "spine", "neck", "clavicle", "limb_n", "swivel", "hand", "foot"):
        np.testing.assert_allclose(getattr(other, field), getattr(clip, field), atol=1e-9, err_msg=field)


def test_pose_decoder_three_vertex_chains_and_given_mids_agree_with_the_clip_decoder(mocap_dir):
    """The per-frame path's shortcuts: chains of 3 vertices (the unrolled walk) and middle-joint
    directions handed in by the caller instead of the swivels give the same positions."""
    from vrfighter.motion.adaptation import CHAIN_VERTICES, _mids, resample_chain, rows_of, unpack

    motion = load_motion(mocap_dir / "cmu-mocap/bvh/135_07.bvh")
    layout = layout_of(motion.skeleton)
    clip = encode(motion, layout)
    rows = rows_of(clip)
    three = unpack(rows, clip.fps)
    assert three.spine.shape[1] == CHAIN_VERTICES == resample_chain(clip.spine[:1]).shape[1]
    decoded = decode(layout, three, rotations=False)
    pose = PoseDecoder(layout)
    for frame in range(0, len(rows), 97):
        for mids in (None, _mids(rows[frame])):
            positions = pose.positions_from_row(rows[frame], CHAIN_VERTICES, CHAIN_VERTICES, mids)
            for joint, p in positions.items():
                np.testing.assert_allclose(p, decoded.positions[frame, joint], atol=1e-9)
