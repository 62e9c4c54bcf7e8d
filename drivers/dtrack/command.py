"""DTrack2 remote-command client over TCP (port 50105): start/stop tracking, status, messages.

Sans-IO core plus a thin socket shell:

- :func:`encode_command`: one command -> bytes: words joined by exactly one space, no CR/LF,
  ASCII, at most :data:`MAX_COMMAND` characters, and a trailing NUL.
- :class:`ReplySplitter`: feed it received bytes, get complete replies back (each ends at a NUL;
  a reply split over several TCP segments is joined, several replies in one segment are split).
- :func:`parse_reply`: one reply text -> :class:`Reply`: ``dtrack2 ok``;
  ``dtrack2 err <n> "<text>"``; ``dtrack2 set <param ...> <value>``;
  ``dtrack2 msg <origin> <status> <frame> <errid> "<msg>"``; anything else is kind "other".
- :class:`DTrackCommand`: the TCP client. Every call has a timeout (default 10 s, like ART's
  SDK) and raises :class:`CommandTimeout`, :class:`CommandError` (an ``err`` reply, with its code
  and text) or :class:`CommandProtocolError` (an unexpected reply), each naming host:port and the
  command.

The controller's replies are NUL-terminated like the commands; a simulator must do the same.
"""

from __future__ import annotations

import re
import shlex
import socket
import time
from typing import NamedTuple

DEFAULT_PORT = 50105
MAX_COMMAND = 200                 # characters; ART's SDK limit (DTRACK2_PROT_MAXLEN)
MAX_REPLY = 4096                  # bytes of one reply (DTrack's are short); longer is an error
_SHOWN = 80                       # characters of a bad reply quoted in a message
STATUS_VALUES = ("none", "mea", "cal", "wait", "err")

_ERR = re.compile(r'dtrack2 err (-?\d{1,9})(?: "(.*)")?\s*\Z', re.S)
_MSG = re.compile(r'dtrack2 msg (\S+) (\S+) (\S+) (\S+)(?: "(.*)")?\s*\Z', re.S)


class CommandTimeout(TimeoutError):
    """No (complete) reply within the timeout."""


class CommandError(RuntimeError):
    """The controller answered ``dtrack2 err <code> "<text>"``."""

    def __init__(self, message: str, code: int, text: str):
        super().__init__(message)
        self.code, self.text = code, text


class CommandProtocolError(RuntimeError):
    """A reply that is not what the command expects (or not DTrack2 at all)."""


class Message(NamedTuple):
    """One event message from ``dtrack2 getmsg``: origin (e.g. "atc", "c03"), status (e.g.
    "error", "warning", "info"), frame counter, error id (hex in DTrack's output, kept as text)
    and the message text."""

    origin: str
    status: str
    frame: str
    errid: str
    text: str


class Reply(NamedTuple):
    """A parsed reply. ``kind``: "ok", "err", "set", "msg" or "other"; ``text`` is the reply
    without its NUL. For "err": ``code`` and ``message``; for "set": ``value`` is everything after
    ``dtrack2 set``; for "msg": ``msg`` is a :class:`Message`."""

    kind: str
    text: str
    code: int | None = None
    message: str | None = None
    value: str | None = None
    msg: Message | None = None


def encode_command(command: str) -> bytes:
    """The bytes to send for ``command`` (see the module docstring); ValueError if it cannot be
    sent as DTrack2 requires."""
    if "\0" in command or "\r" in command or "\n" in command:
        raise ValueError(f"command {command!r}: NUL, CR and LF are not allowed")
    words = command.split()
    text = " ".join(words)
    if not text:
        raise ValueError("empty command")
    if not text.isascii():
        raise ValueError(f"command {text!r}: only ASCII is allowed")
    if len(text) > MAX_COMMAND:
        raise ValueError(f"command of {len(text)} characters; DTrack2 takes at most {MAX_COMMAND}")
    return text.encode("ascii") + b"\0"


def parse_reply(text: str) -> Reply:
    """Classify one reply (without its NUL; trailing blanks and CR/LF are ignored). Never
    raises: anything malformed (``dtrack2 err <5000 digits>``, binary junk) is kind "other"."""
    t = text.strip()
    if t == "dtrack2 ok":
        return Reply("ok", t)
    if t.startswith("dtrack2 err"):
        m = _ERR.match(t)
        if m:
            return Reply("err", t, code=int(m.group(1)), message=m.group(2) or "")
        return Reply("other", t)
    if t.startswith("dtrack2 set "):
        return Reply("set", t, value=t[len("dtrack2 set "):])
    if t.startswith("dtrack2 msg "):
        m = _MSG.match(t)
        if m:
            return Reply("msg", t, msg=Message(m.group(1), m.group(2), m.group(3), m.group(4), m.group(5) or ""))
    return Reply("other", t)


class ReplySplitter:
    """Reassemble NUL-terminated replies from a TCP byte stream (pure)."""

    def __init__(self, max_reply: int = MAX_REPLY):
        self._buf = bytearray()
        self.max_reply = max_reply

    def feed(self, data: bytes) -> list[str]:
        """Add received bytes; return the replies completed by them (decoded, without NUL)."""
        self._buf += data
        out = []
        while True:
            nul = self._buf.find(b"\0")
            if nul < 0:
                break
            if nul > self.max_reply:
                raise CommandProtocolError(f"reply of {nul} bytes (more than {self.max_reply})")
            out.append(self._buf[:nul].decode("latin-1"))
            del self._buf[:nul + 1]
        if len(self._buf) > self.max_reply:
            raise CommandProtocolError(f"reply longer than {self.max_reply} bytes without a NUL")
        return out

    @property
    def pending(self) -> bytes:
        """Bytes of an incomplete reply."""
        return bytes(self._buf)


