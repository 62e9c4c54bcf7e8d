"""Tracker health as a pure state machine: is the controller's stream arriving, and what does it say?

No sockets and no clock of its own: the owner feeds :meth:`TrackerHealth.datagram` with each
accepted datagram's arrival time (seconds, any monotonic clock) and its parsed frame, and calls
:meth:`TrackerHealth.check` with the current time of the same clock (e.g. once per rendered
frame). Rules:

- *silent* when no datagram arrived within ``start_grace`` (2 s) of :attr:`started`, or none for
  ``silence`` (1 s) at any later time; *back* when datagrams resume. Each change is one
  :class:`HealthEvent` (``tracker_silent`` / ``tracker_back``, the log's names) returned once.
- :meth:`status` gives what the console shows: the datagram rate over the last
  ``rate_window`` s (Hz), the marker count (the ``3d`` line, else the ``st`` general group), the
  controller's ``st`` status (cameras, bodies, markers; errors and warnings), and the ``ts2``
  exposure-to-send delay (ms) when the controller sends it.
- :meth:`alarm` is the operator's text while silent: the UDP port and interface listened on,
  the allow-list, and the likely causes (controller not measuring, a firewall, a wrong port,
  a wrong allow-list).
"""

from __future__ import annotations

import collections
from typing import NamedTuple

from .frame import Frame

START_GRACE_S = 2.0
SILENCE_S = 1.0


class HealthEvent(NamedTuple):
    """``kind`` is ``tracker_silent`` or ``tracker_back``; ``time`` on the owner's clock (s);
    ``message`` for the console and the log."""

    kind: str
    time: float
    message: str


class HealthStatus(NamedTuple):
    """One console line's worth: ``state`` is ``waiting`` (nothing yet, within the grace),
    ``ok`` or ``silent``; ``rate_hz`` datagrams per second; ``markers`` the last frame's marker
    count (None when it sent none); ``st`` the controller's status line (None when not sent);
    ``latency_ms`` the ``ts2`` exposure-to-send delay (None when not sent); ``datagrams`` in
    total; ``silent_s`` how long nothing has arrived."""

    state: str
    rate_hz: float
    markers: int | None
    st: dict | None
    latency_ms: float | None
    datagrams: int
    silent_s: float


class TrackerHealth:
    """See the module docstring. ``port`` and ``interface`` (``""``/None: all) and
    ``allowed`` (a description of the allow-list) only go into the texts."""

    def __init__(self, started: float, port: int, interface: str | None = None,
                 allowed: str = "any host", start_grace: float = START_GRACE_S,
                 silence: float = SILENCE_S, rate_window: float = 1.0):
        if start_grace <= 0 or silence <= 0 or rate_window <= 0:
            raise ValueError("start_grace, silence and rate_window must be > 0 s")
        self.started, self.port = started, port
        self.interface = interface or "all interfaces"
        self.allowed = allowed
        self.start_grace, self.silence, self.rate_window = start_grace, silence, rate_window
        self.datagrams = 0
        self.first_arrival: float | None = None
        self.last_arrival: float | None = None
        self.silent = False
        self.silences = 0
        self._arrivals: collections.deque = collections.deque()
        self._markers: int | None = None
        self._st: dict | None = None
        self._latency_ms: float | None = None

    @property
    def ever_received(self) -> bool:
        """True once any datagram arrived (a session without one ends with exit 3)."""
        return self.datagrams > 0

    def datagram(self, arrival: float, frame: Frame | None = None) -> HealthEvent | None:
        """Account one accepted datagram; returns ``tracker_back`` when it ends a silence."""
        self.datagrams += 1
        if self.first_arrival is None:
            self.first_arrival = arrival
        gap = None if self.last_arrival is None else arrival - self.last_arrival
        self.last_arrival = arrival
        arrivals = self._arrivals
        arrivals.append(arrival)
        while arrivals and arrivals[0] < arrival - self.rate_window:
            arrivals.popleft()
        if frame is not None:
            self._take(frame)
        if self.silent:
            self.silent = False
            after = (f"after {gap:.1f} s of silence" if gap is not None
                     else f"{arrival - self.started:.1f} s after start")
            return HealthEvent("tracker_back", arrival,
                               f"tracker data back on UDP port {self.port} ({after})")
        return None

    def _take(self, frame: Frame) -> None:
        if frame.markers is not None:
            self._markers = len(frame.markers)
        status = frame.status
        if status is not None:
            st = {}
            if status.general is not None:
                st["cameras"], st["bodies"], st["markers"] = status.general
                if frame.markers is None:
                    self._markers = status.general[2]
            if status.messages is not None:
                (st["camera_errors"], st["camera_warnings"], st["errors"], st["warnings"],
                 st["infos"]) = status.messages
            if status.cameras is not None:
                st["cameras_reporting"] = len(status.cameras)
            self._st = st
        if frame.ts2 is not None:
            self._latency_ms = frame.ts2.latency_us / 1000.0

    def check(self, now: float) -> HealthEvent | None:
        """``tracker_silent`` once when the stream is (or has gone) silent, else None."""
        if self.silent:
            return None
        if self.last_arrival is None:
            if now - self.started < self.start_grace:
                return None
            why = f"no tracker data within {now - self.started:.1f} s of start"
        else:
            if now - self.last_arrival < self.silence:
                return None
            why = f"no tracker data for {now - self.last_arrival:.1f} s"
        self.silent = True
        self.silences += 1
        self._arrivals.clear()
        return HealthEvent("tracker_silent", now, f"{why}; {self.alarm()}")

    def status(self, now: float) -> HealthStatus:
        """What the console shows now (see :class:`HealthStatus`)."""
        arrivals = [t for t in self._arrivals if t >= now - self.rate_window]
        rate = len(arrivals) / self.rate_window if not self.silent else 0.0
        if self.silent:
            state = "silent"
        elif self.last_arrival is None:
            state = "waiting"
        else:
            state = "ok"
        since = self.last_arrival if self.last_arrival is not None else self.started
        return HealthStatus(state, rate, self._markers, self._st, self._latency_ms,
                            self.datagrams, max(0.0, now - since))

    def alarm(self) -> str:
        """The operator's text: where we listen and why nothing may arrive."""
        where = f"listening on UDP port {self.port}, {self.interface}, accepting {self.allowed}"
        causes = ["the controller is not measuring (start it in DTrack, or over TCP 50105)",
                  f"a firewall blocks UDP port {self.port} on this machine",
                  f"DTrack's output goes to another port or host (Settings > Output: "
                  f"this machine, port {self.port})",
                  "the allow-list (tracker.allowed_hosts / tracker.controller) does not name "
                  "the controller's address"]
        return f"{where}. Likely causes: " + "; ".join(causes) + "."

    def summary(self, now: float) -> dict:
        """For the session log and the report: the status as plain data."""
        s = self.status(now)
        return {"state": s.state, "rate_hz": round(s.rate_hz, 2), "markers": s.markers,
                "st": s.st, "latency_ms": s.latency_ms, "datagrams": s.datagrams,
                "silences": self.silences, "ever_received": self.ever_received,
                "port": self.port, "interface": self.interface}
