"""A DTrack2/DTRACK3 remote-command server, as a controller offers on TCP port 50105.

Two layers, as in ``architecture.md``:

- :class:`ControllerState` is the protocol core: ``handle(command, full_access) -> reply`` over
  strings, with the measurement state (running or not) and the queue of event messages. No sockets.
- :class:`CommandServer` is the shell: a thread accepting TCP connections and exchanging
  NUL-terminated strings with them through the core.

Commands understood (``dtrack.md`` section 3; words separated by one space, NUL at the end):

=====================================  ==============================================================
``dtrack2 get system access``          ``dtrack2 set system access full`` for the first connection
                                       still open, ``... none`` for the others
``dtrack2 tracking start`` / ``stop``  ``dtrack2 ok``; starts or stops the measurement
``dtrack2 get status active``          ``dtrack2 set status active mea`` (measuring) or ``... none``
``dtrack2 getmsg``                     ``dtrack2 msg <origin> <status> <frame> <errid> "<text>"``
                                       while messages are queued, then ``dtrack2 ok`` (frame in
                                       decimal, errid in hex ``0x%08x``; ART's SDK reads both with
                                       ``strtoul(..., 0)``)
``dtrack2 get config active_config``   ``dtrack2 set config active_config <name>``
``dtrack2 set config active_config X`` ``dtrack2 ok``
=====================================  ==============================================================

Anything else gets ``dtrack2 err <n> "<text>"``. The error numbers are this simulator's own (the
public sources do not list a controller's): 1 unknown command, 2 no full access, 3 command too long,
4 bad parameter.
"""

from __future__ import annotations

import errno
import selectors
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable

DEFAULT_COMMAND_PORT = 50105
MAX_COMMAND_LEN = 200       # the SDK's DTRACK2_PROT_MAXLEN
MAX_REPLY_LEN = 512         # characters of one reply
MAX_PENDING_OUTPUT = 65536  # bytes of replies a client may leave unread before it is dropped
LISTEN_BACKLOG = 128
SEND_BUFFER = 65536         # bytes of kernel send buffer per client
MAX_MESSAGE_TEXT = 200      # characters of an event message's text

ERR_UNKNOWN = 1
ERR_ACCESS = 2
ERR_TOO_LONG = 3
ERR_PARAMETER = 4


@dataclass(frozen=True)
class Message:
    """One controller event message (what ``dtrack2 getmsg`` returns).

    ``origin`` and ``status`` are single words (e.g. ``dtrack2``, ``info``/``warning``/``error``),
    ``frame`` the frame counter when it happened, ``error_id`` a number, ``text`` free text without
    double quotes.
    """

    origin: str
    status: str
    frame: int
    error_id: int
    text: str

    def reply(self) -> str:
        text = self.text.replace('"', "'")[:MAX_MESSAGE_TEXT]
        return f'dtrack2 msg {self.origin} {self.status} {self.frame} 0x{self.error_id:08x} "{text}"'


def error_reply(code: int, text: str) -> str:
    """``dtrack2 err <code> "<text>"`` (text shortened to :data:`MAX_MESSAGE_TEXT`)."""
    text = text.replace('"', "'")[:MAX_MESSAGE_TEXT]
    return f'dtrack2 err {code} "{text}"'


