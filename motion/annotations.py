"""Strike annotation sidecars: a small TOML file per take that a user edits to fix the segmentation.

Public API (stable; the database builds on it):

- :func:`sidecar_path` ``(take, *, take_path=None, annotation_dir=None) -> Path``: where the
  sidecar of a take is written: ``<annotation_dir>/<take>.strikes.toml`` when an annotation
  directory is given, else beside the take file, ``<take_path>.strikes.toml``.
- :func:`find_sidecar` ``(take, *, take_path=None, annotation_dir=None) -> Path | None``: the
  sidecar that applies to a take: the annotation directory's one first, then the one beside the
  take file; None when there is neither. A file there that looks meant for the take but is
  misnamed (``13_17.strikes.toml`` for ``13_17.bvh``, ``13_17.bvh.strike.toml``, another case)
  is not used, and an :class:`AnnotationWarning` names it and the expected name.
- :func:`write_sidecar` ``(path, strikes, fps, *, take=None, mode="replace")``: write strikes
  (e.g. the automatic result) as a starting sidecar; parent folders are created, the write is
  atomic.
- :func:`read_sidecar` ``(path, take, fps, *, n_frames=None) -> Sidecar``: parse and validate;
  :func:`load_sidecar` ``(path, take, fps, *, n_frames=None) -> list[Strike]``: only the strikes
  it defines (``source="annotation"``, ``score=1``), without the removals.
- :func:`merge_strikes` ``(automatic, sidecar) -> list[Strike]``: apply a sidecar to the automatic
  detection (see "Modes"); sorted by hit frame.
- :func:`annotated_strikes` ``(motion, take, *, take_path=None, annotation_dir=None,
  positions=None, rotations=None, params=None) -> list[Strike]``: detection plus the take's sidecar, if any --
  what the database should call per take.
- :class:`AnnotationError` (a ``ValueError``): every problem with a sidecar; ``file`` and
  ``field`` (e.g. ``strike[2].hit_time``) are attributes and are in the message.

Where sidecars live
-------------------
The data directory may be read-only (``../shared/mocap`` is), so sidecars can live in an
annotation directory of the user's choice that mirrors the data directory:
``<annotation_dir>/cmu-mocap/bvh/135_04.bvh.strikes.toml`` for the take
``cmu-mocap/bvh/135_04.bvh``. A sidecar beside the take (``135_04.bvh.strikes.toml``) is used when
the annotation directory has none. The take's extension stays in the name because the same
capture may exist as ``.bvh`` and ``.amc`` with different skeletons and frame counts; so a
``135_04.strikes.toml`` cannot be told to belong to one of them and is not used, with a warning
(:class:`AnnotationWarning`) that gives the name it should have.

The file
--------
::

    format = 1                          # version of this layout
    take = "cmu-mocap/bvh/135_04.bvh"   # optional; must name the take it is loaded for
    fps = 120.0                         # optional; must equal the take's frame rate
    mode = "replace"                    # or "amend" (default "replace")

    [[strike]]
    kind = "right_kick"                 # left_punch | right_punch | left_kick | right_kick
    hit_time = 3.117                    # seconds from the first frame; or hit_frame = 374
    start_time = 2.500                  # optional; or start = 300 (frame)
    stop_time = 3.750                   # optional, exclusive; or stop = 450 (frame)
    note = "free text"                  # optional, ignored

Frames are 0-based indices into the take; a time ``t`` means frame ``round(t * fps)``. Each
bound is given either as a frame or as a time, never both. Missing bounds: in "amend" mode an
entry that corrects an automatic strike keeps that strike's bounds (clamped so that
``start <= hit < stop``); otherwise ``start = hit - 0.5 s`` and ``stop = hit + 0.5 s`` (clamped to
the take when its length is known). Unknown keys are errors (a typo must not be ignored).

Modes
-----
- ``"replace"`` (what :func:`write_sidecar` writes): the entries *are* the take's strikes; the
  automatic detection is discarded. To remove a clip delete its ``[[strike]]`` block; to add one
  add a block; to correct one edit it.
- ``"amend"``: the entries correct the automatic detection. An entry replaces the automatic
  strike of the same kind whose hit is nearest to its own within :data:`MATCH_SECONDS` (or is
  added when there is none); an entry with ``remove = true`` (kind and hit required, bounds not
  allowed) deletes that automatic strike, and does nothing when there is none (it is already
  gone). Use remove + add to change a strike's kind.
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
import warnings
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath
from typing import Iterable

import numpy as np

from vrfighter.geom.atomic import write_atomic

from .strikes import KINDS, Strike

SIDECAR_SUFFIX = ".strikes.toml"
FORMAT_VERSION = 1
MODES = ("replace", "amend")
MATCH_SECONDS = 0.25       # an amend entry corrects the automatic strike within this of its hit
DEFAULT_HALF_WINDOW = 0.5  # seconds either side of the hit when an entry gives no bounds

_TOP_KEYS = ("format", "take", "fps", "mode", "strike")
_STRIKE_KEYS = ("kind", "hit_time", "hit_frame", "start", "start_time", "stop", "stop_time",
                "remove", "note")


class AnnotationWarning(UserWarning):
    """A file that looks like a take's sidecar but is not used: its name is not the expected one."""


