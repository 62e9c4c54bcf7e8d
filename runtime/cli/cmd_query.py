"""``vrfighter db query``: one search of the motion database, printed.

::

    vrfighter db query --character NAME --limb right_foot --target X Y Z
                       [--from-pose guard|FILE:FRAME|CLIP:FRAME] [--exhaustive] [--json]
                       [--data DIR] [--db FILE] [--annotations DIR] [--characters FILE]

- ``--character``: a character of the library (``--characters FILE``, default the shipped
  :data:`vrfighter.calibration.library.CHARACTERS_FILE`);
- ``--limb``: ``left_hand``, ``right_hand``, ``left_foot`` or ``right_foot`` (the strike kinds
  ``left_punch`` ... are accepted too);
- ``--target X Y Z``: the target in the fighter's root frame, metres (origin on the floor under
  the pelvis, Y up, Z the facing direction, X the fighter's left);
- ``--from-pose``: the fighter's current pose: ``guard`` (default: the database's typical guard,
  :func:`vrfighter.motion.retrieval.guard_pose`), ``FILE:FRAME`` (a frame of a BVH or AMC take; a relative
  path is looked up in the working folder, then in the data directory) or ``CLIP:FRAME`` (a
  frame of a database clip, by the name ``db query`` prints);
- ``--exhaustive``: the reference search over every pose instead of the fast one;
- ``--json``: one object (:meth:`vrfighter.motion.retrieval.Selection.to_json`): at least ``clip``,
  ``actor``, ``kind``, ``start_frame``, ``hit_frame``, ``score``, ``predicted_hit``,
  ``fallback``, ``search_ms``.

The database is opened through its cache as ``vrfighter db info`` does (``--db FILE``, default
the user cache's file for the data directory). Exit codes: 0 done, 2 bad input (no data, an
unknown character or limb, a target that is not finite or is absurdly far, a pose file or frame
that cannot be used), each with a message on stderr.

The ``db`` group belongs to :mod:`vrfighter.runtime.cli.cmd_db`; the CLI's table hands it
:func:`register_query` to call with its sub-parsers.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path

LIMB_NAMES = "left_hand, right_hand, left_foot, right_foot (or the kinds left_punch ... right_kick)"
"""Help text only; :data:`vrfighter.motion.retrieval.LIMBS` decides (kept out of the parser so
``--help`` does not import numpy)."""


def register_query(db_sub) -> None:
    """Add ``query`` to the ``db`` group's sub-parsers (``vrfighter db query``)."""
    _arguments(db_sub.add_parser("query", help="search the database for a strike (one Selection)",
                                 description=_DESCRIPTION))


_DESCRIPTION = ("Search the motion database for the strike of a limb at a target (fighter's root "
                "frame, metres) from the fighter's current pose, as the rig's search thread does.")


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--character", required=True, metavar="NAME", help="a character of the library")
    parser.add_argument("--limb", required=True, metavar="LIMB", help=LIMB_NAMES)
    parser.add_argument("--target", required=True, nargs=3, metavar=("X", "Y", "Z"),
                        help="target in the fighter's root frame (m): X its left, Y up, Z forward")
    parser.add_argument("--from-pose", default="guard", metavar="POSE",
                        help="current pose: guard (default), FILE:FRAME (a BVH/AMC take) or CLIP:FRAME")
    parser.add_argument("--exhaustive", action="store_true", help="the reference search over every pose")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    # SUPPRESS: the top-level --data stays in effect when this one is not given
    parser.add_argument("--data", metavar="DIR", default=argparse.SUPPRESS,
                        help="motion-capture data directory (also accepted before the command)")
    parser.add_argument("--db", metavar="FILE", help="database cache file (default: the user cache's one)")
    parser.add_argument("--annotations", metavar="DIR", help="folder of annotation sidecars")
    parser.add_argument("--characters", metavar="FILE", help="character library (default: the shipped one)")
    parser.set_defaults(func=run_query)


def _error(message: str) -> int:
    print(f"vrfighter db query: error: {message}", file=sys.stderr)
    return 2


def _open(args):
    """The database through its cache and the data directory, ``(Database, Path)`` (warnings about
    an unusable cache go to stderr)."""
    from vrfighter.motion.dbcache import CacheWarning, open_database
    from vrfighter.runtime.data.cache import default_cache_path
    from vrfighter.runtime.data.datadir import DataDirError, resolve_data_dir
    from vrfighter.runtime.data.progress import BuildProgress

    data = resolve_data_dir(getattr(args, "data", None))
    if not data.exists:
        raise DataDirError(f"no data directory: {data.describe()}")
    path = Path(args.db) if args.db else default_cache_path(data.path)
    with warnings.catch_warnings(record=True) as caught, BuildProgress("db query") as progress:
        warnings.simplefilter("always", CacheWarning)
        # an explicit --db is read, never built in a new file nor over a file that is not a cache
        db = open_database(data.path, path, annotation_dir=args.annotations, write_errors="warn",
                           progress=progress, must_exist=args.db is not None)
    for w in caught:
        print(f"vrfighter db query: warning: {w.message}", file=sys.stderr)
    return db, data.path


