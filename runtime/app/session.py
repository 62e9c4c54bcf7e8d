"""A running session of the rig: threads, the frame loop, the log. ``vrfighter run`` drives it.

Threads::

    sim-tracker (--sim) ──UDP loopback──► dtrack-receiver ──newest datagram──┐
    console keys / HID keypad / command script ──► CommandBus ────────────────┤
                                                                             ▼
    frame loop (this thread): head update → fighter behaviour → strike requests ─► retrieval worker
                              ◄── finished selections (polled, never waited for) ◄─┘
                              → adaptation (one step) → render → session log row

- **tracker**: a :class:`vrfighter.drivers.receiver.Receiver` on the rig's port (``--sim``: a free
  loopback port, with :class:`vrfighter.sim.tracker.SimTracker` sending real DTrack datagrams to it from
  its own thread, exactly as the wall's controller would); each frame takes the newest datagram.
- **tracker health**: :class:`vrfighter.runtime.app.tracker_watch.TrackerWatch` (the rig's allow-list:
  the controller only unless ``allowed_hosts = ["any"]``; an alarm on the console and the HUD when
  no datagram came within 2 s of the start or for 1 s; ``tracker_silent`` / ``tracker_back`` /
  ``tracker_status`` in the log; :attr:`SessionResult.tracker` says whether any ever came).
- **head**: :class:`vrfighter.rig.head.HeadTracker` (markers -> filtered head target, eyes).
- **behaviour**: :class:`vrfighter.runtime.app.fighter.Fighter` (guard, step, turn, strike, recover, hold).
- **retrieval**: :class:`vrfighter.runtime.app.search_worker.SearchWorker` runs
  :meth:`vrfighter.motion.retrieval.Retriever.search` for each strike request; the strike starts in the
  first frame after its selection is back (one frame after the command, the search taking a
  couple of milliseconds).
- **adaptation**: :class:`vrfighter.runtime.app.animator.Animator` (one :class:`vrfighter.motion.adaptation.Adapter`
  placed in the room).
- **render**: :class:`vrfighter.runtime.render.live.LiveRenderer` into the window, or offscreen headless
  (``render=False``: not at all).
- **log**: :class:`vrfighter.runtime.app.sessionlog.SessionLog` (every event of the module docstring there,
  one frame row per frame with its stage timings).

Pacing. In a window the swap (vsync) paces the loop. Headless, a clock does, at the display
rate; when the tracker runs at the display rate (within 10 %) the frames are *locked to the
tracker*: while datagrams come, a frame starts as soon as the next datagram is in (but not
sooner than 0.9 periods after the last frame), so the head the frame uses is fresh (the
tracker-to-frame latency the benchmark quotes); when none comes for 1.5 periods the clock
starts the frame anyway.

Shutdown: ``q`` (console or window), the window's close button, ``quit`` from any source,
Ctrl-C, SIGTERM or the end of ``duration_s``: the loop ends at the next frame, the threads are
stopped, the log is synced and closed. Nothing a frame meets (a bad datagram, a failed search,
a render error) ends the session: it is logged and counted.
"""

from __future__ import annotations

import gc
import hashlib
import logging
import math
import signal
import statistics
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .commands import CommandBus, ScriptScheduler, load_script, parse_script
from .fighter import Fighter, FighterParams, FighterState
from .sessionlog import SessionLog, make_header
from .startup import StartupMarks

log = logging.getLogger("vrfighter.session")

TIMING_KEYS = ("tracker_ms", "head_ms", "behaviour_ms", "adapt_ms", "render_ms", "log_ms")
"""Stage timings of a frame row (milliseconds)."""


@dataclass
class SessionOptions:
    """What ``vrfighter run`` was asked for.

    ``rig``: a rig file or shipped rig name; ``sim``: simulated tracker on loopback; ``motion``:
    the simulated user's head motion (``sway``, ``dodge``, ``walk``, a head-pose CSV, or a
    :class:`vrfighter.sim.head_motion.HeadMotion`), centred on the rig's head rest position; ``hide``:
    simulator occlusion windows ``START:END[:IDS]`` (``"5:6"``: the glasses unseen for a
    second); ``headless``: no window, clock-paced; ``render``: draw (headless: offscreen);
    ``duration_s``: stop after that long (None: until quit); ``commands``: a command script file
    (or ``script_text``); ``character``: the starting one; ``stereo``: presenter mode (default
    the rig's; headless falls back to mono for display-only modes); ``view``: ``wall`` or
    ``operator``; ``log_path``: the session log (default under the rig's log directory);
    ``mode``: ``follow`` or ``fixed`` strike targets; ``port``: receiver port override (0:
    free); ``console``: live status panel and raw keys when on a terminal.
    """

    rig: str = "laptop"
    sim: bool = False
    motion: Any = "sway"
    hide: Sequence[str] = ()
    noise_mm: float = 0.5
    seed: int = 0
    headless: bool = False
    render: bool = True
    duration_s: float | None = None
    commands: str | None = None
    script_text: str | None = None
    character: str | None = None
    stereo: str | None = None
    view: str | None = None
    log_path: str | None = None
    mode: str = "follow"
    data_dir: str | None = None
    cache: str | None = None
    port: int | None = None
    console: bool = True
    eye_width_px: int = 640
    devices: bool = True
    cluster: bool = False          # CAVE master: publish a frame state per frame to the render nodes


