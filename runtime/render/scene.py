"""The scene: a training hall (wooden floor, a mat, walls; the floor grid over it), the fighter as
a shaded jointed mannequin (:mod:`.body`) with a soft floor shadow, the rig's screens, and
(operator views only) the user's head, the strike target and the HUD.

GPU resources (programs, the round-cone box mesh, instance buffers, the hall, the grid) are made once in
:class:`Scene`; a frame calls :meth:`Scene.update` once (instance data for this frame's poses) and
:meth:`Scene.draw` once per eye (uniforms, then draw calls into the bound framebuffer/viewport).
Clearing and framebuffer choice belong to the presenter.
"""

from __future__ import annotations

import logging
import zlib
from dataclasses import dataclass
from typing import Sequence

import moderngl
import numpy as np

from . import body, meshes, shaders
from .hud import Hud, HudState
from .views import View

log = logging.getLogger("vrfighter.render")

#: Clear colour (linear RGB in [0, 1]): a dark blue-grey that no scene colour shares.
BACKGROUND = (0.055, 0.06, 0.075)
#: The user's head in operator views (blue) and the strike target (white).
HEAD_COLOUR = (0.15, 0.35, 0.95)
TARGET_COLOUR = (0.95, 0.95, 0.95)
HEAD_RADIUS_M = 0.085
TARGET_RADIUS_M = 0.035
#: Key light direction (towards the light), room frame: above, front left of the fighter.
LIGHT_DIRECTION = (0.35, 0.85, 0.40)
#: Fill light (towards the light): lower, from the other side, weaker (in the shader).
FILL_DIRECTION = (-0.70, 0.25, 0.55)
#: The floor shadows' light (towards the light): a high, nearly vertical hall light.
SHADOW_DIRECTION = (0.12, 1.0, 0.10)

#: Fighter colours for ``--character`` names outside the character library (which gives its
#: own colours). Saturated, far from the background, the grey grid and the cyan outlines.
CHARACTER_COLOURS: dict[str, tuple[float, float, float]] = {
    "default": (0.92, 0.42, 0.12),   # orange
    "red": (0.88, 0.12, 0.16),
    "green": (0.20, 0.78, 0.28),
    "purple": (0.62, 0.25, 0.85),
    "pink": (0.93, 0.38, 0.62),
    "white": (0.90, 0.88, 0.84),
}
_PALETTE = tuple(CHARACTER_COLOURS.values())

_INSTANCE_FORMAT = "3f 3f 2f 3f/i"
_INSTANCE_FLOATS = 11
_SHADOW_FORMAT = "4f 3f/i"
_SHADOW_FLOATS = 7
_INSTANCE_ATTRIBUTES = ("in_a", "in_b", "in_radius", "in_colour")


def character_colour(name: str | None) -> tuple[float, float, float]:
    """The fighter colour of a character: a palette name (``"red"``), else a stable pick from
    the palette by the name's CRC (the same character always gets the same colour)."""
    if not name:
        return CHARACTER_COLOURS["default"]
    key = name.strip().lower()
    if key in CHARACTER_COLOURS:
        return CHARACTER_COLOURS[key]
    return _PALETTE[zlib.crc32(key.encode("utf-8")) % len(_PALETTE)]


@dataclass
class FighterPose:
    """One character's pose this frame: joint positions ``(J, 3)`` in the room frame (metres),
    the skeleton's ``parents`` ``(J,)`` (-1 for the root), a colour, and the radii of the
    stick figure drawn for a skeleton whose body plan :mod:`.body` cannot read. ``head_forward``:
    the direction the face looks (room frame; default: the body's facing)."""

    positions: np.ndarray
    parents: np.ndarray
    colour: tuple[float, float, float] = CHARACTER_COLOURS["default"]
    bone_radius: float = 0.035
    joint_radius: float = 0.045
    head_forward: np.ndarray | None = None


@dataclass
class SceneState:
    """Everything drawn in one frame. ``head`` and ``target`` (room frame, metres) and ``hud``
    appear in operator views only."""

    fighters: Sequence[FighterPose] = ()
    head: np.ndarray | None = None
    target: np.ndarray | None = None
    hud: HudState | None = None


