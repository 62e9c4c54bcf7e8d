"""The CAVE cluster on one machine (issue 22): a master (this process, the demo frame loop at
60 Hz) and four headless render nodes (subprocesses, EGL offscreen, 320 px wide eyes, one
llvmpipe thread each) on 127.0.0.1.

Figures (goals from the issue):
- the same without GL on the nodes (the sockets and the barrier alone, what rendering adds
  shows in the difference);
- state fan-out latency, master send -> node receive: median (goal <= 1 ms) and p99;
- swap skew, latest minus earliest node swap of the same frame: median (goal <= 1 ms) and p99;
- the share of released frames that all four nodes swapped, and among those the share where all
  showed the same frame id (goal: every swap), overall and for the swaps released with every
  node ready;
- frames the barrier released at the deadline (a node was late);
- ``kill -9`` of a node mid-run: the master's frame period (median, worst), the other nodes' swap
  rate in the second after the kill, how long until the master reported the node lost, and for
  the restarted node the time from its process start to joining and to its first ready (back in
  the barrier, frames on its screen).

Times come from the machine's monotonic clock, shared by its processes; they are software swap
times (after ``ctx.finish()``), not photons: without genlock the displays' refresh is not
aligned. The load average is in the details: on a shared 2-core machine the nodes wait for a
core, and every figure above grows with the load.
"""

from __future__ import annotations

import os
import statistics
from pathlib import Path

from .harness import Figure

RATE_HZ = 60.0


def _ms(v) -> float | None:
    return None if v is None else round(v * 1e3, 3)


def run(data_dir: Path, quick: bool = False) -> list[Figure]:
    """Run the steady and the kill -9 loopback sessions and return their figures."""
    try:
        from vrfighter.runtime.cluster import ClusterUnavailable, require

        require()
    except ClusterUnavailable as err:
        return [Figure("cluster", None, "", f"skipped: {err}")]
    from vrfighter.runtime.cluster.config import ClusterConfig
    from vrfighter.runtime.cluster.loopback import run_loopback

    config = ClusterConfig()
    load = os.getloadavg()[0]
    steady = run_loopback(4, rate_hz=RATE_HZ, duration_s=4.0 if quick else 10.0, eye_width=320, config=config)
    s = steady.stats
    where = (f"master + 4 headless nodes, 127.0.0.1, {RATE_HZ:g} Hz, deadline {config.swap_deadline_s * 1e3:g} ms, "
             f"{s['published']} frames, load average {load:.1f} on {os.cpu_count()} cores")
    figures = [
        Figure("cluster fan-out latency median", _ms(s["latency_median_s"]), "ms", f"master send -> node receive; {where}"),
        Figure("cluster fan-out latency p99", _ms(s["latency_p99_s"]), "ms", where),
        Figure("cluster swap skew median", _ms(s["skew_median_s"]), "ms",
               f"latest - earliest node swap of one frame, {s['swaps_reported']} frames all 4 nodes swapped"),
        Figure("cluster swap skew p99", _ms(s["skew_p99_s"]), "ms", where),
        Figure("cluster frames swapped by all nodes", round(100.0 * s["swaps_reported"] / max(1, s["released"]), 1), "%",
               "released frames that every node swapped (the others: a node was a frame behind)"),
        Figure("cluster same frame id at a swap", round(100.0 * s["same_frame"] / max(1, s["swaps_reported"]), 1), "%",
               "of the frames all nodes swapped, those where all showed that swap's frame id (a late node shows "
               "its older frame at the next swap)"),
        Figure("cluster same frame id at an on-time swap",
               round(100.0 * s["same_frame_on_time"] / max(1, s["swaps_on_time"]), 1), "%",
               f"of the {s['swaps_on_time']} swaps released with every node ready"),
        Figure("cluster frames released at the deadline", round(100.0 * s["released_by_deadline"] / max(1, s["released"]), 1),
               "%", f"a node was not ready within {config.swap_deadline_s * 1e3:g} ms"),
    ]
    load = os.getloadavg()[0]
    bare = run_loopback(4, rate_hz=RATE_HZ, duration_s=3.0 if quick else 6.0, render=False, config=config)
    b = bare.stats
    bare_where = f"nodes without GL (the sockets and the barrier alone); load average {load:.1f}"
    figures += [
        Figure("cluster fan-out latency median, no rendering", _ms(b["latency_median_s"]), "ms", bare_where),
        Figure("cluster swap skew median, no rendering", _ms(b["skew_median_s"]), "ms", bare_where),
        Figure("cluster swap skew p99, no rendering", _ms(b["skew_p99_s"]), "ms", bare_where),
        Figure("cluster frames released at the deadline, no rendering",
               round(100.0 * b["released_by_deadline"] / max(1, b["released"]), 1), "%", bare_where),
    ]
    load = os.getloadavg()[0]
    killed = run_loopback(4, rate_hz=RATE_HZ, duration_s=6.0, kill_at_s=1.5, restart_after_s=0.5, eye_width=320,
                          config=config)
    periods = killed.periods_s
    others = []
    for name in ("node1", "node2", "node3"):
        times = killed.node_swaps.get(name, [])
        if killed.killed_at is not None:
            others.append(sum(killed.killed_at <= t < killed.killed_at + 1.0 for t in times))
    kill_where = f"kill -9 of node0 1.5 s in, restarted 0.5 s later; load average {load:.1f}"
    figures += [
        Figure("cluster master period during kill, median", _ms(statistics.median(periods)) if periods else None, "ms",
               f"goal {1e3 / RATE_HZ:.2f} ms; {kill_where}"),
        Figure("cluster master period during kill, worst", _ms(max(periods)) if periods else None, "ms", kill_where),
        Figure("cluster other nodes' swaps in the second after the kill", min(others) if others else None, "frames/s",
               f"the slowest of the 3 live nodes; goal {RATE_HZ:g}"),
        Figure("cluster node lost after kill", _ms(None if killed.lost_at is None else killed.lost_at - killed.killed_at),
               "ms", f"heartbeat timeout {config.lost_after_s * 1e3:g} ms"),
        Figure("cluster restarted node joined", _ms(None if killed.rejoined_at is None else
                                                    killed.rejoined_at - killed.restarted_at), "ms",
               "process start -> hello at the master (Python, pyzmq; before numpy, the rig and GL)"),
        Figure("cluster restarted node back in the barrier", _ms(None if killed.back_at is None else
                                                                 killed.back_at - killed.restarted_at), "ms",
               "process start -> its first ready (rig loaded, EGL context and scene made, first frame drawn)"),
    ]
    return figures


if __name__ == "__main__":
    for f in run(Path(".")):
        print(f"{f.name:60s} {f.value!s:>10} {f.unit:8s} {f.detail}")
