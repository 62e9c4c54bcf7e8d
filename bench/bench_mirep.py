"""The morphology-independent representation and retargeting (issue 3 figures).

- ``pose_decode_us``: one pose of CMU 135_09 decoded onto the library's ``man`` in plain floats
  (:class:`vrfighter.motion.mirep.PoseDecoder`), median; beside it the vectorised clip decoder called on
  a single frame (the baseline a naive per-frame use would get);
- ``clip_decode_fps``: 135_02 (5,202 frames) decoded onto ``man``, positions only, and with
  world/local rotations (what BVH export needs);
- ``feet_us_per_frame``: the cost of the feet correction (retarget with minus without) per frame;
- full runs only: worst contact slide and lowest foot point over every take x every character.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

from vrfighter.calibration.library import CHARACTERS_FILE
from vrfighter.motion.characters import build_skeleton, load_characters
from vrfighter.motion.io import load_motion
from vrfighter.motion.mirep import PoseDecoder, decode, encode, layout_of
from vrfighter.motion.retarget import retarget

from .harness import Figure, median_seconds


def _per_call_us(fn, n: int) -> float:
    times = []
    for _ in range(n):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e6


def run(data_dir: Path, quick: bool = False) -> list[Figure]:
    take = data_dir / "cmu-mocap/bvh/135_02.bvh"
    if not take.is_file():
        return [Figure("pose_decode_us", None, "us", f"{take} not found")]
    library = load_characters(CHARACTERS_FILE)
    layouts = {name: layout_of(build_skeleton(c)) for name, c in library.items()}
    man = layouts["man"]
    motion = load_motion(take)
    clip = encode(motion)
    frames = clip.n_frames

    decoder = PoseDecoder(man)
    row = decoder.row(clip, 1000)
    n_spine, n_neck = clip.spine.shape[1], clip.neck.shape[1]
    pose_us = _per_call_us(lambda: decoder.positions_from_row(row, n_spine, n_neck), 500 if quick else 3000)
    one = clip.frames(slice(1000, 1001))
    naive_us = _per_call_us(lambda: decode(man, one, rotations=False), 50 if quick else 300)
    repeats = 3 if quick else 7
    positions_fps = frames / median_seconds(lambda: decode(man, clip, rotations=False), repeats)
    full_fps = frames / median_seconds(lambda: decode(man, clip), repeats)
    source = layout_of(motion.skeleton)
    with_feet = median_seconds(lambda: retarget(motion, man, source=source), max(3, repeats // 2))
    without = median_seconds(lambda: retarget(motion, man, source=source, feet=False), max(3, repeats // 2))
    figures = [
        Figure("pose_decode_us", pose_us, "us", f"one pose onto 'man' ({man.skeleton.n_joints} joints), plain floats, median"),
        Figure("pose_decode_numpy_us", naive_us, "us", "baseline: the vectorised decoder on one frame"),
        Figure("clip_decode_fps", positions_fps, "frames/s", f"135_02 onto 'man', positions ({frames} frames)"),
        Figure("clip_decode_rot_fps", full_fps, "frames/s", "same, with world and local rotations"),
        Figure("feet_us_per_frame", max(with_feet - without, 0.0) / frames * 1e6, "us",
               "feet correction (contacts, pins, pelvis, leg IK) per frame"),
    ]
    if not quick:
        figures += _feet_sweep(data_dir, layouts)
    return figures


def _feet_sweep(data_dir: Path, layouts: dict) -> list[Figure]:
    takes = sorted(p for p in data_dir.rglob("*") if p.suffix.lower() in (".bvh", ".amc"))
    slide, lowest, contacts = 0.0, 0.0, 0
    for path in takes:
        motion = load_motion(path)
        source = layout_of(motion.skeleton, reference_motion=motion)
        for layout in layouts.values():
            report = retarget(motion, layout, source=source).report
            slide, lowest = max(slide, report.max_slide), min(lowest, report.min_height)
            contacts += report.contacts
    detail = f"{len(takes)} takes x {len(layouts)} characters, {contacts} contacts"
    return [Figure("feet_max_slide_mm", slide * 1000, "mm", f"worst slide within a contact, {detail}"),
            Figure("feet_lowest_mm", lowest * 1000, "mm", f"lowest foot point (floor 0), {detail}")]
