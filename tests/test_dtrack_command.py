"""drivers.dtrack.command: command encoding, reply parsing and splitting (pure), and the TCP
client against a small fake controller on a real loopback socket."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from vrfighter.drivers.dtrack.command import (CommandError, CommandProtocolError, CommandTimeout, DTrackCommand,
                                    Message, Reply, ReplySplitter, encode_command, parse_reply)


# ---- pure parts --------------------------------------------------------------------------

def test_encode_command_single_spaces_and_nul():
    assert encode_command("dtrack2 tracking start") == b"dtrack2 tracking start\0"
    assert encode_command("  dtrack2   get\tstatus active ") == b"dtrack2 get status active\0"


@pytest.mark.parametrize("bad, match", [
    ("", "empty command"), ("dtrack2 get x\n", "CR and LF"), ("dtrack2\0", "NUL"),
    ("dtrack2 set config active_config \"été\"", "only ASCII"), ("x" * 201, "at most 200")])
def test_encode_command_refuses(bad, match):
    with pytest.raises(ValueError, match=match):
        encode_command(bad)


def test_parse_replies():
    assert parse_reply("dtrack2 ok") == Reply("ok", "dtrack2 ok")
    assert parse_reply("dtrack2 ok\r\n") == Reply("ok", "dtrack2 ok")
    assert parse_reply('dtrack2 err 11 "measurement is running"') == Reply(
        "err", 'dtrack2 err 11 "measurement is running"', code=11, message="measurement is running")
    assert parse_reply("dtrack2 err 5") == Reply("err", "dtrack2 err 5", code=5, message="")
    assert parse_reply("dtrack2 set status active mea") == Reply(
        "set", "dtrack2 set status active mea", value="status active mea")
    assert parse_reply('dtrack2 msg atc warning 1234 0x0010 "camera 2: low signal"').msg == Message(
        "atc", "warning", "1234", "0x0010", "camera 2: low signal")
    assert parse_reply("HTTP/1.0 400").kind == "other"
    assert parse_reply("dtrack2 err x").kind == "other"


def test_reply_splitter_joins_and_splits():
    s = ReplySplitter()
    assert s.feed(b"dtrack2 ") == []
    assert s.feed(b"ok\0dtrack2 set status active mea\0dtrack2") == ["dtrack2 ok", "dtrack2 set status active mea"]
    assert s.pending == b"dtrack2"
    assert s.feed(b" ok\0") == ["dtrack2 ok"]
    with pytest.raises(CommandProtocolError, match="without a NUL"):
        ReplySplitter(max_reply=10).feed(b"x" * 11)


# ---- a fake controller -------------------------------------------------------------------

class FakeController:
    """Accepts one connection; answers each NUL-terminated command with ``answer(command)``:
    bytes to send (may be several replies or partial), or None to stay silent."""

    def __init__(self, answer):
        self.answer = answer
        self.received: list[str] = []
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(1)
        self.port = self.server.getsockname()[1]
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        try:
            conn, _ = self.server.accept()
        except OSError:
            return
        with conn:
            buf = b""
            while True:
                try:
                    chunk = conn.recv(4096)
                except OSError:
                    return
                if not chunk:
                    return
                buf += chunk
                while b"\0" in buf:
                    raw, buf = buf.split(b"\0", 1)
                    command = raw.decode()
                    self.received.append(command)
                    reply = self.answer(command)
                    if reply == "close":
                        return
                    for part in ([reply] if isinstance(reply, bytes) else reply or []):
                        conn.sendall(part)
                        time.sleep(0.01)

    def close(self):
        self.server.close()
        self.thread.join(2.0)


def controller_like(state):
    """Answers like a DTrack2 controller (what ART's SDK asks when it connects and measures)."""
    messages = [b'dtrack2 msg c03 error 100 0x00000022 "camera 3 not found"\0',
                b'dtrack2 msg atc info 101 0x00000001 "measurement started"\0']

    def answer(command):
        if command == "dtrack2 get system access":
            return b"dtrack2 set system access full\0"
        if command == "dtrack2 tracking start":
            if state["active"] == "mea":
                return b'dtrack2 err 11 "measurement is running"\0'
            state["active"] = "mea"
            return b"dtrack2 ok\0"
        if command == "dtrack2 tracking stop":
            state["active"] = "none"
            return b"dtrack2 ok\0"
        if command == "dtrack2 get status active":
            return f"dtrack2 set status active {state['active']}\0".encode()
        if command == "dtrack2 get config active_config":
            return b'dtrack2 set config active_config "lab room 2"\0'
        if command == "dtrack2 getmsg":
            return messages.pop(0) if messages else b"dtrack2 ok\0"
        return b'dtrack2 err 2 "unknown command"\0'
    return answer


@pytest.fixture
def controller():
    fake = FakeController(controller_like({"active": "none"}))
    yield fake
    fake.close()


def test_start_status_messages_stop(controller):
    with DTrackCommand("127.0.0.1", controller.port, timeout=2.0) as c:
        assert c.system_access() == "full"
        assert c.status_active() == "none"
        c.tracking_start()
        assert c.status_active() == "mea"
        assert c.get("config  active_config") == "lab room 2"
        assert c.messages() == [Message("c03", "error", "100", "0x00000022", "camera 3 not found"),
                                Message("atc", "info", "101", "0x00000001", "measurement started")]
        assert c.messages() == []
        c.tracking_stop()
        assert c.status_active() == "none"
    assert controller.received == [
        "dtrack2 get system access", "dtrack2 get status active", "dtrack2 tracking start",
        "dtrack2 get status active", "dtrack2 get config active_config", "dtrack2 getmsg",
        "dtrack2 getmsg", "dtrack2 getmsg", "dtrack2 getmsg", "dtrack2 tracking stop",
        "dtrack2 get status active"]


def test_err_reply_raises_with_code_and_text(controller):
    with DTrackCommand("127.0.0.1", controller.port, timeout=2.0) as c:
        c.tracking_start()
        with pytest.raises(CommandError) as info:
            c.tracking_start()
        assert info.value.code == 11 and info.value.text == "measurement is running"
        assert f"127.0.0.1:{controller.port}" in str(info.value)
        assert "'dtrack2 tracking start'" in str(info.value)
        reply = c.send("dtrack2 bogus")
        assert reply == Reply("err", 'dtrack2 err 2 "unknown command"', code=2, message="unknown command")


def test_reply_in_pieces_and_two_replies_in_one_segment():
    fake = FakeController(lambda cmd: [b"dtrack2 se", b"t status act", b"ive cal\0"]
                          if cmd.endswith("active") else b"dtrack2 ok\0dtrack2 ok\0")
    try:
        with DTrackCommand("127.0.0.1", fake.port, timeout=2.0) as c:
            assert c.status_active() == "cal"
            c.tracking_stop()
            assert c.send("dtrack2 anything") == Reply("ok", "dtrack2 ok")  # the second queued reply
    finally:
        fake.close()


def test_timeout_names_the_command_and_the_controller():
    fake = FakeController(lambda cmd: None)
    try:
        c = DTrackCommand("127.0.0.1", fake.port, timeout=0.2)
        start = time.monotonic()
        with pytest.raises(CommandTimeout, match=rf"127.0.0.1:{fake.port}: no reply to 'dtrack2 tracking start' within 0.2 s"):
            c.tracking_start()
        assert time.monotonic() - start < 1.0
        c.close()
    finally:
        fake.close()


def test_connection_closed_before_the_reply():
    fake = FakeController(lambda cmd: "close")
    try:
        with DTrackCommand("127.0.0.1", fake.port, timeout=2.0) as c:
            with pytest.raises(ConnectionError, match="closed the connection before replying to 'dtrack2 getmsg'"):
                c.messages()
    finally:
        fake.close()


def test_unexpected_reply_is_a_protocol_error():
    fake = FakeController(lambda cmd: b"dtrack2 set system access full\0")
    try:
        with DTrackCommand("127.0.0.1", fake.port, timeout=2.0) as c:
            with pytest.raises(CommandProtocolError, match="expected 'dtrack2 set status active <value>'"):
                c.status_active()
            with pytest.raises(CommandProtocolError, match="expected 'dtrack2 ok'"):
                c.tracking_start()
    finally:
        fake.close()


def test_nobody_listening():
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    with pytest.raises(ConnectionError, match=f"127.0.0.1:{port}: cannot connect"):
        DTrackCommand("127.0.0.1", port, timeout=1.0).connect()


@pytest.mark.parametrize("reply", [
    b"dtrack2 err " + b"9" * 5000 + b"\0",
    b"dtrack2 err 12345678901234567890 \"x\"\0",
    b"\xff\xfe\x00",
    b"dtrack2 msg\0",
    b"HTTP/1.1 400 Bad Request\r\n\r\n\0",
])
def test_malformed_replies_are_protocol_errors_with_a_message(reply):
    fake = FakeController(lambda cmd: reply)
    try:
        with DTrackCommand("127.0.0.1", fake.port, timeout=2.0) as c:
            with pytest.raises(CommandProtocolError) as info:
                c.tracking_start()
            text = str(info.value)
            assert "127.0.0.1" in text and "'dtrack2 tracking start'" in text
            assert len(text) < 400  # the reply is quoted, not dumped
    finally:
        fake.close()


def test_a_reply_longer_than_the_bound_is_a_protocol_error():
    fake = FakeController(lambda cmd: b"dtrack2 set status active " + b"m" * 10000 + b"\0")
    try:
        with DTrackCommand("127.0.0.1", fake.port, timeout=2.0) as c:
            with pytest.raises(CommandProtocolError, match="(more|longer) than 4096"):
                c.status_active()
    finally:
        fake.close()


def test_parse_reply_never_raises_on_huge_numbers():
    assert parse_reply("dtrack2 err " + "9" * 5000).kind == "other"
    assert parse_reply('dtrack2 err 7 "' + "x" * 5000 + '"').code == 7
