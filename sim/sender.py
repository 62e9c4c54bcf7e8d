"""Sending datagrams over real UDP on a schedule that does not drift.

:class:`UdpSender` is the socket (unicast to a host, or multicast to a group with a TTL and an
outgoing interface). :func:`run_paced` sends a stream of ``(offset_s, make_payload)`` items, each
at ``start + offset_s`` on the monotonic clock: deadlines are computed from the start, never from
the previous send, so the rate does not drift however late one send is. An item more than
``skip_late_s`` behind is skipped (a controller that stalls does not catch up in a burst either),
and while the gate is closed (tracking stopped) items are consumed but not sent.

The clock and the sleep are parameters so tests and benchmarks can substitute them.
"""

from __future__ import annotations

import ipaddress
import math
import socket
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable

DEFAULT_DATA_PORT = 5000
CONTROLLER_SOURCE_PORT = 50107   # the port a real controller sends from


def is_multicast(host: str) -> bool:
    """True for an IPv4 address in 224.0.0.0/4."""
    try:
        return ipaddress.ip_address(host).is_multicast
    except ValueError:
        return False


class UdpSender:
    """A UDP socket sending to one destination.

    ``host``/``port``: unicast destination or multicast group. For a group, ``ttl`` is the multicast
    TTL (1 = this subnet), ``interface`` the local IPv4 address to send from (None = the kernel's
    choice) and ``loopback`` whether this host's own listeners receive it. ``source_port``: bind the
    sending port (e.g. 50107 like a real controller); 0 = any. A host name is resolved once
    here; OSError (socket.gaierror included) when it cannot be.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_DATA_PORT, *, ttl: int = 1,
                 interface: str | None = None, loopback: bool = True, source_port: int = 0):
        self.destination = (socket.gethostbyname(host), int(port))   # resolve once, not per datagram
        self.multicast = is_multicast(self.destination[0])
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if source_port:
                sock.bind(("", source_port))
            if self.multicast:
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, int(ttl))
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1 if loopback else 0)
                if interface:
                    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(interface))
        except OSError:
            sock.close()
            raise
        self._sock = sock

    def send(self, payload: bytes) -> None:
        """Send one datagram; raises OSError on a network error (the pacing loop counts them)."""
        self._sock.sendto(payload, self.destination)

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> "UdpSender":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class SendStats:
    """What a paced run did. Times are monotonic seconds; lateness is actual minus planned send time.

    ``sent``: datagrams handed to the socket. ``lost``: items the payload maker dropped (simulated
    packet loss). ``gated``: items due while tracking was stopped. ``late_skipped``: items skipped
    because they were too late. ``send_errors``: OSErrors from the socket.
    """

    sent: int = 0
    lost: int = 0
    gated: int = 0
    late_skipped: int = 0
    send_errors: int = 0
    first_send: float | None = None
    last_send: float | None = None
    max_late_s: float = 0.0
    sum_late_s: float = 0.0

    def note_send(self, now: float, late: float) -> None:
        self.sent += 1
        if self.first_send is None:
            self.first_send = now
        self.last_send = now
        self.max_late_s = max(self.max_late_s, late)
        self.sum_late_s += late

    @property
    def rate_hz(self) -> float:
        """Datagrams per second between the first and the last send (0 with fewer than two)."""
        if self.sent < 2 or self.last_send is None or self.last_send <= self.first_send:
            return 0.0
        return (self.sent - 1) / (self.last_send - self.first_send)

    @property
    def mean_late_s(self) -> float:
        return self.sum_late_s / self.sent if self.sent else 0.0

    def as_dict(self) -> dict:
        return {"sent": self.sent, "lost": self.lost, "gated": self.gated,
                "late_skipped": self.late_skipped, "send_errors": self.send_errors,
                "rate_hz": round(self.rate_hz, 3), "mean_late_ms": round(self.mean_late_s * 1e3, 3),
                "max_late_ms": round(self.max_late_s * 1e3, 3)}


def frame_offsets(rate_hz: float, count: int | None = None) -> Iterable[float]:
    """Planned offsets ``k / rate_hz`` seconds for k = 0, 1, ... (``count`` of them, or forever)."""
    if not (0.0 < rate_hz <= 10_000.0):
        raise ValueError(f"rate {rate_hz} Hz: expected 0 < rate <= 10000")
    k = 0
    while count is None or k < count:
        yield k / rate_hz
        k += 1


def parse_pause(text: str) -> tuple[float, float]:
    """``"START:END"`` seconds (``END`` may be ``inf``) -> ``(start, end)``; ValueError naming it."""
    try:
        start_text, end_text = text.split(":")
        start, end = float(start_text), float(end_text)
    except ValueError:
        raise ValueError(f"{text!r}: expected START:END in seconds, e.g. 2:3.5") from None
    if not (0.0 <= start < end) or math.isnan(end):
        raise ValueError(f"{text!r}: expected 0 <= START < END")
    return start, end


def paused_items(items: Iterable[tuple[float, Callable[[], bytes | None]]],
                 pauses: Iterable[tuple[float, float]]):
    """``items`` with nothing sent while an offset is in one of the ``pauses`` (``[start, end)``
    seconds): the controller stops sending (the frame counter keeps counting), as when its
    measurement stalls or a cable is pulled; the pacing loop counts those frames as lost."""
    pauses = tuple(pauses)
    nothing = lambda: None  # noqa: E731
    for offset, make in items:
        if any(start <= offset < end for start, end in pauses):
            yield offset, nothing
        else:
            yield offset, make


def run_paced(items: Iterable[tuple[float, Callable[[], bytes | None]]], send: Callable[[bytes], None],
              *, gate: Callable[[], bool] = lambda: True, stop: threading.Event | None = None,
              duration_s: float | None = None, skip_late_s: float = math.inf,
              clock: Callable[[], float] = time.monotonic,
              sleep: Callable[[float], None] = time.sleep, start: float | None = None,
              stats: SendStats | None = None) -> SendStats:
    """Send each item at ``start + offset_s`` (monotonic seconds); return the statistics.

    ``items`` yields ``(offset_s, make)`` in increasing offset; ``make()`` is called at send time and
    returns the datagram, or None to drop it (counted as lost). ``gate()`` false means tracking is
    stopped: the item is consumed without calling ``make``. The run ends when the items run out,
    ``stop`` is set, or an item's offset reaches ``duration_s``. Sleeping is in slices of at most
    50 ms so ``stop`` is noticed promptly.
    """
    stats = stats or SendStats()
    start = clock() if start is None else start
    for offset, make in items:
        if duration_s is not None and offset >= duration_s:
            break
        due = start + offset
        while True:
            if stop is not None and stop.is_set():
                return stats
            remaining = due - clock()
            if remaining <= 0.0:
                break
            sleep(min(remaining, 0.05))
        now = clock()
        late = now - due
        if late > skip_late_s:
            stats.late_skipped += 1
            continue
        if not gate():
            stats.gated += 1
            continue
        payload = make()
        if payload is None:
            stats.lost += 1
            continue
        try:
            send(payload)
        except OSError:
            stats.send_errors += 1
            continue
        stats.note_send(clock(), late)
    return stats
