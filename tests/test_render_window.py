"""Windowed mode under X11, on a virtual X server (Xvfb, started here; skipped without it): the
STEREO refusal and its fallback, window events delivered to the caller, a frame drawn in a
window.

Input is sent as real X events (XSendEvent through libX11 on glfw's own display connection), so
glfw's X11 event path is the one exercised."""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import select
import shutil
import signal
import subprocess
import tempfile
import time

import numpy as np
import pytest

glfw = pytest.importorskip("glfw")

from vrfighter.runtime.render import window as window_module  # noqa: E402
from vrfighter.runtime.render.context import open_display  # noqa: E402
from vrfighter.runtime.render.presenters import make_presenter, read_image  # noqa: E402
from vrfighter.runtime.render.scene import BACKGROUND, CHARACTER_COLOURS, FighterPose, Scene, SceneState  # noqa: E402
from vrfighter.runtime.render.still import default_rig, mannequin  # noqa: E402
from vrfighter.runtime.render.views import StereoViews, wall_views  # noqa: E402
from vrfighter.runtime.render.window import (CloseEvent, KeyEvent, ResizeEvent, StereoUnavailable, Window,  # noqa: E402
                                   terminate_glfw)


def _die_with_parent() -> None:
    """In the Xvfb child: SIGTERM when this test process ends, however it ends (Linux)."""
    try:
        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _wait_for_display(name: str, timeout: float) -> bool:
    """Until a client can connect: Xvfb reports its display number slightly before that."""
    path = ctypes.util.find_library("X11")
    if path is None:
        time.sleep(1.0)
        return True
    x11 = ctypes.CDLL(path)
    x11.XOpenDisplay.restype = ctypes.c_void_p
    x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        display = x11.XOpenDisplay(name.encode())
        if display:
            x11.XCloseDisplay(display)
            return True
        time.sleep(0.05)
    return False


@pytest.fixture(scope="module")
def xvfb():
    """A private Xvfb display for this module (DISPLAY set while it runs)."""
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb is not installed (Debian: apt-get install xvfb xauth; .ci/run installs it)")
    read_fd, write_fd = os.pipe()
    # stderr to a file: Xvfb's keyboard-map warnings would fill a pipe and stall the server
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen([exe, "-displayfd", str(write_fd), "-screen", "0", "1280x720x24",
                             "-nolisten", "tcp", "-noreset"], pass_fds=(write_fd,),
                            stdout=subprocess.DEVNULL, stderr=log, preexec_fn=_die_with_parent)
    os.close(write_fd)
    # Xvfb writes the number, then "\n" in a second write: read both before closing the pipe,
    # or that second write fails and the server exits
    text = b""
    deadline = time.monotonic() + 15.0
    while not text.endswith(b"\n") and time.monotonic() < deadline:
        ready, _, _ = select.select([read_fd], [], [], max(0.0, deadline - time.monotonic()))
        chunk = os.read(read_fd, 64) if ready else b""
        if not chunk:
            break
        text += chunk
    os.close(read_fd)
    number = text.decode().strip() if text.endswith(b"\n") else ""
    if not number:
        proc.kill()
        proc.wait(timeout=5)
        log.seek(0)
        pytest.skip(f"Xvfb did not start: {log.read().decode(errors='replace')[-500:]}")
    if not _wait_for_display(f":{number}", 15.0):
        proc.kill()
        proc.wait(timeout=5)
        log.seek(0)
        pytest.skip(f"Xvfb :{number} accepted no connection within 15 s: "
                    f"{log.read().decode(errors='replace')[-800:]!r}")
    previous = os.environ.get("DISPLAY")
    os.environ["DISPLAY"] = f":{number}"
    yield os.environ["DISPLAY"]
    terminate_glfw()
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
    log.close()
    if previous is None:
        os.environ.pop("DISPLAY", None)
    else:
        os.environ["DISPLAY"] = previous


# --- X events through libX11 -------------------------------------------------------------------

class _XKeyEvent(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("serial", ctypes.c_ulong), ("send_event", ctypes.c_int),
                ("display", ctypes.c_void_p), ("window", ctypes.c_ulong), ("root", ctypes.c_ulong),
                ("subwindow", ctypes.c_ulong), ("time", ctypes.c_ulong), ("x", ctypes.c_int),
                ("y", ctypes.c_int), ("x_root", ctypes.c_int), ("y_root", ctypes.c_int),
                ("state", ctypes.c_uint), ("keycode", ctypes.c_uint), ("same_screen", ctypes.c_int)]


