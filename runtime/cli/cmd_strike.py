"""`vrfighter motion strike`: retrieval plus adaptation for one strike, written as BVH.

``register_strike(motion_subparsers)`` adds ``strike`` to the ``motion`` group (the CLI's table
hands it to :func:`vrfighter.runtime.cli.cmd_motion.register`).
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path


def _options(parser) -> None:
    from . import args as A  # stdlib only (the parser must stay light)
    parser.add_argument("--character", required=True, metavar="NAME", help="a character of the library")
    parser.add_argument("--characters-file", metavar="TOML", help="character library (default: the shipped one)")
    parser.add_argument("--limb", required=True, help="left_hand, right_hand, left_foot or right_foot")
    parser.add_argument("--target", required=True, nargs=3, type=A.finite, metavar=("X", "Y", "Z"),
                        help="target in the fighter's root frame (m; X left, Y up, Z forward)")
    parser.add_argument("--mode", choices=("fixed", "follow"), default="fixed")
    parser.add_argument("--out", metavar="OUT.bvh", help="write the adapted strike as BVH")
    parser.add_argument("--cache", metavar="NPZ", help="database cache file (default: in the data dir's user cache)")
    parser.add_argument("--fps", type=A.number_range(1, 1000), default=120.0,
                        help="adaptation frame rate, 1..1000 (default 120)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def register_strike(motion_sub) -> None:
    """Add ``strike`` to the ``motion`` subcommand group."""
    _options(motion_sub.add_parser("strike", help="retrieve and adapt one strike to a target, write BVH"))


def run(args) -> int:
    """``vrfighter motion strike``: exit 0, or 2 for bad input."""
    import statistics

    from vrfighter.calibration.library import CHARACTERS_FILE
    from vrfighter.motion.adaptation import unpack
    from vrfighter.motion.bvh import write_bvh
    from vrfighter.motion.characters import CharacterError, find_character, load_characters
    from vrfighter.motion.dbcache import CacheError, open_database
    from vrfighter.motion.database import DatabaseError
    from vrfighter.runtime.data.cache import default_cache_path
    from vrfighter.runtime.data.progress import BuildProgress
    from vrfighter.motion.mirep import decode
    from vrfighter.motion.retrieval import Request, RequestError
    from vrfighter.runtime.app.strike import run_strike

    from vrfighter.runtime.data.datadir import DataDirError, resolve_data_dir

    try:
        data = resolve_data_dir(getattr(args, "data", None))
        chars = load_characters(args.characters_file or CHARACTERS_FILE)
        character = find_character(chars, args.character)
        request = Request.make(args.limb, args.target)
        if not data.exists:
            raise DataDirError(f"no data directory: {data.describe()}")
        # the same cache as `db build` / `run` by default; a --cache that is not a cache is refused untouched
        cache = Path(args.cache) if args.cache else default_cache_path(data.path)
        with warnings.catch_warnings(record=True) as caught, BuildProgress("motion strike") as progress:
            warnings.simplefilter("always")
            db = open_database(data.path, cache, progress=progress, write_errors="warn")
        for w in caught:
            print(f"warning: {w.message}", file=sys.stderr)
    except (DataDirError, CharacterError, RequestError, DatabaseError, CacheError, KeyError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    strike = run_strike(db, chars, character, request, fps=args.fps, mode=args.mode)
    selection, hit, times = strike.selection, strike.hit, strike.step_s
    if args.out:
        decoded = decode(strike.adapter.body.exact_layout(), unpack(strike.rows, args.fps))
        write_bvh(args.out, decoded.to_motion(args.fps, source="vrfighter motion strike"))
    result = {
        "clip": selection.clip, "actor": selection.actor, "kind": selection.kind, "character": character.name,
        "mode": args.mode, "target": list(request.target),
        "hit_error_m": None if hit is None else round(hit.error, 6),
        "reached": bool(hit.reached) if hit else False, "groups": list(hit.groups) if hit else [],
        "frames": len(times), "search_ms": round(selection.search_ms, 3),
        "frame_us_median": round(statistics.median(times) * 1e6, 1),
        "frame_us_max": round(max(times) * 1e6, 1), "out": args.out,
    }
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        for k, v in result.items():
            print(f"{k:<16} {v}")
    return 0
