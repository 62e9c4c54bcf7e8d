"""Head target from the glasses, judged against the simulator's ground truth.

Issue 8: with 0.5 mm marker noise the head-target error is <= 2 mm RMS, with 2 of 5 markers
occluded <= 5 mm RMS; shuffled marker ids and a stray marker are handled; the status goes
tracked -> coasting -> lost -> tracked at the configured times.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vrfighter.drivers.dtrack.frame import Body, Frame, Marker, rot_from_matrix
from vrfighter.geom.fit import kabsch
from vrfighter.geom.fit_unrolled import kabsch_small
from vrfighter.rig.geometry import RigidTransform
from vrfighter.rig.head import HeadSolver, HeadStatus, HeadTracker, MarkerMatcher, eyes_of
from vrfighter.rig.rigfile import Glasses, HeadConfig, TrackerConfig, load_rig
from vrfighter.rig.model import DEFAULT_GLASSES_MM
from vrfighter.sim.constellation import MarkerModel
from vrfighter.sim.head_motion import RandomWalk, ScriptedDodge, StandingSway
from vrfighter.sim.room import TrackerToRoom
from vrfighter.sim.tracker import SimConfig, SimTracker

RIG = load_rig("wall")
FRAMES = 900      # 15 s at 60 Hz


def rms_mm(errors_m) -> float:
    return 1000.0 * float(np.sqrt(np.mean(np.square(errors_m))))


def solver_for(source="3d", tracker=None, **head) -> HeadSolver:
    return HeadSolver(RIG.glasses, dataclasses.replace(RIG.head, source=source, **head), tracker or RIG.tracker)


def sim(motion=None, frames=FRAMES, **markers) -> tuple[SimTracker, list]:
    config = SimConfig(markers=MarkerModel(**markers), seed=11)
    st = SimTracker(motion or ScriptedDodge(), config, ts_origin=0.0)
    return st, [st.frame(k) for k in range(frames)]


def target_errors(solver, st, frames):
    errors, misses = [], 0
    for f in frames:
        m = solver.measure(f.frame)
        if m is None:
            misses += 1
            continue
        errors.append(np.linalg.norm(np.array(m.target) - st.config.glasses.target(f.truth)))
    return np.array(errors), misses


# ---------------------------------------------------------------------------------------------
# the judged numbers

@pytest.mark.parametrize("source", ["3d", "6d"])
@pytest.mark.parametrize("motion", [StandingSway(seed=2), ScriptedDodge(), RandomWalk(seed=3)],
                         ids=["sway", "dodge", "walk"])
def test_target_error_with_half_millimetre_noise(source, motion):
    st, frames = sim(motion, noise_mm=0.5)
    errors, misses = target_errors(solver_for(source), st, frames)
    assert misses == 0
    assert rms_mm(errors) <= 2.0
    assert rms_mm(errors) < 0.6          # what it really is: about 0.4 mm


@pytest.mark.parametrize("occluded", list(itertools.combinations(range(5), 2)))
def test_two_of_five_markers_occluded(occluded):
    st, frames = sim(noise_mm=0.5, occluded=frozenset(occluded), shuffle=True)
    errors, misses = target_errors(solver_for("3d"), st, frames[:300])
    assert misses == 0
    assert rms_mm(errors) <= 5.0
    assert rms_mm(errors) < 2.5          # 0.5 to 1.5 mm: worst when both right-side markers are hidden


def test_shuffled_ids_and_strays_are_identified():
    st, frames = sim(noise_mm=0.5, shuffle=True, stray=1)
    solver = solver_for("3d")
    for f in frames[:400]:
        m = solver.measure(f.frame)
        assert m is not None and m.markers == 5
        # the labelling equals the simulator's truth: each marker its layout index, the stray -1
        assert list(m.labels) == [int(s) for s in f.observation.source]
    errors, misses = target_errors(solver, st, frames)
    assert misses == 0 and rms_mm(errors) < 0.6


def test_many_strays_and_random_dropouts():
    st, frames = sim(RandomWalk(seed=5), noise_mm=0.5, shuffle=True, stray=4, dropout=0.2,
                     stray_range_m=0.3)
    solver = solver_for("3d")
    errors = []
    for f in frames:
        m = solver.measure(f.frame)
        seen = int(f.observation.visible.sum())
        if seen < 3:
            assert m is None
            continue
        assert m is not None, f"frame {f.k}: {seen} glasses markers seen but no fit"
        errors.append(np.linalg.norm(np.array(m.target) - st.config.glasses.target(f.truth)))
    assert rms_mm(errors) < 1.5


def test_status_transitions_at_the_configured_times():
    """Markers vanish at 2.0 s and come back at 3.0 s; coast_s = 0.25 s."""
    head = dataclasses.replace(RIG.head, coast_s=0.25)
    tracker = HeadTracker(RIG.glasses, head, RIG.tracker)
    st, frames = sim(StandingSway(seed=1), frames=300)
    seen = []
    for f in frames:
        frame = f.frame
        if 2.0 <= f.t < 3.0:
            frame = frame._replace(bodies=(), markers=())
        state = tracker.update(frame, f.t)
        seen.append((f.t, state.status))
    for t, status in seen:
        if t < 2.0 or t >= 3.0 - 1e-9:
            expected = HeadStatus.TRACKED
        elif t - (2.0 - 1 / 60) <= 0.25 + 1e-9:
            expected = HeadStatus.COASTING
        else:
            expected = HeadStatus.LOST
        assert status is expected, f"t={t:.4f}: {status} != {expected}"
    statuses = [s for _, s in seen]
    assert statuses.count(HeadStatus.COASTING) == 15    # 0.25 s at 60 Hz
    assert statuses.index(HeadStatus.LOST) == 120 + 15


def test_before_the_first_fit_the_head_is_lost_at_rest():
    tracker = HeadTracker.from_rig(RIG)
    state = tracker.update(Frame(fr=1, bodies=(), markers=()), 0.0)
    assert state.status is HeadStatus.LOST
    assert np.allclose(state.target, RIG.head.rest_position_m)
    assert not state.measured and state.raw_target is None


# ---------------------------------------------------------------------------------------------
# filtering and prediction through the whole tracker

@pytest.mark.parametrize("motion", [StandingSway(seed=2), ScriptedDodge(), RandomWalk(seed=3)],
                         ids=["sway", "dodge", "walk"])
def test_filtered_target_error_default_config(motion):
    st, frames = sim(motion, noise_mm=0.5)
    tracker = HeadTracker.from_rig(RIG)
    errors = []
    for f in frames:
        s = tracker.update(f.frame, f.t)
        assert s.status is HeadStatus.TRACKED and s.measured
        assert s.t == pytest.approx(f.t + RIG.head.prediction_s)
        errors.append(np.linalg.norm(s.target - st.config.glasses.target(st.motion.pose(s.t))))
    assert rms_mm(errors[30:]) <= 2.0


def test_filter_reduces_jitter_at_rest():
    st, frames = sim(StandingSway(sway_rms_m=(0, 0, 0), angle_rms_deg=(0, 0, 0)), noise_mm=0.5)
    tracker = HeadTracker.from_rig(RIG)
    raw, filtered = [], []
    for f in frames:
        s = tracker.update(f.frame, f.t)
        raw.append(s.raw_target)
        filtered.append(s.target)
    raw, filtered = np.array(raw[60:]), np.array(filtered[60:])
    assert filtered.std(axis=0).max() < 0.6 * raw.std(axis=0).max()


def test_prediction_beats_no_prediction_on_the_future_truth():
    st, frames = sim(RandomWalk(seed=4), noise_mm=0.5)
    errors = {}
    for pred in (0.0, 0.03):
        head = dataclasses.replace(RIG.head, prediction_s=pred)
        tracker = HeadTracker(RIG.glasses, head, RIG.tracker)
        e = []
        for f in frames:
            s = tracker.update(f.frame, f.t)
            e.append(np.linalg.norm(s.target - st.config.glasses.target(st.motion.pose(f.t + 0.03))))
        errors[pred] = rms_mm(e[30:])
    assert errors[0.03] < 0.5 * errors[0.0]
    assert errors[0.03] <= 2.0


def test_coasting_extrapolates_with_the_velocity_and_lost_freezes():
    head = dataclasses.replace(RIG.head, coast_s=0.2, prediction_s=0.0)
    tracker = HeadTracker(RIG.glasses, head, RIG.tracker)
    solver = tracker.solver
    v = np.array([0.5, 0.0, -0.2])
    layout = RIG.glasses.markers_m
    for k in range(120):
        t = k / 60
        pts = (layout + np.array([0.0, 1.6, 1.5]) + v * t) * 1000.0
        s = tracker.update(Frame(markers=tuple(Marker(i, 1.0, tuple(p)) for i, p in enumerate(pts))), t)
    assert np.allclose(s.velocity, v, atol=1e-3)
    t_last, p_last = 119 / 60, s.target.copy()
    coast = tracker.update(Frame(markers=()), t_last + 0.1)
    assert coast.status is HeadStatus.COASTING and coast.since_fit_s == pytest.approx(0.1)
    assert np.allclose(coast.target, p_last + v * 0.1, atol=1e-4)
    lost = tracker.update(Frame(markers=()), t_last + 1.0)
    assert lost.status is HeadStatus.LOST
    assert np.allclose(lost.target, p_last + v * 0.2, atol=1e-4)
    # and the next fit restarts the filters at the measurement (no slide from the stale state)
    pts = (layout + np.array([0.3, 1.5, 1.2])) * 1000.0
    back = tracker.update(Frame(markers=tuple(Marker(i, 1.0, tuple(p)) for i, p in enumerate(pts))), t_last + 1.5)
    assert back.status is HeadStatus.TRACKED
    assert np.allclose(back.target, [0.3, 1.5, 1.2], atol=1e-9)
    assert solver is tracker.solver


def test_repeated_time_stamp_keeps_the_state():
    st, frames = sim(frames=5)
    tracker = HeadTracker.from_rig(RIG)
    a = tracker.update(frames[1].frame, 1.0)
    b = tracker.update(frames[2].frame, 1.0)
    assert b is a


def test_predict_extrapolates_without_changing_the_tracker():
    head = dataclasses.replace(RIG.head, prediction_s=0.0)
    tracker = HeadTracker(RIG.glasses, head, RIG.tracker)
    layout = RIG.glasses.markers_m
    v = np.array([0.0, 0.0, 0.4])
    for k in range(60):
        pts = (layout + np.array([0.0, 1.6, 1.5]) + v * k / 60) * 1000.0
        s = tracker.update(Frame(markers=tuple(Marker(i, 1.0, tuple(p)) for i, p in enumerate(pts))), k / 60)
    ahead = tracker.predict(59 / 60 + 0.05)
    assert np.allclose(ahead.target, s.target + v * 0.05, atol=1e-4)
    assert tracker.state is s


# ---------------------------------------------------------------------------------------------
# frames, eyes, 6d vs 3d

def test_eyes_follow_the_glasses():
    rot = Rotation.from_euler("yxz", [30, -10, 5], degrees=True).as_matrix()
    target = np.array([0.2, 1.6, 1.4])
    layout = RIG.glasses.markers_m
    pts = (layout - layout.mean(axis=0)) @ rot.T + target
    tracker = HeadTracker.from_rig(RIG)
    s = tracker.update(Frame(markers=tuple(Marker(i, 1.0, tuple(p * 1000)) for i, p in enumerate(pts))), 0.0)
    assert np.allclose(s.target, target, atol=1e-9)
    assert np.allclose(s.rotation, rot, atol=1e-9)
    assert np.linalg.norm(s.right_eye - s.left_eye) == pytest.approx(RIG.glasses.ipd_m)
    assert (s.right_eye - s.left_eye) @ rot[:, 0] > 0          # right eye on the wearer's right
    expected_centre = target + rot @ (RIG.glasses.eye_centre_m - RIG.glasses.centroid_mm / 1000)
    assert np.allclose(s.centre_eye, expected_centre, atol=1e-9)
    left, centre, right = eyes_of(target, rot, RIG.glasses)
    assert np.allclose(left, s.left_eye) and np.allclose(right, s.right_eye)


def test_6d_and_3d_agree_in_normal_calibration_mode():
    """The controller reports Z-up coordinates; the rig's to_room brings both paths to the room."""
    config = SimConfig(markers=MarkerModel(noise_mm=0.0), tracker_to_room=TrackerToRoom.normal((0.1, 0.0, 0.5)),
                       seed=3)
    st = SimTracker(RandomWalk(seed=1), config, ts_origin=0.0)
    tracker = TrackerConfig(calibration="normal", to_room=RigidTransform(TrackerToRoom.normal().rotation,
                                                                         (0.1, 0.0, 0.5)))
    s3, s6 = solver_for("3d", tracker), solver_for("6d", tracker)
    for k in range(0, 300, 7):
        f = st.frame(k)
        m3, m6 = s3.measure(f.frame), s6.measure(f.frame)
        truth = st.config.glasses.target(f.truth)
        assert np.allclose(m3.target, truth, atol=2e-6)        # 3 decimals in mm on the wire
        assert np.allclose(m6.target, truth, atol=2e-6)
        assert np.allclose(m3.rotation, f.truth.rotation, atol=1e-4)
        assert np.allclose(m6.rotation, f.truth.rotation, atol=1e-5)


