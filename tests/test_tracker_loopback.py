"""The simulated tracker over real sockets on loopback: stream, command channel, multicast, replay.

The other side is the rig's own drivers: ``vrfighter.drivers.receiver.Receiver`` (every datagram with its
arrival time through ``on_datagram``), ``vrfighter.drivers.dtrack.command.DTrackCommand`` and
``vrfighter.drivers.recording``. The simulator is deterministic per frame, so what it sent for frame ``fr``
is recomputed here and compared with what arrived.
"""

from __future__ import annotations

import base64
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from vrfighter.drivers.dtrack import parse
from vrfighter.drivers.dtrack.command import DTrackCommand
from vrfighter.drivers.receiver import Receiver
from vrfighter.drivers.recording import RecordingWriter
from vrfighter.runtime import cli
from vrfighter.sim.command_server import CommandServer, ControllerState
from vrfighter.sim.constellation import MarkerModel
from vrfighter.sim.head_motion import StandingSway, motion_from_name, read_head_csv
from vrfighter.sim.sender import UdpSender
from vrfighter.sim.tracker import SimConfig, SimTracker, run_stream, stream_items

REPO = Path(__file__).resolve().parents[1]
POS_TOL_MM = 5e-4 + 1e-9       # printed with 3 decimals
ROT_TOL = 5e-7 + 1e-12         # printed with 6 decimals


@contextmanager
def receiving(**kwargs):
    """A started Receiver and the list of ``(arrival, datagram)`` it fills (every datagram,
    superseded ones included)."""
    got: list[tuple[float, bytes]] = []
    rx = Receiver(port=kwargs.pop("port", 0), rcvbuf=1 << 20,
                  on_datagram=lambda data, arrival, source: got.append((arrival, data)), **kwargs)
    with rx:
        yield rx, got


def wait_for(got: list, count: int, timeout: float) -> list:
    end = time.monotonic() + timeout
    while len(got) < count and time.monotonic() < end:
        time.sleep(0.005)
    return list(got)


def quiet_for(got: list, seconds: float) -> bool:
    """True when nothing new arrives for ``seconds`` (after what was already in flight)."""
    before = len(got)
    time.sleep(seconds)
    return len(got) == before


def check_timing(ok: bool, detail: str) -> None:
    """Assert a timing property, unless the machine is overloaded: then timing says nothing about
    the simulator, and the check is skipped with the load in the reason (visible with -rs).
    Functional checks come before this in every test and always run."""
    if ok:
        return
    load = os.getloadavg()[0] / (os.cpu_count() or 1)
    if load > 1.0:
        pytest.skip(f"timing not checkable at load {load:.1f} per CPU: {detail}")
    raise AssertionError(detail)


def sim_cli() -> list[str]:
    """The `vrfighter sim-tracker` command line, as a child process's argv."""
    return [sys.executable, "-m", "vrfighter", "sim-tracker"]


def run_cli_in_process(argv: list[str]) -> int:
    args = cli.build_parser().parse_args(["sim-tracker", *argv])
    return args.func(args)


def run_in_thread(target, **kwargs) -> tuple[threading.Thread, dict]:
    result = {}

    def body():
        result["stats"] = target(**kwargs)

    thread = threading.Thread(target=body, daemon=True)
    thread.start()
    return thread, result