class AnnotationError(ValueError):
    """A sidecar that cannot be used. ``file`` is its path, ``field`` the offending key
    (``mode``, ``strike[2].hit_time``; None for the whole file); both are in the message."""

    def __init__(self, message: str, file: str | os.PathLike | None = None, field: str | None = None):
        self.file = None if file is None else str(file)
        self.field = field
        self.reason = message
        where = self.file or "<sidecar>"
        if field:
            where = f"{where}: {field}"
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True)
class Removal:
    """An amend entry ``remove = true``: drop the automatic ``kind`` strike nearest ``hit_frame``."""

    kind: str
    hit_frame: int


@dataclass(frozen=True)
class Sidecar:
    """A validated sidecar: ``mode``, the ``strikes`` it defines and (amend mode) its ``removals``.

    ``explicit_bounds[i]`` tells whether ``strikes[i]`` had (start given, stop given) in the file,
    so that an amend entry without bounds can keep the automatic strike's. ``fps`` is the take's.
    """

    path: str
    take: str
    fps: float
    mode: str
    strikes: tuple[Strike, ...]
    removals: tuple[Removal, ...] = ()
    explicit_bounds: tuple[tuple[bool, bool], ...] = ()


# ----------------------------------------------------------------------------- where

def sidecar_path(take: str, *, take_path: str | os.PathLike | None = None,
                 annotation_dir: str | os.PathLike | None = None) -> Path:
    """Where the sidecar of ``take`` goes (see the module docstring); ValueError without either
    an annotation directory or the take's file path."""
    if annotation_dir is not None:
        rel = PurePosixPath(str(take).replace("\\", "/"))
        parts = [p for p in rel.parts if p not in ("/", "..", ".")]
        if not parts:
            raise ValueError(f"take name {take!r} cannot name a sidecar")
        return Path(annotation_dir).joinpath(*parts[:-1], parts[-1] + SIDECAR_SUFFIX)
    if take_path is None:
        raise ValueError("sidecar_path needs take_path or annotation_dir")
    take_path = Path(take_path)
    return take_path.with_name(take_path.name + SIDECAR_SUFFIX)


