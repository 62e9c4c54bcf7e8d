"""The session's side of the CAVE cluster (``vrfighter run --cluster``, issue 22): this process is
the master; once per frame it publishes the frame state the render nodes draw, and the nodes'
membership shows up in the session log and on the console.

The session calls it in four places: :meth:`ClusterLink.open` at set-up (before the frame loop,
in the frame loop's thread: the master's PUB socket belongs to it), :meth:`ClusterLink.attach`
when the loop's event emitter exists, :meth:`ClusterLink.publish` at the render step, and
:meth:`ClusterLink.close` at the end (its figures go into the session result).

Events: ``node_joined``, ``node_ready``, ``node_lost`` and ``cluster_error`` go to the session's
emitter (log row, console message); ``node_late`` fires per node per late frame, so it is only
counted (``late`` in the figures, per node in ``members``).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

SWAP_DEADLINE_SHARE = 0.5
"""Without ``swap_deadline_ms`` in the rig file, a frame waits this share of its period for its nodes."""

FORWARDED = ("node_joined", "node_ready", "node_lost", "cluster_error")


class ClusterLinkError(RuntimeError):
    """The cluster could not start (pyzmq/msgpack missing, a port taken); ``str()`` is one line."""


def cluster_config_for(rig, rate_hz: float):
    """The rig's ``[cluster]`` table (or the defaults) with the swap deadline at half the frame
    period unless the file gives one."""
    from vrfighter.runtime.cluster.config import cluster_of

    cfg = cluster_of(rig)
    if not cfg.swap_deadline_given and rate_hz > 0:
        cfg = dataclasses.replace(cfg, swap_deadline_s=SWAP_DEADLINE_SHARE / float(rate_hz))
    return cfg


class ClusterLink:
    """A started :class:`~vrfighter.runtime.cluster.master.ClusterMaster` for a session."""

    def __init__(self, master, config):
        self.master = master
        self.config = config
        self.late = 0
        self.counts = {name: 0 for name in FORWARDED}
        self._pending: list = []
        self._emit: Callable[[str, float, dict], None] | None = None
        self._message: Callable[[str], None] | None = None
        self._stats: dict | None = None
        self._t = 0.0

    @classmethod
    def open(cls, rig, rate_hz: float) -> "ClusterLink":
        """Bind the master's sockets on the rig's cluster interface and start its I/O thread."""
        from vrfighter.runtime.cluster import ClusterUnavailable, require

        try:
            zmq, _ = require()
        except ClusterUnavailable as err:
            raise ClusterLinkError(str(err)) from None
        from vrfighter.runtime.cluster.master import ClusterMaster

        cfg = cluster_config_for(rig, rate_hz)
        link = cls(None, cfg)
        master = ClusterMaster(cfg, on_event=link._on_event)
        try:
            master.start()
        except zmq.ZMQError as err:
            master.close()
            raise ClusterLinkError(f"cluster: cannot listen on {cfg.bind_host} ports {cfg.state_port}/{cfg.control_port} "
                                   f"({err})") from None
        link.master = master
        return link

    def attach(self, emit: Callable[[str, float, dict], None], message: Callable[[str], None] | None = None) -> None:
        """``emit(name, t, fields)``: the session's event emitter; ``message(text)``: a console line."""
        self._emit, self._message = emit, message
        self._flush()

    def _on_event(self, ev) -> None:
        if ev.name == "node_late":
            self.late += 1
            return
        self._pending.append(ev)

    def _flush(self) -> None:
        if self._emit is None:
            return
        pending, self._pending = self._pending, []
        for ev in pending:
            if ev.name in self.counts:
                self.counts[ev.name] += 1
            fields = {"node": ev.node, **ev.fields}
            self._emit(ev.name, self._t, fields)
            if self._message is not None and ev.name != "node_ready":
                detail = ev.fields.get("reason") or ", ".join(ev.fields.get("screens") or ()) or ev.fields.get("error", "")
                self._message(f"{self._t:7.1f} s  {ev.name.replace('_', ' ')}: {ev.node}"
                              + (f" ({detail})" if detail else ""))

    def publish(self, frame_id: int, t: float, eyes, positions, parents, character: str, *, colour=None,
                head_target=None, strike_target=None, hud=None, scene=None) -> bool:
        """Send frame ``frame_id`` (session time ``t`` s) to the nodes; never waits for them."""
        from vrfighter.runtime.cluster.state import from_session

        self._t = t
        state = from_session(frame_id, t, eyes, positions, parents, character, colour=colour,
                             head_target=head_target, strike_target=strike_target, hud=hud, scene=scene)
        ok = self.master.publish(state)
        self._flush()
        return ok

    def close(self) -> dict:
        """Stop the master (idempotent); returns its figures (fan-out latency, swap skew, same
        frame id at the swaps, late and lost counts, the nodes still there)."""
        if self._stats is not None:
            return self._stats
        members = self.master.members()
        stats = self.master.stats()
        self.master.close()
        self._flush()
        stats.update({"late": self.late, "joined": self.counts["node_joined"], "lost": self.counts["node_lost"],
                      "members": members, "master": self.config.master,
                      "state_port": self.config.state_port, "control_port": self.config.control_port,
                      "swap_deadline_ms": round(self.config.swap_deadline_s * 1e3, 3),
                      "barrier": self.config.barrier})
        self._stats = stats
        return stats


def summary_line(stats: dict | None) -> str | None:
    """The end-of-session line about the cluster (None without one)."""
    if not stats:
        return None

    def ms(v):
        return "n/a" if v is None else f"{v * 1e3:.2f} ms"

    return (f"cluster: {stats['published']} frames published, {stats['joined']} joins, {stats['lost']} lost, "
            f"{stats['late']} late; fan-out {ms(stats.get('latency_median_s'))} median, swap skew "
            f"{ms(stats.get('skew_median_s'))} median / {ms(stats.get('skew_p99_s'))} p99; same frame id at "
            f"{stats.get('same_frame', 0)} of {stats.get('swaps_reported', 0)} swaps")
