"""The simulated ART controller: head motion -> glasses markers -> DTrack frames -> datagrams.

Pure core: :class:`SimTracker` turns a frame index ``k`` into a :class:`SimFrame` (the truth, the
markers the cameras saw, the fitted body and the DTrack :class:`~vrfighter.drivers.dtrack.frame.Frame`), a
pure function of ``k`` and the seed: each frame draws its noise from its own generator seeded with
``(seed, k)``, so frames can be made in any order and a test can recompute exactly what was sent.

Shell: :func:`stream_items` and :func:`replay_items` yield ``(offset_s, make_payload)`` for
:func:`vrfighter.sim.sender.run_paced`; :func:`run_stream` wires a tracker, a UDP sender and the command
server's :class:`~vrfighter.sim.command_server.ControllerState` together.

What is sent per frame, as a controller does with ``6d`` and ``3d`` output on:
``fr <k>``, ``ts <seconds of day>``, ``6dcal <calibrated bodies>``, ``6d`` with the glasses if at
least ``min_markers`` of their markers were seen (position mm, Euler angles ``a1 a2 a3`` with
``R = Rx(a1) Ry(a2) Rz(a3)`` and the rotation matrix column-major, all in the tracker frame), and
``3d`` with every marker seen (ids 1..m in output order, quality 1).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Iterable, Iterator, Sequence

import numpy as np

from vrfighter.drivers.dtrack import Body, Frame, Marker, encode, rot_from_matrix

from .command_server import ControllerState
from .constellation import (GlassesBody, MarkerModel, Observation, Occlusion, hidden_at, observe,
                            tracked_body)
from .head_motion import HeadMotion, HeadPose
from .room import TrackerToRoom
from .sender import SendStats, run_paced

MAX_RATE_HZ = 300.0
SECONDS_PER_DAY = 86400.0


def euler_deg_from_matrix(rotation: np.ndarray) -> tuple[float, float, float]:
    """DTrack's ``6d`` angles ``(a1, a2, a3)`` in degrees with ``R = Rx(a1) @ Ry(a2) @ Rz(a3)``.

    ``R[0, 2] = sin(a2)``, ``R[1, 2] = -sin(a1) cos(a2)``, ``R[2, 2] = cos(a1) cos(a2)``,
    ``R[0, 1] = -cos(a2) sin(a3)``, ``R[0, 0] = cos(a2) cos(a3)``; a2 is in [-90, 90]. At gimbal
    lock (a2 = +-90) only a1 + a3 or a1 - a3 is defined; a3 = 0 is chosen.
    """
    r = np.asarray(rotation, dtype=np.float64)
    a2 = math.asin(max(-1.0, min(1.0, float(r[0, 2]))))
    if math.hypot(r[0, 0], r[0, 1]) > 1e-9:
        a1 = math.atan2(-r[1, 2], r[2, 2])
        a3 = math.atan2(-r[0, 1], r[0, 0])
    else:
        a1 = math.atan2(r[2, 1], r[1, 1])
        a3 = 0.0
    return (math.degrees(a1), math.degrees(a2), math.degrees(a3))


def seconds_of_day(unix_s: float) -> float:
    """DTrack's ``ts``: seconds since 00:00 UTC of the Unix time ``unix_s``."""
    return unix_s % SECONDS_PER_DAY