def test_6d_body_frame_differs_from_the_glasses_frame():
    """A DTrack body defined with its own origin and axes: glasses.in_body maps it."""
    in_body = RigidTransform(Rotation.from_euler("zyx", [90, 20, -5], degrees=True).as_matrix(),
                             np.array([0.03, -0.02, 0.01]))
    glasses = dataclasses.replace(RIG.glasses, in_body=in_body)
    solver = HeadSolver(glasses, dataclasses.replace(RIG.head, source="auto"), RIG.tracker)
    glasses_rot = Rotation.from_euler("y", 25, degrees=True).as_matrix()
    glasses_pos = np.array([0.1, 1.7, 1.3])
    body_rot = glasses_rot @ in_body.rotation.T
    body_pos = glasses_pos - body_rot @ in_body.translation
    frame = Frame(bodies=(Body(0, 1.0, tuple(body_pos * 1000), (0, 0, 0), rot_from_matrix(body_rot)),))
    m = solver.measure(frame)
    assert m.source == "6d"
    assert np.allclose(m.target, glasses_pos + glasses_rot @ glasses.centroid_mm / 1000, atol=1e-9)
    assert np.allclose(m.rotation, glasses_rot, atol=1e-12)


def test_auto_prefers_6d_and_falls_back_to_3d():
    st, frames = sim(frames=3)
    auto = solver_for("auto")
    assert auto.measure(frames[0].frame).source == "6d"
    assert auto.measure(frames[0].frame._replace(bodies=())).source == "3d"
    assert solver_for("6d").measure(frames[0].frame._replace(bodies=())) is None
    wrong_id = frames[0].frame._replace(bodies=tuple(b._replace(id=3) for b in frames[0].frame.bodies))
    assert auto.measure(wrong_id).source == "3d"
    untracked = frames[0].frame._replace(bodies=tuple(b._replace(quality=-1.0) for b in frames[0].frame.bodies))
    assert auto.measure(untracked).source == "3d"


