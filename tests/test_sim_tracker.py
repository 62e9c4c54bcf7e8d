"""The simulated controller's frames (pure, no sockets) and the pacing loop (with a fake clock)."""

from __future__ import annotations

import argparse
import math
import threading

import numpy as np
import pytest

from vrfighter.drivers.dtrack import parse, rot_matrix
from vrfighter.runtime import cli
from vrfighter.runtime.cli import cmd_sim  # build_config, unit-tested below
from vrfighter.sim.constellation import MarkerModel, Occlusion, parse_occlusion
from vrfighter.sim.head_motion import RandomWalk, ScriptedDodge, StandingSway
from vrfighter.sim.room import TrackerToRoom
from vrfighter.sim.sender import frame_offsets, run_paced
from vrfighter.sim.tracker import SimConfig, SimTracker, euler_deg_from_matrix, replay_items, stream_items


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def dtrack_euler_matrix(a1, a2, a3):
    """dtrack.md: R = Rx(a1) Ry(a2) Rz(a3), angles in degrees in the printed order."""
    return rx(math.radians(a1)) @ ry(math.radians(a2)) @ rz(math.radians(a3))


def test_euler_convention_matches_the_manuals_6df_example():
    # dtrack.md section 4, the 6df line: angles 19.6522 -57.3530 116.5992 with this matrix
    rot = (-0.241543, 0.968868, -0.054332, -0.482366, -0.168461, -0.859619, -0.842010, -0.181427, 0.508039)
    angles = euler_deg_from_matrix(rot_matrix(rot))
    assert angles == pytest.approx((19.6522, -57.3530, 116.5992), abs=2e-4)


def test_frames_decode_to_what_was_simulated():
    tracker = SimTracker(ScriptedDodge(), SimConfig(rate_hz=60.0, seed=3), ts_origin=86399.5)
    for k in (0, 1, 29, 30, 75, 301):
        sim = tracker.frame(k)
        frame = parse(sim.datagram)
        assert frame.ok, frame.errors
        assert frame.fr == k
        assert frame.ts == pytest.approx((86399.5 + k / 60.0) % 86400.0, abs=5e-7)   # wraps at midnight
        assert frame.bodies_calibrated == 1
        body = frame.body(0)
        assert body.quality == 1.0
        assert np.allclose(body.pos_mm, sim.body.position * 1000.0, atol=5e-4 + 1e-9)
        assert np.allclose(body.rot_matrix, sim.body.rotation, atol=5e-7 + 1e-12)
        assert np.allclose(dtrack_euler_matrix(*body.euler_deg), body.rot_matrix, atol=1e-5)
        assert [m.id for m in frame.markers] == [1, 2, 3, 4, 5]
        assert np.allclose([m.pos_mm for m in frame.markers], sim.observation.positions * 1000.0, atol=5e-4 + 1e-9)
        # the reported body is within the noise of the truth
        assert np.linalg.norm(sim.body.position - sim.truth.position) < 0.002
    assert sim.datagram.endswith(b"\r\n") and b"\r\n6d 1 [0 1.000][" in sim.datagram


def test_frames_are_pure_functions_of_k():
    a = SimTracker(RandomWalk(seed=4), SimConfig(seed=9), ts_origin=0.0)
    b = SimTracker(RandomWalk(seed=4), SimConfig(seed=9), ts_origin=0.0)
    assert [b.frame(k).datagram for k in (5, 3, 1)] == [a.frame(k).datagram for k in (5, 3, 1)]
    c = SimTracker(RandomWalk(seed=4), SimConfig(seed=10), ts_origin=0.0)
    assert c.frame(5).datagram != a.frame(5).datagram


def test_noise_free_body_is_the_truth_in_the_tracker_frame():
    config = SimConfig(markers=MarkerModel(noise_mm=0.0), tracker_to_room=TrackerToRoom.normal())
    tracker = SimTracker(StandingSway(seed=1), config, ts_origin=0.0)
    sim = tracker.frame(10)
    truth = tracker.truth_in_tracker(10)
    assert np.allclose(sim.body.position, truth.position, atol=1e-12)
    assert np.allclose(sim.body.rotation, truth.rotation, atol=1e-12)
    body = parse(sim.datagram).body(0)
    assert body.pos_mm[2] == pytest.approx(1650.0, abs=30.0)          # Normal calibration: Z up
    assert body.pos_mm[1] == pytest.approx(-2000.0, abs=30.0)         # the user is at tracker -Y


