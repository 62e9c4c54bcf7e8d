"""How long ago this process started, to measure start-up (``vrfighter run``'s time to its
first frame).

Linux gives a process's start in ``/proc/self/stat`` (field 22: clock ticks since boot) and the
time since boot in ``/proc/uptime`` (seconds, two decimals); their difference is the process's
age, interpreter start-up and imports included. Elsewhere there is no such figure and the
caller's own timestamp stands in.
"""

from __future__ import annotations

import os
import time
from pathlib import Path


def process_age(proc: Path = Path("/proc")) -> float | None:
    """Seconds since this process started (resolution one clock tick, 10 ms on Linux), or None
    where ``/proc`` does not say. ``proc``: the proc file system's root."""
    try:
        stat = (proc / "self" / "stat").read_text()
        # the command name (field 2) is in parentheses and may hold spaces: split after it
        ticks = int(stat[stat.rindex(")") + 2:].split()[19])
        uptime = float((proc / "uptime").read_text().split()[0])
        hz = os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None
    return max(0.0, uptime - ticks / hz)


class StartupMarks:
    """Seconds from the process start to each named moment of a session's start-up.

    ``origin``: the process start on the ``time.monotonic()`` clock; default now minus
    :func:`process_age`, else the moment this object is made.
    """

    def __init__(self, origin: float | None = None):
        if origin is None:
            origin = time.monotonic() - (process_age() or 0.0)
        self.origin = origin
        self.marks: dict[str, float] = {}

    def mark(self, name: str) -> float:
        """Record ``name`` now (the first time only); returns its seconds since the process start."""
        if name not in self.marks:
            self.marks[name] = round(time.monotonic() - self.origin, 4)
        return self.marks[name]

    def get(self, name: str) -> float | None:
        """The seconds recorded for ``name``, or None."""
        return self.marks.get(name)
