"""Presenters: how one frame's eye views reach the display.

=====================  ========================================================================
mode                   output
=====================  ========================================================================
``quad``               left/right back buffers of a quad-buffer stereo window (``glDrawBuffer``
                       per eye, one swap per frame); shutter glasses synced by the GPU (VESA)
``frame-sequential``   one eye per displayed frame, alternating on successive vsyncs; the
                       emitter hook is called with the eye of every frame, just before its swap
``side-by-side``       left eye in the left half, right eye in the right half; each eye shown at
                       the half's own aspect (two projectors on one wide desktop)
``side-by-side-half``  the same layout, each eye squeezed to half width (a display's SBS mode)
``top-bottom``         left eye on top, right eye below, each at the half's own aspect
``top-bottom-half``    the same layout, each eye squeezed to half height
``anaglyph``           both eyes mixed into one image, Dubois red-cyan (left red, right cyan)
``mono``               the centre eye only
=====================  ========================================================================

A presenter draws into a *target*: something with ``framebuffer`` (a moderngl framebuffer),
``size`` (width, height) and ``swap()``. :class:`OffscreenTarget` is an FBO (tests, stills,
benchmarks); :class:`WindowTarget` a window's default framebuffer. A presenter clears, draws
each eye with :meth:`Scene.draw` and swaps; the scene's instance data is written once per frame
before (:meth:`Scene.update`). Every GPU resource a presenter needs is made once (the anaglyph's
eye buffers again only when the target's size changes).
"""

from __future__ import annotations

from typing import Callable

import moderngl
import numpy as np

from . import shaders
from .modes import DISPLAY_ONLY_MODES, MODES
from .views import StereoViews

GL_BACK = 0x0405
GL_BACK_LEFT = 0x0402
GL_BACK_RIGHT = 0x0403

# Dubois' least-squares red-cyan anaglyph matrices (output RGB rows, input RGB columns), from
# E. Dubois, "A projection method to generate anaglyph stereo images", ICASSP 2001.
DUBOIS_LEFT = ((0.456100, 0.500484, 0.176381),
               (-0.0400822, -0.0378246, -0.0157589),
               (-0.0152161, -0.0205971, -0.00546856))
DUBOIS_RIGHT = ((-0.0434706, -0.0879388, -0.00155529),
                (0.378476, 0.73364, -0.0184503),
                (-0.0721527, -0.112961, 1.2264))

EmitterHook = Callable[[str], object]


# ---------------------------------------------------------------------------------------------
# targets

def read_image(framebuffer: moderngl.Framebuffer, size: tuple[int, int] | None = None) -> np.ndarray:
    """The framebuffer's colour as ``(height, width, 3)`` uint8, top row first."""
    w, h = size or framebuffer.size
    data = framebuffer.read(viewport=(0, 0, w, h), components=3, alignment=1)
    return np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3)[::-1].copy()


class OffscreenTarget:
    """An offscreen framebuffer: colour texture (or multisampled renderbuffer) and depth.

    ``swap()`` counts frames; :meth:`read` returns the image (resolving multisampling)."""

    def __init__(self, ctx: moderngl.Context, size: tuple[int, int], samples: int = 0):
        self.ctx = ctx
        self.size = (int(size[0]), int(size[1]))
        self.samples = int(samples)
        if self.samples:
            colour = ctx.renderbuffer(self.size, 4, samples=self.samples)
            self._resolved = ctx.framebuffer([ctx.texture(self.size, 4)])
        else:
            colour = ctx.texture(self.size, 4)
            self._resolved = None
        self.colour = colour
        self.depth = ctx.depth_renderbuffer(self.size, samples=self.samples)
        self.framebuffer = ctx.framebuffer([colour], self.depth)
        self.swaps = 0

    def swap(self) -> None:
        self.swaps += 1

    def read(self) -> np.ndarray:
        """The last frame as ``(height, width, 3)`` uint8, top row first."""
        if self._resolved is not None:
            self.ctx.copy_framebuffer(self._resolved, self.framebuffer)
            return read_image(self._resolved, self.size)
        return read_image(self.framebuffer, self.size)

    def release(self) -> None:
        self.framebuffer.release()
        self.colour.release()
        self.depth.release()
        if self._resolved is not None:
            for attachment in self._resolved.color_attachments:
                attachment.release()
            self._resolved.release()


