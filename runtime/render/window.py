"""A glfw window under X11 with a moderngl context, whose input comes back to the caller as events.

The renderer never reacts to input: :meth:`Window.poll_events` returns what happened since the
last call (:class:`KeyEvent`, :class:`ResizeEvent`, :class:`CloseEvent`, mouse events) and the
application decides (quit, orbit the operator camera, switch character, ...). A close request
only sets :attr:`Window.should_close` and queues a :class:`CloseEvent`; the window stays open
until the caller calls :meth:`Window.close`.

Stereo (quad-buffer) windows: glfw's ``STEREO`` hint is a hard constraint. On Mesa (and GPUs
without quad buffer) window creation fails with ``GLX: Failed to find a suitable GLXFBConfig``;
with glfw's default error reporting that is only a warning and a NULL window, so this module
raises glfw errors during creation and checks the handle, and turns either into
:class:`StereoUnavailable` carrying glfw's message. A window that opens but reports
``GL_STEREO`` 0 counts as refused too.
"""

from __future__ import annotations

import os
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass

import moderngl

try:
    import glfw
except ImportError:  # pragma: no cover - glfw is a dependency; a missing libglfw is reported below
    glfw = None


class WindowError(RuntimeError):
    """No window: no X display, glfw missing, or window/context creation failed."""


class StereoUnavailable(WindowError):
    """A quad-buffer stereo window was refused; ``reason`` says why (glfw's own words)."""

    def __init__(self, reason: str):
        super().__init__(f"no quad-buffer stereo window: {reason}")
        self.reason = reason


@dataclass(frozen=True)
class KeyEvent:
    """A key went down, up or repeated. ``key`` is the glfw key code (``glfw.KEY_ESCAPE``...),
    ``name`` its printable name when it has one, ``action`` ``"press"``/``"release"``/``"repeat"``,
    ``mods`` glfw's modifier bits (``glfw.MOD_SHIFT``...)."""

    key: int
    scancode: int
    action: str
    mods: int
    name: str | None = None


@dataclass(frozen=True)
class ResizeEvent:
    """The framebuffer is now ``width`` x ``height`` pixels."""

    width: int
    height: int


@dataclass(frozen=True)
class CloseEvent:
    """The user asked to close the window (window manager close button, Alt-F4, ...)."""


@dataclass(frozen=True)
class MouseButtonEvent:
    """A mouse button (glfw ``MOUSE_BUTTON_*``) went ``"press"`` or ``"release"``."""

    button: int
    action: str
    mods: int


@dataclass(frozen=True)
class CursorEvent:
    """The cursor is at ``x``, ``y`` (screen pixels from the window's top-left)."""

    x: float
    y: float


@dataclass(frozen=True)
class ScrollEvent:
    """The wheel or touchpad scrolled by ``dx``, ``dy``."""

    dx: float
    dy: float


Event = KeyEvent | ResizeEvent | CloseEvent | MouseButtonEvent | CursorEvent | ScrollEvent

_ACTIONS = {0: "release", 1: "press", 2: "repeat"}
_initialised = False


@contextmanager
def _glfw_errors_raise():
    """glfw errors as ``glfw.GLFWError`` exceptions inside the block (default: warnings)."""
    previous = glfw.ERROR_REPORTING
    glfw.ERROR_REPORTING = "raise"
    try:
        yield
    finally:
        glfw.ERROR_REPORTING = previous


def init_glfw() -> None:
    """Initialise glfw once on the X11 platform; :class:`WindowError` naming the cause if it fails."""
    global _initialised
    if _initialised:
        return
    if glfw is None:
        raise WindowError("the glfw package is not installed (pip install glfw)")
    if not os.environ.get("DISPLAY"):
        raise WindowError("no X display: DISPLAY is not set (run on the X11 desktop, or under "
                          "xvfb-run for a virtual one); render-still works without a display")
    with _glfw_errors_raise():
        try:
            if hasattr(glfw, "PLATFORM_X11"):
                glfw.init_hint(glfw.PLATFORM, glfw.PLATFORM_X11)
            ok = glfw.init()
        except glfw.GLFWError as err:
            raise WindowError(f"glfw could not start: {err}") from None
    if not ok:
        raise WindowError("glfw could not start (glfw.init() returned false)")
    _initialised = True


def terminate_glfw() -> None:
    """Close every window and shut glfw down (tests, or the end of the program)."""
    global _initialised
    if _initialised:
        glfw.terminate()
        _initialised = False


def release_current_egl() -> None:
    """Make no EGL context current on this thread (a headless context made earlier, say).

    libglvnd keeps one current context per thread across EGL and GLX; with a (released but still
    current) EGL context, ``glXMakeCurrent`` for a new window fails with an X BadAccess error,
    which Xlib's default handler turns into process exit. Harmless when EGL was never used."""
    import ctypes
    import ctypes.util

    path = ctypes.util.find_library("EGL")
    if path is None:
        return
    try:
        egl = ctypes.CDLL(path)
        egl.eglGetCurrentDisplay.restype = ctypes.c_void_p
        egl.eglMakeCurrent.argtypes = [ctypes.c_void_p] * 4
        display = egl.eglGetCurrentDisplay()
        if display:
            egl.eglMakeCurrent(display, None, None, None)
    except (OSError, AttributeError):
        pass


def _hints(stereo: bool, visible: bool, samples: int) -> None:
    glfw.default_window_hints()
    glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
    glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
    glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
    glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
    glfw.window_hint(glfw.DOUBLEBUFFER, True)
    glfw.window_hint(glfw.DEPTH_BITS, 24)
    glfw.window_hint(glfw.SAMPLES, samples)
    glfw.window_hint(glfw.VISIBLE, visible)
    glfw.window_hint(glfw.STEREO, stereo)


