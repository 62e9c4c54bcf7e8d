"""Rig-file text -> a validated :class:`~vrfighter.rig.model.Rig`, every bad field named.

:func:`parse_rig` (TOML text) and :func:`rig_from_dict` (a parsed document) check each section of
the schema in :mod:`vrfighter.rig.rigfile`, collect every problem with its dotted field name and
raise one :class:`~vrfighter.rig.fields.RigFileError`; legal but suspicious values become
:attr:`Rig.warnings <vrfighter.rig.model.Rig.warnings>`.
"""

from __future__ import annotations

import difflib
import ipaddress
import math
import re
import tomllib
from pathlib import Path
from typing import Mapping

import numpy as np

from vrfighter.geom.rotation import nearest_rotation

from .fields import (Bad, Checker, MISSING, Problem, RigFileError, convert, join_field, kind_of, number)
from .filters import OneEuroConfig
from .geometry import RigidTransform
from .model import (CALIBRATION_MODES, DEVICE_CHOICES, DEVICE_FIELDS, Device, Devices, Display, FighterConfig,
                    Glasses, HEAD_SOURCES, HeadConfig, LogConfig, MODE_ROTATION, MODE_UP, PRESENTERS, Rig,
                    SCHEMA_VERSION, SUPERVISOR_COMMANDS, Screen, Supervisor, TrackerConfig, Vec3)

IPD_RANGE_MM = (40.0, 85.0)
RECTANGLE_TOL_DEG = 1.0          # screen corners: the angle at lower_left must be 90° +- this
UPPER_RIGHT_TOL_M = 0.01         # a given upper_right may differ this much from the parallelogram's
UP_AXIS_TOL_DEG = 15.0           # tracker.to_room vs the calibration mode's up axis (warning)
SCREEN_SIZE_M = (0.05, 30.0)

_KEY_RE = re.compile(r"^([A-Za-z0-9_]+|0[xX][0-9A-Fa-f]+)$")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\- ]*$")
_IDENT_RE = re.compile(r"^[a-z][a-z0-9_]*$")


# ---------------------------------------------------------------------------------------------
# sections

def _read_tracker(c: Checker, doc: Mapping) -> TrackerConfig | None:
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
        _check_ip(c, "tracker.interface", interface, v6=group is None)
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
    sources = _resolve_sources(c, tuple(hosts or ()), controller)
    if len(c.problems) > n_before:
        return None
    return TrackerConfig(port, mode, body_id, group, interface, tuple(hosts), controller, command_port,
                         rate, to_room, sources)


def _resolve_sources(c: Checker, hosts: tuple[str, ...], controller: str | None) -> tuple[str, ...] | None:
    """The receiver's allow-list, host names resolved now (so a typo fails at load and in
    ``rig check``, naming the field): ``allowed_hosts`` when given (``["any"]``: any sender), else
    the controller alone; neither: no sender (warned)."""
    from vrfighter.drivers.sources import ANY, AllowedHostsError, resolve_allowed_hosts

    def resolve(where: str, entry: str):
        try:
            return resolve_allowed_hosts([entry])
        except AllowedHostsError as err:
            c.bad(where, str(err).split(": ", 1)[-1])
            return None

    if controller is not None and controller.lower() != ANY:
        controller_filter = resolve("tracker.controller", controller)
    else:
        controller_filter = None
    if hosts:
        addresses: set[str] = set()
        for i, entry in enumerate(hosts):
            found = resolve(f"tracker.allowed_hosts[{i}]", entry)
            if found is not None and found.accepts_any:
                return (ANY,)
            if found is not None:
                addresses |= {str(a) for a in found.addresses}
        return tuple(sorted(addresses))
    if controller_filter is not None:
        return tuple(sorted(str(a) for a in controller_filter.addresses))
    c.warn("tracker.allowed_hosts", "neither tracker.controller nor tracker.allowed_hosts names the "
           "controller: `vrfighter run` (without --sim) accepts tracker data from no host; name the "
           "controller, or say allowed_hosts = [\"any\"] to accept any sender")
    return ()