def find_sidecar(take: str, *, take_path: str | os.PathLike | None = None,
                 annotation_dir: str | os.PathLike | None = None) -> Path | None:
    """The sidecar that applies to ``take``: the annotation directory's, else the one beside the
    take file, else None."""
    candidates = []
    if annotation_dir is not None:
        candidates.append(sidecar_path(take, annotation_dir=annotation_dir))
    if take_path is not None:
        candidates.append(sidecar_path(take, take_path=take_path))
    found = next((c for c in candidates if c.is_file()), None)
    for expected in candidates:
        for other in misnamed_sidecars(expected):
            used = f"the take's sidecar is {found}" if found is not None else "no sidecar is used"
            warnings.warn(AnnotationWarning(
                f"{other}: not read as the strike sidecar of take {take!r} ({used}); name it "
                f"{expected.name!r} (the take's file name + {SIDECAR_SUFFIX!r}) to use it"), stacklevel=2)
    return found


_TAKE_EXTENSIONS = (".bvh", ".amc")


def misnamed_sidecars(expected: Path) -> list[Path]:
    """Files beside ``expected`` (a take's sidecar path, ``<take file name>.strikes.toml``) whose
    names look meant for the same take but are not ``expected``'s: the take's stem, then
    anything with ``strike`` in it, ending ``.toml`` in any case. The exact sidecar of a sibling
    take of another format (``13_17.amc.strikes.toml`` beside ``13_17.bvh``'s) is not one."""
    take_name = expected.name[:-len(SIDECAR_SUFFIX)]
    stem, ext = os.path.splitext(take_name)
    siblings = {stem + e + SIDECAR_SUFFIX for e in _TAKE_EXTENSIONS if e != ext.lower()}
    prefix = stem.lower() + "."
    try:
        entries = list(os.scandir(expected.parent))
    except OSError:
        return []
    out = []
    for entry in entries:
        name, low = entry.name, entry.name.lower()
        if (name != expected.name and name not in siblings and low.startswith(prefix)
                and low.endswith(".toml") and "strike" in low[len(prefix):] and entry.is_file()):
            out.append(Path(entry.path))
    return sorted(out)


# ----------------------------------------------------------------------------- writing

def _toml_string(text: str) -> str:
    out = ['"']
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _seconds(frame: int, fps: float) -> str:
    return f"{frame / fps:.6f}"


