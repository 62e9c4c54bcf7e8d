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
                   multicast_group? "", interface? "" (IPv4, or IPv6 for unicast), allowed_hosts? []
                   ([] = the controller only, ["any"] = any sender; names resolve at load), controller? "",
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
    [cluster]?     CAVE render nodes (:mod:`vrfighter.rig.cluster`): master? "127.0.0.1",
                   interface?, state_port? 5570, control_port? 5571, barrier? true,
                   swap_deadline_ms? (half the frame period), node_wait_ms? 50, heartbeat_ms? 100,
                   lost_after_ms? 400; [cluster.nodes]? node -> [screen names] (default one node
                   per screen); [cluster.keys]? CURVE key files -> :attr:`Rig.cluster`

Entry points (this module is the public front of rig files): :func:`load_rig` (a path or a
shipped rig's name), :func:`parse_rig` (text), :func:`rig_from_dict`, :func:`dump_rig` (commented
TOML text), :func:`save_rig` (atomic write, previous file kept as ``<file>.bak``),
:func:`shipped_rigs`, :func:`shipped_dir`, :func:`resolve_rig_path`. The work is done by one
module per job: :mod:`vrfighter.rig.model` (the dataclasses), :mod:`vrfighter.rig.validate`
(text -> model, with :mod:`vrfighter.rig.fields` for the field-naming errors) and
:mod:`vrfighter.rig.writer` (model -> text, atomic save).
"""


from __future__ import annotations

import os
from pathlib import Path

from .fields import Problem, RigFileError
from .model import (CALIBRATION_MODES, DEFAULT_GLASSES_MM, DEFAULT_SUPERVISOR_KEYS, DEVICE_CHOICES,
                    DEVICE_FIELDS, HEAD_SOURCES, MODE_ROTATION, MODE_UP, PRESENTERS, SCHEMA_VERSION,
                    SUPERVISOR_COMMANDS, Device, Devices, Display, FighterConfig, Glasses, HeadConfig, LogConfig,
                    Rig, Screen, Supervisor, TrackerConfig, Vec3, with_changes)
from .validate import parse_rig, rig_from_dict
from .writer import dump_rig, save_rig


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


__all__ = ["CALIBRATION_MODES", "DEFAULT_GLASSES_MM", "DEFAULT_SUPERVISOR_KEYS", "DEVICE_CHOICES",
           "DEVICE_FIELDS", "HEAD_SOURCES", "MODE_ROTATION", "MODE_UP", "PRESENTERS", "SCHEMA_VERSION",
           "SUPERVISOR_COMMANDS", "Device", "Devices", "Display", "FighterConfig", "Glasses", "HeadConfig",
           "LogConfig", "Problem", "Rig", "RigFileError", "Screen", "Supervisor", "TrackerConfig", "Vec3",
           "dump_rig", "load_rig", "parse_rig", "resolve_rig_path", "rig_from_dict", "save_rig", "shipped_dir",
           "shipped_rigs", "with_changes"]
