"""The session's tracker watch (pure, a fake clock), its console and HUD texts, the allow-list the
rig file resolves when it loads, and the receiver it picks for IPv6 entries (loopback only)."""

from __future__ import annotations

import socket
import time

import pytest

from conftest import REPO

from vrfighter.drivers.dtrack import parse
from vrfighter.drivers.receiver import Received
from vrfighter.rig.rigfile import RigFileError, parse_rig
from vrfighter.runtime.app.console import StatusBoard
from vrfighter.runtime.app.tracker_watch import TrackerWatch, listen_interface, source_filter
from vrfighter.runtime.render.hud import HudState

DATAGRAM = (b"fr 7\r\nts2 1700000000 500000 1200\r\n3d 2 [0 1.000][1 2 3][1 1.000][4 5 6]\r\n"
            b"st 2 [0 3][6 1 2] [1 5][0 0 0 1 0]\r\n")
WALL = (REPO / "calibration/rigs/wall.toml").read_text()


def wall_with(**tracker) -> str:
    """wall.toml with some [tracker] lines replaced (values as TOML text)."""
    lines = []
    for line in WALL.splitlines():
        key = line.split("=", 1)[0].strip()
        if key in tracker and "=" in line:
            line = f"{key} = {tracker.pop(key)}"
        lines.append(line)
    at = lines.index("[tracker]") + 1
    lines[at:at] = [f"{key} = {value}" for key, value in tracker.items()]   # keys wall.toml leaves out
    return "\n".join(lines) + "\n"


def received(arrival: float, seq: int = 1) -> Received:
    return Received(parse(DATAGRAM), arrival, ("127.0.0.1", 50107), DATAGRAM, seq)


def watch_at(started: float = 100.0, **kw) -> TrackerWatch:
    rig = parse_rig(wall_with(controller='"127.0.0.1"'))
    sources = source_filter(rig.tracker, sim=False)
    return TrackerWatch(None, sources, started, port=5000, **kw)


def test_silent_from_the_start_then_back_then_silent_again():
    w = watch_at()
    assert [e[0] for e in w.tick(101.9)] == ["tracker_status"]    # within the 2 s grace: no alarm
    (name, fields), = [e for e in w.tick(102.05) if e[0] != "tracker_status"]
    assert name == "tracker_silent" and w.silent
    for text in ("UDP port 5000", "all interfaces", "accepting 127.0.0.1", "not measuring", "firewall",
                 "another port", "allow-list"):
        assert text in fields["message"], text
    assert fields["port"] == 5000 and fields["alarm"] in fields["message"]
    assert w.alarm_text() and w.alarm_lines()[0] == "TRACKER ALARM"
    assert all(len(line) <= 64 for line in w.alarm_lines())
    assert [e for e in w.tick(102.5) if e[0] != "tracker_status"] == []   # said once
    events = w.tick(103.0, received(103.0))
    assert [e[0] for e in events if e[0] != "tracker_status"] == ["tracker_back"]
    assert not w.silent and w.alarm_lines() == ()
    for k in range(1, 30):                                       # 60 Hz for half a second
        assert [e for e in w.tick(103 + k / 60, received(103 + k / 60, k + 1)) if e[0] != "tracker_status"] == []
    status = w.status_fields(103.5)
    assert status["state"] == "ok" and status["markers"] == 2 and status["latency_ms"] == 1.2
    assert status["st"]["cameras"] == 6 and status["st"]["warnings"] == 1
    assert status["rate_hz"] == pytest.approx(30, abs=2)         # 30 datagrams in the 1 s window
    events = w.tick(104.6)                                       # 1.1 s after the last one
    assert "tracker_silent" in [e[0] for e in events]
    assert "no tracker data for 1.1 s" in w.alarm_text()
    summary = w.summary(105.0)
    assert summary["ever_received"] and summary["silences"] == 2 and summary["datagrams"] == 30


def test_a_status_row_once_a_second_and_a_never_delivered_summary():
    w = watch_at()
    names = [n for k in range(0, 181) for n, _ in w.tick(100 + k / 60)]
    assert names.count("tracker_status") == 3 and names.count("tracker_silent") == 1
    summary = w.summary(103.0)
    assert summary["ever_received"] is False
    assert summary["message"].startswith("the tracker never delivered: no datagram on UDP port 5000 in 3.0 s")


def test_console_panel_and_hud_show_the_alarm_and_the_controller_status():
    w = watch_at()
    board = StatusBoard()
    w.tick(102.1)
    w.update_board(board, 102.1)
    board.apply("tracker_silent", {"t": 2.1, "port": 5000})
    text = board.render()
    assert "ALARM" in text and "UDP port 5000" in text and "TRACKER SILENT on UDP port 5000" in text
    assert all(len(line) <= 78 for line in text.splitlines())
    for k in range(10):
        w.tick(103 + k / 60, received(103 + k / 60, k + 1))
    w.update_board(board, 103.2)
    text = " ".join(board.render().split())        # the detail wraps over lines
    assert "ALARM" not in text
    assert "markers 2" in text and "st 6 cameras 1 bodies 2 markers (1 warnings)" in text
    assert "ts2 delay 1.2 ms" in text
    hud = HudState(12.0, "lost", "guard", "man", None, alarm=("TRACKER ALARM", "no tracker data"))
    assert hud.lines()[-2:] == ["TRACKER ALARM", "no tracker data"]
    assert HudState().lines()[-1].startswith("strike error")


