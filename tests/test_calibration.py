"""Calibration: room registration, glasses layout, screen corners, from simulated measurements;
the commands write the rig file atomically with a backup and refuse bad residuals unless forced.

Issue 8: a known transform is recovered within 1 mm and 0.1°, a known glasses layout within 0.5 mm.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vrfighter.calibration.errors import CalibrationError
from vrfighter.calibration.glasses import calibrate_glasses
from vrfighter.calibration.measure import marker_cloud, marker_frames, body_poses, parse_pointer, pointer_track, still_periods
from vrfighter.calibration.room import detect_mode, match_points, register_room
from vrfighter.calibration.screens import fit_rectangle
from vrfighter.drivers.dtrack import Frame, Marker, Tool, encode
from vrfighter.drivers.recording import RecordingWriter
from vrfighter.geom.rotation import rotation_angle_deg
from vrfighter.rig.geometry import RigidTransform
from vrfighter.rig.head import HeadSolver
from vrfighter.rig.rigfile import MODE_ROTATION, load_rig, save_rig
from vrfighter.rig.model import DEFAULT_GLASSES_MM
from vrfighter.runtime import cli
from vrfighter.sim.constellation import MarkerModel
from vrfighter.sim.head_motion import HeadPose, StandingSway, head_rotation
from vrfighter.sim.room import TrackerToRoom
from vrfighter.sim.tracker import SimConfig, SimTracker

#: Known room points: wall corners, a point on the wall and floor marks (asymmetric on purpose).
ROOM_POINTS = np.array([[-1.5, 0.0, 0.0], [1.5, 0.0, 0.0], [-1.5, 2.25, 0.0], [1.5, 2.25, 0.0],
                        [0.4, 1.1, 0.0], [-0.6, 0.0, 1.2], [0.9, 0.0, 2.1]])


def run_cli(*argv) -> int:
    """``vrfighter <argv>`` through the real command line; its exit code."""
    return cli.main(list(argv))


def true_transform(seed: int, mode: str = "normal") -> RigidTransform:
    """A tracker-to-room transform: the mode's axes, a few degrees of tilt and yaw, an offset."""
    rng = np.random.default_rng(seed)
    wobble = Rotation.from_rotvec(rng.normal(0, math.radians(2.0), 3)).as_matrix()
    return RigidTransform(wobble @ np.array(MODE_ROTATION[mode]), rng.uniform(-2, 2, 3))


def write_recording(path, frames, rate=60.0):
    with RecordingWriter(path, port=5000) as rec:
        for k, f in enumerate(frames):
            rec.write(encode(f._replace(fr=k)), k / rate, "127.0.0.1:50107")


def marker_frame(points_m, rng, noise_mm=0.5, stray=0) -> Frame:
    pts = np.asarray(points_m) + rng.normal(0, noise_mm / 1000, np.shape(points_m))
    if stray:
        pts = np.vstack([pts, rng.uniform(-2, 2, (stray, 3))])
    pts = pts[rng.permutation(len(pts))]
    return Frame(fr=0, ts=0.0, markers=tuple(Marker(i + 1, 1.0, tuple(p * 1000)) for i, p in enumerate(pts)))


def tool_frames(stops_m, rng, hold_s=1.0, move_s=0.6, rate=60.0, noise_mm=0.3) -> list[Frame]:
    """A measurement tool resting on each stop in turn, moving smoothly in between."""
    frames, path = [], []
    for i, p in enumerate(stops_m):
        path += [np.asarray(p)] * int(hold_s * rate)
        if i + 1 < len(stops_m):
            n = int(move_s * rate)
            path += [np.asarray(p) + (np.asarray(stops_m[i + 1]) - p) * (k + 1) / (n + 1) + [0, 0.05, 0]
                     for k in range(n)]
    for p in path:
        q = p + rng.normal(0, noise_mm / 1000, 3)
        frames.append(Frame(fr=0, ts=0.0, tools_calibrated=1,
                            tools=(Tool(0, 1.0, 2.0, tuple(q * 1000), (1, 0, 0, 0, 1, 0, 0, 0, 1), (), (0,) * 6),)))
    return frames


