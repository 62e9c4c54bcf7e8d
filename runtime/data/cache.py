"""Where the motion database's cache file of a data directory lives.

One ``.npz`` per data directory, beside the user cache's ``mocap`` folder
(:func:`vrfighter.runtime.data.datadir.user_cache_dir`), so ``vrfighter db build``, ``db query``,
``motion strike`` and ``vrfighter run`` all find the same file.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

from .datadir import user_cache_dir


def default_cache_path(data_dir: Path, cache_root: Path | None = None) -> Path:
    """The database cache file of ``data_dir``: ``<cache root>/db/<data folder name>-<12 hex of its
    absolute path>.npz``. ``cache_root`` defaults to the folder holding the user cache's ``mocap``
    folder. Takes a path; returns a path (nothing is created)."""
    root = cache_root if cache_root is not None else user_cache_dir().parent
    absolute = str(Path(data_dir).resolve())
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(absolute).name or "data")
    return root / "db" / f"{name}-{hashlib.sha256(absolute.encode()).hexdigest()[:12]}.npz"
