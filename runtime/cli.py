"""The `vrfighter` command line: one entry point, one subcommand module each.

Each command module exposes ``register(subparsers)``, which adds its parser and sets
``func(args) -> int`` as the handler; :func:`main` returns that exit code.
"""

from __future__ import annotations

import argparse
import sys

from vrfighter import __version__

from . import (cmd_bench, cmd_calibrate, cmd_characters, cmd_data, cmd_db, cmd_devices, cmd_motion, cmd_render, cmd_report,
               cmd_run, cmd_sim,
               cmd_strikes, cmd_tracker)

COMMANDS = (cmd_run, cmd_motion, cmd_characters, cmd_strikes, cmd_db, cmd_tracker, cmd_sim, cmd_calibrate, cmd_devices,
            cmd_render, cmd_report, cmd_data, cmd_bench)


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
        module.register(sub)
    return parser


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
