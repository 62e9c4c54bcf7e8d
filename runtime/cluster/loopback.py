"""A whole cluster on one machine (loopback): this process is the master (the demo loop of
:mod:`.demo`), the render nodes are subprocesses (``python -m vrfighter.runtime.cluster node
--headless``), so a node can be killed with ``SIGKILL`` and restarted. The bounded tests and
``bench/bench_cluster.py`` run it and read the same figures.

Times are this machine's monotonic clock (shared by all its processes on Linux), seconds.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Sequence

from .config import ClusterConfig


def spawn_node(name: str, screens: Sequence[str], state_endpoint: str, control_endpoint: str, *,
               rig: str = "cave", duration_s: float = 30.0, eye_width: int = 64, render: bool = True,
               json_out: bool = True) -> subprocess.Popen:
    """Start a headless node subprocess (one llvmpipe thread: the machine is shared)."""
    cmd = [sys.executable, "-m", "vrfighter.runtime.cluster", "node", "--rig", rig, "--name", name,
           "--state-endpoint", state_endpoint, "--control-endpoint", control_endpoint, "--headless",
           "--eye-width", str(eye_width), "--duration", str(duration_s)]
    for s in screens:
        cmd += ["--screen", s]
    if not render:
        cmd.append("--no-render")
    if json_out:
        cmd.append("--json")
    env = dict(os.environ, LP_NUM_THREADS="1")
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


@dataclass
class LoopbackResult:
    """What a loopback run measured (seconds unless named otherwise).

    ``stats``: :meth:`ClusterMaster.stats` at the end (fan-out latency, swap skew, same frame
    id); ``periods_s``: the master's frame periods; ``events``: ``(monotonic t, name, node,
    fields)``; ``node_swaps``: node name -> swap times; ``killed_at``/``restarted_at``: when the
    node was killed and its replacement spawned; ``lost_at``/``rejoined_at``/``back_at``: when the
    master reported it lost, saw the replacement join and got its first ready (in the barrier)."""

    stats: dict
    periods_s: list
    events: list
    node_swaps: dict = field(default_factory=dict)
    killed_at: float | None = None
    restarted_at: float | None = None
    lost_at: float | None = None
    rejoined_at: float | None = None
    back_at: float | None = None
    frames: int = 0
    outputs: dict = field(default_factory=dict)


def run_loopback(nodes: int = 4, *, rate_hz: float = 60.0, duration_s: float = 4.0, warmup_s: float = 8.0,
                 kill_at_s: float | None = None, restart_after_s: float = 0.5, render: bool = True,
                 eye_width: int = 64, config: ClusterConfig | None = None, rig: str = "cave") -> LoopbackResult:
    """Master + ``nodes`` headless node subprocesses on 127.0.0.1 for ``duration_s`` of measured
    frames (after every node has said ready, at most ``warmup_s``). ``kill_at_s``: SIGKILL the
    first node that many seconds into the measured part and spawn it again ``restart_after_s``
    later."""
    from .demo import master_loop
    from .master import ClusterMaster

    config = dataclasses.replace(config or ClusterConfig(), master="127.0.0.1", state_port=0, control_port=0)
    screen_names = ["front", "left", "right", "floor"]
    names = [f"node{i}" for i in range(nodes)]
    events: list = []
    lock = threading.Lock()

    def on_event(ev):
        with lock:
            events.append((time.monotonic(), ev.name, ev.node, ev.fields))

    procs: dict[str, subprocess.Popen] = {}
    extra: list[subprocess.Popen] = []
    result = LoopbackResult({}, [], events)
    with ClusterMaster(config, on_event=on_event) as master:
        life = warmup_s + duration_s + 10.0
        for i, name in enumerate(names):
            procs[name] = spawn_node(name, [screen_names[i % len(screen_names)]], master.state_endpoint,
                                     master.control_endpoint, rig=rig, duration_s=life, eye_width=eye_width,
                                     render=render)
        try:
            # warm up: publish until every node is in the barrier (their GL contexts are up)
            stop_warm = threading.Event()

            def warm_check(k, t):
                members = master.members()
                if len(members) == nodes and all(m["in_barrier"] for m in members.values()):
                    stop_warm.set()

            warm = master_loop(master, rate_hz, warmup_s, stop=stop_warm, on_frame=warm_check)
            master.reset_stats()
            victim = names[0]
            state = {"killed": False, "restarted": False}
            t_start = time.monotonic()

            def on_frame(k, t):
                now = time.monotonic()
                if kill_at_s is None:
                    return
                if not state["killed"] and now - t_start >= kill_at_s:
                    procs[victim].send_signal(signal.SIGKILL)
                    result.killed_at = time.monotonic()
                    state["killed"] = True
                elif state["killed"] and not state["restarted"] and now - result.killed_at >= restart_after_s:
                    result.restarted_at = time.monotonic()
                    p = spawn_node(victim, [screen_names[0]], master.state_endpoint, master.control_endpoint, rig=rig,
                                   duration_s=life, eye_width=eye_width, render=render)
                    extra.append(p)
                    state["restarted"] = True

            loop = master_loop(master, rate_hz, duration_s, on_frame=on_frame, first_frame=warm.frames)
            result.periods_s = loop.periods_s
            result.frames = loop.frames
            time.sleep(0.2)                        # the last swaps' reports come with a heartbeat
            master.poll_events()
            result.stats = master.stats(nodes)
        finally:
            for p in list(procs.values()) + extra:
                if p.poll() is None:
                    p.send_signal(signal.SIGTERM)
            for name, p in list(procs.items()) + [(f"{names[0]}-restarted", q) for q in extra]:
                try:
                    out, err = p.communicate(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    out, err = p.communicate()
                result.outputs[name] = (p.returncode, out, err)
    for name, (rc, out, err) in result.outputs.items():
        lines = [line for line in (out or "").splitlines() if line.startswith("{")]
        if lines:
            report = json.loads(lines[-1])
            result.node_swaps[name] = [t for _, _, t in report.get("shown", [])]
    for t, name, node, fields in events:
        if result.killed_at is not None and node == names[0] and t >= result.killed_at:
            if name == "node_lost" and result.lost_at is None:
                result.lost_at = t
            elif name == "node_joined" and result.rejoined_at is None and result.restarted_at is not None:
                result.rejoined_at = t
            elif name == "node_ready" and result.back_at is None and result.rejoined_at is not None:
                result.back_at = t
    return result