def _check_ip(c: Checker, where: str, text: str, v6: bool = False) -> None:
    """An IPv4 address (``v6``: or an IPv6 one, e.g. ``"::"`` or ``"::1"``, for a unicast socket)."""
    try:
        ipaddress.IPv4Address(text)
    except ValueError:
        try:
            if not v6:
                raise
            ipaddress.IPv6Address(text.split("%", 1)[0])
        except ValueError:
            kind = "an IPv4 or IPv6 address" if v6 else "an IPv4 address (multicast is joined over IPv4)"
            c.bad(where, f"{text!r} is not {kind}")


def _host_ok(text: str) -> bool:
    try:
        ipaddress.ip_address(text)
        return True
    except ValueError:
        return bool(re.match(r"^[A-Za-z0-9]([A-Za-z0-9.-]{0,251}[A-Za-z0-9])?$", text))


def _read_rotation(c: Checker, table: Mapping, where: str):
    rows = c.get(table, "rotation", where, "matrix3", MODE_ROTATION["powerwall"])
    if rows is None:
        return None
    r = np.array(rows)
    err = float(np.abs(r @ r.T - np.eye(3)).max())
    if err > 1e-3:
        c.bad(join_field(where, "rotation"), f"not a rotation matrix (rows not orthonormal, error {err:.2g})")
        return None
    if np.linalg.det(r) < 0.0:
        c.bad(join_field(where, "rotation"), "is a reflection (determinant -1), not a rotation; "
              "check the handedness of the axes")
        return None
    return nearest_rotation(r)


def _read_to_room(c: Checker, t: Mapping, mode: str | None) -> RigidTransform | None:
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


def layout_problem(markers_mm) -> str | None:
    """Why a glasses marker layout (n, 3), millimetres, cannot be a tracked rigid body, or None
    when it can: at least 3 finite markers, spanning 1..500 mm (so millimetres were given), no two
    closer than 5 mm (the tracker could not separate them), not collinear."""
    m = np.asarray(markers_mm, dtype=np.float64)
    if m.ndim != 2 or m.shape[1] != 3:
        return f"expected a list of [x, y, z] triples, got shape {m.shape}"
    if len(m) < 3:
        return f"a rigid body needs at least 3 markers, got {len(m)}"
    if not np.all(np.isfinite(m)):
        return "values must be finite"
    d = np.linalg.norm(m[:, None] - m[None], axis=-1)
    span = float(d.max())
    i, j = np.triu_indices(len(m), 1)
    if span < 1.0:
        return f"the markers span only {span:.3g} mm: the layout is in millimetres (did you give metres?)"
    if span > 500.0:
        return f"the markers span {span:.0f} mm, more than glasses can (millimetres expected)"
    if float(d[i, j].min()) < 5.0:
        return f"two markers are {float(d[i, j].min()):.1f} mm apart (less than 5 mm: the tracker cannot separate them)"
    if np.linalg.svd(m - m.mean(axis=0), compute_uv=False)[1] < 1.0:
        return "the markers are collinear: the orientation is undefined"
    return None


def _check_signature(c: Checker, m: np.ndarray, head_tol_mm: float) -> None:
    """Warnings for a legal layout that identifies poorly or is not centred."""
    d = np.linalg.norm(m[:, None] - m[None], axis=-1)
    i, j = np.triu_indices(len(m), 1)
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


def _read_glasses(c: Checker, doc: Mapping, head_tol_mm: float) -> Glasses | None:
    g = c.table(doc, "glasses", "glasses", required=True)
    if g is None:
        return None
    c.unknown(g, {"markers_mm", "eye_centre_mm", "ipd_mm", "in_body"}, "glasses")
    n_before = len(c.problems)
    markers = c.get(g, "markers_mm", "glasses", "points")
    if markers is not None:
        m = np.array(markers).reshape(-1, 3)
        problem = layout_problem(m)
        if problem is not None:
            c.bad("glasses.markers_mm", problem)
        else:
            _check_signature(c, m, head_tol_mm)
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


def _read_filter(c: Checker, head: Mapping, key: str, default: OneEuroConfig) -> OneEuroConfig | None:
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


def _read_head(c: Checker, doc: Mapping) -> HeadConfig | None:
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


