"""UDP receiver for DTrack output: a thin socket shell around :func:`vrfighter.drivers.dtrack.parse`.

Two parts, following the sans-IO style:

- :class:`StreamMonitor` (pure, no sockets, no clock of its own): fed one observation per
  datagram with its arrival time, it counts frames, gaps in ``fr``, parse errors and the rate,
  and reports *lost* when no datagram arrived for ``lost_after`` seconds and *reacquired* when one
  comes again.
- :class:`Receiver` (the shell): a UDP socket (unicast, or multicast with the group joined on a
  chosen interface) read by its own thread. When several datagrams are queued it drains them all
  and parses only the **newest** (the others are counted as ``superseded``), stamps each arrival
  with ``time.monotonic()`` right after ``recvfrom``, rejects datagrams over ``max_size`` (32 KiB)
  and, when ``allowed_sources`` is given, drops (and counts) datagrams from any other address
  before anything else is done with them (read with ``recvfrom_into`` into one reused buffer,
  in batches; see :mod:`vrfighter.drivers.sources` for how addresses compare).
  Optionally it sends a stateful-firewall dummy datagram to the controller (port 50107) from the
  data socket, at start and every ``firewall_interval`` seconds. ``stop()`` wakes the thread at
  once (a socketpair) and joins it.

Consumers call :meth:`Receiver.next` (blocks until a datagram newer than the last one returned),
or :meth:`Receiver.latest` (non-blocking peek), or pass ``on_frame``; ``on_datagram`` sees every
accepted datagram, superseded ones included (for recording). Times are seconds of
``time.monotonic()``.
"""

from __future__ import annotations

import collections
import ipaddress
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass, replace
from typing import Callable, NamedTuple

from .dtrack import Frame, parse
from .dtrack.fastpath import FastPath
from .sources import SourceFilter, resolve_allowed_hosts

DEFAULT_PORT = 5000
MAX_DATAGRAM = 32768            # bytes; DTrack SDK's default buffer
FIREWALL_PORT = 50107           # the controller's source port for tracking data
FIREWALL_PAYLOAD = b"fw4vrfighter"
FR_MODULUS = 1 << 32            # DTrack's frame counter is 32-bit: it wraps here
MAX_SYNC_HZ = 2000.0            # above any DTrack sync frequency: bounds a plausible fr jump
DRAIN_BATCH = 256               # datagrams read per drain before the loop looks around again
DEFAULT_RCVBUF = 1 << 21        # bytes asked for (the kernel may cap it): rides out a flood


class Received(NamedTuple):
    """One parsed datagram: the frame, its ``arrival`` (time.monotonic s), the sender
    ``(host, port)``, the raw bytes and the receiver's running sequence number (1, 2, ...)."""

    frame: Frame
    arrival: float
    source: tuple
    data: bytes
    seq: int


class ReceiverEvent(NamedTuple):
    """A change of tracking state: ``kind`` is "acquired" (first datagram), "lost" or
    "reacquired"; ``time`` in monotonic s; ``detail`` says why."""

    kind: str
    time: float
    detail: str


@dataclass(frozen=True)
class ReceiverStats:
    """Counters since start. ``frames`` = datagrams parsed and delivered; ``superseded`` =
    accepted datagrams dropped because a newer one was queued behind them; ``missing_frames`` =
    ``fr`` values skipped (sum over ``gaps``); ``out_of_order`` = ``fr`` not above the previous one
    (a controller restart resets it); ``parse_errors`` = datagrams whose frame had errors (of
    them ``error_frames`` not DTrack at all), ``error_lines`` = bad lines in total; ``oversize`` and
    ``rejected_sources`` = datagrams dropped unparsed; ``rate_hz`` = accepted datagrams per second
    over the last ``rate_window`` s; ``tracking`` = a datagram arrived within ``lost_after``;
    ``resyncs`` = ``fr`` jumps too large for the time elapsed (a forged counter, a controller
    restart): counted, not taken as missing frames. ``fr`` wraps at 2**32 without a gap."""

    datagrams: int = 0
    frames: int = 0
    superseded: int = 0
    gaps: int = 0
    missing_frames: int = 0
    out_of_order: int = 0
    parse_errors: int = 0
    error_frames: int = 0
    error_lines: int = 0
    oversize: int = 0
    rejected_sources: int = 0
    rate_hz: float = 0.0
    tracking: bool = False
    lost_events: int = 0
    resyncs: int = 0
    last_fr: int | None = None
    last_arrival: float | None = None


