"""Glasses constellation, marker observation model, body fit and tracker-to-room transform."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vrfighter.rig.model import DEFAULT_GLASSES_MM
from vrfighter.rig.rigfile import load_rig
from vrfighter.sim.constellation import (ConstellationError, GlassesBody, MarkerModel, observe, parse_marker_indices,
                                         tracked_body)
from vrfighter.sim.head_motion import HeadPose
from vrfighter.sim.room import TrackerToRoom

POSE = HeadPose(np.array([0.1, 1.65, 2.0]), Rotation.from_euler("YXZ", [20, -5, 3], degrees=True).as_matrix())


def test_default_layout_is_five_asymmetric_markers_centred_on_the_origin():
    g = GlassesBody()
    assert g.count == 5
    assert np.allclose(g.markers_mm.mean(axis=0), 0.0, atol=1e-9)
    sig = g.glasses.distance_signature_mm()
    assert np.diff(sig).min() > 10.0              # identifiable by its distance signature
    assert 100.0 < sig.max() < 200.0               # glasses-sized
    # the target (layout centroid) is the body origin for the default layout
    assert np.allclose(g.target(POSE), POSE.position)


def test_layout_is_configurable_and_validated():
    g = GlassesBody.from_mapping({"markers_mm": [[0, 0, 0], [100, 0, 0], [0, 50, 0], [0, 0, 30]], "body_id": 2})
    assert g.count == 4 and g.body_id == 2
    assert np.allclose(g.target(HeadPose(np.zeros(3), np.eye(3))), [0.025, 0.0125, 0.0075])
    with pytest.raises(ConstellationError, match="markers_mm: missing"):
        GlassesBody.from_mapping({})
    with pytest.raises(ConstellationError, match="at least 3"):
        GlassesBody([[0, 0, 0], [1, 0, 0]])
    with pytest.raises(ConstellationError, match="collinear"):
        GlassesBody([[0, 0, 0], [10, 0, 0], [20, 0, 0]])
    with pytest.raises(ConstellationError, match="triples"):
        GlassesBody([[0, 0], [1, 0], [0, 1]])


def test_markers_in_room_follow_the_pose():
    g = GlassesBody()
    room = g.markers_in_room(POSE)
    back = (room - POSE.position) @ POSE.rotation      # row-vector form of R^T (p - t)
    assert np.allclose(back * 1000.0, np.array(DEFAULT_GLASSES_MM))


def test_occlusion_removes_exactly_the_chosen_markers():
    g = GlassesBody()
    true = g.markers_in_room(POSE)
    model = MarkerModel(noise_mm=0.0, occluded=frozenset({1, 3}))
    obs = observe(true, model, np.random.default_rng(0))
    assert obs.visible.tolist() == [True, False, True, False, True]
    assert obs.source.tolist() == [0, 2, 4]
    assert np.allclose(obs.positions, true[[0, 2, 4]])
    body = tracked_body(g, obs, model)
    assert np.allclose(body.position, POSE.position) and np.allclose(body.rotation, POSE.rotation)
    # below min_markers the body is not tracked
    lost = MarkerModel(noise_mm=0.0, occluded=frozenset({0, 1, 2}))
    assert tracked_body(g, observe(true, lost, np.random.default_rng(0)), lost) is None


def test_noise_has_the_requested_standard_deviation():
    g = GlassesBody()
    true = g.markers_in_room(POSE)
    rng = np.random.default_rng(42)
    model = MarkerModel(noise_mm=1.5)
    residuals = np.concatenate([(observe(true, model, rng).positions - true).ravel() for _ in range(2000)])
    # 30,000 samples: the standard error of the estimated sd is sd / sqrt(2n) = 0.4 %
    assert residuals.std() * 1000.0 == pytest.approx(1.5, rel=0.03)
    assert abs(residuals.mean() * 1000.0) < 0.05


def test_dropout_strays_and_shuffle():
    g = GlassesBody()
    true = g.markers_in_room(POSE)
    rng = np.random.default_rng(5)
    model = MarkerModel(noise_mm=0.0, dropout=0.2, stray=1, shuffle=True)
    seen = []
    for _ in range(2000):
        obs = observe(true, model, rng)
        seen.append(obs.visible.mean())
        assert (obs.source == -1).sum() == 1
        body = obs.source >= 0
        assert np.allclose(obs.positions[body], true[obs.source[body]])
    assert np.mean(seen) == pytest.approx(0.8, abs=0.02)
    orders = {tuple(observe(true, MarkerModel(noise_mm=0, shuffle=True), np.random.default_rng(i)).source)
              for i in range(20)}
    assert len(orders) > 5


def test_the_glasses_are_the_rigs_model():
    rig = load_rig("laptop")
    g = GlassesBody(rig.glasses, 4)
    assert g.glasses is rig.glasses and g.body_id == 4
    assert np.array_equal(GlassesBody().markers_mm, np.array(DEFAULT_GLASSES_MM))
    assert np.array_equal(GlassesBody(rig.glasses.markers_mm).markers_in_room(POSE),
                          rig.glasses.markers_at(POSE.rotation, POSE.position))
    with pytest.raises(ConstellationError, match="5 mm"):      # the rig file's own layout check
        GlassesBody([[0, 0, 0], [2, 0, 0], [0, 60, 0], [0, 0, 40]])
    with pytest.raises(ConstellationError, match="body_id"):
        GlassesBody(body_id=-1)


def test_parse_marker_indices():
    assert parse_marker_indices("0,3") == {0, 3}
    assert parse_marker_indices(" 1 2,4 ") == {1, 2, 4}
    assert parse_marker_indices("") == frozenset()
    with pytest.raises(ValueError, match="outside 0..4"):
        parse_marker_indices("5", 5)
    with pytest.raises(ValueError, match="not an integer"):
        parse_marker_indices("a")


def test_tracker_to_room_calibration_modes():
    up_room = np.array([0.0, 1.0, 0.0])
    normal = TrackerToRoom.normal()
    assert np.allclose(normal.point_to_tracker(up_room), [0, 0, 1])       # Normal: Z up
    assert np.allclose(normal.point_to_tracker([0, 0, 1.0]), [0, -1, 0])  # room +Z is tracker -Y
    assert np.allclose(normal.point_to_tracker([1.0, 0, 0]), [1, 0, 0])   # long arm X along the wall
    assert np.isclose(np.linalg.det(normal.rotation), 1.0)
    power = TrackerToRoom.powerwall()
    assert np.allclose(power.point_to_tracker(up_room), up_room)          # Powerwall: Y up
    shifted = TrackerToRoom.from_mode("normal", translation_m=(0.5, 0.0, 1.0))
    p = np.array([0.2, 1.6, 2.1])
    assert np.allclose(shifted.point_to_room(shifted.point_to_tracker(p)), p)
    r_t = shifted.rotation_to_tracker(POSE.rotation)
    assert np.allclose(shifted.rotation @ r_t, POSE.rotation)
    with pytest.raises(ValueError, match="powerwall or normal"):
        TrackerToRoom.from_mode("sideways")
    with pytest.raises(ValueError, match="proper rotation"):
        TrackerToRoom(np.diag([1.0, 1.0, -1.0]))
