"""Files written whole: :func:`vrfighter.motion.atomic.write_atomic` (a temporary file in the same
folder, flushed and fsynced, renamed over the target), keeping an existing file's permission bits
(the temporary file is created 0600) and fsyncing the folder so that the rename itself survives a
crash."""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import IO, Callable

from .atomic import write_atomic


def _umask() -> int:
    """The process umask, read without changing it (Linux /proc; 0o022 elsewhere)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022


def target_mode(path: Path) -> int:
    """Permission bits the written file gets: the existing file's, else ``0o666`` less the umask
    (what ``open(path, "w")`` would give)."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


def fsync_folder(folder: Path) -> None:
    """Flush a folder's entries (a rename in it) to disk; a no-op where folders cannot be opened."""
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


def write_file(path: str | os.PathLike, write: Callable[[IO], None], *, binary: bool = False) -> Path:
    """Write ``path`` whole or not at all (see the module docstring); returns the path.

    ``write(file)`` writes the content to the open temporary file (bytes when ``binary``, else
    UTF-8 text with ``\\n`` line ends). On any error ``path`` is left as it was.
    """
    path = Path(path)
    mode = target_mode(path)

    def write_with_mode(fh: IO) -> None:
        write(fh)
        fh.flush()
        os.fchmod(fh.fileno(), mode)

    written = write_atomic(path, write_with_mode, binary=binary)
    fsync_folder(written.parent)
    return written
