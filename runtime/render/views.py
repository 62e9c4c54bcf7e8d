"""Views: where each eye looks from and through what.

A :class:`View` is one eye's ``view`` (room -> eye, rigid) and ``projection`` (eye -> clip)
matrices plus the eye position, in :mod:`vrfighter.rig.projection`'s conventions (row-major, column
vectors). A :class:`StereoViews` is the left, right and centre (mono) eye of one frame.

- *Wall view* (:func:`wall_views`): the user's tracked eyes through one physical screen, with the
  off-axis projection of :func:`vrfighter.rig.projection.off_axis`. The screen's corners land on the image
  corners, so the picture lines up with the room.
- *Operator view* (:class:`OperatorCamera`): a third-person orbit camera for the supervisor's
  monitor or a laptop. Its stereo pair is the same off-axis construction through a virtual screen
  at the focus distance (parallel axes, zero parallax at the focus, no toe-in).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterator, Sequence

import numpy as np

from vrfighter.rig.projection import DEFAULT_FAR_M, DEFAULT_NEAR_M, off_axis

#: A typical adult interpupillary distance, metres.
DEFAULT_IPD_M = 0.064


@dataclass(frozen=True)
class Screen:
    """A flat rectangular screen in the room frame (metres): three corners, optional pixel size.

    Anything with ``lower_left``, ``lower_right`` and ``upper_left`` (such as the rig file's
    screens) can be used where a screen is expected; this one is for defaults and tests.
    """

    name: str
    lower_left: tuple[float, float, float]
    lower_right: tuple[float, float, float]
    upper_left: tuple[float, float, float]
    pixels: tuple[int, int] | None = None

    @property
    def upper_right(self) -> np.ndarray:
        """The fourth corner, ``lower_right + upper_left - lower_left``."""
        return (np.asarray(self.lower_right, float) + np.asarray(self.upper_left, float)
                - np.asarray(self.lower_left, float))


def screen_size_m(screen) -> tuple[float, float]:
    """``(width, height)`` of a screen in metres, from its corners."""
    pa = np.asarray(screen.lower_left, float)
    return (float(np.linalg.norm(np.asarray(screen.lower_right, float) - pa)),
            float(np.linalg.norm(np.asarray(screen.upper_left, float) - pa)))


@dataclass(frozen=True)
class View:
    """One eye: ``view`` (4, 4) room -> eye, ``projection`` (4, 4) eye -> clip, ``eye`` (3,)."""

    view: np.ndarray
    projection: np.ndarray
    eye: np.ndarray
    name: str = "mono"

    @property
    def view_projection(self) -> np.ndarray:
        """``projection @ view``: room -> clip."""
        return self.projection @ self.view

    def ndc(self, points) -> np.ndarray:
        """Room points ``(..., 3)`` -> normalized device coordinates ``(..., 3)`` (NaN behind the eye)."""
        p = np.asarray(points, dtype=np.float64)
        m = self.view_projection
        clip = p @ m[:, :3].T + m[:, 3]
        w = clip[..., 3:4]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(w > 0.0, clip[..., :3] / np.where(w > 0.0, w, 1.0), np.nan)

    def pixels(self, points, size: tuple[int, int]) -> np.ndarray:
        """Room points ``(..., 3)`` -> image coordinates ``(..., 2)`` in a ``size = (width,
        height)`` image stored top row first (as :func:`presenters.read_image` returns it): x from
        the left edge, y down from the top edge; the pixel holding a point is ``int(x), int(y)``."""
        ndc = self.ndc(points)
        w, h = size
        return np.stack([(ndc[..., 0] + 1.0) * 0.5 * w, (1.0 - ndc[..., 1]) * 0.5 * h], axis=-1)


@dataclass(frozen=True)
class StereoViews:
    """The three eyes of one frame: ``left``, ``right`` and ``mono`` (the centre eye)."""

    left: View
    right: View
    mono: View

    def __iter__(self) -> Iterator[View]:
        yield self.left
        yield self.right

    def eye(self, name: str) -> View:
        """The view called ``"left"``, ``"right"`` or ``"mono"``."""
        return {"left": self.left, "right": self.right, "mono": self.mono}[name]


def eye_positions(head: Sequence[float], right: Sequence[float] = (1.0, 0.0, 0.0),
                  ipd: float = DEFAULT_IPD_M) -> tuple[np.ndarray, np.ndarray]:
    """``(left_eye, right_eye)``: the head's eye centre offset by ``-/+ ipd/2`` along ``right``
    (the head's right direction in the room frame). The rig's head tracker gives eyes directly;
    this is for stills and tests."""
    head = np.asarray(head, dtype=np.float64)
    r = np.asarray(right, dtype=np.float64)
    r = r / np.linalg.norm(r)
    return head - 0.5 * ipd * r, head + 0.5 * ipd * r


def screen_view(screen, eye: Sequence[float], name: str = "mono", near: float = DEFAULT_NEAR_M,
                far: float = DEFAULT_FAR_M) -> View:
    """One eye through one screen (off-axis); ``ProjectionError`` if the eye is behind it."""
    m = off_axis(screen.lower_left, screen.lower_right, screen.upper_left, eye, near, far)
    return View(m.view, m.projection, np.asarray(m.eye, dtype=np.float64), name)


def wall_views(screen, left_eye: Sequence[float], right_eye: Sequence[float],
               near: float = DEFAULT_NEAR_M, far: float = DEFAULT_FAR_M) -> StereoViews:
    """The wall view of one screen: each eye (and their midpoint) through the screen's corners."""
    left_eye = np.asarray(left_eye, dtype=np.float64)
    right_eye = np.asarray(right_eye, dtype=np.float64)
    return StereoViews(screen_view(screen, left_eye, "left", near, far),
                       screen_view(screen, right_eye, "right", near, far),
                       screen_view(screen, 0.5 * (left_eye + right_eye), "mono", near, far))


# ---------------------------------------------------------------------------------------------
# operator camera

def look_at(eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0.0, 1.0, 0.0)
            ) -> np.ndarray:
    """Room -> camera (4, 4): the camera at ``eye`` looking at ``target``, ``up`` kept upward."""
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(right) < 1e-9:
        right = np.cross(forward, (0.0, 0.0, -1.0))
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = right, true_up, -forward
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_y: float, aspect: float, near: float, far: float) -> np.ndarray:
    """``gluPerspective``: symmetric frustum, vertical field of view ``fov_y`` radians."""
    f = 1.0 / math.tan(fov_y / 2.0)
    return np.array([
        [f / aspect, 0.0, 0.0, 0.0],
        [0.0, f, 0.0, 0.0],
        [0.0, 0.0, -(far + near) / (far - near), -2.0 * far * near / (far - near)],
        [0.0, 0.0, -1.0, 0.0],
    ])


