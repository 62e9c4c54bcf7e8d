"""A render node: :class:`ClusterNode` (the SUB/DEALER sockets) and :func:`run_node` (its loop).

The loop, once per frame::

    receive   every queued message; keep only the newest state (a late node skips to it: the
              frame it drew is shown at once when its swap is already out, then it draws the
              newest state, never the ones in between)
    draw      that state on this node's screens (off-axis per eye), wait for the GPU
    ready N   tell the master frame N is drawn
    wait      for the master's ``swap N`` (or a later one), at most ``node_wait_s``
    swap      show it; the next ``ready``/heartbeat reports what was shown and when

Nodes never simulate: a node draws exactly the state it received (same state in, same picture
out). The node says ``hello`` before it loads its renderer, so the master sees it join at once;
it takes part in the barrier from its first ``ready``.
"""

from __future__ import annotations

import random
import statistics
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

from . import require
from .config import ClusterConfig
from .protocol import TOPIC_STATE, NodeMessage, decode_swap, encode_node, unpack_time
from .wire import StateError

if TYPE_CHECKING:
    from .state import FrameState


class ClusterNode:
    """The node's sockets. ``config``: the ``[cluster]`` table (``master`` and the ports say
    where to connect; ``state_endpoint``/``control_endpoint`` override them, e.g. with the ports a
    test master bound); ``name``: this node's name (a restarted node keeps it); ``screens``: the
    screens it drives (told to the master)."""

    def __init__(self, config: ClusterConfig, name: str, screens: Sequence[str] = (), *, context=None,
                 state_endpoint: str | None = None, control_endpoint: str | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.zmq, _ = require()
        self.config = config
        self.name = name
        self.screens = tuple(screens)
        self.clock = clock
        self.inst = random.SystemRandom().getrandbits(48)
        self._own_context = context is None
        self.context = context or self.zmq.Context()
        self.state_endpoint = state_endpoint or config.state_endpoint()
        self.control_endpoint = control_endpoint or config.control_endpoint()
        self.dropped = 0
        self.last_sent = -1e9
        self._sub = self._dealer = None

    def start(self) -> "ClusterNode":
        zmq = self.zmq
        self._sub = self.context.socket(zmq.SUB)
        self._dealer = self.context.socket(zmq.DEALER)
        for sock in (self._sub, self._dealer):
            sock.linger = 0
            if self.config.keys is not None:
                from .security import secure_client

                secure_client(sock, self.config.keys, self.name)
        self._sub.rcvhwm = 64
        self._dealer.sndhwm = 64
        self._sub.setsockopt(zmq.SUBSCRIBE, TOPIC_STATE)
        self._poller = zmq.Poller()
        self._poller.register(self._sub, zmq.POLLIN)
        self._poller.register(self._dealer, zmq.POLLIN)
        self._sub.connect(self.state_endpoint)
        self._dealer.connect(self.control_endpoint)
        self._send(NodeMessage("hello", self.name, self.inst, screens=self.screens))
        return self

    def close(self, bye: bool = True) -> None:
        if self._dealer is not None:
            if bye:
                self._send(NodeMessage("bye", self.name, self.inst))
            self._sub.close()
            self._dealer.close()
            self._sub = self._dealer = None
        if self._own_context:
            self.context.term()

    def __enter__(self) -> "ClusterNode":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _send(self, msg: NodeMessage) -> None:
        try:
            self._dealer.send(encode_node(msg), flags=self.zmq.NOBLOCK)
            self.last_sent = self.clock()
        except self.zmq.Again:
            pass        # the master is gone or behind; the next heartbeat tries again

    def ready(self, frame: int, latency_s: float | None, shown=None) -> None:
        """Frame ``frame`` is drawn; ``shown``: ``(frame shown, swap frame, swap time)`` of the last swap."""
        self._send(NodeMessage("ready", self.name, self.inst, frame=frame, latency_s=latency_s, shown=shown))

    def heartbeat(self, shown=None) -> None:
        self._send(NodeMessage("hb", self.name, self.inst, screens=self.screens, shown=shown))

    def receive(self, timeout_s: float) -> list:
        """Wait up to ``timeout_s`` for a message, then take every queued one. Returns
        ``("state", FrameState, latency s)`` and ``("swap", Swap)`` tuples in arrival order;
        malformed messages are dropped and counted in :attr:`dropped`."""
        from .state import decode_state

        zmq = self.zmq
        out = []
        if not self._poller.poll(max(0, int(timeout_s * 1e3 + 0.999))):
            return out
        for _ in range(256):
            try:
                parts = self._sub.recv_multipart(flags=zmq.NOBLOCK)
            except zmq.Again:
                break
            now = self.clock()
            try:
                if parts[0] != TOPIC_STATE or len(parts) != 3:
                    raise StateError("", "unknown topic or frame count")
                out.append(("state", decode_state(parts[2]), now - unpack_time(parts[1])))
            except StateError:
                self.dropped += 1
        for _ in range(256):
            try:
                parts = self._dealer.recv_multipart(flags=zmq.NOBLOCK)
            except zmq.Again:
                break
            try:
                if len(parts) != 1:
                    raise StateError("", "a swap is one frame")
                out.append(("swap", decode_swap(parts[0])))
            except StateError:
                self.dropped += 1
        return out


@dataclass
class NodeResult:
    """What a node did: frames drawn and swapped; ``synced``: swaps released by the master;
    ``unsynced``: swaps after ``node_wait_s`` with no release; ``skipped``: states never drawn
    (a newer one came first); ``shown``: ``(frame shown, swap frame, swap time s)`` per swap;
    ``latencies_s``: fan-out latency of each drawn state; ``dropped``: malformed messages."""

    name: str
    drawn: int = 0
    synced: int = 0
    unsynced: int = 0
    skipped: int = 0
    dropped: int = 0
    shown: list = field(default_factory=list)
    latencies_s: list = field(default_factory=list)
    started_at: float = 0.0
    first_swap_at: float | None = None

    def summary(self) -> dict:
        lat = self.latencies_s
        return {"node": self.name, "drawn": self.drawn, "synced": self.synced, "unsynced": self.unsynced,
                "skipped": self.skipped, "dropped": self.dropped,
                "latency_median_ms": round(statistics.median(lat) * 1e3, 3) if lat else None,
                "first_swap_after_s": None if self.first_swap_at is None else round(self.first_swap_at - self.started_at, 3)}


class _NullRenderer:
    """Draws nothing (a node without a picture: tests of the protocol alone)."""

    def draw(self, state) -> None:
        pass

    def swap(self) -> None:
        pass

    def release(self) -> None:
        pass


def node_loop(node: ClusterNode, renderer, *, duration_s: float | None = None,
              stop: threading.Event | None = None, on_swap: Callable[[FrameState, float], object] | None = None,
              result: NodeResult | None = None) -> NodeResult:
    """Run the node until ``duration_s`` passed or ``stop`` is set. ``renderer`` has ``draw(state)``
    and ``swap()`` (:class:`~.screens.ScreenSet`); ``on_swap(state, t)`` is called after each swap."""
    cfg = node.config
    clock = node.clock
    stop = stop or threading.Event()
    res = result or NodeResult(node.name, started_at=clock())
    end = None if duration_s is None else res.started_at + duration_s
    newest: "tuple[FrameState, float] | None" = None
    pending: "FrameState | None" = None
    pending_until = 0.0
    last_drawn = -1
    released_up_to = -1          # the highest swap frame seen
    shown = None
    while not stop.is_set():
        now = clock()
        if end is not None and now >= end:
            break
        hb_due = node.last_sent + cfg.heartbeat_s
        wake = min(hb_due, pending_until if pending is not None else hb_due)
        if end is not None:
            wake = min(wake, end)
        if newest is not None and pending is None and newest[0].frame_id > last_drawn:
            wake = now
        if pending is not None and (released_up_to >= pending.frame_id or not cfg.barrier):
            wake = now
        for msg in node.receive(max(0.0, wake - now)):
            if msg[0] == "state":
                state = msg[1]
                if newest is not None and newest[0].frame_id > last_drawn and state.frame_id > newest[0].frame_id:
                    res.skipped += 1
                if newest is None or state.frame_id > newest[0].frame_id or state.frame_id < newest[0].frame_id - 1000:
                    newest = (state, msg[2])      # (a much lower id: the master restarted)
                    if state.frame_id < last_drawn:
                        last_drawn = -1
                        released_up_to = -1
            else:
                released_up_to = max(released_up_to, msg[1].frame)
        now = clock()
        if pending is not None:
            released = released_up_to >= pending.frame_id
            if released or now >= pending_until or not cfg.barrier:
                renderer.swap()
                t = clock()
                if released or not cfg.barrier:
                    res.synced += 1
                else:
                    res.unsynced += 1
                swap_frame = released_up_to if released else pending.frame_id
                shown = (pending.frame_id, swap_frame, t)
                res.shown.append(shown)
                if res.first_swap_at is None:
                    res.first_swap_at = t
                if on_swap is not None:
                    on_swap(pending, t)
                pending = None
        if pending is None and newest is not None and newest[0].frame_id > last_drawn:
            state, latency = newest
            renderer.draw(state)
            res.drawn += 1
            res.latencies_s.append(latency)
            last_drawn = state.frame_id
            node.ready(state.frame_id, latency, shown)
            pending = state
            pending_until = clock() + cfg.node_wait_s
        elif clock() >= node.last_sent + cfg.heartbeat_s:
            node.heartbeat(shown)
    res.dropped = node.dropped
    return res


def run_node(rig, screen_names: Sequence[str], master_addr: str | None = None, headless: bool = True,
             duration: float | None = None, *, config: ClusterConfig | None = None, name: str | None = None,
             stop: threading.Event | None = None, eye_width: int = 320, stereo: str | None = None,
             state_endpoint: str | None = None, control_endpoint: str | None = None,
             render: bool = True, on_swap=None, context=None, node: ClusterNode | None = None) -> NodeResult:
    """Run a render node for ``screen_names`` of ``rig`` (a :class:`vrfighter.rig.rigfile.Rig`, or
    anything with ``screens`` and optionally ``display``) until ``duration`` seconds passed or
    ``stop`` is set; the CLI's ``vrfighter node``.

    ``master_addr``: the master's host (default: ``config.master``); ``config``: the rig's
    ``[cluster]`` table (default: one node per screen on 127.0.0.1); ``name``: the node's name
    (default: the config's node for the first screen, else the screens joined by ``+``);
    ``headless``: draw offscreen on EGL at ``eye_width`` pixels per eye (mono unless ``stereo``
    says otherwise), else open a window in the rig's stereo mode (``stereo`` overrides);
    ``render=False``: no GL at all (protocol tests). ``node``: an already started
    :class:`ClusterNode` (the CLI starts it before loading the rig so the master sees it at once)."""
    import dataclasses

    from .screens import ScreenSet, eye_size_for, pick_screens

    screens = pick_screens(rig.screens, list(screen_names))
    config = config or ClusterConfig(nodes={s.name: (s.name,) for s in rig.screens})
    if master_addr:
        config = dataclasses.replace(config, master=master_addr)
    name = name or config.node_of_screen(screens[0].name) or "+".join(s.name for s in screens)
    display = getattr(rig, "display", None)
    if node is None:
        node = ClusterNode(config, name, [s.name for s in screens], context=context, state_endpoint=state_endpoint,
                           control_endpoint=control_endpoint).start()
    result = NodeResult(name, started_at=node.clock())
    renderer = _NullRenderer()
    ctx = window = None
    try:
        if render:
            near = getattr(display, "near_m", 0.05)
            far = getattr(display, "far_m", 100.0)
            swap_eyes = bool(getattr(display, "swap_eyes", False))
            if headless:
                from vrfighter.runtime.render.context import create_headless_context

                ctx = create_headless_context()
                renderer = ScreenSet(ctx, screens, all_screens=rig.screens, stereo=stereo or "mono",
                                     eye_sizes=[eye_size_for(s, eye_width) for s in screens],
                                     swap_eyes=swap_eyes, near=near, far=far)
            else:
                from vrfighter.runtime.render.context import open_display

                mode = stereo or getattr(display, "stereo", "mono")
                shown = open_display(mode, tuple(getattr(screens[0], "pixels", None) or (1280, 720)),
                                     title=f"vrfighter node {name}",
                                     fullscreen=bool(getattr(screens[0], "fullscreen", False)))
                window = shown.window
                renderer = ScreenSet(window.ctx, screens, all_screens=rig.screens, window=window,
                                     stereo=shown.mode, swap_eyes=swap_eyes, near=near, far=far)
        return node_loop(node, renderer, duration_s=duration, stop=stop, on_swap=on_swap, result=result)
    finally:
        renderer.release()
        if window is not None:
            window.close()
        if ctx is not None:
            ctx.release()
        node.close()