def stick_instances(fighter: FighterPose) -> tuple[np.ndarray, np.ndarray]:
    """Instance rows ``(a, b, ra, rb, colour)`` float32 of the stick figure: the bones ``(B, 11)``
    and the joints ``(J', 11)``. Zero-length bones (End Sites on their joint, CMU's zero offsets)
    are dropped, and so are the spheres of joints sitting on their parent."""
    p = np.asarray(fighter.positions, dtype=np.float32).reshape(-1, 3)
    pairs = meshes.bone_segments(fighter.parents)
    a, b = p[pairs[:, 0]], p[pairs[:, 1]]
    keep = np.linalg.norm(b - a, axis=1) > 1e-4
    colour = np.asarray(fighter.colour, dtype=np.float32)
    bones = np.empty((int(keep.sum()), _INSTANCE_FLOATS), dtype=np.float32)
    bones[:, 0:3], bones[:, 3:6], bones[:, 6:8] = a[keep], b[keep], fighter.bone_radius
    bones[:, 8:11] = colour
    own = np.ones(len(p), dtype=bool)
    own[pairs[~keep, 1]] = False
    joints = np.empty((int(own.sum()), _INSTANCE_FLOATS), dtype=np.float32)
    joints[:, 0:3] = joints[:, 3:6] = p[own]
    joints[:, 6:8], joints[:, 8:11] = fighter.joint_radius, colour
    return bones, joints


def fighter_instances(fighter: FighterPose, layout: body.BodyLayout | None = None) -> np.ndarray:
    """Instance rows ``(a, b, ra, rb, colour)`` float32 ``(N, 11)`` of one fighter: the
    mannequin of :mod:`.body` when ``layout`` (the skeleton's body plan) is given, else the stick
    figure."""
    return fighter_rows(fighter, layout)[0]


