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
``mocap`` folder of :func:`vrfighter.runtime.datadir.user_cache_dir`), one per data directory; ``info`` and
``report`` build it first when it is missing or stale. Exit codes: 0 done, 2 bad input (no data
directory, a bad annotation sidecar, no clips, an unwritable output).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import re
import sys
import warnings
from pathlib import Path

import numpy as np

from vrfighter.motion.clustering import POSE_POINTS, cloud
from vrfighter.motion.database import Database, DatabaseError
from vrfighter.motion.dbcache import CacheWarning, open_database
from vrfighter.motion.strikes import KINDS

from .datadir import DataDirError, resolve_data_dir, user_cache_dir

KIND_COLOURS = {"left_punch": "#1f77b4", "right_punch": "#d62728", "left_kick": "#2ca02c",
                "right_kick": "#ff7f0e"}
POSES_PER_SHEET = 60
SHEET_COLUMNS = 10
BONES = (("pelvis", "spine_base"), ("spine_base", "chest"), ("chest", "neck_base"), ("neck_base", "head"),
         *((a.format(s), b.format(s)) for s in ("left", "right") for a, b in (
             ("chest", "{}_shoulder"), ("{}_shoulder", "{}_elbow"), ("{}_elbow", "{}_wrist"),
             ("{}_wrist", "{}_hand"), ("pelvis", "{}_hip"), ("{}_hip", "{}_knee"), ("{}_knee", "{}_ankle"),
             ("{}_ankle", "{}_toe"))))


def register(sub) -> None:
    """Add ``db build``, ``db info`` and ``db report`` to the subcommand parser ``sub``."""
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
    build.add_argument("--clusters", type=int, metavar="K",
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

    from .cmd_query import register_query  # `db query`: the search (motion.retrieval)
    register_query(dsub)


def _common(parser) -> None:
    # SUPPRESS: the top-level --data (before `db`) stays in effect when this one is not given
    parser.add_argument("--data", metavar="DIR", default=argparse.SUPPRESS,
                        help="motion-capture data directory (also accepted before `db`)")
    parser.add_argument("--annotations", metavar="DIR",
                        help="folder of annotation sidecars mirroring the data directory "
                             "(<DIR>/<take>.strikes.toml; sidecars beside the takes are used too)")


def _error(message: str) -> int:
    print(f"vrfighter db: error: {message}", file=sys.stderr)
    return 2


def default_cache_path(data_dir: Path, cache_root: Path | None = None) -> Path:
    """``<cache root>/db/<data folder name>-<12 hex of its absolute path>.npz``; the cache root is
    the folder holding the user cache's ``mocap`` folder (:func:`vrfighter.runtime.datadir.user_cache_dir`)."""
    root = cache_root if cache_root is not None else user_cache_dir().parent
    absolute = str(Path(data_dir).resolve())
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(absolute).name or "data")
    return root / "db" / f"{name}-{hashlib.sha256(absolute.encode()).hexdigest()[:12]}.npz"


class _Bar:
    """A tqdm bar fed by the database's ``progress(done, total, what)`` callback."""

    def __init__(self, enabled: bool | None):
        self.enabled = enabled
        self.bar = None

    def __call__(self, done: int, total: int, what: str) -> None:
        if self.bar is None:
            from tqdm import tqdm

            disable = None if self.enabled is None else not self.enabled
            self.bar = tqdm(total=total, unit="take", desc="db", file=sys.stderr, disable=disable,
                            dynamic_ncols=True, leave=False)
        self.bar.set_postfix_str(Path(what).name, refresh=False)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _open(args, cache_path: Path | None, *, rebuild: bool = False, k: int | None = None,
          progress: bool | None = None, write_errors: str = "warn") -> tuple[Database, Path]:
    """Resolve the data directory and open the database through the cache. Raises DataDirError,
    DatabaseError, OSError."""
    data = resolve_data_dir(getattr(args, "data", None))
    if not data.exists:
        raise DataDirError(f"no data directory: {data.describe()}")
    path = Path(cache_path) if cache_path else default_cache_path(data.path)
    bar = _Bar(progress)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CacheWarning)
        try:
            db = open_database(data.path, path, annotation_dir=args.annotations, progress=bar,
                               rebuild=rebuild, k=k, write_errors=write_errors)
        finally:
            bar.close()
    for w in caught:
        if issubclass(w.category, CacheWarning):
            print(f"vrfighter db: warning: {w.message}", file=sys.stderr)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return db, path