def format_sidecar(strikes: Iterable[Strike], fps: float, *, take: str | None = None,
                   mode: str = "replace") -> str:
    """The text :func:`write_sidecar` writes."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    strikes = sorted(strikes, key=lambda s: (s.hit_frame, s.kind))
    take = take if take is not None else (strikes[0].take if strikes else None)
    lines = [
        "# Strike annotations for one take (vrfighter). Edit this file to correct the segmentation:",
        "# delete a [[strike]] block to remove a clip, add one to add a clip, edit kind/times to fix one.",
        "# kind: left_punch | right_punch | left_kick | right_kick. Times are seconds from the first",
        "# frame (frame = round(time * fps)); use hit_frame / start / stop instead for frame indices.",
        "# stop is exclusive. mode = \"replace\": these blocks are the take's strikes;",
        "# mode = \"amend\": blocks correct the automatic detection (remove = true deletes one).",
        f"format = {FORMAT_VERSION}",
    ]
    if take is not None:
        lines.append(f"take = {_toml_string(str(take))}")
    lines += [f"fps = {float(fps)!r}", f"mode = {_toml_string(mode)}"]
    for s in strikes:
        lines += [
            "",
            "[[strike]]",
            f"kind = {_toml_string(s.kind)}",
            f"hit_time = {_seconds(s.hit_frame, fps)}",
            f"start_time = {_seconds(s.start, fps)}",
            f"stop_time = {_seconds(s.stop, fps)}",
            f"# frames {s.start}..{s.hit_frame}..{s.stop}; {s.source}, score {s.score:.2f}",
        ]
    return "\n".join(lines) + "\n"


def write_sidecar(path: str | os.PathLike, strikes: Iterable[Strike], fps: float, *,
                  take: str | None = None, mode: str = "replace") -> Path:
    """Write ``strikes`` as a sidecar at ``path`` (folders created, atomic replace); returns the
    path. ``take`` defaults to the first strike's. Reading it back with :func:`load_sidecar` at
    the same ``fps`` gives the same frames."""
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    text = format_sidecar(strikes, fps, take=take, mode=mode)
    return write_atomic(path, lambda fh: fh.write(text))


# ----------------------------------------------------------------------------- reading

def _same_take(a: str, b: str) -> bool:
    """Two take names agree when one's path components end the other's (``135_04.bvh`` matches
    ``cmu-mocap/bvh/135_04.bvh``)."""
    pa = [p for p in PurePosixPath(str(a).replace("\\", "/")).parts if p != "/"]
    pb = [p for p in PurePosixPath(str(b).replace("\\", "/")).parts if p != "/"]
    n = min(len(pa), len(pb))
    return n > 0 and pa[-n:] == pb[-n:]


def _unknown_key(key: str, allowed: tuple[str, ...], file: str, field: str) -> AnnotationError:
    close = difflib.get_close_matches(key, allowed, n=2)
    hint = f" (did you mean {' or '.join(close)}?)" if close else ""
    return AnnotationError(f"unknown key{hint}; allowed: {', '.join(allowed)}", file, field)


def _number(value, file: str, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise AnnotationError(f"must be a finite number, got {value!r}", file, field)
    return float(value)


def _frame_of(entry: dict, frame_key: str, time_key: str, fps: float, file: str, where: str,
              required: bool) -> int | None:
    has_frame, has_time = frame_key in entry, time_key in entry
    if has_frame and has_time:
        raise AnnotationError(f"give either {frame_key} or {time_key}, not both", file,
                              f"{where}.{time_key}")
    if has_frame:
        value = entry[frame_key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise AnnotationError(f"must be an integer frame index, got {value!r}", file,
                                  f"{where}.{frame_key}")
        frame = value
        field = frame_key
    elif has_time:
        frame = int(round(_number(entry[time_key], file, f"{where}.{time_key}") * fps))
        field = time_key
    elif required:
        raise AnnotationError(f"missing; give {frame_key} (frame) or {time_key} (seconds)", file,
                              f"{where}.{time_key}")
    else:
        return None
    if frame < 0:
        raise AnnotationError(f"must not be negative, got {entry[field]!r}", file, f"{where}.{field}")
    return frame


def _bound_field(entry: dict, frame_key: str, time_key: str) -> str:
    return frame_key if frame_key in entry else time_key


def read_sidecar(path: str | os.PathLike, take: str, fps: float, *,
                 n_frames: int | None = None) -> Sidecar:
    """Parse and validate the sidecar at ``path`` for ``take`` (played at ``fps``, ``n_frames``
    long when known). Raises :class:`AnnotationError` naming the file and field for unreadable
    TOML, unknown keys, a wrong ``format``/``take``/``fps``/``mode``, an unknown kind, missing or
    doubly-given times, bounds out of order or beyond the take, and duplicate entries."""
    file = str(path)
    if os.path.exists(path) and not os.path.isfile(path):
        raise AnnotationError("cannot read: not a regular file", file)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise AnnotationError(f"cannot read: {exc.strerror or exc}", file) from exc
    except tomllib.TOMLDecodeError as exc:
        raise AnnotationError(f"not valid TOML: {exc}", file) from exc
    except UnicodeDecodeError as exc:
        raise AnnotationError(f"not UTF-8 text: {exc}", file) from exc
    except RecursionError:  # tomllib recurses into nested arrays and inline tables
        raise AnnotationError("not valid TOML: arrays or tables nested too deep", file) from None

    for key in data:
        if key not in _TOP_KEYS:
            raise _unknown_key(key, _TOP_KEYS, file, key)
    version = data.get("format", FORMAT_VERSION)
    if isinstance(version, bool) or version != FORMAT_VERSION:
        raise AnnotationError(f"unsupported format {version!r}; this version reads format = "
                              f"{FORMAT_VERSION}", file, "format")
    if "take" in data:
        if not isinstance(data["take"], str):
            raise AnnotationError(f"must be a string, got {data['take']!r}", file, "take")
        if not _same_take(data["take"], take):
            raise AnnotationError(f"this sidecar is for take {data['take']!r}, not {take!r}", file, "take")
    if "fps" in data:
        file_fps = _number(data["fps"], file, "fps")
        if abs(file_fps - fps) > 1e-6 * max(1.0, fps):
            raise AnnotationError(f"the sidecar was written for {file_fps:g} fps but the take plays at "
                                  f"{fps:g} fps", file, "fps")
    mode = data.get("mode", "replace")
    if mode not in MODES:
        raise AnnotationError(f"must be one of {', '.join(map(repr, MODES))}, got {mode!r}", file, "mode")
    entries = data.get("strike", [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise AnnotationError("must be an array of tables ([[strike]] blocks)", file, "strike")

    strikes: list[Strike] = []
    bounds_given: list[tuple[bool, bool]] = []
    removals: list[Removal] = []
    seen: dict[tuple[str, int], str] = {}
    for i, entry in enumerate(entries):
        where = f"strike[{i}]"
        for key in entry:
            if key not in _STRIKE_KEYS:
                raise _unknown_key(key, _STRIKE_KEYS, file, f"{where}.{key}")
        kind = entry.get("kind")
        if kind is None:
            raise AnnotationError(f"missing; one of {', '.join(KINDS)}", file, f"{where}.kind")
        if kind not in KINDS:
            close = difflib.get_close_matches(str(kind), KINDS, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise AnnotationError(f"unknown kind {kind!r}{hint}; one of {', '.join(KINDS)}", file,
                                  f"{where}.kind")
        if "note" in entry and not isinstance(entry["note"], str):
            raise AnnotationError(f"must be a string, got {entry['note']!r}", file, f"{where}.note")
        remove = entry.get("remove", False)
        if not isinstance(remove, bool):
            raise AnnotationError(f"must be true or false, got {remove!r}", file, f"{where}.remove")
        hit = _frame_of(entry, "hit_frame", "hit_time", fps, file, where, required=True)
        hit_field = f"{where}.{_bound_field(entry, 'hit_frame', 'hit_time')}"
        if n_frames is not None and hit >= n_frames:
            raise AnnotationError(f"frame {hit} is beyond the take's last frame {n_frames - 1} "
                                  f"({(n_frames - 1) / fps:.3f} s)", file, hit_field)
        if remove:
            if mode != "amend":
                raise AnnotationError('remove = true is only meaningful with mode = "amend" (in '
                                      '"replace" mode delete the block instead)', file, f"{where}.remove")
            extra = [k for k in ("start", "start_time", "stop", "stop_time") if k in entry]
            if extra:
                raise AnnotationError("a removal takes no bounds", file, f"{where}.{extra[0]}")
            removals.append(Removal(kind, hit))
            continue
        start = _frame_of(entry, "start", "start_time", fps, file, where, required=False)
        stop = _frame_of(entry, "stop", "stop_time", fps, file, where, required=False)
        half = int(round(DEFAULT_HALF_WINDOW * fps))
        given = (start is not None, stop is not None)
        if start is None:
            start = max(0, hit - half)
        if stop is None:
            stop = hit + half + 1
            if n_frames is not None:
                stop = min(stop, n_frames)
        if start > hit:
            raise AnnotationError(f"the clip starts (frame {start}) after its hit (frame {hit})", file,
                                  f"{where}.{_bound_field(entry, 'start', 'start_time')}")
        if stop <= hit:
            raise AnnotationError(f"the clip stops (frame {stop}, exclusive) at or before its hit "
                                  f"(frame {hit})", file, f"{where}.{_bound_field(entry, 'stop', 'stop_time')}")
        if n_frames is not None and stop > n_frames:
            raise AnnotationError(f"frame {stop} is beyond the take's end ({n_frames} frames, "
                                  f"{n_frames / fps:.3f} s)", file,
                                  f"{where}.{_bound_field(entry, 'stop', 'stop_time')}")
        if (kind, hit) in seen:
            raise AnnotationError(f"duplicate of {seen[(kind, hit)]} (same kind and hit frame)", file, where)
        seen[(kind, hit)] = where
        strikes.append(Strike(take, kind, start, hit, stop, source="annotation", score=1.0))
        bounds_given.append(given)
    return Sidecar(file, take, float(fps), mode, tuple(strikes), tuple(removals), tuple(bounds_given))


def load_sidecar(path: str | os.PathLike, take: str, fps: float, *,
                 n_frames: int | None = None) -> list[Strike]:
    """The strikes a sidecar defines, sorted by hit frame (removals are not strikes; see
    :func:`merge_strikes` to apply them)."""
    return sorted(read_sidecar(path, take, fps, n_frames=n_frames).strikes,
                  key=lambda s: (s.hit_frame, s.kind))


# ----------------------------------------------------------------------------- merging

def _nearest(automatic: list[Strike | None], kind: str, hit: int, window: int) -> int | None:
    best, best_d = None, window + 1
    for i, s in enumerate(automatic):
        if s is not None and s.kind == kind and abs(s.hit_frame - hit) < best_d:
            best, best_d = i, abs(s.hit_frame - hit)
    return best


def merge_strikes(automatic: Iterable[Strike], sidecar: Sidecar | None) -> list[Strike]:
    """The strikes of a take once its sidecar is applied (see "Modes"); ``sidecar=None`` keeps
    the automatic ones. Sorted by hit frame."""
    automatic = list(automatic)
    if sidecar is None:
        return sorted(automatic, key=lambda s: (s.hit_frame, s.kind))
    if sidecar.mode == "replace":
        return sorted(sidecar.strikes, key=lambda s: (s.hit_frame, s.kind))
    window = int(round(MATCH_SECONDS * sidecar.fps))
    left: list[Strike | None] = list(automatic)
    for removal in sidecar.removals:
        i = _nearest(left, removal.kind, removal.hit_frame, window)
        if i is not None:
            left[i] = None
    out: list[Strike] = []
    for k, entry in enumerate(sidecar.strikes):
        i = _nearest(left, entry.kind, entry.hit_frame, window)
        if i is not None:
            old = left[i]
            left[i] = None
            start_given, stop_given = (sidecar.explicit_bounds[k] if k < len(sidecar.explicit_bounds)
                                       else (True, True))
            start = entry.start if start_given else min(old.start, entry.hit_frame)
            stop = entry.stop if stop_given else max(old.stop, entry.hit_frame + 1)
            entry = replace(entry, start=start, stop=stop)
        out.append(entry)
    out += [s for s in left if s is not None]
    return sorted(out, key=lambda s: (s.hit_frame, s.kind))


def annotated_strikes(motion, take: str, *, take_path: str | os.PathLike | None = None,
                      annotation_dir: str | os.PathLike | None = None,
                      positions: np.ndarray | None = None, rotations: np.ndarray | None = None,
                      params=None) -> list[Strike]:
    """The strikes of one take: :func:`vrfighter.motion.segmentation.detect_strikes`, then the take's
    sidecar (:func:`find_sidecar`) when there is one. In "replace" mode the detector is not run."""
    from .segmentation import detect_strikes

    path = find_sidecar(take, take_path=take_path, annotation_dir=annotation_dir)
    sidecar = None if path is None else read_sidecar(path, take, motion.fps, n_frames=motion.n_frames)
    if sidecar is not None and sidecar.mode == "replace":
        return merge_strikes([], sidecar)
    automatic = detect_strikes(motion, take, positions=positions, rotations=rotations, params=params)
    return merge_strikes(automatic, sidecar)
