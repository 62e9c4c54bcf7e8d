"""GL contexts, and the choice of stereo mode when the display cannot do the one asked for.

Headless (:func:`create_headless_context`): EGL on Mesa's llvmpipe needs no display, so tests,
stills and benchmarks run anywhere with ``libegl1 libgl1``; with a ``DISPLAY`` the X11 (GLX)
standalone context is tried next.

Windowed (:func:`open_display`): the requested mode's window, with this fallback chain when a
quad-buffer stereo window is refused (Mesa, or a GPU without quad buffer)::

    quad -> frame-sequential (only when an emitter hook is configured) -> mono

Frame-sequential is only worth it with something that shutters the glasses in step (the USB
emitter); without one, the frames would flicker between eyes for nobody, so the chain ends at
mono. Callers may give their own chain (``fallback=("side-by-side", "mono")`` for projectors
that take a side-by-side signal). Exactly one log line says what was chosen and why.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from typing import Sequence

import moderngl

from .presenters import MODES

log = logging.getLogger("vrfighter.render")

#: What ``quad`` falls back to, in order, when no stereo window can be made.
FALLBACK_CHAIN: tuple[str, ...] = ("frame-sequential", "mono")


class RenderContextError(RuntimeError):
    """No OpenGL context could be created; the message lists each attempt and the fix."""


def create_headless_context(require: int = 330) -> moderngl.Context:
    """A standalone (offscreen) OpenGL context: EGL first, then X11/GLX if ``DISPLAY`` is set.

    Raises :class:`RenderContextError` naming every attempt's error and the Debian packages."""
    attempts = [("egl", dict(backend="egl"))]
    if os.environ.get("DISPLAY"):
        attempts.append(("x11", {}))
    errors = []
    for name, kwargs in attempts:
        try:
            return moderngl.create_context(standalone=True, require=require, **kwargs)
        except Exception as err:  # glcontext raises plain Exception
            errors.append(f"{name}: {err}")
    raise RenderContextError("no headless OpenGL context (" + "; ".join(errors) + "). On Debian: "
                             "apt-get install libegl1 libgl1")


#: Multisampling asked of windows and offscreen targets (fewer when the context offers fewer).
DEFAULT_SAMPLES = 4


def msaa_samples(ctx: moderngl.Context, wanted: int = DEFAULT_SAMPLES) -> int:
    """Samples per pixel to ask for: ``wanted`` if the context offers it, else the most it
    offers, 0 (no multisampling) when that is fewer than 2 or the query fails."""
    try:
        offered = int(ctx.max_samples)
    except Exception:  # a context without the query: no multisampling, silently
        return 0
    samples = min(int(wanted), offered)
    return samples if samples >= 2 else 0


def describe_context(ctx: moderngl.Context) -> str:
    """``renderer, GL version`` of a context, for logs and benchmark notes."""
    info = ctx.info
    return f"{info.get('GL_RENDERER', '?')}, OpenGL {info.get('GL_VERSION', '?')}"


def fallback_mode(requested: str, reason: str, *, emitter: bool,
                  chain: Sequence[str] = FALLBACK_CHAIN) -> tuple[str, str]:
    """The first usable mode of ``chain`` after ``requested`` failed for ``reason``.

    ``emitter``: whether an emitter hook is configured (frame-sequential needs one here).
    Returns ``(mode, log line)``."""
    skipped = []
    for mode in chain:
        if mode not in MODES or mode == requested:
            continue
        if mode == "frame-sequential" and not emitter:
            skipped.append("frame-sequential needs an emitter and none is configured")
            continue
        if mode == "quad":
            continue
        why = f"; {'; '.join(skipped)}" if skipped else ""
        line = (f"render: stereo mode {requested!r} unavailable ({reason}); using {mode!r}{why} "
                f"[fallback chain: {' -> '.join((requested, *chain))}]")
        return mode, line
    return "mono", (f"render: stereo mode {requested!r} unavailable ({reason}); using 'mono' "
                    f"(nothing else in the chain {list(chain)} is usable)")


@dataclass
class Display:
    """An opened window and the presenter mode it runs: ``mode`` may differ from ``requested``
    (see :data:`FALLBACK_CHAIN`); ``reason`` is the line that was logged."""

    window: object
    mode: str
    requested: str
    reason: str


def open_display(mode: str, size: tuple[int, int] = (1280, 720), *, title: str = "vrfighter",
                 emitter: bool = False, fallback: Sequence[str] = FALLBACK_CHAIN,
                 fullscreen: bool = False, monitor: int = 0, visible: bool = True,
                 logger: logging.Logger | None = None) -> Display:
    """Open the window for stereo ``mode``, falling back along ``fallback`` when a quad-buffer
    window is refused. Logs one line (warning on a fallback, info otherwise). Other window
    failures raise :class:`window.WindowError`."""
    from .window import StereoUnavailable, Window

    logger = logger or log
    if mode not in MODES:
        raise ValueError(f"unknown stereo mode {mode!r}: expected one of {', '.join(MODES)}")
    vsync = True
    if mode == "quad":
        try:
            window = Window.open(size, title, stereo=True, fullscreen=fullscreen, monitor=monitor,
                                 vsync=vsync, visible=visible, samples=DEFAULT_SAMPLES)
        except StereoUnavailable as err:
            chosen, line = fallback_mode(mode, err.reason, emitter=emitter, chain=fallback)
            logger.warning(line)
            window = Window.open(size, title, stereo=False, fullscreen=fullscreen, monitor=monitor,
                                 vsync=vsync, visible=visible, samples=DEFAULT_SAMPLES)
            return Display(window, chosen, mode, line)
        line = f"render: stereo mode 'quad' (quad-buffer window: {describe_context(window.ctx)})"
        logger.info(line)
        return Display(window, mode, mode, line)
    window = Window.open(size, title, stereo=False, fullscreen=fullscreen, monitor=monitor,
                         vsync=vsync, visible=visible, samples=DEFAULT_SAMPLES)
    line = f"render: stereo mode {mode!r} as requested ({describe_context(window.ctx)})"
    logger.info(line)
    return Display(window, mode, mode, line)
