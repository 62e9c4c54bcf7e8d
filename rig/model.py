"""The rig as data: frozen dataclasses for one rig file's sections, and their vocabulary.

Read from and written to TOML by :mod:`vrfighter.rig.validate` and :mod:`vrfighter.rig.writer`
(the schema and the public entry points are in :mod:`vrfighter.rig.rigfile`). Units are in the
field names (``_m`` metres, ``_mm`` millimetres, ``_s`` seconds, ``_hz`` hertz); room positions are
in the room frame of ``architecture.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .filters import OneEuroConfig
from .geometry import RigidTransform

SCHEMA_VERSION = 1

PRESENTERS = ("quad", "frame-sequential", "side-by-side", "side-by-side-half", "top-bottom",
              "anaglyph", "mono")
CALIBRATION_MODES = ("normal", "powerwall")
HEAD_SOURCES = ("auto", "6d", "3d")
#: The supervisor commands (mirrors ``vrfighter.drivers.keypad.Command``); ``select_character N`` takes N >= 1.
SUPERVISOR_COMMANDS = ("left_punch", "right_punch", "left_kick", "right_kick", "next_character",
                       "previous_character", "select_character", "toggle_follow", "toggle_pause",
                       "mark", "reset_position", "quit")
DEFAULT_SUPERVISOR_KEYS = {
    "A": "left_punch", "D": "right_punch", "Z": "left_kick", "C": "right_kick",
    "PAGE_DOWN": "next_character", "PAGE_UP": "previous_character",
    "F": "toggle_follow", "SPACE": "toggle_pause", "M": "mark", "R": "reset_position", "Q": "quit",
    **{str(n): f"select_character {n}" for n in range(1, 10)},
}

#: Tracker up axis (in tracker coordinates) per calibration mode, and the default rotation.
MODE_UP = {"normal": (0.0, 0.0, 1.0), "powerwall": (0.0, 1.0, 0.0)}
MODE_ROTATION = {
    "powerwall": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    # Normal (Z up), calibration angle's long arm along the wall: tracker Y points into the wall
    "normal": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),
}


# device tables: field -> kind; these are the fields the drivers document (drivers/*.py)
DEVICE_FIELDS: dict[str, dict[str, str]] = {
    "emitter": {"kind": "str", "firmware": "str", "refresh_hz": "float", "vendor_id": "u16",
                "product_id": "u16", "swap_eyes": "bool"},
    "keypad": {"path": "str", "vendor_id": "u16", "product_id": "u16", "serial": "str",
               "backend": "str", "report_id": "byte", "repeat_delay_s": "float",
               "repeat_interval_s": "float", "keys": "keytable"},
    "trigger": {"port": "str", "baudrate": "int", "xonxoff": "bool", "rtscts": "bool",
                "pulse_s": "float", "reset_code": "byte", "codes": "codetable"},
}
DEVICE_CHOICES = {("emitter", "kind"): ("nvstusb", "none"), ("keypad", "backend"): ("libusb", "hidraw")}

Vec3 = tuple[float, float, float]

DEFAULT_GLASSES_MM = (
    (-92.2, -33.8, 12.8),   # left temple
    (76.8, -35.8, 16.8),    # right temple
    (-40.2, 26.2, -6.2),    # tree, left
    (53.8, 0.2, -21.2),     # tree, right front
    (1.8, 43.2, -2.2),      # tree, top
)
"""The shipped five-marker layout, mm in the glasses frame, centroid at the origin: two markers on
the temple arms, three on a small tree above the bridge, placed so that the ten pairwise distances
differ by at least 11 mm (a constellation is identified by that signature, like an ART target)."""


@dataclass(frozen=True)
class TrackerConfig:
    """Where the tracker's data comes from and how its frame relates to the room."""

    port: int = 5000
    calibration: str = "powerwall"
    glasses_body_id: int = 0
    multicast_group: str | None = None
    interface: str | None = None
    allowed_hosts: tuple[str, ...] = ()
    controller: str | None = None
    command_port: int = 50105
    rate_hz: float = 60.0
    to_room: RigidTransform = field(default_factory=RigidTransform)
    #: the addresses the receiver accepts, resolved when the rig file loads (``allowed_hosts``,
    #: else the ``controller``; ``("any",)`` for an explicit ``allowed_hosts = ["any"]``); None:
    #: not resolved (a TrackerConfig made in code), resolved when the session starts
    resolved_sources: tuple[str, ...] | None = field(default=None, compare=False)


