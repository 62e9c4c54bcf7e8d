"""`vrfighter run` end to end: simulated tracker over real UDP loopback, headless, scripted.

The main session (20 s, module fixture) runs the script below: eight strikes of the four kinds,
two character switches (the second mid-strike), and the glasses hidden for one second
(simulator occlusion) between strikes. The user sways in front of the laptop rig's screen.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import REPO

SCRIPT = """\
# eight strikes of the four kinds, two switches (the second mid-strike), tracking dropped 7-8 s
2.0  right_punch
3.8  left_punch
5.6  right_kick
9.4  left_kick
11.0 character tall
11.8 right_punch
12.0 character woman
13.8 left_kick
15.6 left_punch
17.4 right_kick
"""
KINDS = ["right_punch", "left_punch", "right_kick", "left_kick", "right_punch", "left_kick", "left_punch",
         "right_kick"]
LIMB = {"right_punch": "right_hand", "left_punch": "left_hand", "right_kick": "right_foot", "left_kick": "left_foot"}


def run_session(tmp_path, mocap_dir, name, **kw):
    from vrfighter.runtime.app.session import Session, SessionOptions
    options = SessionOptions(rig="laptop", sim=True, headless=True, data_dir=str(mocap_dir),
                             log_path=str(tmp_path / f"{name}.jsonl"), console=False, devices=False, **kw)
    return Session(options).run()


@pytest.fixture(scope="module")
def session(tmp_path_factory, mocap_dir):
    from vrfighter.runtime.app.report import write_report
    from vrfighter.runtime.app.sessionlog import read_log
    tmp = tmp_path_factory.mktemp("session")
    result = run_session(tmp, mocap_dir, "main", script_text=SCRIPT, duration_s=20.0, character="man",
                         hide=("7.0:8.0",))
    contents = read_log(result.log_path, strict=True)
    report = write_report(result.log_path, tmp / "report")
    return result, contents, report


def test_every_strike_is_a_hit_with_the_commanded_limb(session):
    result, log, _ = session
    starts = log.events("strike_start")
    assert [e["kind"] for e in starts] == KINDS
    assert [e["limb"] for e in starts] == [LIMB[k] for k in KINDS]
    selections = [e for e in log.events("selection") if e.get("applied")]
    assert [e["kind"] for e in selections] == KINDS          # the clip is of the commanded kind
    hits, misses = log.events("hit"), log.events("miss")
    assert misses == [] and len(hits) == 8
    assert [h["limb"] for h in hits] == [LIMB[k] for k in KINDS]
    for h in hits:
        assert h["error_m"] <= 0.03, h
        assert h["head_distance_m"] <= 0.12, h
    assert result.hits == 8 and result.strikes == 8


def test_character_switches_show_at_once_even_mid_strike(session):
    _, log, _ = session
    switches = log.events("character")
    assert [(e["previous"], e["character"], e["mid_strike"]) for e in switches] == [
        ("man", "tall", False), ("tall", "woman", True)]
    t_switch = switches[1]["t"]
    after = [f for f in log.frames if f["t"] >= t_switch]
    assert after[0]["character"] == "woman"          # the very frame of the command
    hit = [h for h in log.events("hit") if h["strike"] == 5][0]
    assert hit["character"] == "woman" and hit["error_m"] <= 0.03


def test_tracking_drop_is_lost_then_reacquired(session):
    _, log, _ = session
    lost = log.events("tracking_lost")
    back = [e for e in log.events("tracking_reacquired") if not e["first"]]
    assert len(lost) == 1 and len(back) == 1
    assert 7.0 < lost[0]["t"] < 7.6            # the head coasts 0.25 s before it is lost
    assert 8.0 <= back[0]["t"] < 8.3 and back[0]["lost_s"] == pytest.approx(back[0]["t"] - lost[0]["t"], abs=3e-6)
    held = [f for f in log.frames if lost[0]["t"] < f["t"] < back[0]["t"]]
    assert held and all(f["state"] == "hold" and f["head_status"] == "lost" for f in held)


def test_frame_timing_and_command_latency(session):
    result, log, _ = session
    frames = log.frames
    assert len(frames) > 0.9 * 20 * 60
    late = [f for f in frames if f["t"] > 1.0 and f.get("frame_ms") is not None and f["frame_ms"] > 50.0]
    assert late == []
    applied = [e for e in log.events("selection") if e.get("applied")]
    assert len(applied) == 8 and max(e["frames_after_command"] for e in applied) <= 1
    assert max(result.command_latency_frames) <= 1
    # every row has t; times increase
    ts = [r["t"] for r in log.rows]
    assert all(b >= a for a, b in zip(ts, ts[1:]))


def test_log_header_and_report(session):
    result, log, report = session
    h = log.header
    assert h["rig_file"].endswith("laptop.toml") and len(h["rig_sha256"]) == 64
    assert len(h["database_sha256"]) == 64 and h["character_library"].endswith("characters.toml")
    summary = json.loads((report.out_dir / "summary.json").read_text())
    assert summary["strikes"] == 8 and summary["hits"] == 8 and summary["misses"] == 0
    assert summary["hit_error_m"]["max"] <= 0.03
    assert summary["frame_time_ms"]["max"] < 100
    pngs = sorted(p.name for p in report.out_dir.glob("*.png"))
    assert len(pngs) >= 4 and all((report.out_dir / p).stat().st_size > 5000 for p in pngs)


def test_a_dodge_in_fixed_mode_is_a_miss(tmp_path, mocap_dir):
    from vrfighter.runtime.app.sessionlog import read_log
    from vrfighter.sim.head_motion import Dodge, ScriptedDodge, StandingSway
    rest = (0.0, 1.10, 0.6)      # the laptop rig's head rest position
    motion = ScriptedDodge((Dodge("left", 4.03, distance_m=0.4, rise_s=0.2, hold_s=2.0),), cycle_s=None,
                           base=StandingSway(centre=rest))
    script = "3.0 toggle_follow\n4.0 right_punch\n"
    result = run_session(tmp_path, mocap_dir, "dodge", script_text=script, duration_s=6.0, character="man",
                         motion=motion, render=False)
    log = read_log(result.log_path)
    assert log.events("hit") == []
    (miss,) = log.events("miss")
    assert miss["limb"] == "right_hand" and miss["reason"] == "dodged"
    assert miss["error_m"] <= 0.03                # it struck where the head was at the command
    assert miss["head_distance_m"] > 0.3          # and the head was 0.4 m away by then
    start = log.events("strike_start")[0]
    assert start["follow"] is False


def _wait_for_rows(path, t_min, timeout=90.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists():
            lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
            for line in reversed(lines[:-1]):
                try:
                    row = json.loads(line)
                except ValueError:
                    continue
                if row.get("t", 0) >= t_min:
                    return
                break
        time.sleep(0.1)
    raise AssertionError(f"no log row past {t_min} s in {timeout} s")


def _spawn(tmp_path, mocap_dir, log, *extra):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("DISPLAY", None)
    return subprocess.Popen([sys.executable, "-m", "vrfighter", "--data", str(mocap_dir), "run", "--sim",
                             "--headless", "--no-render", "--log", str(log), "--no-report", "--json", *extra],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_kill_9_leaves_the_log_readable_up_to_the_last_second(tmp_path, mocap_dir):
    from vrfighter.runtime.app.sessionlog import read_log
    log = tmp_path / "killed.jsonl"
    proc = _spawn(tmp_path, mocap_dir, log, "--commands", str(REPO / "runtime/app/scripts/demo.txt"))
    try:
        _wait_for_rows(log, 3.0)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    contents = read_log(log)
    assert contents.header["format"] == "vrfighter-session"
    last = contents.rows[-1]["t"]
    assert last >= 3.0 - 1e-6
    frames = contents.frames
    assert frames and frames[-1]["t"] >= last - 1.0       # frame rows right up to the end
    assert any(e["command"] == "right_punch" for e in contents.events("command"))


def test_sigterm_and_quit_shut_down_cleanly(tmp_path, mocap_dir):
    from vrfighter.runtime.app.sessionlog import read_log
    log = tmp_path / "term.jsonl"
    proc = _spawn(tmp_path, mocap_dir, log)
    try:
        _wait_for_rows(log, 1.5)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert json.loads(out)["stop"] == "SIGTERM"
    lines = log.read_text().splitlines()
    json.loads(lines[-1])                         # the last line is whole: the log was closed cleanly
    assert read_log(log, strict=True).frames

    log = tmp_path / "int.jsonl"
    proc = _spawn(tmp_path, mocap_dir, log)
    try:
        _wait_for_rows(log, 1.5)
        proc.send_signal(signal.SIGINT)           # Ctrl-C
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert json.loads(out)["stop"] == "Ctrl-C"
    json.loads(log.read_text().splitlines()[-1])

    result = run_session(tmp_path, mocap_dir, "quit", script_text="1.0 quit\n", render=False)
    assert result.stop_reason == "quit" and 1.0 <= result.duration_s < 3.0
    assert read_log(result.log_path, strict=True).events("command")[-1]["command"] == "quit"


def test_bad_script_and_rig_are_clear_errors(tmp_path, mocap_dir):
    from vrfighter.runtime.app.commands import ScriptError
    from vrfighter.runtime.app.session import SessionError
    with pytest.raises(ScriptError, match="<script>:2"):
        run_session(tmp_path, mocap_dir, "bad", script_text="1.0 right_punch\n2.0 uppercut\n")
    with pytest.raises(SessionError, match="rig"):
        _bad_rig(tmp_path, mocap_dir)


def _bad_rig(tmp_path, mocap_dir):
    from vrfighter.runtime.app.session import Session, SessionOptions
    return Session(SessionOptions(rig=str(tmp_path / "missing.toml"), sim=True, headless=True,
                                  data_dir=str(mocap_dir), console=False, devices=False)).run()


def test_follow_animator_places_the_body_in_the_room():
    """The stage placement: the fighter's root is base ∘ A, and base_for inverts compose."""
    from vrfighter.runtime.app.animator import base_for, compose
    from vrfighter.runtime.app.fighter import RootPose
    root = RootPose((0.3, 0.0, -1.2), 0.7)
    for origin, facing in [((0.0, 0.0), (0.0, 1.0)), ((0.2, -0.4), (np.sin(-1.1), np.cos(-1.1)))]:
        base = base_for(root, origin, facing)
        back = compose(base, origin, facing)
        assert back.position == pytest.approx(root.position, abs=1e-12)
        assert back.yaw == pytest.approx(root.yaw, abs=1e-12)


