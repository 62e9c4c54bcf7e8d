"""The CAVE cluster through the real command line (issue 22): ``vrfighter run --sim --rig CAVE
--cluster --headless`` as the master and two ``vrfighter node --headless`` subprocesses on
127.0.0.1. The nodes receive frames and, at the swaps released with every node ready, show the
same frame id; the session log has ``node_joined``; ``kill -9`` of a node mid-run is logged as
``node_lost`` while the master keeps its frame rate; the node restarted joins again. Plus
``render-still --all-screens`` and the one-line error without pyzmq.

The rig is the shipped cave with free ports and the display at 60 Hz (the tracker's rate): the
machine running this is a shared 2-core one, where a 120 Hz master and two llvmpipe nodes would
only measure the queue for a core. Bounds are generous; the bench prints the real figures.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vrfighter.rig.rigfile import shipped_dir

pytest.importorskip("zmq")
pytest.importorskip("msgpack")

SESSION_S = 10.0        # session seconds of frames (after the database is loaded)
KILL_AFTER_READY_S = 1.5
RESTART_AFTER_S = 0.5


def free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def cave_rig(tmp_path: Path) -> Path:
    state, control = free_ports(2)
    text = (shipped_dir() / "cave.toml").read_text(encoding="utf-8")
    text = text.replace("state_port = 5570", f"state_port = {state}").replace(
        "control_port = 5571", f"control_port = {control}").replace("refresh_hz = 120.0", "refresh_hz = 60.0")
    assert f"state_port = {state}" in text and "refresh_hz = 60.0" in text
    path = tmp_path / "cave-test.toml"
    path.write_text(text, encoding="utf-8")
    return path


def cli(*args) -> list[str]:
    return [sys.executable, "-m", "vrfighter", *args]


def node(rig: Path, screen: str, out_dir: Path, tag: str) -> subprocess.Popen:
    env = dict(os.environ, LP_NUM_THREADS="1")
    return subprocess.Popen(cli("node", "--rig", str(rig), "--screen", screen, "--headless", "--eye-width", "64",
                                "--duration", "150", "--json"),
                            stdout=open(out_dir / f"{tag}.json", "w"), stderr=open(out_dir / f"{tag}.err", "w"),
                            env=env, cwd=out_dir)


def events(log: Path) -> list[dict]:
    if not log.exists():
        return []
    rows = []
    for line in log.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue      # a row being written
        rows.append(row)
    return rows


def wait_for(predicate, timeout_s: float, proc: subprocess.Popen | None = None) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        if proc is not None and proc.poll() is not None:
            return predicate()
        time.sleep(0.05)
    return False


def stop(proc: subprocess.Popen) -> int | None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


@pytest.fixture(scope="module")
def cluster_run(tmp_path_factory, mocap_dir):
    from vrfighter.runtime.render.context import RenderContextError, create_headless_context

    try:
        create_headless_context().release()
    except RenderContextError as err:
        pytest.skip(f"no headless OpenGL: {err}")
    tmp = tmp_path_factory.mktemp("cluster-cli")
    rig = cave_rig(tmp)
    log = tmp / "session.jsonl"
    nodes = {"front": node(rig, "front", tmp, "front"), "left": node(rig, "left", tmp, "left")}
    master = subprocess.Popen(cli("--data", str(mocap_dir), "run", "--sim", "--rig", str(rig), "--cluster",
                                  "--headless", "--duration", str(SESSION_S), "--log", str(log), "--no-report",
                                  "--no-devices", "--json"),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp)
    restarted = None
    marks = {}
    try:
        def both_ready():
            ready = {r.get("node") for r in events(log) if r.get("event") == "node_ready"}
            return {"front", "left"} <= ready

        assert wait_for(both_ready, 120.0, master), "the nodes never became ready at the master"
        time.sleep(KILL_AFTER_READY_S)
        nodes["front"].send_signal(signal.SIGKILL)
        nodes["front"].wait(timeout=10)
        marks["killed"] = time.monotonic()
        time.sleep(RESTART_AFTER_S)
        restarted = node(rig, "front", tmp, "front-restarted")
        marks["restarted"] = time.monotonic()
        out, err = master.communicate(timeout=120)
    finally:
        if master.poll() is None:
            master.kill()
            out, err = master.communicate()
        codes = {"left": stop(nodes["left"])}
        if restarted is not None:
            codes["front-restarted"] = stop(restarted)
        for p in nodes.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    reports = {}
    for tag in ("left", "front-restarted"):
        text = (tmp / f"{tag}.json").read_text() if (tmp / f"{tag}.json").exists() else ""
        lines = [ln for ln in text.splitlines() if ln.startswith("{")]
        reports[tag] = json.loads(lines[-1]) if lines else None
    return {"rc": master.returncode, "out": out, "err": err, "log": events(log), "reports": reports,
            "codes": codes, "tmp": tmp}


def test_the_master_runs_and_reports_the_cluster(cluster_run):
    assert cluster_run["rc"] == 0, cluster_run["err"][-2000:]
    summary = json.loads(cluster_run["out"])
    c = summary["cluster"]
    assert c["published"] == summary["frames"] > 0.5 * SESSION_S * 60
    assert c["joined"] >= 3 and c["lost"] >= 1                   # two nodes, one lost and back
    assert summary["render"].startswith("render nodes")
    assert c["swap_deadline_ms"] == pytest.approx(1e3 / 60 / 2, abs=0.01)  # half the frame period


def test_the_nodes_receive_frames_and_swap_with_the_master(cluster_run):
    left = cluster_run["reports"]["left"]
    assert left is not None and cluster_run["codes"]["left"] == 0
    assert left["drawn"] > 60 and left["synced"] > 0.8 * (left["synced"] + left["unsynced"])
    back = cluster_run["reports"]["front-restarted"]
    assert back is not None and back["drawn"] > 0, "the restarted node drew nothing"


def test_at_the_swaps_every_node_shows_the_same_frame_id(cluster_run):
    c = json.loads(cluster_run["out"])["cluster"]
    # released with every node ready: all show the swap's frame, without exception
    assert c["swaps_on_time"] > 20
    assert c["same_frame_on_time"] == c["swaps_on_time"]
    # and between the two nodes' own reports (a late node shows its older frame at one swap)
    left = {swap: shown for shown, swap, _ in cluster_run["reports"]["left"]["shown"]}
    front = {swap: shown for shown, swap, _ in cluster_run["reports"]["front-restarted"]["shown"]}
    common = set(left) & set(front)
    assert len(common) > 10
    assert sum(left[f] == front[f] for f in common) >= 0.6 * len(common)


def test_the_log_has_joins_a_loss_and_the_rejoin(cluster_run):
    rows = cluster_run["log"]
    node_events = [(r["event"], r["node"], r["t"]) for r in rows if r.get("event", "").startswith("node_")]
    joined = [t for e, n, t in node_events if e == "node_joined" and n == "front"]
    lost = [t for e, n, t in node_events if e == "node_lost" and n == "front"]
    assert any(e == "node_joined" and n == "left" for e, n, _ in node_events)
    assert len(joined) >= 2 and len(lost) == 1, node_events
    assert joined[0] < lost[0] < joined[1]
    assert joined[1] - lost[0] < 1.5 + RESTART_AFTER_S           # the restarted node says hello at once
    assert not any(e == "node_lost" and n == "left" for e, n, _ in node_events)


def test_the_master_keeps_its_frame_rate_through_the_kill(cluster_run):
    rows = cluster_run["log"]
    lost_t = next(r["t"] for r in rows if r.get("event") == "node_lost")
    kill_t = lost_t - 0.4                                           # the heartbeat timeout
    frames = [(r["t"], r["frame_ms"]) for r in rows if r.get("event") == "frame" and r.get("frame_ms")]
    before = [ms for t, ms in frames if kill_t - 1.5 <= t < kill_t]
    after = [ms for t, ms in frames if kill_t <= t < kill_t + 1.5]
    assert before and after
    assert statistics.median(after) <= 1.5 * statistics.median(before) + 5.0
    assert len(after) >= 0.6 * len(before)


def test_render_still_all_screens_writes_the_unfolded_cave(tmp_path):
    out = tmp_path / "cave.png"
    proc = subprocess.run(cli("render-still", "--rig", "cave", "--all-screens", "--ppm", "50", "--out", str(out),
                              "--json"), capture_output=True, text=True, timeout=120)
    if proc.returncode == 2 and "OpenGL" in proc.stderr:
        pytest.skip(proc.stderr.strip())
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert [s["name"] for s in info["screens"]] == ["front", "left", "right", "floor"]
    from PIL import Image

    image = np.asarray(Image.open(out).convert("RGB"))
    assert image.shape == (info["height"], info["width"], 3) == (270, 450, 3)   # 3 walls across (9 m), wall + floor down (5.4 m)
    for s in info["screens"]:                                                  # every screen drawn (not black)
        assert image[s["y"]:s["y"] + s["height"], s["x"]:s["x"] + s["width"]].max() > 20


def test_run_cluster_without_pyzmq_is_one_line_and_exit_2(tmp_path):
    (tmp_path / "sitecustomize.py").write_text(
        "import sys\nclass _Hide:\n    def find_spec(self, name, path=None, target=None):\n"
        "        if name in ('zmq', 'msgpack') or name.startswith('zmq.'):\n            raise ImportError('hidden')\n"
        "sys.meta_path.insert(0, _Hide())\n")
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    for args in (("run", "--sim", "--rig", "cave", "--cluster", "--headless", "--duration", "1"),
                 ("node", "--rig", "cave", "--screen", "front", "--headless", "--duration", "1")):
        proc = subprocess.run(cli(*args), capture_output=True, text=True, env=env, timeout=60, cwd=tmp_path)
        assert proc.returncode == 2, (args, proc.stderr)
        assert proc.stderr.strip() == "error: the cluster needs pyzmq and msgpack (pip install 'vrfighter[cluster]')"


def test_node_help_imports_neither_numpy_nor_zmq():
    code = ("import sys\nfrom vrfighter.runtime.cli import build_parser\n"
            "try:\n    build_parser().parse_args(['node', '--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('numpy', 'zmq', 'msgpack') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip().splitlines()[-1] == "[]"