def points_file(path, names_points, tracker_m=None):
    lines = []
    for i, (name, p) in enumerate(names_points):
        lines += ["[[points]]", f'name = "{name}"', f"room_m = {list(map(float, p))}"]
        if tracker_m is not None:
            lines.append(f"tracker_mm = {list(map(float, np.asarray(tracker_m[i]) * 1000))}")
        lines.append("")
    path.write_text("\n".join(lines))
    return path


def lab_rig(tmp_path, name="wall"):
    path = tmp_path / "lab.toml"
    save_rig(load_rig(name), path)
    return path


# ---------------------------------------------------------------------------------------------
# room

@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("mode", ["normal", "powerwall"])
def test_room_recovers_a_known_transform(seed, mode):
    truth = true_transform(seed, mode)
    rng = np.random.default_rng(100 + seed)
    tracker = truth.inverse().apply(ROOM_POINTS) + rng.normal(0, 0.0005, ROOM_POINTS.shape)
    result = register_room(ROOM_POINTS, tracker)
    assert rotation_angle_deg(result.to_room.rotation, truth.rotation) < 0.1
    assert np.linalg.norm(result.to_room.translation - truth.translation) < 0.001
    assert result.mode == mode
    assert result.up_error_deg == pytest.approx(detect_mode(truth.rotation)[1], abs=0.1)
    assert result.max_mm < 2.0 and not result.problems()


def test_room_needs_three_points_off_a_line():
    with pytest.raises(CalibrationError, match="at least 3"):
        register_room(ROOM_POINTS[:2], ROOM_POINTS[:2])
    line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])
    with pytest.raises(CalibrationError, match="collinear"):
        register_room(line, line)


def test_match_points_finds_the_markers_and_flags_symmetry():
    truth = true_transform(3)
    tracker = truth.inverse().apply(ROOM_POINTS)
    rng = np.random.default_rng(0)
    order = rng.permutation(len(ROOM_POINTS))
    extra = np.vstack([tracker[order], [[5.0, 5.0, 5.0]]])
    m = match_points(ROOM_POINTS, extra)
    assert not m.ambiguous
    assert [int(order[i]) for i in m.order] == list(range(len(ROOM_POINTS)))
    corners = ROOM_POINTS[:4]                       # a rectangle: 180° about its normal maps it onto itself
    assert match_points(corners, truth.inverse().apply(corners)).ambiguous


def test_detect_mode():
    assert detect_mode(MODE_ROTATION["normal"]) == ("normal", 0.0)
    assert detect_mode(np.eye(3)) == ("powerwall", 0.0)


def test_calibrate_room_from_a_points_file(tmp_path, capsys):
    truth = true_transform(7)
    tracker = truth.inverse().apply(ROOM_POINTS) + np.random.default_rng(1).normal(0, 0.0005, ROOM_POINTS.shape)
    pts = points_file(tmp_path / "points.toml", [(f"p{i}", p) for i, p in enumerate(ROOM_POINTS)], tracker)
    rig_path = lab_rig(tmp_path)
    assert run_cli("calibrate", "room", "--rig", str(rig_path), "--points", str(pts), "--json") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == "written" and report["backup"].endswith("lab.toml.bak")
    assert len(report["points"]) == len(ROOM_POINTS)
    rig = load_rig(rig_path)
    assert rig.tracker.calibration == "normal"
    assert rotation_angle_deg(rig.tracker.to_room.rotation, truth.rotation) < 0.1
    assert np.linalg.norm(rig.tracker.to_room.translation - truth.translation) < 0.001
    assert "written by `vrfighter calibrate room`" in rig_path.read_text()


