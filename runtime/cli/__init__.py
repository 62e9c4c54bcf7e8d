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
import os
import sys
import warnings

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
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an internal error (also VRFIGHTER_DEBUG=1)")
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


BAD_INPUT_ERRORS = frozenset({
    "MotionFormatError", "BodyMapError", "AnnotationError", "CharacterError", "RequestError", "DatabaseError",
    "CacheError", "RigFileError", "ProjectionError", "CalibrationError", "Refused", "DataDirError",
    "ManifestError", "SessionLogError", "RecordingError", "ConstellationError", "HeadTrackError", "ScriptError",
    "StillError", "KeyMapError", "AllowedHostsError", "ClusterConfigError", "ClusterKeyError", "ScreenSetError",
    "UnfoldError", "UsageError", "UnicodeError"})
"""Names of the exception classes (of our library, plus :class:`UnicodeError`) that mean bad input:
exit 2 with their message. Matched by name along the class's MRO so that nothing is imported here."""


def _is_bad_input(err: BaseException) -> bool:
    if isinstance(err, OSError):
        # a file or port the user named (missing, unreadable, unwritable, in use)
        return True
    return any(k.__name__ in BAD_INPUT_ERRORS for k in type(err).__mro__)


def error_line(err: BaseException) -> str:
    """The one ``error: WHAT (WHERE)`` line of a bad-input exception."""
    if isinstance(err, UnicodeDecodeError):
        return f"error: not UTF-8 text ({err.reason} at byte {err.start}); save the file as UTF-8"
    if isinstance(err, OSError):
        what = err.strerror or str(err) or type(err).__name__
        where = err.filename if err.filename is not None else ""
        if err.filename2 is not None:
            where = f"{where} -> {err.filename2}"
        return f"error: {what} ({where})" if where else f"error: {what}"
    text = " ".join(str(err).split()) or type(err).__name__
    return f"error: {text}"


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A library warning (a misnamed sidecar, a rebuilt cache) as one ``warning:`` line, without
    the source line Python would print (``--debug`` keeps Python's form)."""
    try:
        print(f"warning: {' '.join(str(message).split())}", file=file or sys.stderr)
    except (OSError, ValueError):
        pass


def debug_enabled(args=None) -> bool:
    """``--debug`` or ``VRFIGHTER_DEBUG=1``."""
    return bool(getattr(args, "debug", False)) or os.environ.get("VRFIGHTER_DEBUG", "") not in ("", "0")


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``), run the subcommand, return its exit code.

    The error contract, in one place: argparse's errors exit 2; a bad-input exception of the
    library (:data:`BAD_INPUT_ERRORS`, an OSError on a user's file or port) escaping a handler
    prints one ``error:`` line and exits 2; anything else is an internal error: a short message,
    exit 1, the traceback only with ``--debug`` or ``VRFIGHTER_DEBUG=1``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    shown = warnings.showwarning
    if not debug_enabled(args):
        warnings.showwarning = _show_warning
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    except Exception as err:  # noqa: BLE001 - the contract: never a bare traceback
        debug = debug_enabled(args)
        if debug:
            import traceback
            traceback.print_exc(file=sys.stderr)
        if _is_bad_input(err):
            print(error_line(err), file=sys.stderr)
            return 2
        text = " ".join(str(err).split())[:300]
        print(f"error: internal error: {type(err).__name__}: {text}"
              + ("" if debug else " (run with --debug or VRFIGHTER_DEBUG=1 for the traceback; please report it)"),
              file=sys.stderr)
        return 1
    finally:
        warnings.showwarning = shown


if __name__ == "__main__":
    sys.exit(main())
