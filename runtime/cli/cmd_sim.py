"""`vrfighter sim-tracker`: a simulated ART DTrack controller on the network.

Sends what a real controller sends (``fr``, ``ts``, ``6dcal``, the glasses as a ``6d`` body and
their markers as ``3d``) over UDP to ``--host``/``--port`` (or a ``--multicast`` group) at
``--rate`` Hz, and answers DTrack2 remote commands on TCP ``--command-port`` so that a client can
start and stop the measurement. ``--replay`` resends a recording from ``vrfighter tracker record``
with its original timing instead. Prints one summary line at the end (``--json``: one object).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from contextlib import ExitStack


DEFAULT_DATA_PORT = 5000
"""DTrack's usual data port: :data:`vrfighter.sim.sender.DEFAULT_DATA_PORT` (a test checks they agree;
the parser does not import the simulator)."""
DEFAULT_COMMAND_PORT = 50105
"""DTrack2's remote-command port: :data:`vrfighter.sim.command_server.DEFAULT_COMMAND_PORT` (likewise)."""
MAX_RATE_HZ = 300.0
"""The simulator's highest rate: :data:`vrfighter.sim.tracker.MAX_RATE_HZ` (likewise)."""


def register(sub) -> None:
    """Add ``sim-tracker`` to the subcommand parser ``sub``."""
    from . import args as A  # stdlib only (the parser must stay light)
    p = sub.add_parser("sim-tracker", help="simulated ART DTrack controller: glasses over UDP, "
                                           "remote commands over TCP",
                       description=__doc__.split("\n\n", 1)[1],
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    net = p.add_argument_group("network")
    net.add_argument("--host", default="127.0.0.1", type=A.host, help="destination host of the datagrams")
    net.add_argument("--port", type=A.port, default=DEFAULT_DATA_PORT, help="destination UDP port")
    net.add_argument("--multicast", metavar="GROUP", type=A.host, help="send to this multicast group "
                     "(e.g. 224.0.1.0) instead of --host")
    net.add_argument("--ttl", type=A.int_range(0, 255), default=1, help="multicast TTL")
    net.add_argument("--interface", metavar="ADDR", type=A.host, help="local IPv4 address to send multicast from")
    net.add_argument("--source-port", type=A.port, default=0, metavar="PORT",
                     help="UDP port to send from (a real controller uses 50107); 0 = any")
    net.add_argument("--rate", type=A.positive, default=60.0, help=f"frame rate in Hz (1..{MAX_RATE_HZ:g})")
    net.add_argument("--command-port", default=str(DEFAULT_COMMAND_PORT), metavar="PORT",
                     help="TCP port of the remote-command server; 0 = any free port, 'off' = none")
    net.add_argument("--bind", metavar="ADDR", type=A.host, help="address the command server listens on "
                     "(default: 127.0.0.1 when sending to this host, else 0.0.0.0)")
    net.add_argument("--wait-start", action="store_true",
                     help="send nothing until a client sends 'dtrack2 tracking start'")
    net.add_argument("--loss", type=A.probability, default=0.0, metavar="P", help="probability a datagram is lost")
    net.add_argument("--jitter-ms", type=A.non_negative, default=0.0, metavar="J",
                     help="each datagram leaves up to J ms late (uniform), the schedule does not drift")

    user = p.add_argument_group("user and tracker")
    user.add_argument("--motion", default="sway", metavar="sway|dodge|walk|FILE",
                      help="head motion model, or a head-pose CSV file (time_s,x_m,y_m,z_m,qw,qx,qy,qz)")
    user.add_argument("--layout", metavar="TOML", help="marker layout: a TOML file with "
                      "markers_mm = [[x, y, z], ...] (top level or in [glasses]), mm, glasses frame")
    user.add_argument("--body-id", type=A.int_range(0, 9999), default=None, help="6d body id of the glasses (default 0)")
    user.add_argument("--calibration", choices=("powerwall", "normal"), default="powerwall",
                      help="room calibration the controller reports in (powerwall = Y up = room axes)")
    user.add_argument("--noise-mm", type=A.non_negative, default=0.5, help="marker noise, standard deviation "
                      "per coordinate in mm")
    user.add_argument("--occlude", default="", metavar="IDS",
                      help="layout marker indices never seen, 0-based, e.g. '0,3'")
    user.add_argument("--hide", action="append", default=[], metavar="START:END[:IDS]",
                      help="hide markers (all, or the 0-based IDS) from START to END seconds; "
                           "repeatable, e.g. --hide 2:2.5 --hide 4:6:0,1")
    user.add_argument("--dropout", type=A.probability, default=0.0, metavar="P",
                      help="probability per frame that each other marker is not seen")
    user.add_argument("--stray", type=A.int_range(0, 1000), default=0, metavar="N", help="stray reflections per frame")
    user.add_argument("--shuffle-markers", action="store_true", help="3d markers in random order")
    user.add_argument("--no-markers", action="store_true", help="do not send the 3d line")
    user.add_argument("--seed", type=A.non_negative_int, default=0, help="seed of all randomness")

    run = p.add_argument_group("run")
    run.add_argument("--duration", type=A.positive, metavar="S", help="stop after S seconds (default: "
                     "until interrupted, or the end of a replay)")
    run.add_argument("--pause", action="append", default=[], metavar="START:END",
                     help="send nothing from START to END seconds (END may be 'inf': stop sending); "
                          "repeatable; the receiver's tracker alarm can be tried with it")
    run.add_argument("--replay", metavar="RECORDING", help="resend a recording from "
                     "`vrfighter tracker record` with its timing (motion options are ignored)")
    run.add_argument("--truth", metavar="CSV", help="write the true head pose of every frame made "
                     "(fr, time, position, quaternion, target, sent) to this CSV file")
    run.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    run.add_argument("--quiet", action="store_true", help="no start-up line on stderr")
    p.set_defaults(func=run_sim)


class UsageError(ValueError):
    """A bad option value; the message names the option."""


def parse_command_port(text: str) -> int | None:
    """``'off'`` -> None, else a port number 0..65535."""
    if text.lower() in ("off", "none", "-1"):
        return None
    try:
        port = int(text)
    except ValueError:
        raise UsageError(f"--command-port {text!r}: expected a port number, 0 or 'off'") from None
    if not 0 <= port <= 65535:
        raise UsageError(f"--command-port {port}: outside 0..65535")
    return port


def load_layout(path: str):
    """The glasses layout (a :class:`vrfighter.sim.constellation.GlassesBody`) from a TOML file
    (``markers_mm``, optional ``body_id``); UsageError naming the file otherwise."""
    import tomllib

    from vrfighter.sim.constellation import ConstellationError, GlassesBody

    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise UsageError(f"--layout {path}: {getattr(err, 'strerror', None) or err}") from None
    except UnicodeDecodeError as err:
        raise UsageError(f"--layout {path}: not UTF-8 text (byte {err.start}); save it as UTF-8") from None
    table = doc.get("glasses", doc)
    try:
        return GlassesBody.from_mapping(table)
    except ConstellationError as err:
        raise UsageError(f"--layout {path}: glasses.{err}") from None


def build_config(args):
    """The simulator configuration (a :class:`vrfighter.sim.tracker.SimConfig`) from the options;
    raises UsageError naming the option."""
    from vrfighter.sim.constellation import GlassesBody, MarkerModel, parse_marker_indices, parse_occlusion
    from vrfighter.sim.room import TrackerToRoom
    from vrfighter.sim.tracker import SimConfig

    glasses = load_layout(args.layout) if args.layout else GlassesBody()
    if args.body_id is not None:
        glasses = GlassesBody(glasses.markers_mm, args.body_id)
    try:
        occluded = parse_marker_indices(args.occlude, glasses.count)
    except ValueError as err:
        raise UsageError(f"--occlude: {err}") from None
    try:
        occlusions = tuple(parse_occlusion(text, glasses.count) for text in args.hide)
    except ValueError as err:
        raise UsageError(f"--hide: {err}") from None
    try:
        markers = MarkerModel(noise_mm=args.noise_mm, occluded=occluded, dropout=args.dropout,
                              stray=args.stray, shuffle=args.shuffle_markers)
        return SimConfig(rate_hz=args.rate, glasses=glasses, markers=markers, occlusions=occlusions,
                         tracker_to_room=TrackerToRoom.from_mode(args.calibration),
                         send_markers=not args.no_markers, loss=args.loss,
                         jitter_ms=args.jitter_ms, seed=args.seed)
    except ValueError as err:
        raise UsageError(str(err)) from None


def load_replay(path: str) -> list[tuple[float, bytes]]:
    """``(t, datagram)`` pairs of a recording from ``vrfighter tracker record`` (``t`` in seconds
    since the first datagram), read with ``vrfighter.drivers.recording.read_recording``."""
    from vrfighter.drivers.recording import RecordingError, read_recording

    try:
        recording = read_recording(path)
    except (OSError, RecordingError) as err:
        raise UsageError(f"--replay {path}: {err}") from None
    if not len(recording):
        raise UsageError(f"--replay {path}: the recording holds no datagram")
    return [(d.t, d.data) for d in recording]


class TruthWriter:
    """CSV of the true pose per frame: ``fr`` and the head-pose columns, then the target and
    whether the datagram was sent. Readable back as a head-pose track by ``--motion``."""

    def __init__(self, path: str, tracker):
        import csv

        from vrfighter.sim.head_motion import HEAD_CSV_COLUMNS

        self.columns = ("fr",) + HEAD_CSV_COLUMNS + ("target_x_m", "target_y_m", "target_z_m", "sent")
        self._tracker = tracker
        from vrfighter.geom.atomic import AtomicFile

        self._atomic = AtomicFile(path)   # renamed over `path` at close: whole or not at all
        self._fh = self._atomic.file
        self._csv = csv.writer(self._fh, lineterminator="\n")
        self._fh.write("# vrfighter sim-tracker ground truth: room frame, metres, seconds; "
                       "quaternion body-to-room, scalar first\n")
        self._csv.writerow(self.columns)

    def __call__(self, sim) -> None:
        from scipy.spatial.transform import Rotation

        q = Rotation.from_matrix(sim.truth.rotation).as_quat()  # x y z w
        q = q if q[3] >= 0 else -q
        target = self._tracker.config.glasses.target(sim.truth)
        p = sim.truth.position
        self._csv.writerow([sim.frame.fr, f"{sim.t:.6f}", *(f"{v:.6f}" for v in p),
                            *(f"{v:.8f}" for v in (q[3], q[0], q[1], q[2])),
                            *(f"{v:.6f}" for v in target), int(sim.send)])

    def close(self) -> None:
        self._atomic.commit()


def summary_line(stats, mode: str) -> str:
    """The one line printed at the end: what was sent, lost and how late, from ``stats``
    (:class:`vrfighter.sim.sender.SendStats`)."""
    seconds = (stats.last_send - stats.first_send) if stats.sent > 1 else 0.0
    return (f"sim-tracker: {mode}: sent {stats.sent} datagrams in {seconds:.2f} s "
            f"({stats.rate_hz:.2f} Hz); lost {stats.lost}, gated {stats.gated}, "
            f"late-skipped {stats.late_skipped}, send errors {stats.send_errors}; "
            f"lateness mean {stats.mean_late_s * 1e3:.3f} ms, max {stats.max_late_s * 1e3:.3f} ms")


def default_bind(destination: str) -> str:
    """Listen on loopback when the datagrams stay on this host, else on every interface."""
    import ipaddress

    try:
        return "127.0.0.1" if ipaddress.ip_address(destination).is_loopback else "0.0.0.0"
    except ValueError:
        return "127.0.0.1" if destination == "localhost" else "0.0.0.0"


def check_options(args) -> int | None:
    """Validate the options that need no file; returns the command port (None = off)."""
    from vrfighter.sim.sender import is_multicast

    command_port = parse_command_port(args.command_port)
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise UsageError(f"--duration {args.duration}: expected a positive number of seconds")
    if args.wait_start and command_port is None:
        raise UsageError("--wait-start needs the command server (--command-port is off)")
    if args.multicast and not is_multicast(args.multicast):
        raise UsageError(f"--multicast {args.multicast}: not an IPv4 multicast address (224.0.0.0/4)")
    return command_port


def run_sim(args) -> int:
    """Exit 0 after the run, 2 for a bad option or file, 1 when a socket cannot be opened."""
    from vrfighter.sim.command_server import CommandServer, ControllerState
    from vrfighter.sim.head_motion import HeadTrackError, motion_from_name
    from vrfighter.sim.sender import SendStats, UdpSender, parse_pause, paused_items
    from vrfighter.sim.tracker import SimTracker, replay_items, run_stream, seconds_of_day, stream_items

    try:
        command_port = check_options(args)
        try:
            pauses = [parse_pause(text) for text in args.pause]
        except ValueError as err:
            raise UsageError(f"--pause {err}") from None
        if args.replay:
            records, tracker = load_replay(args.replay), None
        else:
            tracker = SimTracker(motion_from_name(args.motion, seed=args.seed), build_config(args))
    except (UsageError, HeadTrackError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    destination = args.multicast or args.host
    state = ControllerState(tracking=not args.wait_start)
    started: list[float] = []       # the monotonic start time, once the stream runs
    if tracker is not None:
        config = tracker.config
        state.frame_counter = lambda: current_fr(config, started)
        mode = f"{args.motion} at {config.rate_hz:g} Hz"
    else:
        mode = f"replay of {len(records)} datagrams"
    with ExitStack() as resources:
        try:
            sender = resources.enter_context(
                UdpSender(destination, args.port, ttl=args.ttl, interface=args.interface,
                          source_port=args.source_port))
        except OSError as err:
            print(f"error: cannot open the UDP socket to {destination}:{args.port}: {err}", file=sys.stderr)
            return 1
        server = None
        if command_port is not None:
            try:
                server = resources.enter_context(
                    CommandServer(state, args.bind or default_bind(destination), command_port))
            except OSError as err:
                print(f"error: command server on port {command_port}: {err} "
                      "(use --command-port 0 for any free port, or off)", file=sys.stderr)
                return 1
        if tracker is not None:
            truth = None
            if args.truth:
                try:
                    truth = TruthWriter(args.truth, tracker)
                except OSError as err:
                    print(f"error: --truth {args.truth}: {err}", file=sys.stderr)
                    return 2
                resources.callback(truth.close)
            items = stream_items(tracker, on_frame=truth)
            skip_late = 2.0 / tracker.config.rate_hz    # a stalled controller does not burst
        else:
            items = replay_items(records)
            skip_late = math.inf                        # a replay sends everything
        if not args.quiet:
            where = f"commands on {server.host}:{server.port}" if server else "no command server"
            waiting = "; waiting for 'dtrack2 tracking start'" if args.wait_start else ""
            print(f"sim-tracker: {mode} to {destination}:{args.port}; {where}{waiting}",
                  file=sys.stderr, flush=True)

        def on_start(t0: float) -> None:
            started.append(t0)
            if tracker is not None:     # ts of frame 0 = the wall clock when sending starts
                tracker.ts_origin = seconds_of_day(time.time())

        if pauses:
            items = paused_items(items, pauses)
        stop = threading.Event()
        resources.callback(_install_sigterm(stop))
        stats = SendStats()
        try:
            run_stream(items, sender.send, state=state, wait_start=args.wait_start,
                       duration_s=args.duration, stop=stop, skip_late_s=skip_late, stats=stats,
                       on_start=on_start)
        except KeyboardInterrupt:
            pass
    if args.json:
        print(json.dumps({"mode": "simulate" if tracker is not None else "replay",
                          "destination": f"{destination}:{args.port}", **stats.as_dict()}))
    else:
        print(summary_line(stats, mode))
    return 0


def current_fr(config, started: list[float]) -> int:
    """The frame counter now (for command-channel messages): frames since the stream started."""
    if not started:
        return config.first_fr
    return config.first_fr + int((time.monotonic() - started[0]) * config.rate_hz)


def _install_sigterm(stop: threading.Event):
    """Make SIGTERM end the run cleanly (summary printed); returns a function restoring the old
    handler. Only possible in the main thread; elsewhere a no-op."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    return lambda: signal.signal(signal.SIGTERM, previous)