class Window:
    """A glfw window with its own moderngl context (current on the calling thread).

    Open with :meth:`open`. ``ctx`` is the moderngl context, ``stereo`` whether the default
    framebuffer has left/right back buffers, ``handle`` the glfw window.
    """

    def __init__(self, handle, ctx: moderngl.Context, stereo: bool, vsync: bool):
        self.handle = handle
        self.ctx = ctx
        self.stereo = stereo
        self.vsync = vsync
        self._events: deque = deque()
        glfw.set_key_callback(handle, self._on_key)
        glfw.set_framebuffer_size_callback(handle, self._on_resize)
        glfw.set_window_close_callback(handle, self._on_close)
        glfw.set_mouse_button_callback(handle, self._on_mouse_button)
        glfw.set_cursor_pos_callback(handle, self._on_cursor)
        glfw.set_scroll_callback(handle, self._on_scroll)

    @classmethod
    def open(cls, size: tuple[int, int] = (1280, 720), title: str = "vrfighter", *,
             stereo: bool = False, fullscreen: bool = False, monitor: int = 0,
             vsync: bool = True, visible: bool = True, samples: int = 0) -> "Window":
        """Open a window of ``size`` pixels (``fullscreen``: on monitor number ``monitor`` at its
        current mode). ``stereo`` asks for quad-buffer stereo and raises
        :class:`StereoUnavailable` when it is refused; other failures raise :class:`WindowError`.
        ``vsync`` swaps on vertical blank (swap interval 1)."""
        init_glfw()
        release_current_egl()
        handle = None
        with _glfw_errors_raise():
            try:
                target_monitor = None
                if fullscreen:
                    monitors = glfw.get_monitors()
                    if not monitors:
                        raise WindowError("fullscreen: no monitor found")
                    target_monitor = monitors[min(monitor, len(monitors) - 1)]
                    mode = glfw.get_video_mode(target_monitor)
                    size = (mode.size.width, mode.size.height)
                _hints(stereo, visible, samples)
                handle = glfw.create_window(int(size[0]), int(size[1]), title, target_monitor, None)
            except glfw.GLFWError as err:
                if stereo:
                    raise StereoUnavailable(str(err)) from None
                raise WindowError(f"glfw could not create the window: {err}") from None
        if not handle:
            if stereo:
                raise StereoUnavailable("glfw returned no window for the STEREO hint")
            raise WindowError("glfw could not create the window")
        glfw.make_context_current(handle)
        glfw.swap_interval(1 if vsync else 0)
        try:
            ctx = moderngl.create_context(require=330)
        except Exception as err:
            glfw.destroy_window(handle)
            raise WindowError(f"no OpenGL 3.3 context in the window: {err}") from None
        has_stereo = bool(ctx.info.get("GL_STEREO", False))
        if stereo and not has_stereo:
            ctx.release()
            glfw.destroy_window(handle)
            raise StereoUnavailable("the window opened without left/right buffers (GL_STEREO is 0)")
        return cls(handle, ctx, has_stereo, vsync)

    # -- events -----------------------------------------------------------------------------

    def _on_key(self, _window, key, scancode, action, mods):
        try:
            name = glfw.get_key_name(key, scancode)
        except Exception:  # some keys have no layout name; never fail inside a callback
            name = None
        if isinstance(name, bytes):
            name = name.decode("utf-8", "replace")
        self._events.append(KeyEvent(int(key), int(scancode), _ACTIONS.get(action, str(action)),
                                     int(mods), name))

    def _on_resize(self, _window, width, height):
        self._events.append(ResizeEvent(int(width), int(height)))

    def _on_close(self, _window):
        self._events.append(CloseEvent())

    def _on_mouse_button(self, _window, button, action, mods):
        self._events.append(MouseButtonEvent(int(button), _ACTIONS.get(action, str(action)), int(mods)))

    def _on_cursor(self, _window, x, y):
        self._events.append(CursorEvent(float(x), float(y)))

    def _on_scroll(self, _window, dx, dy):
        self._events.append(ScrollEvent(float(dx), float(dy)))

    def poll_events(self, timeout: float | None = None) -> list[Event]:
        """Process pending window-system events and return them, oldest first (``timeout``
        seconds: wait that long for the first one)."""
        if timeout is None:
            glfw.poll_events()
        else:
            glfw.wait_events_timeout(timeout)
        events = list(self._events)
        self._events.clear()
        return events

    # -- frame ------------------------------------------------------------------------------

    @property
    def size(self) -> tuple[int, int]:
        """The framebuffer size in pixels (what the viewport spans)."""
        w, h = glfw.get_framebuffer_size(self.handle)
        return int(w), int(h)

    @property
    def should_close(self) -> bool:
        """True once a close was requested (the caller decides whether to :meth:`close`)."""
        return bool(glfw.window_should_close(self.handle))

    def make_current(self) -> None:
        glfw.make_context_current(self.handle)

    def swap(self) -> None:
        """Show the back buffer(s) (waits for vertical blank when ``vsync``)."""
        glfw.swap_buffers(self.handle)

    def target(self):
        """This window's default framebuffer as a presenter target."""
        from .presenters import WindowTarget
        return WindowTarget(self)

    def close(self) -> None:
        """Destroy the window and its context."""
        if self.handle is not None:
            self.ctx.release()
            glfw.destroy_window(self.handle)
            self.handle = None