def _unquote(value: str) -> str:
    if len(value) >= 2 and value[0] == value[-1] == '"':
        try:
            return shlex.split(value)[0]
        except ValueError:
            return value[1:-1]
    return value


class DTrackCommand:
    """TCP command client. ``with DTrackCommand("192.168.0.1") as c: c.tracking_start()``.

    ``timeout`` (s) bounds connecting and each reply.
    """

    def __init__(self, host: str, port: int = DEFAULT_PORT, timeout: float = 10.0):
        self.host, self.port, self.timeout = host, port, timeout
        self._sock: socket.socket | None = None
        self._splitter = ReplySplitter()
        self._queued: list[str] = []

    @property
    def where(self) -> str:
        return f"{self.host}:{self.port}"

    def connect(self) -> "DTrackCommand":
        """Open the connection (done by ``with`` and by the first command)."""
        if self._sock is None:
            try:
                self._sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
            except socket.timeout:
                raise CommandTimeout(f"DTrack controller {self.where}: no connection within "
                                     f"{self.timeout} s") from None
            except OSError as err:
                raise ConnectionError(f"DTrack controller {self.where}: cannot connect: {err}") from err
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return self

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self):
        return self.connect()

    def __exit__(self, *exc):
        self.close()

    # ---- raw exchange ----

    def send(self, command: str) -> Reply:
        """Send one command and return its reply ("ok", "err", "set" or "msg"; nothing raised
        for "err"). A malformed reply raises :class:`CommandProtocolError` quoting its start."""
        data = encode_command(command)
        self.connect()
        try:
            self._sock.sendall(data)
        except OSError as err:
            self.close()
            raise ConnectionError(f"DTrack controller {self.where}: sending {command!r} failed: {err}") from err
        reply = parse_reply(self._receive(command))
        if reply.kind == "other":
            shown = reply.text[:_SHOWN] + ("..." if len(reply.text) > _SHOWN else "")
            raise CommandProtocolError(f"DTrack controller {self.where}: {command!r} answered "
                                       f"with a malformed reply {shown!r} ({len(reply.text)} "
                                       "characters)")
        return reply

    def _receive(self, command: str) -> str:
        if self._queued:
            return self._queued.pop(0)
        deadline = time.monotonic() + self.timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise CommandTimeout(f"DTrack controller {self.where}: no reply to {command!r} "
                                     f"within {self.timeout} s")
            self._sock.settimeout(remaining)
            try:
                chunk = self._sock.recv(4096)
            except socket.timeout:
                continue
            except OSError as err:
                self.close()
                raise ConnectionError(f"DTrack controller {self.where}: receiving the reply to "
                                      f"{command!r} failed: {err}") from err
            if not chunk:
                self.close()
                raise ConnectionError(f"DTrack controller {self.where} closed the connection "
                                      f"before replying to {command!r}")
            try:
                replies = self._splitter.feed(chunk)
            except CommandProtocolError as err:
                self.close()
                raise CommandProtocolError(f"DTrack controller {self.where}, {command!r}: {err}") from None
            if replies:
                self._queued.extend(replies[1:])
                return replies[0]

    def _expect_ok(self, command: str) -> None:
        reply = self.send(command)
        self._raise_for(command, reply)
        if reply.kind != "ok":
            raise CommandProtocolError(f"DTrack controller {self.where}: {command!r} answered "
                                       f"{reply.text[:_SHOWN]!r}, expected 'dtrack2 ok'")

    def _raise_for(self, command: str, reply: Reply) -> None:
        if reply.kind == "err":
            raise CommandError(f"DTrack controller {self.where}: {command!r} failed: error "
                               f"{reply.code} \"{reply.message[:200]}\"", reply.code, reply.message)

    # ---- the commands ----

    def get(self, parameter: str) -> str:
        """``dtrack2 get <parameter>`` -> the value of ``dtrack2 set <parameter> <value>``
        (surrounding quotes removed)."""
        param = " ".join(parameter.split())
        command = f"dtrack2 get {param}"
        reply = self.send(command)
        self._raise_for(command, reply)
        prefix = param + " "
        if reply.kind != "set" or not reply.value.startswith(prefix):
            raise CommandProtocolError(f"DTrack controller {self.where}: {command!r} answered "
                                       f"{reply.text[:_SHOWN]!r}, expected 'dtrack2 set {param} <value>'")
        return _unquote(reply.value[len(prefix):].strip())

    def tracking_start(self) -> None:
        """``dtrack2 tracking start``: start a measurement (raises on an ``err`` reply)."""
        self._expect_ok("dtrack2 tracking start")

    def tracking_stop(self) -> None:
        """``dtrack2 tracking stop``."""
        self._expect_ok("dtrack2 tracking stop")

    def status_active(self) -> str:
        """``dtrack2 get status active``: one of none, mea, cal, wait, err."""
        return self.get("status active")

    def system_access(self) -> str:
        """``dtrack2 get system access``: "full" if this connection may send commands, else "none"."""
        return self.get("system access")

    def messages(self, limit: int = 1000) -> list[Message]:
        """Poll ``dtrack2 getmsg`` until it answers ``dtrack2 ok`` (no message left); at most
        ``limit`` messages."""
        out = []
        for _ in range(limit):
            reply = self.send("dtrack2 getmsg")
            self._raise_for("dtrack2 getmsg", reply)
            if reply.kind == "ok":
                return out
            if reply.kind != "msg":
                raise CommandProtocolError(f"DTrack controller {self.where}: 'dtrack2 getmsg' answered "
                                           f"{reply.text[:_SHOWN]!r}, expected 'dtrack2 msg ...' or 'dtrack2 ok'")
            out.append(reply.msg)
        return out
