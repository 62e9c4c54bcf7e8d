"""`vrfighter run`: the rig.

    vrfighter run [--rig FILE] [--sim [--motion MODEL] [--hide START:END[:IDS]]] [--headless]
                  [--no-render] [--duration S] [--commands FILE] [--character NAME]
                  [--stereo MODE] [--view wall|operator] [--mode follow|fixed] [--log FILE]
                  [--report DIR | --no-report] [--json] [--cluster [--render]]

On the wall (``--rig wall``): the real tracker's datagrams on the rig's port, the stereo
renderer full screen, the supervisor's keys on this terminal and in the window. ``--sim`` is the
laptop mode (default rig ``laptop``): a simulated tracker sends real DTrack datagrams over UDP
loopback. Without a display (no ``DISPLAY``/``WAYLAND_DISPLAY``) ``--sim`` runs headless: a
20 s session with the shipped demo command script (``runtime/app/scripts/demo.txt``) unless
``--commands``/``--duration`` say otherwise, rendered offscreen. At the end the session log is
summarised by ``vrfighter report`` into ``--report DIR`` (default: beside the log) and the
summary is printed. See :mod:`vrfighter.runtime.app.session` for the threads and the frame loop.

Without ``--sim`` it prints the UDP port and interface it listens on and whom it accepts; while
no datagram arrives (none within 2 s of the start, or none for 1 s) the console panel and the
operator view show an alarm with the likely causes, and the log records ``tracker_silent`` /
``tracker_back``.

``--cluster`` (a CAVE, issue 22): this process is the master; it runs the tracker, fighter, console
and log as ever and publishes one frame state per frame to the render nodes (``vrfighter node``)
of the rig's ``[cluster]`` table instead of rendering (``--render``: as well).

Exit codes: 0 the session ran (whatever happened in it), 2 bad options or data, 1 a device or
socket could not be opened, 3 the tracker never delivered a datagram.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path


DEMO_DURATION_S = 20.0


def register(sub) -> None:
    """Add ``run`` to the subcommand parser ``sub``."""
    from . import args as A  # stdlib only (the parser must stay light)
    p = sub.add_parser("run", help="run the rig (--sim: laptop mode with the simulated tracker)")
    p.add_argument("--rig", metavar="FILE", help="rig file or shipped rig name (default: laptop with --sim, else wall)")
    p.add_argument("--sim", action="store_true", help="laptop mode: the simulated tracker over UDP loopback")
    p.add_argument("--motion", default="sway", metavar="sway|dodge|walk|FILE",
                   help="--sim: the simulated user's head motion (default: sway)")
    p.add_argument("--hide", action="append", default=[], metavar="START:END[:IDS]",
                   help="--sim: hide the glasses' markers (all, or IDS) from START to END s; repeatable")
    p.add_argument("--headless", action="store_true", help="no window: render offscreen, frames paced by a clock")
    p.add_argument("--no-render", action="store_true", help="do not render at all (headless)")
    p.add_argument("--duration", type=A.positive, metavar="S", help="stop after S seconds")
    p.add_argument("--commands", metavar="FILE", help="command script: lines 'TIME COMMAND'")
    p.add_argument("--character", metavar="NAME", help="starting character (default: the rig's, else the first)")
    p.add_argument("--stereo", metavar="MODE", type=A.stereo_mode, help="presenter (default: the rig's display.stereo)")
    p.add_argument("--view", choices=("wall", "operator"), help="what the window shows (default: operator "
                   "with --sim, else wall)")
    p.add_argument("--mode", choices=("follow", "fixed"), default="follow",
                   help="strike target: follow the head until the hit, or fixed where it was at the command")
    p.add_argument("--log", metavar="FILE", help="session log (default: <rig log directory>/session-TIME.jsonl)")
    p.add_argument("--report", metavar="DIR", help="write the report here (default: beside the log)")
    p.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    p.add_argument("--port", type=A.port, metavar="PORT", help="tracker UDP port (default: the rig's; --sim: a free one)")
    p.add_argument("--seed", type=A.non_negative_int, default=0, help="--sim: seed of the simulated noise and sway")
    p.add_argument("--no-devices", action="store_true", help="do not open the rig's optional devices")
    p.add_argument("--no-fetch", action="store_true",
                   help="do not download the default datasets when no data directory exists yet")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--cluster", action="store_true",
                   help="CAVE master: publish each frame to the render nodes of the rig's [cluster] table "
                        "(vrfighter node) instead of rendering here")
    p.add_argument("--render", action="store_true", help="--cluster: render here as well")
    p.set_defaults(func=run)


def has_display(env=os.environ) -> bool:
    """A window system to open a window on."""
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def options_from_args(args, env=os.environ):
    """:class:`vrfighter.runtime.app.session.SessionOptions` from the command line (the display decides the
    headless demo defaults)."""
    from vrfighter.runtime.app.commands import DEMO_SCRIPT
    from vrfighter.runtime.app.session import SessionOptions

    headless = bool(args.headless or args.no_render or not has_display(env))
    commands, duration = args.commands, args.duration
    if args.sim and headless and commands is None:
        commands = str(DEMO_SCRIPT)
        duration = DEMO_DURATION_S if duration is None else duration
    cluster = bool(getattr(args, "cluster", False))
    render = not args.no_render and (not cluster or bool(getattr(args, "render", False)))
    return SessionOptions(rig=args.rig or ("laptop" if args.sim else "wall"), sim=args.sim, motion=args.motion,
                          hide=tuple(args.hide), seed=args.seed, headless=headless, render=render, cluster=cluster,
                          duration_s=duration, commands=commands, character=args.character, stereo=args.stereo,
                          view=args.view, log_path=args.log, mode=args.mode, data_dir=getattr(args, "data", None),
                          port=args.port, console=not args.json, devices=not args.no_devices)


def _fetch_if_missing(args) -> int | None:
    """A fresh machine: fill the user cache from the datasets' public sources first."""
    from vrfighter.runtime.data.datadir import DataDirError, resolve_data_dir
    try:
        data = resolve_data_dir(getattr(args, "data", None))
    except DataDirError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if data.exists:
        return None
    if getattr(args, "no_fetch", False) or not args.sim:
        print(f"error: {data.describe()}", file=sys.stderr)
        return 2
    from vrfighter.runtime.data.datasets import fetch, load_manifest
    print(f"no motion-capture data yet; downloading the default datasets into {data.path}", file=sys.stderr)
    report = fetch(load_manifest(), data.path, progress=not args.json)
    print(report.summary(), file=sys.stderr)
    return None if resolve_data_dir(getattr(args, "data", None)).exists else 2


