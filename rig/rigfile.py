"""Rig files: one TOML file describes a lab's rig; loaded and validated into frozen dataclasses.

Every problem is reported with the dotted name of the field and the reason, all problems of a
file at once (:class:`RigFileError` lists them); a few suspicious-but-legal values produce
warnings (:attr:`Rig.warnings`). Units are in the key names: ``_m`` metres, ``_mm`` millimetres,
``_s`` seconds, ``_hz`` hertz; positions of room things are in the room frame of
``architecture.md`` (Y up, origin on the floor at the middle of the main wall's bottom edge, X to
the right along the wall, Z out of the wall towards the user). Relative paths (log directory,
emitter firmware) are taken from the working directory of the running program.

Schema (``?`` = optional, with its default)::

    [rig]          name?, description?
    [tracker]      port, calibration ("normal" Z-up | "powerwall" Y-up), glasses_body_id,
                   multicast_group? "", interface? "", allowed_hosts? [], controller? "",
                   command_port? 50105, rate_hz? 60
    [tracker.to_room]?  rotation (3 rows), translation_m      p_room = R p_tracker + t
                   (default: the calibration mode's axes, zero translation)
    [glasses]      markers_mm (n >= 3 [x, y, z], glasses frame: X wearer's right, Y up, Z out of
                   the back of the head), eye_centre_mm (midpoint of the eyes), ipd_mm
    [glasses.in_body]?  rotation, translation_mm: the glasses frame in the tracker's 6d body frame
                   (p_body = R p_glasses + t; default identity)
    [head]?        source? "auto" (6d if sent, else 3d) | "6d" | "3d", min_markers? 3,
                   match_tolerance_mm? 4, max_residual_mm? 5, prediction_s? 0, coast_s? 0.25,
                   rest_position_m? [0, 1.65, 1.5]
    [head.filter]? / [head.orientation_filter]?  min_cutoff_hz, beta, d_cutoff_hz, enabled
                   (defaults 5 Hz, 80 Hz per m/s, 5 Hz / 5 Hz, 5 Hz per rad/s, 5 Hz)
    [display]      stereo (quad | frame-sequential | side-by-side | side-by-side-half |
                   top-bottom | anaglyph | mono), refresh_hz, swap_eyes? false, near_m? 0.05,
                   far_m? 100, vsync? true
    [[screens]]    name, lower_left, lower_right, upper_left (room m), upper_right? (checked
                   only), pixels [w, h], output? "0", presenter? (default display.stereo),
                   fullscreen? true
    [fighter]?     start_position_m? [0, 0, -1], distance_band_m? [0.8, 1.6] (horizontal distance
                   from the user's head the fighter strikes from), character? "",
                   head_radius_m? 0.12 (a strike whose hit point lands this near the tracked
                   head target is a hit, else a miss)
    [supervisor]?  [supervisor.keys]? key name -> command (as ``vrfighter.drivers.keypad``)
    [log]?         directory? "vrfighter-logs", csv? true
    [devices]?     [devices.emitter]? [devices.keypad]? [devices.trigger]?: the tables the
                   hardware drivers read (fields in :data:`DEVICE_FIELDS`), plus enabled? true

Entry points: :func:`load_rig` (a path or a shipped rig's name), :func:`parse_rig` (text),
:func:`rig_from_dict`, :func:`dump_rig` (commented TOML text), :func:`save_rig` (atomic write,
previous file kept as ``<file>.bak``), :func:`shipped_rigs`.
"""

from __future__ import annotations

import difflib
import ipaddress
import json
import math
import os
import re
import shutil
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .filters import OneEuroConfig
from vrfighter.geom.rotation import nearest_rotation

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

IPD_RANGE_MM = (40.0, 85.0)
RECTANGLE_TOL_DEG = 1.0          # screen corners: the angle at lower_left must be 90° +- this
UPPER_RIGHT_TOL_M = 0.01         # a given upper_right may differ this much from the parallelogram's
UP_AXIS_TOL_DEG = 15.0           # tracker.to_room vs the calibration mode's up axis (warning)
SCREEN_SIZE_M = (0.05, 30.0)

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

_KEY_RE = re.compile(r"^([A-Za-z0-9_]+|0[xX][0-9A-Fa-f]+)$")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\- ]*$")
_IDENT_RE = re.compile(r"^[a-z][a-z0-9_]*$")


# ---------------------------------------------------------------------------------------------
# errors

@dataclass(frozen=True)
class Problem:
    """One bad field: its dotted name (``screens[1].upper_left``) and why."""

    field: str
    reason: str

    def __str__(self) -> str:
        return f"{self.field}: {self.reason}" if self.field else self.reason


class RigFileError(ValueError):
    """A rig file that cannot be used. ``problems`` lists every bad field; ``file`` names it;
    ``line`` is set for TOML syntax errors. ``str()`` gives one line per problem, each starting
    with ``file: field: reason``."""

    def __init__(self, problems, file: str | None = None, line: int | None = None):
        self.problems = tuple(problems)
        self.file = file
        self.line = line
        where = file or "<rig>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__("\n".join(f"{where}: {p}" for p in self.problems))

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(p.field for p in self.problems)


# ---------------------------------------------------------------------------------------------
# the data model

Vec3 = tuple[float, float, float]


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


@dataclass(frozen=True, eq=False)
class Glasses:
    """The glasses as a marker body. ``markers_mm`` (n, 3) and ``eye_centre_mm`` (3,) in the glasses
    frame (X wearer's right, Y up, Z out of the back of the head); ``in_body``: the glasses frame in
    the tracker's 6d body frame, translation in metres."""

    markers_mm: np.ndarray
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
                and self.ipd_mm == other.ipd_mm and _transform_eq(self.in_body, other.in_body))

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

    def screen(self, name: str) -> Screen:
        for s in self.screens:
            if s.name == name:
                return s
        raise KeyError(f"no screen named {name!r} (have {', '.join(s.name for s in self.screens)})")

    def presenter_of(self, screen: Screen) -> str:
        return screen.presenter or self.display.stereo