@dataclass(frozen=True, eq=False)
class Glasses:
    """The glasses as a marker body, the one model of them (the head fit, calibration and the
    simulated tracker all use it). ``markers_mm`` (n, 3) and ``eye_centre_mm`` (3,) in the glasses
    frame (X wearer's right, Y up, Z out of the back of the head); ``in_body``: the glasses frame in
    the tracker's 6d body frame, translation in metres. The layout is checked by
    :func:`vrfighter.rig.validate.layout_problem`."""

    markers_mm: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_GLASSES_MM))
    eye_centre_mm: Vec3 = (0.0, -30.0, -10.0)
    ipd_mm: float = 63.0
    in_body: RigidTransform = field(default_factory=RigidTransform)

    def __post_init__(self):
        m = np.array(self.markers_mm, dtype=np.float64).reshape(-1, 3)
        m.setflags(write=False)
        object.__setattr__(self, "markers_mm", m)

    def __eq__(self, other):
        if not isinstance(other, Glasses):
            return NotImplemented
        return (np.array_equal(self.markers_mm, other.markers_mm) and self.eye_centre_mm == other.eye_centre_mm
                and self.ipd_mm == other.ipd_mm and self.in_body == other.in_body)

    __hash__ = None

    @property
    def count(self) -> int:
        return int(self.markers_mm.shape[0])

    @property
    def markers_m(self) -> np.ndarray:
        return self.markers_mm / 1000.0

    @property
    def centroid_mm(self) -> np.ndarray:
        return self.markers_mm.mean(axis=0)

    @property
    def eye_centre_m(self) -> np.ndarray:
        return np.asarray(self.eye_centre_mm) / 1000.0

    @property
    def ipd_m(self) -> float:
        return self.ipd_mm / 1000.0

    def distance_signature_mm(self) -> np.ndarray:
        """Sorted pairwise marker distances, mm (what identifies the constellation)."""
        m = self.markers_mm
        i, j = np.triu_indices(len(m), 1)
        return np.sort(np.linalg.norm(m[i] - m[j], axis=1))

    def markers_at(self, rotation, position) -> np.ndarray:
        """(n, 3) marker positions in metres for the glasses frame at ``rotation`` (3, 3, glasses
        to the outer frame) and ``position`` (3,, metres) in that frame (room or tracker)."""
        return self.markers_m @ np.asarray(rotation).T + np.asarray(position)

    def target_at(self, rotation, position) -> np.ndarray:
        """(3,) the layout's centroid (the head target) in metres for the same pose."""
        return np.asarray(rotation) @ self.markers_m.mean(axis=0) + np.asarray(position)


@dataclass(frozen=True)
class HeadConfig:
    """How the head is computed from tracker frames (see :mod:`vrfighter.rig.head`)."""

    source: str = "auto"
    min_markers: int = 3
    match_tolerance_mm: float = 4.0
    max_residual_mm: float = 5.0
    prediction_s: float = 0.0
    coast_s: float = 0.25
    rest_position_m: Vec3 = (0.0, 1.65, 1.5)
    filter: OneEuroConfig = field(default_factory=lambda: OneEuroConfig(5.0, 80.0, 5.0))
    orientation_filter: OneEuroConfig = field(default_factory=lambda: OneEuroConfig(5.0, 5.0, 5.0))


