"""The scene: floor grid, the fighter as shaded capsules and joint spheres, the rig's screens,
and (operator views only) the user's head, the strike target and the HUD.

GPU resources (programs, the capsule mesh, instance buffers, the grid) are made once in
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

from . import meshes, shaders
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
#: Key light direction (towards the light), room frame.
LIGHT_DIRECTION = (0.35, 0.85, 0.40)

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

_INSTANCE_FORMAT = "3f 3f 1f 3f/i"
_INSTANCE_FLOATS = 10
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
    the skeleton's ``parents`` ``(J,)`` (-1 for the root), a colour and the drawing radii."""

    positions: np.ndarray
    parents: np.ndarray
    colour: tuple[float, float, float] = CHARACTER_COLOURS["default"]
    bone_radius: float = 0.035
    joint_radius: float = 0.045


@dataclass
class SceneState:
    """Everything drawn in one frame. ``head`` and ``target`` (room frame, metres) and ``hud``
    appear in operator views only."""

    fighters: Sequence[FighterPose] = ()
    head: np.ndarray | None = None
    target: np.ndarray | None = None
    hud: HudState | None = None


def fighter_instances(fighter: FighterPose) -> tuple[np.ndarray, np.ndarray]:
    """Instance rows ``(a, b, radius, colour)`` float32 for the bones ``(B, 10)`` and the joints
    ``(J', 10)`` of one fighter. Zero-length bones (End Sites on their joint, CMU's zero offsets)
    are dropped, and so are the spheres of joints sitting on their parent (the parent's covers
    them): fewer instances, less overdraw."""
    p = np.asarray(fighter.positions, dtype=np.float32).reshape(-1, 3)
    pairs = meshes.bone_segments(fighter.parents)
    a, b = p[pairs[:, 0]], p[pairs[:, 1]]
    keep = np.linalg.norm(b - a, axis=1) > 1e-4
    colour = np.asarray(fighter.colour, dtype=np.float32)
    bones = np.empty((int(keep.sum()), _INSTANCE_FLOATS), dtype=np.float32)
    bones[:, 0:3], bones[:, 3:6], bones[:, 6] = a[keep], b[keep], fighter.bone_radius
    bones[:, 7:10] = colour
    own = np.ones(len(p), dtype=bool)
    own[pairs[~keep, 1]] = False
    joints = np.empty((int(own.sum()), _INSTANCE_FLOATS), dtype=np.float32)
    joints[:, 0:3] = joints[:, 3:6] = p[own]
    joints[:, 6], joints[:, 7:10] = fighter.joint_radius, colour
    return bones, joints


def _matrix_bytes(m: np.ndarray) -> bytes:
    # numpy is row-major, GLSL column-major
    return np.ascontiguousarray(np.asarray(m, dtype=np.float32).T).tobytes()


_IDENTITY3 = _matrix_bytes(np.eye(3))


class _Instances:
    """An instance buffer and its VAO over the capsule mesh, grown (orphaned) only when full."""

    def __init__(self, ctx, program, mesh_vbo, mesh_ibo, capacity: int):
        self.capacity = capacity
        self.buffer = ctx.buffer(reserve=capacity * _INSTANCE_FLOATS * 4, dynamic=True)
        self.vao = ctx.vertex_array(program, [
            (mesh_vbo, meshes.BOX_VERTEX_FORMAT, "in_corner"),
            (self.buffer, _INSTANCE_FORMAT, *_INSTANCE_ATTRIBUTES),
        ], index_buffer=mesh_ibo, index_element_size=4)
        self.count = 0

    def write(self, rows: np.ndarray) -> None:
        if len(rows) > self.capacity:
            self.capacity = max(len(rows), 2 * self.capacity)
            self.buffer.orphan(self.capacity * _INSTANCE_FLOATS * 4)
        if len(rows):
            self.buffer.write(np.ascontiguousarray(rows, dtype=np.float32).tobytes())
        self.count = len(rows)

    def draw(self) -> None:
        if self.count:
            self.vao.render(moderngl.TRIANGLES, instances=self.count)

    def release(self) -> None:
        self.vao.release()
        self.buffer.release()


