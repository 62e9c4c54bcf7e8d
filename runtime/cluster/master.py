"""The master's sockets: :class:`ClusterMaster` publishes a frame state per frame and runs the
swap barrier, without ever blocking the frame loop.

Sockets (bound to the rig's cluster interface, ``[cluster] interface``):

- **PUB** on ``state_port``: ``[S, send time, state]`` per frame, sent by the frame loop's own
  thread (no thread hop, no wait for the GIL before the state leaves);
- **ROUTER** on ``control_port``: the nodes' hello / ready / heartbeat / bye in, and each
  release ``swap N`` out to every live node (one small message per node).

Threads: the frame loop calls :meth:`ClusterMaster.publish`, which sends the state on PUB (a PUB
never waits: a slow subscriber loses old frames) and tells the I/O thread that frame N is open
over an inproc PAIR socket (``NOBLOCK``). The I/O thread owns ROUTER, sleeps in
``zmq.Poller.poll`` until a message or the barrier's next deadline, feeds
:class:`~.barrier.SwapBarrier` and sends the swaps it releases the moment the last node is ready. Events (``node_joined``, ``node_lost``,
``node_late``) are queued and handed to ``on_event`` in the frame loop's thread, at
:meth:`publish` or :meth:`poll_events`, so the session logs them and shows them on its console
without locks.
"""

from __future__ import annotations

import math
import queue
import statistics
import threading
import time
from typing import Callable

from . import require
from .barrier import Event, SwapBarrier, SwapLog
from .config import ClusterConfig
from .protocol import TOPIC_STATE, Swap, decode_node, encode_swap, pack_time
from .state import FrameState, StateError, encode_state