def fighter_rows(fighter: FighterPose, layout: body.BodyLayout | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``(rows (N, 11), casts (N,) bool)``: :func:`fighter_instances` and which rows cast a
    floor shadow."""
    if layout is None:
        rows = np.concatenate(stick_instances(fighter))
        return rows, np.ones(len(rows), dtype=bool)
    a, b, ra, rb, kind, casts = body.body_primitives(layout, fighter.positions, fighter.head_forward)
    rows = np.empty((len(a), _INSTANCE_FLOATS), dtype=np.float32)
    rows[:, 0:3], rows[:, 3:6] = a, b
    # a round cone needs |ra - rb| < |b - a|; else it is drawn as the larger sphere
    length = np.linalg.norm(b - a, axis=1)
    bad = np.abs(ra - rb) >= 0.98 * length
    rows[bad, 0:3] = np.where((ra >= rb)[bad, None], a[bad], b[bad])
    rows[bad, 3:6] = rows[bad, 0:3]
    rows[:, 6], rows[:, 7] = np.where(bad, np.maximum(ra, rb), ra), np.where(bad, np.maximum(ra, rb), rb)
    rows[:, 8:11] = body.kind_colours(fighter.colour)[kind]
    return rows, casts


def shadow_instances(rows: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
    """Floor shadow quads ``(N, 7)`` float32 of body instance rows: each part's ends projected
    along :data:`SHADOW_DIRECTION` onto the floor (x, z), an outer radius growing with the
    height (a higher part casts a wider, softer shadow) and a strength fading with it."""
    s = np.asarray(SHADOW_DIRECTION, dtype=np.float32)
    s = s / s[1]
    a, b = rows[:, 0:3], rows[:, 3:6]
    ha, hb = np.maximum(a[:, 1], 0.0), np.maximum(b[:, 1], 0.0)
    out = np.empty((len(rows), _SHADOW_FLOATS), dtype=np.float32)
    out[:, 0], out[:, 1] = a[:, 0] - s[0] * ha, a[:, 2] - s[2] * ha
    out[:, 2], out[:, 3] = b[:, 0] - s[0] * hb, b[:, 2] - s[2] * hb
    out[:, 4] = 1.3 * rows[:, 6] + 0.03 + 0.15 * np.minimum(ha, 0.8)
    out[:, 5] = 1.3 * rows[:, 7] + 0.03 + 0.15 * np.minimum(hb, 0.8)
    out[:, 6] = 0.30 * np.exp(-0.5 * (ha + hb) / 0.6)
    return out


def _matrix_bytes(m: np.ndarray) -> bytes:
    # numpy is row-major, GLSL column-major
    return np.ascontiguousarray(np.asarray(m, dtype=np.float32).T).tobytes()


_IDENTITY3 = _matrix_bytes(np.eye(3))


class _Instances:
    """An instance buffer and its VAO over a mesh, grown (orphaned) only when full."""

    def __init__(self, ctx, program, mesh_vbo, mesh_ibo, capacity: int, *,
                 mesh=(meshes.BOX_VERTEX_FORMAT, "in_corner"),
                 layout=(_INSTANCE_FORMAT, *_INSTANCE_ATTRIBUTES), floats: int = _INSTANCE_FLOATS,
                 mode=moderngl.TRIANGLES):
        self.capacity = capacity
        self.floats = floats
        self.mode = mode
        self.buffer = ctx.buffer(reserve=capacity * floats * 4, dynamic=True)
        self.vao = ctx.vertex_array(program, [(mesh_vbo, *mesh), (self.buffer, *layout)],
                                    index_buffer=mesh_ibo, index_element_size=4)
        self.count = 0

    def write(self, rows: np.ndarray) -> None:
        if len(rows) > self.capacity:
            self.capacity = max(len(rows), 2 * self.capacity)
            self.buffer.orphan(self.capacity * self.floats * 4)
        if len(rows):
            self.buffer.write(np.ascontiguousarray(rows, dtype=np.float32).tobytes())
        self.count = len(rows)

    def draw(self) -> None:
        if self.count:
            self.vao.render(self.mode, instances=self.count)

    def release(self) -> None:
        self.vao.release()
        self.buffer.release()


class Scene:
    """The rig's virtual room on one GL context.

    ``screens``: the rig's screens (``lower_left``/``lower_right``/``upper_left``), outlined in
    operator views. ``grid``: draw the room (the training hall, the fighters' soft floor shadows and,
    in operator views, the metric floor grid); without it the fighters float on the background
    colour (pixel tests).
    ``hud``: make the HUD (needs Pillow), its text ``hud_scale`` times the normal size (for
    supersampled stills).
    """

    def __init__(self, ctx: moderngl.Context, screens: Sequence = (), *,
                 background: Sequence[float] = BACKGROUND, grid: bool = True, hud: bool = True,
                 hud_scale: int = 1, capacity: int = 256):
        self.ctx = ctx
        if grid and tuple(background) == tuple(BACKGROUND):
            background = meshes.HALL_BACKDROP  # the hall's plaster wall is the clear colour
        self.background = tuple(float(c) for c in background)
        self.show_grid = grid
        self.mesh_program = ctx.program(vertex_shader=shaders.MESH_VERTEX,
                                        fragment_shader=shaders.MESH_FRAGMENT)
        self.line_program = ctx.program(vertex_shader=shaders.LINES_VERTEX,
                                        fragment_shader=shaders.LINES_FRAGMENT)
        self.shadow_program = ctx.program(vertex_shader=shaders.SHADOW_VERTEX,
                                          fragment_shader=shaders.SHADOW_FRAGMENT)
        corners, indices = meshes.box_mesh()
        self._mesh_vbo = ctx.buffer(corners.tobytes())
        self._mesh_ibo = ctx.buffer(indices.tobytes())
        self.body = _Instances(ctx, self.mesh_program, self._mesh_vbo, self._mesh_ibo, capacity)
        self.markers = _Instances(ctx, self.mesh_program, self._mesh_vbo, self._mesh_ibo, 4)
        self._quad_vbo = ctx.buffer(meshes.quad_corners().tobytes())
        self.shadows = _Instances(ctx, self.shadow_program, self._quad_vbo, None, capacity,
                                  mesh=("2f", "in_corner"), layout=(_SHADOW_FORMAT + "", "in_ends", "in_shape"),
                                  floats=_SHADOW_FLOATS, mode=moderngl.TRIANGLE_STRIP)
        self._layouts: dict[bytes, body.BodyLayout | None] = {}
        grid_vertices = meshes.grid_lines()
        self._grid_vbo = ctx.buffer(grid_vertices.tobytes())
        self._grid_vao = ctx.vertex_array(self.line_program, [
            (self._grid_vbo, meshes.LINE_VERTEX_FORMAT, "in_position", "in_colour")])
        self._grid_count = len(grid_vertices)
        hall = meshes.hall_triangles()
        self._hall_vbo = ctx.buffer(hall.tobytes())
        self._hall_vao = ctx.vertex_array(self.line_program, [
            (self._hall_vbo, meshes.LINE_VERTEX_FORMAT, "in_position", "in_colour")])
        self._hall_count = len(hall)
        self._outline_vbo = None
        self._outline_vao = None
        self._outline_count = 0
        self.set_screens(screens)
        self.hud = None
        if hud:
            try:
                self.hud = Hud(ctx, font_px=14 * hud_scale, margin=8 * hud_scale)
            except ImportError as err:  # Pillow rasterises the glyphs; without it, no HUD
                log.warning("render: no HUD (%s; pip install Pillow)", err)
        self._show_hud = False
        self._u = {
            "mesh_view_projection": self.mesh_program["u_view_projection"],
            "mesh_view_z": self.mesh_program["u_view_z"], "mesh_depth": self.mesh_program["u_depth"],
            "mesh_inverse": self.mesh_program["u_inverse_view_projection"],
            "mesh_viewport": self.mesh_program["u_viewport"],
            "mesh_eye": self.mesh_program["u_eye"],
            "mesh_colours": self.mesh_program["u_colour_matrix"],
            "line_colours": self.line_program["u_colour_matrix"],
            "line_view_projection": self.line_program["u_view_projection"],
            "shadow_view_projection": self.shadow_program["u_view_projection"],
        }
        self.mesh_program["u_light"].value = tuple(
            np.asarray(LIGHT_DIRECTION) / np.linalg.norm(LIGHT_DIRECTION))
        self.mesh_program["u_fill"].value = tuple(
            np.asarray(FILL_DIRECTION) / np.linalg.norm(FILL_DIRECTION))

    def layout(self, fighter: FighterPose) -> body.BodyLayout | None:
        """The body plan of a fighter's skeleton, read once per skeleton (by its parents)."""
        parents = np.asarray(fighter.parents, dtype=np.int64)
        key = parents.tobytes()
        if key not in self._layouts:
            self._layouts[key] = body.body_layout(parents, fighter.positions)
            if self._layouts[key] is None:
                log.info("render: no body plan for a %d-joint skeleton; drawing sticks", len(parents))
        return self._layouts[key]

    def set_screens(self, screens: Sequence) -> None:
        """Outline these screens in operator views (once per rig, not per frame)."""
        vertices = meshes.outline_lines(screens)
        if self._outline_vao is not None:
            self._outline_vao.release()
            self._outline_vbo.release()
            self._outline_vao = self._outline_vbo = None
        self._outline_count = len(vertices)
        if len(vertices):
            self._outline_vbo = self.ctx.buffer(vertices.tobytes())
            self._outline_vao = self.ctx.vertex_array(self.line_program, [
                (self._outline_vbo, meshes.LINE_VERTEX_FORMAT, "in_position", "in_colour")])

    def update(self, state: SceneState) -> None:
        """Write this frame's instance data (all fighters, their shadows, head and target) and HUD text."""
        parts = [fighter_rows(f, self.layout(f)) for f in state.fighters]
        rows = (np.concatenate([r for r, _ in parts]) if parts
                else np.zeros((0, _INSTANCE_FLOATS), dtype=np.float32))
        casts = np.concatenate([c for _, c in parts]) if parts else np.zeros(0, dtype=bool)
        self.body.write(rows)
        self.shadows.write(shadow_instances(rows[casts]) if self.show_grid else rows[:0, :_SHADOW_FLOATS])
        markers = []
        for centre, radius, colour in ((state.head, HEAD_RADIUS_M, HEAD_COLOUR),
                                       (state.target, TARGET_RADIUS_M, TARGET_COLOUR)):
            if centre is not None:
                c = np.asarray(centre, dtype=np.float32).reshape(3)
                markers.append((*c, *c, radius, radius, *colour))
        self.markers.write(np.asarray(markers, dtype=np.float32).reshape(-1, _INSTANCE_FLOATS))
        self._show_hud = self.hud is not None and state.hud is not None
        if self._show_hud:
            self.hud.set_lines(state.hud.lines())

    def draw(self, view: View, *, operator: bool = False, colour_matrix=None) -> None:
        """Draw the scene through ``view`` into the bound framebuffer's current viewport.

        ``operator``: also draw the screen outlines, the user's head, the target and the HUD.
        ``colour_matrix``: a (3, 3) matrix applied to every scene colour (an anaglyph eye's)."""
        ctx = self.ctx
        ctx.enable(moderngl.DEPTH_TEST)
        vp = _matrix_bytes(view.projection @ view.view)
        colours = _IDENTITY3 if colour_matrix is None else _matrix_bytes(colour_matrix)
        self._u["line_colours"].write(colours)
        self._u["mesh_colours"].write(colours)
        self._u["line_view_projection"].write(vp)
        if self.show_grid:
            # the hall is the backdrop: painted in order (floor, walls, then what hangs on them)
            # with no depth test and no depth written, which halves its cost on llvmpipe (fill
            # bound); the grid and the soft shadows lie on the floor over it; everything after
            # is depth-tested against the cleared depth only
            ctx.disable(moderngl.DEPTH_TEST)
            self._hall_vao.render(moderngl.TRIANGLES, vertices=self._hall_count)
            if operator:  # the metric grid is the operator's; the user sees the hall
                self._grid_vao.render(moderngl.LINES, vertices=self._grid_count)
            self._u["shadow_view_projection"].write(vp)
            ctx.enable(moderngl.BLEND)
            ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
            self.shadows.draw()
            ctx.disable(moderngl.BLEND)
            ctx.enable(moderngl.DEPTH_TEST)
        if operator and self._outline_vao is not None:
            self._outline_vao.render(moderngl.LINES, vertices=self._outline_count)
        self._u["mesh_view_projection"].write(vp)
        self._u["mesh_inverse"].write(_matrix_bytes(np.linalg.inv(view.projection @ view.view)))
        self._u["mesh_viewport"].value = tuple(float(v) for v in ctx.viewport)
        self._u["mesh_view_z"].value = tuple(float(x) for x in view.view[2])
        self._u["mesh_depth"].value = (float(view.projection[2, 2]), float(view.projection[2, 3]))
        self._u["mesh_eye"].value = tuple(float(x) for x in view.eye)
        # ray-cast from the bounding boxes' back faces: they cover the capsule even with the eye
        # inside the box, and each pixel runs the intersection once per box
        ctx.enable(moderngl.CULL_FACE)
        ctx.cull_face = "front"
        self.body.draw()
        if operator:
            self.markers.draw()
        ctx.cull_face = "back"
        ctx.disable(moderngl.CULL_FACE)
        if operator:
            if self._show_hud:
                self.hud.draw()

    def release(self) -> None:
        """Free every GPU resource of the scene."""
        for inst in (self.body, self.shadows, self.markers):
            inst.release()
        if self._outline_vao is not None:
            self._outline_vao.release()
            self._outline_vbo.release()
        if self.hud is not None:
            self.hud.release()
        for r in (self._grid_vao, self._grid_vbo, self._hall_vao, self._hall_vbo, self._quad_vbo,
                  self._mesh_vbo, self._mesh_ibo, self.mesh_program, self.line_program,
                  self.shadow_program):
            r.release()
