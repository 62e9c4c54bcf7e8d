"""Progress of a long step (the motion database's build) for whoever waits at the terminal.

:class:`BuildProgress` is a ``progress(done, total, what)`` callback
(:data:`vrfighter.motion.database.Progress`): on a terminal a tqdm bar; when stderr is not a
terminal (a log, a pipe, CI) one status line when the build starts and one when it ends, so a
wait is never silent. Nothing is printed when the database is loaded from its cache (the
callback is then not called).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path


class BuildProgress:
    """``progress(done, total, what)`` reporter; call :meth:`close` at the end (or use ``with``).

    ``enabled``: True/False force the bar on/off, None: a bar on a terminal, status lines otherwise.
    ``label``: the prefix (``db``, ``run``, ...). ``stream``: default ``sys.stderr``."""

    def __init__(self, label: str = "db", enabled: bool | None = None, stream=None, unit: str = "take"):
        self.label = label
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.unit = unit
        self.bar = None
        self.started: float | None = None
        self.total = 0
        self.done = 0

    def _terminal(self) -> bool:
        if self.enabled is not None:
            return self.enabled
        try:
            return bool(self.stream.isatty())
        except (AttributeError, ValueError):
            return False

    def __call__(self, done: int, total: int, what: str) -> None:
        if self.started is None:
            self.started = time.monotonic()
            self.total = total
            if self._terminal():
                from tqdm import tqdm

                self.bar = tqdm(total=total, unit=self.unit, desc=self.label, file=self.stream,
                                dynamic_ncols=True, leave=False)
            elif self.enabled is None:
                print(f"{self.label}: building the motion database ({total} {self.unit}s to read; "
                      "cached for the next start)...", file=self.stream, flush=True)
        self.done = done
        if self.bar is not None:
            self.bar.set_postfix_str(Path(str(what)).name, refresh=False)
            self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        elif self.started is not None and self.enabled is None:
            print(f"{self.label}: database built ({self.done}/{self.total} {self.unit}s) in "
                  f"{time.monotonic() - self.started:.1f} s", file=self.stream, flush=True)
        self.started = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