def _transform_eq(a: RigidTransform, b: RigidTransform) -> bool:
    return np.array_equal(a.rotation, b.rotation) and np.array_equal(a.translation, b.translation)


# ---------------------------------------------------------------------------------------------
# validation helpers

_MISSING = object()


class _Checker:
    """Reads typed fields out of nested tables, collecting :class:`Problem` s instead of raising."""

    def __init__(self):
        self.problems: list[Problem] = []
        self.warnings: list[str] = []

    def bad(self, where: str, reason: str) -> None:
        self.problems.append(Problem(where, reason))

    def warn(self, where: str, reason: str) -> None:
        self.warnings.append(f"{where}: {reason}")

    def table(self, doc: Mapping, key: str, where: str, required: bool = False) -> dict | None:
        value = doc.get(key, _MISSING)
        if value is _MISSING:
            if required:
                self.bad(where, "missing table")
            return None
        if not isinstance(value, dict):
            self.bad(where, f"expected a table, got {_kind(value)}")
            return None
        return value

    def unknown(self, table: Mapping, known, where: str) -> None:
        for key in table:
            if key not in known:
                close = difflib.get_close_matches(key, list(known), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else f" (known: {', '.join(sorted(known))})"
                self.bad(_join(where, key), f"unknown field{hint}")

    def get(self, table: Mapping | None, key: str, where: str, kind: str, default=_MISSING):
        """A field of ``kind``; ``default`` when absent (``_MISSING`` = required). None on error."""
        path = _join(where, key)
        if table is None or key not in table:
            if default is _MISSING:
                if table is not None:
                    self.bad(path, "missing field")
                return None
            return default
        value = table[key]
        out = _convert(value, kind)
        if isinstance(out, _Bad):
            self.bad(path, out.reason)
            return None
        return out


class _Bad:
    def __init__(self, reason: str):
        self.reason = reason


def _kind(value) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a float"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def _number(value) -> float | _Bad:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return _Bad(f"expected a number, got {_kind(value)} {value!r}")
    if not math.isfinite(value):
        return _Bad(f"must be finite, got {value!r}")
    return float(value)


def _convert(value, kind: str):
    if kind == "float":
        return _number(value)
    if kind in ("int", "u16", "byte"):
        if isinstance(value, bool) or not isinstance(value, int):
            return _Bad(f"expected an integer, got {_kind(value)} {value!r}")
        if kind == "u16" and not 0 <= value <= 0xFFFF:
            return _Bad(f"must be 0..0xFFFF, got {value}")
        if kind == "byte" and not 0 <= value <= 255:
            return _Bad(f"must be a byte 0..255, got {value}")
        return int(value)
    if kind == "bool":
        if not isinstance(value, bool):
            return _Bad(f"expected true or false, got {_kind(value)} {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            return _Bad(f"expected a string, got {_kind(value)} {value!r}")
        return value
    if kind == "strlist":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            return _Bad(f"expected an array of strings, got {value!r}")
        return tuple(value)
    if kind == "vec3":
        return _vector(value, 3)
    if kind == "pair":
        return _vector(value, 2)
    if kind == "intpair":
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
            return _Bad(f"expected two integers [width, height], got {value!r}")
        return (int(value[0]), int(value[1]))
    if kind == "matrix3":
        if not isinstance(value, list) or len(value) != 3:
            return _Bad(f"expected three rows of three numbers, got {value!r}")
        rows = [_vector(r, 3) for r in value]
        for r in rows:
            if isinstance(r, _Bad):
                return _Bad(f"expected three rows of three numbers: {r.reason}")
        return tuple(rows)
    if kind == "points":
        if not isinstance(value, list):
            return _Bad(f"expected an array of [x, y, z] triples, got {_kind(value)}")
        pts = []
        for i, p in enumerate(value):
            v = _vector(p, 3)
            if isinstance(v, _Bad):
                return _Bad(f"point {i}: {v.reason}")
            pts.append(v)
        return tuple(pts)
    if kind == "table":
        if not isinstance(value, dict):
            return _Bad(f"expected a table, got {_kind(value)}")
        return value
    raise AssertionError(kind)


def _vector(value, n: int):
    if not isinstance(value, list) or len(value) != n:
        got = f"{len(value)} values" if isinstance(value, list) else f"{_kind(value)} {value!r}"
        return _Bad(f"expected {n} numbers, got {got}")
    out = []
    for v in value:
        x = _number(v)
        if isinstance(x, _Bad):
            return x
        out.append(x)
    return tuple(out)


def _join(where: str, key: str) -> str:
    if not where:
        return key
    return f"{where}.{key}" if re.match(r"^[A-Za-z0-9_-]+$", key) else f'{where}."{key}"'


# ---------------------------------------------------------------------------------------------
# sections

def _read_tracker(c: _Checker, doc: Mapping) -> TrackerConfig | None:
    t = c.table(doc, "tracker", "tracker", required=True)
    if t is None:
        return None
    known = {"port", "calibration", "glasses_body_id", "multicast_group", "interface", "allowed_hosts",
             "controller", "command_port", "rate_hz", "to_room"}
    c.unknown(t, known, "tracker")
    n_before = len(c.problems)
    port = c.get(t, "port", "tracker", "int")
    if port is not None and not 1 <= port <= 65535:
        c.bad("tracker.port", f"must be a UDP port 1..65535, got {port}")
    mode = c.get(t, "calibration", "tracker", "str")
    if mode is not None and mode not in CALIBRATION_MODES:
        c.bad("tracker.calibration", f"must be \"normal\" (Z up) or \"powerwall\" (Y up), got {mode!r}")
        mode = None
    body_id = c.get(t, "glasses_body_id", "tracker", "int")
    if body_id is not None and body_id < 0:
        c.bad("tracker.glasses_body_id", f"must be >= 0 (DTrack body ids are 0-based), got {body_id}")
    group = c.get(t, "multicast_group", "tracker", "str", "") or None
    if group is not None:
        try:
            if not ipaddress.IPv4Address(group).is_multicast:
                c.bad("tracker.multicast_group", f"{group} is not a multicast address (224.0.0.0/4)")
        except ValueError:
            c.bad("tracker.multicast_group", f"{group!r} is not an IPv4 address")
    interface = c.get(t, "interface", "tracker", "str", "") or None
    if interface is not None:
        _check_ip(c, "tracker.interface", interface)
    hosts = c.get(t, "allowed_hosts", "tracker", "strlist", ())
    for i, h in enumerate(hosts or ()):
        if not _host_ok(h):
            c.bad(f"tracker.allowed_hosts[{i}]", f"{h!r} is not an IP address or host name")
    controller = c.get(t, "controller", "tracker", "str", "") or None
    if controller is not None and not _host_ok(controller):
        c.bad("tracker.controller", f"{controller!r} is not an IP address or host name")
    command_port = c.get(t, "command_port", "tracker", "int", 50105)
    if command_port is not None and not 1 <= command_port <= 65535:
        c.bad("tracker.command_port", f"must be a TCP port 1..65535, got {command_port}")
    rate = c.get(t, "rate_hz", "tracker", "float", 60.0)
    if rate is not None and not 1.0 <= rate <= 1000.0:
        c.bad("tracker.rate_hz", f"must be 1..1000 Hz, got {rate}")
    to_room = _read_to_room(c, t, mode)
    if len(c.problems) > n_before:
        return None
    return TrackerConfig(port, mode, body_id, group, interface, tuple(hosts), controller, command_port,
                         rate, to_room)


def _check_ip(c: _Checker, where: str, text: str) -> None:
    try:
        ipaddress.IPv4Address(text)
    except ValueError:
        c.bad(where, f"{text!r} is not an IPv4 address")


def _host_ok(text: str) -> bool:
    try:
        ipaddress.ip_address(text)
        return True
    except ValueError:
        return bool(re.match(r"^[A-Za-z0-9]([A-Za-z0-9.-]{0,251}[A-Za-z0-9])?$", text))


def _read_rotation(c: _Checker, table: Mapping, where: str):
    rows = c.get(table, "rotation", where, "matrix3", MODE_ROTATION["powerwall"])
    if rows is None:
        return None
    r = np.array(rows)
    err = float(np.abs(r @ r.T - np.eye(3)).max())
    if err > 1e-3:
        c.bad(_join(where, "rotation"), f"not a rotation matrix (rows not orthonormal, error {err:.2g})")
        return None
    if np.linalg.det(r) < 0.0:
        c.bad(_join(where, "rotation"), "is a reflection (determinant -1), not a rotation; "
              "check the handedness of the axes")
        return None
    return nearest_rotation(r)


def _read_to_room(c: _Checker, t: Mapping, mode: str | None) -> RigidTransform | None:
    tr = c.table(t, "to_room", "tracker.to_room")
    if tr is None:
        if "to_room" in t:
            return None
        return RigidTransform(np.array(MODE_ROTATION.get(mode or "powerwall")), np.zeros(3))
    c.unknown(tr, {"rotation", "translation_m"}, "tracker.to_room")
    if "rotation" not in tr:
        c.bad("tracker.to_room.rotation", "missing field")
        return None
    r = _read_rotation(c, tr, "tracker.to_room")
    t_m = c.get(tr, "translation_m", "tracker.to_room", "vec3")
    if r is None or t_m is None:
        return None
    if max(abs(v) for v in t_m) > 100.0:
        c.bad("tracker.to_room.translation_m", f"{list(t_m)} is more than 100 m away (metres, not mm?)")
        return None
    if mode is not None:
        up = r @ np.array(MODE_UP[mode])
        angle = math.degrees(math.acos(max(-1.0, min(1.0, float(up[1])))))
        if angle > UP_AXIS_TOL_DEG:
            c.warn("tracker.to_room.rotation", f"maps the tracker's up axis in {mode} mode "
                   f"({'Z' if mode == 'normal' else 'Y'}) {angle:.0f}° away from room Y (up); is "
                   "tracker.calibration right?")
    return RigidTransform(r, np.array(t_m))


def _read_glasses(c: _Checker, doc: Mapping, head_tol_mm: float) -> Glasses | None:
    g = c.table(doc, "glasses", "glasses", required=True)
    if g is None:
        return None
    c.unknown(g, {"markers_mm", "eye_centre_mm", "ipd_mm", "in_body"}, "glasses")
    n_before = len(c.problems)
    markers = c.get(g, "markers_mm", "glasses", "points")
    if markers is not None:
        m = np.array(markers).reshape(-1, 3)
        if len(m) < 3:
            c.bad("glasses.markers_mm", f"a rigid body needs at least 3 markers, got {len(m)}")
        else:
            d = np.linalg.norm(m[:, None] - m[None], axis=-1)
            span = float(d.max())
            i, j = np.triu_indices(len(m), 1)
            if span < 1.0:
                c.bad("glasses.markers_mm", f"the markers span only {span:.3g} mm: the layout is in "
                      "millimetres (did you give metres?)")
            elif span > 500.0:
                c.bad("glasses.markers_mm", f"the markers span {span:.0f} mm, more than glasses can "
                      "(millimetres expected)")
            elif float(d[i, j].min()) < 5.0:
                c.bad("glasses.markers_mm", f"two markers are {float(d[i, j].min()):.1f} mm apart "
                      "(less than 5 mm: the tracker cannot separate them)")
            elif np.linalg.svd(m - m.mean(axis=0), compute_uv=False)[1] < 1.0:
                c.bad("glasses.markers_mm", "the markers are collinear: the orientation is undefined")
            else:
                sig = np.sort(d[i, j])
                gap = float(np.diff(sig).min()) if len(sig) > 1 else math.inf
                if gap < 2.0 * head_tol_mm:
                    c.warn("glasses.markers_mm", f"two marker distances differ by only {gap:.1f} mm "
                           f"(< 2 x head.match_tolerance_mm = {2 * head_tol_mm:g}): identification "
                           "from raw markers may be ambiguous")
                centroid = m.mean(axis=0)
                if float(np.linalg.norm(centroid)) > 1.0:
                    c.warn("glasses.markers_mm", f"the layout's centroid is {np.round(centroid, 1).tolist()} mm "
                           "from the glasses origin (calibrate glasses puts it at the origin)")
    eye = c.get(g, "eye_centre_mm", "glasses", "vec3")
    if eye is not None and markers is not None and len(markers) >= 3:
        dist = float(np.linalg.norm(np.array(eye) - np.array(markers).mean(axis=0)))
        if dist > 200.0:
            c.bad("glasses.eye_centre_mm", f"{dist:.0f} mm from the markers' centroid: the eyes are "
                  "behind the glasses, within 200 mm (millimetres expected)")
    ipd = c.get(g, "ipd_mm", "glasses", "float")
    if ipd is not None and not IPD_RANGE_MM[0] <= ipd <= IPD_RANGE_MM[1]:
        hint = " (did you give metres?)" if ipd < 1.0 else ""
        c.bad("glasses.ipd_mm", f"{ipd:g} mm is outside the human range {IPD_RANGE_MM[0]:g}..{IPD_RANGE_MM[1]:g} "
              f"mm{hint}")
    in_body = RigidTransform()
    ib = c.table(g, "in_body", "glasses.in_body")
    if ib is not None:
        c.unknown(ib, {"rotation", "translation_mm"}, "glasses.in_body")
        r = _read_rotation(c, ib, "glasses.in_body")
        t_mm = c.get(ib, "translation_mm", "glasses.in_body", "vec3", (0.0, 0.0, 0.0))
        if t_mm is not None and max(abs(v) for v in t_mm) > 500.0:
            c.bad("glasses.in_body.translation_mm", f"{list(t_mm)} is more than 500 mm from the body origin")
        elif r is not None and t_mm is not None:
            in_body = RigidTransform(r, np.array(t_mm) / 1000.0)
    if len(c.problems) > n_before:
        return None
    return Glasses(np.array(markers), eye, ipd, in_body)


def _read_filter(c: _Checker, head: Mapping, key: str, default: OneEuroConfig) -> OneEuroConfig | None:
    where = f"head.{key}"
    f = c.table(head, key, where)
    if f is None:
        return None if key in head else default
    c.unknown(f, {"min_cutoff_hz", "beta", "d_cutoff_hz", "enabled"}, where)
    mc = c.get(f, "min_cutoff_hz", where, "float", default.min_cutoff_hz)
    beta = c.get(f, "beta", where, "float", default.beta)
    dc = c.get(f, "d_cutoff_hz", where, "float", default.d_cutoff_hz)
    enabled = c.get(f, "enabled", where, "bool", True)
    ok = True
    for name, v in (("min_cutoff_hz", mc), ("d_cutoff_hz", dc)):
        if v is not None and not 0.0 < v <= 1000.0:
            c.bad(f"{where}.{name}", f"must be > 0 Hz (and <= 1000), got {v}")
            ok = False
    if beta is not None and not 0.0 <= beta <= 10000.0:
        c.bad(f"{where}.beta", f"must be >= 0, got {beta}")
        ok = False
    if None in (mc, beta, dc, enabled) or not ok:
        return None
    return OneEuroConfig(mc, beta, dc, enabled)


def _read_head(c: _Checker, doc: Mapping) -> HeadConfig | None:
    d = HeadConfig()
    h = c.table(doc, "head", "head")
    if h is None:
        return None if "head" in doc else d
    c.unknown(h, {"source", "min_markers", "match_tolerance_mm", "max_residual_mm", "prediction_s",
                  "coast_s", "rest_position_m", "filter", "orientation_filter"}, "head")
    n_before = len(c.problems)
    source = c.get(h, "source", "head", "str", d.source)
    if source is not None and source not in HEAD_SOURCES:
        c.bad("head.source", f"must be one of {', '.join(HEAD_SOURCES)}, got {source!r}")
    mm = c.get(h, "min_markers", "head", "int", d.min_markers)
    if mm is not None and mm < 3:
        c.bad("head.min_markers", f"a pose needs at least 3 markers, got {mm}")
    tol = c.get(h, "match_tolerance_mm", "head", "float", d.match_tolerance_mm)
    if tol is not None and not 0.1 <= tol <= 50.0:
        c.bad("head.match_tolerance_mm", f"must be 0.1..50 mm, got {tol}")
    res = c.get(h, "max_residual_mm", "head", "float", d.max_residual_mm)
    if res is not None and not 0.1 <= res <= 100.0:
        c.bad("head.max_residual_mm", f"must be 0.1..100 mm, got {res}")
    pred = c.get(h, "prediction_s", "head", "float", d.prediction_s)
    if pred is not None and not 0.0 <= pred <= 0.2:
        c.bad("head.prediction_s", f"must be 0..0.2 s (longer predictions are guesses), got {pred}")
    coast = c.get(h, "coast_s", "head", "float", d.coast_s)
    if coast is not None and not 0.0 <= coast <= 5.0:
        c.bad("head.coast_s", f"must be 0..5 s, got {coast}")
    rest = c.get(h, "rest_position_m", "head", "vec3", d.rest_position_m)
    pf = _read_filter(c, h, "filter", d.filter)
    of = _read_filter(c, h, "orientation_filter", d.orientation_filter)
    if len(c.problems) > n_before:
        return None
    return HeadConfig(source, mm, tol, res, pred, coast, rest, pf, of)


def _read_display(c: _Checker, doc: Mapping) -> Display | None:
    t = c.table(doc, "display", "display", required=True)
    if t is None:
        return None
    c.unknown(t, {"stereo", "refresh_hz", "swap_eyes", "near_m", "far_m", "vsync"}, "display")
    n_before = len(c.problems)
    stereo = c.get(t, "stereo", "display", "str")
    if stereo is not None and stereo not in PRESENTERS:
        c.bad("display.stereo", f"must be one of {', '.join(PRESENTERS)}, got {stereo!r}")
    hz = c.get(t, "refresh_hz", "display", "float")
    if hz is not None and not 20.0 <= hz <= 480.0:
        c.bad("display.refresh_hz", f"must be 20..480 Hz, got {hz}")
    swap = c.get(t, "swap_eyes", "display", "bool", False)
    near = c.get(t, "near_m", "display", "float", 0.05)
    far = c.get(t, "far_m", "display", "float", 100.0)
    if near is not None and far is not None and not 0.0 < near < far:
        c.bad("display.near_m", f"need 0 < near_m < far_m, got near_m={near}, far_m={far}")
    vsync = c.get(t, "vsync", "display", "bool", True)
    if stereo == "frame-sequential" and hz is not None and hz < 96.0:
        c.warn("display.refresh_hz", f"frame-sequential stereo at {hz:g} Hz flickers (each eye gets "
               f"{hz / 2:g} Hz); 100-120 Hz is usual")
    if len(c.problems) > n_before:
        return None
    return Display(stereo, hz, swap, near, far, vsync)


def _read_screens(c: _Checker, doc: Mapping, rest: Vec3 | None) -> tuple[Screen, ...] | None:
    value = doc.get("screens", _MISSING)
    if value is _MISSING:
        c.bad("screens", "missing: at least one [[screens]] table")
        return None
    if not isinstance(value, list) or not value or not all(isinstance(s, dict) for s in value):
        c.bad("screens", "expected one or more [[screens]] tables")
        return None
    out, names, ok = [], {}, True
    for i, s in enumerate(value):
        where = f"screens[{i}]"
        n_before = len(c.problems)
        c.unknown(s, {"name", "lower_left", "lower_right", "upper_left", "upper_right", "pixels", "output",
                      "presenter", "fullscreen"}, where)
        name = c.get(s, "name", where, "str")
        if name is not None:
            if not _NAME_RE.match(name):
                c.bad(f"{where}.name", f"{name!r}: use letters, digits, '_', '-', '.' or spaces")
            elif name in names:
                c.bad(f"{where}.name", f"{name!r} is also the name of screens[{names[name]}]")
            else:
                names[name] = i
        corners = [c.get(s, k, where, "vec3") for k in ("lower_left", "lower_right", "upper_left")]
        ur = c.get(s, "upper_right", where, "vec3", None)
        pixels = c.get(s, "pixels", where, "intpair")
        if pixels is not None and not all(1 <= p <= 16384 for p in pixels):
            c.bad(f"{where}.pixels", f"each must be 1..16384 pixels, got {list(pixels)}")
        output = s.get("output", "0")
        if isinstance(output, int) and not isinstance(output, bool):
            output = str(output)
        if not isinstance(output, str):
            c.bad(f"{where}.output", f"expected a monitor index or name, got {_kind(output)}")
        presenter = c.get(s, "presenter", where, "str", None)
        if presenter is not None and presenter not in PRESENTERS:
            c.bad(f"{where}.presenter", f"must be one of {', '.join(PRESENTERS)}, got {presenter!r}")
        fullscreen = c.get(s, "fullscreen", where, "bool", True)
        if None not in corners:
            _check_rectangle(c, where, *corners, ur, rest)
            if pixels is not None and len(c.problems) == n_before:
                a = np.array(corners)
                w, h = np.linalg.norm(a[1] - a[0]), np.linalg.norm(a[2] - a[0])
                ratio = (pixels[0] / pixels[1]) / (w / h)
                if abs(ratio - 1.0) > 0.05 and abs(ratio - 0.5) > 0.03 and abs(ratio - 2.0) > 0.1:
                    c.warn(f"{where}.pixels", f"{pixels[0]}x{pixels[1]} pixels on {w:.3f} x {h:.3f} m: "
                           f"pixels are not square (aspect off by {100 * (ratio - 1):+.0f}%)")
        if len(c.problems) > n_before:
            ok = False
            continue
        out.append(Screen(name, *corners, pixels, output, presenter, fullscreen, ur))
    return tuple(out) if ok else None


def _check_rectangle(c: _Checker, where: str, ll, lr, ul, ur, rest) -> None:
    a, b, u = np.array(ll), np.array(lr), np.array(ul)
    e1, e2 = b - a, u - a
    w, h = float(np.linalg.norm(e1)), float(np.linalg.norm(e2))
    lo, hi = SCREEN_SIZE_M
    for size, name in ((w, "width (lower_left to lower_right)"), (h, "height (lower_left to upper_left)")):
        if not lo <= size <= hi:
            c.bad(f"{where}.lower_right" if name.startswith("width") else f"{where}.upper_left",
                  f"the screen's {name} is {size:.4g} m, outside {lo:g}..{hi:g} m (metres expected)")
            return
    cos = float(e1 @ e2) / (w * h)
    angle = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
    if abs(angle - 90.0) > RECTANGLE_TOL_DEG:
        c.bad(f"{where}.upper_left", f"the corners do not form a rectangle: the angle at lower_left "
              f"is {angle:.2f}°, not 90° (+-{RECTANGLE_TOL_DEG:g}°)")
        return
    if ur is not None:
        expected = b + e2
        off = float(np.linalg.norm(np.array(ur) - expected))
        if off > UPPER_RIGHT_TOL_M:
            normal = np.cross(e1, e2) / (w * h)
            out_of_plane = abs(float((np.array(ur) - a) @ normal))
            what = (f"{out_of_plane * 1000:.0f} mm out of the plane of the other three"
                    if out_of_plane > UPPER_RIGHT_TOL_M else "off the rectangle")
            c.bad(f"{where}.upper_right", f"{off * 1000:.0f} mm from lower_right + upper_left - lower_left "
                  f"({what}): the corners do not form a rectangle")
            return
    if rest is not None:
        n = np.cross(e1, e2)
        if float((np.array(rest) - a) @ n) <= 0.0:
            c.bad(f"{where}.lower_right", "the user's rest position (head.rest_position_m) is behind "
                  "this screen: the corners run clockwise as seen by the user (swap lower_left and "
                  "lower_right?)")


def _read_fighter(c: _Checker, doc: Mapping) -> FighterConfig | None:
    d = FighterConfig()
    f = c.table(doc, "fighter", "fighter")
    if f is None:
        return None if "fighter" in doc else d
    c.unknown(f, {"start_position_m", "distance_band_m", "character", "head_radius_m"}, "fighter")
    n_before = len(c.problems)
    start = c.get(f, "start_position_m", "fighter", "vec3", d.start_position_m)
    if start is not None and max(abs(v) for v in start) > 50.0:
        c.bad("fighter.start_position_m", f"{list(start)} is more than 50 m away (metres expected)")
    band = c.get(f, "distance_band_m", "fighter", "pair", d.distance_band_m)
    if band is not None and not 0.0 < band[0] < band[1] <= 10.0:
        c.bad("fighter.distance_band_m", f"need 0 < near < far <= 10 m, got {list(band)}")
    character = c.get(f, "character", "fighter", "str", "") or None
    radius = c.get(f, "head_radius_m", "fighter", "float", d.head_radius_m)
    if radius is not None and not 0.01 <= radius <= 0.5:
        c.bad("fighter.head_radius_m", f"need 0.01 to 0.5 m (a head is about 0.1 m in radius), got {radius}")
    if len(c.problems) > n_before:
        return None
    return FighterConfig(start, band, character, radius)


def _check_key_table(c: _Checker, table: Mapping, where: str) -> dict[str, str] | None:
    out, seen, ok = {}, {}, True
    for key, command in table.items():
        path = _join(where, key)
        if not _KEY_RE.match(key):
            c.bad(path, "a key name like A, 1, SPACE, KP_4, F1, or a HID usage \"0x5c\"")
            ok = False
            continue
        norm = key.upper()
        if norm in seen:
            c.bad(path, f"same key as {seen[norm]!r}")
            ok = False
            continue
        seen[norm] = key
        if not isinstance(command, str):
            c.bad(path, f"expected a command string, got {_kind(command)}")
            ok = False
            continue
        parts = command.split()
        if not parts or parts[0] not in SUPERVISOR_COMMANDS:
            close = difflib.get_close_matches(parts[0] if parts else "", SUPERVISOR_COMMANDS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            c.bad(path, f"unknown command {command!r}{hint}; one of {', '.join(SUPERVISOR_COMMANDS)}")
            ok = False
            continue
        if parts[0] == "select_character":
            if len(parts) != 2 or not parts[1].isdigit() or int(parts[1]) < 1:
                c.bad(path, f"select_character needs a number >= 1, e.g. \"select_character 2\", got {command!r}")
                ok = False
                continue
        elif len(parts) != 1:
            c.bad(path, f"{parts[0]} takes no argument, got {command!r}")
            ok = False
            continue
        out[key] = command
    return out if ok else None


def _read_supervisor(c: _Checker, doc: Mapping) -> Supervisor | None:
    s = c.table(doc, "supervisor", "supervisor")
    if s is None:
        return None if "supervisor" in doc else Supervisor()
    c.unknown(s, {"keys"}, "supervisor")
    keys = c.table(s, "keys", "supervisor.keys")
    if keys is None:
        return None if "keys" in s else Supervisor()
    checked = _check_key_table(c, keys, "supervisor.keys")
    return None if checked is None else Supervisor(checked)


def _read_log(c: _Checker, doc: Mapping) -> LogConfig | None:
    t = c.table(doc, "log", "log")
    if t is None:
        return None if "log" in doc else LogConfig()
    c.unknown(t, {"directory", "csv"}, "log")
    directory = c.get(t, "directory", "log", "str", LogConfig.directory)
    if directory is not None and not directory.strip():
        c.bad("log.directory", "must not be empty")
        return None
    csv = c.get(t, "csv", "log", "bool", True)
    if directory is None or csv is None:
        return None
    return LogConfig(directory, csv)


def _read_devices(c: _Checker, doc: Mapping) -> Devices | None:
    d = c.table(doc, "devices", "devices")
    if d is None:
        return None if "devices" in doc else Devices()
    c.unknown(d, set(DEVICE_FIELDS), "devices")
    out, ok = {}, True
    for name, fields in DEVICE_FIELDS.items():
        where = f"devices.{name}"
        t = c.table(d, name, where)
        if t is None:
            ok = ok and name not in d
            out[name] = Device()
            continue
        n_before = len(c.problems)
        c.unknown(t, set(fields) | {"enabled"}, where)
        enabled = c.get(t, "enabled", where, "bool", True)
        options = {}
        for key, kind in fields.items():
            if key not in t:
                continue
            if kind == "keytable":
                table = c.get(t, key, where, "table")
                v = None if table is None else _check_key_table(c, table, f"{where}.{key}")
            elif kind == "codetable":
                v = _read_codes(c, t.get(key), f"{where}.{key}")
            else:
                v = c.get(t, key, where, kind)
                choices = DEVICE_CHOICES.get((name, key))
                if v is not None and choices and v not in choices:
                    c.bad(f"{where}.{key}", f"must be one of {', '.join(choices)}, got {v!r}")
                elif v is not None and kind == "float" and v < 0.0:
                    c.bad(f"{where}.{key}", f"must be >= 0, got {v}")
            if v is not None:
                options[key] = v
        if name == "emitter" and enabled and options.get("kind", "nvstusb") == "nvstusb" and not options.get("firmware"):
            c.warn(f"{where}.firmware", "not set: the NVIDIA emitter needs the user-supplied nvstusb.fw")
        if name == "trigger" and enabled and not options.get("port"):
            c.bad(f"{where}.port", "missing field (a device path like /dev/ttyUSB0 or a pyserial URL)")
        if name == "keypad" and enabled and not (options.get("path") or
                                                 ("vendor_id" in options and "product_id" in options)):
            c.bad(f"{where}.path", "set path, or vendor_id and product_id, to find the keypad")
        if len(c.problems) > n_before:
            ok = False
        out[name] = Device(bool(enabled), options)
    return Devices(**out) if ok else None


def _read_codes(c: _Checker, table, where: str) -> dict[str, int] | None:
    if not isinstance(table, dict):
        c.bad(where, f"expected a table of event = byte, got {_kind(table)}")
        return None
    out, ok = {}, True
    for event, value in table.items():
        path = _join(where, event)
        if not _IDENT_RE.match(event):
            c.bad(path, "event names are lower-case identifiers like strike_start")
            ok = False
            continue
        v = _convert(value, "byte")
        if isinstance(v, _Bad):
            c.bad(path, v.reason)
            ok = False
            continue
        out[event] = v
    return out if ok else None


# ---------------------------------------------------------------------------------------------
# entry points

def rig_from_dict(doc: Mapping, source: str | None = None) -> Rig:
    """Validate a parsed TOML document; raises :class:`RigFileError` listing every problem."""
    c = _Checker()
    if not isinstance(doc, Mapping):
        raise RigFileError([Problem("", "the rig file must be a TOML table")], source)
    c.unknown(doc, {"rig", "tracker", "glasses", "head", "display", "screens", "fighter", "supervisor",
                    "log", "devices"}, "")
    meta = c.table(doc, "rig", "rig") or {}
    c.unknown(meta, {"name", "description", "schema"}, "rig")
    name = c.get(meta, "name", "rig", "str", "") or ""
    description = c.get(meta, "description", "rig", "str", "") or ""
    schema = c.get(meta, "schema", "rig", "int", SCHEMA_VERSION)
    if schema is not None and schema != SCHEMA_VERSION:
        c.bad("rig.schema", f"this program reads schema {SCHEMA_VERSION}, the file says {schema}")
    tracker = _read_tracker(c, doc)
    head = _read_head(c, doc)
    glasses = _read_glasses(c, doc, head.match_tolerance_mm if head else 4.0)
    if head is not None and glasses is not None and head.min_markers > glasses.count:
        c.bad("head.min_markers", f"{head.min_markers} is more than the glasses' {glasses.count} markers")
    display = _read_display(c, doc)
    screens = _read_screens(c, doc, head.rest_position_m if head else None)
    fighter = _read_fighter(c, doc)
    supervisor = _read_supervisor(c, doc)
    log = _read_log(c, doc)
    devices = _read_devices(c, doc)
    if c.problems:
        raise RigFileError(c.problems, source)
    if source and not name:
        name = Path(source).stem
    return Rig(tracker, glasses, display, screens, head, fighter, supervisor, log, devices, name,
               description, source, tuple(c.warnings))


def parse_rig(text: str, source: str | None = None) -> Rig:
    """Parse and validate rig-file text; TOML syntax errors carry the line number."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        m = re.search(r"line (\d+)", str(err))
        raise RigFileError([Problem("", f"not valid TOML: {err}")], source,
                           int(m.group(1)) if m else None) from None
    return rig_from_dict(doc, source)


def shipped_dir() -> Path:
    """The directory of the rig files shipped with the program (``calibration/rigs``)."""
    return Path(__file__).resolve().parents[1] / "calibration" / "rigs"


def shipped_rigs() -> list[str]:
    """Names of the shipped rig files (``laptop``, ``wall``, ``cave``, ...)."""
    return sorted(p.stem for p in shipped_dir().glob("*.toml"))


def resolve_rig_path(name_or_path: str | os.PathLike) -> Path:
    """A path that exists, else the shipped rig of that name; raises :class:`RigFileError`."""
    p = Path(name_or_path).expanduser()
    if p.is_file():
        return p
    shipped = shipped_dir() / f"{name_or_path}.toml"
    if "/" not in str(name_or_path) and shipped.is_file():
        return shipped
    raise RigFileError([Problem("", f"no such rig file, and not a shipped rig "
                                    f"({', '.join(shipped_rigs())})")], str(name_or_path))


def load_rig(name_or_path: str | os.PathLike) -> Rig:
    """Load and validate a rig file (a path, or the name of a shipped rig such as ``"wall"``)."""
    path = resolve_rig_path(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise RigFileError([Problem("", f"not UTF-8 text: {err}")], str(path)) from None
    except OSError as err:
        raise RigFileError([Problem("", f"cannot read: {err.strerror or err}")], str(path)) from None
    return parse_rig(text, str(path))


# ---------------------------------------------------------------------------------------------
# writing

def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if v == 0.0:
            return "0.0"
        s = format(v, ".10g")
        if "e" not in s and "." not in s:
            s += ".0"
        return s
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _key(k: str) -> str:
    return k if re.match(r"^[A-Za-z0-9_-]+$", k) else _fmt(k)


def _rows(m) -> str:
    return "[" + ", ".join(_fmt([round(float(x), 12) for x in row]) for row in np.asarray(m)) + "]"


def _round(v, nd):
    return tuple(round(float(x), nd) for x in v)


def dump_rig(rig: Rig, header: str | None = None) -> str:
    """The rig as commented TOML text; ``parse_rig(dump_rig(r)) == r`` (values rounded to
    0.1 µm / 1e-12)."""
    out: list[str] = []
    w = out.append
    if header:
        for line in header.splitlines():
            w(f"# {line}".rstrip())
        w("")
    w("[rig]")
    w(f"name = {_fmt(rig.name)}")
    if rig.description:
        w(f"description = {_fmt(rig.description)}")
    w(f"schema = {SCHEMA_VERSION}")
    t = rig.tracker
    w("")
    w("# DTrack output: UDP port, optional multicast group; glasses body id as numbered in DTrack")
    w("[tracker]")
    w(f"port = {t.port}")
    w(f"calibration = {_fmt(t.calibration)}   # DTrack room calibration: \"normal\" (Z up) or \"powerwall\" (Y up)")
    w(f"glasses_body_id = {t.glasses_body_id}")
    w(f"multicast_group = {_fmt(t.multicast_group or '')}")
    if t.interface:
        w(f"interface = {_fmt(t.interface)}")
    w(f"allowed_hosts = {_fmt(list(t.allowed_hosts))}   # [] = any sender")
    if t.controller:
        w(f"controller = {_fmt(t.controller)}")
    w(f"command_port = {t.command_port}")
    w(f"rate_hz = {_fmt(t.rate_hz)}")
    w("")
    w("# p_room = rotation @ p_tracker + translation_m (rotation given as rows)")
    w("[tracker.to_room]")
    w(f"rotation = {_rows(t.to_room.rotation)}")
    w(f"translation_m = {_fmt(_round(t.to_room.translation, 7))}")
    g = rig.glasses
    w("")
    w("# glasses frame, mm: X to the wearer's right, Y up, Z out of the back of the head")
    w("[glasses]")
    w("markers_mm = [")
    for p in g.markers_mm:
        w(f"    {_fmt(_round(p, 4))},")
    w("]")
    w(f"eye_centre_mm = {_fmt(_round(g.eye_centre_mm, 4))}   # midpoint between the eyes")
    w(f"ipd_mm = {_fmt(g.ipd_mm)}")
    if not _transform_eq(g.in_body, RigidTransform()):
        w("")
        w("# the glasses frame in the tracker's 6d body frame: p_body = rotation @ p_glasses + translation_mm")
        w("[glasses.in_body]")
        w(f"rotation = {_rows(g.in_body.rotation)}")
        w(f"translation_mm = {_fmt(_round(g.in_body.translation * 1000.0, 4))}")
    h = rig.head
    w("")
    w("# head target from the glasses: source auto = the 6d body when sent, else the 3d markers")
    w("[head]")
    w(f"source = {_fmt(h.source)}")
    w(f"min_markers = {h.min_markers}")
    w(f"match_tolerance_mm = {_fmt(h.match_tolerance_mm)}")
    w(f"max_residual_mm = {_fmt(h.max_residual_mm)}")
    w(f"prediction_s = {_fmt(h.prediction_s)}   # constant-velocity prediction (latency to hide)")
    w(f"coast_s = {_fmt(h.coast_s)}   # after the last fit: coasting (predicted) this long, then lost")
    w(f"rest_position_m = {_fmt(h.rest_position_m)}   # assumed head target before tracking starts")
    for key, f, unit in (("filter", h.filter, "Hz per m/s"), ("orientation_filter", h.orientation_filter,
                                                             "Hz per rad/s")):
        w("")
        w(f"[head.{key}]   # One Euro filter; beta in {unit}")
        w(f"min_cutoff_hz = {_fmt(f.min_cutoff_hz)}")
        w(f"beta = {_fmt(f.beta)}")
        w(f"d_cutoff_hz = {_fmt(f.d_cutoff_hz)}")
        w(f"enabled = {_fmt(f.enabled)}")
    d = rig.display
    w("")
    w(f"# stereo: {' | '.join(PRESENTERS)}")
    w("[display]")
    w(f"stereo = {_fmt(d.stereo)}")
    w(f"refresh_hz = {_fmt(d.refresh_hz)}")
    w(f"swap_eyes = {_fmt(d.swap_eyes)}")
    w(f"near_m = {_fmt(d.near_m)}")
    w(f"far_m = {_fmt(d.far_m)}")
    w(f"vsync = {_fmt(d.vsync)}")
    for s in rig.screens:
        w("")
        w("# corners in the room frame, metres, as seen by the user")
        w("[[screens]]")
        w(f"name = {_fmt(s.name)}")
        w(f"lower_left = {_fmt(_round(s.lower_left, 7))}")
        w(f"lower_right = {_fmt(_round(s.lower_right, 7))}")
        w(f"upper_left = {_fmt(_round(s.upper_left, 7))}")
        if s.upper_right_measured is not None:
            w(f"upper_right = {_fmt(_round(s.upper_right_measured, 7))}   # checked, not used")
        w(f"pixels = {_fmt(list(s.pixels))}")
        w(f"output = {_fmt(s.output)}")
        if s.presenter:
            w(f"presenter = {_fmt(s.presenter)}")
        w(f"fullscreen = {_fmt(s.fullscreen)}")
    f = rig.fighter
    w("")
    w("[fighter]")
    w(f"start_position_m = {_fmt(f.start_position_m)}   # room frame, on the floor")
    w(f"distance_band_m = {_fmt(f.distance_band_m)}   # horizontal distance to the user's head it strikes from")
    if f.character:
        w(f"character = {_fmt(f.character)}")
    w(f"head_radius_m = {_fmt(f.head_radius_m)}   # a hit lands this near the head target")
    w("")
    w("# key name -> command: " + ", ".join(c + " N" if c == "select_character" else c
                                           for c in SUPERVISOR_COMMANDS))
    w("[supervisor.keys]")
    for k, v in rig.supervisor.keys.items():
        w(f"{_key(k)} = {_fmt(v)}")
    w("")
    w("[log]")
    w(f"directory = {_fmt(rig.log.directory)}   # relative to the working directory")
    w(f"csv = {_fmt(rig.log.csv)}")
    for name in DEVICE_FIELDS:
        dev: Device = getattr(rig.devices, name)
        if not dev.enabled and not dev.options:
            continue
        w("")
        w(f"[devices.{name}]")
        w(f"enabled = {_fmt(dev.enabled)}")
        tables = {}
        for k, v in dev.options.items():
            if isinstance(v, Mapping):
                tables[k] = v
            elif k in ("vendor_id", "product_id"):
                w(f"{_key(k)} = 0x{int(v):04x}")
            else:
                w(f"{_key(k)} = {_fmt(v)}")
        for k, table in tables.items():
            w("")
            w(f"[devices.{name}.{k}]")
            for kk, vv in table.items():
                w(f"{_key(kk)} = {_fmt(vv)}")
    return "\n".join(out) + "\n"


def write_atomic(path: str | os.PathLike, text: str, backup: bool = True) -> Path | None:
    """Write ``text`` to ``path`` atomically (temporary file in the same directory, fsync, rename).

    With ``backup``, an existing file is first copied to ``<path>.bak`` (replacing an older
    backup); returns the backup's path, or None.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    bak = None
    if backup and path.exists():
        bak = path.with_name(path.name + ".bak")
        shutil.copy2(path, bak)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return bak


def save_rig(rig: Rig, path: str | os.PathLike, header: str | None = None, backup: bool = True) -> Path | None:
    """Validate ``rig`` by round trip, then write it atomically (see :func:`write_atomic`)."""
    text = dump_rig(rig, header)
    parse_rig(text, str(path))   # never write a file we could not read back
    return write_atomic(path, text, backup)


def with_changes(rig: Rig, **sections) -> Rig:
    """A copy of ``rig`` with whole sections replaced, e.g. ``with_changes(rig, glasses=g)``."""
    return replace(rig, **sections)
