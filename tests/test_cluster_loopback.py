"""A master and four headless render nodes (subprocesses) on 127.0.0.1, bounded in time: the
state fan-out latency, the swap skew, the same frame id at every swap, and a node killed with
SIGKILL mid-run (the master and the other nodes keep their rate; the restarted node rejoins).

Bounds are generous (a shared 2-core machine runs these); ``bench/bench_cluster.py`` prints the
real figures.
"""

from __future__ import annotations

import statistics

import pytest

pytest.importorskip("zmq")
pytest.importorskip("msgpack")

from vrfighter.runtime.cluster.config import ClusterConfig  # noqa: E402
from vrfighter.runtime.cluster.loopback import run_loopback  # noqa: E402

RATE_HZ = 60.0
PERIOD_S = 1.0 / RATE_HZ
CONFIG = ClusterConfig(swap_deadline_s=0.012)


@pytest.fixture(scope="module")
def steady():
    return run_loopback(4, rate_hz=RATE_HZ, duration_s=3.0, config=CONFIG)


@pytest.fixture(scope="module")
def killed():
    return run_loopback(4, rate_hz=RATE_HZ, duration_s=7.0, kill_at_s=1.0, restart_after_s=0.3, config=CONFIG)


def _exits_ok(result, skip=()):
    for name, (rc, _, err) in result.outputs.items():
        if name not in skip:
            assert rc == 0, f"{name}: exit {rc}: {err[-500:]}"


def test_four_nodes_fan_out_and_swap_together(steady):
    _exits_ok(steady)
    s = steady.stats
    joined = {node for _, name, node, _ in steady.events if name == "node_joined"}
    assert joined == {"node0", "node1", "node2", "node3"}
    assert s["dropped_messages"] == 0 and s["dropped_publish"] == 0
    assert s["latency_median_s"] < 0.02                       # the goal is 1 ms; see the bench
    assert s["swaps_reported"] >= 0.25 * steady.frames       # swaps all four nodes made (a busy machine)
    assert s["skew_median_s"] < 0.02


def test_all_nodes_show_the_same_frame_id_at_every_swap(steady):
    s = steady.stats
    assert s["same_frame"] == s["swaps_reported"], s
    # and each node's shown frame ids only go forward
    for name, times in steady.node_swaps.items():
        assert times == sorted(times)


def test_the_master_keeps_its_rate(steady):
    assert statistics.median(steady.periods_s) == pytest.approx(PERIOD_S, rel=0.1)


def test_kill_9_of_a_node_mid_run(killed):
    _exits_ok(killed, skip=("node0",))
    assert killed.outputs["node0"][0] == -9
    # the master kept its rate and never waited for the dead node
    assert statistics.median(killed.periods_s) == pytest.approx(PERIOD_S, rel=0.1)
    assert max(killed.periods_s) < 0.15
    # the loss was reported within the heartbeat timeout (plus scheduling slack)
    assert killed.lost_at is not None and killed.lost_at - killed.killed_at < CONFIG.lost_after_s + 0.5
    # the other nodes kept swapping through the second after the kill
    for name in ("node1", "node2", "node3"):
        after = [t for t in killed.node_swaps[name] if killed.killed_at <= t < killed.killed_at + 1.0]
        assert len(after) >= 0.5 * RATE_HZ, (name, len(after))


def test_the_restarted_node_rejoins(killed):
    assert killed.rejoined_at is not None, "the restarted node did not join"
    assert killed.rejoined_at - killed.restarted_at < 3.0      # process start to hello; see the bench
    assert killed.back_at is not None and killed.back_at - killed.restarted_at < 6.0
    rc, _, err = killed.outputs["node0-restarted"]
    assert rc == 0, err[-500:]
    assert len(killed.node_swaps["node0-restarted"]) > 5