@dataclass
class SessionResult:
    """What a finished session reports: the log, counts, and per-frame stage timings (ms)."""

    log_path: Path
    frames: int
    duration_s: float
    strikes: int
    hits: int
    misses: int
    stop_reason: str
    timings: dict[str, list[float]] = field(default_factory=dict)
    frame_ms: list[float] = field(default_factory=list)
    latency_ms: list[float] = field(default_factory=list)
    command_latency_frames: list[int] = field(default_factory=list)
    render: str = ""
    errors: list[str] = field(default_factory=list)
    startup: dict[str, float] = field(default_factory=dict)
    tracker: dict = field(default_factory=dict)   # TrackerWatch.summary: port, datagrams, silences...
    cluster: dict | None = None    # the cluster master's figures (--cluster)

    def summary(self) -> dict:
        def med(v):
            return round(statistics.median(v), 3) if v else None

        def p99(v):
            return round(float(np.percentile(v, 99)), 3) if v else None

        return {"log": str(self.log_path), "frames": self.frames, "duration_s": round(self.duration_s, 3),
                "strikes": self.strikes, "hits": self.hits, "misses": self.misses, "stop": self.stop_reason,
                "frame_ms_median": med(self.frame_ms), "frame_ms_p99": p99(self.frame_ms),
                "frame_ms_max": round(max(self.frame_ms), 3) if self.frame_ms else None,
                "tracker_to_frame_ms_median": med(self.latency_ms),
                "stages_ms_median": {k: med(v) for k, v in self.timings.items()},
                "command_to_strike_frames_max": max(self.command_latency_frames, default=None),
                "render": self.render, "errors": self.errors,
                "first_frame_s": self.startup.get("first_frame"), "startup_s": dict(self.startup),
                "tracker": dict(self.tracker),
                **({"cluster": self.cluster} if self.cluster is not None else {})}


class SessionError(RuntimeError):
    """The session could not start (bad rig, no data, socket busy...); the message says which."""


def database_hash(db) -> str:
    """A SHA-256 over what identifies a database: code version, clustering and take keys."""
    h = hashlib.sha256()
    h.update(str(getattr(db, "code", "")).encode())
    h.update(str(getattr(db, "clustering_key", "")).encode())
    for name, key in sorted(getattr(db, "take_keys", {}).items()):
        h.update(f"{name}={key};".encode())
    return h.hexdigest()


def sim_motion(name_or_motion, rest: Sequence[float], seed: int = 0):
    """The simulated user's head motion centred on the rig's head rest position."""
    from vrfighter.sim.head_motion import RandomWalk, ScriptedDodge, StandingSway, Volume, motion_from_name
    if not isinstance(name_or_motion, str):
        return name_or_motion
    centre = tuple(float(v) for v in rest)
    if name_or_motion == "sway":
        return StandingSway(centre=centre, seed=seed)
    if name_or_motion == "dodge":
        return ScriptedDodge(base=StandingSway(centre=centre, seed=seed))
    if name_or_motion == "walk":
        low = (centre[0] - 0.4, centre[1] - 0.1, centre[2] - 0.3)
        high = (centre[0] + 0.4, centre[1] + 0.05, centre[2] + 0.3)
        return RandomWalk(volume=Volume(low, high), seed=seed)
    return motion_from_name(name_or_motion, seed=seed)


