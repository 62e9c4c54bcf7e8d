"""What a motion reader may ask of memory, and how deep a hierarchy may nest.

A reader must not need more than :data:`MEMORY_FACTOR` times the size of its input plus
:data:`MEMORY_CONSTANT` bytes. The input's declared sizes (rows, frames, joints) are checked
against that bound before anything is allocated for them, so a small file that declares a huge
motion (a thousand channel-less joints over a thousand one-value rows; an AMC of frame numbers
only) is refused with a :class:`~vrfighter.motion.errors.MotionFormatError` instead of taking
hundreds of megabytes.
"""

from __future__ import annotations

import math

from .errors import MotionFormatError

MEMORY_FACTOR = 50
"""Peak memory of a read, in multiples of the input's size."""
MEMORY_CONSTANT = 8 * 2**20
"""Bytes a read may use on top of ``MEMORY_FACTOR`` times the input's size (small files)."""
BYTES_PER_JOINT_FRAME = 320
"""Peak bytes per joint and frame while a motion is built: the local rotation (72) and
translation (24) the :class:`~vrfighter.motion.model.Motion` keeps, plus the Euler-to-matrix
temporaries (measured: ~270-310 on CMU 135_02 as BVH and AMC)."""
MAX_ABS_VALUE = 1e9
"""Largest magnitude of a number in a motion file (file units or angle units): a kilometre in
millimetres is 1e6, so no capture comes near it, while sums of offsets along a chain or the
rotation maths of larger values could overflow to non-finite positions."""
MAX_HIERARCHY_DEPTH = 128
"""Deepest joint nesting accepted (a human skeleton with fingers is ~15 deep); deeper ones are
refused rather than overflowing the recursion of readers and writers."""


def memory_bound(input_bytes: int) -> int:
    """Bytes a read of an input of ``input_bytes`` bytes may use at its peak."""
    return MEMORY_FACTOR * max(0, int(input_bytes)) + MEMORY_CONSTANT


def check_scale(scale_to_m: float | None) -> None:
    """ValueError unless ``scale_to_m`` (metres per file unit, given by a caller) is None or a
    positive finite number (a scale of -1 made a skeleton -30 m tall, 0 made it 0 m)."""
    if scale_to_m is None:
        return
    if isinstance(scale_to_m, bool) or not isinstance(scale_to_m, (int, float)) \
            or not (math.isfinite(scale_to_m) and scale_to_m > 0):
        raise ValueError(f"scale_to_m must be a positive number of metres per file unit, got {scale_to_m!r}")


def check_motion_size(n_frames: int, n_joints: int, n_values: int, input_bytes: int,
                      file: str | None, line: int | None = None) -> None:
    """Refuse a motion of ``n_frames`` frames of ``n_joints`` joints (``n_values`` channel values
    per frame) that would need more than :func:`memory_bound` of ``input_bytes`` to build.

    Raises :class:`MotionFormatError` naming the file (and ``line``) with the figures.
    """
    need = n_frames * (n_joints * BYTES_PER_JOINT_FRAME + 8 * n_values)
    allowed = memory_bound(input_bytes)
    if need > allowed:
        raise MotionFormatError(
            f"{n_frames} frames of {n_joints} joints would need about {need / 2**20:.0f} MB of memory "
            f"to read from {input_bytes / 1024:.0f} KB of input, more than the reader allows "
            f"({MEMORY_FACTOR}x the input + {MEMORY_CONSTANT // 2**20} MB): most of the frames or "
            f"joints carry no values; is the file cut or generated?", file, line)