def test_cli_stream_60hz_for_2s_started_and_stopped_by_commands():
    """`vrfighter sim-tracker --wait-start`: nothing until 'tracking start', then 2 s at 60 Hz:
    frames in order, >= 95 % received, every decoded pose equal to what the simulator made;
    'tracking stop' ends the stream; messages are polled until 'ok'; SIGTERM prints the summary."""
    with receiving() as (rx, got):
        argv = sim_cli() + ["--port", str(rx.port), "--rate", "60", "--command-port", "0",
                            "--wait-start", "--motion", "dodge", "--seed", "5", "--noise-mm", "0.5"]
        proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            banner = proc.stderr.readline()
            found = re.search(r"commands on ([\d.]+):(\d+)", banner)
            assert found, banner + proc.stderr.read()
            with DTrackCommand(found[1], int(found[2]), timeout=2.0) as ctl:
                assert ctl.system_access() == "full"
                assert ctl.status_active() == "none"
                assert quiet_for(got, 0.2) and got == []             # waiting for the start
                ctl.tracking_start()
                time.sleep(2.0)
                records = list(got)
                assert ctl.status_active() == "mea"
                ctl.tracking_stop()
                time.sleep(0.05)                                     # what was in flight
                assert quiet_for(got, 0.15)                          # stopped
                messages = ctl.messages()
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=5)
        finally:
            if proc.poll() is None:
                proc.kill()
        stats = rx.stats()
    assert proc.returncode == 0, err
    assert re.search(r"sent \d+ datagrams in [\d.]+ s \([\d.]+ Hz\)", out), out
    assert [m.text for m in messages] == ["measurement started", "measurement stopped"]
    assert all(m.origin == "dtrack2" and m.status == "info" for m in messages)
    assert stats.out_of_order == 0 and stats.parse_errors == 0 and stats.oversize == 0

    frames = [parse(d) for _, d in records]
    assert all(f.ok for f in frames)
    frs = [f.fr for f in frames]
    assert frs == sorted(set(frs)), "frames out of order or duplicated"
    expected = int(2.0 * 60)
    assert len(frs) >= 0.95 * expected, f"received {len(frs)} of ~{expected}"

    # what the simulator sent for frame fr, recomputed (frames are pure functions of fr)
    config = SimConfig(rate_hz=60.0, markers=MarkerModel(noise_mm=0.5), seed=5)
    tracker = SimTracker(motion_from_name("dodge", seed=5), config)
    for f in frames:
        sim = tracker.frame(f.fr)
        body = f.body(0)
        assert np.allclose(body.pos_mm, sim.body.position * 1000.0, atol=POS_TOL_MM)
        assert np.allclose(body.rot_matrix, sim.body.rotation, atol=ROT_TOL)
        assert np.allclose([m.pos_mm for m in f.markers], sim.observation.positions * 1000.0, atol=POS_TOL_MM)
    # ts is exactly periodic; arrivals follow the schedule without drift. (Drift-freedom is proved
    # with a fake clock in test_sim_tracker; here robust statistics, since the machine may be busy.)
    ts = np.array([f.ts for f in frames])
    assert np.allclose(np.diff(ts) / np.diff(frs), 1 / 60.0, atol=2e-6)
    arrival = np.array([t for t, _ in records])
    residual = (arrival - arrival[0]) - (np.array(frs) - frs[0]) / 60.0
    quarter = len(residual) // 4
    drift = np.median(residual[-quarter:]) - np.median(residual[:quarter])
    period = np.median(np.diff(arrival) / np.diff(frs))
    spread = np.percentile(np.abs(residual - np.median(residual)), 50)
    check_timing(abs(drift) < 0.002 and abs(period - 1 / 60.0) < 5e-4 and spread < 0.002,
                 f"drift {drift * 1e3:.2f} ms over 2 s, median period {period * 1e3:.3f} ms, "
                 f"median deviation {spread * 1e3:.2f} ms")