class WindowTarget:
    """A window's default framebuffer (``ctx.screen``); ``swap()`` swaps the window's buffers."""

    def __init__(self, window):
        self.window = window
        self.framebuffer = window.ctx.screen

    @property
    def size(self) -> tuple[int, int]:
        return self.window.size

    def swap(self) -> None:
        self.window.swap()


def output_size(mode: str, eye_size: tuple[int, int]) -> tuple[int, int]:
    """Target size giving each eye ``eye_size`` pixels in ``mode`` (the half modes and the
    single-image modes keep the target at the eye's size)."""
    w, h = eye_size
    return {"side-by-side": (2 * w, h), "top-bottom": (w, 2 * h)}.get(mode, (w, h))


# ---------------------------------------------------------------------------------------------
# presenters

class Presenter:
    """Base: ``mode`` names it; :meth:`present` draws one frame of ``views`` into ``target``."""

    mode = "mono"
    #: Eye images shown per :meth:`present` call (frame-sequential shows one).
    eyes_per_present = 1

    def __init__(self, ctx: moderngl.Context):
        self.ctx = ctx

    def display_aspect(self, size: tuple[int, int]) -> float:
        """Width/height of one eye's image as the viewer sees it, for a target of ``size``
        (an operator camera builds its projection with it; the wall's needs no aspect)."""
        return size[0] / size[1]

    def _begin(self, scene, target) -> moderngl.Framebuffer:
        fb = target.framebuffer
        fb.use()
        r, g, b = scene.background
        fb.clear(r, g, b, 1.0, depth=1.0)
        return fb

    def _draw(self, scene, view, viewport, operator: bool, colour_matrix=None) -> None:
        # the scissor keeps what lies on a viewport's edge (the floor line under a wall, say) out
        # of the neighbouring eye's half
        self.ctx.viewport = viewport
        self.ctx.scissor = viewport
        if colour_matrix is None:
            scene.draw(view, operator=operator)
        else:
            scene.draw(view, operator=operator, colour_matrix=colour_matrix)
        self.ctx.scissor = None

    def present(self, scene, views: StereoViews, target, *, operator: bool = False) -> None:
        raise NotImplementedError

    def release(self) -> None:
        pass


class MonoPresenter(Presenter):
    """The centre eye over the whole target."""

    mode = "mono"

    def present(self, scene, views, target, *, operator=False):
        self._begin(scene, target)
        w, h = target.size
        self._draw(scene, views.mono, (0, 0, w, h), operator)
        target.swap()


