"""Files written whole or not at all: a temporary file beside the target, fsync, rename, fsync.

A reader (or a crash, or a power cut) sees either the old file or the new one, never half of
one: the data go to a temporary file in the target's folder (so the rename stays on one file
system), are flushed and fsynced, the temporary file is renamed over the target with
:func:`os.replace` (atomic on POSIX and Windows), and the folder is fsynced so the rename itself
is on disk. On any error the temporary file is removed and the target left as it was. The new
file keeps an existing target's permission bits, else gets what ``open(path, "w")`` would give
(``0o666`` less the umask), not the temporary file's ``0600``.
"""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
from pathlib import Path
from typing import IO, Callable


def write_atomic(path: str | os.PathLike, write: Callable[[IO], None], *, binary: bool = False) -> Path:
    """Create ``path``'s folders, call ``write(file)`` on a temporary file in the same folder
    (text, UTF-8, ``\\n`` line ends; or bytes with ``binary``), then fsync it and rename it over
    ``path``. Returns ``path`` as a :class:`~pathlib.Path`; on any error ``path`` is untouched and
    the error propagates."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = target_mode(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="\n")) as fh:
            write(fh)
            fh.flush()
            os.fchmod(fh.fileno(), mode)
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_folder(path.parent)
    return path


def target_mode(path: Path) -> int:
    """Permission bits a file written at ``path`` gets: the existing file's, else ``0o666`` less
    the process umask."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


def _umask() -> int:
    """The process umask, read without changing it (Linux ``/proc``; ``0o022`` elsewhere)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022


class AtomicFile:
    """A file written as a stream (a recording, a CSV filled frame by frame) that appears at
    ``path`` whole, like :func:`write_atomic`'s: rows go to a temporary file beside ``path``;
    :meth:`commit` (or leaving the ``with`` block normally) fsyncs it and renames it over
    ``path``; :meth:`abort` (or an exception in the block) removes it and leaves ``path`` as it
    was. ``file`` is the open text (UTF-8) or binary file."""

    def __init__(self, path: str | os.PathLike, *, binary: bool = False, newline: str | None = "\n"):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._mode = target_mode(self.path)
        fd, self._tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        self.file = os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline=newline)
        self.done = False

    def commit(self) -> Path:
        if self.done:
            return self.path
        self.done = True
        try:
            self.file.flush()
            os.fchmod(self.file.fileno(), self._mode)
            os.fsync(self.file.fileno())
            self.file.close()
            os.replace(self._tmp, self.path)
        except BaseException:
            self._remove()
            raise
        _fsync_folder(self.path.parent)
        return self.path

    def abort(self) -> None:
        if not self.done:
            self.done = True
            self._remove()

    def _remove(self) -> None:
        try:
            self.file.close()
        except OSError:
            pass
        try:
            os.unlink(self._tmp)
        except OSError:
            pass

    def __enter__(self) -> "AtomicFile":
        return self

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.commit()
        else:
            self.abort()


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """:func:`write_atomic` of a whole text (UTF-8)."""
    return write_atomic(path, lambda fh: fh.write(text))


def backup_copy(path: str | os.PathLike) -> Path | None:
    """Copy an existing ``path`` to ``<path>.bak`` (replacing an older backup, keeping the
    times); returns the backup's path, or None when there is no file to back up."""
    path = Path(path)
    if not path.exists():
        return None
    bak = path.with_name(path.name + ".bak")
    shutil.copy2(path, bak)
    return bak


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable; a no-op where folders cannot be opened (Windows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