def peek_fr(data: bytes) -> int | None:
    """The frame counter of a datagram whose first line is ``fr N``, without parsing the rest."""
    if not data.startswith(b"fr "):
        return None
    end = 3
    while end < len(data) and 48 <= data[end] <= 57 and end < 24:
        end += 1
    return int(data[3:end]) if end > 3 else None


class StreamMonitor:
    """Pure bookkeeping over a stream of datagrams (no I/O; the caller passes the times).

    ``observe(fr, arrival, error_lines, not_dtrack)`` for each accepted datagram, in arrival
    order; ``check(now)`` whenever convenient (returns a "lost" event once per silence);
    ``observe`` returns an "acquired"/"reacquired" event when the stream (re)starts.
    ``fr_step`` is the expected increment of ``fr`` between datagrams (DTrack can output every
    n-th frame).
    """

    def __init__(self, lost_after: float = 0.5, rate_window: float = 1.0, fr_step: int = 1):
        if lost_after <= 0 or rate_window <= 0 or fr_step < 1:
            raise ValueError("lost_after and rate_window must be > 0 and fr_step >= 1")
        self.lost_after, self.rate_window, self.fr_step = lost_after, rate_window, fr_step
        self._s = ReceiverStats()
        self._arrivals: collections.deque = collections.deque()
        self._ever = False

    def observe(self, fr: int | None, arrival: float, error_lines: int = 0,
                not_dtrack: bool = False, superseded: bool = False) -> ReceiverEvent | None:
        """Account one accepted datagram; returns an acquired/reacquired event or None."""
        s = self._s
        changes = {"datagrams": s.datagrams + 1, "last_arrival": arrival}
        if superseded:
            changes["superseded"] = s.superseded + 1
        else:
            changes["frames"] = s.frames + 1
        if error_lines:
            changes["parse_errors"] = s.parse_errors + 1
            changes["error_lines"] = s.error_lines + error_lines
            if not_dtrack:
                changes["error_frames"] = s.error_frames + 1
        if fr is not None:
            if s.last_fr is not None:
                step = (fr - s.last_fr) % FR_MODULUS  # a wrap is a small step forward
                elapsed = 0.0 if s.last_arrival is None else max(0.0, arrival - s.last_arrival)
                plausible = self.fr_step * (2 + int(elapsed * MAX_SYNC_HZ))
                if step == 0 or step >= FR_MODULUS // 2:
                    changes["out_of_order"] = s.out_of_order + 1
                elif step > plausible:
                    changes["resyncs"] = s.resyncs + 1
                elif step > self.fr_step:
                    changes["gaps"] = s.gaps + 1
                    changes["missing_frames"] = s.missing_frames + step // self.fr_step - 1
            changes["last_fr"] = fr
        arrivals = self._arrivals
        arrivals.append(arrival)
        while arrivals and arrivals[0] < arrival - self.rate_window:
            arrivals.popleft()
        span = arrivals[-1] - arrivals[0]
        changes["rate_hz"] = (len(arrivals) - 1) / span if span > 0 else 0.0
        event = None
        if not s.tracking:
            changes["tracking"] = True
            kind = "reacquired" if self._ever else "acquired"
            gap = "" if s.last_arrival is None else f" after {arrival - s.last_arrival:.3f} s of silence"
            event = ReceiverEvent(kind, arrival, f"datagram received{gap}")
            self._ever = True
        self._s = replace(s, **changes)
        return event

    def observe_dropped(self, oversize: int | bool = 0, rejected: int = 0) -> None:
        """Count datagrams dropped unparsed: ``oversize`` too large (a bool counts one, as
        before), ``rejected`` from a source not allowed."""
        s = self._s
        if oversize is True:
            oversize = 1
        elif oversize is False and not rejected:
            rejected = 1
        self._s = replace(s, oversize=s.oversize + int(oversize),
                          rejected_sources=s.rejected_sources + rejected)

    def check(self, now: float) -> ReceiverEvent | None:
        """A "lost" event if tracking and nothing arrived for ``lost_after`` s, else None."""
        s = self._s
        if s.tracking and s.last_arrival is not None and now - s.last_arrival > self.lost_after:
            self._s = replace(s, tracking=False, lost_events=s.lost_events + 1, rate_hz=0.0)
            self._arrivals.clear()
            return ReceiverEvent("lost", now, f"no datagram for {now - s.last_arrival:.3f} s "
                                              f"(limit {self.lost_after} s)")
        return None

    @property
    def stats(self) -> ReceiverStats:
        return self._s


