"""A master and four headless render nodes (subprocesses) on 127.0.0.1, bounded in time: the
state fan-out latency, the swap skew, the same frame id at every swap, and a node killed with
SIGKILL mid-run (the master and the other nodes keep their rate; the restarted node rejoins).

Bounds are generous and rates are compared before/after the kill rather than with 60 Hz: a
shared 2-core machine under a load of 5-8 runs these, and there four nodes do not all keep up
with 60 Hz. ``bench/bench_cluster.py`` prints the real figures with the load average.
"""

from __future__ import annotations

import json
import statistics

import pytest

pytest.importorskip("zmq")
pytest.importorskip("msgpack")

from vrfighter.runtime.cluster.config import ClusterConfig  # noqa: E402
from vrfighter.runtime.cluster.loopback import run_loopback  # noqa: E402

# 30 Hz and a 25 ms deadline leave the nodes slack on a loaded machine; the bench runs 60 Hz
RATE_HZ = 30.0
PERIOD_S = 1.0 / RATE_HZ
CONFIG = ClusterConfig(swap_deadline_s=0.025)
KILL_AT_S = 2.0
KILLED_RUN_S = 12.0   # a node restarted on a loaded 2-core machine takes up to ~8 s to draw again


@pytest.fixture(scope="module")
def steady():
    return run_loopback(4, rate_hz=RATE_HZ, duration_s=3.0, config=CONFIG)


@pytest.fixture(scope="module")
def killed():
    return run_loopback(4, rate_hz=RATE_HZ, duration_s=KILLED_RUN_S, kill_at_s=KILL_AT_S, restart_after_s=0.3,
                        config=CONFIG)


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
    assert s["latency_median_s"] < 0.05                       # the goal is 1 ms; see the bench
    assert s["swaps_reported"] >= 5                          # frames all four nodes swapped
    assert s["skew_median_s"] < 0.05


def test_all_nodes_show_the_same_frame_id_at_every_swap_released_on_time(steady):
    s = steady.stats
    # the swaps released with every node ready: all nodes showed that frame (a node descheduled
    # past the next swap can still miss one on a loaded machine, hence not 100 %)
    assert s["swaps_on_time"] >= 1, s
    assert s["same_frame_on_time"] >= 0.9 * s["swaps_on_time"], s
    # a node never shows a frame newer than the swap that released it
    for name, (_, out, _) in steady.outputs.items():
        shown = json.loads(out.splitlines()[-1])["shown"]
        assert all(f <= swap for f, swap, _ in shown), name
        assert [f for f, _, _ in shown] == sorted(f for f, _, _ in shown), name   # frame ids only go forward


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
    # the other nodes kept their swap rate: the second after the kill against the second before
    for name in ("node1", "node2", "node3"):
        times = killed.node_swaps[name]
        before = sum(killed.killed_at - 1.0 <= t < killed.killed_at for t in times)
        after = sum(killed.killed_at <= t < killed.killed_at + 1.0 for t in times)
        assert before >= 5 and after >= 0.5 * before, (name, before, after)


def test_the_restarted_node_rejoins(killed):
    assert killed.rejoined_at is not None, "the restarted node did not join"
    assert killed.rejoined_at - killed.restarted_at < 3.0      # process start to hello; see the bench
    # back in the barrier (its first ready) before the run ended; the bench gives the time
    assert killed.back_at is not None, "the restarted node never drew a frame"
    rc, _, err = killed.outputs["node0-restarted"]
    assert rc == 0, err[-500:]
    assert len(killed.node_swaps["node0-restarted"]) >= 1
