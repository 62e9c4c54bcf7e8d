"""`vrfighter run`: the rig.

The interactive runtime (tracker -> head target -> fighter -> renderer) is built by later issues.
Until then ``run --sim`` runs the most complete pipeline that exists: it resolves the data
directory, loads every motion-capture take in it, and prints what the fighter would be animated
from (performers, takes, sizes). Bad files are reported and skipped, never fatal.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from motion.bodymap import find_body_map
from motion.errors import BodyMapError, MotionFormatError
from motion.io import FORMATS, load_motion
from motion.morphology import measure

from .datadir import DataDirError, resolve_data_dir


def register(sub) -> None:
    """Add ``run`` to the subcommand parser ``sub``."""
    parser = sub.add_parser("run", help="run the rig (--sim: laptop mode with the simulated tracker)")
    parser.add_argument("--sim", action="store_true", help="laptop mode: simulated tracker, windowed")
    parser.add_argument("--json", action="store_true", help="print the motion survey as JSON")
    parser.add_argument("--no-fetch", action="store_true",
                        help="do not download the default datasets when no data directory exists yet")
    parser.set_defaults(func=run)


def motion_files(data_dir: Path) -> list[Path]:
    """Every take under ``data_dir`` (.bvh and .amc; ASF skeletons are read with their AMC)."""
    return sorted(p for p in data_dir.rglob("*")
                  if p.is_file() and p.suffix.lower() in FORMATS and p.suffix.lower() != ".asf")


def survey(data_dir: Path) -> dict:
    """Load every take; returns ``{"takes": [...], "errors": [...]}`` with per-take facts in metres."""
    takes, errors = [], []
    for path in motion_files(data_dir):
        rel = str(path.relative_to(data_dir))
        try:
            motion = load_motion(path)
        except MotionFormatError as err:
            errors.append({"file": rel, "error": str(err)})
            continue
        entry = {"file": rel, "frames": motion.n_frames, "fps": round(motion.fps, 3),
                 "seconds": round(motion.duration, 2), "joints": len(motion.skeleton.channel_joints)}
        try:
            morphology = measure(motion.skeleton, find_body_map(motion.skeleton))
            entry["height_m"] = round(morphology.height_m, 3)
            entry["leg_m"] = round(morphology.leg, 3)
        except BodyMapError as err:
            entry["body_map_error"] = str(err)
        takes.append(entry)
    return {"takes": takes, "errors": errors}


def run(args) -> int:
    """Exit 0 after the survey; 2 without data; 3 for the wall mode, which does not exist yet."""
    if not args.sim:
        print("error: the wall runtime (real tracker, stereo renderer) is not built yet; "
              "use `vrfighter run --sim`", file=sys.stderr)
        return 3
    try:
        data = resolve_data_dir(getattr(args, "data", None))
    except DataDirError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not data.exists and not args.no_fetch:
        # a fresh machine: fill the user cache from the datasets' public sources first
        from .datasets import fetch, load_manifest

        print(f"no motion-capture data yet; downloading the default datasets into {data.path}", file=sys.stderr)
        report = fetch(load_manifest(), data.path, progress=not args.json)
        print(report.summary(), file=sys.stderr)
        data = resolve_data_dir(getattr(args, "data", None))
    if not data.exists:
        print(f"error: {data.describe()}", file=sys.stderr)
        return 2
    result = survey(data.path)
    if not result["takes"]:
        print(f"error: no motion-capture takes under {data.path} ({len(result['errors'])} unreadable); run "
              "`vrfighter data fetch` (needs the network) or point --data / VRFIGHTER_DATA at a copy", file=sys.stderr)
        return 2
    if args.json:
        json.dump({"data": str(data.path), **result}, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(data.describe())
    print("The interactive fighter is not built yet (later issues); this is the motion it will use:")
    print(f"{'take':<62} {'frames':>7} {'fps':>6} {'s':>6} {'height m':>9} {'leg m':>6}")
    for t in result["takes"]:
        print(f"{t['file']:<62} {t['frames']:>7} {t['fps']:>6.0f} {t['seconds']:>6.1f} "
              f"{t.get('height_m', float('nan')):>9.2f} {t.get('leg_m', float('nan')):>6.3f}")
    for e in result["errors"]:
        print(f"skipped: {e['error']}")
    total = sum(t["frames"] for t in result["takes"])
    print(f"{len(result['takes'])} takes, {total} frames loaded; {len(result['errors'])} skipped")
    return 0