@dataclass(frozen=True)
class SimConfig:
    """Everything about the simulated controller except the motion.

    ``rate_hz``: frame rate (1..300 Hz). ``glasses``: the marker layout and body id.
    ``markers``: noise, occlusion, dropouts, strays. ``occlusions``: time windows in which markers
    are hidden besides (e.g. all of them, to test lost/coasting/reacquired). ``tracker_to_room``: the calibration the
    controller reports in (default Powerwall, identical to the room). ``send_markers``: whether the
    ``3d`` line is output. ``bodies_calibrated``: the ``6dcal`` count (default: 1, the glasses).
    ``loss``: probability that a datagram is not sent. ``jitter_ms``: each datagram leaves up to
    this much after its frame time (uniform), without moving later frames. ``seed``: all randomness.
    ``first_fr``: the frame counter of frame 0.
    """

    rate_hz: float = 60.0
    glasses: GlassesBody = field(default_factory=GlassesBody)
    markers: MarkerModel = field(default_factory=MarkerModel)
    occlusions: tuple[Occlusion, ...] = ()
    tracker_to_room: TrackerToRoom = field(default_factory=TrackerToRoom)
    send_markers: bool = True
    bodies_calibrated: int = 1
    loss: float = 0.0
    jitter_ms: float = 0.0
    seed: int = 0
    first_fr: int = 0

    def __post_init__(self):
        if not (1.0 <= self.rate_hz <= MAX_RATE_HZ):
            raise ValueError(f"rate {self.rate_hz} Hz: expected 1 to {MAX_RATE_HZ:g} Hz")
        if not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"loss {self.loss}: expected a probability 0..1")
        if not (self.jitter_ms >= 0.0 and math.isfinite(self.jitter_ms)):
            raise ValueError(f"jitter {self.jitter_ms} ms: expected >= 0")
        if self.bodies_calibrated < 0 or self.first_fr < 0:
            raise ValueError("bodies_calibrated and first_fr must be >= 0")
        windows = [i for o in self.occlusions for i in (o.markers or ())]
        bad = [i for i in (*self.markers.occluded, *windows) if i >= self.glasses.count]
        if bad:
            raise ValueError(f"occluded marker(s) {bad}: the layout has markers 0..{self.glasses.count - 1}")


@dataclass(frozen=True, eq=False)
class SimFrame:
    """One simulated frame.

    ``k``: index from the start; ``t``: seconds since the start (``k / rate``); ``truth``: the
    glasses' true pose in the room frame (metres); ``observation``: markers seen, metres, **tracker
    frame**; ``body``: the pose the controller fitted, tracker frame, metres (None = not tracked);
    ``frame``: the DTrack frame as sent (mm, degrees, tracker frame); ``send``: False when the
    datagram is lost; ``delay_s``: its jitter.
    """

    k: int
    t: float
    truth: HeadPose
    observation: Observation
    body: HeadPose | None
    frame: Frame
    send: bool
    delay_s: float

    @property
    def datagram(self) -> bytes:
        """The bytes of the datagram (CR LF line ends, as DTrack2 writes)."""
        return encode(self.frame)


class SimTracker:
    """A simulated controller: ``frame(k)`` is a pure function of ``k``, the motion and the config.

    ``ts_origin`` is the ``ts`` value of frame 0 (seconds of day; default: taken from the wall
    clock when the tracker is made). ``ts`` of frame k is ``ts_origin + k / rate`` wrapped at
    midnight, so the time stamps are exactly periodic, as a synchronised controller's are.
    """

    def __init__(self, motion: HeadMotion, config: SimConfig | None = None,
                 ts_origin: float | None = None):
        self.motion = motion
        self.config = config or SimConfig()
        self.ts_origin = seconds_of_day(time.time()) if ts_origin is None else float(ts_origin)

    @property
    def period_s(self) -> float:
        return 1.0 / self.config.rate_hz

    def time_of(self, k: int) -> float:
        """Seconds since the start of frame ``k``."""
        return k / self.config.rate_hz

    def frame(self, k: int) -> SimFrame:
        """Frame ``k``: truth, observation, fitted body, the DTrack frame, loss and jitter."""
        c = self.config
        t = self.time_of(k)
        truth = self.motion.pose(t)
        rng = np.random.default_rng([c.seed, k])
        true_room = c.glasses.markers_in_room(truth)
        true_tracker = c.tracker_to_room.point_to_tracker(true_room)
        model = c.markers
        hidden = hidden_at(t, c.occlusions, c.glasses.count)
        if hidden:
            model = replace(model, occluded=model.occluded | hidden)
        obs = observe(true_tracker, model, rng)
        body = tracked_body(c.glasses, obs, model)
        net = np.random.default_rng([c.seed, k, 1]).random(2)
        send = not (net[0] < c.loss)
        delay = float(net[1]) * c.jitter_ms / 1000.0
        frame = self.dtrack_frame(k, obs, body)
        return SimFrame(k, t, truth, obs, body, frame, send, delay)

    def dtrack_frame(self, k: int, obs: Observation, body: HeadPose | None) -> Frame:
        """The DTrack frame for an observation and a fitted body (tracker frame, metres in)."""
        c = self.config
        bodies: tuple[Body, ...] = ()
        if body is not None:
            bodies = (Body(c.glasses.body_id, 1.0,
                           tuple(float(v) for v in np.asarray(body.position) * 1000.0),
                           euler_deg_from_matrix(body.rotation),
                           rot_from_matrix(body.rotation)),)
        markers = None
        if c.send_markers:
            markers = tuple(Marker(i + 1, 1.0, tuple(float(v) for v in p * 1000.0))
                            for i, p in enumerate(obs.positions))
        ts = (self.ts_origin + self.time_of(k)) % SECONDS_PER_DAY
        return Frame(fr=c.first_fr + k, ts=ts, bodies_calibrated=c.bodies_calibrated,
                     bodies=bodies, markers=markers)

    def truth_in_tracker(self, k: int) -> HeadPose:
        """The true glasses pose of frame ``k`` in the tracker frame (metres)."""
        truth = self.motion.pose(self.time_of(k))
        tr = self.config.tracker_to_room
        return HeadPose(tr.point_to_tracker(truth.position), tr.rotation_to_tracker(truth.rotation))


