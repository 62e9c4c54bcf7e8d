"""The CAVE cluster: one master (tracker, fighter, log) publishes a frame state per frame over
ZeroMQ; render nodes draw their screens from it and swap together at a software barrier.

- :mod:`.wire`: the bounded msgpack reader every message goes through;
- :mod:`.state`: the frame state and its versioned msgpack codec (validated on decode);
- :mod:`.protocol`: the small control messages (hello, ready, heartbeat, bye, swap);
- :mod:`.barrier`: membership and the swap barrier as a pure state machine (no sockets, no clock);
- :mod:`.config`: the rig file's ``[cluster]`` table (parsed and validated with the rig, in
  :mod:`vrfighter.rig.cluster`; ``Rig.cluster``), and the node's quick read of it;
- :mod:`.security`: CURVE keys and the authenticator;
- :mod:`.master`: :class:`ClusterMaster`, the PUB/ROUTER shell with its I/O thread;
- :mod:`.node`: :class:`ClusterNode` (SUB/DEALER shell) and :func:`run_node`;
- :mod:`.screens`: draws a frame state on some of the rig's screens (headless or windowed);
- :mod:`.unfold`: every screen of one frame laid out unfolded, to check that the edges meet;
- :mod:`.command`: the ``node`` subcommand's arguments and handler (``vrfighter node``; also
  ``python -m vrfighter.runtime.cluster node``, the lighter start the loopback nodes use);
- :mod:`.demo` and :mod:`.loopback`: a stand-in master loop, and a master with node
  subprocesses on 127.0.0.1 (the tests and ``bench/bench_cluster.py``).

The session's side (``vrfighter run --cluster``) is :mod:`vrfighter.runtime.app.cluster_link`.

pyzmq and msgpack are optional (``pip install 'vrfighter[cluster]'``); :func:`require` imports
them and turns their absence into one :class:`ClusterUnavailable` line.
"""

from __future__ import annotations

MISSING_MESSAGE = "the cluster needs pyzmq and msgpack (pip install 'vrfighter[cluster]')"


class ClusterUnavailable(RuntimeError):
    """pyzmq or msgpack is not installed; ``str()`` is the one line the CLI prints after ``error:``."""


def require():
    """``(zmq, msgpack)``, imported now; raises :class:`ClusterUnavailable` if either is missing."""
    try:
        import msgpack
        import zmq
    except ImportError:
        raise ClusterUnavailable(MISSING_MESSAGE) from None
    return zmq, msgpack
