"""The session log: one JSON Lines file per session, readable after a crash.

Rows (one JSON object a line, every one with ``"event"`` and ``t``, seconds since the session
started):

- the **header**, first line: ``{"event": "header", "t": 0.0, "format": "vrfighter-session",
  "log_version": 1, "version", "started_at" (UTC ISO 8601), "rig_file", "rig_sha256",
  "character_library", "character_library_sha256", "database_sha256"}`` plus whatever the
  runtime adds (see :func:`make_header`);
- one **frame** row per displayed frame: ``{"event": "frame", "t", "head_target" [x, y, z],
  "head_status", "root" [x, y, z], "yaw", "effector" [x, y, z] | null, "state", ...}`` (room
  frame, metres, radians; optional timings ``frame_ms``, ``behaviour_ms``, ``adapt_ms``...);
- **events**, :data:`EVENTS`: ``command``, ``selection``, ``strike_start``, ``hit``, ``miss``
  (both with ``limb``, ``error_m``, ``head_distance_m``), ``tracking_lost``,
  ``tracking_reacquired``, ``character``; the tracker's stream: ``tracker_silent`` /
  ``tracker_back`` (``message``, ``port``, ``interface``; the silent one also ``alarm``) and
  ``tracker_status`` once a second (``state``, ``rate_hz``, ``markers``, ``st``, ``latency_ms``
  the ``ts2`` exposure-to-send delay, ``datagrams``, ``rejected_sources``; the last one
  ``final: true`` with ``ever_received``).
- the **end** record, last line: ``{"event": "end", "t", "reason"}``, why the session stopped
  (``duration``, ``quit``, ``Ctrl-C``, ``SIGTERM``, ``window closed``, ``error: ...``); a log
  without it was cut short (the process was killed).

Durability: the file is line-buffered (each row reaches the kernel when it is written, so a
``kill -9`` of the rig loses nothing already logged), and a sync thread ``fsync``s it every
``sync_interval_s`` (default 0.5 s) while there is something new, so that even a power cut or a
kernel crash loses at most the last second. A row the process was killed in the middle of writing
is a truncated last line; :func:`read_log` drops it and says so.

Writing never raises into the frame loop for a bad value: numpy scalars and arrays become
numbers and lists, non-finite floats become ``null``; an I/O error (disk full) is counted in
:attr:`SessionLog.write_errors` and reported once on the ``vrfighter.sessionlog`` logger.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import logging
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

log = logging.getLogger("vrfighter.sessionlog")

FORMAT = "vrfighter-session"
LOG_VERSION = 1
EVENTS = ("command", "selection", "strike_start", "hit", "miss", "tracking_lost",
          "tracking_reacquired", "character", "tracker_silent", "tracker_back", "tracker_status", "end")
"""The event names a session log carries besides ``header`` and ``frame``."""
CLUSTER_EVENTS = ("node_joined", "node_ready", "node_lost", "cluster_error")
"""``run --cluster``: the render nodes' membership (``node`` names the node; :mod:`.cluster_link`)."""
EVENTS = EVENTS + CLUSTER_EVENTS
ROW_KINDS = ("header", "frame") + EVENTS
DEFAULT_SYNC_INTERVAL_S = 0.5
DIGITS = 6   # decimals kept for positions and times (micrometres, microseconds)
MAX_ABS_VALUE = 1e12
"""A number in a row beyond this (metres, seconds, milliseconds) is absurd: read as null."""
MAX_TIME_S = 1e7
"""A row's ``t`` outside ``[-1, MAX_TIME_S]`` (about four months) is absurd: the row is dropped."""


class SessionLogError(ValueError):
    """A session log that cannot be read; the message names the file and line."""

    def __init__(self, message: str, file: str | None = None, line: int | None = None):
        self.file, self.line = file, line
        where = ":".join(str(x) for x in (file, line) if x is not None)
        super().__init__(f"{where}: {message}" if where else message)