def stream_items(tracker: SimTracker, start_k: int = 0,
                 on_frame: Callable[[SimFrame], None] | None = None
                 ) -> Iterator[tuple[float, Callable[[], bytes | None]]]:
    """``(offset_s, make)`` for frames ``start_k, start_k + 1, ...`` of ``tracker`` (forever).

    ``offset_s`` is the frame time plus its jitter; ``make()`` builds the frame at send time, calls
    ``on_frame`` with it, and returns its datagram or None when it is lost.
    """
    for k in range(start_k, 2 ** 62):
        sim = tracker.frame(k)

        def make(sim=sim):
            if on_frame is not None:
                on_frame(sim)
            return sim.datagram if sim.send else None

        yield tracker.time_of(k) + sim.delay_s, make


def replay_items(records: Sequence[tuple[float, bytes]]) -> Iterator[tuple[float, Callable[[], bytes]]]:
    """``(offset_s, make)`` resending recorded datagrams with their original spacing.

    ``records``: ``(arrival_time_s, datagram)`` in recording order, times on any clock; the first
    one is sent at offset 0.
    """
    if not records:
        return
    t0 = records[0][0]
    for t, payload in records:
        yield t - t0, (lambda payload=payload: payload)


def run_stream(items: Iterable[tuple[float, Callable[[], bytes | None]]], send: Callable[[bytes], None],
               *, state: ControllerState | None = None, wait_start: bool = False,
               duration_s: float | None = None, stop: threading.Event | None = None,
               skip_late_s: float = math.inf, stats: SendStats | None = None,
               on_start: Callable[[float], None] | None = None) -> SendStats:
    """Pace ``items`` out through ``send`` while the controller ``state`` is tracking.

    With ``wait_start`` it first blocks until a client starts the measurement (``stop`` ends the
    wait); the schedule's time 0 is then that moment, so ``duration_s`` counts from it. Later
    stops and starts gate the output without shifting the schedule (the frame counter keeps
    counting, as a controller's does). ``on_start(t0)`` gets the monotonic start time.
    """
    if wait_start and state is not None:
        while not state.wait_tracking(0.05):
            if stop is not None and stop.is_set():
                return stats or SendStats()
    gate = (lambda: state.tracking) if state is not None else (lambda: True)
    start = time.monotonic()
    if on_start is not None:
        on_start(start)
    return run_paced(items, send, gate=gate, stop=stop, duration_s=duration_s,
                     skip_late_s=skip_late_s, start=start, stats=stats)