class _XClientMessageEvent(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("serial", ctypes.c_ulong), ("send_event", ctypes.c_int),
                ("display", ctypes.c_void_p), ("window", ctypes.c_ulong),
                ("message_type", ctypes.c_ulong), ("format", ctypes.c_int), ("l", ctypes.c_long * 5)]


class _XEvent(ctypes.Union):
    _fields_ = [("xkey", _XKeyEvent), ("xclient", _XClientMessageEvent), ("pad", ctypes.c_long * 24)]


KEY_PRESS, KEY_RELEASE, CLIENT_MESSAGE = 2, 3, 33
KEY_PRESS_MASK, KEY_RELEASE_MASK = 1 << 0, 1 << 1


class X11:
    """Just enough libX11 to send a window key and close events, on glfw's display connection."""

    def __init__(self, window: Window):
        path = ctypes.util.find_library("X11")
        if path is None:
            pytest.skip("libX11 not found")
        self.lib = ctypes.CDLL(path)
        self.lib.XInternAtom.restype = ctypes.c_ulong
        self.lib.XInternAtom.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int]
        self.lib.XStringToKeysym.restype = ctypes.c_ulong
        self.lib.XStringToKeysym.argtypes = [ctypes.c_char_p]
        self.lib.XKeysymToKeycode.restype = ctypes.c_ubyte
        self.lib.XKeysymToKeycode.argtypes = [ctypes.c_void_p, ctypes.c_ulong]
        self.lib.XSendEvent.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_int, ctypes.c_long,
                                        ctypes.POINTER(_XEvent)]
        self.lib.XDefaultRootWindow.restype = ctypes.c_ulong
        self.lib.XDefaultRootWindow.argtypes = [ctypes.c_void_p]
        self.lib.XFlush.argtypes = [ctypes.c_void_p]
        display = glfw.get_x11_display()
        self.display = ctypes.cast(display, ctypes.c_void_p).value
        self.window = int(glfw.get_x11_window(window.handle))

    def key(self, name: bytes, press: bool = True) -> None:
        event = _XEvent()
        k = event.xkey
        k.type = KEY_PRESS if press else KEY_RELEASE
        k.send_event = 1
        k.display = self.display
        k.window = self.window
        k.root = self.lib.XDefaultRootWindow(self.display)
        k.keycode = self.lib.XKeysymToKeycode(self.display, self.lib.XStringToKeysym(name))
        k.same_screen = 1
        mask = KEY_PRESS_MASK if press else KEY_RELEASE_MASK
        self.lib.XSendEvent(self.display, self.window, 0, mask, ctypes.byref(event))
        self.lib.XFlush(self.display)

    def close_request(self) -> None:
        """What a window manager sends when the user clicks the close button."""
        event = _XEvent()
        c = event.xclient
        c.type = CLIENT_MESSAGE
        c.send_event = 1
        c.display = self.display
        c.window = self.window
        c.message_type = self.lib.XInternAtom(self.display, b"WM_PROTOCOLS", 0)
        c.format = 32
        c.l[0] = self.lib.XInternAtom(self.display, b"WM_DELETE_WINDOW", 0)
        self.lib.XSendEvent(self.display, self.window, 0, 0, ctypes.byref(event))
        self.lib.XFlush(self.display)


def events_until(window, kind, timeout=3.0):
    """Poll until an event of ``kind`` arrives; returns everything polled."""
    seen = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        seen += window.poll_events(timeout=0.05)
        if any(isinstance(e, kind) for e in seen):
            break
    return seen


# --- tests -------------------------------------------------------------------------------------

def test_stereo_window_is_refused_on_mesa_with_glfws_reason(xvfb):
    try:
        window = Window.open((160, 120), "stereo probe", stereo=True)
    except StereoUnavailable as err:
        assert err.reason  # glfw's own words, e.g. "GLX: Failed to find a suitable GLXFBConfig"
        assert "GLXFBConfig" in err.reason or "stereo" in err.reason.lower()
        return
    window.close()
    pytest.skip("this X server offers quad-buffer stereo visuals (not Mesa/Xvfb)")


def test_quad_falls_back_along_the_chain_with_one_log_line(xvfb, caplog):
    with caplog.at_level(logging.INFO, logger="vrfighter.render"):
        display = open_display("quad", (160, 120), title="fallback")
    try:
        lines = [r.getMessage() for r in caplog.records if r.name == "vrfighter.render"]
        assert len(lines) == 1
        if display.mode == "quad":
            pytest.skip("this X server offers quad-buffer stereo")
        assert display.mode == "mono" and display.requested == "quad"
        assert "'quad' unavailable" in lines[0] and "using 'mono'" in lines[0]
        assert "needs an emitter" in lines[0]
        assert not display.window.stereo
    finally:
        display.window.close()
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="vrfighter.render"):
        display = open_display("quad", (160, 120), title="fallback", emitter=True)
    try:
        assert display.mode == "frame-sequential"
        assert len([r for r in caplog.records if r.name == "vrfighter.render"]) == 1
    finally:
        display.window.close()


