"""Generalized off-axis perspective projection: one eye, one physical screen (Kooima 2008).

A tracked viewer looks at a fixed physical screen. For each eye/screen pair the image must be
the central projection through the eye onto the screen's plane, mapped to the screen's pixels.
:func:`off_axis` returns the two matrices that do this; call it once per eye per screen per
frame (stereo: once with each eye; mono: once with the centre eye). The screen corners stay
fixed, so there is no toe-in and no parallel-axis error.

Matrix conventions (stable API, the renderer relies on them)
-------------------------------------------------------------
- **Column vectors**: ``p_clip = projection @ view @ [x, y, z, 1]`` with ``[x, y, z]`` in the
  **room frame** (metres, Y up, Z out of the main wall; see ``architecture.md``). A scene object
  with its own model matrix ``M`` (model to room) is drawn with ``projection @ view @ M``.
- **OpenGL clip space**: after division by ``w``, x, y and z of visible points lie in
  ``[-1, 1]``; the screen's lower-left corner goes to NDC ``(-1, -1)``, lower-right to
  ``(+1, -1)``, upper-left to ``(-1, +1)``, upper-right to ``(+1, +1)``; ``z = -1`` at the near
  plane and ``+1`` at the far plane (both planes parallel to the screen).
- **View space** is right-handed, eye at the origin, X along the screen's bottom edge (to the
  right), Y up the screen, Z out of the screen towards the viewer; the eye looks along -Z.
  ``view`` is a rigid motion (rotation + translation), so lighting in view space is undistorted.
- **Arrays** are row-major numpy ``float64`` ``(4, 4)``: ``m[row, col]``. OpenGL and GLSL are
  column-major, so upload the transpose: ``prog['mvp'].write((P @ V).T.astype('f4').tobytes())``
  (or ``glUniformMatrix4fv(..., transpose=GL_TRUE, ...)``).

The maths (``rendering.md`` section 5)
--------------------------------------
Screen corners ``pa`` (lower-left), ``pb`` (lower-right), ``pc`` (upper-left), eye ``pe``:
``vr = (pb-pa)/|pb-pa|``, ``vn = vr x (pc-pa)`` normalised (out of the screen),
``vu = vn x vr`` (up, orthogonal to ``vr`` even if the measured corners are a hair off square).
``d = -(vn . (pa-pe))`` is the eye-to-plane distance; it must be positive (eye in front).
``view = [R | -R pe]`` with rows of ``R`` = ``vr, vu, vn``.
For a rectangular screen the projection is exactly Kooima's ``glFrustum(l, r, b, t, n, f)`` with
``l = (vr.va) n/d``, ``r = (vr.vb) n/d``, ``b = (vu.va) n/d``, ``t = (vu.vc) n/d``.
We build the x/y rows from the ray-plane intersection instead, which equals that frustum for a
rectangle and still sends all four corners of a slightly sheared (parallelogram) screen exactly to
the NDC corners: a point at view position ``(x, y, z)`` meets the screen plane at
``(x d/w, y d/w)`` with ``w = -z``, and NDC x/y are the affine screen coordinates of that hit point.

Everything here is per frame, so it is written in plain floats (a few microseconds per call).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from vrfighter.geom.vec3 import cross, dot, sub

#: Default clipping planes, metres from the eye (measured perpendicular to the screen).
DEFAULT_NEAR_M = 0.05
DEFAULT_FAR_M = 100.0

Vec3 = Sequence[float]


class ProjectionError(ValueError):
    """No valid projection: the eye is on or behind the screen's plane, or the screen is degenerate.

    The renderer should skip that screen for this frame (a CAVE floor seen from below, say).
    """


class ScreenFrame(NamedTuple):
    """An orthonormal frame on a screen: origin at the lower-left corner, unit axes in the room.

    ``right`` runs along the bottom edge, ``up`` up the screen (orthogonalised), ``normal`` out of
    the displaying side. ``width_m``/``height_m`` are the edge lengths ``|pb-pa|`` and ``|pc-pa|``.
    """

    origin: tuple[float, float, float]
    right: tuple[float, float, float]
    up: tuple[float, float, float]
    normal: tuple[float, float, float]
    width_m: float
    height_m: float


class OffAxis(NamedTuple):
    """The matrices for one eye and one screen (conventions in the module docstring).

    ``view``: room -> view space (4, 4). ``projection``: view -> clip space (4, 4).
    ``eye``: the eye position used, room frame (3,). ``distance_m``: eye-to-screen-plane distance.
    ``extents``: ``(l, r, b, t)`` at the near plane, as ``glFrustum`` takes them (exact for a
    rectangular screen). ``near``/``far``: the clipping distances.
    """

    view: np.ndarray
    projection: np.ndarray
    eye: np.ndarray
    distance_m: float
    extents: tuple[float, float, float, float]
    near: float
    far: float

    @property
    def view_projection(self) -> np.ndarray:
        """``projection @ view``: room -> clip space (Kooima's ``P' = P M^T T``)."""
        return self.projection @ self.view


# ---------------------------------------------------------------------------------------------
# checked inputs

def _unit(a, what: str):
    n = math.sqrt(dot(a, a))
    if not n > 1e-12 or not math.isfinite(n):
        raise ProjectionError(f"degenerate screen: {what} has zero length")
    return (a[0] / n, a[1] / n, a[2] / n), n


def _vec3(p, what: str) -> tuple[float, float, float]:
    if isinstance(p, np.ndarray):
        p = p.tolist()
    try:
        x, y, z = p
        x, y, z = float(x), float(y), float(z)
    except (TypeError, ValueError):
        raise ProjectionError(f"{what}: expected three numbers, got {p!r}") from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ProjectionError(f"{what}: values must be finite, got {p!r}")
    return (x, y, z)


# ---------------------------------------------------------------------------------------------
# public API

def frustum(left: float, right: float, bottom: float, top: float, near: float, far: float) -> np.ndarray:
    """``glFrustum``: the (4, 4) perspective matrix for extents at the near plane (row-major)."""
    if not (right != left and top != bottom and 0.0 < near < far):
        raise ProjectionError(f"frustum: need left != right, bottom != top and 0 < near < far, "
                              f"got {(left, right, bottom, top, near, far)}")
    rl, tb, fn = right - left, top - bottom, far - near
    return np.array([
        [2.0 * near / rl, 0.0, (right + left) / rl, 0.0],
        [0.0, 2.0 * near / tb, (top + bottom) / tb, 0.0],
        [0.0, 0.0, -(far + near) / fn, -2.0 * far * near / fn],
        [0.0, 0.0, -1.0, 0.0],
    ])


def screen_frame(lower_left: Vec3, lower_right: Vec3, upper_left: Vec3) -> ScreenFrame:
    """The screen's orthonormal frame from three corners in the room frame (metres)."""
    pa = _vec3(lower_left, "lower_left")
    pb = _vec3(lower_right, "lower_right")
    pc = _vec3(upper_left, "upper_left")
    vr, width = _unit(sub(pb, pa), "the bottom edge (lower_right - lower_left)")
    up_edge = sub(pc, pa)
    height = math.sqrt(dot(up_edge, up_edge))
    vn, _ = _unit(cross(vr, up_edge), "the screen normal (corners collinear)")
    vu = cross(vn, vr)
    return ScreenFrame(pa, vr, vu, vn, width, height)


