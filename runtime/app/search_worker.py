"""The retrieval worker: strike searches in their own thread, the newest request wins.

The frame loop :meth:`SearchWorker.submit`\\ s a job (the behaviour's strike request and the
:class:`vrfighter.runtime.app.animator.Snapshot` it starts from) and, each frame, :meth:`SearchWorker.poll`\\ s
for finished ones; it never waits. One slot: a job submitted while another waits replaces it
(the replaced one comes back as ``superseded``), so a burst of commands searches only for the
last. The search itself is :meth:`vrfighter.motion.retrieval.Retriever.search`, followed by an optional
``prepare(selection, job)`` (e.g. :meth:`vrfighter.motion.adaptation.Adapter.prepare`: the clip's rows and
foot contacts, a few milliseconds the frame loop need not spend); a bad request
(:class:`vrfighter.motion.retrieval.RequestError`) or any other failure comes back as the result's
``error`` text, never as an exception in the frame loop, and the thread goes on.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, Callable


@dataclass(frozen=True)
class SearchJob:
    """``request``: a :class:`vrfighter.runtime.app.fighter.StrikeRequest`; ``snapshot``: the pose it starts
    from; ``character``: a :class:`vrfighter.motion.characters.Character`; ``target``: in the snapshot's root
    frame (m); ``submitted``: monotonic seconds."""

    request: Any
    snapshot: Any
    character: Any
    target: tuple[float, float, float]
    submitted: float


@dataclass(frozen=True)
class SearchResult:
    """A finished job: ``selection`` (a :class:`vrfighter.motion.retrieval.Selection`) or ``error``;
    ``superseded``: replaced before it ran (neither); ``queue_ms``: waiting time; ``search_ms``:
    the search's own wall time; ``finished``: monotonic seconds."""

    job: SearchJob
    selection: Any = None
    error: str | None = None
    prepared: Any = None
    superseded: bool = False
    queue_ms: float = 0.0
    search_ms: float = 0.0
    finished: float = 0.0


class SearchWorker:
    """``search(pose, character, request) -> Selection`` run in a thread (module docstring).
    ``request_of(limb, target)`` builds the request (default :meth:`vrfighter.motion.retrieval.Request.make`)."""

    def __init__(self, search: Callable, request_of: Callable | None = None,
                 clock: Callable[[], float] = time.monotonic, prepare: Callable | None = None):
        if request_of is None:
            from vrfighter.motion.retrieval import Request
            request_of = Request.make
        self._search, self._request_of, self.clock, self._prepare = search, request_of, clock, prepare
        self._cond = threading.Condition()
        self._job: SearchJob | None = None
        self._done: list[SearchResult] = []
        self._stop = False
        self.searches = 0
        self.busy = False
        self._thread = threading.Thread(target=self._run, name="retrieval-worker", daemon=True)

    def start(self) -> "SearchWorker":
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def submit(self, job: SearchJob) -> None:
        """Queue ``job``; a job still waiting is replaced (and reported as superseded)."""
        with self._cond:
            if self._job is not None:
                self._done.append(SearchResult(self._job, superseded=True, finished=self.clock()))
            self._job = job
            self._cond.notify_all()

    @property
    def pending(self) -> bool:
        """A job waits to run."""
        return self._job is not None

    def poll(self) -> list[SearchResult]:
        """The results finished since the last poll (never blocks)."""
        with self._cond:
            done, self._done = self._done, []
        return done

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._job is None and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                job, self._job = self._job, None
                self.busy = True
            start = self.clock()
            selection, error, prepared = None, None, None
            try:
                request = self._request_of(job.request.limb, job.target)
                selection = self._search(job.snapshot.pose, job.character, request)
            except Exception as err:   # a failed search is a result, not the end of the thread
                error = f"{type(err).__name__}: {err}"
            searched = self.clock()
            if selection is not None and self._prepare is not None:
                try:
                    prepared = self._prepare(selection, job)
                except Exception:   # noqa: BLE001 - the frame loop prepares it itself then
                    prepared = None
            end = self.clock()
            result = SearchResult(job, selection, error, prepared, False, (start - job.submitted) * 1e3,
                                  (searched - start) * 1e3, end)
            with self._cond:
                self._done.append(result)
                self.searches += 1
                self.busy = False
                self._cond.notify_all()


__all__ = ["SearchJob", "SearchResult", "SearchWorker"]
