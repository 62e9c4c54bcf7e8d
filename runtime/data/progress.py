"""Progress of a long step (the motion database's build) for whoever waits at the terminal.

:class:`BuildProgress` is a ``progress(done, total, what)`` callback
(:data:`vrfighter.motion.database.Progress`): on a terminal a tqdm bar; when stderr is not a
terminal (a log, a pipe, CI) one status line once the build has taken :data:`DELAY_S` and one
when it ends, so a wait is never silent. A quick step (the database loaded from its cache, which
still reports its takes) prints nothing.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

DELAY_S = 0.5
"""A step quicker than this shows nothing (neither bar nor status line)."""


class BuildProgress:
    """``progress(done, total, what)`` reporter; call :meth:`close` at the end (or use ``with``).

    ``enabled``: True/False force the bar on/off, None: a bar on a terminal, status lines otherwise.
    ``label``: the prefix (``db``, ``run``, ...). ``stream``: default ``sys.stderr``. ``delay``:
    seconds before anything shows (0: at once, for an explicit build)."""

    def __init__(self, label: str = "db", enabled: bool | None = None, stream=None, unit: str = "take",
                 delay: float | None = None):
        self.delay = DELAY_S if delay is None else delay
        self.label = label
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.unit = unit
        self.bar = None
        self.started: float | None = None
        self.total = 0
        self.done = 0
        self.announced = False
        self._timer: threading.Timer | None = None
        self._lock = threading.Lock()
        self._created = time.monotonic()
        if enabled is None:
            # the first callback comes only when a take is done: the status line comes from a
            # timer started now, so a long first take (or the loading) is not a silent wait
            self._timer = threading.Timer(self.delay, self._announce)
            self._timer.daemon = True
            self._timer.start()

    def _terminal(self) -> bool:
        if self.enabled is not None:
            return self.enabled
        try:
            return bool(self.stream.isatty())
        except (AttributeError, ValueError):
            return False

    def __call__(self, done: int, total: int, what: str) -> None:
        now = time.monotonic()
        if self.started is None:
            self.started = now
            self.total = total
            if self._terminal():
                from tqdm import tqdm

                self.bar = tqdm(total=total, unit=self.unit, desc=self.label, file=self.stream,
                                dynamic_ncols=True, leave=False, delay=self.delay if self.enabled is None else 0)
        self.done, self.total = done, total
        if self.bar is not None:
            self.bar.set_postfix_str(Path(str(what)).name, refresh=False)
            self.bar.update(done - self.bar.n)

    def _announce(self) -> None:
        with self._lock:
            if self.announced or self._timer is None or self.bar is not None:
                return
            self.announced = True
            read = f"{self.done}/{self.total} {self.unit}s read" if self.total else "reading the takes"
            print(f"{self.label}: building the motion database ({read}; cached for the next start)...",
                  file=self.stream, flush=True)

    def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        elif self.announced and self.total:
            print(f"{self.label}: database ready ({self.done}/{self.total} {self.unit}s) in "
                  f"{time.monotonic() - self._created:.1f} s", file=self.stream, flush=True)
        with self._lock:
            self.started = None
            self.announced = False

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
