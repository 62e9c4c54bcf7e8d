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


def hall_triangles(back_z: float = -4.0, half_width: float = 6.0, front_z: float = 5.0,
                   height: float = 3.4, mat: tuple[float, float, float, float] = (-2.0, 2.0, -3.0, 0.6)
                   ) -> np.ndarray:
    """The training hall behind the wall, as ``TRIANGLES`` vertices (position, colour) float32:
    floor (just below ``y = 0``, so the grid and the shadows draw over it), a mat ``(x0, x1, z0,
    z1)`` with a border, a back wall at ``z = back_z`` and side walls at ``x = +-half_width``, each
    with a wainscot and pilasters. Colours darken with distance and towards the floor's far end
    and the walls' tops (a cheap light falloff that reads as depth on the wall)."""
    rows: list = []
    x0, x1, z0, z1 = mat
    w, b, f, h = half_width, back_z, front_z, height
    far, near = 0.55, 1.0  # brightness at the back wall, at the front
    def depth(z):
        return far + (near - far) * (z - b) / (f - b)
    # floor boards (0.3 m strips along z, alternately lighter), the mat's border and the mat:
    # one layer, no overlaps (every floor pixel is shaded once: llvmpipe's cost is fill)
    e = 0.12
    def floor_rect(xa, xb, za, zb, colour, y=-0.004):
        if xb - xa > 1e-6 and zb - za > 1e-6:
            ca, cb = _shade(colour, depth(za)), _shade(colour, depth(zb))
            _quad(rows, (xa, y, za), (xa, y, zb), (xb, y, zb), (xb, y, za), ca, cb, cb, ca)
    ox0, ox1, oz0, oz1 = x0 - e, x1 + e, z0 - e, z1 + e
    for i, xs in enumerate(np.arange(-w, w - 1e-6, 0.3)):
        xe = min(xs + 0.3, w)
        colour = _shade(HALL_FLOOR, 1.12) if i % 2 else HALL_FLOOR
        if xe <= ox0 or xs >= ox1:
            floor_rect(xs, xe, b, f, colour)
        else:  # the strip passes the mat: in front of it, behind it, and beside it
            floor_rect(xs, xe, b, oz0, colour)
            floor_rect(xs, xe, oz1, f, colour)
            floor_rect(xs, min(xe, ox0), oz0, oz1, colour)
            floor_rect(max(xs, ox1), xe, oz0, oz1, colour)
    floor_rect(ox0, ox1, oz0, z0, HALL_MAT_BORDER)
    floor_rect(ox0, ox1, z1, oz1, HALL_MAT_BORDER)
    floor_rect(ox0, x0, z0, z1, HALL_MAT_BORDER)
    floor_rect(x1, ox1, z0, z1, HALL_MAT_BORDER)
    floor_rect(x0, x1, z0, z1, HALL_MAT)
    # back wall: wainscot to 1 m, plaster above, darker towards the top
    wl, wt = _shade(HALL_WALL, far), _shade(HALL_WALL, 0.75 * far)
    _quad(rows, (-w, 1.0, b), (w, 1.0, b), (w, h, b), (-w, h, b), wl, wl, wt, wt)
    ws = _shade(HALL_WAINSCOT, far)
    _quad(rows, (-w, 0.0, b), (w, 0.0, b), (w, 1.0, b), (-w, 1.0, b), ws, ws, ws, ws)
    # side walls (x = -w facing +x, x = +w facing -x), brighter towards the front
    for sx in (-1.0, 1.0):
        x = sx * w
        pb, pf = _shade(HALL_WALL, 0.9 * far), _shade(HALL_WALL, 0.9 * depth(f))
        pt_b, pt_f = _shade(HALL_WALL, 0.7 * far), _shade(HALL_WALL, 0.7 * depth(f))
        _quad(rows, (x, 1.0, b), (x, 1.0, f), (x, h, f), (x, h, b), pb, pf, pt_f, pt_b)
        sb, sf = _shade(HALL_WAINSCOT, 0.9 * far), _shade(HALL_WAINSCOT, 0.9 * depth(f))
        _quad(rows, (x, 0.0, b), (x, 0.0, f), (x, 1.0, f), (x, 1.0, b), sb, sf, sf, sb)
    # pilasters on the back wall every 1.5 m, and along the side walls every 1.5 m
    for x in np.arange(-w + 0.75, w, 1.5):
        c, ct = _shade(HALL_PILLAR, far), _shade(HALL_PILLAR, 0.8 * far)
        _quad(rows, (x - 0.12, 0.0, b + 0.01), (x + 0.12, 0.0, b + 0.01), (x + 0.12, h, b + 0.01),
              (x - 0.12, h, b + 0.01), c, c, ct, ct)
    for sx in (-1.0, 1.0):
        for z in np.arange(b + 1.5, f, 1.5):
            c = _shade(HALL_PILLAR, depth(z))
            ct = _shade(HALL_PILLAR, 0.8 * depth(z))
            x = sx * (w - 0.01)
            _quad(rows, (x, 0.0, z - 0.12), (x, 0.0, z + 0.12), (x, h, z + 0.12), (x, h, z - 0.12),
                  c, c, ct, ct)
    # a ceiling beam along the top of the back wall
    c = _shade(HALL_PILLAR, 0.7 * far)
    _quad(rows, (-w, h - 0.25, b + 0.02), (w, h - 0.25, b + 0.02), (w, h, b + 0.02), (-w, h, b + 0.02), c)
    return np.asarray(rows, dtype=np.float32)


def quad_corners() -> np.ndarray:
    """A unit quad ``(-1..1)^2`` as a 4-vertex ``TRIANGLE_STRIP`` ``(4, 2)`` float32."""
    return np.array([(-1, -1), (1, -1), (-1, 1), (1, 1)], dtype=np.float32)
