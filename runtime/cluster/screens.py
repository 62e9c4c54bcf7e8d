"""Draw a frame state on some of the rig's screens: the user's eyes through each screen with the
off-axis projection (:func:`vrfighter.runtime.render.views.wall_views`, i.e.
:func:`vrfighter.rig.projection.off_axis` per eye), one scene made once, a presenter per the
stereo mode.

Drawing and swapping are split (:meth:`ScreenSet.draw`, then :meth:`ScreenSet.swap`) so a
render node can draw frame N, say it is ready, and swap only when the master releases N. Headless
(an EGL context, one offscreen target per screen) or windowed (one window, one screen).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .state import FrameState


class ScreenSetError(ValueError):
    """The screens asked for cannot be drawn (unknown name, two windowed screens...)."""


def pick_screens(all_screens: Sequence, names: Sequence[str]) -> list:
    """The rig's screens called ``names``, in that order; :class:`ScreenSetError` names a missing one."""
    by_name = {getattr(s, "name", None): s for s in all_screens}
    out = []
    for name in names:
        if name not in by_name:
            raise ScreenSetError(f"no screen {name!r} in the rig (screens: {', '.join(map(str, by_name))})")
        out.append(by_name[name])
    if not out:
        raise ScreenSetError("no screen to draw")
    return out


def scene_state(state: FrameState):
    """The renderer's :class:`SceneState` for a frame state (fighter, head target, strike target, HUD)."""
    from vrfighter.runtime.render.hud import HudState
    from vrfighter.runtime.render.scene import FighterPose, SceneState, character_colour

    colour = state.colour if state.colour is not None else character_colour(state.character or None)
    fighters = [FighterPose(state.joints, state.parents, tuple(colour))] if len(state.joints) else []
    h = state.hud
    hud = HudState(h.frame_time_ms, h.tracker, h.fighter, h.character, h.strike_error_m)
    return SceneState(fighters, head=None if state.head_target is None else np.asarray(state.head_target),
                      target=None if state.strike_target is None else np.asarray(state.strike_target), hud=hud)


class _HeldSwap:
    """A target whose ``swap()`` waits: the presenter draws, the barrier decides when to show."""

    def __init__(self, target):
        self.inner = target
        self.framebuffer = target.framebuffer

    @property
    def size(self):
        return self.inner.size

    def swap(self) -> None:
        pass


def eye_size_for(screen, width: int) -> tuple[int, int]:
    """``width`` pixels wide at the screen's aspect."""
    from vrfighter.runtime.render.views import screen_size_m

    w_m, h_m = screen_size_m(screen)
    return int(width), max(1, int(round(width * h_m / w_m)))


class ScreenSet:
    """The screens one node drives. ``screens``: the rig's screen objects for this node;
    ``all_screens``: the rig's (the scene outlines them); ``ctx``: a moderngl context (headless,
    or the window's); ``window``: draw into it (one screen only), else offscreen targets of
    ``eye_sizes`` (one per screen, pixels); ``stereo``: a presenter mode; ``swap_eyes``: the rig's
    ``display.swap_eyes``; ``near``/``far``: clipping, m."""

    def __init__(self, ctx, screens: Sequence, *, all_screens: Sequence = (), window=None,
                 eye_sizes: Sequence[tuple[int, int]] | None = None, stereo: str = "mono",
                 swap_eyes: bool = False, near: float = 0.05, far: float = 100.0, grid: bool = True):
        from vrfighter.runtime.render.presenters import OffscreenTarget, make_presenter, output_size
        from vrfighter.runtime.render.scene import Scene

        self.ctx = ctx
        self.screens = list(screens)
        if window is not None and len(self.screens) != 1:
            raise ScreenSetError(f"a windowed node drives one screen, got {len(self.screens)}; "
                                 "run one node per screen or use --headless")
        self.window = window
        self.swap_eyes = swap_eyes
        self.near, self.far = near, far
        self.presenter = make_presenter(stereo, ctx)
        # wall views never show the HUD (operator views only): no glyph atlas to make at start-up
        self.scene = Scene(ctx, list(all_screens) or self.screens, grid=grid, hud=False)
        if window is not None:
            self.targets = [window.target()]
        else:
            sizes = list(eye_sizes or [eye_size_for(s, 320) for s in self.screens])
            self.targets = [OffscreenTarget(ctx, output_size(stereo, size)) for size in sizes]
        self.frames = 0

    def draw(self, state: FrameState) -> None:
        """Draw ``state`` on every screen (not shown until :meth:`swap`); waits for the GPU."""
        from vrfighter.rig.projection import ProjectionError
        from vrfighter.runtime.render.views import wall_views

        self.scene.update(scene_state(state))
        left, right = state.left_eye, state.right_eye
        if self.swap_eyes:
            left, right = right, left
        for screen, target in zip(self.screens, self.targets):
            try:
                views = wall_views(screen, left, right, self.near, self.far)
            except ProjectionError:    # the eyes behind this screen's plane: nothing to see on it
                target.framebuffer.use()
                target.framebuffer.clear(*self.scene.background, 1.0, depth=1.0)
                continue
            self.presenter.present(self.scene, views, _HeldSwap(target))
        self.ctx.finish()
        self.frames += 1

    def swap(self) -> None:
        """Show what :meth:`draw` drew (swap the window's buffers; offscreen: count)."""
        for target in self.targets:
            target.swap()

    def read(self, index: int = 0) -> np.ndarray:
        """Screen ``index``'s last offscreen image ``(H, W, 3)`` uint8, top row first."""
        return self.targets[index].read()

    def release(self) -> None:
        self.scene.release()
        self.presenter.release()
        if self.window is None:
            for target in self.targets:
                target.release()