def test_300hz_occlusion_and_noise_over_the_wire():
    """At 300 Hz with marker 2 occluded and 1 mm noise: the rate holds, the 3d line never has
    marker 2, and the sent markers scatter with the requested standard deviation."""
    quiet = StandingSway(sway_rms_m=(0, 0, 0), angle_rms_deg=(0, 0, 0))
    config = SimConfig(rate_hz=300.0, markers=MarkerModel(noise_mm=1.0, occluded=frozenset({2})), seed=8)
    tracker = SimTracker(quiet, config)
    with receiving() as (rx, got), UdpSender("127.0.0.1", rx.port) as tx:
        thread, result = run_in_thread(run_stream, items=stream_items(tracker), send=tx.send, duration_s=0.6)
        thread.join(3)
        records = wait_for(got, 180, 0.5)
    stats = result["stats"]
    assert stats.sent == 180 and len(records) >= 0.95 * 180
    true_mm = config.glasses.markers_in_room(quiet.pose(0.0)) * 1000.0
    residuals = []
    for _, data in records:
        sent = np.array([m.pos_mm for m in parse(data).markers])
        assert len(sent) == 4
        nearest = np.argmin(np.linalg.norm(true_mm[None] - sent[:, None], axis=2), axis=1)
        assert sorted(nearest) == [0, 1, 3, 4]
        residuals.append(sent - true_mm[[0, 1, 3, 4]])
    sd = np.concatenate(residuals).std()
    assert sd == pytest.approx(1.0, rel=0.08)        # >= 2,000 samples: standard error < 1.6 %
    check_timing(abs(stats.rate_hz - 300.0) < 9.0, f"sent at {stats.rate_hz:.1f} Hz")


def test_command_channel_gates_the_stream_in_process():
    """The command server stops and restarts a running stream; the frame counter keeps counting."""
    tracker = SimTracker(StandingSway(), SimConfig(rate_hz=100.0))
    state = ControllerState(tracking=True)
    stop = threading.Event()
    with receiving() as (rx, got), UdpSender("127.0.0.1", rx.port) as tx, \
            CommandServer(state, "127.0.0.1", 0) as server, \
            DTrackCommand("127.0.0.1", server.port, timeout=2.0) as ctl:
        thread, result = run_in_thread(run_stream, items=stream_items(tracker), send=tx.send,
                                       state=state, stop=stop)
        first = wait_for(got, 15, 1.0)
        ctl.tracking_stop()
        assert ctl.status_active() == "none"
        time.sleep(0.03)
        assert quiet_for(got, 0.15)
        stopped_at = len(got)
        ctl.tracking_start()
        again = wait_for(got, stopped_at + 15, 1.0)[stopped_at:]
        stop.set()
        thread.join(2)
    assert len(first) >= 15 and len(again) >= 15
    assert parse(again[0][1]).fr - parse(first[-1][1]).fr >= 15
    assert result["stats"].gated >= 10


def multicast_interface(group: str):
    """The interface over which this host's own multicast reaches a receiver, or a reason."""
    reasons = []
    for interface in ("127.0.0.1", None):
        try:
            with receiving(multicast_group=group, interface=interface) as (rx, got), \
                    UdpSender(group, rx.port, interface=interface) as tx:
                tx.send(b"probe")
                if wait_for(got, 1, 0.3):
                    return interface, None
            reasons.append(f"interface {interface or 'default'}: probe not looped back")
        except OSError as err:
            reasons.append(f"interface {interface or 'default'}: {err}")
    return None, "; ".join(reasons)


def test_multicast_on_loopback():
    group = "239.255.42.99"
    interface, reason = multicast_interface(group)
    if reason is not None:
        pytest.skip(f"the kernel does not deliver multicast to this host ({reason})")
    tracker = SimTracker(StandingSway(), SimConfig(rate_hz=100.0, seed=2))
    with receiving(multicast_group=group, interface=interface) as (rx, got), \
            UdpSender(group, rx.port, interface=interface) as tx:
        thread, _ = run_in_thread(run_stream, items=stream_items(tracker), send=tx.send, duration_s=0.5)
        thread.join(2)
        records = wait_for(got, 50, 0.5)
    frames = [parse(d) for _, d in records]
    assert len(frames) >= 0.95 * 50
    assert [f.fr for f in frames] == sorted({f.fr for f in frames})
    for f in frames:
        assert np.allclose(f.body(0).pos_mm, tracker.frame(f.fr).body.position * 1000, atol=POS_TOL_MM)