class Scene:
    """The rig's virtual room on one GL context.

    ``screens``: the rig's screens (``lower_left``/``lower_right``/``upper_left``), outlined in
    operator views. ``grid``: draw the floor grid. ``hud``: make the HUD (needs Pillow), its
    text ``hud_scale`` times the normal size (for supersampled stills).
    """

    def __init__(self, ctx: moderngl.Context, screens: Sequence = (), *,
                 background: Sequence[float] = BACKGROUND, grid: bool = True, hud: bool = True,
                 hud_scale: int = 1, capacity: int = 256):
        self.ctx = ctx
        self.background = tuple(float(c) for c in background)
        self.show_grid = grid
        self.mesh_program = ctx.program(vertex_shader=shaders.MESH_VERTEX,
                                        fragment_shader=shaders.MESH_FRAGMENT)
        self.line_program = ctx.program(vertex_shader=shaders.LINES_VERTEX,
                                        fragment_shader=shaders.LINES_FRAGMENT)
        corners, indices = meshes.box_mesh()
        self._mesh_vbo = ctx.buffer(corners.tobytes())
        self._mesh_ibo = ctx.buffer(indices.tobytes())
        self.bones = _Instances(ctx, self.mesh_program, self._mesh_vbo, self._mesh_ibo, capacity)
        self.joints = _Instances(ctx, self.mesh_program, self._mesh_vbo, self._mesh_ibo, capacity)
        self.markers = _Instances(ctx, self.mesh_program, self._mesh_vbo, self._mesh_ibo, 4)
        grid_vertices = meshes.grid_lines()
        self._grid_vbo = ctx.buffer(grid_vertices.tobytes())
        self._grid_vao = ctx.vertex_array(self.line_program, [
            (self._grid_vbo, meshes.LINE_VERTEX_FORMAT, "in_position", "in_colour")])
        self._grid_count = len(grid_vertices)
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
        }
        self.mesh_program["u_light"].value = tuple(
            np.asarray(LIGHT_DIRECTION) / np.linalg.norm(LIGHT_DIRECTION))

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
        """Write this frame's instance data (all fighters, head and target) and HUD text."""
        bones, joints = [], []
        for fighter in state.fighters:
            b, j = fighter_instances(fighter)
            bones.append(b)
            joints.append(j)
        empty = np.zeros((0, _INSTANCE_FLOATS), dtype=np.float32)
        self.bones.write(np.concatenate(bones) if bones else empty)
        self.joints.write(np.concatenate(joints) if joints else empty)
        markers = []
        for centre, radius, colour in ((state.head, HEAD_RADIUS_M, HEAD_COLOUR),
                                       (state.target, TARGET_RADIUS_M, TARGET_COLOUR)):
            if centre is not None:
                c = np.asarray(centre, dtype=np.float32).reshape(3)
                markers.append((*c, *c, radius, *colour))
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
            self._grid_vao.render(moderngl.LINES, vertices=self._grid_count)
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
        self.bones.draw()
        self.joints.draw()
        if operator:
            self.markers.draw()
        ctx.cull_face = "back"
        ctx.disable(moderngl.CULL_FACE)
        if operator:
            if self._show_hud:
                self.hud.draw()

    def release(self) -> None:
        """Free every GPU resource of the scene."""
        for inst in (self.bones, self.joints, self.markers):
            inst.release()
        if self._outline_vao is not None:
            self._outline_vao.release()
            self._outline_vbo.release()
        if self.hud is not None:
            self.hud.release()
        for r in (self._grid_vao, self._grid_vbo, self._mesh_vbo, self._mesh_ibo,
                  self.mesh_program, self.line_program):
            r.release()