def open_socket(port: int = DEFAULT_PORT, multicast_group: str | None = None,
                interface: str | None = None, rcvbuf: int | None = None) -> socket.socket:
    """A bound, non-blocking UDP socket. Unicast: bound to ``interface`` (default all).
    Multicast (``multicast_group`` in 224.0.0.0/4): bound to all addresses on ``port`` with
    SO_REUSEADDR, the group joined on ``interface`` (default: the kernel's choice). An IPv6
    ``interface`` (``"::"``: all, v4 and v6; ``"::1"``) gives an IPv6 socket; on ``"::"`` IPv4
    senders then appear as ``::ffff:a.b.c.d``."""
    v6 = multicast_group is None and interface is not None and ":" in interface
    sock = socket.socket(socket.AF_INET6 if v6 else socket.AF_INET, socket.SOCK_DGRAM)
    try:
        if v6 and hasattr(socket, "IPV6_V6ONLY"):
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY,
                            0 if ipaddress.ip_address(interface.split("%")[0]).is_unspecified else 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if rcvbuf:
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
            except OSError:
                pass  # the default buffer still works
        if multicast_group is not None:
            group = ipaddress.ip_address(multicast_group)
            if not group.is_multicast or group.version != 4:
                raise ValueError(f"multicast group {multicast_group} is not an IPv4 multicast address "
                                 "(224.0.0.0/4)")
            sock.bind(("", port))
            mreq = struct.pack("4s4s", socket.inet_aton(str(group)),
                               socket.inet_aton(interface or "0.0.0.0"))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
        else:
            sock.bind((interface or "", port))
        sock.setblocking(False)
    except BaseException:
        sock.close()
        raise
    return sock