def test_replay_reproduces_datagrams_and_timing(tmp_path):
    """Record a jittery, lossy stream with the rig's recorder, replay it with
    `sim-tracker --replay`: the same bytes with the same spacing."""
    path = tmp_path / "take.jsonl"
    tracker = SimTracker(StandingSway(), SimConfig(rate_hz=100.0, jitter_ms=4.0, loss=0.1, seed=4))
    with RecordingWriter(path) as writer:
        rx = Receiver(port=0, on_datagram=writer.write)
        with rx, UdpSender("127.0.0.1", rx.port) as tx:
            thread, _ = run_in_thread(run_stream, items=stream_items(tracker), send=tx.send, duration_s=0.4)
            thread.join(2)
            time.sleep(0.05)
    recorded = [json.loads(line) for line in path.read_text().splitlines()[1:]]
    assert len(recorded) >= 25
    with receiving() as (rx, got):
        code = run_cli_in_process(["--replay", str(path), "--port", str(rx.port), "--command-port", "off",
                                   "--quiet", "--json"])
        replayed = wait_for(got, len(recorded), 0.5)
    assert code == 0
    assert [d for _, d in replayed] == [base64.b64decode(r["data"]) for r in recorded]
    want = np.array([r["t"] for r in recorded])
    got_t = np.array([t for t, _ in replayed])
    error = np.abs((got_t - got_t[0]) - (want - want[0]))
    # in one process (and on a busy machine) a garbage collection, the receiver thread or the
    # scheduler can delay a send by a few ms: robust statistics, and a bound on the worst
    check_timing(np.median(error) < 0.0015 and np.percentile(error, 90) < 0.004 and error.max() < 0.020,
                 f"replay timing error median {np.median(error) * 1e3:.2f} ms, "
                 f"90th percentile {np.percentile(error, 90) * 1e3:.2f} ms, max {error.max() * 1e3:.2f} ms")


def test_cli_duration_json_summary_and_truth(capsys, tmp_path):
    """A bounded run of the command (in process) ends by itself, reports what it sent and writes
    the ground truth as a head-pose CSV that reads back as a track."""
    with receiving() as (rx, got):
        code = run_cli_in_process(["--port", str(rx.port), "--rate", "100", "--duration", "0.3",
                                   "--command-port", "off", "--json", "--quiet", "--motion", "walk",
                                   "--seed", "3", "--truth", str(tmp_path / "truth.csv")])
        records = wait_for(got, 30, 0.5)
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["sent"] == 30 and summary["mode"] == "simulate"
    assert len(records) >= 29
    track = read_head_csv(tmp_path / "truth.csv")
    assert len(track.times) == 30 and track.duration == pytest.approx(0.29)
    walk = motion_from_name("walk", seed=3)
    assert np.allclose(track.positions[7], walk.pose(0.07).position, atol=1e-6)
    first = parse(records[0][1]).fr
    body = next(parse(d).body(0) for _, d in records if parse(d).fr == first + 7)
    assert np.allclose(body.pos_mm, track.positions[first + 7] * 1000, atol=2.0)
    check_timing(abs(summary["rate_hz"] - 100.0) < 3.0, f"sent at {summary['rate_hz']} Hz")


def test_cli_replay_errors(tmp_path, capsys):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"format": "something else"}\n')
    assert run_cli_in_process(["--replay", str(bad), "--quiet"]) == 2
    assert "bad.jsonl:1" in capsys.readouterr().err
    assert run_cli_in_process(["--replay", str(tmp_path / "none.jsonl"), "--quiet"]) == 2
    assert "--replay" in capsys.readouterr().err


def test_cli_command_port_in_use(capsys):
    blocker = socket.socket()
    blocker.bind(("127.0.0.1", 0))
    blocker.listen(1)
    try:
        code = run_cli_in_process(["--command-port", str(blocker.getsockname()[1]), "--duration", "0.1",
                                   "--quiet"])
    finally:
        blocker.close()
    assert code == 1
    assert "--command-port 0" in capsys.readouterr().err
