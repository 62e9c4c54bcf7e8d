"""The renderer of a running session: one scene, one presenter, a window or an offscreen target.

:class:`LiveRenderer` draws each frame of ``vrfighter run``: the **wall** view (the user's eyes,
from the head tracker, through the rig's first screen, off-axis) or the **operator** view (the
supervisor's orbit camera with the user's head, the strike target and the HUD). It renders into
a window (:class:`~vrfighter.runtime.render.window.Window`, vsync-paced) or, headless, into an offscreen
framebuffer on an EGL context (nothing is shown; :attr:`LiveRenderer.frames` counts what was
drawn and :meth:`read` returns the last image).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .context import msaa_samples
from .hud import HudState
from .presenters import DISPLAY_ONLY_MODES, OffscreenTarget, make_presenter, output_size
from .scene import FighterPose, Scene, SceneState, character_colour
from .views import OperatorCamera, eye_positions, screen_size_m, wall_views

VIEWS = ("wall", "operator")
DEFAULT_EYE_WIDTH_PX = 960


def headless_eye_size(screen, width: int = DEFAULT_EYE_WIDTH_PX) -> tuple[int, int]:
    """An offscreen eye image ``width`` wide at the screen's aspect (pixels)."""
    w_m, h_m = screen_size_m(screen)
    return int(width), max(1, int(round(width * h_m / w_m)))


class LiveRenderer:
    """``ctx``: the moderngl context (a window's, or headless); ``screens``: the rig's;
    ``stereo``: a presenter mode; ``view``: ``"wall"`` or ``"operator"``; ``window``: draw into it
    (else offscreen at ``eye_size`` per eye); ``colours``: character name -> RGB."""

    def __init__(self, ctx, screens: Sequence, *, stereo: str = "mono", view: str = "wall", window=None,
                 eye_size: tuple[int, int] | None = None, colours=None, ipd: float = 0.063,
                 swap_eyes: bool = False, emitter=None):
        if view not in VIEWS:
            raise ValueError(f"unknown view {view!r}: expected one of {', '.join(VIEWS)}")
        if window is None and stereo in DISPLAY_ONLY_MODES:
            raise ValueError(f"stereo mode {stereo!r} needs a display; headless runs use mono, side-by-side, "
                             "top-bottom or anaglyph")
        if not screens and view == "wall":
            raise ValueError("the rig has no screen to draw the wall view on")
        self.ctx = ctx
        self.screens = list(screens)
        self.view = view
        self.stereo = stereo
        self.window = window
        self.ipd = ipd
        self.swap_eyes = swap_eyes
        self.colours = dict(colours or {})
        self.presenter = make_presenter(stereo, ctx, emitter=emitter)
        self.scene = Scene(ctx, self.screens)
        self.camera = OperatorCamera()
        if window is not None:
            self.target = window.target()
        else:
            size = eye_size or (headless_eye_size(self.screens[0]) if view == "wall" else (960, 540))
            self.target = OffscreenTarget(ctx, output_size(stereo, size), samples=msaa_samples(ctx))
        self.frames = 0

    def draw(self, positions: np.ndarray, parents: np.ndarray, character: str, head_eyes, head_target,
             strike_target=None, hud: HudState | None = None) -> None:
        """Draw one frame: the fighter's joints ``(J, 3)`` (room, m) on ``parents``, seen from
        ``head_eyes`` (left, right eye, room, m; wall view) with the head target and the strike
        target (operator view), then present (swap)."""
        colour = self.colours.get(character) or character_colour(character)
        fighter = FighterPose(positions, parents, tuple(colour))
        self.scene.update(SceneState([fighter], head=None if head_target is None else np.asarray(head_target),
                                     target=None if strike_target is None else np.asarray(strike_target),
                                     hud=hud))
        if self.view == "wall":
            left, right = head_eyes
            if self.swap_eyes:
                left, right = right, left
            views = wall_views(self.screens[0], left, right)
        else:
            views = self.camera.views(self.presenter.display_aspect(self.target.size), self.ipd)
        self.presenter.present(self.scene, views, self.target, operator=(self.view == "operator"))  # swaps
        self.frames += 1

    def read(self) -> np.ndarray:
        """The last offscreen frame ``(height, width, 3)`` uint8 (headless only)."""
        return self.target.read()

    def release(self) -> None:
        self.scene.release()
        self.presenter.release()
        if self.window is None:
            self.target.release()


def eyes_or_rest(head_state, rest: Sequence[float], ipd: float) -> tuple[np.ndarray, np.ndarray]:
    """The tracked eyes, else eyes at the rig's rest position looking at the screen."""
    if head_state is not None and getattr(head_state, "left_eye", None) is not None:
        return np.asarray(head_state.left_eye), np.asarray(head_state.right_eye)
    return eye_positions(rest, (1.0, 0.0, 0.0), ipd)


__all__ = ["VIEWS", "LiveRenderer", "headless_eye_size", "eyes_or_rest"]