# ---------------------------------------------------------------------------------------------
# header

def file_sha256(path: str | os.PathLike | None) -> str | None:
    """SHA-256 hex digest of a file, or ``None`` when there is no path or it cannot be read."""
    if path is None:
        return None
    try:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        return h.hexdigest()
    except OSError:
        return None


def package_version() -> str:
    """The installed vrfighter version (``"unknown"`` when run from a tree without metadata)."""
    try:
        from importlib.metadata import version
        return version("vrfighter")
    except Exception:
        return "unknown"


def make_header(rig_file: str | os.PathLike | None = None,
                character_library: str | os.PathLike | None = None,
                database_hash: str | None = None, **extra: Any) -> dict:
    """The header row: format, versions, start time, the rig file and character library with
    their SHA-256, the motion database's hash if given, and ``extra`` fields (e.g. ``character``,
    ``mode``, ``command_script``)."""
    header = {
        "event": "header", "t": 0.0, "format": FORMAT, "log_version": LOG_VERSION,
        "version": package_version(),
        "started_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds"),
        "rig_file": None if rig_file is None else str(rig_file),
        "rig_sha256": file_sha256(rig_file),
        "character_library": None if character_library is None else str(character_library),
        "character_library_sha256": file_sha256(character_library),
        "database_sha256": database_hash,
    }
    header.update(extra)
    return header


# ---------------------------------------------------------------------------------------------
# JSON of plain values

def vec(v: Sequence[float] | None, digits: int = DIGITS) -> list[float | None] | None:
    """A position as a short JSON list (rounded; non-finite -> null); ``None`` stays ``None``."""
    if v is None:
        return None
    return [round(float(x), digits) if math.isfinite(float(x)) else None for x in v]