@dataclass
class OperatorCamera:
    """An orbit camera around ``target`` (room frame): ``yaw`` about +Y from the +Z axis, ``pitch``
    above the horizontal, ``distance`` metres, vertical field of view ``fov_y`` radians.

    The default looks across the space between the wall and the user from the right, behind the
    user's shoulder and high enough to see the floor grid, the fighter behind the wall and the
    user's head in front of it.
    The caller turns window events into :meth:`orbit`, :meth:`dolly` and :meth:`pan` calls.
    """

    target: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.1, 0.25]))
    yaw: float = math.radians(62.0)
    pitch: float = math.radians(16.0)
    distance: float = 5.4
    fov_y: float = math.radians(45.0)
    near: float = 0.05
    far: float = 100.0

    @property
    def position(self) -> np.ndarray:
        """The camera's position in the room frame."""
        cp = math.cos(self.pitch)
        offset = np.array([cp * math.sin(self.yaw), math.sin(self.pitch), cp * math.cos(self.yaw)])
        return np.asarray(self.target, dtype=np.float64) + self.distance * offset

    def orbit(self, d_yaw: float, d_pitch: float) -> None:
        """Turn about the target by ``d_yaw`` and ``d_pitch`` radians (pitch kept within +-85 deg)."""
        self.yaw += d_yaw
        limit = math.radians(85.0)
        self.pitch = min(max(self.pitch + d_pitch, -limit), limit)

    def dolly(self, factor: float) -> None:
        """Scale the distance to the target by ``factor`` (kept within 0.2 m .. 50 m)."""
        self.distance = min(max(self.distance * factor, 0.2), 50.0)

    def pan(self, dx: float, dy: float) -> None:
        """Move the target by ``dx`` metres along the camera's right and ``dy`` along its up."""
        m = look_at(self.position, self.target)
        self.target = np.asarray(self.target, dtype=np.float64) + dx * m[0, :3] + dy * m[1, :3]

    def focus_screen(self, aspect: float) -> Screen:
        """The virtual screen through the target, facing the camera and filling the field of view."""
        m = look_at(self.position, self.target)
        right, up = m[0, :3], m[1, :3]
        half_h = self.distance * math.tan(self.fov_y / 2.0)
        half_w = half_h * aspect
        centre = np.asarray(self.target, dtype=np.float64)
        return Screen("operator-focus", tuple(centre - half_w * right - half_h * up),
                      tuple(centre + half_w * right - half_h * up),
                      tuple(centre - half_w * right + half_h * up))

    def view(self, aspect: float) -> View:
        """The mono view for an image of width/height ``aspect``."""
        return View(look_at(self.position, self.target),
                    perspective(self.fov_y, aspect, self.near, self.far), self.position, "mono")

    def views(self, aspect: float, ipd: float = DEFAULT_IPD_M) -> StereoViews:
        """Left, right and mono views; the pair has zero parallax at the target's distance."""
        m = look_at(self.position, self.target)
        left, right = eye_positions(self.position, m[0, :3], ipd)
        screen = self.focus_screen(aspect)
        mono = self.view(aspect)
        return StereoViews(screen_view(screen, left, "left", self.near, self.far),
                           screen_view(screen, right, "right", self.near, self.far), mono)