def eye_distance(lower_left: Vec3, lower_right: Vec3, upper_left: Vec3, eye: Vec3) -> float:
    """Signed distance of ``eye`` from the screen plane, metres; positive in front of the screen."""
    f = screen_frame(lower_left, lower_right, upper_left)
    return dot(f.normal, sub(_vec3(eye, "eye"), f.origin))


def off_axis(lower_left: Vec3, lower_right: Vec3, upper_left: Vec3, eye: Vec3,
             near: float = DEFAULT_NEAR_M, far: float = DEFAULT_FAR_M) -> OffAxis:
    """View and projection matrices for ``eye`` looking at the screen with these corners.

    Corners and eye in the room frame, metres; ``near``/``far`` in metres from the eye along the
    screen normal. Raises :class:`ProjectionError` if the eye is not in front of the screen.
    """
    if not (0.0 < near < far and math.isfinite(far)):
        raise ProjectionError(f"clipping planes: need 0 < near < far, got near={near}, far={far}")
    pa = _vec3(lower_left, "lower_left")
    pb = _vec3(lower_right, "lower_right")
    pc = _vec3(upper_left, "upper_left")
    f = screen_frame(pa, pb, pc)
    pe = _vec3(eye, "eye")
    vr, vu, vn = f.right, f.up, f.normal
    va = sub(pa, pe)
    d = -dot(vn, va)
    if not d > 1e-9:
        raise ProjectionError(f"the eye {pe} is {'on' if abs(d) <= 1e-9 else 'behind'} the screen plane "
                              f"(distance {d:.6g} m)")
    # screen edges in view coordinates (x along vr, y along vu); the bottom edge has no y part
    e1x = f.width_m
    up_edge = sub(pc, pa)
    e2x, e2y = dot(vr, up_edge), dot(vu, up_edge)
    ax, ay = dot(vr, va), dot(vu, va)          # lower-left corner, view x/y (at depth -d)
    # inverse of [[e1x, e2x], [0, e2y]] maps plane offsets to affine screen coords (alpha, beta)
    i00, i01, i11 = 1.0 / e1x, -e2x / (e1x * e2y), 1.0 / e2y
    # clip_x = 2 d (i00 x + i01 y) + (2 (i00 ax + i01 ay) + 1) z ; clip_y likewise with beta
    cx = 2.0 * (i00 * ax + i01 * ay) + 1.0
    cy = 2.0 * (i11 * ay) + 1.0
    fn = far - near
    projection = np.array([
        [2.0 * d * i00, 2.0 * d * i01, cx, 0.0],
        [0.0, 2.0 * d * i11, cy, 0.0],
        [0.0, 0.0, -(far + near) / fn, -2.0 * far * near / fn],
        [0.0, 0.0, -1.0, 0.0],
    ])
    view = np.array([
        [vr[0], vr[1], vr[2], -dot(vr, pe)],
        [vu[0], vu[1], vu[2], -dot(vu, pe)],
        [vn[0], vn[1], vn[2], -dot(vn, pe)],
        [0.0, 0.0, 0.0, 1.0],
    ])
    vb = sub(pb, pe)
    vc = sub(pc, pe)
    s = near / d
    extents = (ax * s, dot(vr, vb) * s, ay * s, dot(vu, vc) * s)
    return OffAxis(view, projection, np.array(pe), d, extents, float(near), float(far))


