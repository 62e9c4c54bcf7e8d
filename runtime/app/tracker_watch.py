"""The session's side of the tracker: which senders the receiver takes, where it listens, and
whether the controller's stream is arriving (the alarm the operator sees).

- :func:`source_filter` is the receiver's allow-list for a rig's ``[tracker]``: what the rig file
  resolved when it loaded (``allowed_hosts``, else the ``controller`` alone; ``["any"]`` only
  when the file says so), ``127.0.0.1`` with the simulator.
- :func:`listen_interface`: the rig's ``interface`` (the simulator: loopback); when it names none
  and the allow-list holds
  an IPv6 address, ``"::"`` (one dual-stack socket: IPv6 senders and IPv4 ones as
  ``::ffff:a.b.c.d``, which compare as IPv4).
- :class:`TrackerWatch` wraps the pure :class:`vrfighter.drivers.dtrack.health.TrackerHealth`
  for the frame loop: :meth:`TrackerWatch.tick` once a frame gives the log events
  (``tracker_silent``, ``tracker_back``, and ``tracker_status`` once a second: rate, marker
  count, the controller's ``st`` status, the ``ts2`` exposure-to-send delay), and it keeps the
  console panel and the HUD's alarm lines current. A session that never received a datagram
  says so at the end (``vrfighter run`` exits 3).
"""

from __future__ import annotations

import textwrap
from typing import Callable

from vrfighter.drivers.dtrack.health import TrackerHealth
from vrfighter.drivers.sources import ANY, SourceFilter, resolve_allowed_hosts

SIM_SOURCES = ("127.0.0.1",)
STATUS_INTERVAL_S = 1.0
"""How often the log gets a ``tracker_status`` row."""


def source_filter(tracker, sim: bool) -> SourceFilter:
    """The allow-list for ``tracker`` (a :class:`vrfighter.rig.model.TrackerConfig`); raises
    :class:`vrfighter.drivers.sources.AllowedHostsError` naming a bad entry."""
    if sim:
        return resolve_allowed_hosts(SIM_SOURCES)
    resolved = getattr(tracker, "resolved_sources", None)
    if resolved is None:        # a TrackerConfig made in code: the rig file's rules, resolved now
        resolved = (list(tracker.allowed_hosts) if tracker.allowed_hosts
                    else [tracker.controller] if tracker.controller else [])
    if any(str(e).lower() == ANY for e in resolved):
        return resolve_allowed_hosts(None)
    return resolve_allowed_hosts(list(resolved))


def listen_interface(tracker, sources: SourceFilter, sim: bool) -> str | None:
    """The address to bind (None: all IPv4 interfaces); see the module docstring."""
    if sim:   # the simulator sends over loopback: nobody else on the network needs to reach us
        return tracker.interface or "127.0.0.1"
    if tracker.interface or tracker.multicast_group:
        return tracker.interface
    if sources.addresses and any(a.version == 6 for a in sources.addresses):
        return "::"
    return None


def describe_interface(interface: str | None, multicast_group: str | None = None) -> str:
    """``all interfaces (IPv4)``, ``interface 10.0.0.2``, ``all interfaces (IPv4 and IPv6)``..."""
    if multicast_group:
        return f"multicast group {multicast_group} on " + (f"interface {interface}" if interface
                                                           else "the default interface")
    if not interface or interface == "0.0.0.0":
        return "all interfaces (IPv4)"
    if interface == "::":
        return "all interfaces (IPv4 and IPv6)"
    return f"interface {interface}"