def _plain(value: Any) -> Any:
    """``value`` with numpy types, tuples, enums, paths and non-finite floats made JSON-safe."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (str, bool, int)):
        return value
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):            # numpy arrays and scalars
        return _plain(value.tolist())
    if hasattr(value, "value") and isinstance(getattr(value, "value"), (str, int)):   # enums
        return value.value
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return str(value)


def encode_row(row: Mapping[str, Any]) -> str:
    """One row as a JSON line (no newline). The fast path is plain ``json.dumps``; rows holding
    numpy values or NaN go through :func:`_plain` first."""
    try:
        return json.dumps(row, allow_nan=False, separators=(",", ":"))
    except (TypeError, ValueError):
        return json.dumps(_plain(row), allow_nan=False, separators=(",", ":"))


# ---------------------------------------------------------------------------------------------
# writer

class SessionLog:
    """Writes a session log (module docstring). Thread-safe: the frame loop writes frames, the
    retrieval worker its selections, the console its commands.

    ``path``: the file (its directory is created; an existing file is replaced). ``header``: the
    first row (:func:`make_header`; ``event``/``t`` are set if missing). ``clock``: monotonic
    seconds; ``t`` of a row is ``clock() - start`` unless given. ``sync_interval_s``: the sync
    thread's period (``None``: no thread; call :meth:`sync` yourself).
    """

    def __init__(self, path: str | os.PathLike, header: Mapping[str, Any] | None = None, *,
                 clock: Callable[[], float] = time.monotonic, start: float | None = None,
                 sync_interval_s: float | None = DEFAULT_SYNC_INTERVAL_S):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.clock = clock
        self.start = clock() if start is None else start
        self.rows = 0
        self.frames = 0
        self.write_errors = 0
        self.syncs = 0
        self.last_sync: float | None = None
        self._lock = threading.Lock()
        self._dirty = False
        self._closed = False
        self._warned: set[str] = set()
        self._fh = open(self.path, "w", encoding="utf-8", buffering=1, newline="\n")
        row = dict(header or make_header())
        row.setdefault("event", "header")
        row["t"] = 0.0
        self.header = row
        self._write(row)
        self.sync()
        self._stop = threading.Event()
        self._thread = None
        if sync_interval_s is not None:
            self._thread = threading.Thread(target=self._sync_loop, args=(float(sync_interval_s),),
                                            name="sessionlog-sync", daemon=True)
            self._thread.start()

    # -- rows ------------------------------------------------------------------------------
    def now(self) -> float:
        """Seconds since the session started, on the log's clock."""
        return self.clock() - self.start

    def frame(self, *, t: float | None = None, head_target=None, head_status: str | None = None,
              root=None, yaw: float | None = None, effector=None, state: str | None = None,
              **extra: Any) -> None:
        """One frame row (room frame, metres; ``yaw`` radians about Y, 0 = facing +Z)."""
        row = {"event": "frame", "t": round(self.now() if t is None else float(t), DIGITS),
               "head_target": vec(head_target), "head_status": _plain(head_status),
               "root": vec(root), "yaw": None if yaw is None else round(float(yaw), DIGITS),
               "effector": vec(effector), "state": _plain(state)}
        row.update(extra)
        self._write(row)
        self.frames += 1

    def event(self, name: str, *, t: float | None = None, **fields: Any) -> None:
        """One event row; ``name`` should be one of :data:`EVENTS` (others are written too, with
        a warning once, so nothing is lost)."""
        if name not in EVENTS and name not in self._warned:
            self._warned.add(name)
            log.warning("session log: event %r is not one of %s", name, ", ".join(EVENTS))
        row = {"event": name, "t": round(self.now() if t is None else float(t), DIGITS)}
        row.update(fields)
        self._write(row)

    def strike_result(self, hit: bool, *, limb: str, error_m: float, head_distance_m: float,
                      t: float | None = None, **fields: Any) -> None:
        """A ``hit`` or ``miss`` row with the fields the report needs."""
        self.event("hit" if hit else "miss", t=t, limb=limb, error_m=_round(error_m),
                   head_distance_m=_round(head_distance_m), **fields)

    def write_row(self, row: Mapping[str, Any]) -> None:
        """A ready row (must carry ``event`` and ``t``)."""
        self._write(row)

    # -- durability ------------------------------------------------------------------------
    def flush(self) -> None:
        with self._lock:
            if not self._closed:
                self._fh.flush()

    def sync(self) -> None:
        """Flush and ``fsync`` now."""
        with self._lock:
            if self._closed:
                return
            try:
                self._fh.flush()
                os.fsync(self._fh.fileno())
                self._dirty = False
                self.syncs += 1
                self.last_sync = self.clock()
            except OSError as err:
                self._error(err)

    def end(self, reason: str, **fields: Any) -> None:
        """Write the end record (why the session stopped); once, before :meth:`close`."""
        if self._closed or getattr(self, "_ended", False):
            return
        self._ended = True
        self.event("end", reason=str(reason), **fields)

    def close(self) -> None:
        """Stop the sync thread, sync, close (idempotent)."""
        if self._closed:
            return
        if self._thread is not None:
            self._stop.set()
            self._thread.join(2.0)
        self.sync()
        with self._lock:
            self._closed = True
            try:
                self._fh.close()
            except OSError as err:
                self._error(err)

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> "SessionLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals -------------------------------------------------------------------------
    def _write(self, row: Mapping[str, Any]) -> None:
        line = encode_row(row) + "\n"
        with self._lock:
            if self._closed:
                return
            try:
                self._fh.write(line)
                self._dirty = True
                self.rows += 1
            except OSError as err:
                self._error(err)

    def _error(self, err: OSError) -> None:
        self.write_errors += 1
        if self.write_errors == 1:
            log.error("session log %s: %s (further errors counted, not shown)", self.path, err)

    def _sync_loop(self, interval: float) -> None:
        while not self._stop.wait(interval):
            if self._dirty:
                self.sync()