def test_calibrate_room_with_markers_in_a_recording(tmp_path, capsys):
    truth = true_transform(11)
    rng = np.random.default_rng(2)
    tracker = truth.inverse().apply(ROOM_POINTS)
    rec = tmp_path / "markers.jsonl"
    write_recording(rec, [marker_frame(tracker, rng, 0.5, stray=1) for _ in range(60)])
    pts = points_file(tmp_path / "points.toml", [(f"p{i}", p) for i, p in enumerate(ROOM_POINTS)])
    rig_path = lab_rig(tmp_path)
    code = run_cli("calibrate", "room", "--rig", str(rig_path), "--points", str(pts), "--recording", str(rec),
                   "--markers")
    assert code == 0, capsys.readouterr()
    rig = load_rig(rig_path)
    assert rotation_angle_deg(rig.tracker.to_room.rotation, truth.rotation) < 0.05
    assert np.linalg.norm(rig.tracker.to_room.translation - truth.translation) < 0.0005


def test_calibrate_room_with_a_pointer(tmp_path, capsys):
    truth = true_transform(5, "powerwall")
    tracker = truth.inverse().apply(ROOM_POINTS[[0, 1, 2, 4, 6]])
    rec = tmp_path / "pointer.jsonl"
    write_recording(rec, tool_frames(tracker, np.random.default_rng(3)))
    names = [(f"p{i}", ROOM_POINTS[i]) for i in (0, 1, 2, 4, 6)]
    pts = points_file(tmp_path / "points.toml", names)
    rig_path = lab_rig(tmp_path)
    code = run_cli("calibrate", "room", "--rig", str(rig_path), "--points", str(pts), "--recording", str(rec),
                   "--pointer", "tool:0", "--json")
    out = capsys.readouterr().out
    assert code == 0, out
    rig = load_rig(rig_path)
    assert rig.tracker.calibration == "powerwall"
    assert rotation_angle_deg(rig.tracker.to_room.rotation, truth.rotation) < 0.1
    assert np.linalg.norm(rig.tracker.to_room.translation - truth.translation) < 0.001


def test_room_symmetric_markers_are_refused_as_ambiguous(tmp_path, capsys):
    truth = true_transform(2)
    rng = np.random.default_rng(4)
    corners = ROOM_POINTS[:4]
    rec = tmp_path / "corners.jsonl"
    write_recording(rec, [marker_frame(truth.inverse().apply(corners), rng) for _ in range(20)])
    pts = points_file(tmp_path / "points.toml", [(f"c{i}", p) for i, p in enumerate(corners)])
    code = run_cli("calibrate", "room", "--rig", str(lab_rig(tmp_path)), "--points", str(pts),
                   "--recording", str(rec), "--markers")
    assert code == 2
    assert "symmetric" in capsys.readouterr().err


def test_room_residual_over_threshold_is_refused_unless_forced(tmp_path, capsys):
    truth = true_transform(9)
    tracker = truth.inverse().apply(ROOM_POINTS)
    known = ROOM_POINTS.copy()
    known[4] += [0.0, 0.03, 0.0]                    # a point whose room coordinates are 3 cm off
    pts = points_file(tmp_path / "points.toml", [(f"p{i}", p) for i, p in enumerate(known)], tracker)
    rig_path = lab_rig(tmp_path)
    before = rig_path.read_text()
    assert run_cli("calibrate", "room", "--rig", str(rig_path), "--points", str(pts)) == 1
    out = capsys.readouterr().out
    assert "REFUSED" in out and "point 'p4'" in out
    assert rig_path.read_text() == before and not (tmp_path / "lab.toml.bak").exists()
    assert run_cli("calibrate", "room", "--rig", str(rig_path), "--points", str(pts), "--dry-run") == 0
    assert rig_path.read_text() == before
    assert run_cli("calibrate", "room", "--rig", str(rig_path), "--points", str(pts), "--force") == 0
    assert (tmp_path / "lab.toml.bak").read_text() == before
    assert "FORCED despite" in rig_path.read_text()
    load_rig(rig_path)


