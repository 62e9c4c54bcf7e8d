"""One strike retrieved and adapted offline, frame by frame: what ``vrfighter motion strike``
runs and prints.

The adaptation is stepped at a fixed rate from the guard pose of the database until the strike
and its fade back to the guard have played out; each step is timed (wall clock, seconds), which is
why this lives in the application and not in the core.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

#: A strike that has not played out after this many frames is cut (a guard against a loop).
MAX_FRAMES = 100_000


@dataclass(frozen=True)
class StrikeRun:
    """``selection``: the retrieval's :class:`~vrfighter.motion.retrieval.Selection`;
    ``rows``: the morphology-independent rows of every output frame (the guard first);
    ``step_s``: the wall time of each adaptation step (s); ``hit``: the adapter's hit record, or
    None; ``adapter``: the adapter, for its body layout."""
    selection: object
    rows: list
    step_s: list
    hit: object
    adapter: object


def run_strike(db, characters, character, request, *, fps: float, mode: str) -> StrikeRun:
    """Retrieve the clip for ``request`` (a :class:`~vrfighter.motion.retrieval.Request`, target in
    the fighter's root frame, metres) from the guard pose of ``db`` on ``character``, then adapt it
    at ``fps`` frames/s in ``mode`` (``fixed`` or ``follow``) until it has played out."""
    from vrfighter.motion.adaptation import Adapter
    from vrfighter.motion.retrieval import Retriever, guard_pose

    adapter = Adapter(character, guard_pose(db))
    dt = 1.0 / fps
    adapter.step(dt)
    rows, times = [adapter.last_row], []
    root = adapter.root_frame()
    selection = Retriever(db, characters).search(adapter.current_pose(), character, request)
    adapter.strike_selection(selection, db, mode=mode, root_frame=root)
    while adapter.playing and len(rows) <= MAX_FRAMES:
        start = time.perf_counter()
        pose = adapter.step(dt)
        times.append(time.perf_counter() - start)
        rows.append(pose.row)
    return StrikeRun(selection, rows, times, adapter.hits[-1] if adapter.hits else None, adapter)