def summary(db: Database) -> dict:
    """``db build --json``: the info object plus the cache, its status, takes and skips."""
    out = db.info()
    out.update({"cache": db.cache, "status": db.cache_status, "rebuilt_takes": db.rebuilt_takes,
                "takes": len(db.take_data), "skeletons": len({a.signature for a in db.actors}),
                "skipped": [{"take": rel, "reason": reason} for rel, reason in db.skipped]})
    return out


def run_build(args) -> int:
    """``vrfighter db build``."""
    try:
        db, path = _open(args, args.out, rebuild=args.rebuild, k=args.clusters,
                         progress=not (args.no_progress or args.json), write_errors="raise")
    except (DataDirError, DatabaseError, OSError, ValueError) as err:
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
        db, path = _open(args, args.db)
    except (DataDirError, DatabaseError, OSError, ValueError) as err:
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


# ----------------------------------------------------------------------------- report

def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "actor"


def hit_pose(db: Database, clip) -> np.ndarray:
    """The clip's hit pose (the actor's canonical points), start root frame, ``(P, 3)``."""
    actor = db.actors[clip.actor]
    world, _, _ = cloud(actor.layout, clip.mi.frames(slice(clip.hit_index, clip.hit_index + 1)))
    return (world[0] - clip.origin) @ clip.axes


def _box_outline(lo, hi, a: int, b: int):
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    xs = [lo[a], hi[a], hi[a], lo[a], lo[a]]
    ys = [lo[b], lo[b], hi[b], hi[b], lo[b]]
    return xs, ys


