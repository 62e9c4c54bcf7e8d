"""The simulated controller's DTrack2 command channel: the pure state machine and the TCP shell."""

from __future__ import annotations

import socket
import time

import pytest

from vrfighter.sim.command_server import (MAX_COMMAND_LEN, CommandServer, ControllerState, Message,
                                split_commands)


def test_replies_to_what_the_sdk_asks():
    state = ControllerState(tracking=False, frame_counter=lambda: 1234)
    assert state.handle("dtrack2 get system access") == "dtrack2 set system access full"
    assert state.handle("dtrack2 get system access", full_access=False) == "dtrack2 set system access none"
    assert state.handle("dtrack2 get status active") == "dtrack2 set status active none"
    assert state.handle("dtrack2 getmsg") == "dtrack2 ok"
    assert state.handle("dtrack2 tracking start") == "dtrack2 ok"
    assert state.tracking
    assert state.handle("dtrack2 get status active") == "dtrack2 set status active mea"
    assert state.handle("dtrack2 tracking start") == "dtrack2 ok"          # idempotent
    assert state.handle("dtrack2 tracking stop") == "dtrack2 ok"
    assert not state.tracking
    # one message per change, then ok: clients poll getmsg until nothing is left
    assert state.handle("dtrack2 getmsg") == 'dtrack2 msg dtrack2 info 1234 0x00000000 "measurement started"'
    assert state.handle("dtrack2 getmsg") == 'dtrack2 msg dtrack2 info 1234 0x00000000 "measurement stopped"'
    assert state.handle("dtrack2 getmsg") == "dtrack2 ok"
    state.post_message(Message("camera", "warning", 7, 16, 'say "hi"'))
    assert state.handle("dtrack2 getmsg") == "dtrack2 msg camera warning 7 0x00000010 \"say 'hi'\""
    assert state.handle("dtrack2 get config active_config") == "dtrack2 set config active_config vrfighter-sim"
    assert state.handle("dtrack2 set config active_config lab") == "dtrack2 ok"
    assert state.handle("dtrack2 get config active_config").endswith(" lab")


@pytest.mark.parametrize("command, code", [
    ("dtrack2 fly", 1), ("hello", 1), ("dtrack2", 1), ("dtrack2 tracking jump", 1),
    ("dtrack2 get nothing here", 4), ("dtrack2 system reboot", 4),
    ("dtrack2 " + "x" * MAX_COMMAND_LEN, 3),
])
def test_bad_commands_get_errors(command, code):
    reply = ControllerState().handle(command)
    assert reply.startswith(f"dtrack2 err {code} \"") and reply.endswith('"')


def test_clients_without_full_access_may_only_get():
    state = ControllerState(tracking=False)
    assert state.handle("dtrack2 tracking start", full_access=False).startswith("dtrack2 err 2 ")
    assert not state.tracking
    assert state.handle("dtrack2 get status active", full_access=False) == "dtrack2 set status active none"


def test_split_commands():
    assert split_commands(b"a\0b\0c") == ([b"a", b"b"], b"c")
    assert split_commands(b"") == ([], b"")


def exchange(sock: socket.socket, command: str) -> str:
    sock.sendall(command.encode() + b"\0")
    data = b""
    while not data.endswith(b"\0"):
        chunk = sock.recv(4096)
        assert chunk, "connection closed"
        data += chunk
    assert data.count(b"\0") == 1
    return data[:-1].decode()


def test_tcp_server_access_fragments_and_stop():
    state = ControllerState(tracking=False)
    with CommandServer(state, "127.0.0.1", 0) as server:
        assert server.port
        first = socket.create_connection(("127.0.0.1", server.port), timeout=2)
        second = socket.create_connection(("127.0.0.1", server.port), timeout=2)
        assert exchange(first, "dtrack2 get system access") == "dtrack2 set system access full"
        assert exchange(second, "dtrack2 get system access") == "dtrack2 set system access none"
        assert exchange(second, "dtrack2 tracking start").startswith("dtrack2 err 2")
        # a command split over two segments, and two commands in one
        first.sendall(b"dtrack2 tra")
        time.sleep(0.05)
        assert exchange(first, "cking start") == "dtrack2 ok"
        assert state.tracking
        first.sendall(b"dtrack2 get status active\0dtrack2 tracking stop\0")
        data = b""
        while data.count(b"\0") < 2:
            data += first.recv(4096)
        assert data == b"dtrack2 set status active mea\0dtrack2 ok\0"
        assert not state.tracking
        # when the first client leaves, the next one still open gets full access
        first.close()
        time.sleep(0.1)
        assert exchange(second, "dtrack2 get system access") == "dtrack2 set system access full"
        # a client that never sends a NUL is cut off
        third = socket.create_connection(("127.0.0.1", server.port), timeout=2)
        third.sendall(b"x" * (MAX_COMMAND_LEN + 10))
        reply = third.recv(4096)
        assert reply.startswith(b"dtrack2 err 3") and third.recv(4096) == b""
        third.close()
        second.close()
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", server.port), timeout=0.5)


