"""`vrfighter run` on a real-tracker rig, end to end through the command line (loopback only):
the alarm and exit 3 when the tracker never delivers (a stranger on 127.0.0.2 is dropped by
default on a wall-like rig), ``tracker_silent`` then ``tracker_back`` around a pause, a host
name and an IPv6 entry in ``allowed_hosts``, and ``rig check`` naming a host that does not
resolve."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time

import pytest

from conftest import REPO

WALL = (REPO / "calibration/rigs/wall.toml").read_text()
DATAGRAM = b"fr %d\r\nts2 1700000000 500000 1200\r\n3d 1 [0 1.000][1.0 1650.0 1500.0]\r\n"


def free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rig_file(tmp_path, name: str, **tracker) -> str:
    """wall.toml on a free loopback port, its controller 127.0.0.1 (commands to a closed port),
    some [tracker] lines replaced (values as TOML text)."""
    values = {"port": str(free_port()), "controller": '"127.0.0.1"',
              "command_port": str(free_port(socket.SOCK_STREAM)), **tracker}
    lines = []
    for line in WALL.splitlines():
        key = line.split("=", 1)[0].strip()
        if key in values and "=" in line and not line.startswith(" "):
            line = f"{key} = {values.pop(key)}"
        lines.append(line)
    assert not values, values
    path = tmp_path / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


class Run:
    """``vrfighter run --rig RIG --headless --no-render`` in a subprocess; stderr read as it comes."""

    def __init__(self, tmp_path, mocap_dir, rig: str, duration: float, name: str):
        self.log = tmp_path / f"{name}.jsonl"
        cmd = [sys.executable, "-m", "vrfighter", "--data", str(mocap_dir), "run", "--rig", rig, "--headless",
               "--no-render", "--duration", str(duration), "--json", "--no-report", "--no-devices",
               "--log", str(self.log)]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     cwd=tmp_path, env=env)
        self.stderr: list[str] = []
        self.listening = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stderr:
            self.stderr.append(line)
            if "listening on UDP port" in line:
                self.listening.set()

    def wait_listening(self, timeout: float = 120.0):
        if not self.listening.wait(timeout):
            self.proc.kill()
            pytest.fail("vrfighter run did not start listening:\n" + "".join(self.stderr))

    def finish(self, timeout: float = 120.0):
        # stdout read here and stderr only by the reader thread (communicate() would also read
        # stderr and could take its last lines away from the thread)
        out = self.proc.stdout.read()
        self.proc.wait(timeout=timeout)
        self._reader.join(5.0)
        return self.proc.returncode, json.loads(out), "".join(self.stderr), read_events(self.log)


def read_events(path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def send(sock: socket.socket, target, seconds: float, rate: float = 60.0, first_fr: int = 0) -> int:
    """``seconds`` of datagrams at ``rate`` Hz; returns the next frame number."""
    fr, start = first_fr, time.monotonic()
    while time.monotonic() - start < seconds:
        sock.sendto(DATAGRAM % fr, target)
        fr += 1
        time.sleep(1.0 / rate)
    return fr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="127.0.0.2 is loopback on Linux")
def test_a_stranger_is_dropped_the_alarm_shows_and_a_never_delivered_session_exits_3(tmp_path, mocap_dir):
    rig = rig_file(tmp_path, "wall-like")          # allowed_hosts = []: the controller only
    port = int([l for l in open(rig) if l.startswith("port =")][0].split("=")[1])
    run = Run(tmp_path, mocap_dir, rig, 3.0, "stranger")
    run.wait_listening()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
        stranger.bind(("127.0.0.2", 0))
        send(stranger, ("127.0.0.1", port), 1.0, rate=200.0, first_fr=999999990)
    code, summary, stderr, events = run.finish()
    assert code == 3, stderr
    assert f"tracker: listening on UDP port {port}, all interfaces (IPv4), accepting datagrams from 127.0.0.1" \
        in stderr
    assert "error: the tracker never delivered: no datagram on UDP port" in stderr
    tracker = summary["tracker"]
    assert tracker["ever_received"] is False and tracker["datagrams"] == 0
    assert tracker["rejected_sources"] >= 50                  # the stranger's, dropped before parsing
    names = [e["event"] for e in events]
    assert "tracker_silent" in names and "tracker_back" not in names
    silent = next(e for e in events if e["event"] == "tracker_silent")
    assert silent["t"] >= 1.9                                 # not before the 2 s grace
    for text in (f"UDP port {port}", "all interfaces", "not measuring", "firewall", "another port",
                 "allow-list"):
        assert text in silent["message"], text
    assert all(e.get("fr") is None for e in events if e["event"] == "frame")   # no forged frame got in
    final = [e for e in events if e["event"] == "tracker_status" and e.get("final")]
    assert len(final) == 1 and final[0]["ever_received"] is False
    from vrfighter.runtime.app.report import summarize
    from vrfighter.runtime.app.sessionlog import read_log
    report = summarize(read_log(run.log))
    assert report["tracker"]["ever_received"] is False and report["tracker"]["silent_alarms"] == 1
    assert any(p.startswith(f"tracker: no datagram arrived on UDP port {port}") for p in report["problems"])


def test_a_host_name_and_an_ipv6_entry_deliver_with_silent_then_back(tmp_path, mocap_dir):
    """allowed_hosts = ["localhost", "::1"]: one dual-stack socket; 1 s from 127.0.0.1 (via the
    name), 1.6 s of nothing, 1 s from ::1. The log has tracker_silent then tracker_back; exit 0."""
    try:
        probe = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
        probe.bind(("::1", 0))
        probe.close()
    except OSError:
        pytest.skip("no IPv6 loopback")
    rig = rig_file(tmp_path, "names", allowed_hosts='["localhost", "::1"]')
    port = int([l for l in open(rig) if l.startswith("port =")][0].split("=")[1])
    run = Run(tmp_path, mocap_dir, rig, 6.0, "names")
    run.wait_listening()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as v4, \
            socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as v6:
        fr = send(v4, ("127.0.0.1", port), 1.0)
        time.sleep(1.6)
        send(v6, ("::1", port), 1.0, first_fr=fr)
    code, summary, stderr, events = run.finish()
    assert code == 0, stderr
    assert "all interfaces (IPv4 and IPv6)" in stderr
    tracker = summary["tracker"]
    assert tracker["ever_received"] and tracker["datagrams"] >= 60 and tracker.get("rejected_sources", 0) == 0
    alarms = [e for e in events if e["event"] in ("tracker_silent", "tracker_back")]
    # the pause: silent after 1 s without data, back when ::1 sends (only it sends after the pause);
    # then silent again once the sending stops before the session ends
    backs = [i for i, e in enumerate(alarms) if e["event"] == "tracker_back" and "s of silence" in e["message"]]
    assert backs and alarms[backs[-1] - 1]["event"] == "tracker_silent", alarms
    assert 1.0 <= float(alarms[backs[-1]]["message"].split("after ")[1].split(" s")[0]) <= 2.5
    status = [e for e in events if e["event"] == "tracker_status" and e.get("state") == "ok"]
    assert status and status[0]["markers"] == 1 and status[0]["latency_ms"] == 1.2
    assert any(e.get("fr") is not None for e in events if e["event"] == "frame")


def test_rig_check_names_a_host_that_does_not_resolve(tmp_path):
    rig = rig_file(tmp_path, "typo", allowed_hosts='["no-such-host.invalid"]')
    p = subprocess.run([sys.executable, "-m", "vrfighter", "rig", "check", rig], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2
    assert "tracker.allowed_hosts[0]: host 'no-such-host.invalid' does not resolve" in p.stderr


def test_sim_tracker_pause_sends_nothing_in_the_window(tmp_path):
    """The simulator can stand in for a stalled controller: `--pause 0.5:1.0` leaves a gap."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(5.0)
        p = subprocess.Popen([sys.executable, "-m", "vrfighter", "sim-tracker", "--port", str(rx.getsockname()[1]),
                              "--duration", "1.5", "--pause", "0.5:1.0", "--command-port", "off", "--json",
                              "--quiet"], stdout=subprocess.PIPE, text=True, cwd=tmp_path)
        times = []
        try:
            rx.recv(4096)
            times.append(time.monotonic())
            rx.settimeout(1.5)
            while True:
                rx.recv(4096)
                times.append(time.monotonic())
        except socket.timeout:
            pass
        out, _ = p.communicate(timeout=30)
    stats = json.loads(out)
    assert p.returncode == 0 and stats["sent"] == 60 and stats["lost"] == 30
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert len(times) == 60 and max(gaps) >= 0.45