def test_noise_in_the_sent_markers_has_the_requested_sd():
    config = SimConfig(markers=MarkerModel(noise_mm=2.0))
    quiet = StandingSway(sway_rms_m=(0, 0, 0), angle_rms_deg=(0, 0, 0))
    tracker = SimTracker(quiet, config, ts_origin=0.0)
    true_mm = config.glasses.markers_in_room(quiet.pose(0.0)) * 1000.0
    residuals = []
    for k in range(600):
        frame = parse(tracker.frame(k).datagram)
        residuals.append(np.array([m.pos_mm for m in frame.markers]) - true_mm)
    sd = np.concatenate(residuals).std()
    assert sd == pytest.approx(2.0, rel=0.05)       # 9,000 samples: standard error 0.75 %


def test_occlusion_in_the_sent_frame():
    config = SimConfig(markers=MarkerModel(noise_mm=0.0, occluded=frozenset({0, 4})))
    tracker = SimTracker(StandingSway(), config, ts_origin=0.0)
    sim = tracker.frame(3)
    frame = parse(sim.datagram)
    true_mm = config.glasses.markers_in_room(sim.truth) * 1000.0
    sent = np.array([m.pos_mm for m in frame.markers])
    assert len(sent) == 3
    nearest = [int(np.argmin(np.linalg.norm(true_mm - p, axis=1))) for p in sent]
    assert sorted(nearest) == [1, 2, 3]
    assert np.allclose(frame.body(0).pos_mm, sim.truth.position * 1000.0, atol=1e-3)
    # with three markers hidden the glasses are not tracked: "6d 0", markers still sent
    config = SimConfig(markers=MarkerModel(noise_mm=0.0, occluded=frozenset({0, 1, 4})))
    frame = parse(SimTracker(StandingSway(), config, ts_origin=0.0).frame(3).datagram)
    assert frame.bodies == () and len(frame.markers) == 2 and frame.bodies_calibrated == 1


def test_occlusion_windows_hide_markers_at_the_configured_times():
    config = SimConfig(rate_hz=100.0, markers=MarkerModel(noise_mm=0.0),
                       occlusions=(Occlusion(0.5, 0.8), Occlusion(1.0, 1.2, frozenset({0, 1}))))
    tracker = SimTracker(StandingSway(), config, ts_origin=0.0)
    counts = {k: len(parse(tracker.frame(k).datagram).markers) for k in (49, 50, 79, 80, 99, 100, 119, 120)}
    assert counts == {49: 5, 50: 0, 79: 0, 80: 5, 99: 5, 100: 3, 119: 3, 120: 5}
    assert parse(tracker.frame(60).datagram).bodies == ()           # nothing seen: not tracked
    assert parse(tracker.frame(110).datagram).body(0) is not None    # 3 markers: still tracked
    # the noise of the other frames does not depend on the windows (one generator per frame)
    plain = SimTracker(StandingSway(), SimConfig(rate_hz=100.0, markers=MarkerModel(noise_mm=0.0)), ts_origin=0.0)
    assert plain.frame(90).datagram == tracker.frame(90).datagram
    with pytest.raises(ValueError, match="end must follow"):
        Occlusion(2.0, 1.0)
    assert parse_occlusion("2:2.5") == Occlusion(2.0, 2.5)
    assert parse_occlusion("1:3:0,4").markers == {0, 4}
    with pytest.raises(ValueError, match="START:END"):
        parse_occlusion("1")
    with pytest.raises(ValueError, match="occluded"):
        SimConfig(occlusions=(Occlusion(0, 1, frozenset({7})),))


def test_loss_and_jitter_are_seeded_per_frame():
    tracker = SimTracker(StandingSway(), SimConfig(loss=0.25, jitter_ms=4.0, seed=2), ts_origin=0.0)
    frames = [tracker.frame(k) for k in range(1000)]
    assert np.mean([not f.send for f in frames]) == pytest.approx(0.25, abs=0.045)   # 3.3 sigma
    delays = np.array([f.delay_s for f in frames])
    assert delays.min() >= 0.0 and delays.max() <= 0.004 and delays.mean() == pytest.approx(0.002, abs=2e-4)


def test_config_validation():
    with pytest.raises(ValueError, match="rate"):
        SimConfig(rate_hz=301)
    with pytest.raises(ValueError, match="occluded"):
        SimConfig(markers=MarkerModel(occluded=frozenset({5})))
    with pytest.raises(ValueError, match="loss"):
        SimConfig(loss=1.5)


class FakeClock:
    """A monotonic clock that only moves when slept on, plus a fixed cost per send."""

    def __init__(self, send_cost=0.0):
        self.now = 100.0
        self.send_cost = send_cost

    def __call__(self):
        return self.now

    def sleep(self, s):
        self.now += s