def _round(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return round(f, DIGITS) if math.isfinite(f) else None


# ---------------------------------------------------------------------------------------------
# reader

@dataclass
class LogContents:
    """A parsed session log: ``header`` (the first row, or ``{}``), ``rows`` (everything after
    it, in file order), ``problems`` (lines that were dropped, each naming its line)."""

    path: str
    header: dict
    rows: list[dict] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def frames(self) -> list[dict]:
        return [r for r in self.rows if r.get("event") == "frame"]

    def events(self, *names: str) -> list[dict]:
        """Event rows (not frames), all or those named."""
        return [r for r in self.rows if r.get("event") != "frame" and (not names or r.get("event") in names)]

    @property
    def duration_s(self) -> float:
        return max((float(r["t"]) for r in self.rows if isinstance(r.get("t"), (int, float))), default=0.0)


def _sane(value: Any, odd: list) -> Any:
    """``value`` with numbers beyond :data:`MAX_ABS_VALUE` replaced by None (counted in ``odd``)."""
    if isinstance(value, float) or (isinstance(value, int) and not isinstance(value, bool)):
        if abs(value) > MAX_ABS_VALUE:
            odd.append(1)
            return None
        return value
    if isinstance(value, dict):
        return {k: _sane(v, odd) for k, v in value.items()}
    if isinstance(value, list):
        return [_sane(v, odd) for v in value]
    return value


def read_log(path: str | os.PathLike, strict: bool = False) -> LogContents:
    """Read a session log.

    A last line without its newline that does not parse (the writer was killed mid-row) is
    dropped and named in ``problems``. Other bad lines (not JSON, not an object, no ``event`` or
    no numeric ``t``, a non-finite or absurd ``t``) are dropped and named too, or raise
    :class:`SessionLogError` with ``strict``; non-finite (``NaN``, ``Infinity``) or absurd values
    elsewhere in a row are read as null, and noted. An unreadable file, or one whose first row is not a header, raises
    :class:`SessionLogError`.
    """
    file = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise SessionLogError(f"cannot read: {err.strerror or err}", file) from None
    text = data.decode("utf-8", errors="replace")
    lines = text.split("\n")
    ends_with_newline = text.endswith("\n")
    if ends_with_newline:
        lines.pop()
    contents = LogContents(file, {})
    for number, line in enumerate(lines, start=1):
        last = number == len(lines)
        if not line.strip():
            continue
        problem = None
        odd: list[int] = []
        try:
            row = json.loads(line, parse_constant=lambda name: odd.append(1))   # NaN, Infinity -> None
        except json.JSONDecodeError as err:
            row = None
            if last and not ends_with_newline:
                contents.problems.append(f"{file}:{number}: truncated last line dropped "
                                         f"({len(line)} characters: {line[:60]!r}...)")
                continue
            problem = f"not JSON ({err.msg} at column {err.colno})"
        if problem is None:
            if not isinstance(row, dict):
                problem = f"expected a JSON object, got {type(row).__name__}"
            elif not isinstance(row.get("event"), str):
                problem = "no \"event\" field"
            elif not isinstance(row.get("t"), (int, float)) or isinstance(row.get("t"), bool):
                problem = "no numeric \"t\" field" + (" (not finite)" if odd and row.get("t") is None else "")
            elif not -1.0 <= row["t"] <= MAX_TIME_S:
                problem = f"absurd time t={row['t']!r}"
            else:
                row = _sane(row, odd)
                if odd and row.get("event") != "header":
                    contents.problems.append(f"{file}:{number}: {len(odd)} non-finite or absurd value(s) "
                                             "read as null")
        if problem is not None:
            if strict:
                raise SessionLogError(problem, file, number)
            contents.problems.append(f"{file}:{number}: {problem}; line dropped")
            continue
        if not contents.header and not contents.rows:
            if row["event"] != "header":
                raise SessionLogError(f"first row is {row['event']!r}, not the session header "
                                      "(is this a vrfighter session log?)", file, number)
            contents.header = row
            continue
        contents.rows.append(row)
    if not contents.header:
        raise SessionLogError("empty: no session header", file)
    return contents
