"""``vrfighter data``: where the motion-capture data is, and downloading it.

- ``vrfighter data where [--json]``: the data directory the other commands would use, the rule
  that chose it (see :mod:`vrfighter.runtime.data.datadir`) and how much of each dataset it holds.
- ``vrfighter data fetch [--dest DIR] [--mirror URL] [--only DATASET ...] [--json]``: download
  the manifest's files (:func:`vrfighter.runtime.data.datasets.fetch`). The destination is ``--dest``, else the
  top-level ``--data`` when given, else the user cache directory (the last rule of the data
  directory resolution, so later commands find the files without options).
- ``vrfighter data survey [--json]``: load every take and list its frames, rate, duration and
  performer size (bad files are reported and skipped).

Exit codes: 0 success, 1 some file failed (fetch) or the data directory is missing (where),
2 bad arguments (unknown dataset, unusable ``--data``, unreadable manifest).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(subparsers) -> None:
    """Add ``data where``, ``data fetch`` and ``data survey`` to the top-level subcommands."""
    from . import args as A  # stdlib only (the parser must stay light)
    parser = subparsers.add_parser(
        "data", help="find or download the motion-capture data",
        description="Find or download the motion-capture data files.")
    sub = parser.add_subparsers(dest="data_command", metavar="ACTION")
    sub.required = True

    where = sub.add_parser(
        "where", help="show the data directory in use and what it holds",
        description="Show the data directory the other commands use (--data, then "
                    "$VRFIGHTER_DATA, then ../shared/mocap beside the checkout, then the user "
                    "cache), the rule that chose it, and which datasets it holds.")
    where.add_argument("--json", action="store_true", help="print JSON")
    where.set_defaults(func=run_where)

    fetch = sub.add_parser(
        "fetch", help="download the default datasets and verify them",
        description="Download the files of the manifest, verify each (checksum and parsing "
                    "with our readers), and convert the CMU AMC files to BVH. Files already "
                    "complete are skipped. Exit code 1 if any file failed.")
    fetch.add_argument("--dest", metavar="DIR",
                       help="where to put the files (default: --data if given, else the user "
                            "cache, which `vrfighter data where` shows when nothing else is set)")
    fetch.add_argument("--mirror", metavar="URL",
                       help="fetch every file from URL/<relative path> instead of its public "
                            "source (http(s) URL, file:// URL or a local folder)")
    fetch.add_argument("--only", metavar="DATASET", nargs="+", action="extend",
                       help="only these datasets (default: all): "
                            "cmu-mocap, hdm05, bandai-namco-research-motiondataset, "
                            "assimp-boxing-toes")
    fetch.add_argument("--manifest", metavar="FILE",
                       help="another manifest TOML (default: the packaged one)")
    fetch.add_argument("--timeout", metavar="SECONDS", type=A.positive, default=60.0,
                       help="network timeout per request (default: 60)")
    fetch.add_argument("--no-progress", action="store_true", help="no progress bar")
    fetch.add_argument("--json", action="store_true", help="print the report as JSON")
    fetch.set_defaults(func=run_fetch)

    survey_p = sub.add_parser(
        "survey", help="load every take of the data directory and list performers, takes and sizes")
    survey_p.add_argument("--json", action="store_true", help="print the survey as JSON")
    survey_p.set_defaults(func=run_survey)


def _error(message: str) -> int:
    print(f"vrfighter data: error: {message}", file=sys.stderr)
    return 2


def run_where(args: argparse.Namespace) -> int:
    """Print the resolved data directory, its rule and its contents."""
    from vrfighter.runtime.data import datadir, datasets

    try:
        resolved = datadir.resolve_data_dir(getattr(args, "data", None))
        manifest = datasets.load_manifest()
    except (datadir.DataDirError, datasets.ManifestError) as exc:
        return _error(str(exc))
    rows, other = datasets.inventory(manifest, resolved.path)
    if args.json:
        print(json.dumps({
            "path": str(resolved.path), "rule": resolved.rule, "exists": resolved.exists,
            "datasets": [dict(vars(r), complete=r.complete) for r in rows],
            "other": other,
        }, indent=2))
        return 0 if resolved.exists else 1
    print(resolved.describe())
    if resolved.exists:
        for r in rows:
            files = f"{r.size_ok}/{r.expected} files"
            if r.present != r.size_ok:
                files += f" (+{r.present - r.size_ok} of other size)"
            derived = f"{r.derived_present}/{r.derived_expected} derived" if r.derived_expected else ""
            state = "complete" if r.complete else "incomplete"
            print(f"  {r.name:<37} {files:<12} {derived:<13} {r.bytes / 1e6:7.1f} MB  {state}")
        if other:
            print("  other entries: " + ", ".join(other))
    return 0 if resolved.exists else 1


def run_fetch(args: argparse.Namespace) -> int:
    """Download the manifest's files into the destination and print the report."""
    from vrfighter.runtime.data import datadir, datasets

    try:
        manifest = datasets.load_manifest(args.manifest)
        if args.only:
            manifest = manifest.select(datasets=args.only)
    except datasets.ManifestError as exc:
        return _error(str(exc))
    if args.dest:
        dest = Path(args.dest).expanduser()
    elif getattr(args, "data", None):
        dest = Path(args.data).expanduser()
    else:
        dest = datadir.user_cache_dir()
    progress = not args.no_progress and not args.json and sys.stderr.isatty()
    try:
        report = datasets.fetch(manifest, dest, mirror=args.mirror, progress=progress,
                                timeout=args.timeout)
    except OSError as exc:
        return _error(f"cannot use {dest}: {exc}")
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        for r in report.results:
            if r.status == "failed" or r.warnings:
                print(r.describe())
        print(report.summary())
    return 0 if report.ok else 1


def motion_files(data_dir: Path) -> list[Path]:
    """Every take under ``data_dir`` (.bvh and .amc; ASF skeletons are read with their AMC)."""
    from vrfighter.motion.io import FORMATS

    return sorted(p for p in data_dir.rglob("*")
                  if p.is_file() and p.suffix.lower() in FORMATS and p.suffix.lower() != ".asf")


def survey(data_dir: Path) -> dict:
    """Load every take; returns ``{"takes": [...], "errors": [...]}`` with per-take facts in metres."""
    from vrfighter.motion.bodymap import find_body_map
    from vrfighter.motion.errors import BodyMapError, MotionFormatError
    from vrfighter.motion.io import load_motion
    from vrfighter.motion.morphology import measure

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


def run_survey(args: argparse.Namespace) -> int:
    """Print what every take is (frames, rate, size); bad files are reported and skipped."""
    from vrfighter.runtime.data import datadir

    try:
        data = datadir.resolve_data_dir(getattr(args, "data", None))
    except datadir.DataDirError as err:
        return _error(str(err))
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
    print(f"{'take':<62} {'frames':>7} {'fps':>6} {'s':>6} {'height m':>9} {'leg m':>6}")
    for t in result["takes"]:
        print(f"{t['file']:<62} {t['frames']:>7} {t['fps']:>6.0f} {t['seconds']:>6.1f} "
              f"{t.get('height_m', float('nan')):>9.2f} {t.get('leg_m', float('nan')):>6.3f}")
    for e in result["errors"]:
        print(f"skipped: {e['error']}")
    total = sum(t["frames"] for t in result["takes"])
    print(f"{len(result['takes'])} takes, {total} frames loaded; {len(result['errors'])} skipped")
    return 0