def plot_actor(db: Database, actor_index: int, path: Path) -> Path:
    """One actor's hit trajectories and boxes: top view (X left, Z forward) and side view (Z, Y)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from matplotlib.collections import LineCollection

    actor = db.actors[actor_index]
    clips = db.clips_of(actor=actor_index)
    fig, (top, side) = plt.subplots(1, 2, figsize=(12, 5.6))
    flip = np.array([-1.0, 1.0, 1.0])  # top view from above, facing up the page: the actor's left on the left
    for kind in KINDS:
        group = [c for c in clips if c.kind == kind]
        if not group:
            continue
        colour = KIND_COLOURS[kind]
        tracks = [c.trajectory * flip for c in group]
        boxes = [np.stack(_box_outline(c.box[0] * flip, c.box[1] * flip, 0, 2), axis=1) for c in group]
        top.add_collection(LineCollection([t[:, [0, 2]] for t in tracks], colors=colour, linewidths=1.0,
                                          alpha=0.8))
        top.add_collection(LineCollection(boxes, colors=colour, linewidths=0.6, linestyles=":", alpha=0.7))
        side.add_collection(LineCollection([t[:, [2, 1]] for t in tracks], colors=colour, linewidths=1.0,
                                           alpha=0.8))
        side.add_collection(LineCollection([np.stack(_box_outline(c.box[0], c.box[1], 2, 1), axis=1)
                                            for c in group], colors=colour, linewidths=0.6, linestyles=":",
                                           alpha=0.7))
        hits = np.array([c.hit_position * flip for c in group])
        top.plot(hits[:, 0], hits[:, 2], "o", color=colour, ms=4)
        side.plot(hits[:, 2], hits[:, 1], "o", color=colour, ms=4)
    for ax in (top, side):
        ax.autoscale_view()
    height = actor.height_m
    top.plot([0], [0], "k^", ms=9)
    side.plot([0, 0], [0, height], "k-", lw=3, alpha=0.3)
    side.axhline(0, color="k", lw=0.8)
    top.set_xlabel("-X (m): actor's left <- | -> actor's right")
    top.set_ylabel("Z forward (m)")
    top.set_title("top view (start root frame, actor at the triangle facing up)")
    side.set_xlabel("Z forward (m)")
    side.set_ylabel("Y up (m)")
    side.set_title("side view")
    for ax in (top, side):
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, lw=0.3)
    handles = [Line2D([], [], color=KIND_COLOURS[k], label=f"{k} ({sum(c.kind == k for c in clips)})")
               for k in KINDS]
    handles.append(Line2D([], [], color="k", ls=":", label="bounding box"))
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=8)
    fig.suptitle(f"{actor.name}: {len(clips)} clips, height {height:.2f} m, leg {actor.morphology.leg:.3f} m "
                 f"- hit-point trajectories (dots: hit frame)")
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.17, top=0.86, wspace=0.18)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_contact_sheet(db: Database, clips, path: Path, page: int, pages: int) -> Path:
    """Stick figures of the hit pose of each of ``clips``, each seen from the side of its strike
    (screen x = the horizontal direction from the pelvis to the hit point, so a full extension
    shows at its full length), the hitting limb in its kind's colour. One axes, the figures laid
    out on a grid in metres (fast to draw)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    index = {p: i for i, p in enumerate(POSE_POINTS)}
    bones = np.array([[index[a], index[b]] for a, b in BONES])
    cell_w, cell_h = 2.3, 2.5  # metres per cell: -0.9 .. 1.4 around the pelvis, floor .. 2.5
    rows = max(1, math.ceil(len(clips) / SHEET_COLUMNS))
    fig = plt.figure(figsize=(SHEET_COLUMNS * 1.6, rows * 1.75 + 0.4))
    ax = fig.add_axes((0.005, 0.005, 0.99, 1 - 0.4 / (rows * 1.75 + 0.4) - 0.005))
    ax.axis("off")
    grey, bright, colours, dots = [], [], [], []
    for n, c in enumerate(clips):
        ox, oy = (n % SHEET_COLUMNS) * cell_w + 0.9, (rows - 1 - n // SHEET_COLUMNS) * cell_h
        pose = hit_pose(db, c)
        d = pose[index[c.hit_point]] - pose[index["pelvis"]]
        d[1] = 0.0
        d = d / np.linalg.norm(d) if np.linalg.norm(d) > 0.05 else np.array([0.0, 0.0, 1.0])
        screen = np.stack([(pose - pose[index["pelvis"]] * [1, 0, 1]) @ d + ox, pose[:, 1] + oy], axis=1)
        side, limb = c.kind.split("_")
        hitting = {f"{side}_{p}" for p in (("shoulder", "elbow", "wrist", "hand") if limb == "punch"
                                          else ("hip", "knee", "ankle", "toe"))}
        on = np.array([a in hitting and b in hitting for a, b in BONES])
        grey += list(screen[bones[~on]])
        grey.append(np.array([[ox - 0.8, oy], [ox + 1.25, oy]]))
        bright += list(screen[bones[on]])
        colours += [KIND_COLOURS[c.kind]] * int(on.sum())
        dots.append((screen[index[c.hit_point]], KIND_COLOURS[c.kind]))
        ax.text(ox + 0.2, oy + cell_h - 0.08, f"{c.name.split(':')[0]}\n{c.kind} {c.hit_time:.2f}s ({c.source})",
                ha="center", va="top", fontsize=6.5)
    ax.add_collection(LineCollection(grey, colors="0.4", linewidths=1.1))
    ax.add_collection(LineCollection(bright, colors=colours, linewidths=2.2))
    if dots:
        ax.scatter([d[0][0] for d in dots], [d[0][1] for d in dots], c=[d[1] for d in dots], s=12, zorder=3)
    ax.set_xlim(0, SHEET_COLUMNS * cell_w)
    ax.set_ylim(-0.05, rows * cell_h)
    ax.set_aspect("equal")
    fig.suptitle(f"hit poses, page {page}/{pages}: each seen from the side of its strike, hitting limb "
                 "in colour", fontsize=10)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def write_report(db: Database, out: Path) -> list[Path]:
    """Every PNG of the report into ``out`` (created); returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    files = [plot_actor(db, i, out / f"trajectories_{_safe(a.name)}.png") for i, a in enumerate(db.actors)]
    clips = db.clips
    pages = max(1, math.ceil(len(clips) / POSES_PER_SHEET))
    for p in range(pages):
        chunk = clips[p * POSES_PER_SHEET:(p + 1) * POSES_PER_SHEET]
        files.append(plot_contact_sheet(db, chunk, out / f"hit_poses_{p + 1}.png", p + 1, pages))
    return files


def run_report(args) -> int:
    """``vrfighter db report``."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return _error("db report needs matplotlib (pip install matplotlib)")
    try:
        db, _ = _open(args, args.db)
        files = write_report(db, Path(args.out))
    except (DataDirError, DatabaseError, OSError, ValueError) as err:
        return _error(str(err))
    for f in files:
        print(f)
    return 0
