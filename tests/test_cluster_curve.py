"""CURVE on the cluster's sockets (loopback, bounded): a node holding its key gets the frames
and joins; a stranger without the key, or with a key the master does not know, gets no frame
and cannot join (so cannot inject ready messages); a node that expects another master's key
gets nothing either."""

from __future__ import annotations

import dataclasses
import threading
import time

import pytest

zmq = pytest.importorskip("zmq")
import zmq.auth  # noqa: E402
pytest.importorskip("msgpack")
if not zmq.has("curve"):
    pytest.skip("libzmq built without CURVE", allow_module_level=True)

from vrfighter.runtime.cluster.config import ClusterConfig  # noqa: E402
from vrfighter.runtime.cluster.demo import master_loop  # noqa: E402
from vrfighter.runtime.cluster.master import ClusterMaster  # noqa: E402
from vrfighter.runtime.cluster.node import ClusterNode, _NullRenderer, node_loop  # noqa: E402
from vrfighter.runtime.cluster.protocol import NodeMessage, encode_node  # noqa: E402
from vrfighter.runtime.cluster.security import make_keys  # noqa: E402


@pytest.fixture
def keyed(tmp_path):
    keys = make_keys(tmp_path / "keys", ["front"])
    return ClusterConfig(state_port=0, control_port=0, keys=keys, swap_deadline_s=0.02), tmp_path


def _stranger(ctx, master, curve=None):
    """A SUB and a DEALER that try the master's endpoints; ``curve``: (public, secret, server key)."""
    sub, dealer = ctx.socket(zmq.SUB), ctx.socket(zmq.DEALER)
    for s in (sub, dealer):
        s.linger = 0
        if curve is not None:
            s.curve_publickey, s.curve_secretkey, s.curve_serverkey = curve
    sub.setsockopt(zmq.SUBSCRIBE, b"")
    sub.connect(master.state_endpoint)
    dealer.connect(master.control_endpoint)
    return sub, dealer


def test_a_keyed_node_works_and_strangers_get_nothing_through(keyed):
    config, tmp = keyed
    events = []
    with ClusterMaster(config, on_event=events.append) as master:
        ctx = zmq.Context()
        try:
            plain_sub, plain_dealer = _stranger(ctx, master)
            public, secret = zmq.curve_keypair()
            master_public, _ = zmq.auth.load_certificate(str(config.keys.master_public))
            keyed_sub, keyed_dealer = _stranger(ctx, master, (public, secret, master_public))
            results = []

            def run_node():
                node = ClusterNode(config, "front", ["front"], state_endpoint=master.state_endpoint,
                                   control_endpoint=master.control_endpoint).start()
                try:
                    results.append(node_loop(node, _NullRenderer(), duration_s=2.0))
                finally:
                    node.close()

            thread = threading.Thread(target=run_node)
            thread.start()
            time.sleep(0.2)
            for dealer, name in ((plain_dealer, "intruder"), (keyed_dealer, "intruder2")):
                for k in range(5):
                    try:   # with no finished handshake there is no pipe to queue on: Again
                        dealer.send(encode_node(NodeMessage("hello", name, 1, screens=("front",))), zmq.NOBLOCK)
                        dealer.send(encode_node(NodeMessage("ready", name, 1, frame=k)), zmq.NOBLOCK)
                    except zmq.Again:
                        pass
            master_loop(master, 60.0, 1.5)
            thread.join(timeout=10)
            master.poll_events()
            got_plain = plain_sub.poll(200)
            got_keyed = keyed_sub.poll(200)
        finally:
            ctx.destroy(linger=0)
    (result,) = results
    assert result.drawn >= 30 and result.synced >= 30
    joined = {e.node for e in events if e.name == "node_joined"}
    assert joined == {"front"}
    assert not got_plain and not got_keyed


def test_a_node_expecting_another_master_gets_nothing(keyed, tmp_path):
    config, _ = keyed
    other = make_keys(tmp_path / "other", ["front"])
    wrong = dataclasses.replace(config, keys=dataclasses.replace(config.keys, master_public=other.master_public))
    with ClusterMaster(config) as master:
        node = ClusterNode(wrong, "front", ["front"], state_endpoint=master.state_endpoint,
                           control_endpoint=master.control_endpoint).start()
        try:
            result = node_loop(node, _NullRenderer(), duration_s=0.0)
            got = []
            stop = time.monotonic() + 1.0
            while time.monotonic() < stop:
                master.publish(_demo(len(got)))
                got += node.receive(0.02)
            assert got == [] and master.members() == {}
        finally:
            node.close()
    assert result.drawn == 0


def _demo(k):
    from vrfighter.runtime.cluster.demo import demo_state

    return demo_state(k, k / 60.0)
