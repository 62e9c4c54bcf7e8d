"""Serial trigger: what a marker costs the frame loop, and how late it leaves.

- ``trigger_send_ns``: caller-side cost of :meth:`Trigger.send` on ``loop://`` (the frame loop's
  only cost per marker);
- ``trigger_send_blocked_ns`` / ``..._p99_ns`` / ``..._max_ns``: the same while the port is blocked (a pty whose
  reader sent XOFF), so the writer thread is stuck in ``write()``: it must not grow;
  ``queue_put_max_ns`` is the worst of as many plain queue puts, the machine's scheduling noise;
- ``trigger_loop_delay_us`` / ``trigger_pty_delay_us``: request -> send time of a marker
  (queue hand-off + write + drain), median, on ``loop://`` and on a pty with a reader.
No data files are needed; ``data_dir`` is ignored.
"""

from __future__ import annotations

import os
import queue
import statistics
import threading
import time
from pathlib import Path

from vrfighter.drivers.trigger import Trigger, TriggerEvent

from .harness import Figure


def _quantile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def _put_costs(n: int) -> list[float]:
    """Seconds taken by each of ``n`` ``queue.Queue.put_nowait``: the scheduling-noise floor."""
    q: queue.Queue = queue.Queue(n)
    costs = []
    for i in range(n):
        start = time.perf_counter()
        q.put_nowait(i)
        costs.append(time.perf_counter() - start)
    return costs


def _send_costs(trigger: Trigger, n: int) -> list[float]:
    """Seconds taken by each of ``n`` ``send`` calls."""
    costs = []
    for i in range(n):
        start = time.perf_counter()
        trigger.send(TriggerEvent.HIT if i % 2 else TriggerEvent.MISS)
        costs.append(time.perf_counter() - start)
    return costs


def _delays(trigger: Trigger, n: int, gap_s: float) -> list[float]:
    """Request -> send seconds of ``n`` markers sent ``gap_s`` apart (one in flight at a time)."""
    for _ in range(n):
        trigger.send(TriggerEvent.HIT)
        time.sleep(gap_s)
    deadline = time.monotonic() + 2.0
    markers: list = []
    while len(markers) < n and time.monotonic() < deadline:
        markers += trigger.markers()
        time.sleep(0.001)
    return [m.delay_s for m in markers if m.delay_s is not None]


def _read_loop(port, stop: threading.Event) -> None:
    while not stop.is_set():
        if not port.read(4096):
            time.sleep(0.0005)


def _drain(fd: int, stop: threading.Event) -> None:
    os.set_blocking(fd, False)
    while not stop.is_set():
        try:
            os.read(fd, 4096)
        except BlockingIOError:
            time.sleep(0.0005)
        except OSError:
            return


def run(data_dir: Path, quick: bool = False) -> list[Figure]:
    """Measure and return the figures (medians; nanoseconds for the caller, microseconds for delays)."""
    n = 300 if quick else 2000
    figures = []
    with Trigger("loop://", drain=False, max_pending=n + 10) as trigger:
        reader_stop = threading.Event()
        reader = threading.Thread(target=_read_loop, args=(trigger.port, reader_stop), daemon=True)
        reader.start()
        costs = _send_costs(trigger, n)
        figures.append(Figure("trigger_send_ns", statistics.median(costs) * 1e9, "ns",
                              f"Trigger.send on loop://, median of {n}"))
        time.sleep(0.1)
        trigger.markers()
        delays = _delays(trigger, 50 if quick else 200, 0.002)
        figures.append(Figure("trigger_loop_delay_us", statistics.median(delays) * 1e6, "us",
                              f"request -> sent on loop://, median of {len(delays)}"))
        reader_stop.set()
        reader.join(1.0)
    if not hasattr(os, "openpty"):
        return figures + [Figure("trigger_send_blocked_ns", None, "ns", "no pty on this platform")]
    master, slave = os.openpty()
    try:
        trigger = Trigger(os.ttyname(slave), xonxoff=True, write_timeout_s=None, max_pending=n + 10)
        os.write(master, b"\x13")  # XOFF: the recorder stops the flow
        time.sleep(0.05)
        trigger.send(TriggerEvent.MARK)
        time.sleep(0.05)
        costs = _send_costs(trigger, n)
        figures.append(Figure("trigger_send_blocked_ns", statistics.median(costs) * 1e9, "ns",
                              f"Trigger.send while the port is blocked (pty, XOFF), median of {n}"))
        figures.append(Figure("trigger_send_blocked_p99_ns", _quantile(costs, 0.99) * 1e9, "ns",
                              f"99th percentile of the same {n} calls"))
        figures.append(Figure("trigger_send_blocked_max_ns", max(costs) * 1e9, "ns",
                              f"worst of the same {n} calls (includes OS scheduling noise)"))
        figures.append(Figure("queue_put_max_ns", max(_put_costs(n)) * 1e9, "ns",
                              f"baseline: worst of {n} plain queue.put_nowait (the same noise)"))
        stop = threading.Event()
        drainer = threading.Thread(target=_drain, args=(master, stop), daemon=True)
        os.write(master, b"\x11")  # XON
        drainer.start()
        deadline = time.monotonic() + 5.0
        while trigger.pending and time.monotonic() < deadline:
            time.sleep(0.005)
        time.sleep(0.05)
        trigger.markers()
        delays = _delays(trigger, 50 if quick else 200, 0.002)
        figures.append(Figure("trigger_pty_delay_us", statistics.median(delays) * 1e6, "us",
                              f"request -> sent (write + tcdrain) on a pty, median of {len(delays)}"))
        trigger.close()
        stop.set()
        drainer.join(1.0)
    finally:
        os.close(master)
        os.close(slave)
    return figures