def test_port_in_use_is_an_oserror():
    blocker = socket.socket()
    blocker.bind(("127.0.0.1", 0))
    blocker.listen(1)
    try:
        with pytest.raises(OSError):
            CommandServer(ControllerState(), "127.0.0.1", blocker.getsockname()[1]).start()
    finally:
        blocker.close()


# ---- misbehaving clients (loopback, bounded) -------------------------------------------

import subprocess
import sys
import textwrap
import time

from vrfighter.sim.command_server import LISTEN_BACKLOG


def _connect(port, timeout=2.0):
    s = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    return s


def test_backlog_takes_a_burst_of_clients_quickly():
    assert LISTEN_BACKLOG >= 64
    with CommandServer(ControllerState(), port=0) as server:
        start = time.monotonic()
        clients = [_connect(server.port) for _ in range(150)]
        try:
            assert time.monotonic() - start < 5.0
            assert exchange(clients[-1], "dtrack2 get system access") == "dtrack2 set system access none"
        finally:
            for c in clients:
                c.close()


def test_a_client_that_never_reads_does_not_delay_another():
    with CommandServer(ControllerState(), port=0, write_deadline=0.5) as server:
        hog = _connect(server.port)
        hog.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        other = _connect(server.port)
        try:
            # tens of thousands of pipelined commands whose replies are never read
            def flood():
                try:
                    hog.sendall(b"dtrack2 get status active\0" * 40000)
                except OSError:
                    pass  # dropped by the server
            import threading
            pusher = threading.Thread(target=flood, daemon=True)
            pusher.start()
            time.sleep(0.2)
            start = time.monotonic()
            assert exchange(other, "dtrack2 get status active") == "dtrack2 set status active none"
            assert time.monotonic() - start < 0.3
            deadline = time.monotonic() + 3.0
            while server.dropped_slow == 0 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert server.dropped_slow >= 1
            assert exchange(other, "dtrack2 get system access") == "dtrack2 set system access full"
            pusher.join(3.0)
        finally:
            hog.close()
            other.close()


def test_an_idle_first_client_gives_full_access_up():
    with CommandServer(ControllerState(), port=0, idle_timeout=0.3) as server:
        first, second = _connect(server.port), _connect(server.port)
        try:
            assert exchange(first, "dtrack2 get system access") == "dtrack2 set system access full"
            assert exchange(second, "dtrack2 tracking start").startswith("dtrack2 err 2 ")
            time.sleep(0.45)
            assert exchange(second, "dtrack2 tracking start") == "dtrack2 ok"
            assert exchange(second, "dtrack2 get system access") == "dtrack2 set system access full"
            assert exchange(first, "dtrack2 get system access") == "dtrack2 set system access none"
        finally:
            first.close()
            second.close()


def test_replies_are_bounded():
    state = ControllerState()
    state.post_message(Message("dtrack2", "info", 1, 0, "x" * 10000))
    assert len(state.handle("dtrack2 getmsg")) < 300
    assert len(state.handle("dtrack2 get " + "y" * 180)) < 300


def test_out_of_file_descriptors_is_no_busy_loop():
    """In a child process (its own descriptor limit): fill the table, then measure the
    process's CPU time over 1 s while connections wait in the backlog."""
    script = textwrap.dedent("""
        import resource, socket, time
        from vrfighter.sim.command_server import CommandServer, ControllerState
        server = CommandServer(ControllerState(), port=0).start()
        soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
        resource.setrlimit(resource.RLIMIT_NOFILE, (64, hard))
        held = []
        try:
            while True:
                held.append(socket.socket())
        except OSError:
            pass
        for s in held[-6:]:
            s.close()
        held = held[:-6]
        clients = []
        for _ in range(3):  # each takes one descriptor here; the server cannot accept them
            c = socket.socket()
            c.setblocking(False)
            try:
                c.connect(("127.0.0.1", server.port))
            except BlockingIOError:
                pass
            clients.append(c)
        time.sleep(0.2)
        before = resource.getrusage(resource.RUSAGE_SELF)
        time.sleep(1.0)
        after = resource.getrusage(resource.RUSAGE_SELF)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        print(cpu, server.accept_errors)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr[-2000:]
    cpu, errors = out.stdout.split()
    assert int(errors) >= 1          # it did run out
    assert float(cpu) < 0.3, cpu     # and did not spin (a busy loop uses ~1 s)
