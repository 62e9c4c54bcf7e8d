"""`vrfighter calibrate room|glasses|screens` and `vrfighter rig check|list|show`.

Calibration measures a lab's rig and writes the rig file (atomically, previous file kept as
``<file>.bak``); a result whose residuals exceed the thresholds is refused unless ``--force``.
Measurements come from a recording (``vrfighter tracker record``), live from the tracker
(``--live``, using the rig's ``[tracker]`` settings), or from a file of measured points.

- ``calibrate room --points POINTS.toml``: the tracker-to-room transform from at least 3 known room
  points: measured in the file (``tracker_mm``), or by markers placed on all of them at once
  (``--markers``), or by a pointer held still on each in turn (``--pointer tool:0``).
- ``calibrate glasses``: the five-marker layout from the glasses held still, as worn, facing the
  main wall (``--keep-frame``: in the frame of the rig's current layout).
- ``calibrate screens``: each screen's corners from a pointer held still on lower-left,
  lower-right, upper-right and upper-left in turn (``--pointer``), or from ``--corners FILE``.
- ``rig check FILE``: validate a rig file (every problem with its field), print a summary.

Exit codes: 0 done, 1 refused (residuals over the thresholds) or invalid rig file, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from vrfighter.calibration import glasses as glasses_cal
from vrfighter.calibration import room as room_cal
from vrfighter.calibration import screens as screens_cal
from vrfighter.calibration.errors import CalibrationError
from vrfighter.calibration.measure import (body_poses, marker_cloud, marker_frames, parse_pointer, pointer_track,
                                 still_periods)
from vrfighter.calibration.procedures import (Refused, apply_glasses, apply_room, apply_screens, read_corners,
                                    read_points, room_from_markers, room_from_points, room_from_pointer,
                                    screens_from_corners, screens_from_pointer, write_rig)
from vrfighter.rig.projection import eye_distance
from vrfighter.rig.rigfile import (DEVICE_FIELDS, Rig, RigFileError, dump_rig, load_rig, resolve_rig_path, shipped_dir,
                         shipped_rigs)


class UsageError(Exception):
    """Bad command-line input; the message names the option."""


# ---------------------------------------------------------------------------------------------
# parsers

def register(sub) -> None:
    """Add ``calibrate`` and ``rig`` to the subcommand parser ``sub``."""
    cal = sub.add_parser("calibrate", help="measure the rig: room registration, glasses layout, screen corners",
                         description=__doc__.split("\n\n", 1)[1])
    csub = cal.add_subparsers(dest="calibrate_command", metavar="WHAT")
    csub.required = True

    room = csub.add_parser("room", help="tracker-to-room transform from >= 3 known room points")
    _common(room)
    room.add_argument("--points", required=True, metavar="POINTS.toml",
                      help="known room points: [[points]] name, room_m = [x, y, z], optional tracker_mm")
    how = room.add_mutually_exclusive_group()
    how.add_argument("--markers", action="store_true", help="markers lie on all the points at once")
    how.add_argument("--pointer", metavar="SPEC", help="a pointer held on each point in turn: tool:ID, "
                     "body:ID, flystick:ID or marker")
    room.add_argument("--max-residual-mm", type=float, default=room_cal.MAX_RESIDUAL_MM,
                      help="refuse when a point's residual exceeds this")
    room.set_defaults(func=run_room)

    gl = csub.add_parser("glasses", help="the glasses' marker layout from frames of them held still")
    _common(gl)
    gl.add_argument("--count", type=int, metavar="N", help="markers on the glasses (default: as in the rig)")
    gl.add_argument("--keep-frame", action="store_true",
                    help="express the layout in the frame of the rig's current layout (keeps eye_centre_mm valid)")
    gl.add_argument("--max-rigidity-mm", type=float, default=glasses_cal.MAX_RIGIDITY_MM,
                    help="refuse when a marker scatters more than this (RMS) after alignment")
    gl.set_defaults(func=run_glasses)

    sc = csub.add_parser("screens", help="screen corners touched with a tracked pointer")
    _common(sc)
    src = sc.add_mutually_exclusive_group(required=True)
    src.add_argument("--pointer", metavar="SPEC", help="tool:ID, body:ID, flystick:ID or marker")
    src.add_argument("--corners", metavar="CORNERS.toml", help="[[screens]] name, corners_tracker_mm or "
                     "corners_room_m (lower-left, lower-right, upper-right, upper-left)")
    sc.add_argument("--screen", action="append", metavar="NAME",
                    help="screen(s) touched, in order (default: every screen of the rig)")
    sc.add_argument("--max-planarity-mm", type=float, default=screens_cal.MAX_PLANARITY_MM)
    sc.add_argument("--max-angle-deg", type=float, default=screens_cal.MAX_ANGLE_DEG)
    sc.add_argument("--max-corner-mm", type=float, default=screens_cal.MAX_CORNER_MM)
    sc.set_defaults(func=run_screens)

    rig = sub.add_parser("rig", help="check, list or show rig files")
    rsub = rig.add_subparsers(dest="rig_command", metavar="ACTION")
    rsub.required = True
    check = rsub.add_parser("check", help="validate a rig file; every problem names its field")
    check.add_argument("file", metavar="FILE", help="a rig file, or a shipped rig's name")
    check.add_argument("--json", action="store_true", help="print one JSON object")
    check.set_defaults(func=run_check)
    lst = rsub.add_parser("list", help="the shipped rig files")
    lst.add_argument("--json", action="store_true")
    lst.set_defaults(func=run_list)
    show = rsub.add_parser("show", help="print a rig file as the program reads it (normalised TOML)")
    show.add_argument("file", metavar="FILE", help="a rig file, or a shipped rig's name")
    show.set_defaults(func=run_show)


def _common(p) -> None:
    p.add_argument("--rig", required=True, metavar="RIG", help="the rig file to start from (or a shipped rig's name)")
    p.add_argument("--out", metavar="FILE", help="where to write (default: the --rig file itself; required "
                   "when --rig names a shipped rig)")
    src = p.add_argument_group("measurements")
    src.add_argument("--recording", metavar="REC", help="a recording from `vrfighter tracker record`")
    src.add_argument("--live", action="store_true", help="receive from the tracker (the rig's [tracker] settings)")
    src.add_argument("--duration", type=float, default=2.0, metavar="S",
                     help="live: seconds to record (per point with a pointer: 1 s)")
    p.add_argument("--tip-mm", metavar="X,Y,Z", help="pointer tip offset in the body frame (body/flystick pointers)")
    p.add_argument("--still-mm", type=float, default=3.0, metavar="R",
                   help="a pointer is still while it stays within R mm")
    p.add_argument("--still-s", type=float, default=0.5, metavar="S", help="... for at least S seconds")
    p.add_argument("--force", action="store_true", help="write even when the residuals exceed the thresholds")
    p.add_argument("--dry-run", action="store_true", help="compute and report, write nothing")
    p.add_argument("--json", action="store_true", help="print one JSON object")


# ---------------------------------------------------------------------------------------------
# helpers

def _load(args) -> tuple[Rig, Path | None]:
    rig = load_rig(args.rig)
    path = resolve_rig_path(args.rig)
    out = Path(args.out) if args.out else None
    if out is None and not args.dry_run:
        if path.resolve().parent == shipped_dir().resolve():
            raise UsageError(f"--rig {args.rig} is a shipped rig file: give --out FILE for your lab's copy")
        out = path
    return rig, out


def _frames(args, rig: Rig) -> tuple[list, list]:
    """``(frames, times)`` from --recording or --live."""
    if args.recording and args.live:
        raise UsageError("give --recording or --live, not both")
    if args.recording:
        from vrfighter.drivers.dtrack import parse
        from vrfighter.drivers.recording import RecordingError, read_recording
        try:
            rec = read_recording(args.recording)
        except (RecordingError, OSError) as err:
            raise UsageError(f"--recording: {err}") from None
        frames = [parse(d.data) for d in rec.datagrams]
        return frames, [d.t for d in rec.datagrams]
    if args.live:
        return _receive(rig, args.duration)
    raise UsageError("no measurements: give --recording REC or --live")


def _receive(rig: Rig, seconds: float) -> tuple[list, list]:
    from vrfighter.drivers.receiver import Receiver
    t = rig.tracker
    frames, times = [], []
    try:
        receiver = Receiver(t.port, t.multicast_group, t.interface, list(t.allowed_hosts) or None,
                            firewall_to=t.controller)
    except (OSError, ValueError) as err:
        raise UsageError(f"cannot listen on UDP port {t.port}: {err}") from None
    with receiver:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            got = receiver.next(timeout=min(left, 0.5))
            if got is not None:
                frames.append(got.frame)
                times.append(got.arrival)
    if not frames:
        raise UsageError(f"no tracker data on UDP port {t.port} within {seconds:g} s (is DTrack sending?)")
    return frames, times


def _pointer(args):
    tip = None
    if args.tip_mm:
        try:
            tip = [float(v) for v in args.tip_mm.replace(" ", "").split(",")]
        except ValueError:
            raise UsageError(f"--tip-mm {args.tip_mm!r}: three numbers in mm, e.g. 0,0,-120") from None
    return parse_pointer(args.pointer, tip)


def _periods(args, rig: Rig, labels: list[str]):
    """Still periods of the pointer: from the recording, or live with a prompt per label."""
    pointer = _pointer(args)
    if args.live:
        periods = []
        for label in labels:
            print(f"hold the pointer ({pointer.describe()}) still on {label}, then press Enter", file=sys.stderr)
            sys.stdin.readline()
            frames, times = _receive(rig, 1.0)
            t, p = pointer_track(frames, times, pointer)
            found = still_periods(t, p, args.still_mm, 0.5)
            if not found:
                raise CalibrationError(f"{label}: the pointer was not tracked, or moved more than {args.still_mm:g} mm")
            periods.append(max(found, key=lambda s: s.samples))
        return periods
    frames, times = _frames(args, rig)
    t, p = pointer_track(frames, times, pointer)
    if len(t) == 0:
        raise CalibrationError(f"the pointer ({pointer.describe()}) is in none of the frames")
    return still_periods(t, p, args.still_mm, args.still_s)


def _finish(args, what: str, new_rig: Rig, out: Path | None, problems: list[str], report: dict,
            lines: list[str]) -> int:
    report.update(problems=problems, forced=bool(problems and args.force), written=None, backup=None)
    status = 0
    if args.dry_run:
        lines.append("dry run: nothing written")
    else:
        try:
            backup = write_rig(new_rig, out, what, problems, args.force)
            report.update(written=str(out), backup=str(backup) if backup else None)
            lines.append(f"wrote {out}" + (f" (previous file kept as {backup})" if backup else ""))
            if problems:
                lines.append("FORCED despite: " + "; ".join(problems))
        except Refused as err:
            status = 1
            lines.append("REFUSED (use --force to write anyway):")
            lines += [f"  {p}" for p in err.problems]
    if args.json:
        report["status"] = "refused" if status else ("dry-run" if args.dry_run else "written")
        json.dump(report, sys.stdout, indent=2, default=_json_default)
        sys.stdout.write("\n")
    else:
        print("\n".join(lines))
    return status


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o).__name__)


def _guard(fn):
    def run(args) -> int:
        try:
            return fn(args)
        except (UsageError, CalibrationError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        except RigFileError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    run.__doc__ = fn.__doc__
    return run


# ---------------------------------------------------------------------------------------------
# calibrate room | glasses | screens

@_guard
def run_room(args) -> int:
    """``calibrate room``."""
    rig, out = _load(args)
    points = read_points(args.points)
    extra: dict = {}
    if args.markers:
        frames, _ = _frames(args, rig)
        means, scatter = marker_cloud(frames)
        result, match = room_from_markers(points, means)
        extra = {"markers_seen": len(means), "match_rms_mm": match.rms_mm, "runner_up_mm": match.runner_up_mm}
    elif args.pointer:
        periods = _periods(args, rig, [p.name for p in points])
        result = room_from_pointer(points, periods)
    else:
        if args.recording or args.live:
            raise UsageError("with --recording/--live say how the points were marked: --markers or --pointer SPEC")
        result = room_from_points(points)
    problems = result.problems(args.max_residual_mm)
    lines = [f"room registration from {len(result.points)} points: RMS {result.rms_mm:.2f} mm, "
             f"max {result.max_mm:.2f} mm; calibration mode {result.mode} (up axis {result.up_error_deg:.2f}° off)"]
    lines += [f"  {p.name:<24} residual {p.residual_mm:6.2f} mm" for p in result.points]
    r = result.to_room
    lines.append("  rotation rows " + "  ".join("[" + ", ".join(f"{v:+.6f}" for v in row) + "]" for row in r.rotation))
    lines.append("  translation_m [" + ", ".join(f"{v:+.5f}" for v in r.translation) + "]")
    report = {"what": "room", **result.to_json(), **extra}
    return _finish(args, "room", apply_room(rig, result), out, problems, report, lines)


@_guard
def run_glasses(args) -> int:
    """``calibrate glasses``."""
    rig, out = _load(args)
    frames, _ = _frames(args, rig)
    count = args.count or rig.glasses.count
    result = glasses_cal.calibrate_glasses(
        marker_frames(frames), rig.tracker.to_room, count=count,
        bodies=body_poses(frames, rig.tracker.glasses_body_id),
        keep_frame_mm=rig.glasses.markers_mm if args.keep_frame else None,
        tolerance_mm=rig.head.match_tolerance_mm)
    problems = result.problems(args.max_rigidity_mm, count, rig.head.match_tolerance_mm)
    lines = [f"glasses layout from {result.frames_used} of {result.frames_total} frames, "
             f"{len(result.markers_mm)} markers ({'frame of the current layout' if args.keep_frame else 'room axes, origin at the centroid'}):"]
    for p, rms, seen in zip(result.markers_mm, result.marker_rms_mm, result.seen):
        lines.append(f"  [{p[0]:8.2f}, {p[1]:8.2f}, {p[2]:8.2f}] mm   scatter {rms:.2f} mm RMS, seen {seen}x")
    lines.append(f"  largest distance std {result.pair_std_mm:.2f} mm; smallest signature gap "
                 f"{result.signature_gap_mm:.1f} mm")
    if result.in_body is not None:
        lines.append("  6d body seen: glasses.in_body updated")
    report = {"what": "glasses", **result.to_json()}
    return _finish(args, "glasses", apply_glasses(rig, result), out, problems, report, lines)


@_guard
def run_screens(args) -> int:
    """``calibrate screens``."""
    rig, out = _load(args)
    if args.corners:
        results = screens_from_corners(rig, read_corners(args.corners))
    else:
        names = args.screen or [s.name for s in rig.screens]
        labels = [f"{corner.replace('_', '-')} of {n!r}" for n in names for corner in screens_cal.CORNER_NAMES]
        results = screens_from_pointer(rig, names, _periods(args, rig, labels))
    problems, lines, report = [], [], {"what": "screens", "screens": {}}
    new_rig = apply_screens(rig, results)
    for name, r in results.items():
        problems += [f"{name}: {p}" for p in r.problems(args.max_planarity_mm, args.max_angle_deg, args.max_corner_mm)]
        lines.append(f"screen {name!r}: {r.width_m:.4f} x {r.height_m:.4f} m; planarity "
                     f"{np.abs(r.planarity_mm).max():.2f} mm; angles off square "
                     + ", ".join(f"{a:+.2f}°" for a in r.angle_error_deg)
                     + "; corner residuals " + ", ".join(f"{c:.1f}" for c in r.corner_residuals_mm) + " mm")
        report["screens"][name] = r.to_json()
    return _finish(args, "screens", new_rig, out, problems, report, lines)


# ---------------------------------------------------------------------------------------------
# rig check | list | show

def _device_problems(rig: Rig) -> list[str]:
    """What the drivers themselves say about their tables (if they are installed)."""
    out = []
    try:
        from vrfighter.drivers import keypad
        for where, table in (("supervisor.keys", rig.supervisor.keys),
                             ("devices.keypad.keys", rig.devices.keypad.options.get("keys"))):
            if table:
                try:
                    keypad.parse_key_map(table, where)
                except keypad.KeyMapError as err:
                    out.append(str(err))
    except ImportError:
        pass
    try:
        from vrfighter.drivers import trigger
        codes = rig.devices.trigger.options.get("codes")
        if codes:
            try:
                trigger.parse_codes(codes, "devices.trigger.codes")
            except trigger.TriggerError as err:
                out.append(str(err))
    except ImportError:
        pass
    try:
        from vrfighter.drivers import emitter
        hz = rig.devices.emitter.options.get("refresh_hz")
        if rig.devices.emitter.enabled and hz is not None:
            try:
                emitter.check_refresh_hz(hz)
            except ValueError as err:
                out.append(f"devices.emitter.refresh_hz: {err}")
    except ImportError:
        pass
    return out


def summary(rig: Rig) -> dict:
    """A JSON-able overview of a rig (what `rig check` prints)."""
    rest = rig.head.rest_position_m
    screens = []
    for s in rig.screens:
        screens.append({"name": s.name, "width_m": round(s.width_m, 6), "height_m": round(s.height_m, 6),
                        "pixels": list(s.pixels), "presenter": rig.presenter_of(s), "output": s.output,
                        "normal": np.round(s.normal, 6).tolist(),
                        "rest_head_distance_m": round(eye_distance(s.lower_left, s.lower_right, s.upper_left, rest), 4)})
    sig = rig.glasses.distance_signature_mm()
    return {
        "name": rig.name, "description": rig.description, "file": rig.source,
        "tracker": {"port": rig.tracker.port, "multicast_group": rig.tracker.multicast_group,
                    "calibration": rig.tracker.calibration, "glasses_body_id": rig.tracker.glasses_body_id,
                    "allowed_hosts": list(rig.tracker.allowed_hosts)},
        "glasses": {"markers": rig.glasses.count, "ipd_mm": rig.glasses.ipd_mm,
                    "signature_gap_mm": round(float(np.diff(sig).min()), 3) if len(sig) > 1 else None},
        "display": {"stereo": rig.display.stereo, "refresh_hz": rig.display.refresh_hz},
        "screens": screens,
        "devices": {name: getattr(rig.devices, name).enabled for name in DEVICE_FIELDS},
    }


def run_check(args) -> int:
    """``rig check``: exit 0 when valid (warnings allowed), 1 when not."""
    try:
        rig = load_rig(args.file)
    except RigFileError as err:
        if args.json:
            json.dump({"ok": False, "file": err.file, "line": err.line,
                       "problems": [{"field": p.field, "reason": p.reason} for p in err.problems],
                       "warnings": []}, sys.stdout, indent=2)
            sys.stdout.write("\n")
        else:
            print(str(err), file=sys.stderr)
        return 1
    device = _device_problems(rig)
    ok = not device
    if args.json:
        json.dump({"ok": ok, "file": rig.source, "line": None,
                   "problems": [{"field": d.split(":", 1)[0], "reason": d.split(":", 1)[-1].strip()} for d in device],
                   "warnings": list(rig.warnings), "summary": summary(rig)}, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0 if ok else 1
    s = summary(rig)
    print(f"{rig.source}: {'ok' if ok else 'INVALID'} - rig {rig.name!r}")
    t = s["tracker"]
    print(f"  tracker: UDP {t['port']}" + (f" multicast {t['multicast_group']}" if t["multicast_group"] else "")
          + f", {t['calibration']} calibration, glasses body {t['glasses_body_id']}")
    g = s["glasses"]
    print(f"  glasses: {g['markers']} markers (signature gap {g['signature_gap_mm']} mm), IPD {g['ipd_mm']:g} mm")
    print(f"  display: {s['display']['stereo']} at {s['display']['refresh_hz']:g} Hz")
    for sc in s["screens"]:
        print(f"  screen {sc['name']!r}: {sc['width_m']:g} x {sc['height_m']:g} m, {sc['pixels'][0]}x{sc['pixels'][1]} px, "
              f"{sc['presenter']} on output {sc['output']}, rest head {sc['rest_head_distance_m']:g} m in front")
    enabled = [n for n, on in s["devices"].items() if on]
    print(f"  devices: {', '.join(enabled) if enabled else 'none enabled'}")
    for w in rig.warnings:
        print(f"  warning: {w}")
    for d in device:
        print(f"  problem: {d}")
    return 0 if ok else 1


def run_list(args) -> int:
    names = shipped_rigs()
    if args.json:
        out = {}
        for n in names:
            r = load_rig(n)
            out[n] = {"file": r.source, "description": r.description}
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    for n in names:
        r = load_rig(n)
        print(f"{n:<10} {r.description}")
    return 0


def run_show(args) -> int:
    try:
        rig = load_rig(args.file)
    except RigFileError as err:
        print(str(err), file=sys.stderr)
        return 1
    sys.stdout.write(dump_rig(rig, header=f"vrfighter rig file (normalised from {rig.source})"))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run ``calibrate ...`` or ``rig ...`` on their own (before they are wired into the CLI)."""
    parser = argparse.ArgumentParser(prog="vrfighter")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    register(sub)
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
