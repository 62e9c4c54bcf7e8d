"""Where the motion-capture data lives: one resolution rule for every command.

The data files live outside the repository. The first rule that applies wins:

1. ``--data DIR`` given on the command line (must exist);
2. the ``VRFIGHTER_DATA`` environment variable (must exist when set);
3. ``<repository root>/../shared/mocap`` beside a checkout, when that folder exists (the root is
   the folder holding vrfighter's ``pyproject.toml``; an installed copy has none, so the rule
   is skipped);
4. the user cache directory that ``vrfighter data fetch`` fills:
   ``$XDG_CACHE_HOME/vrfighter/mocap``, else ``~/.cache/vrfighter/mocap``
   (``%LOCALAPPDATA%\\vrfighter\\cache\\mocap`` on Windows). It is returned even when it does
   not exist yet, so a message can say "run `vrfighter data fetch`".

An explicit choice (rules 1 and 2) that names a missing folder is an error rather than a silent
fall-through: a typo must not make the rig quietly load other data. The functions take the
environment, the repository root and the home folder as parameters so tests need no patching.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

ENV_VAR = "VRFIGHTER_DATA"

RULE_EXPLICIT = "--data"
RULE_ENV = ENV_VAR
RULE_CHECKOUT = "checkout"
RULE_CACHE = "user cache"

_UNSET = object()


class DataDirError(Exception):
    """A data directory that was asked for explicitly but cannot be used."""


@dataclass(frozen=True)
class ResolvedDataDir:
    """The chosen data directory and the rule that chose it.

    ``rule`` is one of ``"--data"``, ``"VRFIGHTER_DATA"``, ``"checkout"`` (``../shared/mocap``
    beside the repository) or ``"user cache"``; ``exists`` tells whether the folder is there
    (only the user cache may be missing, before the first ``vrfighter data fetch``).
    """

    path: Path
    rule: str
    exists: bool

    def describe(self) -> str:
        """One line for messages, e.g. ``data: /x (from VRFIGHTER_DATA)``."""
        text = f"data: {self.path} (from {self._rule_words()})"
        if not self.exists:
            text += " - missing; run `vrfighter data fetch`"
        return text

    def _rule_words(self) -> str:
        if self.rule == RULE_CHECKOUT:
            return "../shared/mocap beside the checkout"
        return self.rule


def repo_root(start: Path | None = None) -> Path | None:
    """The folder holding vrfighter's ``pyproject.toml``, searching upwards from ``start``.

    ``start`` defaults to this file's folder. Only a ``pyproject.toml`` whose project name is
    ``vrfighter`` counts, so an installed copy inside some other project finds nothing.
    """
    here = Path(start) if start is not None else Path(__file__).resolve().parent
    for folder in (here, *here.parents):
        candidate = folder / "pyproject.toml"
        if candidate.is_file() and _is_vrfighter_pyproject(candidate):
            return folder
    return None


def _is_vrfighter_pyproject(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError):
        return False
    return data.get("project", {}).get("name") == "vrfighter"


def checkout_data_dir(root: Path | None) -> Path | None:
    """``<root>/../shared/mocap`` for a repository root, or None without a root."""
    if root is None:
        return None
    return (Path(root) / ".." / "shared" / "mocap").resolve()


def user_cache_dir(env: Mapping[str, str] | None = None, home: Path | None = None,
                   platform: str | None = None) -> Path:
    """The per-user folder that ``vrfighter data fetch`` fills by default.

    ``$XDG_CACHE_HOME/vrfighter/mocap`` when that variable holds an absolute path (the XDG spec
    says to ignore relative ones), else ``<home>/.cache/vrfighter/mocap``; on Windows
    (``platform == "nt"``) ``%LOCALAPPDATA%\\vrfighter\\cache\\mocap`` when set.
    """
    env = os.environ if env is None else env
    platform = os.name if platform is None else platform
    if platform == "nt" and env.get("LOCALAPPDATA"):
        return Path(env["LOCALAPPDATA"]) / "vrfighter" / "cache" / "mocap"
    xdg = env.get("XDG_CACHE_HOME", "")
    if xdg and Path(xdg).is_absolute():
        return Path(xdg) / "vrfighter" / "mocap"
    home = Path(home) if home is not None else Path.home()
    return home / ".cache" / "vrfighter" / "mocap"


def resolve_data_dir(explicit: str | os.PathLike | None = None, *,
                     env: Mapping[str, str] | None = None,
                     root: Path | None | object = _UNSET,
                     home: Path | None = None) -> ResolvedDataDir:
    """Pick the data directory by the documented order (see the module docstring).

    - ``explicit``: the ``--data`` value, or None;
    - ``env``: the environment to read (default ``os.environ``);
    - ``root``: the repository root (default: found from this file by :func:`repo_root`;
      pass None to disable the checkout rule);
    - ``home``: the home folder for the cache fallback (default ``Path.home()``).

    Raises :class:`DataDirError` when ``explicit`` or ``$VRFIGHTER_DATA`` names a folder that
    does not exist (or is a file).
    """
    env = os.environ if env is None else env
    if explicit is not None and str(explicit) != "":
        path = Path(explicit).expanduser()
        _require_dir(path, f"--data {explicit}")
        return ResolvedDataDir(path.resolve(), RULE_EXPLICIT, True)

    from_env = env.get(ENV_VAR, "")
    if from_env:
        path = Path(from_env).expanduser()
        _require_dir(path, f"{ENV_VAR}={from_env}")
        return ResolvedDataDir(path.resolve(), RULE_ENV, True)

    if root is _UNSET:
        root = repo_root()
    beside = checkout_data_dir(root)  # type: ignore[arg-type]
    if beside is not None and beside.is_dir():
        return ResolvedDataDir(beside, RULE_CHECKOUT, True)

    cache = user_cache_dir(env, home)
    return ResolvedDataDir(cache, RULE_CACHE, cache.is_dir())


def _require_dir(path: Path, given: str) -> None:
    if not path.exists():
        raise DataDirError(f"data directory does not exist: {path} (given as {given})")
    if not path.is_dir():
        raise DataDirError(f"data directory is not a folder: {path} (given as {given})")