class TrackerWatch:
    """The frame loop's view of the tracker (module docstring). ``receiver`` gives ``stats()``
    (rejected senders, the rate over every datagram); ``started`` on the session's clock."""

    def __init__(self, receiver, sources: SourceFilter, started: float, *, port: int,
                 interface: str | None = None, multicast_group: str | None = None, sim: bool = False):
        self.receiver, self.sources, self.sim = receiver, sources, sim
        self.port = port
        self.where = describe_interface(interface, multicast_group)
        self.health = TrackerHealth(started, port, self.where, sources.describe())
        self._status_due = started + STATUS_INTERVAL_S
        self.last_message = ""

    # ---- start and end

    def start_lines(self) -> list[str]:
        """What ``run`` prints when it starts listening (the second, a warning, when any host or
        no host is accepted)."""
        lines = [f"tracker: listening on UDP port {self.port}, {self.where}, "
                 f"accepting datagrams from {self.sources.describe()}"]
        if self.sources.accepts_any:
            lines.append('warning: tracker.allowed_hosts = ["any"]: datagrams from any host on the '
                         "network reach the frame loop (a stranger's or forged frames included)")
        elif not self.sources.addresses:
            lines.append("warning: no tracker sender is allowed (set tracker.controller or "
                         "tracker.allowed_hosts in the rig file): every datagram will be dropped")
        return lines

    def summary(self, now: float) -> dict:
        """For the session result, the log's last ``tracker_status`` and the report."""
        out = self.health.summary(now)
        out["allowed"] = self.sources.describe()
        out["sim"] = self.sim
        stats = self._stats()
        if stats is not None:
            out["rejected_sources"] = int(stats.rejected_sources)
            out["oversize"] = int(stats.oversize)
            out["parse_errors"] = int(stats.parse_errors)
        if not self.health.ever_received:
            out["message"] = (f"the tracker never delivered: no datagram on UDP port {self.port} "
                              f"in {now - self.health.started:.1f} s; {self.health.alarm()}")
        return out

    # ---- every frame

    def tick(self, now: float, received=None) -> list[tuple[str, dict]]:
        """Feed a fresh :class:`vrfighter.drivers.receiver.Received` (or None) and check the
        silence; returns the ``(event, fields)`` pairs to log."""
        out: list[tuple[str, dict]] = []
        health = self.health
        if received is not None:
            event = health.datagram(received.arrival, received.frame)
            if event is not None:
                self.last_message = event.message
                out.append((event.kind, {"message": event.message, "port": self.port,
                                         "interface": self.where}))
        event = health.check(now)
        if event is not None:
            self.last_message = event.message
            out.append((event.kind, {"message": event.message, "port": self.port, "interface": self.where,
                                     "allowed": self.sources.describe(), "alarm": health.alarm()}))
        if now >= self._status_due:
            self._status_due = now + STATUS_INTERVAL_S
            out.append(("tracker_status", self.status_fields(now)))
        return out

    def status_fields(self, now: float) -> dict:
        """One ``tracker_status`` row: state, rate (Hz), markers, ``st``, ``ts2`` delay (ms)."""
        s = self.health.status(now)
        fields = {"state": s.state, "rate_hz": round(self.rate_hz(now), 2), "markers": s.markers,
                  "st": s.st, "latency_ms": s.latency_ms, "datagrams": s.datagrams,
                  "silent_s": round(s.silent_s, 3)}
        stats = self._stats()
        if stats is not None:
            fields["rejected_sources"] = int(stats.rejected_sources)
        return fields

    def rate_hz(self, now: float) -> float:
        """Datagrams per second: the receiver's count (every datagram, also those a frame
        skipped) while the stream is on, else the frame loop's."""
        s = self.health.status(now)
        if s.state != "ok":
            return 0.0
        stats = self._stats()
        rate = getattr(stats, "rate_hz", None) if stats is not None else None
        return max(s.rate_hz, float(rate or 0.0))

    @property
    def silent(self) -> bool:
        return self.health.silent

    def detail_line(self, now: float) -> str:
        """The console's second tracker line: rate, markers, ``st``, ``ts2`` delay, rejected."""
        s = self.health.status(now)
        parts = [f"UDP {self.port}", f"{self.rate_hz(now):.1f} Hz", f"{s.datagrams} datagrams"]
        parts.append("markers -" if s.markers is None else f"markers {s.markers}")
        if s.st is not None:
            st = s.st
            text = " ".join(f"{v} {k}" for k, v in st.items() if k in ("cameras", "bodies", "markers"))
            problems = [f"{st[k]} {k.replace('_', ' ')}" for k in ("errors", "warnings", "camera_errors",
                                                                      "camera_warnings") if st.get(k)]
            parts.append("st " + (text or "-") + (" (" + ", ".join(problems) + ")" if problems else ""))
        if s.latency_ms is not None:
            parts.append(f"ts2 delay {s.latency_ms:.1f} ms")
        stats = self._stats()
        if stats is not None and stats.rejected_sources:
            parts.append(f"{stats.rejected_sources} from other hosts dropped")
        return "  ".join(parts)

    def alarm_text(self) -> str:
        """The alarm while silent (``""`` otherwise)."""
        if not self.health.silent:
            return ""
        return self.last_message or self.health.alarm()

    def alarm_lines(self, width: int = 64) -> tuple[str, ...]:
        """The alarm wrapped for the HUD (empty while the stream is on)."""
        text = self.alarm_text()
        if not text:
            return ()
        return ("TRACKER ALARM",) + tuple(textwrap.wrap(text, width))

    def update_board(self, board, now: float) -> None:
        """Put the detail line and the alarm on the console's status board."""
        status = board.status
        status.tracker_detail = self.detail_line(now)
        status.tracker_alarm = self.alarm_text()

    def _stats(self):
        stats: Callable | None = getattr(self.receiver, "stats", None)
        if stats is None:
            return None
        try:
            return stats()
        except Exception:   # noqa: BLE001 - a closed receiver: no figures
            return None


__all__ = ["SIM_SOURCES", "STATUS_INTERVAL_S", "TrackerWatch", "describe_interface", "listen_interface",
           "source_filter"]
