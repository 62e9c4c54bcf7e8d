"""Recordings of DTrack datagrams with their arrival times (``vrfighter tracker record``).

File format: JSON Lines, UTF-8, one object per line.

- Line 1, the header::

    {"format": "vrfighter-dtrack-recording", "version": 1, "started_unix": 1717000000.123,
     "port": 5000, "multicast": null}

  ``started_unix`` is the wall-clock time (s since the epoch) of the first datagram; ``port`` and
  ``multicast`` say where it was received (informative).
- Every following line, one datagram in arrival order::

    {"t": 0.016667, "src": "192.168.0.10:50107", "data": "ZnIgMQ0K..."}

  ``t``: seconds since the first datagram's arrival (monotonic clock, so replay keeps the timing;
  the first is 0.0); ``src``: sender ``host:port``; ``data``: the datagram's bytes, base64
  (standard alphabet, padded).

:func:`read_recording` reads a file whole; :func:`iter_recording` streams it; both raise
:class:`RecordingError` naming ``file:line`` for anything malformed. :class:`RecordingWriter`
writes one. Pure stdlib; no sockets.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, NamedTuple

FORMAT = "vrfighter-dtrack-recording"
VERSION = 1


class RecordingError(ValueError):
    """A recording file that cannot be read: carries ``file`` and 1-based ``line``."""

    def __init__(self, message: str, file: str, line: int | None = None):
        self.file, self.line, self.reason = file, line, message
        where = file if line is None else f"{file}:{line}"
        super().__init__(f"{where}: {message}")


class RecordedDatagram(NamedTuple):
    """One datagram: ``t`` seconds after the first one, sender ``source`` ("host:port"), bytes."""

    t: float
    source: str
    data: bytes


@dataclass(frozen=True)
class Recording:
    """A whole recording: the header object and the datagrams in order. Iterating, ``len`` and
    indexing go over the datagrams (:class:`RecordedDatagram`: ``t``, ``source``, ``data``)."""

    header: dict
    datagrams: list[RecordedDatagram]

    def __iter__(self) -> Iterator[RecordedDatagram]:
        return iter(self.datagrams)

    def __len__(self) -> int:
        return len(self.datagrams)

    def __getitem__(self, index):
        return self.datagrams[index]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last datagram."""
        return self.datagrams[-1].t if self.datagrams else 0.0


def _read_header(line: str, file: str) -> dict:
    try:
        header = json.loads(line)
    except json.JSONDecodeError as err:
        raise RecordingError(f"header is not JSON: {err.msg}", file, 1) from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise RecordingError(f"not a DTrack recording (first line must have \"format\": \"{FORMAT}\")", file, 1)
    if header.get("version") != VERSION:
        raise RecordingError(f"unsupported version {header.get('version')!r} (this reader knows {VERSION})",
                             file, 1)
    return header


def _read_datagram(line: str, file: str, number: int, last_t: float) -> RecordedDatagram:
    try:
        obj = json.loads(line)
    except json.JSONDecodeError as err:
        raise RecordingError(f"not JSON: {err.msg}", file, number) from None
    if not isinstance(obj, dict):
        raise RecordingError("expected an object with t, src, data", file, number)
    t, src, data = obj.get("t"), obj.get("src", ""), obj.get("data")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0:
        raise RecordingError(f"'t' must be a non-negative number of seconds, got {t!r}", file, number)
    if t < last_t:
        raise RecordingError(f"'t' goes backwards ({t} after {last_t})", file, number)
    if not isinstance(src, str):
        raise RecordingError(f"'src' must be a string, got {src!r}", file, number)
    if not isinstance(data, str):
        raise RecordingError("'data' must be a base64 string", file, number)
    try:
        raw = base64.b64decode(data, validate=True)
    except (binascii.Error, ValueError):
        raise RecordingError("'data' is not valid base64", file, number) from None
    return RecordedDatagram(float(t), src, raw)


def iter_recording(path) -> Iterator[tuple[dict, RecordedDatagram]]:
    """Yield ``(header, datagram)`` for each datagram of the file at ``path``, in order."""
    file = str(path)
    with open(path, encoding="utf-8") as fh:
        first = fh.readline()
        if not first.strip():
            raise RecordingError("empty file (no header line)", file, 1)
        header = _read_header(first, file)
        last_t = 0.0
        for number, line in enumerate(fh, 2):
            if not line.strip():
                continue
            dg = _read_datagram(line, file, number, last_t)
            last_t = dg.t
            yield header, dg


def read_recording(path) -> Recording:
    """Read the whole recording at ``path`` (see the module docstring for the format)."""
    file = str(path)
    try:
        with open(path, encoding="utf-8") as fh:
            first = fh.readline()
    except UnicodeDecodeError:
        raise RecordingError("not UTF-8 text", file, 1) from None
    if not first.strip():
        raise RecordingError("empty file (no header line)", file, 1)
    header = _read_header(first, file)
    try:
        return Recording(header, [dg for _, dg in iter_recording(path)])
    except UnicodeDecodeError:
        raise RecordingError("not UTF-8 text", file) from None


class RecordingWriter:
    """Write datagrams as they arrive: ``write(data, arrival, source)`` with ``arrival`` from
    ``time.monotonic()``; the first datagram's arrival becomes t = 0. Use as a context manager."""

    def __init__(self, path, port: int | None = None, multicast: str | None = None,
                 started_unix: float | None = None, file=None):
        # ``file``: an open text file to write to instead of opening ``path`` (the command line
        # gives a temporary file it renames over ``path`` at the end: geom.atomic.AtomicFile)
        self.path = Path(path)
        self._fh = file if file is not None else open(self.path, "w", encoding="utf-8")
        self._owned = file is None
        self._port, self._multicast, self._started_unix = port, multicast, started_unix
        self._t0: float | None = None
        self.count = 0

    def write(self, data: bytes, arrival: float, source: tuple | str = "") -> None:
        """Append one datagram received at monotonic time ``arrival`` from ``source``."""
        if self._t0 is None:
            self._t0 = arrival
            header = {"format": FORMAT, "version": VERSION,
                      "started_unix": self._started_unix if self._started_unix is not None else time.time(),
                      "port": self._port, "multicast": self._multicast}
            self._fh.write(json.dumps(header) + "\n")
        src = source if isinstance(source, str) else f"{source[0]}:{source[1]}"
        t = max(0.0, arrival - self._t0)
        self._fh.write(json.dumps({"t": round(t, 6), "src": src,
                                   "data": base64.b64encode(data).decode("ascii")}) + "\n")
        self.count += 1

    def close(self) -> None:
        """Flush and close; a recording with no datagram still gets its header."""
        if self._fh.closed or getattr(self, "_done", False):
            return
        self._done = True
        if self._t0 is None:
            self._fh.write(json.dumps({"format": FORMAT, "version": VERSION, "started_unix": time.time(),
                                       "port": self._port, "multicast": self._multicast}) + "\n")
        if self._owned:
            self._fh.close()
        else:
            self._fh.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
