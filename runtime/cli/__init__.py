"""The `vrfighter` command line: one entry point, one thin subcommand module each.

Each ``cmd_*`` module exposes ``register(subparsers)``, which adds its parser and sets
``func(args) -> int`` as the handler; :func:`main` returns that exit code. A group whose members
live in other modules (``db query``, ``motion strike``) gets them from :data:`MEMBERS`: this table
is the only place that imports a ``cmd_*`` module. The command modules import only the standard
library at their top (the library is imported by the handler that runs), so building the parser,
and ``--help``, stays fast.
"""

from __future__ import annotations

import argparse
import sys

from vrfighter import __version__

from . import (cmd_bench, cmd_calibrate, cmd_characters, cmd_data, cmd_db, cmd_devices, cmd_motion, cmd_node,
               cmd_query, cmd_render, cmd_report, cmd_rig, cmd_run, cmd_sim, cmd_strike, cmd_strikes, cmd_tracker)

COMMANDS = (cmd_run, cmd_node, cmd_motion, cmd_characters, cmd_strikes, cmd_db, cmd_tracker, cmd_sim, cmd_rig,
            cmd_calibrate, cmd_devices, cmd_render, cmd_report, cmd_data, cmd_bench)
"""The subcommands, in the order ``--help`` lists them."""

MEMBERS = {cmd_db: (cmd_query.register_query,), cmd_motion: (cmd_strike.register_strike,)}
"""Group module -> the ``register(group_subparsers)`` functions of its members in other modules."""


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="vrfighter",
        description="VR kung-fu fighter rig: motion core, tracker, renderer and runtime.")
    parser.add_argument("--version", action="version", version=f"vrfighter {__version__}")
    parser.add_argument("--data", metavar="DIR",
                        help="motion-capture data directory (default: $VRFIGHTER_DATA, "
                             "../shared/mocap beside the checkout, then the user cache)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in COMMANDS:
        members = MEMBERS.get(module)
        if members:
            module.register(sub, members)
        else:
            module.register(sub)
    return parser


def subcommands(parser: argparse.ArgumentParser | None = None) -> list[str]:
    """The names of the top-level subcommands of ``parser`` (default: :func:`build_parser`'s)."""
    parser = parser or build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return list(action.choices)
    return []


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``), run the subcommand, return its exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
