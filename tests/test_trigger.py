"""Serial event trigger: codes arrive in order over loop://, a pty and socket://; a blocked port
(the recorder sent XOFF) does not delay the caller, measured."""

from __future__ import annotations

import logging
import os
import socket
import statistics
import threading
import time

import pytest
import serial

from vrfighter.drivers import trigger as tr
from vrfighter.drivers.trigger import TriggerEvent as E

ORDER = [E.STRIKE_COMMANDED, E.STRIKE_START, E.HIT, E.STRIKE_COMMANDED, E.STRIKE_START, E.MISS,
         E.CHARACTER_SWITCH, E.MARK]
CODES = {E.STRIKE_COMMANDED: 0x11, E.STRIKE_START: 0x22, E.HIT: 0x33, E.MISS: 0x44,
         E.CHARACTER_SWITCH: 0x55, E.MARK: 0x66}
XOFF, XON = b"\x13", b"\x11"


def read_exactly(read, n, timeout=3.0):
    data = b""
    deadline = time.monotonic() + timeout
    while len(data) < n and time.monotonic() < deadline:
        data += read()
    return data


@pytest.fixture
def pty():
    master, slave = os.openpty()
    os.set_blocking(master, False)

    def read():
        try:
            return os.read(master, 4096)
        except BlockingIOError:
            time.sleep(0.002)
            return b""

    yield os.ttyname(slave), master, read
    os.close(master)
    os.close(slave)


def test_loop_every_code_in_order_with_send_times():
    with tr.Trigger("loop://", codes=CODES) as trigger:
        for event in ORDER:
            assert trigger.send(event)
        data = read_exactly(lambda: trigger.port.read(64), len(ORDER))
        assert wait(lambda: trigger.pending == 0)
        time.sleep(0.02)
        markers = trigger.markers()
    assert data == bytes(CODES[e] for e in ORDER)
    assert [m.event for m in markers] == ORDER and [m.code for m in markers] == list(data)
    assert all(m.error is None and m.sent_s >= m.requested_s for m in markers)
    assert [m.sent_s for m in markers] == sorted(m.sent_s for m in markers)


def test_pulse_width_then_reset_byte():
    with tr.Trigger("loop://", pulse_s=0.005, reset_code=0) as trigger:
        trigger.send(E.HIT)
        trigger.send(E.MISS)
        data = read_exactly(lambda: trigger.port.read(64), 4)
        assert wait(lambda: trigger.pending == 0)
        time.sleep(0.02)
        markers = trigger.markers()
    assert data == bytes([3, 0, 4, 0])
    assert all(m.reset_s - m.sent_s >= 0.005 for m in markers)
    assert markers[1].sent_s >= markers[0].reset_s    # a pulse ends before the next begins


def test_pty_every_code_in_order(pty):
    path, _, read = pty
    with tr.Trigger(path, codes=CODES, baudrate=57600) as trigger:
        for event in ORDER:
            trigger.send(event)
        assert read_exactly(read, len(ORDER)) == bytes(CODES[e] for e in ORDER)
    # close() waited for the writer; every marker has its send time
    assert [m.event for m in trigger.markers()] == ORDER


def test_blocked_port_does_not_delay_the_caller(pty):
    path, master, read = pty
    trigger = tr.Trigger(path, xonxoff=True, write_timeout_s=None)
    try:
        os.write(master, XOFF)                       # the recorder stops the flow
        time.sleep(0.05)
        trigger.send(E.MARK)
        assert wait(lambda: trigger.pending == 0)    # the writer holds it, blocked in write()
        time.sleep(0.05)
        sends, events = [], [ORDER[i % len(ORDER)] for i in range(200)]
        for event in events:
            start = time.perf_counter()
            assert trigger.send(event)
            sends.append(time.perf_counter() - start)
        assert read() == b""                         # nothing left the blocked port
        assert trigger.pending == len(events)
        blocked_until = time.perf_counter()
        os.write(master, XON)
        data = read_exactly(read, 1 + len(events))
        assert data == bytes([6] + [tr.DEFAULT_CODES[e] for e in events])
        assert wait(lambda: trigger.pending == 0)
        time.sleep(0.05)
        markers = trigger.markers()
    finally:
        assert trigger.close() == 0
    median, worst, total = statistics.median(sends), max(sends), sum(sends)
    print(f"\nsend() with the port blocked: median {median * 1e6:.1f} us, max {worst * 1e6:.1f} us, "
          f"total {total * 1e3:.2f} ms over {len(sends)} calls")
    # A caller waiting for the port would wait until XON (forever); the bound on the total leaves
    # room for the OS preempting the test on a loaded machine.
    assert median < 100e-6 and total < 0.1
    assert len(markers) == 1 + len(events)
    assert all(m.sent_s >= blocked_until for m in markers)   # send times show the stall