class ControllerState:
    """The simulated controller's command-side state; thread-safe.

    ``tracking`` is whether the measurement runs (the sender sends only then). ``frame_counter`` is
    a callable giving the current frame number for messages (0 if not given). ``on_change(tracking)``
    is called after a start or stop command changes the state.
    """

    def __init__(self, tracking: bool = False, config_name: str = "vrfighter-sim",
                 frame_counter: Callable[[], int] | None = None,
                 on_change: Callable[[bool], None] | None = None):
        self._lock = threading.Lock()
        self._tracking = tracking
        self._running = threading.Event()
        if tracking:
            self._running.set()
        self._messages: deque[Message] = deque()
        self.config_name = config_name
        self.frame_counter = frame_counter or (lambda: 0)
        self.on_change = on_change
        self.commands_handled = 0

    @property
    def tracking(self) -> bool:
        """True while the measurement runs."""
        return self._running.is_set()

    def wait_tracking(self, timeout: float | None = None) -> bool:
        """Block until the measurement runs (or ``timeout`` seconds pass); True if it runs."""
        return self._running.wait(timeout)

    def set_tracking(self, on: bool) -> None:
        """Start or stop the measurement (as the commands do), queuing an info message."""
        with self._lock:
            changed = on != self._tracking
            self._tracking = on
            if on:
                self._running.set()
            else:
                self._running.clear()
            if changed:
                text = "measurement started" if on else "measurement stopped"
                self._messages.append(Message("dtrack2", "info", int(self.frame_counter()), 0, text))
        if changed and self.on_change is not None:
            self.on_change(on)

    def post_message(self, message: Message) -> None:
        """Queue an event message for ``dtrack2 getmsg``."""
        with self._lock:
            self._messages.append(message)

    def pending_messages(self) -> int:
        with self._lock:
            return len(self._messages)

    def handle(self, command: str, full_access: bool = True) -> str:
        """The reply (without the NUL) to one command (without its NUL)."""
        self.commands_handled += 1
        if len(command) > MAX_COMMAND_LEN:
            return error_reply(ERR_TOO_LONG, f"command longer than {MAX_COMMAND_LEN} characters")
        words = command.split()
        if len(words) < 2 or words[0] != "dtrack2":
            return error_reply(ERR_UNKNOWN, "unknown command")
        verb, args = words[1], words[2:]
        if verb == "get":
            return self._get(args, full_access)
        if not full_access:
            return error_reply(ERR_ACCESS, "no full access: another client is connected")
        if verb == "tracking" and args in (["start"], ["stop"]):
            self.set_tracking(args[0] == "start")
            return "dtrack2 ok"
        if verb == "getmsg" and not args:
            with self._lock:
                message = self._messages.popleft() if self._messages else None
            return message.reply() if message else "dtrack2 ok"
        if verb == "set" and args[:2] == ["config", "active_config"]:
            if len(args) != 3:
                return error_reply(ERR_PARAMETER, "expected one configuration name")
            self.config_name = args[2]
            return "dtrack2 ok"
        if verb == "system" and args in (["shutdown"], ["reboot"]):
            return error_reply(ERR_PARAMETER, "the simulator does not shut down or reboot")
        return error_reply(ERR_UNKNOWN, "unknown command")

    def _get(self, args: list[str], full_access: bool) -> str:
        param = " ".join(args)
        if param == "system access":
            return f"dtrack2 set system access {'full' if full_access else 'none'}"
        if param == "status active":
            return f"dtrack2 set status active {'mea' if self.tracking else 'none'}"
        if param == "config active_config":
            return f"dtrack2 set config active_config {self.config_name}"
        return error_reply(ERR_PARAMETER, f"unknown parameter {param!r}")


def split_commands(buffer: bytes) -> tuple[list[bytes], bytes]:
    """Complete NUL-terminated commands in ``buffer`` and the incomplete rest."""
    *complete, rest = buffer.split(b"\0")
    return complete, rest


class _Client:
    """One connection: bytes read but not yet a command, replies not yet sent, and times."""

    __slots__ = ("sock", "inbox", "outbox", "since", "last_active", "write_stuck_since")

    def __init__(self, sock: socket.socket, now: float):
        self.sock = sock
        self.inbox = bytearray()
        self.outbox = bytearray()
        self.since = now
        self.last_active = now
        self.write_stuck_since: float | None = None