def test_trigger_markers_go_out_for_the_strike_events(tmp_path, mocap_dir):
    """A serial trigger (pyserial's loop:// port) in the rig file: the strike's command, its
    motion start, its hit and a supervisor mark each send their byte, logged in the frame rows
    at the time they happened."""
    from vrfighter.runtime.app.session import Session, SessionOptions
    from vrfighter.runtime.app.sessionlog import read_log
    rig = tmp_path / "laptop-trigger.toml"
    rig.write_text((REPO / "calibration/rigs/laptop.toml").read_text()
                   + '\n[devices.trigger]\nenabled = true\nport = "loop://"\nbaudrate = 115200\n')
    options = SessionOptions(rig=str(rig), sim=True, headless=True, render=False, data_dir=str(mocap_dir),
                             character="man", log_path=str(tmp_path / "trigger.jsonl"), console=False,
                             script_text="2.0 right_punch\n4.0 mark\n", duration_s=5.0)
    result = Session(options).run()
    log = read_log(result.log_path, strict=True)
    markers = [m for f in log.frames for m in f.get("triggers", ())]
    assert [m[0] for m in markers] == ["strike_commanded", "strike_start", "hit", "mark"]
    assert [m[1] for m in markers] == [1, 2, 3, 6]
    assert all(m[3] is not None and m[4] is None for m in markers)      # written, no error
    when = {"strike_commanded": log.events("strike_start")[0]["t"], "hit": log.events("hit")[0]["t"]}
    for m in markers:
        if m[0] in when:
            assert abs(m[2] - when[m[0]]) < 0.02