class ClusterMaster:
    """``config``: the ``[cluster]`` table; ``on_event(Event)``: called in the caller's thread;
    ``context``: a ``zmq.Context`` (default: a new one, terminated at :meth:`close`);
    ``clock``: monotonic seconds. Use as a context manager or call :meth:`start` / :meth:`close`;
    start, publish and close from one thread (the frame loop's: it owns the PUB socket).
    ``swap_deadline_s`` should stay under the frame period (8 ms suits 60 Hz; 4 ms for 120 Hz)."""

    def __init__(self, config: ClusterConfig, *, on_event: Callable[[Event], object] | None = None,
                 context=None, clock: Callable[[], float] = time.monotonic):
        self.zmq, _ = require()
        self.config = config
        self.on_event = on_event
        self.clock = clock
        self._own_context = context is None
        self.context = context or self.zmq.Context()
        self.barrier = SwapBarrier(config.swap_deadline_s, config.lost_after_s, config.barrier)
        self.swaplog = SwapLog()
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._auth = None
        self.state_endpoint = self.control_endpoint = ""
        self.published = 0
        self.dropped_publish = 0
        self.dropped_messages = 0
        self.late_total = 0
        self.errors: list[str] = []

    # ---- life

    def start(self) -> "ClusterMaster":
        zmq = self.zmq
        cfg = self.config
        if cfg.keys is not None:
            from .security import secure_server, start_authenticator

            self._auth = start_authenticator(self.context, cfg.keys)
        self._pub = self.context.socket(zmq.PUB)
        self._router = self.context.socket(zmq.ROUTER)
        for sock in (self._pub, self._router):
            sock.linger = 0
            if cfg.keys is not None:
                secure_server(sock, cfg.keys)
        self._pub.sndhwm = 64           # a slow subscriber loses old frames, never stalls the master
        self._router.rcvhwm = 1000
        self._router.sndhwm = 64
        self._routes: dict[str, bytes] = {}   # node name -> its ROUTER identity (I/O thread only)
        try:
            self.state_endpoint = self._bind(self._pub, cfg.state_port)
            self.control_endpoint = self._bind(self._router, cfg.control_port)
        except zmq.ZMQError:
            # a port taken: close what is open, or terminating the context would wait for it forever
            self._pub.close()
            self._router.close()
            if self._auth is not None:
                self._auth.stop()
                self._auth = None
            raise
        inproc = f"inproc://vrfighter-master-{id(self)}"
        self._inbox = self.context.socket(zmq.PAIR)
        self._inbox.linger = 0
        self._inbox.bind(inproc)
        self._outbox = self.context.socket(zmq.PAIR)
        self._outbox.linger = 0
        self._outbox.sndhwm = 32
        self._outbox.connect(inproc)
        self._thread = threading.Thread(target=self._run, name="cluster-master", daemon=True)
        self._thread.start()
        return self

    def _bind(self, sock, port: int) -> str:
        host = self.config.bind_host
        if port == 0:
            sock.bind(f"tcp://{host}:*")
        else:
            sock.bind(f"tcp://{host}:{port}")
        return sock.getsockopt_string(self.zmq.LAST_ENDPOINT)

    def close(self) -> None:
        """Stop the I/O thread, close the sockets (and the context and authenticator if ours)."""
        if self._thread is not None:
            self._stopping.set()
            try:
                self._outbox.send_multipart([b"stop"], flags=self.zmq.NOBLOCK)
            except self.zmq.ZMQError:
                pass          # the thread sees _stopping within lost_after_s
            self._thread.join(timeout=2.0)
            self._thread = None
            self._outbox.close()
            self._pub.close()
        if self._auth is not None:
            self._auth.stop()
            self._auth = None
        if self._own_context:
            self.context.term()
        self.poll_events()

    def __enter__(self) -> "ClusterMaster":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- the frame loop's side

    def publish(self, state: FrameState) -> bool:
        """Send frame ``state`` to the nodes and open its barrier (never waits); then deliver
        queued events. Call it from one thread (the frame loop's). Returns False if the state
        could not be sent or its barrier not opened (counted in ``dropped_publish``)."""
        zmq = self.zmq
        payload = encode_state(state)
        ok = True
        try:
            self._pub.send_multipart([TOPIC_STATE, pack_time(self.clock()), payload], flags=zmq.NOBLOCK, copy=False)
            self.published += 1
            self._outbox.send_multipart([b"open", int(state.frame_id).to_bytes(8, "little")], flags=zmq.NOBLOCK)
        except zmq.Again:
            self.dropped_publish += 1
            ok = False
        self.poll_events()
        return ok

    def poll_events(self) -> list[Event]:
        """The events since the last call (each also given to ``on_event``)."""
        out = []
        while True:
            try:
                ev = self._events.get_nowait()
            except queue.Empty:
                break
            out.append(ev)
            if self.on_event is not None:
                self.on_event(ev)
        return out

    def members(self) -> dict[str, dict]:
        """The live nodes: name -> screens, late count, whether in the barrier."""
        with self._lock:
            return {m.name: {"screens": list(m.screens), "late": m.late, "in_barrier": m.in_barrier}
                    for m in self.barrier.members.values()}

    def reset_stats(self) -> None:
        """Forget the figures so far (the bench calls it after the warm-up)."""
        with self._lock:
            self.swaplog = SwapLog()
            self.barrier.released = self.barrier.released_by_deadline = 0
            self.late_total = 0
            self.published = 0

    def stats(self, nodes: int | None = None) -> dict:
        """Figures so far: fan-out latency and swap skew (median, p99, seconds); of the swaps all
        ``nodes`` nodes (default: the live ones) reported, those where all showed the swap's
        frame id (``same_frame``), and the same for the swaps released with every node ready
        (``swaps_on_time``, ``same_frame_on_time``); late and dropped counts."""
        with self._lock:
            n = nodes if nodes is not None else max(1, sum(m.in_barrier for m in self.barrier.members.values()))
            swaps = self.swaplog.swaps(n)
            lat = list(self.swaplog.latencies_s)
            released, by_deadline = self.barrier.released, self.barrier.released_by_deadline
        skews = [s for _, s, _, _ in swaps]
        on_time = [same for _, _, same, ok in swaps if ok]
        return {"published": self.published, "released": released, "released_by_deadline": by_deadline,
                "late": self.late_total, "dropped_publish": self.dropped_publish,
                "dropped_messages": self.dropped_messages, "swaps_reported": len(swaps),
                "same_frame": sum(1 for _, _, same, _ in swaps if same),
                "swaps_on_time": len(on_time), "same_frame_on_time": sum(on_time),
                "latency_median_s": _median(lat), "latency_p99_s": _quantile(lat, 0.99),
                "skew_median_s": _median(skews), "skew_p99_s": _quantile(skews, 0.99)}

    # ---- the I/O thread

    def _run(self) -> None:
        zmq = self.zmq
        poller = zmq.Poller()
        poller.register(self._inbox, zmq.POLLIN)
        poller.register(self._router, zmq.POLLIN)
        try:
            while not self._stopping.is_set():
                now = self.clock()
                wait_ms = max(0.0, (self.barrier.next_wakeup(now) - now) * 1e3)
                ready = dict(poller.poll(math.ceil(wait_ms)))
                out: list = []
                if self._inbox in ready and self._drain_inbox(out):
                    break
                if self._router in ready:
                    self._drain_router(out)
                with self._lock:
                    out += self.barrier.tick(self.clock())
                self._send(out)
        except Exception as err:   # noqa: BLE001 - the I/O thread must not die silently
            self.errors.append(f"{type(err).__name__}: {err}")
            self._events.put(Event("cluster_error", "master", {"error": str(err)}))
        finally:
            self._router.close()
            self._inbox.close()

    def _drain_inbox(self, out: list) -> bool:
        zmq = self.zmq
        while True:
            try:
                parts = self._inbox.recv_multipart(flags=zmq.NOBLOCK)
            except zmq.Again:
                return False
            if parts[0] == b"stop":
                return True
            frame_id = int.from_bytes(parts[1], "little")
            with self._lock:
                out += self.barrier.open(frame_id, self.clock())

    def _drain_router(self, out: list) -> None:
        zmq = self.zmq
        for _ in range(1000):
            try:
                parts = self._router.recv_multipart(flags=zmq.NOBLOCK)
            except zmq.Again:
                return
            now = self.clock()
            try:
                if len(parts) != 2:
                    raise StateError("", f"expected [identity, message], got {len(parts)} frames")
                msg = decode_node(parts[1])
            except StateError:
                self.dropped_messages += 1
                continue
            self._routes[msg.node] = parts[0]
            with self._lock:
                out += self.barrier.receive(msg, now)
                self.swaplog.add(msg.node, msg.shown, msg.latency_s)

    def _send(self, out: list) -> None:
        zmq = self.zmq
        for item in out:
            if isinstance(item, Swap):
                with self._lock:
                    self.swaplog.released(item)
                payload = encode_swap(item)
                for route in list(self._routes.values()):
                    try:
                        self._router.send_multipart([route, payload], flags=zmq.NOBLOCK)
                    except zmq.ZMQError:     # that node's queue is full or it is gone
                        pass
            else:
                if item.name == "node_late":
                    self.late_total += 1
                elif item.name == "node_lost" and item.fields.get("reason") != "restarted":
                    self._routes.pop(item.node, None)
                self._events.put(item)


def _median(values) -> float | None:
    return statistics.median(values) if values else None


def _quantile(values, q: float) -> float | None:
    if not values:
        return None
    s = sorted(values)
    return s[min(len(s) - 1, int(math.ceil(q * len(s))) - 1)]
