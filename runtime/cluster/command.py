"""The ``node`` subcommand's arguments and handler, ready for the CLI's ``cmd_node.py``::

    vrfighter node --rig cave --screen front [--screen left] [--master HOST] [--headless]
                   [--duration S] [--name NAME] [--json]

(registered as ``vrfighter node`` by ``runtime/cli/cmd_node.py``; also ``python -m
vrfighter.runtime.cluster node ...``, which skips the CLI's parser). The node connects to the master named by ``--master`` or the rig's ``[cluster] master``, draws its screens from the
frame states it receives and swaps when the master releases each frame. Exit 0 at the end of
``--duration`` or Ctrl-C; 2 with one ``error:`` line for bad input or missing pyzmq/msgpack.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import sys
import threading


def add_node_arguments(parser) -> None:
    """Add the node's options to an argparse parser."""
    parser.add_argument("--rig", default="cave", metavar="FILE", help="rig file or shipped rig name (default: cave)")
    parser.add_argument("--screen", action="append", metavar="NAME",
                        help="a screen this node drives (repeat for several; default: the rig's "
                             "[cluster.nodes] entry for --name)")
    parser.add_argument("--name", metavar="NAME", help="node name (default: the [cluster.nodes] entry of its screen)")
    parser.add_argument("--master", metavar="HOST", help="the master's address (default: the rig's [cluster] master)")
    parser.add_argument("--state-endpoint", metavar="URL", help=argparse_hidden())
    parser.add_argument("--control-endpoint", metavar="URL", help=argparse_hidden())
    parser.add_argument("--headless", action="store_true", help="draw offscreen (EGL), no window")
    parser.add_argument("--eye-width", type=int, default=320, metavar="PX",
                        help="headless eye image width (default: 320)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument("--no-render", action="store_true", help=argparse_hidden())
    parser.add_argument("--json", action="store_true", help="print the node's figures as one JSON object at the end")


def argparse_hidden():
    import argparse

    return argparse.SUPPRESS


def node_command(args) -> int:
    """Run the node; returns the exit code."""
    from . import ClusterUnavailable, require

    try:
        require()
    except ClusterUnavailable as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from .config import quick_cluster
    from .node import ClusterNode

    node = None
    try:
        quick, names = quick_cluster(args.rig)
        screens = args.screen or list(quick.nodes.get(args.name or "", ()))
        if screens and all(s in names for s in screens):
            if args.master:
                quick = dataclasses.replace(quick, master=args.master)
            name = args.name or quick.node_of_screen(screens[0]) or "+".join(screens)
            node = ClusterNode(quick, name, screens, state_endpoint=args.state_endpoint,
                               control_endpoint=args.control_endpoint).start()
    except Exception:   # noqa: BLE001 - the full load below reports every problem properly
        node = None
    try:
        return _run(args, node)
    finally:
        if node is not None and node._dealer is not None:
            node.close()


def _run(args, node) -> int:
    from vrfighter.rig.rigfile import RigFileError

    from .config import ClusterConfigError, load_rig_and_cluster
    from .node import run_node
    from .screens import ScreenSetError

    try:
        rig, config = load_rig_and_cluster(args.rig)
        screens = args.screen
        if not screens:
            if args.name and args.name in config.nodes:
                screens = list(config.nodes[args.name])
            else:
                raise ValueError("--screen NAME is needed (or --name of a node in the rig's [cluster.nodes])")
        stop = threading.Event()
        previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
        try:
            result = run_node(rig, screens, args.master, args.headless, args.duration, config=config,
                              name=args.name, stop=stop, eye_width=args.eye_width,
                              state_endpoint=args.state_endpoint, control_endpoint=args.control_endpoint,
                              render=not args.no_render, node=node)
        except KeyboardInterrupt:
            return 0
        finally:
            signal.signal(signal.SIGTERM, previous)
    except (ValueError, RigFileError, ClusterConfigError, ScreenSetError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    summary = result.summary()
    if args.json:
        summary["shown"] = [[f, s, round(t, 6)] for f, s, t in result.shown]
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"node {summary['node']}: {summary['drawn']} frames drawn, {summary['synced']} swaps released by "
              f"the master, {summary['unsynced']} without, {summary['skipped']} states skipped")
    return 0
