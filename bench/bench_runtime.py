"""The running rig: frame-time breakdown at 60 Hz and tracker-datagram-to-frame-start latency.

One headless ``vrfighter run --sim`` session on the laptop rig (60 Hz tracker, 60 Hz display,
offscreen mono render, the shipped demo script's strikes and character switches), through
:class:`vrfighter.runtime.app.session.Session` itself. Per stage (tracker, head, behaviour, adaptation,
render, log) the median and 99th percentile of the frames' own timings; the frame period; and
the latency from a datagram's arrival (receiver thread, monotonic clock) to the start of the
frame that uses it (goal <= 2 ms median). Baseline in the same process: the bare receiver's
send-to-available latency on loopback (what the frame loop's wake-up adds to is this).
"""

from __future__ import annotations

import socket
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from .harness import Figure


def _receiver_latency_ms(n: int) -> float:
    from vrfighter.drivers.receiver import Receiver
    with Receiver(port=0, lost_after=1.0) as rx:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        lat = []
        try:
            for k in range(n):
                sent = time.monotonic()
                tx.sendto(f"fr {k}\r\n".encode(), ("127.0.0.1", rx.port))
                got = rx.next(timeout=1.0)
                if got is not None:
                    lat.append((time.monotonic() - sent) * 1e3)
                time.sleep(0.002)
        finally:
            tx.close()
    return statistics.median(lat) if lat else float("nan")


def run(data_dir: Path | None = None, quick: bool = False) -> list[Figure]:
    """Run one session (``quick``: 6 s, else 20 s) on ``data_dir`` and return the figures."""
    from vrfighter.runtime.app.commands import DEMO_SCRIPT
    from vrfighter.runtime.app.session import TIMING_KEYS, Session, SessionError, SessionOptions

    duration = 6.0 if quick else 20.0
    with tempfile.TemporaryDirectory() as tmp:
        options = SessionOptions(rig="laptop", sim=True, headless=True, duration_s=duration,
                                 commands=str(DEMO_SCRIPT), character="man", data_dir=str(data_dir) if data_dir else None,
                                 log_path=str(Path(tmp) / "bench.jsonl"), console=False, devices=False)
        try:
            result = Session(options).run()
        except SessionError as err:
            return [Figure("run_frame_ms", None, "ms", f"no session: {err}")]
    baseline = _receiver_latency_ms(100 if quick else 400)
    figures = []
    frame = result.frame_ms[60:] or result.frame_ms
    figures.append(Figure("run_frame_period", statistics.median(frame), "ms",
                          f"median frame period at 60 Hz over {duration:g} s ({result.frames} frames, "
                          f"{result.strikes} strikes, {result.hits} hits); p99 {np.percentile(frame, 99):.2f}, "
                          f"max {max(frame):.2f} ms; render {result.render}"))
    busy = [sum(v) for v in zip(*(result.timings[k] for k in TIMING_KEYS))][60:]
    figures.append(Figure("run_frame_work", statistics.median(busy), "ms",
                          f"median work per frame (all stages), p99 {np.percentile(busy, 99):.2f} ms"))
    for key in TIMING_KEYS:
        v = result.timings[key][60:]
        figures.append(Figure(f"run_{key[:-3]}", statistics.median(v) * 1e3, "us",
                              f"frame stage median, p99 {np.percentile(v, 99) * 1e3:.0f} us"))
    lat = result.latency_ms[60:] or result.latency_ms
    figures.append(Figure("run_tracker_to_frame", statistics.median(lat), "ms",
                          f"datagram arrival to frame start, median (goal <= 2); p90 {np.percentile(lat, 90):.2f} ms; "
                          f"baseline send-to-available {baseline:.3f} ms"))
    cmd = result.command_latency_frames
    figures.append(Figure("run_command_frames", max(cmd) if cmd else None, "frames",
                          f"command to first strike frame, max over {len(cmd)} strikes (goal <= 1)"))
    return figures