def _read_display(c: Checker, doc: Mapping) -> Display | None:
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


def _read_screens(c: Checker, doc: Mapping, rest: Vec3 | None) -> tuple[Screen, ...] | None:
    value = doc.get("screens", MISSING)
    if value is MISSING:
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
            c.bad(f"{where}.output", f"expected a monitor index or name, got {kind_of(output)}")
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


def _check_rectangle(c: Checker, where: str, ll, lr, ul, ur, rest) -> None:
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


def _read_fighter(c: Checker, doc: Mapping) -> FighterConfig | None:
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


def _check_key_table(c: Checker, table: Mapping, where: str) -> dict[str, str] | None:
    out, seen, ok = {}, {}, True
    for key, command in table.items():
        path = join_field(where, key)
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
            c.bad(path, f"expected a command string, got {kind_of(command)}")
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


def _read_supervisor(c: Checker, doc: Mapping) -> Supervisor | None:
    s = c.table(doc, "supervisor", "supervisor")
    if s is None:
        return None if "supervisor" in doc else Supervisor()
    c.unknown(s, {"keys"}, "supervisor")
    keys = c.table(s, "keys", "supervisor.keys")
    if keys is None:
        return None if "keys" in s else Supervisor()
    checked = _check_key_table(c, keys, "supervisor.keys")
    return None if checked is None else Supervisor(checked)


def _read_log(c: Checker, doc: Mapping) -> LogConfig | None:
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


def _read_devices(c: Checker, doc: Mapping) -> Devices | None:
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


def _read_codes(c: Checker, table, where: str) -> dict[str, int] | None:
    if not isinstance(table, dict):
        c.bad(where, f"expected a table of event = byte, got {kind_of(table)}")
        return None
    out, ok = {}, True
    for event, value in table.items():
        path = join_field(where, event)
        if not _IDENT_RE.match(event):
            c.bad(path, "event names are lower-case identifiers like strike_start")
            ok = False
            continue
        v = convert(value, "byte")
        if isinstance(v, Bad):
            c.bad(path, v.reason)
            ok = False
            continue
        out[event] = v
    return out if ok else None


def _read_cluster(c: Checker, doc: Mapping, source: str | None):
    """``[cluster]`` (:mod:`vrfighter.rig.cluster`): its problems join the file's, each named
    ``cluster.<field>``; node screens are checked against the file's ``[[screens]]`` names."""
    if "cluster" not in doc:
        return None
    from .cluster import ClusterConfigError, cluster_from_dict

    screens = doc.get("screens")
    names = [s.get("name") for s in screens if isinstance(s, Mapping)] if isinstance(screens, list) else []
    try:
        return cluster_from_dict(doc["cluster"], [n for n in names if isinstance(n, str)],
                                 Path(source).parent if source else None)
    except ClusterConfigError as err:
        for where, reason in err.problems:
            c.bad(where, reason)
        return None


# ---------------------------------------------------------------------------------------------
# entry points

def rig_from_dict(doc: Mapping, source: str | None = None) -> Rig:
    """Validate a parsed TOML document; raises :class:`RigFileError` listing every problem."""
    c = Checker()
    if not isinstance(doc, Mapping):
        raise RigFileError([Problem("", "the rig file must be a TOML table")], source)
    c.unknown(doc, {"rig", "tracker", "glasses", "head", "display", "screens", "fighter", "supervisor",
                    "log", "devices", "cluster"}, "")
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
    cluster = _read_cluster(c, doc, source)
    if c.problems:
        raise RigFileError(c.problems, source)
    if source and not name:
        name = Path(source).stem
    return Rig(tracker, glasses, display, screens, head, fighter, supervisor, log, devices, name,
               description, source, tuple(c.warnings), cluster)


def parse_rig(text: str, source: str | None = None) -> Rig:
    """Parse and validate rig-file text; TOML syntax errors carry the line number."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        m = re.search(r"line (\d+)", str(err))
        raise RigFileError([Problem("", f"not valid TOML: {err}")], source,
                           int(m.group(1)) if m else None) from None
    return rig_from_dict(doc, source)
