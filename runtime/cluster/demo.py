"""A stand-in master for tests and the bench: the built-in mannequin swaying in front of a
viewer at the rig's rest position, published at a fixed rate by a clock-paced loop (what the
session's frame loop does, without tracker or fighter).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .state import FrameState, Hud

REST_EYE_CENTRE = (0.0, 1.65, 1.5)
IPD_M = 0.063


def demo_state(frame_id: int, t: float, rest: Sequence[float] = REST_EYE_CENTRE,
               fighter_at: Sequence[float] = (0.0, 0.0, -1.0)) -> FrameState:
    """Frame ``frame_id`` at session time ``t`` s: the mannequin at ``fighter_at`` swaying 10 cm
    left and right at 0.5 Hz, the eyes (room frame, m) at ``rest`` bobbing 2 cm at 0.3 Hz."""
    from vrfighter.runtime.render.still import mannequin

    sway = 0.1 * math.sin(2 * math.pi * 0.5 * t)
    joints, parents = mannequin((fighter_at[0] + sway, fighter_at[1], fighter_at[2]))
    c = np.asarray(rest, dtype=np.float64) + np.array([0.0, 0.02 * math.sin(2 * math.pi * 0.3 * t), 0.0])
    left, right = c - [IPD_M / 2, 0, 0], c + [IPD_M / 2, 0, 0]
    return FrameState(frame_id, t, tuple(left), tuple(right), joints, parents, "default",
                      head_target=tuple(c), hud=Hud(1000.0 / 60.0, "ok", "guard", "default", None),
                      scene={"paused": False})


@dataclass
class MasterLoopResult:
    """``periods_s``: the time between successive publishes (the master's frame rate)."""

    frames: int = 0
    periods_s: list = field(default_factory=list)
    publish_s: list = field(default_factory=list)


def master_loop(master, rate_hz: float, duration_s: float, *, stop: threading.Event | None = None,
                state_at: Callable[[int, float], FrameState] = demo_state,
                on_frame: Callable[[int, float], object] | None = None,
                clock: Callable[[], float] = time.monotonic, first_frame: int = 0) -> MasterLoopResult:
    """Publish ``state_at(k, t)`` every ``1/rate_hz`` s for ``duration_s`` s (clock-paced, sleeps
    between frames), frame ids counting from ``first_frame``. ``on_frame(k, t)`` runs after each
    publish (tests kill nodes from it)."""
    stop = stop or threading.Event()
    period = 1.0 / rate_hz
    res = MasterLoopResult()
    t0 = clock()
    due = t0
    last = None
    k = first_frame
    while not stop.is_set():
        now = clock()
        if now < due:
            stop.wait(due - now)
            now = clock()
        if now - t0 >= duration_s:
            break
        if last is not None:
            res.periods_s.append(now - last)
        last = now
        a = clock()
        master.publish(state_at(k, now - t0))
        res.publish_s.append(clock() - a)
        if on_frame is not None:
            on_frame(k, now - t0)
        k += 1
        due += period
        if clock() - due > period:       # fell behind: restart the schedule, do not burst
            due = clock()
    res.frames = k - first_frame
    return res