def for_screen(screen, eye: Vec3, near: float = DEFAULT_NEAR_M, far: float = DEFAULT_FAR_M) -> OffAxis:
    """:func:`off_axis` for anything with ``lower_left``, ``lower_right``, ``upper_left``
    attributes (a :class:`vrfighter.rig.rigfile.Screen`)."""
    return off_axis(screen.lower_left, screen.lower_right, screen.upper_left, eye, near, far)


def stereo_pair(lower_left: Vec3, lower_right: Vec3, upper_left: Vec3, left_eye: Vec3, right_eye: Vec3,
                near: float = DEFAULT_NEAR_M, far: float = DEFAULT_FAR_M) -> tuple[OffAxis, OffAxis]:
    """``(left, right)``: :func:`off_axis` for each eye on the same screen."""
    return (off_axis(lower_left, lower_right, upper_left, left_eye, near, far),
            off_axis(lower_left, lower_right, upper_left, right_eye, near, far))


def project(matrix: np.ndarray, points) -> np.ndarray:
    """Points ``(..., 3)`` in the room frame -> normalized device coordinates ``(..., 3)``.

    ``matrix`` is a (4, 4) room-to-clip matrix such as :attr:`OffAxis.view_projection`. Points at
    or behind the eye (``w <= 0``) come out as NaN.
    """
    p = np.asarray(points, dtype=np.float64)
    m = np.asarray(matrix, dtype=np.float64)
    clip = p @ m[:, :3].T + m[:, 3]
    w = clip[..., 3:4]
    with np.errstate(divide="ignore", invalid="ignore"):
        ndc = np.where(w > 0.0, clip[..., :3] / np.where(w > 0.0, w, 1.0), np.nan)
    return ndc


def ndc_to_pixels(ndc, width_px: int, height_px: int) -> np.ndarray:
    """NDC x/y ``(..., 2+)`` to pixel coordinates ``(..., 2)``: origin at the screen's lower-left
    corner, x right, y up, pixel centres at half-integers (OpenGL's window coordinates)."""
    ndc = np.asarray(ndc, dtype=np.float64)
    return np.stack([(ndc[..., 0] + 1.0) * 0.5 * width_px, (ndc[..., 1] + 1.0) * 0.5 * height_px], axis=-1)