def test_paced_sends_do_not_drift():
    clock = FakeClock()
    sent = []

    def send(payload):
        sent.append((clock.now, payload))
        clock.now += 0.003          # every send costs 3 ms; the schedule must absorb it

    items = ((t, (lambda t=t: f"{t:.4f}".encode())) for t in frame_offsets(60.0))
    stats = run_paced(items, send, duration_s=10.0, clock=clock, sleep=clock.sleep)
    assert stats.sent == 600
    times = np.array([t for t, _ in sent]) - 100.0
    assert np.allclose(times, np.arange(600) / 60.0, atol=1e-9)


def test_paced_gate_loss_late_skip_and_stop():
    clock = FakeClock()
    stop = threading.Event()
    out = []
    open_gate = {"on": True}

    def make(k):
        return None if k % 10 == 0 else bytes([k % 256])

    def items():
        for k, t in enumerate(frame_offsets(100.0)):
            if k == 50:
                open_gate["on"] = False
            if k == 60:
                open_gate["on"] = True
            if k == 70:
                clock.now += 0.505    # the process stalls for half a second
            if k == 150:
                stop.set()
            yield t, (lambda k=k: make(k))

    stats = run_paced(items(), out.append, gate=lambda: open_gate["on"], stop=stop,
                      skip_late_s=0.02, clock=clock, sleep=clock.sleep)
    assert stats.gated == 10
    assert stats.late_skipped == 48        # frames 70..117 were more than 20 ms late
    assert stats.lost == 15 - 1 - 5        # k % 10 == 0, minus the gated 50 and the skipped 70..110
    assert stats.sent == len(out) == 150 - stats.gated - stats.late_skipped - stats.lost


def test_stream_and_replay_items():
    tracker = SimTracker(StandingSway(), SimConfig(rate_hz=100.0, loss=0.5, seed=1), ts_origin=0.0)
    seen = []
    gen = stream_items(tracker, on_frame=seen.append)
    made = [next(gen) for _ in range(20)]
    assert [round(t, 9) for t, _ in made] == [k / 100.0 for k in range(20)]
    payloads = [make() for _, make in made]
    assert [p is None for p in payloads] == [not s.send for s in seen]
    assert payloads[[s.send for s in seen].index(True)] == seen[[s.send for s in seen].index(True)].datagram
    records = [(5.0, b"a"), (5.25, b"b"), (6.0, b"c")]
    assert [(t, m()) for t, m in replay_items(records)] == [(0.0, b"a"), (0.25, b"b"), (1.0, b"c")]
    assert list(replay_items([])) == []


def run_cli(argv):
    try:
        args = cli.build_parser().parse_args(argv)
    except SystemExit as stop:   # checked at the edge by argparse (runtime/cli/args.py): exit 2
        return stop.code
    return args.func(args)


@pytest.mark.parametrize("argv, message", [
    (["--occlude", "7"], "--occlude"),
    (["--rate", "500"], "rate"),
    (["--command-port", "x"], "--command-port"),
    (["--motion", "nowhere.csv"], "sway, dodge, walk"),
    (["--multicast", "10.0.0.1"], "--multicast"),
    (["--duration", "-1"], "--duration"),
    (["--loss", "2"], "loss"),
    (["--hide", "3:1"], "--hide"),
    (["--hide", "1:2:9"], "--hide"),
    (["--wait-start", "--command-port", "off"], "--wait-start"),
])
def test_cli_rejects_bad_options(argv, message, capsys):
    assert run_cli(["sim-tracker", "--quiet", *argv]) == 2
    assert message in capsys.readouterr().err


def test_cli_layout_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[glasses]\nmarkers_mm = [[0, 0, 0], [1, 0, 0]]\n")
    assert run_cli(["sim-tracker", "--quiet", "--layout", str(bad)]) == 2
    assert "glasses.markers_mm" in capsys.readouterr().err
    good = tmp_path / "good.toml"
    good.write_text("[glasses]\nbody_id = 3\nmarkers_mm = [[0, 0, 0], [100, 0, 0], [0, 60, 0], [0, 0, 40]]\n")
    args = argparse.Namespace(layout=str(good), body_id=None, occlude="3", hide=["1:2", "3:4:0,1"],
                              noise_mm=0.5, dropout=0.0,
                              stray=0, shuffle_markers=False, rate=60.0, calibration="normal",
                              no_markers=False, loss=0.0, jitter_ms=0.0, seed=0)
    config = cmd_sim.build_config(args)
    assert config.glasses.count == 4 and config.glasses.body_id == 3
    assert config.markers.occluded == {3}
    assert [(o.start_s, o.end_s, o.markers) for o in config.occlusions] == [(1.0, 2.0, None), (3.0, 4.0, {0, 1})]
    assert np.allclose(config.tracker_to_room.rotation, TrackerToRoom.normal().rotation)