def test_too_few_markers_give_no_fit():
    st, frames = sim(frames=2, occluded=frozenset({0, 1, 2}))
    assert solver_for("3d").measure(frames[0].frame) is None
    assert solver_for("3d").from_markers([]) is None


def test_a_marker_far_off_the_layout_is_dropped():
    layout = RIG.glasses.markers_m + np.array([0.0, 1.6, 1.5])
    bad = layout.copy()
    bad[2] += [0.0035, 0.0, 0.0]      # within the 4 mm match tolerance, beyond a 1 mm residual
    solver = solver_for("3d", max_residual_mm=1.0)
    m = solver.from_markers([tuple(p) for p in bad])
    assert m is not None and m.markers == 4 and m.labels[2] == -1


@pytest.mark.parametrize("seed", range(40))
def test_identification_on_random_layouts_and_poses(seed):
    rng = np.random.default_rng(seed)
    while True:
        layout = rng.uniform(-80, 80, (rng.integers(4, 7), 3))
        i, j = np.triu_indices(len(layout), 1)
        sig = np.sort(np.linalg.norm(layout[i] - layout[j], axis=1))
        if sig.min() > 20 and np.diff(sig).min() > 10:
            break
    glasses = Glasses(layout - layout.mean(axis=0), (0, -30, -10), 63.0)
    solver = HeadSolver(glasses, HeadConfig(source="3d"))
    rot = Rotation.random(random_state=seed).as_matrix()
    pts = glasses.markers_m @ rot.T + rng.uniform(-1, 1, 3) + rng.normal(0, 0.0005, (len(layout), 3))
    strays = rng.uniform(-0.3, 0.3, (2, 3)) + pts.mean(axis=0)
    everything = np.vstack([pts, strays])
    order = rng.permutation(len(everything))
    m = solver.from_markers([tuple(p) for p in everything[order]])
    truth = list(range(len(layout))) + [-1, -1]
    assert list(m.labels) == [truth[o] for o in order]


