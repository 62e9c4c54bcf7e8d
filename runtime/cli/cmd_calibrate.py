"""`vrfighter calibrate room|glasses|screens`: measure the rig and write its rig file.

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

Exit codes: 0 done, 1 refused (residuals over the thresholds), 2 bad input (an invalid rig file too).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path


class UsageError(Exception):
    """Bad command-line input; the message names the option."""


# ---------------------------------------------------------------------------------------------
# parsers

def register(sub) -> None:
    """Add ``calibrate room|glasses|screens`` to the subcommand parser ``sub``."""
    from . import args as A  # stdlib only (the parser must stay light)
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
    room.add_argument("--max-residual-mm", type=A.positive, metavar="MM",
                      help="refuse when a point's residual exceeds this (default: the procedure's threshold)")
    room.set_defaults(func=run_room)

    gl = csub.add_parser("glasses", help="the glasses' marker layout from frames of them held still")
    _common(gl)
    gl.add_argument("--count", type=A.int_range(3, 64), metavar="N", help="markers on the glasses (default: as in the rig)")
    gl.add_argument("--keep-frame", action="store_true",
                    help="express the layout in the frame of the rig's current layout (keeps eye_centre_mm valid)")
    gl.add_argument("--max-rigidity-mm", type=A.positive, metavar="MM",
                    help="refuse when a marker scatters more than this (RMS) after alignment "
                         "(default: the procedure's threshold)")
    gl.set_defaults(func=run_glasses)

    sc = csub.add_parser("screens", help="screen corners touched with a tracked pointer")
    _common(sc)
    src = sc.add_mutually_exclusive_group(required=True)
    src.add_argument("--pointer", metavar="SPEC", help="tool:ID, body:ID, flystick:ID or marker")
    src.add_argument("--corners", metavar="CORNERS.toml", help="[[screens]] name, corners_tracker_mm or "
                     "corners_room_m (lower-left, lower-right, upper-right, upper-left)")
    sc.add_argument("--screen", action="append", metavar="NAME",
                    help="screen(s) touched, in order (default: every screen of the rig)")
    sc.add_argument("--max-planarity-mm", type=A.positive, metavar="MM", help="default: the procedure's threshold")
    sc.add_argument("--max-angle-deg", type=A.positive, metavar="DEG", help="default: the procedure's threshold")
    sc.add_argument("--max-corner-mm", type=A.positive, metavar="MM", help="default: the procedure's threshold")
    sc.set_defaults(func=run_screens)


def _common(p) -> None:
    from . import args as A  # stdlib only (the parser must stay light)
    p.add_argument("--rig", required=True, metavar="RIG", help="the rig file to start from (or a shipped rig's name)")
    p.add_argument("--out", metavar="FILE", help="where to write (default: the --rig file itself; required "
                   "when --rig names a shipped rig)")
    src = p.add_argument_group("measurements")
    src.add_argument("--recording", metavar="REC", help="a recording from `vrfighter tracker record`")
    src.add_argument("--live", action="store_true", help="receive from the tracker (the rig's [tracker] settings)")
    src.add_argument("--duration", type=A.positive, default=2.0, metavar="S",
                     help="live: seconds to record (per point with a pointer: 1 s)")
    p.add_argument("--tip-mm", metavar="X,Y,Z", help="pointer tip offset in the body frame (body/flystick pointers)")
    p.add_argument("--still-mm", type=A.positive, default=3.0, metavar="R",
                   help="a pointer is still while it stays within R mm")
    p.add_argument("--still-s", type=A.non_negative, default=0.5, metavar="S", help="... for at least S seconds")
    p.add_argument("--force", action="store_true", help="write even when the residuals exceed the thresholds")
    p.add_argument("--dry-run", action="store_true", help="compute and report, write nothing")
    p.add_argument("--json", action="store_true", help="print one JSON object")


# ---------------------------------------------------------------------------------------------
# helpers

def _load(args):
    """``(Rig, output path or None)`` of ``--rig`` and ``--out``."""
    from vrfighter.rig.rigfile import load_rig, resolve_rig_path, shipped_dir

    rig = load_rig(args.rig)
    path = resolve_rig_path(args.rig)
    out = Path(args.out) if args.out else None
    if out is None and not args.dry_run:
        if path.resolve().parent == shipped_dir().resolve():
            raise UsageError(f"--rig {args.rig} is a shipped rig file: give --out FILE for your lab's copy")
        out = path
    return rig, out


def _frames(args, rig) -> tuple[list, list]:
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


def _receive(rig, seconds: float) -> tuple[list, list]:
    from vrfighter.drivers.receiver import Receiver
    from vrfighter.runtime.app.tracker_watch import listen_interface, source_filter
    t = rig.tracker
    frames, times = [], []
    try:
        sources = source_filter(t, sim=False)     # as `run`: the controller only, unless "any"
        receiver = Receiver(t.port, t.multicast_group, listen_interface(t, sources, False), sources,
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
        raise UsageError(f"no tracker data on UDP port {t.port} within {seconds:g} s from "
                         f"{sources.describe()} (is DTrack sending? is the controller in allowed_hosts?)")
    return frames, times


def _pointer(args):
    from vrfighter.calibration.measure import parse_pointer

    tip = None
    if args.tip_mm:
        try:
            tip = [float(v) for v in args.tip_mm.replace(" ", "").split(",")]
        except ValueError:
            raise UsageError(f"--tip-mm {args.tip_mm!r}: three numbers in mm, e.g. 0,0,-120") from None
    return parse_pointer(args.pointer, tip)


def _periods(args, rig, labels: list[str]):
    """Still periods of the pointer: from the recording, or live with a prompt per label."""
    from vrfighter.calibration.errors import CalibrationError
    from vrfighter.calibration.measure import pointer_track, still_periods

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


def _finish(args, what: str, new_rig, out: Path | None, problems: list[str], report: dict,
            lines: list[str]) -> int:
    from vrfighter.calibration.procedures import Refused, write_rig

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
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o).__name__)


def _guard(fn):
    def run(args) -> int:
        from vrfighter.calibration.errors import CalibrationError
        from vrfighter.rig.rigfile import RigFileError

        try:
            return fn(args)
        except (UsageError, CalibrationError, RigFileError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    run.__doc__ = fn.__doc__
    return run


def _or(value, default):
    """``value`` unless the option was not given (``None``)."""
    return default if value is None else value


# ---------------------------------------------------------------------------------------------
# calibrate room | glasses | screens

@_guard
def run_room(args) -> int:
    """``calibrate room``."""
    from vrfighter.calibration import room as room_cal
    from vrfighter.calibration.measure import marker_cloud
    from vrfighter.calibration.procedures import (apply_room, read_points, room_from_markers, room_from_pointer,
                                                  room_from_points)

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
    problems = result.problems(_or(args.max_residual_mm, room_cal.MAX_RESIDUAL_MM))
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
    from vrfighter.calibration import glasses as glasses_cal
    from vrfighter.calibration.measure import body_poses, marker_frames
    from vrfighter.calibration.procedures import apply_glasses

    rig, out = _load(args)
    frames, _ = _frames(args, rig)
    count = args.count or rig.glasses.count
    result = glasses_cal.calibrate_glasses(
        marker_frames(frames), rig.tracker.to_room, count=count,
        bodies=body_poses(frames, rig.tracker.glasses_body_id),
        keep_frame_mm=rig.glasses.markers_mm if args.keep_frame else None,
        tolerance_mm=rig.head.match_tolerance_mm)
    problems = result.problems(_or(args.max_rigidity_mm, glasses_cal.MAX_RIGIDITY_MM), count, rig.head.match_tolerance_mm)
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
    import numpy as np

    from vrfighter.calibration import screens as screens_cal
    from vrfighter.calibration.procedures import apply_screens, read_corners, screens_from_corners, screens_from_pointer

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
        problems += [f"{name}: {p}" for p in r.problems(_or(args.max_planarity_mm, screens_cal.MAX_PLANARITY_MM),
                                                          _or(args.max_angle_deg, screens_cal.MAX_ANGLE_DEG),
                                                          _or(args.max_corner_mm, screens_cal.MAX_CORNER_MM))]
        lines.append(f"screen {name!r}: {r.width_m:.4f} x {r.height_m:.4f} m; planarity "
                     f"{np.abs(r.planarity_mm).max():.2f} mm; angles off square "
                     + ", ".join(f"{a:+.2f}°" for a in r.angle_error_deg)
                     + "; corner residuals " + ", ".join(f"{c:.1f}" for c in r.corner_residuals_mm) + " mm")
        report["screens"][name] = r.to_json()
    return _finish(args, "screens", new_rig, out, problems, report, lines)
