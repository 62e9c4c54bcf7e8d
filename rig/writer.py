"""A :class:`~vrfighter.rig.model.Rig` -> commented TOML text, and the rig file written atomically.

:func:`dump_rig` gives text that :func:`vrfighter.rig.validate.parse_rig` reads back to an equal
rig; :func:`save_rig` checks that round trip, keeps the previous file as ``<file>.bak`` and writes
the new one whole or not at all.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Mapping

import numpy as np

from vrfighter.geom.atomic import backup_copy, write_text_atomic

from .geometry import RigidTransform
from .model import (DEVICE_FIELDS, PRESENTERS, SCHEMA_VERSION, SUPERVISOR_COMMANDS, Device, Devices, Glasses,
                    HeadConfig, Rig, TrackerConfig)
from .validate import parse_rig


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
    _tracker(w, rig.tracker)
    _glasses(w, rig.glasses)
    _head(w, rig.head)
    _display(w, rig)
    _fighter_supervisor_log(w, rig)
    _devices(w, rig.devices)
    if rig.cluster is not None:
        _cluster(w, rig.cluster)
    return "\n".join(out) + "\n"


def _tracker(w, t: TrackerConfig) -> None:
    """``[tracker]`` and ``[tracker.to_room]``."""
    w("")
    w("# DTrack output: UDP port, optional multicast group; glasses body id as numbered in DTrack")
    w("[tracker]")
    w(f"port = {t.port}")
    w(f"calibration = {_fmt(t.calibration)}   # DTrack room calibration: \"normal\" (Z up) or \"powerwall\" (Y up)")
    w(f"glasses_body_id = {t.glasses_body_id}")
    w(f"multicast_group = {_fmt(t.multicast_group or '')}")
    if t.interface:
        w(f"interface = {_fmt(t.interface)}")
    w(f"allowed_hosts = {_fmt(list(t.allowed_hosts))}   # [] = the controller only; [\"any\"] = any sender")
    if t.controller:
        w(f"controller = {_fmt(t.controller)}")
    w(f"command_port = {t.command_port}")
    w(f"rate_hz = {_fmt(t.rate_hz)}")
    w("")
    w("# p_room = rotation @ p_tracker + translation_m (rotation given as rows)")
    w("[tracker.to_room]")
    w(f"rotation = {_rows(t.to_room.rotation)}")
    w(f"translation_m = {_fmt(_round(t.to_room.translation, 7))}")


def _glasses(w, g: Glasses) -> None:
    """``[glasses]`` and, unless the identity, ``[glasses.in_body]``."""
    w("")
    w("# glasses frame, mm: X to the wearer's right, Y up, Z out of the back of the head")
    w("[glasses]")
    w("markers_mm = [")
    for p in g.markers_mm:
        w(f"    {_fmt(_round(p, 4))},")
    w("]")
    w(f"eye_centre_mm = {_fmt(_round(g.eye_centre_mm, 4))}   # midpoint between the eyes")
    w(f"ipd_mm = {_fmt(g.ipd_mm)}")
    if g.in_body != RigidTransform():
        w("")
        w("# the glasses frame in the tracker's 6d body frame: p_body = rotation @ p_glasses + translation_mm")
        w("[glasses.in_body]")
        w(f"rotation = {_rows(g.in_body.rotation)}")
        w(f"translation_mm = {_fmt(_round(g.in_body.translation * 1000.0, 4))}")


def _head(w, h: HeadConfig) -> None:
    """``[head]`` and its two filter tables."""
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


def _display(w, rig: Rig) -> None:
    """``[display]`` and every ``[[screens]]``."""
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


def _fighter_supervisor_log(w, rig: Rig) -> None:
    """``[fighter]``, ``[supervisor.keys]`` and ``[log]``."""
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


def _devices(w, devices: Devices) -> None:
    """The device tables in use or configured."""
    for name in DEVICE_FIELDS:
        dev: Device = getattr(devices, name)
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


def _cluster(w, c) -> None:
    """``[cluster]``, ``[cluster.nodes]`` and ``[cluster.keys]`` (:mod:`vrfighter.rig.cluster`)."""
    ms = lambda v: _fmt(round(float(v) * 1000.0, 6))  # noqa: E731
    w("")
    w("# CAVE render nodes over ZeroMQ: the master's address and ports, the swap barrier's timing")
    w("[cluster]")
    w(f"master = {_fmt(c.master)}")
    if c.interface:
        w(f"interface = {_fmt(c.interface)}")
    w(f"state_port = {c.state_port}")
    w(f"control_port = {c.control_port}")
    w(f"barrier = {_fmt(c.barrier)}")
    if c.swap_deadline_given:
        w(f"swap_deadline_ms = {ms(c.swap_deadline_s)}")
    w(f"node_wait_ms = {ms(c.node_wait_s)}")
    w(f"heartbeat_ms = {ms(c.heartbeat_s)}")
    w(f"lost_after_ms = {ms(c.lost_after_s)}")
    w("")
    w("[cluster.nodes]   # node name -> the screens it drives")
    for name, screens in c.nodes.items():
        w(f"{_key(name)} = {_fmt(list(screens))}")
    if c.keys is not None:
        w("")
        w("[cluster.keys]")
        for key in ("master_public", "master_secret", "nodes_public", "node_secret"):
            v = getattr(c.keys, key)
            if v is not None:
                w(f"{key} = {_fmt(str(v))}")


def save_rig(rig: Rig, path: str | os.PathLike, header: str | None = None, backup: bool = True) -> Path | None:
    """Validate ``rig`` by round trip, then write it atomically (:func:`vrfighter.geom.atomic.write_atomic`).

    With ``backup``, an existing file is first copied to ``<path>.bak`` (replacing an older
    backup); returns the backup's path, or None.
    """
    text = dump_rig(rig, header)
    parse_rig(text, str(path))   # never write a file we could not read back
    bak = backup_copy(path) if backup else None
    write_text_atomic(path, text)
    return bak
