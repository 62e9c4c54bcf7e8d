"""One frame, headless, to an image: what ``vrfighter render-still`` and the README pictures use.

:func:`render_still` takes a :class:`StillRig` (screens, a nominal viewer), a
:class:`SceneState` and a view (``"wall"`` through one screen from the viewer's eyes, or
``"operator"``), renders it on an EGL context through the chosen presenter into an offscreen
target and returns the image. :func:`save_png` writes it with Pillow.

Until the runtime supplies live poses, a still shows either a motion-capture frame
(:func:`pose_from_file`, placed in the room by :func:`place_in_room`) or the built-in
:func:`mannequin` in a guard stance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from .context import create_headless_context, msaa_samples
from .hud import HudState
from .presenters import (DISPLAY_ONLY_MODES, MODES, AnaglyphPresenter, OffscreenTarget, make_presenter,
                         output_size)
from .scene import FighterPose, Scene, SceneState, character_colour
from .views import DEFAULT_IPD_M, OperatorCamera, Screen, eye_positions, screen_size_m, wall_views

#: Where a fighter stands by default: centred, 1 m behind the main wall (room frame, metres), as
#: the shipped rig files say.
DEFAULT_FIGHTER_POSITION = (0.0, 0.0, -1.0)
#: Width of a still's eye image when the rig gives no pixel size.
DEFAULT_WIDTH_PX = 1280
VIEWS = ("wall", "operator")


class StillError(ValueError):
    """A still cannot be made as asked (bad pose spec, unknown screen, display-only mode...)."""


@dataclass
class StillRig:
    """What a still needs of a rig: ``screens`` (``lower_left``/``lower_right``/``upper_left``,
    optional ``name`` and ``pixels``), the viewer's ``left_eye`` and ``right_eye`` and head
    ``target`` (the glasses' marker centroid) in the room frame, and where the fighter stands."""

    screens: list
    left_eye: np.ndarray
    right_eye: np.ndarray
    target: np.ndarray
    fighter_position: tuple[float, float, float] = DEFAULT_FIGHTER_POSITION
    name: str = "default"

    @property
    def ipd(self) -> float:
        return float(np.linalg.norm(np.asarray(self.right_eye) - np.asarray(self.left_eye)))

    @property
    def head_centre(self) -> np.ndarray:
        """Centre of the head sphere drawn in operator views: 11 cm behind the eyes (away from
        the main screen) and 2 cm above them, so the target on the glasses shows in front."""
        centre = 0.5 * (np.asarray(self.left_eye, float) + np.asarray(self.right_eye, float))
        return centre + np.array([0.0, 0.02, 0.11])


def default_rig() -> StillRig:
    """The shipped ``wall`` rig's geometry without reading it: a 3 m x 2.25 m wall standing on
    the floor, centred on the room origin, and a standing viewer's eyes 1.65 m high, 1.5 m in
    front of it, 64 mm apart; the fighter 1 m behind the wall."""
    wall = Screen("wall", (-1.5, 0.0, 0.0), (1.5, 0.0, 0.0), (-1.5, 2.25, 0.0), (1400, 1050))
    left, right = eye_positions((0.0, 1.65, 1.5), (1.0, 0.0, 0.0), DEFAULT_IPD_M)
    return StillRig([wall], left, right, np.array([0.0, 1.65, 1.5]), (0.0, 0.0, -1.0), "default wall")


def load_still_rig(name_or_path: str) -> StillRig:
    """A rig file (a path or a shipped rig's name, via :func:`vrfighter.rig.rigfile.load_rig`) as a still's
    rig: its screens, the eyes of a viewer at the head's rest position looking at the main wall
    (glasses unrotated) and the fighter's start position. Raises ``RigFileError``."""
    from vrfighter.rig.head import eyes_of
    from vrfighter.rig.rigfile import load_rig

    rig = load_rig(name_or_path)
    target = np.asarray(rig.head.rest_position_m, dtype=np.float64)
    left, _, right = eyes_of(target, np.eye(3), rig.glasses)
    return StillRig(list(rig.screens), left, right, target,
                    tuple(float(v) for v in rig.fighter.start_position_m), rig.name or str(name_or_path))


# ---------------------------------------------------------------------------------------------
# poses

_MANNEQUIN = (  # name, parent, position (m) of a 1.78 m figure in a guard stance, facing +Z
    ("pelvis", -1, (0.0, 0.95, 0.0)), ("spine", 0, (0.0, 1.15, -0.01)),
    ("chest", 1, (0.0, 1.36, 0.0)), ("neck", 2, (0.0, 1.52, 0.02)),
    ("head", 3, (0.0, 1.62, 0.04)), ("head_top", 4, (0.0, 1.78, 0.04)),
    ("left_shoulder", 2, (0.19, 1.45, 0.0)), ("left_elbow", 6, (0.29, 1.22, 0.13)),
    ("left_wrist", 7, (0.17, 1.41, 0.31)), ("left_hand", 8, (0.15, 1.46, 0.38)),
    ("right_shoulder", 2, (-0.19, 1.45, 0.0)), ("right_elbow", 10, (-0.27, 1.19, 0.08)),
    ("right_wrist", 11, (-0.13, 1.36, 0.22)), ("right_hand", 12, (-0.11, 1.41, 0.28)),
    ("left_hip", 0, (0.10, 0.92, 0.0)), ("left_knee", 14, (0.15, 0.50, 0.14)),
    ("left_ankle", 15, (0.17, 0.08, 0.18)), ("left_toe", 16, (0.19, 0.02, 0.32)),
    ("right_hip", 0, (-0.10, 0.92, 0.0)), ("right_knee", 18, (-0.17, 0.50, -0.06)),
    ("right_ankle", 19, (-0.21, 0.08, -0.24)), ("right_toe", 20, (-0.23, 0.02, -0.10)),
)


def mannequin(position: Sequence[float] = DEFAULT_FIGHTER_POSITION) -> tuple[np.ndarray, np.ndarray]:
    """A built-in 22-joint figure in a guard stance facing +Z, standing at ``position``.

    Returns ``(positions (22, 3), parents (22,))`` in the room frame (metres)."""
    positions = np.array([p for _, _, p in _MANNEQUIN], dtype=np.float64)
    parents = np.array([q for _, q, _ in _MANNEQUIN], dtype=np.int64)
    return positions + np.asarray(position, dtype=np.float64), parents


def place_in_room(positions: np.ndarray, *, left_hip: int | None = None, right_hip: int | None = None,
                  at: Sequence[float] = DEFAULT_FIGHTER_POSITION, root: int = 0) -> np.ndarray:
    """A captured pose ``(J, 3)`` moved into the room: turned about Y so the body faces +Z (the
    user; the facing is the horizontal normal of the left-to-right hip line, when both hips are
    given), its root moved over ``at`` and its lowest joint put on the floor (y = 0)."""
    p = np.asarray(positions, dtype=np.float64).copy()
    if left_hip is not None and right_hip is not None:
        lateral = p[left_hip] - p[right_hip]
        facing = np.array([-lateral[2], 0.0, lateral[0]])  # lateral x up, horizontal
        if np.linalg.norm(facing) > 1e-9:
            angle = math.atan2(facing[0], facing[2])  # heading of the facing from +Z
            c, s = math.cos(-angle), math.sin(-angle)
            rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
            p = (p - p[root]) @ rot.T + p[root]
    at = np.asarray(at, dtype=np.float64)
    p[:, 0] += at[0] - p[root, 0]
    p[:, 2] += at[2] - p[root, 2]
    p[:, 1] += at[1] - p[:, 1].min()
    return p


def parse_pose_spec(spec: str) -> tuple[str, int]:
    """``"FILE:FRAME"`` -> ``(file, frame)``; FRAME may be negative (from the end)."""
    path, sep, frame = spec.rpartition(":")
    if not sep or not path:
        raise StillError(f"--pose {spec!r}: expected FILE:FRAME, e.g. cmu-mocap/bvh/135_09.bvh:120")
    try:
        return path, int(frame)
    except ValueError:
        raise StillError(f"--pose {spec!r}: FRAME must be an integer, got {frame!r}") from None


def pose_from_file(path: str | Path, frame: int, *, at: Sequence[float] = DEFAULT_FIGHTER_POSITION
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Frame ``frame`` of a BVH/AMC file as ``(positions (J, 3), parents)`` placed in the room
    (:func:`place_in_room`, hips from the body map when it finds them). Raises
    ``MotionFormatError`` for unreadable files, :class:`StillError` for a frame out of range."""
    from vrfighter.motion.bodymap import find_body_map
    from vrfighter.motion.errors import BodyMapError
    from vrfighter.motion.fk import forward_kinematics
    from vrfighter.motion.io import load_motion

    motion = load_motion(path)
    n = motion.n_frames
    if not -n <= frame < n:
        raise StillError(f"--pose {path}:{frame}: the file has {n} frames (0..{n - 1})")
    frame = frame % n
    positions, _ = forward_kinematics(motion.slice(frame, frame + 1))
    try:
        body = find_body_map(motion.skeleton)
        hips = dict(left_hip=body["left_hip"], right_hip=body["right_hip"])
    except (BodyMapError, KeyError):
        hips = {}
    return place_in_room(positions[0], at=at, **hips), motion.skeleton.parents


# ---------------------------------------------------------------------------------------------
# the still

def _eye_size(screen, size: tuple[int, int] | None) -> tuple[int, int]:
    if size is not None:
        return int(size[0]), int(size[1])
    pixels = getattr(screen, "pixels", None)
    width_m, height_m = screen_size_m(screen)
    width = DEFAULT_WIDTH_PX
    if pixels:
        width = min(int(pixels[0]), DEFAULT_WIDTH_PX)
    return width, max(1, int(round(width * height_m / width_m)))


def pick_screen(rig: StillRig, name: str | None):
    """The rig's screen called ``name`` (default: the first)."""
    if not rig.screens:
        raise StillError(f"rig {rig.name!r} has no screens")
    if name is None:
        return rig.screens[0]
    for screen in rig.screens:
        if getattr(screen, "name", None) == name:
            return screen
    names = ", ".join(str(getattr(s, "name", "?")) for s in rig.screens)
    raise StillError(f"no screen {name!r} in rig {rig.name!r} (screens: {names})")


def render_still(rig: StillRig, state: SceneState, *, view: str = "wall", stereo: str = "mono",
                 size: tuple[int, int] | None = None, screen: str | None = None,
                 camera: OperatorCamera | None = None, supersample: int = 2, ctx=None) -> np.ndarray:
    """Render one frame and return it as ``(height, width, 3)`` uint8, top row first.

    ``view``: ``"wall"`` (the viewer's eyes through ``screen``, default the rig's first) or
    ``"operator"`` (``camera``, default :class:`OperatorCamera`, with head, target and HUD).
    ``stereo``: a presenter mode other than ``quad``/``frame-sequential``. ``size``: each eye's
    image (default: 1280 wide at the screen's aspect for the wall, 1280 x 720 for the operator).
    ``supersample``: render at that many times the size and average down (the ray-cast
    capsules' edges are per pixel, so multisampling would not smooth them); 1 for pixel tests.
    ``ctx``: a moderngl context (default: a new headless one)."""
    if view not in VIEWS:
        raise StillError(f"unknown view {view!r}: expected one of {', '.join(VIEWS)}")
    if stereo not in MODES:
        raise StillError(f"unknown stereo mode {stereo!r}: expected one of {', '.join(MODES)}")
    if stereo in DISPLAY_ONLY_MODES:
        still_modes = [m for m in MODES if m not in DISPLAY_ONLY_MODES]
        raise StillError(f"stereo mode {stereo!r} needs a display (its eyes alternate in time or go "
                         f"to the GPU's left/right buffers); a still can be: {', '.join(still_modes)}")
    own_ctx = ctx is None
    ctx = ctx or create_headless_context()
    try:
        # a still can afford the exact anaglyph (full Dubois matrices, composite pass)
        presenter = AnaglyphPresenter(ctx, exact=True) if stereo == "anaglyph" else make_presenter(stereo, ctx)
        if view == "wall":
            target_screen = pick_screen(rig, screen)
            eye_size = _eye_size(target_screen, size)
            views = wall_views(target_screen, rig.left_eye, rig.right_eye)
        else:
            eye_size = (int(size[0]), int(size[1])) if size else (1280, 720)
        ss = max(1, int(supersample))
        out_w, out_h = output_size(stereo, eye_size)
        target = OffscreenTarget(ctx, (out_w * ss, out_h * ss), samples=msaa_samples(ctx))
        if view == "operator":
            views = (camera or OperatorCamera()).views(presenter.display_aspect(target.size), rig.ipd)
        scene = Scene(ctx, rig.screens, hud_scale=ss)
        scene.update(state)
        presenter.present(scene, views, target, operator=(view == "operator"))
        image = target.read()
        if ss > 1:
            image = image.reshape(out_h, ss, out_w, ss, 3).mean(axis=(1, 3)).round().astype(np.uint8)
        scene.release()
        presenter.release()
        target.release()
        return image
    finally:
        if own_ctx:
            ctx.release()


def still_state(positions: np.ndarray, parents: np.ndarray, rig: StillRig, *,
                character: str | None = None, colour: Sequence[float] | None = None,
                fighter_state: str = "guard") -> SceneState:
    """A still's scene: one fighter in ``colour`` (default: the palette's pick for
    ``character``), the viewer's head, the strike target (the rig's head target) and a HUD (no
    frame time: a still is not a live frame)."""
    fighter = FighterPose(positions, parents,
                          tuple(colour) if colour is not None else character_colour(character))
    hud = HudState(None, "still (no tracker)", fighter_state, character or "default", None)
    return SceneState([fighter], head=rig.head_centre, target=np.asarray(rig.target, float), hud=hud)


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Write an ``(H, W, 3)`` uint8 image as PNG (Pillow); returns the path."""
    from PIL import Image

    from vrfighter.geom.atomic import write_atomic

    picture = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8), "RGB")
    return write_atomic(path, lambda fh: picture.save(fh, format="PNG"), binary=True)
