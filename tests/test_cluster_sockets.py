"""The socket shells on loopback (threads, no GL, bounded): malformed and oversized messages are
dropped and counted on both sides and nobody crashes; the master's publish never waits, with or
without nodes; a node whose master is gone still shows its frame after ``node_wait_s``."""

from __future__ import annotations

import dataclasses
import time

import pytest

zmq = pytest.importorskip("zmq")
pytest.importorskip("msgpack")

from vrfighter.runtime.cluster.config import ClusterConfig  # noqa: E402
from vrfighter.runtime.cluster.demo import demo_state  # noqa: E402
from vrfighter.runtime.cluster.master import ClusterMaster  # noqa: E402
from vrfighter.runtime.cluster.node import ClusterNode, _NullRenderer, node_loop  # noqa: E402
from vrfighter.runtime.cluster.protocol import TOPIC_STATE, pack_time  # noqa: E402
from vrfighter.runtime.cluster.state import MAX_MESSAGE_BYTES, encode_state  # noqa: E402

CONFIG = ClusterConfig(state_port=0, control_port=0)


def _wait(cond, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_the_master_drops_and_counts_bad_node_messages():
    with ClusterMaster(CONFIG) as master:
        ctx = zmq.Context()
        try:
            d = ctx.socket(zmq.DEALER)
            d.linger = 0
            d.connect(master.control_endpoint)
            for junk in (b"", b"\xc1", b"\x00" * (MAX_MESSAGE_BYTES + 10), b"\x81\xa1k\xa4nope"):
                d.send(junk)
            d.send_multipart([b"two", b"frames"])
            assert _wait(lambda: master.stats()["dropped_messages"] >= 5)
            assert master.members() == {}
            assert master.publish(demo_state(0, 0.0))      # and it still works
            assert master.errors == []
        finally:
            ctx.destroy(linger=0)


def test_a_node_drops_and_counts_bad_states():
    ctx = zmq.Context()
    try:
        pub, router = ctx.socket(zmq.PUB), ctx.socket(zmq.ROUTER)
        for s in (pub, router):
            s.linger = 0
        pub_port = pub.bind_to_random_port("tcp://127.0.0.1")
        router_port = router.bind_to_random_port("tcp://127.0.0.1")
        node = ClusterNode(CONFIG, "front", ["front"], state_endpoint=f"tcp://127.0.0.1:{pub_port}",
                           control_endpoint=f"tcp://127.0.0.1:{router_port}").start()
        try:
            time.sleep(0.3)                                   # the subscription reaches the PUB
            assert router.poll(2000)
            identity, _hello = router.recv_multipart()
            good = encode_state(demo_state(5, 0.1))
            for parts in ([TOPIC_STATE, pack_time(time.monotonic()), b"\xc1"], [TOPIC_STATE, b"short", good],
                          [TOPIC_STATE, pack_time(0.0), b"\x00" * 70000], [b"X", pack_time(0.0), good],
                          [TOPIC_STATE, pack_time(time.monotonic()), good]):
                pub.send_multipart(parts)
            router.send_multipart([identity, b"\x93\x01\x02\x03"])     # a swap that is not a swap
            router.send_multipart([identity, b"a", b"b"])
            got = []
            _wait(lambda: got.extend(node.receive(0.05)) or node.dropped >= 5 and got)
            assert node.dropped == 5
            assert [m[0] for m in got] == ["state"] and got[0][1].frame_id == 5
        finally:
            node.close()
    finally:
        ctx.destroy(linger=0)


def test_publish_never_waits_without_nodes():
    with ClusterMaster(CONFIG) as master:
        times = []
        for k in range(200):
            a = time.perf_counter()
            master.publish(demo_state(k, k / 60))
            times.append(time.perf_counter() - a)
    assert sorted(times)[100] < 0.005


def test_a_node_whose_master_never_releases_shows_its_frame_after_node_wait():
    config = dataclasses.replace(CONFIG, node_wait_s=0.03)
    ctx = zmq.Context()
    try:
        pub, router = ctx.socket(zmq.PUB), ctx.socket(zmq.ROUTER)
        for s in (pub, router):
            s.linger = 0
        pub_port = pub.bind_to_random_port("tcp://127.0.0.1")
        router_port = router.bind_to_random_port("tcp://127.0.0.1")
        node = ClusterNode(config, "front", ["front"], state_endpoint=f"tcp://127.0.0.1:{pub_port}",
                           control_endpoint=f"tcp://127.0.0.1:{router_port}").start()
        try:
            time.sleep(0.3)
            pub.send_multipart([TOPIC_STATE, pack_time(time.monotonic()), encode_state(demo_state(500, 9.0))])
            res = node_loop(node, _NullRenderer(), duration_s=0.3)
        finally:
            node.close()
    finally:
        ctx.destroy(linger=0)
    assert (res.drawn, res.synced, res.unsynced) == (1, 0, 1)
    assert res.shown[0][0] == 500


def test_with_the_barrier_off_a_node_shows_each_frame_at_once():
    config = dataclasses.replace(CONFIG, barrier=False, node_wait_s=1.0)
    with ClusterMaster(config) as master:
        node = ClusterNode(config, "front", ["front"], state_endpoint=master.state_endpoint,
                           control_endpoint=master.control_endpoint).start()
        try:
            time.sleep(0.3)
            master.publish(demo_state(1, 0.0))
            res = node_loop(node, _NullRenderer(), duration_s=0.3)
        finally:
            node.close()
    assert res.drawn == 1 and res.shown and res.shown[0][2] - res.started_at < 0.25


def test_a_taken_port_is_an_error_and_closing_does_not_hang():
    from vrfighter.runtime.app.cluster_link import ClusterLink, ClusterLinkError
    from vrfighter.rig.rigfile import load_rig

    ctx = zmq.Context()
    holder = ctx.socket(zmq.PUB)
    holder.linger = 0
    port = holder.bind_to_random_port("tcp://127.0.0.1")
    try:
        rig = dataclasses.replace(load_rig("cave"), cluster=dataclasses.replace(CONFIG, state_port=port))
        started = time.monotonic()
        with pytest.raises(ClusterLinkError, match=f"cannot listen on 127.0.0.1 ports {port}/0"):
            ClusterLink.open(rig, 60.0)
        assert time.monotonic() - started < 5.0
    finally:
        holder.close()
        ctx.term()


def test_the_session_link_takes_half_the_frame_period_unless_the_rig_says():
    from vrfighter.runtime.app.cluster_link import cluster_config_for
    from vrfighter.rig.rigfile import load_rig

    rig = load_rig("cave")
    assert cluster_config_for(rig, 120.0).swap_deadline_s == pytest.approx(1 / 240)
    given = dataclasses.replace(rig, cluster=dataclasses.replace(rig.cluster, swap_deadline_s=0.006,
                                                                 swap_deadline_given=True))
    assert cluster_config_for(given, 120.0).swap_deadline_s == pytest.approx(0.006)