class CommandServer:
    """TCP command server in a thread: NUL-terminated commands in, NUL-terminated replies out.

    ``host``/``port``: where to listen (port 0 = an ephemeral port; see :attr:`port` after
    :meth:`start`); the listen backlog is :data:`LISTEN_BACKLOG`. Full access belongs to one
    client at a time: the first connection, until it closes or stays idle (no command) for
    ``idle_timeout`` s while another client sends one; then the oldest open or the active
    client takes it over. Clients idle for ``close_idle_after`` s are disconnected.

    Writes never block the server: each client's replies go to its own buffer, sent as the
    socket takes them; a client that takes none of them for ``write_deadline`` s, or lets more
    than :data:`MAX_PENDING_OUTPUT` bytes pile up, is disconnected. Replies are at most
    :data:`MAX_REPLY_LEN` characters. A client that sends more than ``MAX_COMMAND_LEN`` bytes
    without a NUL gets an error and is disconnected. When accepting fails for want of file
    descriptors (EMFILE/ENFILE), the server stops accepting for ``accept_pause`` s instead of
    spinning; ``accept_errors`` counts those. Use as a context manager or call :meth:`start`
    and :meth:`stop`.
    """

    def __init__(self, state: ControllerState, host: str = "127.0.0.1",
                 port: int = DEFAULT_COMMAND_PORT, write_deadline: float = 2.0,
                 idle_timeout: float = 30.0, close_idle_after: float = 600.0,
                 accept_pause: float = 0.25):
        self.state = state
        self.host = host
        self._requested_port = port
        self.port: int | None = None
        self.write_deadline, self.idle_timeout = write_deadline, idle_timeout
        self.close_idle_after, self.accept_pause = close_idle_after, accept_pause
        self.connections_accepted = 0
        self.accept_errors = 0
        self.dropped_slow = 0
        self._listener: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._stopping = False
        self._holder: _Client | None = None

    def start(self) -> "CommandServer":
        """Bind, listen and start serving; raises OSError if the port is taken."""
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        listener = socket.socket(family, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((self.host, self._requested_port))
        except OSError:
            listener.close()
            raise
        listener.listen(LISTEN_BACKLOG)
        listener.setblocking(False)
        self._listener = listener
        self.port = listener.getsockname()[1]
        self._thread = threading.Thread(target=self._serve, name="dtrack-command-server", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Stop serving and close every connection."""
        self._stopping = True
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        if self._thread is not None:
            self._thread.join(timeout)
        for s in (self._wake_r, self._wake_w):
            s.close()

    def __enter__(self) -> "CommandServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- the thread ----

    def _serve(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._listener, selectors.EVENT_READ, "listen")
        sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        clients: dict[socket.socket, _Client] = {}   # insertion order = connection order
        accept_again = None  # while accepting is paused: when to resume (monotonic s)
        try:
            while not self._stopping:
                now = time.monotonic()
                if accept_again is not None and now >= accept_again:
                    sel.register(self._listener, selectors.EVENT_READ, "listen")
                    accept_again = None
                timeout = 0.25 if accept_again is None else max(0.0, min(0.25, accept_again - now))
                for key, events in sel.select(timeout=timeout):
                    if key.data == "wake":
                        return
                    if key.data == "listen":
                        if not self._accept(sel, clients):
                            sel.unregister(self._listener)
                            accept_again = time.monotonic() + self.accept_pause
                        continue
                    client = clients.get(key.fileobj)
                    if client is None:
                        continue
                    if events & selectors.EVENT_WRITE:
                        self._flush(client, sel, clients)
                    if events & selectors.EVENT_READ and key.fileobj in clients:
                        self._read(client, sel, clients)
                self._sweep(sel, clients, time.monotonic())
        finally:
            for conn in list(clients):
                try:
                    sel.unregister(conn)
                except (KeyError, ValueError):
                    pass
                conn.close()
            sel.close()
            self._listener.close()

    def _accept(self, sel, clients) -> bool:
        """Accept what is queued (a few at a time); False when out of file descriptors."""
        for _ in range(64):
            try:
                conn, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return True
            except OSError as err:
                if err.errno in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM):
                    self.accept_errors += 1
                    return False
                return True  # e.g. ECONNABORTED: that one is gone, the rest may follow
            conn.setblocking(False)
            try:
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                # replies are tiny: a small send buffer makes a client that never reads show soon
                conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER)
            except OSError:
                pass
            client = _Client(conn, time.monotonic())
            clients[conn] = client
            if self._holder is None:
                self._holder = client
            sel.register(conn, selectors.EVENT_READ, "client")
            self.connections_accepted += 1
        return True

    def _full_access(self, client: _Client, clients, now: float) -> bool:
        holder = self._holder
        if holder is None or holder.sock not in clients:
            holder = self._holder = client
        elif holder is not client and now - holder.last_active > self.idle_timeout:
            holder = self._holder = client  # the idle holder gives full access up
        return holder is client

    def _read(self, client: _Client, sel, clients) -> None:
        try:
            data = client.sock.recv(4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop(client, sel, clients)
            return
        client.inbox.extend(data)
        complete, rest = split_commands(bytes(client.inbox))
        client.inbox = bytearray(rest)
        now = time.monotonic()
        for raw in complete:
            text = raw.decode("ascii", errors="replace").strip("\r\n")
            full = self._full_access(client, clients, now)
            client.last_active = now
            self._queue(client, self.state.handle(text, full))
        if len(rest) > MAX_COMMAND_LEN:
            self._queue(client, error_reply(ERR_TOO_LONG, "command not NUL-terminated"))
            self._flush(client, sel, clients)
            self._drop(client, sel, clients)
            return
        if client.outbox:
            self._flush(client, sel, clients)

    @staticmethod
    def _queue(client: _Client, reply: str) -> None:
        if len(reply) > MAX_REPLY_LEN:
            reply = error_reply(ERR_PARAMETER, "reply too long")
        client.outbox += reply.encode("ascii", "replace") + b"\0"

    def _flush(self, client: _Client, sel, clients) -> None:
        """Send what the socket takes now; wait for writability for the rest."""
        if client.sock not in clients:
            return
        try:
            sent = client.sock.send(client.outbox) if client.outbox else 0
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError:
            self._drop(client, sel, clients)
            return
        del client.outbox[:sent]
        now = time.monotonic()
        if client.outbox:
            if len(client.outbox) > MAX_PENDING_OUTPUT:
                self.dropped_slow += 1
                self._drop(client, sel, clients)
                return
            if sent or client.write_stuck_since is None:
                client.write_stuck_since = now
            sel.modify(client.sock, selectors.EVENT_READ | selectors.EVENT_WRITE, "client")
        else:
            client.write_stuck_since = None
            sel.modify(client.sock, selectors.EVENT_READ, "client")

    def _sweep(self, sel, clients, now: float) -> None:
        """Disconnect clients that take no replies within the deadline or idle too long."""
        for client in list(clients.values()):
            stuck = client.write_stuck_since
            if stuck is not None and now - stuck > self.write_deadline:
                self.dropped_slow += 1
                self._drop(client, sel, clients)
            elif now - client.last_active > self.close_idle_after:
                self._drop(client, sel, clients)

    def _drop(self, client: _Client, sel, clients) -> None:
        if clients.pop(client.sock, None) is None:
            return
        try:
            sel.unregister(client.sock)
        except (KeyError, ValueError):
            pass
        client.sock.close()
        if self._holder is client:
            self._holder = next(iter(clients.values()), None)  # the oldest still open