def current_pose(db, spec: str, data_dir: Path):
    """The current pose ``(MIClip, frame, description)`` named by ``--from-pose``. RequestError
    (or MotionFormatError, BodyMapError, OSError for an unreadable take) otherwise."""
    from vrfighter.motion.io import load_motion
    from vrfighter.motion.retrieval import RequestError, guard_pose, pose_of_motion

    if spec == "guard":
        return guard_pose(db), 0, "guard (database)"
    head, sep, tail = spec.rpartition(":")
    if not sep or not head:
        raise RequestError(f"--from-pose must be guard, FILE:FRAME or CLIP:FRAME, got {spec!r}")
    try:
        frame = int(tail)
    except ValueError:
        raise RequestError(f"--from-pose {spec!r}: the frame {tail!r} is not a whole number") from None
    for clip in db.clips:
        if clip.name == head:
            if not 0 <= frame < clip.n_frames:
                raise RequestError(f"--from-pose {spec!r}: clip {head} has frames 0..{clip.n_frames - 1}")
            return clip.mi, frame, f"clip {head} frame {frame}"
    path = Path(head)
    if not path.is_file() and (data_dir / head).is_file():
        path = data_dir / head
    if not path.is_file():
        raise RequestError(f"--from-pose {spec!r}: no take file (or database clip) {head!r}")
    return pose_of_motion(load_motion(path), frame), 0, f"{path} frame {frame}"


def run_query(args) -> int:
    """``vrfighter db query``."""
    from vrfighter.calibration.library import CHARACTERS_FILE
    from vrfighter.motion.characters import CharacterError, find_character, load_characters
    from vrfighter.motion.database import DatabaseError
    from vrfighter.motion.dbcache import CacheError
    from vrfighter.motion.errors import BodyMapError, MotionFormatError
    from vrfighter.motion.retrieval import Request, RequestError, Retriever
    from vrfighter.runtime.data.datadir import DataDirError

    try:

        library = load_characters(args.characters or CHARACTERS_FILE)
        character = find_character(library, args.character)
        target = []
        for text in args.target:
            try:
                target.append(float(text))
            except ValueError:
                raise RequestError(f"target must be three numbers (x y z, metres), got {' '.join(args.target)}") \
                    from None
        request = Request.make(args.limb, target)
        db, data_dir = _open(args)
        pose, frame, described = current_pose(db, args.from_pose, data_dir)
        retriever = Retriever(db, library)
        search = retriever.exhaustive if args.exhaustive else retriever.search
        selection = search(pose, character, request, frame=frame)
    except (RequestError, CharacterError, DataDirError, DatabaseError, CacheError, MotionFormatError,
            BodyMapError, OSError, ValueError) as err:
        return _error(str(err))
    if args.json:
        out = selection.to_json()
        out["from_pose"] = described
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(format_selection(selection, described))
    return 0


def format_selection(s, described: str = "") -> str:
    """The Selection ``s`` as a few readable lines (``described``: the current pose's words)."""
    from vrfighter.motion.retrieval import STAGES

    t = s.request.target
    lines = [f"{s.request.limb} of {s.character} at ({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}) m"
             + (f" from {described}" if described else "") + f" ({s.method} search)",
             f"  clip:      {s.clip} ({s.kind}) of {s.actor}",
             f"  frames:    start {s.start_frame}, hit {s.hit_frame} (clip's hit {s.clip_hit_frame})",
             "  predicted: ({:.3f}, {:.3f}, {:.3f}) m, {:.3f} m from the target".format(*s.predicted_hit,
                                                                                       s.hit_error),
             f"  score:     {s.score:.4f} = pose {s.pose_term:.4f} (d_qr {s.pose_distance:.4f} m^2) + "
             f"constraint {s.constraint_term:.4f} (d_cr {s.constraint_distance:.3f} m)",
             f"  alignment: theta {math.degrees(s.alignment.theta):.1f} deg, x0 {s.alignment.x0:.3f} m, "
             f"z0 {s.alignment.z0:.3f} m"]
    if s.fallback:
        lines.append(f"  fallback:  {s.reason}")
    lines.append(f"  scored:    {s.candidates} candidates ({s.passed_filter} passed the filter), "
                 f"{s.clusters_probed} clusters probed")
    for a in s.per_actor:
        lines.append(f"    {a.actor:<24} {a.clip:<44} start {a.start_frame:3d}  score {a.score:.4f}"
                     + ("" if a.passed_filter else "  (no filter)"))
    lines.append(f"  search:    {s.search_ms:.3f} ms (" + ", ".join(f"{k} {s.stages_ms[k]:.3f}" for k in STAGES) + ")")
    return "\n".join(lines)