def test_shipped_rig_needs_out(tmp_path, capsys):
    pts = points_file(tmp_path / "points.toml", [(f"p{i}", p) for i, p in enumerate(ROOM_POINTS)], ROOM_POINTS)
    assert run_cli("calibrate", "room", "--rig", "wall", "--points", str(pts)) == 2
    assert "--out" in capsys.readouterr().err
    out = tmp_path / "mine.toml"
    assert run_cli("calibrate", "room", "--rig", "wall", "--points", str(pts), "--out", str(out)) == 0
    assert np.allclose(load_rig(out).tracker.to_room.rotation, np.eye(3), atol=1e-9)


# ---------------------------------------------------------------------------------------------
# glasses

def still_glasses(rotation=np.eye(3), position=(0.1, 1.5, 0.8), tracker_to_room=None, frames=240,
                  **markers) -> tuple[SimTracker, list]:
    class Still:
        def pose(self, t):
            return HeadPose(np.array(position), np.asarray(rotation))
    config = SimConfig(markers=MarkerModel(**markers), tracker_to_room=tracker_to_room or TrackerToRoom(), seed=21)
    st = SimTracker(Still(), config, ts_origin=0.0)
    return st, [st.frame(k).frame for k in range(frames)]


def sorted_layout(layout_mm):
    layout = np.asarray(layout_mm)
    return layout[np.lexsort((layout[:, 1], layout[:, 0]))]


def test_glasses_recovers_the_layout_within_half_a_millimetre():
    _, frames = still_glasses(noise_mm=0.5)
    result = calibrate_glasses(marker_frames(frames), RigidTransform(), count=5,
                               bodies=body_poses(frames, 0))
    err = np.linalg.norm(result.markers_mm - sorted_layout(DEFAULT_GLASSES_MM), axis=1)
    assert err.max() < 0.5
    assert not result.problems(expected=5)
    assert result.marker_rms_mm.max() < 1.0 and result.frames_used == 240
    # the simulator's 6d body frame is the layout frame: in_body is the identity
    assert rotation_angle_deg(result.in_body.rotation) < 0.1
    assert np.linalg.norm(result.in_body.translation) < 0.0005


def test_glasses_in_a_normal_mode_tracker_with_strays_and_dropouts():
    to_room = TrackerToRoom.normal((0.2, 0.0, 1.0))
    _, frames = still_glasses(tracker_to_room=to_room, noise_mm=0.5, stray=2, dropout=0.1, shuffle=True)
    result = calibrate_glasses(marker_frames(frames), RigidTransform(to_room.rotation, to_room.translation_m),
                               count=5)
    assert np.linalg.norm(result.markers_mm - sorted_layout(DEFAULT_GLASSES_MM), axis=1).max() < 0.5


def test_glasses_held_turned_keep_the_existing_frame():
    rot = head_rotation(math.radians(25), math.radians(-8), math.radians(4))
    st, frames = still_glasses(rotation=rot, noise_mm=0.5)
    rig = load_rig("wall")
    result = calibrate_glasses(marker_frames(frames), rig.tracker.to_room, count=5,
                               bodies=body_poses(frames, 0), keep_frame_mm=rig.glasses.markers_mm)
    assert np.linalg.norm(result.markers_mm - np.array(DEFAULT_GLASSES_MM), axis=1).max() < 0.5
    # without keep_frame the layout is in room axes as held: the layout turned by the hold rotation
    room = calibrate_glasses(marker_frames(frames), rig.tracker.to_room, count=5, bodies=body_poses(frames, 0))
    expected = sorted_layout(np.array(DEFAULT_GLASSES_MM) @ rot.T)
    assert np.linalg.norm(room.markers_mm - expected, axis=1).max() < 0.5
    # and in_body makes the 6d path agree with the 3d path for the new layout
    g = dataclasses.replace(rig.glasses, markers_mm=room.markers_mm, in_body=room.in_body)
    s6 = HeadSolver(g, dataclasses.replace(rig.head, source="6d"), rig.tracker)
    s3 = HeadSolver(g, dataclasses.replace(rig.head, source="3d"), rig.tracker)
    m6, m3 = s6.measure(frames[5]), s3.measure(frames[5])
    assert np.linalg.norm(np.subtract(m6.target, m3.target)) < 0.0015
    assert rotation_angle_deg(np.array(m6.rotation), np.array(m3.rotation)) < 1.0


