"""``vrfighter tracker listen|record``: look at, or record, what a DTrack controller sends.

- ``vrfighter tracker listen [--port 5000] [--multicast GROUP] [--interface IP] [--allow IP ...]
  [--json] [--count N] [--timeout S] [--lost-after S] [--firewall HOST]``: print each decoded
  frame. ``--json``: one object per datagram with ``fr``, ``ts`` (or null), ``bodies``
  (``{id, quality, pos_mm, rot}``, ``rot`` row-major 3x3), ``markers`` (``{id, quality,
  pos_mm}``), ``flysticks`` (``{id, quality, pos_mm, rot, buttons, joysticks}``, buttons as
  booleans), ``errors`` (``{line, column, reason}``) and ``source`` ("host:port"). Tracking
  lost/reacquired events and the final counters go to stderr.
- ``vrfighter tracker record --port P --out FILE [--count N | --duration S] [...]``: store every
  accepted datagram with its arrival time (format: :mod:`vrfighter.drivers.recording`); replay it with
  ``vrfighter sim-tracker --replay FILE``.

Exit codes: 0 done; 1 nothing arrived within ``--timeout``; 2 bad arguments or the port cannot
be opened.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


DEFAULT_PORT = 5000
"""DTrack's usual data port: :data:`vrfighter.drivers.receiver.DEFAULT_PORT` (a test checks they
agree; the parser does not import the drivers)."""


def register(subparsers) -> None:
    """Add ``tracker listen`` and ``tracker record`` to the top-level subcommands."""
    parser = subparsers.add_parser("tracker", help="listen to or record a DTrack tracker",
                                   description="Receive DTrack UDP output: print or record it.")
    sub = parser.add_subparsers(dest="tracker_command", metavar="ACTION")
    sub.required = True

    listen = sub.add_parser("listen", help="print decoded frames",
                            description="Receive DTrack datagrams and print each decoded frame.")
    _common(listen)
    listen.add_argument("--json", action="store_true", help="one JSON object per datagram")
    listen.add_argument("--count", type=_positive_int, metavar="N", help="stop after N frames")
    listen.set_defaults(func=run_listen)

    record = sub.add_parser("record", help="store datagrams with their arrival times",
                            description="Store every datagram with its arrival time as JSON Lines "
                                        "(base64 payload, seconds since the first datagram).")
    _common(record)
    record.add_argument("--out", required=True, metavar="FILE", help="recording to write")
    stop = record.add_mutually_exclusive_group()
    stop.add_argument("--count", type=_positive_int, metavar="N", help="stop after N datagrams")
    stop.add_argument("--duration", type=_positive_float, metavar="S", help="stop after S seconds")
    record.set_defaults(func=run_record)


def _positive_int(text: str) -> int:
    from . import args as A

    return A.positive_int(text)


def _positive_float(text: str) -> float:
    from . import args as A

    return A.positive(text)   # finite too: --timeout 1e400 would wait forever


def _common(parser) -> None:
    from . import args as A  # stdlib only (the parser must stay light)
    parser.add_argument("--port", type=A.port, default=DEFAULT_PORT,
                        help=f"UDP port DTrack sends to (default {DEFAULT_PORT})")
    parser.add_argument("--multicast", metavar="GROUP", type=A.host, help="join this multicast group (224.0.0.0/4)")
    parser.add_argument("--interface", metavar="IP", type=A.host,
                        help="local interface address: the multicast membership's, or the unicast bind address")
    parser.add_argument("--allow", metavar="IP", nargs="+", action="extend", type=A.host,
                        help="accept datagrams only from these addresses (others are counted and dropped)")
    parser.add_argument("--timeout", type=_positive_float, metavar="S",
                        help="give up (exit 1) after S seconds without a datagram")
    parser.add_argument("--lost-after", type=_positive_float, default=0.5, metavar="S",
                        help="report tracking lost after S seconds of silence (default 0.5)")
    parser.add_argument("--firewall", metavar="HOST", type=A.host,
                        help="send the stateful-firewall datagram to HOST:50107 (the controller)")


def _open(args, **callbacks):
    """The :class:`vrfighter.drivers.receiver.Receiver` the options describe (not yet started)."""
    from vrfighter.drivers.receiver import Receiver

    return Receiver(port=args.port, multicast_group=args.multicast, interface=args.interface,
                    allowed_sources=args.allow, lost_after=args.lost_after, firewall_to=args.firewall,
                    on_event=lambda e: print(f"tracker: {e.kind}: {e.detail}", file=sys.stderr, flush=True),
                    **callbacks)


def _describe(received) -> list[str]:
    f = received.frame
    ts = f.seconds_of_day
    lines = [f"fr {f.fr if f.fr is not None else '-'}  ts {'-' if ts is None else f'{ts:.6f}'}  "
             f"bodies {len(f.bodies or ())}  markers {len(f.markers or ())}  "
             f"flysticks {len(f.flysticks or ()) + len(f.flysticks_v1 or ())}  errors {len(f.errors)}"]
    for b in f.bodies or ():
        x, y, z = b.pos_mm
        lines.append(f"  body {b.id}  q {b.quality:.3f}  pos_mm {x:.3f} {y:.3f} {z:.3f}")
    for m in f.markers or ():
        x, y, z = m.pos_mm
        lines.append(f"  marker {m.id}  q {m.quality:.3f}  pos_mm {x:.3f} {y:.3f} {z:.3f}")
    for s in (f.flysticks or ()) + (f.flysticks_v1 or ()):
        pressed = [i for i, b in enumerate(s.buttons) if b]
        lines.append(f"  flystick {s.id}  q {s.quality:.3f}  buttons {pressed}  joysticks {list(s.joysticks)}")
    for e in f.errors:
        lines.append(f"  error {e}")
    return lines


def _summary(receiver) -> str:
    s = receiver.stats()
    return (f"tracker: {s.frames} frames, {s.superseded} superseded, {s.missing_frames} missing in "
            f"{s.gaps} gaps, {s.parse_errors} with errors, {s.rejected_sources} from other sources, "
            f"{s.oversize} oversize")


def run_listen(args) -> int:
    """Print frames until ``--count`` is reached, ``--timeout`` passes silently, or Ctrl-C."""
    from vrfighter.drivers.dtrack import to_json_dict

    try:
        receiver = _open(args)
    except (OSError, ValueError) as err:
        print(f"error: tracker listen on port {args.port}: {err}", file=sys.stderr)
        return 2
    printed = 0
    code = 0
    with receiver:
        try:
            while args.count is None or printed < args.count:
                got = receiver.next(timeout=args.timeout)
                if got is None:
                    print(f"error: no datagram on port {receiver.port} within {args.timeout} s",
                          file=sys.stderr)
                    code = 1
                    break
                if args.json:
                    obj = to_json_dict(got.frame)
                    obj["source"] = f"{got.source[0]}:{got.source[1]}"
                    sys.stdout.write(json.dumps(obj) + "\n")
                else:
                    sys.stdout.write("\n".join(_describe(got)) + "\n")
                sys.stdout.flush()
                printed += 1
        finally:
            print(_summary(receiver), file=sys.stderr)
    return code


def run_record(args) -> int:
    """Record until ``--count`` datagrams, ``--duration`` seconds, ``--timeout`` or Ctrl-C."""
    from vrfighter.drivers.recording import RecordingWriter
    from vrfighter.geom.atomic import AtomicFile

    try:
        # rows go to a temporary file renamed over --out at the end: an existing file is replaced whole
        target = AtomicFile(args.out)
        writer = RecordingWriter(args.out, port=args.port, multicast=args.multicast, file=target.file)
    except OSError as err:
        print(f"error: cannot write the recording ({args.out}: {err.strerror or err})", file=sys.stderr)
        return 2
    limit = args.count

    def store(data, arrival, source):
        if limit is None or writer.count < limit:
            writer.write(data, arrival, source)

    try:
        receiver = _open(args, on_datagram=store)
    except (OSError, ValueError) as err:
        target.abort()
        print(f"error: tracker record on port {args.port}: {err}", file=sys.stderr)
        return 2
    code = 0
    start = time.monotonic()
    try:
        with receiver:
            while True:
                now = time.monotonic()
                if limit is not None and writer.count >= limit:
                    break
                if args.duration is not None and now - start >= args.duration:
                    break
                last = receiver.stats().last_arrival
                if args.timeout is not None and now - (last if last is not None else start) >= args.timeout:
                    print(f"error: no datagram on port {receiver.port} within {args.timeout} s",
                          file=sys.stderr)
                    code = 1
                    break
                time.sleep(0.005)
            print(_summary(receiver), file=sys.stderr)
    finally:
        writer.close()
        target.commit()
    print(f"tracker: wrote {writer.count} datagrams to {args.out}", file=sys.stderr)
    return code
