"""Membership and the swap barrier, as a pure state machine: no sockets, no clock of its own.

The master's I/O thread feeds it what happens (:meth:`SwapBarrier.open` when a frame state is
published, :meth:`SwapBarrier.receive` for each node message, :meth:`SwapBarrier.tick` when the
next deadline comes) with the time ``now`` (monotonic seconds), and sends what it returns:
:class:`~.protocol.Swap` releases and :class:`Event` s (``node_joined``, ``node_ready``,
``node_lost``, ``node_late``).

Rules
-----
- A node *joins* with its first message (``hello`` normally) and is *lost* when nothing came
  from it for ``lost_after_s`` (``join_grace_s`` before its first ``ready``: creating a GL
  context blocks a node for a while) or it said ``bye``. A node restarted under the same name comes
  back with a new ``inst``: the old one is reported lost (``restarted``) and the new one joined.
- A node takes part in the barrier once it has said ``ready`` once (a node still loading its
  renderer does not hold the others back).
- Frame N's barrier expects the taking-part nodes alive when N opens. It releases N (``swap N``)
  as soon as all of them are ready for N, or at ``now >= opened + deadline_s``: the missing ones
  are marked *late* and counted. A node lost while N waits stops being expected. Opening N+1
  before N was released releases N (``superseded``); there is one open frame at a time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .protocol import NodeMessage, Swap

DEFAULT_DEADLINE_S = 0.008
DEFAULT_LOST_AFTER_S = 0.4
#: Silence after which a node that never said ready (still loading its renderer) is lost, s.
DEFAULT_JOIN_GRACE_S = 15.0


@dataclass(frozen=True)
class Event:
    """A membership or barrier event: ``name`` is ``node_joined``, ``node_lost`` or
    ``node_late``, ``node_ready`` (its first ready: it takes part in the barrier from now on;
    ``cluster_error`` from the master's I/O thread); ``node`` the node's name; ``fields`` extra detail (screens, reason, frame)."""

    name: str
    node: str
    fields: dict = field(default_factory=dict)


@dataclass
class Member:
    """What the master knows of one node."""

    name: str
    inst: int
    screens: tuple[str, ...]
    joined_at: float
    last_seen: float
    in_barrier: bool = False
    late: int = 0
    ready_frames: int = 0
    last_ready: int = -1
    shown: tuple[int, int, float] | None = None


@dataclass
class _Open:
    frame: int
    opened_at: float
    expected: set[str]
    ready: set[str] = field(default_factory=set)


class SwapBarrier:
    """``deadline_s``: how long frame N waits for its nodes after it opens, s (keep it below the
    frame period); ``lost_after_s``: silence after which a node is lost, s; ``enabled``: False
    releases every frame at once (no waiting; nodes then swap when the state arrives)."""

    def __init__(self, deadline_s: float = DEFAULT_DEADLINE_S, lost_after_s: float = DEFAULT_LOST_AFTER_S,
                 enabled: bool = True, join_grace_s: float = DEFAULT_JOIN_GRACE_S):
        if not deadline_s > 0 or not lost_after_s > 0:
            raise ValueError("deadline_s and lost_after_s must be > 0")
        self.deadline_s = float(deadline_s)
        self.lost_after_s = float(lost_after_s)
        self.join_grace_s = max(float(join_grace_s), self.lost_after_s)
        self.enabled = enabled
        self.members: dict[str, Member] = {}
        self.pending: _Open | None = None
        self.released = 0
        self.released_by_deadline = 0
        self.dropped = 0

    # ---- inputs

    def open(self, frame: int, now: float) -> list:
        """Frame ``frame``'s state was just published: start its barrier."""
        out = self._expire(now)
        if self.pending is not None:
            out += self._release(now, "superseded")
        expected = {m.name for m in self.members.values() if m.in_barrier} if self.enabled else set()
        # a node may be ready before the master's I/O thread hears that the frame is open
        early = {name for name in expected if self.members[name].last_ready >= frame}
        self.pending = _Open(frame, now, expected, early)
        if expected <= early:
            out += self._release(now, "all")
        return out

    def receive(self, msg: NodeMessage, now: float) -> list:
        """A node's message (already decoded and validated)."""
        out = []
        m = self.members.get(msg.node)
        if m is not None and m.inst != msg.inst:
            out += self._lose(m, now, "restarted")
            m = None
        if m is None:
            if msg.kind == "bye":
                return out
            m = Member(msg.node, msg.inst, msg.screens, now, now)
            self.members[msg.node] = m
            out.append(Event("node_joined", m.name, {"screens": list(m.screens), "inst": m.inst}))
        m.last_seen = now
        if msg.screens:
            m.screens = msg.screens
        if msg.shown is not None:
            m.shown = msg.shown
        if msg.kind == "bye":
            return out + self._lose(m, now, "bye")
        if msg.kind == "ready":
            if not m.in_barrier:
                out.append(Event("node_ready", m.name, {"frame": msg.frame}))
            m.in_barrier = True
            m.ready_frames += 1
            m.last_ready = max(m.last_ready, msg.frame)
            p = self.pending
            if p is not None and msg.frame == p.frame:
                p.ready.add(m.name)
                if p.expected <= p.ready:
                    out += self._release(now, "all")
        return out

    def tick(self, now: float) -> list:
        """Time passed: lose silent nodes, release a frame whose deadline came."""
        out = self._expire(now)
        p = self.pending
        if p is not None and now >= p.opened_at + self.deadline_s:
            out += self._release(now, "deadline")
        return out

    def next_wakeup(self, now: float) -> float:
        """When :meth:`tick` next has something to do (monotonic s)."""
        t = now + self.lost_after_s
        if self.pending is not None:
            t = min(t, self.pending.opened_at + self.deadline_s)
        for m in self.members.values():
            t = min(t, m.last_seen + (self.lost_after_s if m.in_barrier else self.join_grace_s))
        return t

    # ---- internals

    def _expire(self, now: float) -> list:
        out = []
        for m in list(self.members.values()):
            if now - m.last_seen > (self.lost_after_s if m.in_barrier else self.join_grace_s):
                out += self._lose(m, now, "silent")
        return out

    def _lose(self, m: Member, now: float, reason: str) -> list:
        del self.members[m.name]
        out = [Event("node_lost", m.name, {"reason": reason, "silent_s": round(now - m.last_seen, 3),
                                           "late": m.late})]
        p = self.pending
        if p is not None and m.name in p.expected:
            p.expected.discard(m.name)
            p.ready.discard(m.name)
            if p.expected <= p.ready:
                out += self._release(now, "lost")
        return out

    def _release(self, now: float, why: str) -> list:
        p = self.pending
        self.pending = None
        late = tuple(sorted(p.expected - p.ready))
        out: list = [Swap(p.frame, late, why, expected=tuple(sorted(p.expected)))]
        self.released += 1
        if late:
            self.released_by_deadline += 1
        for name in late:
            m = self.members.get(name)
            if m is not None:
                m.late += 1
            out.append(Event("node_late", name, {"frame": p.frame, "why": why}))
        return out


class SwapLog:
    """What the nodes say they presented (``shown``: frame shown, swap frame, swap time), turned
    into the figures: swap skew per released frame (latest minus earliest node swap of the same
    swap frame, s) and whether all nodes showed the same frame id at that swap. :meth:`released`
    notes which frames the master released with every node ready (``on time``)."""

    def __init__(self, keep: int = 4096):
        self.keep = keep
        self._by_swap: dict[int, dict[str, tuple[int, float]]] = {}
        self._on_time: dict[int, bool] = {}
        self.latencies_s: list[float] = []

    def released(self, swap: Swap) -> None:
        expected = None if swap.expected is None else frozenset(swap.expected)
        self._on_time[swap.frame] = (not swap.late, expected)
        if len(self._on_time) > self.keep:
            del self._on_time[min(self._on_time)]

    def add(self, node: str, shown: tuple[int, int, float] | None, latency_s: float | None = None) -> None:
        if latency_s is not None and len(self.latencies_s) < 100_000:
            self.latencies_s.append(latency_s)
        if shown is None:
            return
        frame_shown, swap_frame, t = shown
        self._by_swap.setdefault(swap_frame, {})[node] = (frame_shown, t)
        if len(self._by_swap) > self.keep:
            del self._by_swap[min(self._by_swap)]

    def swaps(self, nodes: int) -> list[tuple[int, float, bool, bool]]:
        """``(swap frame, skew s, same frame id, on time)`` for every swap ``nodes`` nodes reported;
        ``same frame id``: all showed the swap's own frame; ``on time``: released with all ready
        (every node that reported it was in the barrier for that frame)."""
        out = []
        for frame in sorted(self._by_swap):
            shown = self._by_swap[frame]
            if len(shown) >= nodes:
                times = [t for _, t in shown.values()]
                same = all(f == frame for f, _ in shown.values())
                released_ok, expected = self._on_time.get(frame, (False, None))
                # a node that joined the barrier after this frame opened was not waited for
                on_time = released_ok and (expected is None or set(shown) <= expected)
                out.append((frame, max(times) - min(times), same, on_time))
        return out