def test_matcher_prefers_the_largest_consistent_set():
    layout = np.array(DEFAULT_GLASSES_MM)
    matcher = MarkerMatcher(layout, 4.0)
    assert matcher.match([tuple(p) for p in layout]) == [0, 1, 2, 3, 4]
    assert matcher.match([tuple(layout[3]), tuple(layout[0]), (500.0, 0.0, 0.0), tuple(layout[4])]) == [3, 0, -1, 4]
    assert matcher.match([(0.0, 0.0, 0.0), (1000.0, 0.0, 0.0)]) == [-1, -1]


def test_kabsch_small_matches_numpy_kabsch():
    for seed in range(300):
        rng = np.random.default_rng(seed)
        a = rng.normal(0, 0.05, (rng.integers(3, 7), 3))
        rot = Rotation.random(random_state=seed).as_matrix()
        b = a @ rot.T + rng.normal(0, 1, 3) + rng.normal(0, 0.001, a.shape) * (seed % 2)
        r1, t1 = kabsch(a, b)
        r2, t2 = kabsch_small([tuple(p) for p in a], [tuple(p) for p in b])
        assert np.allclose(np.array(r2), r1, atol=1e-6) and np.allclose(t2, t1, atol=1e-6)
        assert np.linalg.det(np.array(r2)) == pytest.approx(1.0)
    # collinear points: the rotation about the line is undetermined; still a proper rotation
    line = [(0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.2, 0.0, 0.0)]
    r, t = kabsch_small(line, [(1.0, 1.0, 1.0), (1.0, 1.1, 1.0), (1.0, 1.2, 1.0)])
    assert np.allclose(np.array(r) @ [0.1, 0, 0] + t, [1.0, 1.1, 1.0], atol=1e-9)