def test_glasses_moving_a_little_is_fine():
    class Sway:
        base = StandingSway(seed=4)

        def pose(self, t):
            return self.base.pose(t)
    st = SimTracker(Sway(), SimConfig(markers=MarkerModel(noise_mm=0.5), seed=2), ts_origin=0.0)
    frames = [st.frame(k).frame for k in range(300)]
    result = calibrate_glasses(marker_frames(frames), RigidTransform(), count=5)
    # the sway turns the glasses by up to a few degrees: compare the shape (distances)
    d = lambda m: np.sort(np.linalg.norm(m[:, None] - m[None], axis=-1).ravel())
    assert np.abs(d(result.markers_mm) - d(np.array(DEFAULT_GLASSES_MM))).max() < 0.5


def test_loose_marker_fails_the_rigidity_check():
    _, frames = still_glasses(noise_mm=0.5)
    rng = np.random.default_rng(5)
    arrays = marker_frames(frames)
    loose = []
    for a in arrays:
        a = a.copy()
        i = int(np.argmin(a[:, 0]))               # the left temple marker wobbles by 3 mm
        a[i] += rng.normal(0, 0.003, 3)
        loose.append(a)
    result = calibrate_glasses(loose, RigidTransform(), count=5, tolerance_mm=15.0)
    assert any("scatter" in p and "marker 0" in p for p in result.problems(expected=5, tolerance_mm=4.0))


def test_glasses_errors():
    with pytest.raises(CalibrationError, match="no frames"):
        calibrate_glasses([], RigidTransform())
    with pytest.raises(CalibrationError, match="expected exactly 5"):
        calibrate_glasses([np.eye(3)] * 3, RigidTransform(), count=5)


def test_calibrate_glasses_command(tmp_path, capsys):
    st, frames = still_glasses(noise_mm=0.5, frames=120)
    rec = tmp_path / "glasses.jsonl"
    write_recording(rec, frames)
    rig_path = lab_rig(tmp_path)
    rig = load_rig(rig_path)
    # start from a wrong layout, as a lab would before calibrating
    save_rig(dataclasses.replace(rig, glasses=dataclasses.replace(rig.glasses, markers_mm=rig.glasses.markers_mm * 1.1)),
             rig_path, backup=False)
    assert run_cli("calibrate", "glasses", "--rig", str(rig_path), "--recording", str(rec), "--json") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == "written" and report["frames_used"] == 120
    new = load_rig(rig_path).glasses.markers_mm
    assert np.linalg.norm(new - sorted_layout(DEFAULT_GLASSES_MM), axis=1).max() < 0.5
    # the head solver identifies the glasses with the calibrated layout
    solver = HeadSolver.from_rig(load_rig(rig_path))
    m = solver.measure(frames[0]._replace(bodies=()))
    assert m is not None and m.markers == 5


def test_calibrate_glasses_refuses_the_wrong_count(tmp_path, capsys):
    _, frames = still_glasses(noise_mm=0.5, frames=40, occluded=frozenset({2}))
    rec = tmp_path / "four.jsonl"
    write_recording(rec, frames)
    rig_path = lab_rig(tmp_path)
    assert run_cli("calibrate", "glasses", "--rig", str(rig_path), "--recording", str(rec)) == 2
    assert "expected exactly 5" in capsys.readouterr().err
    assert run_cli("calibrate", "glasses", "--rig", str(rig_path), "--recording", str(rec), "--count", "4") == 0
    assert load_rig(rig_path).glasses.count == 4


