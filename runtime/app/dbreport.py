"""The pictures of ``vrfighter db report``: checking the database's segmentation by eye.

Per actor the hit trajectories and their bounding boxes in the clips' start root frames (top and
side views), and contact sheets of every clip's hit pose as stick figures. matplotlib (Agg) PNGs;
matplotlib is imported when a picture is drawn, so importing this module is cheap.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from vrfighter.geom.atomic import write_atomic
from vrfighter.motion.clustering import POSE_POINTS, cloud
from vrfighter.motion.database import Database
from vrfighter.motion.strikes import KINDS

KIND_COLOURS = {"left_punch": "#1f77b4", "right_punch": "#d62728", "left_kick": "#2ca02c",
                "right_kick": "#ff7f0e"}
POSES_PER_SHEET = 60
SHEET_COLUMNS = 10
BONES = (("pelvis", "spine_base"), ("spine_base", "chest"), ("chest", "neck_base"), ("neck_base", "head"),
         *((a.format(s), b.format(s)) for s in ("left", "right") for a, b in (
             ("chest", "{}_shoulder"), ("{}_shoulder", "{}_elbow"), ("{}_elbow", "{}_wrist"),
             ("{}_wrist", "{}_hand"), ("pelvis", "{}_hip"), ("{}_hip", "{}_knee"), ("{}_knee", "{}_ankle"),
             ("{}_ankle", "{}_toe"))))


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
    write_atomic(path, lambda fh: fig.savefig(fh, dpi=90, format="png"), binary=True)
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
    write_atomic(path, lambda fh: fig.savefig(fh, dpi=80, format="png"), binary=True)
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
