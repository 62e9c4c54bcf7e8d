"""``vrfighter db build|info|report``: the motion database of the strike clips.

- ``vrfighter db build [--data DIR] [--out FILE] [--annotations DIR] [--clusters K] [--rebuild]``:
  build (or bring up to date) the database of the data directory and write its cache
  (:mod:`vrfighter.motion.dbcache`), with a progress bar on stderr. Only takes whose files changed are
  rebuilt unless ``--rebuild``.
- ``vrfighter db info [--data DIR] [--db FILE] [--json]``: clips, actors with heights, clips per
  kind, poses, clusters, build time. ``--json`` prints exactly ``clips``, ``actors`` (``name``,
  ``height_m``, ``clips``), ``kinds`` (``left_punch``, ``right_punch``, ``left_kick``,
  ``right_kick``), ``poses``, ``clusters``, ``build_seconds``.
- ``vrfighter db report --out DIR [--data DIR] [--db FILE]``: pictures to check the segmentation
  by eye (matplotlib PNG): per actor the hit trajectories and their bounding boxes in the clips'
  start root frames (top and side views), and contact sheets of every clip's hit pose.

The cache file defaults to ``<user cache>/vrfighter/db/<data folder>-<digest>.npz`` (beside the
``mocap`` folder of :func:`vrfighter.runtime.data.cache.default_cache_path`), one per data directory; ``info`` and
``report`` build it first when it is missing or stale. Exit codes: 0 done, 2 bad input (no data
directory, a bad annotation sidecar, no clips, an unwritable output).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path


def register(sub, members=()) -> None:
    """Add ``db build``, ``db info`` and ``db report`` to the subcommand parser ``sub``, then call
    each of ``members`` (``register(db_subparsers)`` of another module, e.g. ``db query``) on the
    group's sub-parsers."""
    from . import args as A  # stdlib only (the parser must stay light)
    parser = sub.add_parser("db", help="build and inspect the motion database of strike clips",
                            description="The motion database: strike clips of every actor, hit "
                                        "trajectories, pose clusters; cached per data directory.")
    dsub = parser.add_subparsers(dest="db_command", metavar="ACTION")
    dsub.required = True

    build = dsub.add_parser("build", help="build the database (incrementally) and write its cache")
    _common(build)
    build.add_argument("--out", metavar="FILE", help="cache file to write (default: the user cache, "
                                                     "one file per data directory)")
    build.add_argument("--rebuild", action="store_true", help="ignore the existing cache (cold build)")
    build.add_argument("--clusters", type=A.positive_int, metavar="K",
                       help="number of pose clusters (default: one per 14 poses)")
    build.add_argument("--no-progress", action="store_true", help="no progress bar")
    build.add_argument("--json", action="store_true", help="print the summary as JSON")
    build.set_defaults(func=run_build)

    info = dsub.add_parser("info", help="actors, clips per kind, poses, clusters, build time")
    _common(info)
    info.add_argument("--db", metavar="FILE", help="cache file (default: the user cache's one)")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(func=run_info)

    report = dsub.add_parser("report", help="PNG pictures of the hit trajectories and hit poses")
    _common(report)
    report.add_argument("--db", metavar="FILE", help="cache file (default: the user cache's one)")
    report.add_argument("--out", required=True, metavar="DIR", help="folder for the PNG files")
    report.set_defaults(func=run_report)

    for add in members:
        add(dsub)


def _common(parser) -> None:
    # SUPPRESS: the top-level --data (before `db`) stays in effect when this one is not given
    parser.add_argument("--data", metavar="DIR", default=argparse.SUPPRESS,
                        help="motion-capture data directory (also accepted before `db`)")
    parser.add_argument("--annotations", metavar="DIR",
                        help="folder of annotation sidecars mirroring the data directory "
                             "(<DIR>/<take>.strikes.toml; sidecars beside the takes are used too)")


