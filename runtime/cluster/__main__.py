"""``python -m vrfighter.runtime.cluster node ...``: ``vrfighter node`` without the CLI's parser
(the loopback tests and the bench start node subprocesses this way: a restarted node says hello
sooner)."""

import argparse
import sys

from .command import add_node_arguments, node_command


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vrfighter.runtime.cluster")
    sub = parser.add_subparsers(dest="command", required=True)
    add_node_arguments(sub.add_parser("node", help="a CAVE render node"))
    return node_command(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