def test_keys_resizes_and_close_requests_come_back_as_events(xvfb):
    window = Window.open((200, 150), "events", vsync=False)
    try:
        x = X11(window)
        window.poll_events(timeout=0.1)  # drain the map/expose noise
        x.key(b"a", press=True)
        x.key(b"a", press=False)
        seen = events_until(window, KeyEvent)
        seen += events_until(window, KeyEvent, timeout=0.3)
        keys = [e for e in seen if isinstance(e, KeyEvent)]
        assert keys and keys[0].key == glfw.KEY_A and keys[0].action == "press"
        assert any(e.action == "release" and e.key == glfw.KEY_A for e in keys)

        glfw.set_window_size(window.handle, 240, 180)
        seen = events_until(window, ResizeEvent)
        resizes = [e for e in seen if isinstance(e, ResizeEvent)]
        assert resizes and (resizes[-1].width, resizes[-1].height) == (240, 180)
        assert window.size == (240, 180)

        x.close_request()
        seen = events_until(window, CloseEvent)
        assert any(isinstance(e, CloseEvent) for e in seen)
        # the renderer does not act on it: the window is still open until the caller closes it
        assert window.should_close and window.handle is not None
        window.swap()
    finally:
        window.close()
    assert window.handle is None


def test_a_frame_is_drawn_into_the_window(xvfb):
    window = Window.open((160, 120), "frame", vsync=False)
    try:
        rig = default_rig()
        positions, parents = mannequin(rig.fighter_position)
        scene = Scene(window.ctx, rig.screens, grid=False)
        scene.update(SceneState([FighterPose(positions, parents)]))
        views = wall_views(rig.screens[0], rig.left_eye, rig.right_eye)
        target = window.target()

        class NoSwap:  # read the back buffer before it is shown
            framebuffer, size = target.framebuffer, target.size

            def swap(self):
                pass

        make_presenter("mono", window.ctx).present(scene, views, NoSwap())
        image = read_image(window.ctx.screen, window.size)
        x, y = views.mono.pixels(positions[0], window.size)
        pixel = image[int(y), int(x)].astype(float)
        colour = np.asarray(CHARACTER_COLOURS["default"])
        assert pixel @ colour / (np.linalg.norm(pixel) * np.linalg.norm(colour)) > 0.999
        bg = np.round(np.asarray(BACKGROUND) * 255)
        assert (image[:5, :5] == bg).all()
        target.swap()
        assert isinstance(StereoViews(views.left, views.right, views.mono), StereoViews)
        scene.release()
    finally:
        window.close()


def test_no_display_gives_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setattr(window_module, "_initialised", False)
    with pytest.raises(window_module.WindowError, match="DISPLAY"):
        window_module.init_glfw()


def test_a_windowed_session_takes_window_keys_and_ends_on_close(xvfb, mocap_dir, tmp_path):
    """`vrfighter run --sim` with a display: the operator view in a window, the rig's keys in
    the window (D = right_punch in the laptop rig), and the close button ends the session."""
    from vrfighter.runtime.app.session import Session, SessionOptions
    from vrfighter.runtime.app.sessionlog import read_log
    sent = {}

    def on_frame(session, k, t):
        x = sent.get("x") or X11(session.window)
        sent["x"] = x
        if t > 1.5 and "key" not in sent:
            x.key(b"d", press=True)
            x.key(b"d", press=False)
            sent["key"] = t
        if t > 4.0 and "close" not in sent:
            x.close_request()
            sent["close"] = t
        if t > 8.0:
            session.stop("test timeout")

    options = SessionOptions(rig="laptop", sim=True, headless=False, data_dir=str(mocap_dir), character="man",
                             log_path=str(tmp_path / "window.jsonl"), console=False, devices=False)
    result = Session(options, on_frame=on_frame).run()
    assert result.render.startswith("window") and "operator" in result.render
    assert result.stop_reason == "window closed"
    log = read_log(result.log_path, strict=True)
    (start,) = log.events("strike_start")
    assert start["limb"] == "right_hand" and start["source"] == "window"
    assert len(log.events("hit")) == 1 and log.events("hit")[0]["error_m"] <= 0.03