class SideBySidePresenter(Presenter):
    """Left eye in the left half, right eye in the right half (``half``: squeezed to half width)."""

    eyes_per_present = 2

    def __init__(self, ctx, half: bool = False):
        super().__init__(ctx)
        self.half = half
        self.mode = "side-by-side-half" if half else "side-by-side"

    def display_aspect(self, size):
        w, h = size
        return w / h if self.half else (w // 2) / h

    def present(self, scene, views, target, *, operator=False):
        self._begin(scene, target)
        w, h = target.size
        half = w // 2
        self._draw(scene, views.left, (0, 0, half, h), operator)
        self._draw(scene, views.right, (half, 0, w - half, h), operator)
        target.swap()


class TopBottomPresenter(Presenter):
    """Left eye on top, right eye below (``half``: squeezed to half height)."""

    eyes_per_present = 2

    def __init__(self, ctx, half: bool = False):
        super().__init__(ctx)
        self.half = half
        self.mode = "top-bottom-half" if half else "top-bottom"

    def display_aspect(self, size):
        w, h = size
        return w / h if self.half else w / (h // 2)

    def present(self, scene, views, target, *, operator=False):
        self._begin(scene, target)
        w, h = target.size
        half = h // 2
        # GL viewports count from the bottom: the top half starts at h - half
        self._draw(scene, views.left, (0, h - half, w, half), operator)
        self._draw(scene, views.right, (0, 0, w, h - half), operator)
        target.swap()


class AnaglyphPresenter(Presenter):
    """Red-cyan anaglyph with Dubois' matrices: the left eye goes to red, the right to cyan.

    Default (live frames): each eye is drawn straight into the target with its Dubois matrix
    applied to every colour and a colour mask, red only for the left eye, green and blue only
    for the right (one colour clear for both, a depth clear between them). That drops Dubois' small crosstalk
    terms (the left eye's negative green/blue, the right eye's negative red; at most 0.13 of
    full scale) and needs no composite pass, whose texture fetches cost more than both eyes on
    llvmpipe. ``exact=True`` renders both eyes to textures and mixes them with the full matrices,
    ``clamp(L @ left + R @ right)`` (stills)."""

    mode = "anaglyph"
    eyes_per_present = 2

    def __init__(self, ctx, exact: bool = False, left_matrix=DUBOIS_LEFT, right_matrix=DUBOIS_RIGHT):
        super().__init__(ctx)
        self.exact = exact
        self.left_matrix = np.asarray(left_matrix, dtype=np.float64)
        self.right_matrix = np.asarray(right_matrix, dtype=np.float64)
        self.program = ctx.program(vertex_shader=shaders.ANAGLYPH_VERTEX,
                                   fragment_shader=shaders.ANAGLYPH_FRAGMENT)
        # GLSL mat3 is column-major: upload the transpose of the row-major matrices
        self.program["u_left_matrix"].write(self.left_matrix.astype("f4").T.tobytes())
        self.program["u_right_matrix"].write(self.right_matrix.astype("f4").T.tobytes())
        self.program["u_left"].value = 0
        self.program["u_right"].value = 1
        self.vao = ctx.vertex_array(self.program, [])
        self.eyes: dict[str, OffscreenTarget] = {}

    def _eye_targets(self, size) -> dict[str, OffscreenTarget]:
        if not self.eyes or self.eyes["left"].size != tuple(size):
            for t in self.eyes.values():
                t.release()
            self.eyes = {eye: OffscreenTarget(self.ctx, size) for eye in ("left", "right")}
        return self.eyes

    def compose(self, left: moderngl.Texture, right: moderngl.Texture, target) -> None:
        """Mix two eye textures of the target's size into ``target`` (no swap):
        ``out = clamp(L @ left + R @ right)``."""
        fb = target.framebuffer
        fb.use()
        w, h = target.size
        self.ctx.viewport = (0, 0, w, h)
        self.ctx.disable(moderngl.DEPTH_TEST)
        left.use(0)
        right.use(1)
        self.vao.render(moderngl.TRIANGLES, vertices=3)
        self.ctx.enable(moderngl.DEPTH_TEST)

    def present(self, scene, views, target, *, operator=False):
        size = target.size
        if self.exact:
            eyes = self._eye_targets(size)
            for name in ("left", "right"):
                self._begin(scene, eyes[name])
                self._draw(scene, views.eye(name), (0, 0, *size), operator)
            self.compose(eyes["left"].colour, eyes["right"].colour, target)
            target.swap()
            return
        fb = target.framebuffer
        background = np.asarray(scene.background, dtype=np.float64)
        red = np.clip(self.left_matrix @ background, 0.0, 1.0)[0]
        green, blue = np.clip(self.right_matrix @ background, 0.0, 1.0)[1:]
        fb.color_mask = (True, True, True, True)
        fb.use()
        fb.clear(red, green, blue, 1.0, depth=1.0)  # both eyes' backgrounds at once
        for name, matrix, mask in (("left", self.left_matrix, (True, False, False, False)),
                                   ("right", self.right_matrix, (False, True, True, False))):
            if name == "right":
                # depth only: glClear honours the colour mask, and a full mask is llvmpipe's fast path
                fb.color_mask = (False, False, False, False)
                fb.use()
                fb.clear(depth=1.0)
            fb.color_mask = mask
            fb.use()
            self._draw(scene, views.eye(name), (0, 0, *size), operator, colour_matrix=matrix)
        fb.color_mask = (True, True, True, True)
        fb.use()
        target.swap()

    def release(self):
        for t in self.eyes.values():
            t.release()
        self.vao.release()
        self.program.release()


class FrameSequentialPresenter(Presenter):
    """One eye per displayed frame, left then right, alternating on every :meth:`present`.

    ``emitter`` is called once per displayed frame with ``"left"`` or ``"right"`` after that eye
    is drawn and just before the swap that shows it (the order libnvstusb uses: the eye toggle,
    then the swap). A stereo pair therefore takes two calls. Without an emitter the frames still
    alternate (DLP-Link projectors and VESA-synced hubs need none)."""

    mode = "frame-sequential"

    def __init__(self, ctx, emitter: EmitterHook | None = None):
        super().__init__(ctx)
        self.emitter = emitter
        self.next_eye = "left"

    def present(self, scene, views, target, *, operator=False):
        eye = self.next_eye
        self._begin(scene, target)
        w, h = target.size
        self._draw(scene, views.eye(eye), (0, 0, w, h), operator)
        if self.emitter is not None:
            self.emitter(eye)
        target.swap()
        self.next_eye = "right" if eye == "left" else "left"


class QuadBufferPresenter(Presenter):
    """Quad-buffer stereo: on the window's default framebuffer, ``glDrawBuffer(GL_BACK_LEFT)``,
    clear, draw the left eye; ``glDrawBuffer(GL_BACK_RIGHT)``, clear, draw the right eye;
    ``glDrawBuffer(GL_BACK)``; one swap.

    moderngl has no call for the left/right buffers, but it only sets draw buffers on its own
    framebuffer objects, so a raw ``glDrawBuffer`` on the default framebuffer stays in force
    across its clears and draws. ``gl`` is anything with ``glDrawBuffer(mode)`` (default:
    PyOpenGL's ``OpenGL.GL``, imported on first use); tests pass a recording shim."""

    mode = "quad"
    eyes_per_present = 2

    def __init__(self, ctx, gl=None):
        super().__init__(ctx)
        self._gl = gl

    @property
    def gl(self):
        if self._gl is None:
            try:
                from OpenGL import GL
            except ImportError as err:
                raise RuntimeError(f"quad-buffer stereo needs PyOpenGL for glDrawBuffer ({err}); "
                                   "pip install PyOpenGL") from None
            self._gl = GL
        return self._gl

    def present(self, scene, views, target, *, operator=False):
        gl = self.gl
        fb = target.framebuffer
        fb.use()
        w, h = target.size
        r, g, b = scene.background
        for eye, buffer in (("left", GL_BACK_LEFT), ("right", GL_BACK_RIGHT)):
            gl.glDrawBuffer(buffer)
            fb.clear(r, g, b, 1.0, depth=1.0)
            self._draw(scene, views.eye(eye), (0, 0, w, h), operator)
        gl.glDrawBuffer(GL_BACK)
        target.swap()


def make_presenter(mode: str, ctx: moderngl.Context, *, emitter: EmitterHook | None = None,
                   gl=None) -> Presenter:
    """The presenter for ``mode`` (one of :data:`MODES`); ValueError naming the choices."""
    if mode == "mono":
        return MonoPresenter(ctx)
    if mode in ("side-by-side", "side-by-side-half"):
        return SideBySidePresenter(ctx, half=mode.endswith("-half"))
    if mode in ("top-bottom", "top-bottom-half"):
        return TopBottomPresenter(ctx, half=mode.endswith("-half"))
    if mode == "anaglyph":
        return AnaglyphPresenter(ctx)
    if mode == "frame-sequential":
        return FrameSequentialPresenter(ctx, emitter)
    if mode == "quad":
        return QuadBufferPresenter(ctx, gl)
    raise ValueError(f"unknown stereo mode {mode!r}: expected one of {', '.join(MODES)}")
