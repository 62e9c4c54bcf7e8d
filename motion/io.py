"""One entry point to read any motion-capture file we support, chosen by extension.

``.bvh`` -> :func:`vrfighter.motion.bvh.read_bvh`; ``.amc`` -> :func:`vrfighter.motion.asf_amc.load_asf_amc` with its
ASF (given, or found beside it); ``.asf`` -> the skeleton alone as a zero-frame motion.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import asf_amc, bvh
from .errors import MotionFormatError
from .limits import check_scale
from .model import Motion

FORMATS = {".bvh": "bvh", ".amc": "asf/amc", ".asf": "asf"}


def motion_format(path: str | Path) -> str:
    """The format name of a file from its extension; MotionFormatError for an unknown one."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise MotionFormatError(f"unknown motion format {suffix or '(no extension)'!r}; "
                                f"expected one of {', '.join(FORMATS)}", str(path))
    return FORMATS[suffix]


def find_asf_for(amc_path: str | Path) -> Path:
    """The ASF skeleton that belongs to an AMC file, looked up beside it.

    Takes the AMC path; returns the ``.asf`` in the same folder whose name is the longest prefix
    of the AMC's name (CMU ``135_02.amc`` -> ``135.asf``; HDM05 ``HDM_bd_kick..._120.amc`` ->
    ``HDM_bd.asf``), or the only ``.asf`` there. Raises MotionFormatError if none fits.
    """
    amc_path = Path(amc_path)
    stem = amc_path.stem.lower()
    candidates = sorted(p for p in amc_path.parent.glob("*") if p.suffix.lower() == ".asf")
    prefixed = [p for p in candidates if stem.startswith(p.stem.lower())]
    if prefixed:
        return max(prefixed, key=lambda p: len(p.stem))
    if len(candidates) == 1:
        return candidates[0]
    raise MotionFormatError("no ASF skeleton found beside the AMC file; pass it with --asf", str(amc_path))


def load_motion(path: str | Path, *, asf: str | Path | None = None,
                scale_to_m: float | None = None) -> Motion:
    """Read a BVH, AMC (with its ASF) or ASF file into a :class:`Motion` (native units).

    ``scale_to_m`` overrides the file's or the detected unit (ValueError unless positive and
    finite). Raises MotionFormatError for
    anything that cannot be read, naming the file and line.
    """
    check_scale(scale_to_m)
    path = Path(path)
    kind = motion_format(path)
    if kind == "bvh":
        return bvh.read_bvh(path, scale_to_m=scale_to_m)
    if kind == "asf":
        skeleton = asf_amc.read_asf(path)
        motion = Motion(skeleton, asf_amc.DEFAULT_FPS, np.zeros((0, skeleton.n_joints, 3, 3)),
                        np.zeros((0, skeleton.n_joints, 3)), source=str(path))
    else:
        motion = asf_amc.load_asf_amc(path, asf if asf is not None else find_asf_for(path))
    if scale_to_m is not None:
        motion.skeleton = motion.skeleton.with_scale(scale_to_m, "given")
    return motion
