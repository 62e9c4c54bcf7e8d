"""The display-only presenters by their call sequences: quad-buffer (a recording GL shim: draw
buffer per eye, one swap per frame), frame-sequential (one eye per swap, the emitter hook before
each swap), and the stereo fallback chain."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from vrfighter.runtime.render import context as render_context
from vrfighter.runtime.render.context import FALLBACK_CHAIN, fallback_mode
from vrfighter.runtime.render.presenters import (GL_BACK, GL_BACK_LEFT, GL_BACK_RIGHT, MODES, FrameSequentialPresenter,
                                       OffscreenTarget, QuadBufferPresenter, make_presenter)
from vrfighter.runtime.render.scene import FighterPose, Scene, SceneState
from vrfighter.runtime.render.still import default_rig, mannequin
from vrfighter.runtime.render.views import wall_views

SIZE = (96, 72)


class Recorder:
    """One ordered log of GL draw-buffer calls, clears, eye draws and swaps."""

    def __init__(self):
        self.calls = []

    # the GL shim: what QuadBufferPresenter calls instead of PyOpenGL
    def glDrawBuffer(self, mode):
        self.calls.append(("glDrawBuffer", mode))


class RecordingScene:
    """Wraps a real scene; records each eye drawn (and still draws it)."""

    def __init__(self, scene, log):
        self.scene, self.log = scene, log
        self.background = scene.background

    def draw(self, view, operator=False, colour_matrix=None):
        self.log.calls.append(("draw", view.name))
        self.scene.draw(view, operator=operator, colour_matrix=colour_matrix)


class RecordingFramebuffer:
    def __init__(self, fb, log):
        self.fb, self.log = fb, log

    def use(self):
        self.fb.use()

    def clear(self, *args, **kwargs):
        self.log.calls.append(("clear",))
        self.fb.clear(*args, **kwargs)


class RecordingTarget:
    """A stand-in for a stereo window: a real FBO, a recorded swap."""

    def __init__(self, ctx, log):
        self.inner = OffscreenTarget(ctx, SIZE)
        self.framebuffer = RecordingFramebuffer(self.inner.framebuffer, log)
        self.size = SIZE
        self.log = log

    def swap(self):
        self.log.calls.append(("swap",))


@pytest.fixture
def stage(ctx):
    rig = default_rig()
    positions, parents = mannequin(rig.fighter_position)
    scene = Scene(ctx, rig.screens)
    scene.update(SceneState([FighterPose(positions, parents)]))
    views = wall_views(rig.screens[0], rig.left_eye, rig.right_eye)
    log = Recorder()
    yield RecordingScene(scene, log), views, RecordingTarget(ctx, log), log
    scene.release()


def test_quad_buffer_draws_each_eye_into_its_back_buffer_and_swaps_once(ctx, stage):
    scene, views, target, log = stage
    presenter = QuadBufferPresenter(ctx, gl=log)
    for _ in range(3):
        presenter.present(scene, views, target)
    frame = [("glDrawBuffer", GL_BACK_LEFT), ("clear",), ("draw", "left"),
             ("glDrawBuffer", GL_BACK_RIGHT), ("clear",), ("draw", "right"),
             ("glDrawBuffer", GL_BACK), ("swap",)]
    assert log.calls == frame * 3
    assert (GL_BACK_LEFT, GL_BACK_RIGHT, GL_BACK) == (0x0402, 0x0403, 0x0405)


def test_frame_sequential_alternates_eyes_one_per_swap_with_the_emitter_hook_before_each(ctx, stage):
    scene, views, target, log = stage
    presenter = FrameSequentialPresenter(ctx, emitter=lambda eye: log.calls.append(("emitter", eye)))
    for _ in range(4):
        presenter.present(scene, views, target)
    frame = lambda eye: [("clear",), ("draw", eye), ("emitter", eye), ("swap",)]  # noqa: E731
    assert log.calls == frame("left") + frame("right") + frame("left") + frame("right")


def test_frame_sequential_without_an_emitter_still_alternates(ctx, stage):
    scene, views, target, log = stage
    presenter = make_presenter("frame-sequential", ctx)
    for _ in range(3):
        presenter.present(scene, views, target)
    assert [c for c in log.calls if c[0] == "draw"] == [("draw", "left"), ("draw", "right"), ("draw", "left")]
    assert log.calls.count(("swap",)) == 3


def test_single_image_presenters_swap_once_per_frame(ctx, stage):
    scene, views, target, log = stage
    for mode, eyes in (("mono", ["mono"]), ("side-by-side", ["left", "right"]),
                       ("top-bottom-half", ["left", "right"]), ("anaglyph", ["left", "right"])):
        log.calls.clear()
        make_presenter(mode, ctx).present(scene, views, target)
        assert [c[1] for c in log.calls if c[0] == "draw"] == eyes, mode
        assert log.calls[-1] == ("swap",) and log.calls.count(("swap",)) == 1


def test_unknown_mode_is_refused_with_the_choices(ctx):
    with pytest.raises(ValueError, match="side-by-side"):
        make_presenter("interlaced", ctx)
    assert set(MODES) >= {"quad", "frame-sequential", "side-by-side", "top-bottom", "anaglyph", "mono"}


def test_fallback_chain_goes_to_frame_sequential_only_with_an_emitter():
    reason = "GLX: Failed to find a suitable GLXFBConfig"
    mode, line = fallback_mode("quad", reason, emitter=True)
    assert mode == "frame-sequential"
    assert reason in line and "'quad' unavailable" in line and "using 'frame-sequential'" in line
    mode, line = fallback_mode("quad", reason, emitter=False)
    assert mode == "mono"
    assert "needs an emitter" in line and "quad -> frame-sequential -> mono" in line
    assert FALLBACK_CHAIN == ("frame-sequential", "mono")
    mode, _ = fallback_mode("quad", reason, emitter=False, chain=("side-by-side", "mono"))
    assert mode == "side-by-side"


def test_the_fallback_is_logged_as_one_line(monkeypatch, caplog):
    """open_display with a window that refuses STEREO (as Mesa does), without X: one warning."""
    from vrfighter.runtime.render import window as window_module

    opened = []

    class FakeWindow:
        @classmethod
        def open(cls, size, title, *, stereo=False, **kwargs):
            if stereo:
                raise window_module.StereoUnavailable("GLX: Failed to find a suitable GLXFBConfig")
            opened.append(size)
            return cls()

    monkeypatch.setattr(window_module, "Window", FakeWindow)
    with caplog.at_level(logging.INFO, logger="vrfighter.render"):
        display = render_context.open_display("quad", (64, 48), emitter=False)
    assert display.mode == "mono" and display.requested == "quad" and opened == [(64, 48)]
    lines = [r for r in caplog.records if r.name == "vrfighter.render"]
    assert len(lines) == 1 and lines[0].levelno == logging.WARNING
    assert "GLXFBConfig" in lines[0].getMessage() and "using 'mono'" in lines[0].getMessage()


def test_offscreen_target_reads_top_row_first(ctx):
    target = OffscreenTarget(ctx, (8, 4))
    target.framebuffer.use()
    target.framebuffer.clear(0.0, 0.0, 0.0, 1.0)
    ctx.scissor = (0, 3, 8, 1)  # GL row 3 is the top row
    target.framebuffer.clear(1.0, 0.0, 0.0, 1.0)
    ctx.scissor = None
    image = target.read()
    assert image.shape == (4, 8, 3)
    assert (image[0] == [255, 0, 0]).all() and (image[1:] == 0).all()
    target.release()
    assert np.dtype(image.dtype) == np.uint8
