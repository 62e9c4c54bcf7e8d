"""Geometry made once on the CPU and uploaded once: the capsule mesh, the floor grid, outlines.

All arrays are float32/int32, ready for ``ctx.buffer(array.tobytes())``.
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence

import numpy as np

#: Floats per vertex of :func:`box_mesh`: a corner of the cube [-1, 1]^3.
BOX_VERTEX_FORMAT = "3f"
#: Floats per vertex of the line meshes: position (3) and colour (3).
LINE_VERTEX_FORMAT = "3f 3f"


def box_mesh() -> tuple[np.ndarray, np.ndarray]:
    """The cube ``[-1, 1]^3`` that the shader stretches around each capsule (``shaders.MESH``).

    Returns ``(corners (8, 3) float32, indices (36,) int32)``, triangles counter-clockwise seen
    from outside (the scene culls the front faces and ray-casts from the back ones)."""
    corners = np.array([(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float32)
    # corner index = 4 * (x > 0) + 2 * (y > 0) + (z > 0); each face as two CCW triangles
    faces = ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3))
    indices = []
    for a, b, c, d in faces:
        indices += (a, b, c, a, c, d)
    return corners, np.asarray(indices, dtype=np.int32)


def grid_lines(half_width: float = 4.0, depth_range: tuple[float, float] = (-6.0, 4.0),
               spacing: float = 0.5, colour: Sequence[float] = (0.36, 0.38, 0.43),
               axis_colour: Sequence[float] = (0.50, 0.52, 0.58)) -> np.ndarray:
    """Floor grid on ``y = 0``: lines every ``spacing`` metres, ``x`` in ``[-half_width,
    half_width]``, ``z`` in ``depth_range``; the lines through the origin drawn brighter.

    Returns ``(2 * lines, 6)`` float32 vertices (position, colour) for ``LINES``.
    """
    z0, z1 = depth_range
    rows = []
    for x in np.arange(-half_width, half_width + 1e-9, spacing):
        c = axis_colour if abs(x) < 1e-9 else colour
        rows += [(x, 0.0, z0, *c), (x, 0.0, z1, *c)]
    for z in np.arange(math.ceil(z0 / spacing) * spacing, z1 + 1e-9, spacing):
        c = axis_colour if abs(z) < 1e-9 else colour
        rows += [(-half_width, 0.0, z, *c), (half_width, 0.0, z, *c)]
    return np.asarray(rows, dtype=np.float32)


def outline_lines(screens: Iterable, colour: Sequence[float] = (0.25, 0.75, 0.95)) -> np.ndarray:
    """The four edges of every screen (objects with ``lower_left``, ``lower_right``,
    ``upper_left`` in the room frame) as ``LINES`` vertices ``(8 * screens, 6)`` float32."""
    rows = []
    for screen in screens:
        pa = np.asarray(screen.lower_left, dtype=np.float64)
        pb = np.asarray(screen.lower_right, dtype=np.float64)
        pc = np.asarray(screen.upper_left, dtype=np.float64)
        pd = pb + pc - pa
        for p, q in ((pa, pb), (pb, pd), (pd, pc), (pc, pa)):
            rows += [(*p, *colour), (*q, *colour)]
    return np.asarray(rows, dtype=np.float32).reshape(-1, 6)


def bone_segments(parents: np.ndarray) -> np.ndarray:
    """``(B, 2)`` int pairs ``(parent, child)`` for every joint that has a parent."""
    parents = np.asarray(parents, dtype=np.int64)
    children = np.flatnonzero(parents >= 0)
    return np.stack([parents[children], children], axis=1)