def test_full_queue_drops_instead_of_blocking(pty, caplog):
    path, master, _ = pty
    caplog.set_level(logging.WARNING, logger="vrfighter.trigger")
    trigger = tr.Trigger(path, xonxoff=True, write_timeout_s=None, max_pending=10)
    try:
        os.write(master, XOFF)
        time.sleep(0.05)
        start = time.perf_counter()
        accepted = [trigger.send(E.HIT) for _ in range(50)]
        elapsed = time.perf_counter() - start
        assert elapsed < 0.5
        assert 10 <= sum(accepted) <= 11 and trigger.dropped == 50 - sum(accepted)
        assert [r.getMessage() for r in caplog.records] == [
            f"trigger: {path} is not taking bytes; dropping markers"]
        os.write(master, XON)
    finally:
        trigger.close()


def test_close_with_a_port_still_blocked_returns(pty):
    path, master, _ = pty
    trigger = tr.Trigger(path, xonxoff=True, write_timeout_s=None)
    os.write(master, XOFF)
    time.sleep(0.05)
    for _ in range(3):
        trigger.send(E.HIT)
    start = time.perf_counter()
    unsent = trigger.close(timeout_s=0.1)
    assert time.perf_counter() - start < 1.0
    assert unsent >= 1
    assert trigger.send(E.HIT) is False


def test_socket_url_in_order():
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    received = bytearray()

    def serve():
        conn, _ = server.accept()
        with conn:
            while chunk := conn.recv(64):
                received.extend(chunk)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    with tr.Trigger(f"socket://127.0.0.1:{port}", codes=CODES) as trigger:
        for event in ORDER:
            trigger.send(event)
        assert wait(lambda: len(received) >= len(ORDER))
    thread.join(1.0)
    server.close()
    assert bytes(received) == bytes(CODES[e] for e in ORDER)


def test_serial_like_object_and_on_sent_callback():
    port = serial.serial_for_url("loop://", timeout=0)
    seen = []
    trigger = tr.Trigger(port, on_sent=seen.append, drain=False)
    trigger.send(E.HIT, time_s=123.0)
    assert wait(lambda: len(seen) == 1)
    assert seen[0].requested_s == 123.0 and seen[0].code == 3
    trigger.close()
    assert port.is_open                 # not ours to close
    assert port.read(8) == b"\x03"


class BrokenPort:
    def write(self, data):
        raise serial.SerialException("write failed: [Errno 5] Input/output error")

    def flush(self):
        pass


def test_write_failures_are_recorded_and_logged_once(caplog):
    caplog.set_level(logging.WARNING, logger="vrfighter.trigger")
    trigger = tr.Trigger(BrokenPort())
    for _ in range(3):
        assert trigger.send(E.MISS)
    assert wait(lambda: trigger.failed == 3)
    trigger.close()
    markers = trigger.markers()
    assert [m.sent_s for m in markers] == [None] * 3
    assert "Input/output error" in markers[0].error
    assert len(caplog.records) == 1 and "markers are being lost" in caplog.records[0].getMessage()


def test_events_without_a_code_are_not_sent():
    with tr.Trigger("loop://", codes={E.HIT: 9}) as trigger:
        assert trigger.send(E.MISS) is False
        assert trigger.send(E.HIT) is True


def test_settings_are_checked():
    assert tr.parse_codes({"hit": 200, "MISS": 0x7F})[E.HIT] == 200
    with pytest.raises(tr.TriggerError, match=r"\[devices.trigger.codes\] punch: unknown event"):
        tr.parse_codes({"punch": 1})
    with pytest.raises(tr.TriggerError, match=r"\[devices.trigger.codes\] hit: 256 is not a byte"):
        tr.parse_codes({"hit": 256})
    with pytest.raises(tr.TriggerError, match="equals the reset code"):
        tr.Trigger("loop://", codes={E.HIT: 0}, pulse_s=0.01)
    with pytest.raises(tr.TriggerError, match="pulse_s"):
        tr.Trigger("loop://", pulse_s=5)
    with pytest.raises(tr.TriggerError, match="port is not set"):
        tr.trigger_from_config({})