class Session:
    """One run of the rig (module docstring). Build, then :meth:`run` (blocks until the end);
    :meth:`stop` may be called from any thread (or a signal handler)."""

    def __init__(self, options: SessionOptions, *, clock: Callable[[], float] = time.monotonic,
                 out=None, on_frame: Callable[["Session", int, float], None] | None = None):
        self.options = options
        self.clock = clock
        self.out = out
        self.on_frame = on_frame      # called at the end of every frame in the frame thread (tests, tools)
        self.window = None
        self.controller = None
        self.notes: list[str] = []
        self._stop = threading.Event()
        self.stop_reason = ""
        self._threads: list = []
        self.startup = StartupMarks()   # seconds from the process start to each step of the set-up
        self.announce: Callable[[str], None] | None = None   # start-up lines for the operator (run: stderr)
        self.tracker_watch = None

    def stop(self, reason: str = "stopped") -> None:
        if not self._stop.is_set():
            self.stop_reason = reason
        self._stop.set()

    # ------------------------------------------------------------------------------ set-up
    def _load(self):
        from vrfighter.calibration.library import CHARACTERS_FILE
        from vrfighter.motion.characters import CharacterError, load_characters
        from vrfighter.motion.dbcache import open_database
        from vrfighter.motion.adaptation import guard_loop
        from vrfighter.motion.retrieval import Retriever
        from vrfighter.rig.rigfile import RigFileError, load_rig, resolve_rig_path

        from vrfighter.runtime.data.cache import default_cache_path
        from vrfighter.runtime.data.datadir import DataDirError, resolve_data_dir

        o = self.options
        try:
            self.rig_path = resolve_rig_path(o.rig)
            self.rig = load_rig(o.rig)
        except (RigFileError, OSError) as err:
            raise SessionError(f"rig: {err}") from None
        try:
            self.characters = load_characters(CHARACTERS_FILE)
        except CharacterError as err:
            raise SessionError(str(err)) from None
        self.characters_file = CHARACTERS_FILE
        start = o.character or self.rig.fighter.character or next(iter(self.characters))
        if start not in self.characters:
            raise SessionError(f"--character {start!r}: not in the character library "
                               f"({', '.join(self.characters)})")
        self.start_character = start
        try:
            data = resolve_data_dir(o.data_dir)
        except DataDirError as err:
            raise SessionError(str(err)) from None
        if not data.exists:
            raise SessionError(f"no motion-capture data at {data.path} ({data.rule}); run `vrfighter data fetch`")
        cache = Path(o.cache) if o.cache else default_cache_path(data.path)
        hint = ("; fill it with `vrfighter data fetch`, or point --data at a folder of BVH/ASF-AMC takes")
        try:
            from vrfighter.runtime.data.progress import BuildProgress
            with BuildProgress("run") as progress:   # a cold build takes seconds: never a silent wait
                self.db = open_database(data.path, cache, write_errors="warn", progress=progress)
        except Exception as err:   # noqa: BLE001 - any failure to build is a start-up error
            more = hint if "no strike clips" in str(err) else ""
            raise SessionError(f"motion database of {data.path}: {err}{more}") from None
        self.startup.mark("database")
        if not self.db.clips:
            raise SessionError(f"no strike clips in {data.path}{hint}")
        self.retriever = Retriever(self.db, self.characters)
        self.guard = guard_loop(self.db)
        self.data_path = data.path

    def _script(self):
        o = self.options
        names = list(self.characters)
        if o.commands:
            return load_script(o.commands, names)
        if o.script_text is not None:
            return parse_script(o.script_text, "<script>", names)
        return None

    def _open_log(self) -> SessionLog:
        o = self.options
        if o.log_path:
            path = Path(o.log_path)
        else:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            path = Path(self.rig.log.directory) / f"session-{stamp}.jsonl"
        header = make_header(self.rig_path, self.characters_file, database_hash(self.db),
                             mode="sim" if o.sim else "tracker", headless=o.headless,
                             character=self.start_character, characters=list(self.characters),
                             command_script=o.commands, target_mode=o.mode,
                             head_radius_m=self.head_radius, display_rate_hz=self.rate_hz,
                             sim_motion=o.motion if isinstance(o.motion, str) else type(o.motion).__name__,
                             data_dir=str(self.data_path), clips=len(self.db.clips))
        return SessionLog(path, header, clock=self.clock, start=self.t0)

    def _start_tracker(self):
        from vrfighter.drivers.receiver import Receiver
        from vrfighter.drivers.sources import AllowedHostsError

        from .tracker_watch import TrackerWatch, listen_interface, source_filter
        o, tc = self.options, self.rig.tracker
        port = o.port if o.port is not None else (0 if o.sim else tc.port)
        controller = None if o.sim else (tc.controller or None)
        group = None if o.sim else tc.multicast_group
        try:
            sources = source_filter(tc, o.sim)
        except AllowedHostsError as err:
            raise SessionError(f"rig: tracker.{err}") from None
        interface = listen_interface(tc, sources, o.sim)
        try:
            self.receiver = Receiver(port=port, multicast_group=group, interface=interface,
                                     allowed_sources=sources, lost_after=max(0.25, 5.0 / tc.rate_hz),
                                     firewall_to=controller)
        except OSError as err:
            raise SessionError(f"tracker: cannot listen on UDP port {port}: {err}") from None
        self.receiver.start()
        self._threads.append(self.receiver)
        self.tracker_watch = TrackerWatch(self.receiver, sources, self.clock(), port=self.receiver.port,
                                          interface=interface, multicast_group=group, sim=o.sim)
        for line in self.tracker_watch.start_lines():
            (self.announce or log.info)(line)
            if line.startswith("warning:"):
                self.notes.append(line[len("warning: "):])
        self.controller = None
        if o.sim:
            self._start_sim(self.receiver.port)
        elif controller:
            self._start_controller(controller, tc.command_port)

    def _start_controller(self, host: str, port: int) -> None:
        """Ask the DTrack controller to start the measurement (as ART's SDK does); a controller that
        does not answer is a note, not the end: it may already be measuring."""
        from vrfighter.drivers.dtrack.command import DTrackCommand
        client = DTrackCommand(host, port, timeout=2.0)
        try:
            client.tracking_start()
            self.controller = client
            self.notes.append(f"tracker: measurement started on the controller {client.where}")
        except Exception as err:   # noqa: BLE001 - timeouts, refusals, protocol errors alike
            client.close()
            self.notes.append(f"tracker: could not start the measurement on {client.where} ({err}); "
                              "listening anyway")

    def _stop_controller(self) -> None:
        client, self.controller = self.controller, None
        if client is None:
            return
        try:
            client.tracking_stop()
        except Exception as err:   # noqa: BLE001
            self.notes.append(f"tracker: stopping the measurement on {client.where} failed ({err})")
        finally:
            client.close()

    def _start_sim(self, port: int) -> None:
        from vrfighter.sim.constellation import GlassesBody, MarkerModel, parse_occlusion
        from vrfighter.sim.room import TrackerToRoom
        from vrfighter.sim.sender import UdpSender, run_paced
        from vrfighter.sim.tracker import SimConfig, SimTracker, seconds_of_day, stream_items

        o, rig = self.options, self.rig
        glasses = GlassesBody(np.asarray(rig.glasses.markers_mm), rig.tracker.glasses_body_id)
        try:
            occlusions = tuple(parse_occlusion(text, glasses.count) for text in o.hide)
            config = SimConfig(rate_hz=rig.tracker.rate_hz, glasses=glasses,
                               markers=MarkerModel(noise_mm=o.noise_mm), occlusions=occlusions,
                               tracker_to_room=TrackerToRoom(rig.tracker.to_room.rotation,
                                                             rig.tracker.to_room.translation),
                               seed=o.seed)
            motion = sim_motion(o.motion, rig.head.rest_position_m, o.seed)
        except (ValueError, FileNotFoundError) as err:
            raise SessionError(f"simulated tracker: {err}") from None
        tracker = SimTracker(motion, config)
        sender = UdpSender("127.0.0.1", port)
        stop = self._stop

        def send_loop():
            try:
                tracker.ts_origin = seconds_of_day(time.time())
                run_paced(stream_items(tracker), sender.send, stop=stop, skip_late_s=2.0 / config.rate_hz,
                          start=self.t0, clock=self.clock)
            finally:
                sender.close()

        thread = threading.Thread(target=send_loop, name="sim-tracker", daemon=True)
        thread.start()
        self._sim_thread = thread

    # ------------------------------------------------------------------------------ run
    def run(self) -> SessionResult:
        """Set up, run the frame loop until the end, shut down; returns the result."""
        from vrfighter.rig.head import HeadTracker

        from .animator import Animator
        from .search_worker import SearchWorker

        o = self.options
        if o.mode not in ("follow", "fixed"):
            raise SessionError(f"--mode {o.mode!r}: expected follow or fixed")
        if o.duration_s is not None and not (o.duration_s > 0 and math.isfinite(o.duration_s)):
            raise SessionError(f"--duration {o.duration_s}: expected a positive number of seconds")
        self.startup.mark("session")
        self._load()
        script = self._script()
        self.rate_hz = float(self.rig.display.refresh_hz)
        self.head_radius = float(self.rig.fighter.head_radius_m)
        self.t0 = self.clock()
        slog = self._open_log()
        errors: list[str] = []
        self.notes = errors
        renderer = window = None
        restore = []
        try:
            self._start_tracker()
            self.head = HeadTracker.from_rig(self.rig)
            params = FighterParams.from_rig(self.rig)
            self.fighter = Fighter(list(self.characters.values()), self.start_character, params,
                                   start_position=self.rig.fighter.start_position_m,
                                   start_yaw=self._facing_yaw())
            if o.mode == "fixed":
                self.fighter.follow = False
            self.animator = Animator(self.characters, self.start_character, self.guard, self.fighter.root)
            db, animator = self.db, self.animator
            self.worker = SearchWorker(self.retriever.search, clock=self.clock,
                                       prepare=lambda sel, job: animator.prepare(sel, db, job.request.character)).start()
            self._threads.append(self.worker)
            self._start_warm_up()
            now = lambda: self.clock() - self.t0  # noqa: E731
            self.bus = CommandBus(now, ScriptScheduler(script) if script else None)
            restore.append(self._install_signals())
            self._start_inputs(restore)
            renderer, window = self._start_render(errors)
            self.cluster_link = self._start_cluster()
            self.startup.mark("render_ready")
            self.window = window
            # a full collection over the database, the retriever and the bodies stalls a frame for
            # 30-50 ms: what exists now lives as long as the session, keep the collector off it
            gc.freeze()
            result = self._loop(slog, renderer, window, errors)
        finally:
            for undo in reversed(restore):
                try:
                    undo()
                except Exception:   # noqa: BLE001
                    pass
            self._stop.set()
            self._stop_controller()
            for thread in self._threads:
                try:
                    thread.stop()
                except Exception as err:   # noqa: BLE001
                    errors.append(f"stopping {type(thread).__name__}: {err}")
            if getattr(self, "_sim_thread", None) is not None:
                self._sim_thread.join(2.0)
            if getattr(self, "cluster_link", None) is not None:
                self.cluster_link.close()
            if renderer is not None:
                renderer.release()
            if window is not None:
                window.close()
            import sys
            failure = sys.exc_info()[1]   # the end record says why the session stopped
            slog.end(self.stop_reason or (f"error: {type(failure).__name__}: {failure}" if failure else "stopped"))
            slog.close()
            gc.unfreeze()
        return result

    def _start_warm_up(self) -> None:
        """Prepare the clips (rows, foot contacts) for every character in a background thread,
        the starting character first, pausing while a search runs: a strike then needs only its
        search between the command and its first frame."""
        names = [self.start_character] + [n for n in self.characters if n != self.start_character]
        worker, stop = self.worker, self._stop

        def busy() -> bool:
            return worker.busy or worker.pending

        def warm() -> None:
            for name in names:
                self.animator.warm(self.db, [name], stop, busy)
                gc.freeze()      # the prepared clips are long-lived: out of the collector's reach

        thread = threading.Thread(target=warm, name="clip-warm-up", daemon=True)
        thread.start()

    def _facing_yaw(self) -> float:
        """Yaw that faces the rig's head rest position from the fighter's start."""
        s, h = self.rig.fighter.start_position_m, self.rig.head.rest_position_m
        return math.atan2(h[0] - s[0], h[2] - s[2])

    def _install_signals(self):
        if threading.current_thread() is not threading.main_thread():
            return lambda: None
        previous = signal.signal(signal.SIGTERM, lambda *_: self.stop("SIGTERM"))
        return lambda: signal.signal(signal.SIGTERM, previous)

    def _start_inputs(self, restore: list) -> None:
        o = self.options
        if o.console:
            from .commands import terminal_key_map_from_rig
            from .console import KeyReader
            reader = KeyReader(self.bus, terminal_key_map_from_rig(self.rig))
            if reader.start():
                restore.append(reader.stop)
        self.devices = None
        self.trigger = None
        if o.devices:
            try:
                from .devices import absent_line, open_optional_devices
                devices = open_optional_devices(self.rig)
                restore.append(devices.close)
                self.devices = devices
                if devices.keypad is not None:
                    self.bus.add_keypad(devices.keypad)
                if devices.trigger is not None:
                    self.trigger = devices.trigger
                    self._trigger_offset = time.perf_counter() - (self.clock() - self.t0)
                line = absent_line(devices.statuses)
                if line:
                    log.info("%s", line)
            except Exception as err:   # noqa: BLE001 - an absent device never stops the rig
                log.info("devices: %s", err)

    def _start_cluster(self):
        """``--cluster``: this process is the CAVE master (:mod:`.cluster_link`); else None."""
        if not self.options.cluster:
            return None
        from .cluster_link import ClusterLink, ClusterLinkError

        try:
            return ClusterLink.open(self.rig, self.rate_hz)
        except ClusterLinkError as err:
            raise SessionError(str(err)) from None

    def _start_render(self, errors: list[str]):
        o = self.options
        if not o.render:
            self.render_info = "render nodes (--cluster)" if o.cluster else "none (--no-render)"
            return None, None
        from vrfighter.runtime.render.live import LiveRenderer
        stereo = o.stereo or self.rig.display.stereo
        view = o.view or ("operator" if o.sim and not o.headless else "wall")
        colours = {n: tuple(c.colour) for n, c in self.characters.items()}
        try:
            if o.headless:
                from vrfighter.runtime.render.context import create_headless_context
                from vrfighter.runtime.render.presenters import DISPLAY_ONLY_MODES
                if stereo in DISPLAY_ONLY_MODES:
                    errors.append(f"stereo {stereo!r} needs a display; headless renders mono")
                    stereo = "mono"
                ctx = create_headless_context()
                eye = None
                if view == "wall":
                    from vrfighter.runtime.render.live import headless_eye_size
                    eye = headless_eye_size(self.rig.screens[0], o.eye_width_px)
                renderer = LiveRenderer(ctx, self.rig.screens, stereo=stereo, view=view, eye_size=eye,
                                        colours=colours, ipd=self.rig.glasses.ipd_m,
                                        swap_eyes=self.rig.display.swap_eyes)
                self.render_info = f"offscreen ({stereo}, {view} view, {renderer.target.size[0]}x{renderer.target.size[1]})"
                return renderer, None
            from vrfighter.runtime.render.context import open_display
            screen = self.rig.screens[0]
            size = (1280, 720) if view == "operator" else tuple(int(v) for v in screen.pixels)
            emitter = getattr(self.devices, "emitter", None)
            display = open_display(stereo, size, title=f"vrfighter - {self.rig.name}", emitter=emitter is not None,
                                   fullscreen=bool(screen.fullscreen) and view == "wall")
            # frame-sequential stereo tells the shutter emitter which eye each frame shows
            renderer = LiveRenderer(display.window.ctx, self.rig.screens, stereo=display.mode, view=view,
                                    window=display.window, colours=colours, ipd=self.rig.glasses.ipd_m,
                                    swap_eyes=self.rig.display.swap_eyes,
                                    emitter=None if emitter is None else emitter.set_eye)
            self.render_info = f"window ({display.mode}, {view} view)"
            self._window_keys = window_key_map(self.rig)
            return renderer, display.window
        except Exception as err:   # noqa: BLE001 - the rig runs (and logs) without a picture
            errors.append(f"render: {err}")
            log.warning("render: %s; running without a picture", err)
            self.render_info = f"none ({err})"
            return None, None

    # ------------------------------------------------------------------------------ frame loop
    def _loop(self, slog: SessionLog, renderer, window, errors: list[str]) -> SessionResult:
        from .console import StatusBoard
        from vrfighter.runtime.render.hud import HudState
        from vrfighter.runtime.render.live import eyes_or_rest
        from .search_worker import SearchJob

        o = self.options
        period = 1.0 / self.rate_hz
        tracker_gap_s = 1.5 / self.rig.tracker.rate_hz
        # frames lock onto the datagrams when the tracker runs at (about) the display rate
        locked = abs(self.rig.tracker.rate_hz - self.rate_hz) <= 0.1 * self.rate_hz
        fighter, animator, head, receiver, worker, bus = (self.fighter, self.animator, self.head, self.receiver,
                                                          self.worker, self.bus)
        board = StatusBoard()
        watch = self.tracker_watch
        timings = {k: [] for k in TIMING_KEYS}
        frame_ms: list[float] = []
        latency_ms: list[float] = []
        cmd_latency: list[int] = []
        counts = {"strikes": 0, "hits": 0, "misses": 0}
        jobs: dict[int, Any] = {}          # strike number -> (frame index of the request, snapshot, request)
        last_seq = -1
        prev_out = None
        failed = [None]                    # the strike whose search failed (it recovers next frame)
        last_frame_start = None
        due = self.clock()
        last_datagram_at = -math.inf
        k = 0
        head_state = head.state
        last_error_m = None
        console_due = 0.0
        is_tty = bool(o.console and self.out is not None and getattr(self.out, "isatty", lambda: False)())

        trigger = self.trigger
        trigger_events = trigger_map()

        def emit(name: str, t: float, fields: dict) -> None:
            slog.event(name, t=t, **fields)
            board.apply(name, {**fields, "t": t})
            if trigger is not None:
                key = name if name != "command" else ("mark" if fields.get("command") == "mark" else None)
                if name == "selection":
                    key = "selection" if fields.get("applied") else None
                event = trigger_events.get(key)
                if event is not None:
                    trigger.send(event)

        link = getattr(self, "cluster_link", None)
        if link is not None:
            link.attach(emit, board.message)
        try:
            while not self._stop.is_set():
                # ---- pace
                if window is None:
                    now = self.clock()
                    if last_frame_start is not None:
                        due = due + period if now - due < period else now   # the clock's schedule
                        earliest = last_frame_start + 0.9 * period if locked else due
                        streaming = locked and now - last_datagram_at < 0.1
                        latest = last_frame_start + 1.5 * period if streaming else due
                        if now < earliest:
                            self._stop.wait(earliest - now)
                        while locked and not self._stop.is_set():
                            rec = receiver.latest()
                            if rec is not None and rec.seq != last_seq:
                                break
                            now = self.clock()
                            if now >= latest:
                                break
                            receiver.next(timeout=min(latest - now, 0.005))
                else:   # vsync paces a window; the clock only stops a swap that does not wait from spinning
                    now = self.clock()
                    due = due + period if now - due < period else now
                    if now < due - 0.25 * period:
                        self._stop.wait(due - 0.25 * period - now)
                frame_start = self.clock()
                t = frame_start - self.t0
                if o.duration_s is not None and t >= o.duration_s:
                    self.stop("duration")
                    break
                dt = period if last_frame_start is None else min(max(frame_start - last_frame_start, 1e-4), 0.1)
                if last_frame_start is not None:
                    frame_ms.append((frame_start - last_frame_start) * 1e3)
                last_frame_start = frame_start

                # ---- tracker
                a = self.clock()
                rec = receiver.latest()
                fresh = rec is not None and rec.seq != last_seq
                latency = None
                if fresh:
                    last_seq = rec.seq
                    last_datagram_at = rec.arrival
                    latency = (frame_start - rec.arrival) * 1e3
                    latency_ms.append(latency)
                for name, fields in watch.tick(self.clock(), rec if fresh else None):
                    emit(name, t, fields)
                    if name != "tracker_status" and self.announce is not None and not is_tty:
                        self.announce(f"tracker: {fields['message']}")
                b = self.clock()
                # ---- head
                if fresh:
                    head_state = head.update(rec.frame, rec.arrival - self.t0)
                elif head.t_fit is not None and t - head.t_fit <= tracker_gap_s:
                    head_state = head.predict(t)      # between two datagrams (display faster than tracker)
                else:
                    head_state = head.update(None, t)  # none came: coasting, then lost
                c = self.clock()
                # ---- behaviour (window events and commands first)
                if window is not None:
                    self._window_events(window, renderer)
                commands = bus.drain(t)
                if fighter.striking:
                    fighter.place(animator.root())
                else:
                    animator.place(fighter.root)
                active = None if prev_out is None else prev_out.strike
                strike_done = active is not None and (active.strike == failed[0] or animator.played_out(active.strike))
                out = fighter.update(t, head_state, commands, strike_done=strike_done)
                prev_out = out
                for ev in out.events:
                    emit(ev.name, t, dict(ev.fields))
                    if ev.name == "character":
                        animator.switch(ev.fields["character"])
                    elif ev.name == "command" and ev.fields.get("command") == "quit":
                        self.stop("quit")
                for req in out.requests:
                    counts["strikes"] += 1
                    snap = animator.snapshot()
                    target = snap.target_local(req.target_room)
                    jobs[req.strike] = (k, snap, req)
                    worker.submit(SearchJob(req, snap, self.characters[req.character], target, self.clock()))
                for res in worker.poll():
                    self._selection(res, t, k, out, jobs, animator, emit, cmd_latency, failed)
                if out.strike is not None and fighter.follow and out.target_room is not None:
                    animator.aim(out.target_room)
                d = self.clock()
                # ---- adaptation
                frame = animator.step(dt)
                if frame.hit is not None and animator.strike_id is not None:
                    self._hit(frame.hit, t, animator.strike_id, jobs, head_state, counts, emit)
                    last_error_m = frame.hit.error_m
                e = self.clock()
                # ---- render
                if renderer is not None:
                    try:
                        hud = HudState(frame_ms[-1] if frame_ms else None, head_state.status.value,
                                       out.state.value, animator.character, last_error_m,
                                       alarm=watch.alarm_lines())
                        renderer.draw(frame.positions, frame.parents, animator.character,
                                      eyes_or_rest(head_state, self.rig.head.rest_position_m, self.rig.glasses.ipd_m),
                                      head_state.target, out.target_room, hud)
                    except Exception as err:   # noqa: BLE001 - a render error costs a picture, not the session
                        if len(errors) < 20:
                            errors.append(f"render t={t:.3f}: {err}")
                if link is not None:
                    self._publish(link, k, t, frame, head_state, out, frame_ms, last_error_m, errors)
                f = self.clock()
                if k == 0:
                    self.startup.mark("first_frame")
                # ---- log
                stage = {"tracker_ms": (b - a) * 1e3, "head_ms": (c - b) * 1e3, "behaviour_ms": (d - c) * 1e3,
                         "adapt_ms": (e - d) * 1e3, "render_ms": (f - e) * 1e3}
                root = frame.root
                slog.frame(t=t, head_target=head_state.target, head_status=head_state.status.value,
                           root=root.position, yaw=root.yaw, effector=frame.effector, state=out.state.value,
                           character=animator.character, target=out.target_room,
                           fr=rec.frame.fr if fresh and rec.frame is not None else None,
                           latency_ms=None if latency is None else round(latency, 3),
                           frame_ms=round(frame_ms[-1], 3) if frame_ms else None,
                           **self._trigger_rows(trigger), **{key: round(v, 4) for key, v in stage.items()})
                g = self.clock()
                stage["log_ms"] = (g - f) * 1e3
                for key, v in stage.items():
                    timings[key].append(v)
                if self.on_frame is not None:
                    self.on_frame(self, k, t)
                if is_tty and t >= console_due:
                    console_due = t + 0.25
                    watch.update_board(board, self.clock())
                    self._console(board, t, head_state, out, frame_ms, receiver)
                k += 1
        except KeyboardInterrupt:
            self.stop("Ctrl-C")
        duration = self.clock() - self.t0
        tracker = watch.summary(self.clock())
        slog.event("tracker_status", t=duration, final=True, **tracker)
        if not tracker["ever_received"]:
            errors.append(tracker["message"])
        return SessionResult(slog.path, k, duration, counts["strikes"], counts["hits"], counts["misses"],
                             self.stop_reason or "stopped", timings, frame_ms, latency_ms, cmd_latency,
                             getattr(self, "render_info", ""), errors, dict(self.startup.marks), tracker,
                             None if link is None else link.close())

    def _publish(self, link, k, t, frame, head_state, out, frame_ms, last_error_m, errors) -> None:
        """``--cluster``: frame ``k``'s state to the render nodes (never waits for them)."""
        from vrfighter.runtime.render.hud import HudState
        from vrfighter.runtime.render.live import eyes_or_rest

        try:
            character = self.animator.character
            hud = HudState(frame_ms[-1] if frame_ms else None, head_state.status.value, out.state.value, character,
                           last_error_m)
            colour = getattr(self.characters.get(character), "colour", None)
            link.publish(k, t, eyes_or_rest(head_state, self.rig.head.rest_position_m, self.rig.glasses.ipd_m),
                         frame.positions, frame.parents, character, colour=colour, head_target=head_state.target,
                         strike_target=out.target_room, hud=hud,
                         scene={"paused": bool(out.paused), "follow": bool(out.follow), "fighter": out.state.value,
                                "tracker": head_state.status.value})
        except Exception as err:   # noqa: BLE001 - a failed publish costs the nodes a frame, not the session
            if len(errors) < 20:
                errors.append(f"cluster t={t:.3f}: {err}")

    def _trigger_rows(self, trigger) -> dict:
        """``{"triggers": [[event, code, requested_t, sent_t, error], ...]}`` for the markers the
        trigger wrote since the last frame (session seconds), or nothing."""
        if trigger is None:
            return {}
        markers = trigger.markers()
        if not markers:
            return {}
        off = self._trigger_offset
        return {"triggers": [[m.event.value, m.code, round(m.requested_s - off, 6),
                              None if m.sent_s is None else round(m.sent_s - off, 6), m.error] for m in markers]}

    def _selection(self, res, t, k, out, jobs, animator, emit, cmd_latency, failed) -> None:
        req = res.job.request
        if res.superseded:
            emit("selection", t, {"strike": req.strike, "limb": req.limb, "superseded": True})
            return
        current = out.strike
        fields: dict[str, Any] = {"strike": req.strike, "limb": req.limb, "character": req.character,
                                  "queue_ms": round(res.queue_ms, 3), "search_ms": round(res.search_ms, 3)}
        if res.error is not None or res.selection is None:
            fields["error"] = res.error
            emit("selection", t, fields)
            if current is not None and current.strike == req.strike:
                failed[0] = req.strike      # nothing to play: the fighter recovers next frame
            return
        s = res.selection
        fields.update(clip=s.clip, actor=s.actor, kind=s.kind, take=s.take, start_frame=s.start_frame,
                      hit_frame=s.hit_frame, score=round(s.score, 6), pose_term=round(s.pose_term, 6),
                      constraint_term=round(s.constraint_term, 6), fallback=bool(s.fallback),
                      candidates=int(s.candidates), method=s.method)
        if current is None or current.strike != req.strike or out.state is not FighterState.STRIKE:
            fields["applied"] = False
            emit("selection", t, fields)
            return
        request_frame, snap, _ = jobs[req.strike]
        mode = "follow" if current.follow else "fixed"
        try:
            animator.begin(req.strike, s, self.db, snap, mode, prepared=res.prepared)
        except (ValueError, KeyError) as err:
            fields.update(applied=False, error=str(err))
            emit("selection", t, fields)
            return
        fields.update(applied=True, frames_after_command=k - request_frame, mode=mode)
        cmd_latency.append(k - request_frame)
        emit("selection", t, fields)

    def _hit(self, hit, t, strike_id, jobs, head_state, counts, emit) -> None:
        head = head_state.target
        head_distance = float(np.linalg.norm(np.asarray(hit.effector) - np.asarray(head)))
        tracked = head_state.status.value in ("tracked", "coasting")
        is_hit = tracked and head_distance <= self.head_radius
        counts["hits" if is_hit else "misses"] += 1
        _, _, req = jobs.get(strike_id, (None, None, None))
        fields = {"strike": strike_id, "limb": None if req is None else req.limb,
                  "kind": None if req is None else req.kind, "character": self.animator.character,
                  "error_m": round(hit.error_m, 6), "head_distance_m": round(head_distance, 6),
                  "target": [round(v, 6) for v in hit.target], "effector": [round(v, 6) for v in hit.effector],
                  "head_target": [round(float(v), 6) for v in head], "reached": hit.reached,
                  "groups": list(hit.groups), "head_status": head_state.status.value}
        if not is_hit:
            fields["reason"] = "tracking lost" if not tracked else "dodged" if hit.error_m <= self.head_radius \
                else "out of reach"
        emit("hit" if is_hit else "miss", t, fields)

    def _console(self, board, t, head_state, out, frame_ms, receiver) -> None:
        from .console import screen_update
        stats = receiver.stats()
        board.frame(t=t, tracker_status=head_state.status, head_target=tuple(head_state.target),
                    fighter_state=out.state, character=out.character, follow=out.follow, paused=out.paused,
                    distance_m=out.distance_m, frame_ms=frame_ms[-1] if frame_ms else None,
                    tracker_rate_hz=getattr(stats, "rate_hz", None))
        try:
            self.out.write(screen_update(board.render()))
            self.out.flush()
        except OSError:
            pass

    def _window_events(self, window, renderer) -> None:
        from vrfighter.runtime.render.window import CloseEvent, KeyEvent
        for ev in window.poll_events():
            if isinstance(ev, CloseEvent):
                self.stop("window closed")
            elif isinstance(ev, KeyEvent) and ev.action == "press":
                binding = self._window_keys.get(ev.key)
                if binding is not None:
                    self.bus.put(binding[0], binding[1], source="window", where=f"window key {ev.name or ev.key}")
        if window.should_close:
            self.stop("window closed")