def test_start_lines_say_where_and_warn_for_any():
    w = watch_at()
    assert w.start_lines() == ["tracker: listening on UDP port 5000, all interfaces (IPv4), accepting "
                               "datagrams from 127.0.0.1"]
    rig = parse_rig(wall_with(allowed_hosts='["any"]'))
    assert rig.tracker.resolved_sources == ("any",)
    anyone = TrackerWatch(None, source_filter(rig.tracker, sim=False), 0.0, port=5000)
    lines = anyone.start_lines()
    assert len(lines) == 2 and lines[1].startswith('warning: tracker.allowed_hosts = ["any"]')


def test_the_rig_resolves_its_senders_when_it_loads():
    wall = parse_rig(WALL)
    assert wall.tracker.controller and wall.tracker.resolved_sources == (wall.tracker.controller,)
    assert wall.warnings == ()
    names = parse_rig(wall_with(allowed_hosts='["localhost", "::1", "::ffff:127.0.0.2"]'))
    assert set(names.tracker.resolved_sources) >= {"127.0.0.1", "::1", "127.0.0.2"}
    nobody = parse_rig(wall_with(controller='""'))
    assert nobody.tracker.resolved_sources == ()
    assert any("accepts tracker data from no host" in w for w in nobody.warnings)
    with pytest.raises(RigFileError) as info:
        parse_rig(wall_with(allowed_hosts='["127.0.0.1", "no-such-host.invalid"]'), "lab.toml")
    assert [p.field for p in info.value.problems] == ["tracker.allowed_hosts[1]"]
    assert "'no-such-host.invalid' does not resolve" in str(info.value)
    with pytest.raises(RigFileError) as info:
        parse_rig(wall_with(controller='"no-such-host.invalid"'), "lab.toml")
    assert [p.field for p in info.value.problems] == ["tracker.controller"]


def test_sim_mode_takes_the_simulator_and_ipv6_entries_get_a_dual_stack_socket():
    wall = parse_rig(WALL)
    assert source_filter(wall.tracker, sim=True).allows("127.0.0.1")
    assert listen_interface(wall.tracker, source_filter(wall.tracker, sim=True), sim=True) == "127.0.0.1"
    assert not source_filter(wall.tracker, sim=True).allows("127.0.0.2")
    v4 = source_filter(wall.tracker, sim=False)
    assert listen_interface(wall.tracker, v4, sim=False) is None
    v6 = parse_rig(wall_with(allowed_hosts='["::1", "::ffff:127.0.0.1"]'))
    sources = source_filter(v6.tracker, sim=False)
    assert listen_interface(v6.tracker, sources, sim=False) == "::"
    fixed = parse_rig(wall_with(allowed_hosts='["::1"]', interface='"::1"'))   # an IPv6 interface is legal
    assert listen_interface(fixed.tracker, source_filter(fixed.tracker, False), sim=False) == "::1"


def test_ipv6_and_v4_mapped_entries_take_their_senders_end_to_end():
    """A receiver set up as the session does for allowed_hosts = ["::1", "::ffff:127.0.0.1"]:
    datagrams from ::1 and from 127.0.0.1 come through, 127.0.0.2's are dropped."""
    from vrfighter.drivers.receiver import Receiver
    rig = parse_rig(wall_with(allowed_hosts='["::1", "::ffff:127.0.0.1"]'))
    sources = source_filter(rig.tracker, sim=False)
    try:
        rx = Receiver(port=0, interface=listen_interface(rig.tracker, sources, False), allowed_sources=sources)
    except OSError as err:
        pytest.skip(f"no dual-stack loopback here: {err}")
    got = []
    rx.on_frame = lambda r: got.append(r.source[0])
    with rx:
        senders = []
        try:
            for family, host in ((socket.AF_INET6, "::1"), (socket.AF_INET, "127.0.0.1"),
                                 (socket.AF_INET, "127.0.0.2")):
                s = socket.socket(family, socket.SOCK_DGRAM)
                senders.append(s)
                s.bind((host, 0))
                target = ("::1", rx.port) if family == socket.AF_INET6 else ("127.0.0.1", rx.port)
                for k in range(5):
                    s.sendto(b"fr %d\r\n" % k, target)
                    time.sleep(0.01)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline and (len(got) < 2 or rx.stats().rejected_sources < 5):
                time.sleep(0.02)
        finally:
            for s in senders:
                s.close()
        stats = rx.stats()
    assert "::1" in got and "::ffff:127.0.0.1" in got
    assert not any("127.0.0.2" in g for g in got)
    assert stats.rejected_sources == 5


def test_sim_pause_windows():
    from vrfighter.sim.sender import parse_pause, paused_items
    assert parse_pause("1:2.5") == (1.0, 2.5) and parse_pause("3:inf")[1] == float("inf")
    for bad in ("2", "3:1", "a:b", "-1:2"):
        with pytest.raises(ValueError):
            parse_pause(bad)
    items = [(k / 10, lambda k=k: b"fr %d" % k) for k in range(10)]
    sent = [make() for _, make in paused_items(items, [(0.3, 0.6)])]
    assert sent[:3] == [b"fr 0", b"fr 1", b"fr 2"] and sent[3:6] == [None] * 3 and sent[6] == b"fr 6"