# ---------------------------------------------------------------------------------------------
# screens

def rectangle(rot, origin, w, h):
    x, y = rot[:, 0], rot[:, 1]
    o = np.asarray(origin)
    return np.array([o, o + w * x, o + w * x + h * y, o + h * y])


@pytest.mark.parametrize("seed", range(10))
def test_fit_rectangle_recovers_a_screen(seed):
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=seed).as_matrix()
    w, h = rng.uniform(0.3, 4.0), rng.uniform(0.2, 3.0)
    corners = rectangle(rot, rng.uniform(-2, 2, 3), w, h)
    noisy = corners + rng.normal(0, 0.0005, corners.shape)
    r = fit_rectangle(noisy)
    assert np.linalg.norm(np.array(r.lower_left) - corners[0]) < 0.002
    assert np.linalg.norm(np.array(r.lower_right) - corners[1]) < 0.002
    assert np.linalg.norm(np.array(r.upper_left) - corners[3]) < 0.002
    assert r.width_m == pytest.approx(w, abs=0.002) and r.height_m == pytest.approx(h, abs=0.002)
    assert not r.problems()
    ll, lr, ul = map(np.array, (r.lower_left, r.lower_right, r.upper_left))
    assert abs((lr - ll) @ (ul - ll)) < 1e-12                      # exactly square


def test_fit_rectangle_reports_planarity_and_angles():
    corners = rectangle(np.eye(3), (-1.5, 0, 0), 3.0, 2.25)
    bent = corners.copy()
    bent[2] += [0, 0, 0.02]                                         # upper-right 20 mm off the wall
    r = fit_rectangle(bent)
    assert np.abs(r.planarity_mm).max() == pytest.approx(5.0, abs=0.01)   # 20 mm spread over 4 corners
    assert any("plane" in p for p in r.problems())
    skew = corners.copy()
    skew[3] += [0.1, 0, 0]                                          # upper-left 100 mm to the right
    r = fit_rectangle(skew)
    p = r.problems()
    assert any("angle at lower_left" in x for x in p) and any("fitted rectangle" in x for x in p)
    with pytest.raises(CalibrationError, match="order"):
        fit_rectangle(corners[[0, 2, 1, 3]])


def test_calibrate_screens_from_a_corners_file(tmp_path, capsys):
    truth = true_transform(4)
    rig_path = lab_rig(tmp_path, "cave")
    rig = load_rig(rig_path)
    rig = dataclasses.replace(rig, tracker=dataclasses.replace(rig.tracker, to_room=truth))
    save_rig(rig, rig_path, backup=False)
    front = rectangle(np.eye(3), (-1.49, 0.01, 0.002), 2.99, 2.38)
    floor = np.array([rig.screen("floor").lower_left, rig.screen("floor").lower_right,
                      rig.screen("floor").upper_right, rig.screen("floor").upper_left])
    lines = []
    for name, c in (("front", front), ("floor", floor)):
        tracker_mm = truth.inverse().apply(c) * 1000
        lines += ["[[screens]]", f'name = "{name}"',
                  "corners_tracker_mm = " + json.dumps(np.round(tracker_mm, 3).tolist()), ""]
    (tmp_path / "corners.toml").write_text("\n".join(lines))
    assert run_cli("calibrate", "screens", "--rig", str(rig_path), "--corners", str(tmp_path / "corners.toml")) == 0
    new = load_rig(rig_path)
    assert np.allclose(new.screen("front").lower_left, front[0], atol=1e-5)
    assert np.allclose(new.screen("front").upper_left, front[3], atol=1e-5)
    assert np.allclose(new.screen("floor").lower_right, floor[1], atol=1e-5)
    assert new.screen("left") == rig.screen("left")
    out = capsys.readouterr().out
    assert "screen 'front': 2.9900 x 2.3800 m" in out


