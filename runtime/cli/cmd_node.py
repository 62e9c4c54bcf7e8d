"""`vrfighter node`: a CAVE render node (issue 22).

    vrfighter node --rig cave --screen NAME [--screen NAME] [--master ADDR] [--headless]
                   [--duration S] [--name NAME] [--eye-width PX] [--json]

The node connects to the master (``vrfighter run --cluster``) at ``--master`` or the rig's
``[cluster] master``, draws its screens from the frame states it receives (off-axis per eye)
and swaps when the master releases the frame (the swap barrier). Nodes never simulate. Exit 0
at the end of ``--duration``, Ctrl-C or SIGTERM; 2 with one ``error:`` line for bad input or
a missing pyzmq/msgpack. The work is in :mod:`vrfighter.runtime.cluster.command` (importing it
imports neither zmq nor numpy).
"""

from __future__ import annotations


def register(sub) -> None:
    """Add ``node`` to the subcommand parser ``sub``."""
    from vrfighter.runtime.cluster.command import add_node_arguments, node_command

    p = sub.add_parser("node", help="a CAVE render node: draws its screens from the master's frames")
    add_node_arguments(p)
    p.set_defaults(func=node_command)