def trigger_map() -> dict:
    """Session event -> :class:`vrfighter.drivers.trigger.TriggerEvent`: the fighter's ``strike_start`` is
    the commanded strike, an applied ``selection`` the motion's start (its first frame is the
    next one), ``hit``, ``miss``, ``character``, and the supervisor's ``mark``."""
    from vrfighter.drivers.trigger import TriggerEvent as E
    return {"strike_start": E.STRIKE_COMMANDED, "selection": E.STRIKE_START, "hit": E.HIT, "miss": E.MISS,
            "character": E.CHARACTER_SWITCH, "mark": E.MARK}


def window_key_map(rig) -> dict[int, tuple]:
    """glfw key code -> ``(command, argument)`` from the rig's ``[supervisor.keys]``, plus the
    console's own keys where free (``Q``/Escape quit, ``R`` reset position)."""
    import glfw

    from .commands import key_bindings
    out: dict[int, tuple] = {}
    for name, binding in key_bindings(rig.supervisor.keys).items():
        code = getattr(glfw, f"KEY_{name}", None)
        if code is not None:
            out[int(code)] = binding
    for name, binding in (("Q", ("quit", None)), ("ESCAPE", ("quit", None)), ("R", ("reset_position", None))):
        out.setdefault(int(getattr(glfw, f"KEY_{name}")), binding)
    return out


__all__ = ["TIMING_KEYS", "SessionOptions", "SessionResult", "SessionError", "Session", "database_hash",
           "sim_motion", "trigger_map", "window_key_map"]