def run(args) -> int:
    from vrfighter.runtime.app.commands import ScriptError
    from vrfighter.runtime.app.session import Session, SessionError

    import logging

    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    if getattr(args, "cluster", False):
        from vrfighter.runtime.cluster import ClusterUnavailable, require
        try:
            require()
        except ClusterUnavailable as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    code = _fetch_if_missing(args)
    if code is not None:
        return code
    options = options_from_args(args)
    if not args.json:
        what = "simulated tracker" if options.sim else "tracker"
        pace = "headless" if options.headless else "window"
        script = f", script {options.commands}" if options.commands else ""
        length = f", {options.duration_s:g} s" if options.duration_s else ", until q / Ctrl-C"
        print(f"vrfighter run: rig {options.rig}, {what}, {pace}{script}{length}", file=sys.stderr, flush=True)
    session = Session(options, out=sys.stdout)
    session.announce = lambda line: print(line, file=sys.stderr, flush=True)
    try:
        result = session.run()
    except (SessionError, ScriptError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1 if "cannot listen" in str(err) else 2
    except KeyboardInterrupt:
        print("interrupted before the session started", file=sys.stderr)
        return 130
    summary = result.summary()
    if not args.no_report:
        from vrfighter.runtime.app.report import write_report
        out_dir = Path(args.report) if args.report else result.log_path.with_suffix("")
        try:
            report = write_report(result.log_path, out_dir)
            summary["report"] = str(out_dir)
            summary["report_summary"] = str(out_dir / "summary.json")
            summary["report_figures"] = {k: report.summary.get(k) for k in
                                         ("strikes", "hits", "misses", "hit_error_m") if k in report.summary}
        except Exception as err:   # noqa: BLE001 - the log is the data; a failed picture is reported
            summary["report_error"] = str(err)
    if args.json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_summary(summary))
    return _tracker_exit(summary)


def _tracker_exit(summary: dict) -> int:
    """3 when the tracker never delivered a datagram (said on stderr), else 0."""
    tracker = summary.get("tracker") or {}
    if tracker.get("ever_received", True):
        return 0
    print(f"error: {tracker.get('message') or 'the tracker never delivered a datagram'}", file=sys.stderr)
    return 3


def _tracker_text(s: dict) -> str:
    """``tracker: UDP port 5000 (all interfaces (IPv4)): 180 datagrams, 1 silence, ...``."""
    t = s.get("tracker") or {}
    if not t:
        return ""
    head = f"tracker: UDP port {t.get('port')} ({t.get('interface')}), accepting {t.get('allowed')}: "
    if not t.get("ever_received"):
        head += "NEVER DELIVERED"
    else:
        head += f"{t.get('datagrams')} datagrams, {t.get('silences')} silence(s)"
    if t.get("rejected_sources"):
        head += f"; {t['rejected_sources']} from other hosts dropped"
    return head


def _error_text(s: dict) -> str:
    e = (s.get("report_figures") or {}).get("hit_error_m") or {}
    if e.get("median") is None:
        return ""
    return f"; hit error median {e['median'] * 100:.1f} cm, max {e['max'] * 100:.1f} cm"


def _startup_text(s: dict) -> str:
    """``first frame 1.23 s after the process started (session 0.3, database 0.9, ...)``."""
    marks = s.get("startup_s") or {}
    if s.get("first_frame_s") is None:
        return "first frame: none"
    steps = ", ".join(f"{k.replace('_', ' ')} {v:.2f}" for k, v in marks.items() if k != "first_frame")
    return f"first frame {s['first_frame_s']:.2f} s after the process started ({steps} s)"


def format_summary(s: dict) -> str:
    """The end-of-session lines a supervisor reads."""
    lines = [f"session: {s['frames']} frames in {s['duration_s']:.1f} s (stopped: {s['stop']}); "
             f"render {s['render']}",
             f"strikes {s['strikes']}: {s['hits']} hits, {s['misses']} misses" + _error_text(s),
             f"frame time median {s['frame_ms_median']} ms, p99 {s['frame_ms_p99']} ms, max {s['frame_ms_max']} ms; "
             f"tracker-to-frame {s['tracker_to_frame_ms_median']} ms median"
             if s.get("tracker_to_frame_ms_median") is not None else "tracker-to-frame: no tracker data",
             _startup_text(s),
             f"log: {s['log']}"]
    if _tracker_text(s):
        lines.insert(3, _tracker_text(s))
    if s.get("report"):
        lines.append(f"report: {s['report']} (summary {s['report_summary']})")
    if s.get("report_error"):
        lines.append(f"report failed: {s['report_error']}")
    if s.get("cluster"):
        from vrfighter.runtime.app.cluster_link import summary_line
        lines.append(summary_line(s["cluster"]))
    for e in s.get("errors") or []:
        lines.append(f"note: {e}")
    return "\n".join(lines)