def test_calibrate_screens_with_a_pointer_recording(tmp_path, capsys):
    rig_path = lab_rig(tmp_path)
    corners = rectangle(np.eye(3), (-1.48, 0.02, 0.0), 2.97, 2.21)
    rec = tmp_path / "corners.jsonl"
    write_recording(rec, tool_frames(corners, np.random.default_rng(8), noise_mm=0.5))
    assert run_cli("calibrate", "screens", "--rig", str(rig_path), "--pointer", "tool:0",
                   "--recording", str(rec), "--json") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["screens"]["wall"]["width_m"] == pytest.approx(2.97, abs=0.002)
    s = load_rig(rig_path).screen("wall")
    assert np.allclose(s.lower_left, corners[0], atol=0.002)


def test_calibrate_screens_refuses_a_bent_screen(tmp_path, capsys):
    rig_path = lab_rig(tmp_path)
    corners = rectangle(np.eye(3), (-1.5, 0.0, 0.0), 3.0, 2.25)
    corners[2] += [0.0, 0.0, 0.04]
    (tmp_path / "c.toml").write_text('[[screens]]\nname = "wall"\ncorners_room_m = '
                                     + json.dumps(corners.tolist()) + "\n")
    before = rig_path.read_text()
    assert run_cli("calibrate", "screens", "--rig", str(rig_path), "--corners", str(tmp_path / "c.toml")) == 1
    assert "out of their common plane" in capsys.readouterr().out
    assert rig_path.read_text() == before
    (tmp_path / "c.toml").write_text('[[screens]]\nname = "ceiling"\ncorners_room_m = '
                                     + json.dumps(corners.tolist()) + "\n")
    assert run_cli("calibrate", "screens", "--rig", str(rig_path), "--corners", str(tmp_path / "c.toml")) == 2
    assert "no screen 'ceiling'" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# measurement helpers and rig check

def test_still_periods_and_pointer_track():
    rng = np.random.default_rng(0)
    stops = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.0]])
    frames = tool_frames(stops, rng, hold_s=0.8, move_s=0.4)
    times = [k / 60 for k in range(len(frames))]
    t, p = pointer_track(frames, times, parse_pointer("tool:0"))
    periods = still_periods(t, p, radius_mm=3.0, min_duration_s=0.5)
    assert len(periods) == 3
    assert np.allclose([s.position for s in periods], stops, atol=0.0005)
    assert all(s.scatter_mm < 1.0 for s in periods)
    with pytest.raises(CalibrationError):
        parse_pointer("wand:1")
    assert parse_pointer("body:2", [0, 0, -120]).tip_m == (0.0, 0.0, -0.12)


def test_marker_cloud_averages_and_drops_strays():
    rng = np.random.default_rng(1)
    pts = ROOM_POINTS[:5]
    frames = [marker_frame(pts, rng, 0.5, stray=1) for _ in range(50)]
    means, scatter = marker_cloud(frames)
    assert len(means) == 5
    nearest = np.linalg.norm(means[:, None] - pts[None], axis=-1)
    assert sorted(nearest.argmin(axis=1).tolist()) == list(range(5))
    assert nearest.min(axis=1).max() < 0.0005
    assert scatter.max() < 1.5


def test_rig_check_command(tmp_path, capsys):
    assert run_cli("rig", "check", "wall") == 0
    assert "ok - rig 'wall'" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(open(load_rig("wall").source).read().replace("ipd_mm = 63.0", "ipd_mm = 2000.0"))
    assert run_cli("rig", "check", str(bad), "--json") == 2
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is False
    assert report["problems"] == [{"field": "glasses.ipd_mm",
                                   "reason": "2000 mm is outside the human range 40..85 mm"}]
    assert run_cli("rig", "list") == 0
    assert "cave" in capsys.readouterr().out
    assert run_cli("rig", "show", "laptop") == 0
    text = capsys.readouterr().out
    from vrfighter.rig.rigfile import parse_rig
    assert parse_rig(text) == load_rig("laptop")
