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


def _quad(rows: list, p0, p1, p2, p3, c0, c1=None, c2=None, c3=None) -> None:
    """Two triangles ``p0 p1 p2``, ``p0 p2 p3`` with per-corner colours (default all ``c0``)."""
    c1, c2, c3 = c1 or c0, c2 or c0, c3 or c0
    for p, c in ((p0, c0), (p1, c1), (p2, c2), (p0, c0), (p2, c2), (p3, c3)):
        rows.append((*p, *c))


def _shade(colour: Sequence[float], factor: float) -> tuple[float, float, float]:
    return tuple(float(c) * factor for c in colour)


#: The training hall's colours (linear RGB): a wooden floor, a deep red mat with a pale border,
#: plaster walls with a dark wooden wainscot and pilasters.
HALL_FLOOR = (0.30, 0.22, 0.15)
HALL_MAT = (0.45, 0.10, 0.09)
HALL_MAT_BORDER = (0.78, 0.70, 0.52)
HALL_WALL = (0.50, 0.46, 0.40)
HALL_WAINSCOT = (0.24, 0.16, 0.10)
HALL_PILLAR = (0.33, 0.23, 0.15)
#: The plaster above the wainscot is not drawn: it is the clear colour of a scene with the hall
#: (the dim plaster in the distance), which saves shading the upper half of every frame.
HALL_BACKDROP = (0.50 * 0.55 * 0.82, 0.46 * 0.55 * 0.82, 0.40 * 0.55 * 0.82)


def hall_triangles(back_z: float = -4.0, half_width: float = 6.0, front_z: float = 5.0,
                   height: float = 3.4, mat: tuple[float, float, float, float] = (-2.0, 2.0, -3.0, 0.6)
                   ) -> np.ndarray:
    """The training hall behind the wall, as ``TRIANGLES`` vertices (position, colour) float32:
    floor (just below ``y = 0``, so the grid and the shadows draw over it), a mat ``(x0, x1, z0,
    z1)`` with a border, and a back wall at ``z = back_z`` with a wainscot and pilasters.
    Colours darken towards the floor's far end and the wall's top (a cheap light falloff that
    reads as depth on the wall). No side walls: every pixel of the wall view is shaded about
    once (the renderer is fill bound on llvmpipe)."""
    rows: list = []
    x0, x1, z0, z1 = mat
    w, b, f, h = half_width, back_z, front_z, height
    far, near = 0.55, 1.0  # brightness at the back wall, at the front
    def depth(z):
        return far + (near - far) * (z - b) / (f - b)
    # the floor, the mat's border and the mat:
    # one layer, no overlaps (every floor pixel is shaded once: llvmpipe's cost is fill)
    e = 0.12
    def floor_rect(xa, xb, za, zb, colour, y=-0.004):
        if xb - xa > 1e-6 and zb - za > 1e-6:
            ca, cb = _shade(colour, depth(za)), _shade(colour, depth(zb))
            _quad(rows, (xa, y, za), (xa, y, zb), (xb, y, zb), (xb, y, za), ca, cb, cb, ca)
    ox0, ox1, oz0, oz1 = x0 - e, x1 + e, z0 - e, z1 + e
    for xs, xe in ((-w, ox0), (ox1, w)):   # beside the mat
        floor_rect(xs, xe, b, f, HALL_FLOOR)
    floor_rect(ox0, ox1, b, oz0, HALL_FLOOR)  # behind it
    floor_rect(ox0, ox1, oz1, f, HALL_FLOOR)  # in front of it
    floor_rect(ox0, ox1, oz0, z0, HALL_MAT_BORDER)
    floor_rect(ox0, ox1, z1, oz1, HALL_MAT_BORDER)
    floor_rect(ox0, x0, z0, z1, HALL_MAT_BORDER)
    floor_rect(x1, ox1, z0, z1, HALL_MAT_BORDER)
    floor_rect(x0, x1, z0, z1, HALL_MAT)
    # back wall: wainscot to 1 m; the plaster above it is the clear colour (HALL_BACKDROP)
    ws = _shade(HALL_WAINSCOT, far)
    _quad(rows, (-w, 0.0, b), (w, 0.0, b), (w, 1.0, b), (-w, 1.0, b), ws, ws, ws, ws)
    # pilasters on the back wall every 1.5 m
    for x in np.arange(-4.5, 4.51, 2.25):
        c, ct = _shade(HALL_PILLAR, far), _shade(HALL_PILLAR, 0.8 * far)
        _quad(rows, (x - 0.12, 0.0, b + 0.01), (x + 0.12, 0.0, b + 0.01), (x + 0.12, h, b + 0.01),
              (x - 0.12, h, b + 0.01), c, c, ct, ct)
    return np.asarray(rows, dtype=np.float32)


def quad_corners() -> np.ndarray:
    """A unit quad ``(-1..1)^2`` as a 4-vertex ``TRIANGLE_STRIP`` ``(4, 2)`` float32."""
    return np.array([(-1, -1), (1, -1), (-1, 1), (1, 1)], dtype=np.float32)