def test_open_errors_name_the_port(tmp_path):
    with pytest.raises(tr.TriggerError, match=f"cannot open trigger port {tmp_path}/ttyNOPE"):
        tr.Trigger(str(tmp_path / "ttyNOPE"))
    assert "dialout" in tr.permission_help("/dev/ttyUSB0")


def test_from_config():
    trigger = tr.trigger_from_config({"port": "loop://", "codes": {"hit": 42}, "pulse_s": 0.002,
                                      "reset_code": 0})
    with trigger:
        trigger.send(E.HIT)
        assert read_exactly(lambda: trigger.port.read(8), 2) == bytes([42, 0])


def test_probe(pty):
    path, _, _ = pty
    assert tr.probe(None) == (False, "not in use (no enabled [devices.trigger] in the rig file)")
    assert tr.probe({"port": "loop://"})[0]
    assert tr.probe({"port": path}) == (True, f"serial port {path}")
    assert tr.probe({"port": "/dev/ttyNOPE"}) == (False, "serial port /dev/ttyNOPE does not exist")
    server = socket.create_server(("127.0.0.1", 0))
    url = f"socket://127.0.0.1:{server.getsockname()[1]}"
    assert tr.probe({"port": url}) == (True, f"{url} accepts connections")
    server.close()
    ok, reason = tr.probe({"port": url})
    assert not ok and "no TCP listener" in reason
    assert tr.probe({"port": "loop://", "codes": {"hit": -1}})[0] is False


def wait(predicate, timeout=3.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.002)
    return False


# ---- unplug and replug (a pty behind a udev-like symlink) ------------------------------

class _Pty:
    """A pty whose slave is reached through ``link``; ``unplug`` closes the master (the
    device vanishes), ``replug`` makes a new pty and points the link at it."""

    def __init__(self, link):
        self.link = link
        self.master = None
        self.replug()

    def replug(self):
        master, slave = os.openpty()
        os.set_blocking(master, False)
        name = os.ttyname(slave)
        os.close(slave)  # the device stays while the master is open
        tmp = str(self.link) + ".new"
        os.symlink(name, tmp)
        os.replace(tmp, self.link)
        self.master = master

    def unplug(self):
        os.close(self.master)
        self.master = None
        os.unlink(self.link)

    def read(self):
        try:
            return os.read(self.master, 4096)
        except (BlockingIOError, OSError):
            time.sleep(0.002)
            return b""

    def close(self):
        if self.master is not None:
            os.close(self.master)


def test_trigger_reopens_the_port_after_an_unplug(tmp_path):
    dev = _Pty(tmp_path / "ttyTRIGGER")
    trigger = tr.Trigger(str(dev.link), codes=CODES, retry_s=0.05)
    try:
        trigger.send(E.HIT)
        assert read_exactly(dev.read, 1) == bytes([CODES[E.HIT]])
        dev.unplug()
        trigger.send(E.MISS)                      # lost: nothing is plugged in
        assert wait(lambda: trigger.pending == 0 and not trigger.connected, timeout=3.0)
        dev.replug()
        assert wait(lambda: trigger.connected, timeout=3.0)  # the retry timer reopened it
        for event in (E.STRIKE_COMMANDED, E.STRIKE_START, E.HIT):
            assert trigger.send(event)
        got = read_exactly(dev.read, 3)
        assert got == bytes([CODES[E.STRIKE_COMMANDED], CODES[E.STRIKE_START], CODES[E.HIT]])
        assert trigger.reconnects >= 1
        markers = trigger.markers()
        assert [m.error is None for m in markers] == [True, False, True, True, True]
    finally:
        trigger.close()
        dev.close()


def test_a_replug_between_markers_loses_none(tmp_path):
    """Unplugged and back before the next marker: the stale port fails, is reopened, and the
    marker is written once more."""
    dev = _Pty(tmp_path / "ttyTRIGGER")
    trigger = tr.Trigger(str(dev.link), codes=CODES, retry_s=10.0)
    try:
        trigger.send(E.HIT)
        assert read_exactly(dev.read, 1) == bytes([CODES[E.HIT]])
        dev.unplug()
        dev.replug()
        for event in (E.MISS, E.MARK, E.HIT):
            trigger.send(event)
        assert read_exactly(dev.read, 3) == bytes([CODES[E.MISS], CODES[E.MARK], CODES[E.HIT]])
        assert wait(lambda: trigger.pending == 0)
        time.sleep(0.05)
        assert all(m.error is None for m in trigger.markers())
    finally:
        trigger.close()
        dev.close()