def _error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def _open(args, cache_path: Path | None, *, rebuild: bool = False, k: int | None = None,
          progress: bool | None = None, write_errors: str = "warn", must_exist: bool = False,
          delay: float | None = None):
    """Resolve the data directory and open the database through the cache; returns ``(Database,
    cache path)``. Raises DataDirError, DatabaseError, CacheError (a ``cache_path`` that is not a
    vrfighter cache is refused untouched; with ``must_exist`` a missing one too), OSError.
    ``progress``: True a bar, False nothing, None a bar on a terminal, a status line otherwise."""
    from vrfighter.motion.dbcache import CacheWarning, open_database
    from vrfighter.runtime.data.cache import default_cache_path
    from vrfighter.runtime.data.datadir import DataDirError, resolve_data_dir
    from vrfighter.runtime.data.progress import BuildProgress

    data = resolve_data_dir(getattr(args, "data", None))
    if not data.exists:
        raise DataDirError(f"no data directory: {data.describe()}")
    path = Path(cache_path) if cache_path else default_cache_path(data.path)
    from vrfighter.motion.dbcache import MissingCacheError, check_cache_path

    # refused before anything is shown or built: a path holding something else, a missing --db
    if not check_cache_path(path) and must_exist and cache_path is not None:
        raise MissingCacheError(path)
    bar = BuildProgress("db", enabled=progress) if delay is None else BuildProgress("db", enabled=progress, delay=delay)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CacheWarning)
        try:
            db = open_database(data.path, path, annotation_dir=args.annotations, progress=bar,
                               rebuild=rebuild, k=k, write_errors=write_errors,
                               must_exist=must_exist and cache_path is not None)
        finally:
            bar.close()
    for w in caught:
        if issubclass(w.category, CacheWarning):
            print(f"vrfighter db: warning: {w.message}", file=sys.stderr)
        else:
            print(f"vrfighter db: warning: {w.message}", file=sys.stderr)
    return db, path


def summary(db) -> dict:
    """``db build --json``: the info object plus the cache, its status, takes and skips."""
    out = db.info()
    out.update({"cache": db.cache, "status": db.cache_status, "rebuilt_takes": db.rebuilt_takes,
                "takes": len(db.take_data), "skeletons": len({a.signature for a in db.actors}),
                "skipped": [{"take": rel, "reason": reason} for rel, reason in db.skipped]})
    return out


def _errors() -> tuple[type[BaseException], ...]:
    """The exceptions that are bad input here (imported when a handler runs)."""
    from vrfighter.motion.database import DatabaseError
    from vrfighter.motion.dbcache import CacheError
    from vrfighter.runtime.data.datadir import DataDirError
    return DataDirError, DatabaseError, CacheError, OSError, ValueError


def run_build(args) -> int:
    """``vrfighter db build``."""
    from vrfighter.motion.strikes import KINDS

    try:
        db, path = _open(args, args.out, rebuild=args.rebuild, k=args.clusters,
                         progress=False if (args.no_progress or args.json) else None, write_errors="raise",
                         delay=0.0)
    except _errors() as err:
        return _error(str(err))
    if args.json:
        json.dump(summary(db), sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    info = db.info()
    kinds = ", ".join(f"{info['kinds'][k]} {k}" for k in KINDS)
    print(f"{info['clips']} clips ({kinds}) of {len(db.actors)} actors, {info['poses']} poses in "
          f"{info['clusters']} clusters")
    what = {"loaded": "up to date", "updated": f"updated ({db.rebuilt_takes} takes rebuilt)",
            "built": f"built ({db.rebuilt_takes} takes)"}.get(db.cache_status, db.cache_status)
    print(f"{path}: {what}; build {db.build_seconds:.2f} s")
    for rel, reason in db.skipped:
        print(f"skipped {rel}: {reason}", file=sys.stderr)
    return 0


def run_info(args) -> int:
    """``vrfighter db info``."""
    try:
        db, path = _open(args, args.db, must_exist=True)
    except _errors() as err:
        return _error(str(err))
    info = db.info()
    if args.json:
        json.dump(info, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"database: {path} ({db.cache_status}); data: {db.data_dir}")
    print(f"clips:    {info['clips']} from {len(db.take_data)} takes")
    print("actors:")
    for a, row in zip(db.actors, info["actors"]):
        print(f"  {row['name']:<24} {row['height_m']:.2f} m  leg {a.morphology.leg:.3f} m  "
              f"{row['clips']:3d} clips  {len(a.takes)} takes")
    print("kinds:    " + ", ".join(f"{k} {v}" for k, v in info["kinds"].items()))
    print(f"poses:    {info['poses']} (every {1 / db.config.pose_rate:.3f} s of clip)")
    print(f"clusters: {info['clusters']}")
    print(f"build:    {info['build_seconds']:.2f} s")
    for rel, reason in db.skipped:
        print(f"skipped:  {rel}: {reason}")
    return 0


def run_report(args) -> int:
    """``vrfighter db report``."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return _error("db report needs matplotlib (pip install matplotlib)")
    from vrfighter.runtime.app.dbreport import write_report

    try:
        db, _ = _open(args, args.db, must_exist=True)
        files = write_report(db, Path(args.out))
    except _errors() as err:
        return _error(str(err))
    for f in files:
        print(f)
    return 0