class Receiver:
    """DTrack UDP receiver running in its own thread. See the module docstring.

    Parameters: ``port`` (0 picks a free one, see :attr:`port`); ``multicast_group`` and
    ``interface`` (see :func:`open_socket`); ``allowed_sources``: a
    :class:`~vrfighter.drivers.sources.SourceFilter`, or host names / addresses (resolved now,
    ``"any"`` for any; :class:`~vrfighter.drivers.sources.AllowedHostsError` names a bad
    entry), or None for any;
    ``lost_after`` s of silence before "lost"; ``max_size`` bytes; ``fr_step`` (see
    :class:`StreamMonitor`); ``firewall_to``: controller host (or ``(host, port)``) to send the
    stateful-firewall datagram to, None for none; callbacks ``on_frame(Received)``,
    ``on_event(ReceiverEvent)``, ``on_datagram(data, arrival, source)`` run in the receiver
    thread and must be quick; an exception in one is counted in ``callback_errors`` and does not
    stop the thread.
    """

    def __init__(self, port: int = DEFAULT_PORT, multicast_group: str | None = None,
                 interface: str | None = None, allowed_sources=None, lost_after: float = 0.5,
                 max_size: int = MAX_DATAGRAM, fr_step: int = 1, firewall_to=None,
                 firewall_interval: float = 10.0, on_frame: Callable | None = None,
                 on_event: Callable | None = None, on_datagram: Callable | None = None,
                 rcvbuf: int | None = DEFAULT_RCVBUF, poll_interval: float = 0.02):
        # everything that can be refused is checked before the socket exists
        if not isinstance(allowed_sources, SourceFilter):
            allowed_sources = resolve_allowed_hosts(allowed_sources)
        self.source_filter = allowed_sources
        #: the allowed addresses (strings), None for any
        self.allowed_sources = None if allowed_sources.accepts_any else frozenset(
            str(a) for a in allowed_sources.addresses)
        self._monitor = StreamMonitor(lost_after=lost_after, fr_step=fr_step)
        self._sock = open_socket(port, multicast_group, interface, rcvbuf)
        self._port = self._sock.getsockname()[1]
        self.multicast_group, self.interface = multicast_group, interface
        self.max_size = max_size
        self._buffer = bytearray(max_size + 1)  # one buffer for every recvfrom_into
        self._fast = FastPath()  # this stream's parser caches
        if isinstance(firewall_to, str):
            firewall_to = (firewall_to, FIREWALL_PORT)
        self.firewall_to, self.firewall_interval = firewall_to, firewall_interval
        self.on_frame, self.on_event, self.on_datagram = on_frame, on_event, on_datagram
        self.poll_interval = min(poll_interval, lost_after / 4)
        self.events: collections.deque = collections.deque(maxlen=1000)
        self.callback_errors = 0
        self.firewall_sent = 0
        self._lock = threading.Lock()
        self._new = threading.Condition(self._lock)
        self._latest: Received | None = None
        self._taken = 0
        self._seq = 0
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._stop = False
        self._thread: threading.Thread | None = None
        #: the exception that ended the thread, if one did (``next`` then returns None)
        self.error: BaseException | None = None

    @property
    def port(self) -> int:
        """The bound UDP port (useful when constructed with port 0)."""
        return self._port

    # ---- life cycle ----

    def start(self) -> "Receiver":
        """Start the receiver thread (once); returns self."""
        if self._thread is not None:
            raise RuntimeError("receiver already started")
        self._thread = threading.Thread(target=self._run, name=f"dtrack-receiver:{self.port}", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread and close the sockets; safe to call twice."""
        self._stop = True
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise RuntimeError(f"receiver thread on port {self.port} did not stop within {timeout} s")
        for s in (self._sock, self._wake_r, self._wake_w):
            s.close()
        with self._new:
            self._new.notify_all()

    def __enter__(self):
        return self.start() if self._thread is None else self

    def __exit__(self, *exc):
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ---- consumer side ----

    def latest(self) -> Received | None:
        """The newest parsed datagram, or None yet; does not mark it taken."""
        with self._lock:
            return self._latest

    def next(self, timeout: float | None = None) -> Received | None:
        """The newest datagram not yet returned by ``next``; waits up to ``timeout`` s
        (None = forever) for one; None on timeout or after stop."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._new:
            while self._latest is None or self._latest.seq <= self._taken:
                if self._stop:
                    return None
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self._new.wait(remaining)
            self._taken = self._latest.seq
            return self._latest

    def stats(self) -> ReceiverStats:
        """A snapshot of the counters (see :class:`ReceiverStats`)."""
        with self._lock:
            return self._monitor.stats

    # ---- the thread ----

    def _call(self, fn, *args) -> None:
        try:
            fn(*args)
        except Exception:  # noqa: BLE001 - a consumer's bug must not stop tracking
            self.callback_errors += 1

    def _emit(self, event: ReceiverEvent | None) -> None:
        if event is None:
            return
        self.events.append(event)
        if self.on_event is not None:
            self._call(self.on_event, event)

    def _send_firewall(self) -> None:
        try:
            self._sock.sendto(FIREWALL_PAYLOAD, self.firewall_to)
            self.firewall_sent += 1
        except OSError:
            pass  # best effort: a missing route must not stop reception

    def _drain(self) -> list:
        """Datagrams queued now (at most :data:`DRAIN_BATCH`): [(data, source, arrival)],
        oldest first, accepted only. A stranger's datagram costs one ``recvfrom_into`` into the
        reused buffer and one cached address check; only accepted ones are copied."""
        got = []
        limit = self.max_size
        buf = self._buffer
        view = memoryview(buf)
        allows = self.source_filter.allows
        recv = self._sock.recvfrom_into
        oversize = rejected = 0
        for _ in range(DRAIN_BATCH):
            try:
                n, source = recv(buf)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                if self._stop:
                    break
                raise
            if not allows(source[0]):
                rejected += 1
            elif n > limit:
                oversize += 1
            else:
                got.append((bytes(view[:n]), source, time.monotonic()))
        view.release()
        if oversize or rejected:
            with self._lock:
                self._monitor.observe_dropped(oversize=oversize, rejected=rejected)
        return got

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # noqa: BLE001 - kept for the owner to inspect
            self.error = exc
            self._stop = True
            with self._new:
                self._new.notify_all()

    def _loop(self) -> None:
        next_firewall = time.monotonic()
        watch = [self._sock, self._wake_r]
        while not self._stop:
            if self.firewall_to is not None and time.monotonic() >= next_firewall:
                self._send_firewall()
                next_firewall = time.monotonic() + self.firewall_interval
            readable, _, _ = select.select(watch, [], [], self.poll_interval)
            if self._stop:
                break
            if self._sock in readable:
                got = self._drain()
                if got:
                    self._deliver(got)
            with self._lock:
                event = self._monitor.check(time.monotonic())
            self._emit(event)

    def _deliver(self, got: list) -> None:
        for data, source, arrival in got[:-1]:
            if self.on_datagram is not None:
                self._call(self.on_datagram, data, arrival, source)
            with self._lock:
                event = self._monitor.observe(peek_fr(data), arrival, superseded=True)
            self._emit(event)
        data, source, arrival = got[-1]
        if self.on_datagram is not None:
            self._call(self.on_datagram, data, arrival, source)
        frame = parse(data, self._fast)
        not_dtrack = bool(frame.errors) and frame.fr is None and frame == Frame(errors=frame.errors)
        with self._new:
            self._seq += 1
            received = Received(frame, arrival, source, data, self._seq)
            event = self._monitor.observe(frame.fr, arrival, len(frame.errors), not_dtrack)
            self._latest = received
            self._new.notify_all()
        self._emit(event)
        if self.on_frame is not None:
            self._call(self.on_frame, received)