@dataclass(frozen=True)
class Screen:
    """One physical screen: corners in the room frame (metres), resolution, where it is shown."""

    name: str
    lower_left: Vec3
    lower_right: Vec3
    upper_left: Vec3
    pixels: tuple[int, int]
    output: str = "0"
    presenter: str | None = None
    fullscreen: bool = True
    upper_right_measured: Vec3 | None = None

    def __post_init__(self):
        for key in ("lower_left", "lower_right", "upper_left", "upper_right_measured"):
            v = getattr(self, key)
            if v is not None:
                object.__setattr__(self, key, tuple(float(x) for x in v))
        object.__setattr__(self, "pixels", tuple(int(p) for p in self.pixels))
        object.__setattr__(self, "output", str(self.output))

    @property
    def upper_right(self) -> Vec3:
        a, b, c = self.lower_left, self.lower_right, self.upper_left
        return (b[0] + c[0] - a[0], b[1] + c[1] - a[1], b[2] + c[2] - a[2])

    @property
    def corners(self) -> np.ndarray:
        """(4, 3): lower-left, lower-right, upper-right, upper-left (counter-clockwise from the front)."""
        return np.array([self.lower_left, self.lower_right, self.upper_right, self.upper_left])

    @property
    def width_m(self) -> float:
        return float(np.linalg.norm(np.subtract(self.lower_right, self.lower_left)))

    @property
    def height_m(self) -> float:
        return float(np.linalg.norm(np.subtract(self.upper_left, self.lower_left)))

    @property
    def centre(self) -> np.ndarray:
        return (np.asarray(self.lower_right) + np.asarray(self.upper_left)) / 2.0

    @property
    def normal(self) -> np.ndarray:
        """Unit normal out of the displaying side."""
        n = np.cross(np.subtract(self.lower_right, self.lower_left), np.subtract(self.upper_left, self.lower_left))
        return n / np.linalg.norm(n)


@dataclass(frozen=True)
class Display:
    stereo: str = "mono"
    refresh_hz: float = 60.0
    swap_eyes: bool = False
    near_m: float = 0.05
    far_m: float = 100.0
    vsync: bool = True


@dataclass(frozen=True)
class FighterConfig:
    start_position_m: Vec3 = (0.0, 0.0, -1.0)
    distance_band_m: tuple[float, float] = (0.8, 1.6)
    character: str | None = None
    head_radius_m: float = 0.12


@dataclass(frozen=True)
class Supervisor:
    """``keys``: key name -> command text, e.g. ``{"A": "left_punch", "1": "select_character 1"}``."""

    keys: Mapping[str, str] = field(default_factory=lambda: dict(DEFAULT_SUPERVISOR_KEYS))


@dataclass(frozen=True)
class LogConfig:
    directory: str = "vrfighter-logs"
    csv: bool = True

    @property
    def path(self) -> Path:
        return Path(self.directory).expanduser()


@dataclass(frozen=True)
class Device:
    """One hardware device table. ``options`` holds the fields as the driver documents them (the
    driver reads them; :data:`DEVICE_FIELDS`), ``enabled`` whether the rig uses the device."""

    enabled: bool = False
    options: Mapping[str, Any] = field(default_factory=dict)

    @property
    def configured(self) -> bool:
        return self.enabled


@dataclass(frozen=True)
class Devices:
    emitter: Device = field(default_factory=Device)
    keypad: Device = field(default_factory=Device)
    trigger: Device = field(default_factory=Device)


@dataclass(frozen=True)
class Rig:
    """A whole rig file. ``source``: the file it came from; ``warnings``: legal but suspicious values."""

    tracker: TrackerConfig
    glasses: Glasses
    display: Display
    screens: tuple[Screen, ...]
    head: HeadConfig = field(default_factory=HeadConfig)
    fighter: FighterConfig = field(default_factory=FighterConfig)
    supervisor: Supervisor = field(default_factory=Supervisor)
    log: LogConfig = field(default_factory=LogConfig)
    devices: Devices = field(default_factory=Devices)
    name: str = ""
    description: str = ""
    source: str | None = field(default=None, compare=False)
    warnings: tuple[str, ...] = field(default=(), compare=False)
    #: the ``[cluster]`` table (:class:`vrfighter.rig.cluster.ClusterConfig`), None without one
    cluster: Any = None

    def screen(self, name: str) -> Screen:
        for s in self.screens:
            if s.name == name:
                return s
        raise KeyError(f"no screen named {name!r} (have {', '.join(s.name for s in self.screens)})")

    def presenter_of(self, screen: Screen) -> str:
        return screen.presenter or self.display.stereo


def with_changes(rig: Rig, **sections) -> Rig:
    """A copy of ``rig`` with whole sections replaced, e.g. ``with_changes(rig, glasses=g)``."""
    return replace(rig, **sections)