def test_wall_mode_starts_the_controller_and_takes_only_its_datagrams(tmp_path, mocap_dir):
    """Without --sim: the rig's tracker port and allowed hosts, `dtrack2 tracking start` to the
    rig's controller at start and `stop` at the end. A fake controller on loopback (the
    simulator's command server and sender) streams only while its measurement runs; a stranger
    sending from another address is dropped and counted."""
    import threading
    from vrfighter.sim.command_server import CommandServer, ControllerState
    from vrfighter.sim.head_motion import StandingSway
    from vrfighter.sim.sender import UdpSender
    from vrfighter.sim.tracker import SimTracker, run_stream, stream_items
    from vrfighter.runtime.app.session import Session, SessionOptions
    from vrfighter.runtime.app.sessionlog import read_log

    state = ControllerState(tracking=False)
    changes = []
    state.on_change = changes.append
    stop = threading.Event()
    with CommandServer(state, "127.0.0.1", 0) as server:
        text = (REPO / "calibration/rigs/wall.toml").read_text()
        text = text.replace('allowed_hosts = []', 'allowed_hosts = ["127.0.0.1"]')
        text = text.replace('controller = "192.168.0.10"', 'controller = "127.0.0.1"')
        text = text.replace("command_port = 50105", f"command_port = {server.port}")
        rig = tmp_path / "wall-test.toml"
        rig.write_text(text)
        threads = []

        def on_frame(session, k, t):
            if k == 0:
                tracker = SimTracker(StandingSway(centre=(0.0, 1.65, 1.5)))
                sender = UdpSender("127.0.0.1", session.receiver.port)
                th = threading.Thread(target=run_stream, args=(stream_items(tracker), sender.send),
                                      kwargs={"state": state, "stop": stop}, daemon=True)
                th.start()
                threads.append((th, sender))
                # a stranger (another loopback address) is not the controller
                stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                try:
                    stranger.bind(("127.0.0.2", 0))
                    stranger.sendto(b"fr 1\r\n6dcal 1\r\n", ("127.0.0.1", session.receiver.port))
                    threads.append((None, stranger))
                except OSError:
                    stranger.close()

        options = SessionOptions(rig=str(rig), sim=False, headless=True, render=False, data_dir=str(mocap_dir),
                                 character="man", log_path=str(tmp_path / "wall.jsonl"), console=False,
                                 devices=False, port=0, script_text="2.0 left_punch\n", duration_s=4.0)
        session = Session(options, on_frame=on_frame)
        result = session.run()
        stop.set()
        for th, sock in threads:
            if th is not None:
                th.join(2.0)
            sock.close()
        stats = session.receiver.stats()
    assert changes == [True, False]               # started at the beginning, stopped at the end
    assert any("measurement started" in n for n in result.errors)
    log = read_log(result.log_path, strict=True)
    assert log.header["mode"] == "tracker"
    assert [e["first"] for e in log.events("tracking_reacquired")] == [True]
    (hit,) = log.events("hit")
    assert hit["limb"] == "left_hand" and hit["error_m"] <= 0.03
    stranger_sent = any(sock is not None and th is None for th, sock in threads)
    assert stranger_sent or not sys.platform.startswith("linux")      # 127.0.0.2 is loopback on Linux
    if stranger_sent:
        assert stats.rejected_sources >= 1


def test_the_summary_times_the_start_up_from_the_process_start(session):
    """The first rendered frame comes after each set-up step, all counted from the process start."""
    result, _, _ = session
    summary = result.summary()
    steps = summary["startup_s"]
    assert list(steps) == ["session", "database", "render_ready", "first_frame"]
    assert summary["first_frame_s"] == steps["first_frame"]
    assert 0 <= steps["session"] <= steps["database"] <= steps["render_ready"] <= steps["first_frame"]


def test_process_age_from_a_proc_file_system(tmp_path):
    import os

    from vrfighter.runtime.app.startup import process_age

    hz = os.sysconf("SC_CLK_TCK")
    (tmp_path / "self").mkdir()
    # field 22 (start time) is 20 fields after the command name, which may hold spaces and parentheses
    (tmp_path / "self" / "stat").write_text("42 (odd (name) x) S " + " ".join(["0"] * 18) + f" {hz * 100} 0 0\n")
    (tmp_path / "uptime").write_text("101.50 3.00\n")
    assert process_age(tmp_path) == pytest.approx(1.5)
    assert process_age(tmp_path / "missing") is None
    assert 0 <= process_age() < 3600 * 24 * 365
