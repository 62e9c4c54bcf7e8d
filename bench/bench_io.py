"""Motion-capture I/O and forward kinematics on CMU 135_02 (5,202 frames, 31 joints).

Ours beside the independent `bvhio` reader in the same process:
- ``bvh_parse``: file -> channel values (what ``bvhio.readAsBvh`` delivers);
- ``bvh_read``: file -> :class:`Motion` with rotation matrices (our full reader);
- ``fk``: Motion -> world positions and rotations of every joint; bvhio's FK is its hierarchy's
  ``loadPose`` + ``PositionWorld`` per frame (timed on a prefix, it is slow);
- ``amc_read``: 135_02.amc + 135.asf -> Motion.
"""

from __future__ import annotations

from pathlib import Path

from vrfighter.motion import asf_amc, bvh
from vrfighter.motion.fk import forward_kinematics

from .harness import Figure, median_seconds

TAKE = "cmu-mocap/bvh/135_02.bvh"
AMC = "cmu-mocap/asf_amc/135_02.amc"
ASF = "cmu-mocap/asf_amc/135.asf"


def _parse_channels(path: Path):
    """Our reader up to the channel table (no rotation matrices)."""
    return bvh.parse_bvh_table(bvh.decode_text(path.read_bytes()), str(path))


def run(data_dir: Path, quick: bool = False) -> list[Figure]:
    """Measure and return the figures (frames per second, medians)."""
    path = data_dir / TAKE
    if not path.is_file():
        return [Figure("bvh_read_fps", None, "frames/s", f"{TAKE} not found under {data_dir}")]
    repeats = 3 if quick else 7
    motion = bvh.read_bvh(path)
    frames = motion.n_frames
    figures = [
        Figure("bvh_parse_fps", frames / median_seconds(lambda: _parse_channels(path), repeats),
               "frames/s", f"ours, {TAKE} -> channel table, {frames} frames"),
        Figure("bvh_read_fps", frames / median_seconds(lambda: bvh.read_bvh(path), repeats),
               "frames/s", "ours, file -> Motion with rotation matrices"),
        Figure("fk_fps", frames / median_seconds(lambda: forward_kinematics(motion), repeats),
               "frames/s", f"ours, {motion.skeleton.n_joints} joints incl. end sites, positions + rotations"),
    ]
    theirs = _bvhio_figures(path, frames, repeats, quick)
    figures += theirs
    ours = {f.name: f.value for f in figures}
    for mine, peer in (("bvh_parse_fps", "bvhio_parse_fps"), ("fk_fps", "bvhio_fk_fps")):
        if ours.get(peer):
            figures.append(Figure(f"{mine[:-4]}_vs_bvhio", ours[mine] / ours[peer], "x",
                                  f"{mine} / {peer}, same process"))
    amc, asf = data_dir / AMC, data_dir / ASF
    if amc.is_file() and asf.is_file():
        amc_motion = asf_amc.load_asf_amc(amc, asf)
        figures.append(Figure("amc_read_fps", amc_motion.n_frames / median_seconds(
            lambda: asf_amc.load_asf_amc(amc, asf), max(3, repeats // 2)), "frames/s",
            f"ours, {AMC} + 135.asf -> Motion"))
    return figures


def _bvhio_figures(path: Path, frames: int, repeats: int, quick: bool) -> list[Figure]:
    try:
        import bvhio
    except ImportError:
        return [Figure("bvhio_parse_fps", None, "frames/s", "bvhio not installed (pip install bvhio)")]
    parse = frames / median_seconds(lambda: bvhio.readAsBvh(str(path)), max(3, repeats // 2))
    hierarchy = bvhio.readAsHierarchy(str(path))
    layout = hierarchy.layout()
    n = 60 if quick else 200

    def fk_prefix():
        for frame in range(n):
            hierarchy.loadPose(frame)
            for joint, _, _ in layout:
                joint.PositionWorld

    fk = n / median_seconds(fk_prefix, 3)
    return [
        Figure("bvhio_parse_fps", parse, "frames/s", "bvhio.readAsBvh, same file, same process"),
        Figure("bvhio_fk_fps", fk, "frames/s", f"bvhio loadPose + PositionWorld of every joint, first {n} frames"),
    ]
