"""BVH (Biovision Hierarchy) reading and writing.

The reader accepts the quirks found in public files: CRLF or CR-only line ends, tabs and runs of
spaces, keywords in any case, joint names with colons or spaces, a joint literally named ``End``,
any rotation channel order per joint, position channels on any joint (they replace the OFFSET),
6-channel joints everywhere, zero-length bones, childless joints without End Site, trailing
whitespace, scientific notation, and a ``Frames:`` count that disagrees with the data rows (the
rows win; the disagreement is recorded in ``Motion.notes``). What it cannot accept raises
:class:`MotionFormatError` naming the file and line.

Semantics: rotation channels are intrinsic Euler angles in degrees, composed in channel order
(``Zrotation Yrotation Xrotation`` gives ``Rz @ Ry @ Rx``); a joint's local transform is
translation (OFFSET, or its position channels) then rotation. Lengths stay in the file's unit; the
unit is detected from the skeleton's size unless given (see :func:`detect_scale`).
"""

from __future__ import annotations

import io
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vrfighter.geom.atomic import write_atomic

from .errors import MotionFormatError
from .limits import MAX_ABS_VALUE, MAX_HIERARCHY_DEPTH, check_motion_size, check_scale
from .model import POSITION_CHANNELS, Motion, Skeleton
from .rotations import euler_to_matrix, matrix_to_euler

_CHANNEL_NAMES = {name.lower(): name for name in POSITION_CHANNELS + ("Xrotation", "Yrotation", "Zrotation")}

# Candidate length units: (name, metres per unit). CMU's is 1/0.45 inch.
UNIT_SCALES = (("m", 1.0), ("dm", 0.1), ("cmu", 0.0254 / 0.45), ("inch", 0.0254), ("cm", 0.01), ("mm", 0.001))

# Tree diameter (longest bone path, e.g. foot to opposite hand) of an adult, metres.
_TYPICAL_DIAMETER_M = 2.1


def decode_text(raw: bytes) -> str:
    """File bytes to text: UTF-8 (with or without BOM), else Latin-1 (never fails)."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


@dataclass(slots=True)
class _Token:
    text: str
    line: int


def _header_tokens(lines: list[str], stop: int) -> tuple[list[str], list[int]]:
    """Split header lines ``[0, stop)`` into tokens, keeping braces as their own tokens.

    Returns the token texts and their 1-based line numbers as two flat lists; repeated words
    (``JOINT``, ``OFFSET``, ``{``...) share one string, so a header of many small joints costs a
    few list slots per token rather than an object each (the memory bound of the readers).
    """
    texts: list[str] = []
    numbers: list[int] = []
    shared: dict[str, str] = {}
    for number, line in enumerate(lines[:stop], start=1):
        parts = line.replace("{", " { ").replace("}", " } ").split()
        if parts:
            texts.extend(shared.setdefault(p, p) for p in parts)
            numbers.extend([number] * len(parts))
    return texts, numbers


class _HeaderParser:
    """Recursive-descent parser of the HIERARCHY section, line-token based."""

    def __init__(self, tokens: tuple[list[str], list[int]], file: str):
        self.file = file
        self.texts, self.lines = tokens
        self.pos = 0
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[tuple[float, float, float]] = []
        self.channels: list[tuple[str, ...]] = []
        self.end_site: list[bool] = []
        self.end_line = 0

    def error(self, message: str, token: _Token | None = None) -> MotionFormatError:
        if token is None:
            at = min(self.pos, len(self.lines) - 1)
            return MotionFormatError(message, self.file, self.lines[at] if at >= 0 else None)
        return MotionFormatError(message, self.file, token.line)

    def peek(self) -> _Token | None:
        if self.pos < len(self.texts):
            return _Token(self.texts[self.pos], self.lines[self.pos])
        return None

    def take(self, what: str) -> _Token:
        tok = self.peek()
        if tok is None:
            raise self.error(f"unexpected end of file, expected {what}")
        self.pos += 1
        return tok

    def expect(self, word: str) -> _Token:
        tok = self.take(repr(word))
        if tok.text.lower() != word.lower():
            raise self.error(f"expected {word!r}, found {tok.text!r}", tok)
        return tok

    def rest_of_line(self, keyword: _Token) -> str:
        """The joint name after ROOT/JOINT: every token on the keyword's line up to a brace."""
        parts = []
        while (tok := self.peek()) is not None and tok.line == keyword.line and tok.text not in "{}":
            parts.append(tok.text)
            self.pos += 1
        if not parts:
            raise self.error(f"{keyword.text} without a joint name", keyword)
        return " ".join(parts)

    def number(self) -> float:
        tok = self.take("a number")
        try:
            value = float(tok.text)
        except ValueError:
            raise self.error(f"expected a number, found {tok.text!r}", tok) from None
        if not math.isfinite(value):
            raise self.error(f"non-finite number {tok.text!r}", tok)
        if abs(value) > MAX_ABS_VALUE:
            raise self.error(f"number {tok.text} is out of range (|value| <= {MAX_ABS_VALUE:g})", tok)
        return value

    def parse(self) -> None:
        self.expect("HIERARCHY")
        tok = self.take("ROOT")
        if tok.text.lower() != "root":
            raise self.error(f"expected ROOT, found {tok.text!r}", tok)
        self.joint(tok, parent=-1, depth=0)
        nxt = self.peek()
        if nxt is not None:
            if nxt.text.lower() == "root":
                raise self.error("a second ROOT: files with several hierarchies are not supported", nxt)
            raise self.error(f"unexpected {nxt.text!r} after the hierarchy (expected MOTION)", nxt)

    def joint(self, keyword: _Token, parent: int, depth: int) -> None:
        self.add_joint(self.rest_of_line(keyword), parent, end_site=False, line=keyword, depth=depth)

    def add_joint(self, name: str, parent: int, end_site: bool, line: _Token, depth: int) -> None:
        if depth > MAX_HIERARCHY_DEPTH:
            raise self.error(f"joints nested more than {MAX_HIERARCHY_DEPTH} deep", line)
        index = len(self.names)
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append((0.0, 0.0, 0.0))
        self.channels.append(())
        self.end_site.append(end_site)
        self.expect("{")
        seen_offset = False
        while True:
            tok = self.take("'}'")
            word = tok.text.lower()
            if word == "}":
                break
            if word == "offset":
                self.offsets[index] = (self.number(), self.number(), self.number())
                seen_offset = True
            elif word == "channels":
                self.channels[index] = self.channel_list(tok)
                if end_site and self.channels[index]:
                    # an "End" block with channels is a joint that happens to be called End
                    self.end_site[index] = False
            elif word in ("joint", "root"):
                if word == "root":
                    raise self.error("ROOT inside a joint: files with several hierarchies are not supported", tok)
                self.joint(tok, parent=index, depth=depth + 1)
            elif word == "end":
                nxt = self.peek()
                if nxt is not None and nxt.line == tok.line and nxt.text.lower() == "site":
                    self.pos += 1
                    self.add_joint(f"{self.names[index]}_end", index, end_site=True, line=tok,
                                  depth=depth + 1)
                else:
                    # "End" without "Site": a joint called End (an end site if it has no channels)
                    self.add_joint(tok.text, index, end_site=True, line=tok, depth=depth + 1)
            else:
                raise self.error(f"unexpected {tok.text!r} in joint {self.names[index]!r}", tok)
        if not seen_offset:
            raise self.error(f"joint {name!r} has no OFFSET", line)

    def channel_list(self, keyword: _Token) -> tuple[str, ...]:
        count_tok = self.take("a channel count")
        try:
            count = int(count_tok.text)
        except ValueError:
            raise self.error(f"expected a channel count, found {count_tok.text!r}", count_tok) from None
        if not 0 <= count <= 6:
            raise self.error(f"channel count {count} outside 0..6", count_tok)
        out = []
        for _ in range(count):
            tok = self.take("a channel name")
            name = _CHANNEL_NAMES.get(tok.text.lower())
            if name is None:
                raise self.error(f"unknown channel {tok.text!r} (CHANNELS {count} lists {len(out)} valid names)", tok)
            if name in out:
                raise self.error(f"channel {name} listed twice", tok)
            out.append(name)
        return tuple(out)


def _unique_names(names: list[str]) -> tuple[list[str], list[str]]:
    """Make joint names unique by suffixing ``#2``, ``#3``...; returns names and notes."""
    seen: dict[str, int] = {}
    out, notes = [], []
    for name in names:
        if name in seen:
            seen[name] += 1
            new = f"{name}#{seen[name]}"
            notes.append(f"duplicate joint name {name!r} renamed {new!r}")
            out.append(new)
        else:
            seen[name] = 1
            out.append(name)
    return out, notes


def _find_motion_line(lines: list[str]) -> int:
    """Index of the line whose first word is MOTION (any case), or -1."""
    for i, line in enumerate(lines):
        words = line.split(None, 1)
        if words and words[0].lower() == "motion":
            return i
    return -1


MIN_FRAME_TIME = 1e-6  # seconds: a million frames per second
MAX_FRAME_TIME = 3600.0  # seconds: one frame an hour
MAX_FRAMES = 2**40  # a declared count beyond this cannot be a capture (it is only compared with the rows)

_FRAMES = re.compile(r"^\s*frames\s*:?\s*(\S+)\s*$", re.IGNORECASE)
_FRAME_TIME = re.compile(r"^\s*frame\s*time\s*:?\s*(\S+)\s*$", re.IGNORECASE)


def _parse_motion_header(lines: list[str], motion_line: int, file: str) -> tuple[int, float, int]:
    """Read ``Frames:`` and ``Frame Time:`` after MOTION; returns (frames, frame_time, data_start)."""
    i = motion_line + 1
    while i < len(lines) and not lines[i].strip():
        i += 1
    m = _FRAMES.match(lines[i]) if i < len(lines) else None
    if not m:
        raise MotionFormatError("expected 'Frames: <count>' after MOTION", file, min(i, len(lines) - 1) + 1)
    frames = _frame_count(m.group(1), file, i + 1)
    i += 1
    while i < len(lines) and not lines[i].strip():
        i += 1
    m = _FRAME_TIME.match(lines[i]) if i < len(lines) else None
    if not m:
        raise MotionFormatError("expected 'Frame Time: <seconds>' after Frames", file, min(i, len(lines) - 1) + 1)
    try:
        frame_time = float(m.group(1))
    except ValueError:
        raise MotionFormatError(f"bad frame time {m.group(1)!r}", file, i + 1) from None
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise MotionFormatError(f"frame time must be positive, found {m.group(1)!r}", file, i + 1)
    if not MIN_FRAME_TIME <= frame_time <= MAX_FRAME_TIME:
        raise MotionFormatError(f"frame time {m.group(1)} s is outside {MIN_FRAME_TIME:g}..{MAX_FRAME_TIME:g} s "
                                f"(a rate of {1 / MAX_FRAME_TIME:g} to {1 / MIN_FRAME_TIME:g} frames per second)",
                                file, i + 1)
    return frames, frame_time, i + 1


def _frame_count(token: str, file: str, line: int) -> int:
    """The ``Frames:`` count: a whole number ``0..MAX_FRAMES`` (``120`` or ``120.0``)."""
    try:
        count = int(token)
    except ValueError:
        try:
            value = float(token)
        except ValueError:
            raise MotionFormatError(f"bad frame count {token!r}", file, line) from None
        if not (math.isfinite(value) and value == int(value)):
            raise MotionFormatError(f"frame count {token!r} is not a whole number", file, line)
        count = int(value)
    if count < 0:
        raise MotionFormatError(f"negative frame count {count}", file, line)
    if count > MAX_FRAMES:
        raise MotionFormatError(f"frame count {token} is out of range (at most {MAX_FRAMES})", file, line)
    return count


def _frame_rows_slow(lines: list[str], first: int, n_channels: int, file: str) -> np.ndarray:
    """Line-by-line parse of the frame block, to name the line of the first bad row."""
    rows = []
    for number, line in enumerate(lines[first:], start=first + 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != n_channels:
            raise MotionFormatError(
                f"frame row has {len(parts)} values, the hierarchy declares {n_channels} channels", file, number)
        try:
            row = [float(p) for p in parts]
        except ValueError:
            bad = next(p for p in parts if not _is_float(p))
            raise MotionFormatError(f"not a number: {bad!r}", file, number) from None
        if not all(math.isfinite(v) for v in row):
            raise MotionFormatError("non-finite value (nan or inf) in frame row", file, number)
        if any(abs(v) > MAX_ABS_VALUE for v in row):
            raise MotionFormatError(f"value out of range (|value| <= {MAX_ABS_VALUE:g}) in frame row", file, number)
        rows.append(row)
    return np.array(rows, dtype=np.float64).reshape(len(rows), n_channels)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _frame_rows(lines: list[str], first: int, n_channels: int, file: str) -> np.ndarray:
    """The frame block as a ``(F, C)`` array of channel values (file units, degrees).

    Fast path: NumPy's C text reader over the whole block; any irregularity falls back to the
    line-by-line reader, which raises :class:`MotionFormatError` at the offending line.
    """
    block = lines[first:]
    if n_channels == 0:
        return np.zeros((sum(1 for line in block if line.strip()), 0))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
            values = np.loadtxt(block, dtype=np.float64, comments=None, ndmin=2)
    except ValueError:
        return _frame_rows_slow(lines, first, n_channels, file)
    if values.size == 0:
        return np.zeros((0, n_channels))
    if values.shape[1] != n_channels or not (np.abs(values) <= MAX_ABS_VALUE).all():  # also nan, inf
        return _frame_rows_slow(lines, first, n_channels, file)
    return values


def tree_diameter(skeleton: Skeleton) -> float:
    """Longest path between two joints along the bones (sum of offset lengths), native units.

    For a human this is foot to opposite hand or hand to hand, whatever the rest pose.
    """
    lengths = np.linalg.norm(skeleton.offsets, axis=1)
    n = skeleton.n_joints
    depth = np.zeros(n)  # longest downward path from each joint
    best = 0.0
    for j in range(n - 1, -1, -1):
        kids = skeleton.children(j)
        down = sorted((depth[c] + lengths[c] for c in kids), reverse=True)
        depth[j] = down[0] if down else 0.0
        best = max(best, sum(down[:2]))
    return float(best)


def detect_scale(skeleton: Skeleton) -> tuple[str, float]:
    """Guess the length unit of a human skeleton from its size.

    Takes a skeleton in unknown units; returns ``(unit name, metres per unit)``: the candidate of
    :data:`UNIT_SCALES` that makes the skeleton's tree diameter closest (in ratio) to an adult's.
    """
    diameter = tree_diameter(skeleton)
    if diameter <= 0:
        return "m", 1.0
    return min(UNIT_SCALES, key=lambda u: abs(math.log(diameter * u[1] / _TYPICAL_DIAMETER_M)))


@dataclass
class BvhTable:
    """A BVH file read up to its channel table: skeleton (unit not yet decided), values, timing."""

    skeleton: Skeleton
    values: np.ndarray  # (F, C) channel values in file order: file units, degrees
    frame_time: float  # seconds, as written
    notes: list[str]
    motion_line: int | None = None  # 1-based line of MOTION
    text_size: int = 0  # characters of the text read (for the memory bound)


def parse_bvh_table(text: str, name: str = "<text>") -> BvhTable:
    """Parse BVH text into its hierarchy and channel table (no rotation maths).

    ``name`` is used in messages. Raises :class:`MotionFormatError` on anything malformed.
    """
    lines = text.splitlines()  # \n, \r\n and \r alike
    motion_line = _find_motion_line(lines)
    if motion_line < 0:
        raise MotionFormatError("no MOTION section", name, max(len(lines), 1))
    header = _HeaderParser(_header_tokens(lines, motion_line), name)
    if not header.texts:
        raise MotionFormatError("no HIERARCHY before MOTION", name, motion_line + 1)
    header.parse()
    frames_declared, frame_time, data_start = _parse_motion_header(lines, motion_line, name)
    names, notes = _unique_names(header.names)
    skeleton = Skeleton(tuple(names), np.array(header.parents), np.array(header.offsets),
                        tuple(header.channels), tuple(header.end_site), name=Path(name).stem)
    values = _frame_rows(lines, data_start, skeleton.n_channels, name)
    if values.shape[0] != frames_declared:
        notes.append(f"header says Frames: {frames_declared} but {values.shape[0]} data rows follow; "
                     f"using {values.shape[0]}")
    return BvhTable(skeleton, values, frame_time, notes, motion_line + 1, len(text))


def fps_from_frame_time(frame_time: float) -> float:
    """Frames per second from a BVH frame time, snapped to an integer rate when it is within
    1e-4 of one (``0.0083333`` -> 120, not 120.0005; 29.97 stays 29.97)."""
    fps = 1.0 / frame_time
    nearest = round(fps)
    return float(nearest) if nearest and abs(fps - nearest) < 1e-4 * fps else fps


def parse_bvh(text: str, name: str = "<text>", *, scale_to_m: float | None = None,
              units: str | None = None) -> Motion:
    """Parse BVH text into a :class:`Motion` (native units).

    ``name`` is used in messages. ``scale_to_m`` (metres per file unit) and ``units`` override
    the size-based unit detection of :func:`detect_scale` (ValueError unless positive and finite).
    Raises :class:`MotionFormatError` on anything malformed, and on a motion that would need more memory than
    :func:`vrfighter.motion.limits.memory_bound` allows for the text's size.
    """
    check_scale(scale_to_m)
    table = parse_bvh_table(text, name)
    skeleton = table.skeleton
    check_motion_size(table.values.shape[0], skeleton.n_joints, table.values.shape[1], table.text_size,
                      name, table.motion_line)
    if scale_to_m is None:
        unit, scale = detect_scale(skeleton)
        skeleton = skeleton.with_scale(scale, units or f"{unit} (detected)")
    else:
        skeleton = skeleton.with_scale(scale_to_m, units or "given")
    rotations, translations = channels_to_transforms(skeleton, table.values)
    return Motion(skeleton, fps_from_frame_time(table.frame_time), rotations, translations,
                  source=name, notes=table.notes)


def channels_to_transforms(skeleton: Skeleton, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """BVH channel values ``(F, C)`` (file units, degrees) to local transforms.

    Returns ``(rotations (F, J, 3, 3), translations (F, J, 3))``. Joints sharing a rotation order
    are converted in one batch.
    """
    f = values.shape[0]
    n = skeleton.n_joints
    translations = np.repeat(skeleton.offsets[None], f, axis=0)
    rotations = np.empty((f, n, 3, 3))
    by_order: dict[str, tuple[list[int], list[list[int]]]] = {}
    column = 0
    for j, chans in enumerate(skeleton.channels):
        order, rot_cols = "", []
        for c in chans:
            if c.endswith("position"):
                translations[:, j, "XYZ".index(c[0])] = values[:, column]
            else:
                order += c[0]
                rot_cols.append(column)
            column += 1
        if order:
            joints, cols = by_order.setdefault(order, ([], []))
            joints.append(j)
            cols.append(rot_cols)
    fixed = [j for j in range(n) if not any(j in joints for joints, _ in by_order.values())]
    rotations[:, fixed] = np.eye(3)
    for order, (joints, cols) in by_order.items():
        angles = np.radians(values[:, np.array(cols)])  # (F, joints, len(order))
        rotations[:, joints] = euler_to_matrix(angles, order)
    return rotations, translations


def read_bvh(path: str | Path, *, scale_to_m: float | None = None, units: str | None = None) -> Motion:
    """Read a BVH file into a :class:`Motion` (native units; ``scale_to_m`` detected unless given).

    Raises :class:`MotionFormatError` (with file and line) for malformed content and for
    unreadable files.
    """
    path = Path(path)
    if path.exists() and not path.is_file():  # a folder, a device, a pipe: no size to bound
        raise MotionFormatError("not a regular file", str(path))
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MotionFormatError(f"cannot read file: {exc.strerror or exc}", str(path)) from None
    return parse_bvh(decode_text(raw), str(path), scale_to_m=scale_to_m, units=units)


def _output_channels(motion: Motion) -> list[tuple[str, ...]]:
    """Channels to write per joint: the skeleton's when they can carry the motion, else 3-axis ones.

    A joint keeps position channels if it had any or if its translation moves; a joint whose
    rotation channels are not a full 3-axis order gets ``Zrotation Yrotation Xrotation`` (a
    one- or two-axis order cannot carry e.g. ASF's tilted-axis rotations). End Sites get none.
    """
    skeleton = motion.skeleton
    moving = np.abs(motion.translations - skeleton.offsets[None]).max(axis=0).max(axis=1) > 1e-9 \
        if motion.n_frames else np.zeros(skeleton.n_joints, bool)
    out = []
    for j, chans in enumerate(skeleton.channels):
        if skeleton.end_site[j]:
            out.append(())
            continue
        rot = tuple(c for c in chans if c.endswith("rotation"))
        pos = tuple(c for c in chans if c.endswith("position"))
        if len(rot) != 3:
            rot = ("Zrotation", "Yrotation", "Xrotation")
        if (j == 0 or moving[j]) and len(pos) != 3:
            pos = POSITION_CHANNELS
        # keep the file's interleaving when the skeleton already had exactly these channels
        out.append(chans if sorted(chans) == sorted(pos + rot) else pos + rot)
    return out


def format_bvh(motion: Motion, *, precision: int = 9) -> str:
    """The BVH text of a motion (native units, angles in degrees with ``precision`` decimals)."""
    skeleton = motion.skeleton
    channels = _output_channels(motion)
    out = io.StringIO()
    out.write("HIERARCHY\n")
    fmt = f"{{:.{precision}f}}"

    def write_joint(j: int, depth: int) -> None:
        pad = "\t" * depth
        if skeleton.end_site[j]:
            out.write(f"{pad}End Site\n")
        else:
            out.write(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {skeleton.names[j]}\n")
        out.write(f"{pad}{{\n")
        out.write(f"{pad}\tOFFSET " + " ".join(fmt.format(v) for v in skeleton.offsets[j]) + "\n")
        if not skeleton.end_site[j]:
            out.write(f"{pad}\tCHANNELS {' '.join([str(len(channels[j])), *channels[j]])}\n")
        for c in skeleton.children(j):
            write_joint(c, depth + 1)
        out.write(f"{pad}}}\n")

    write_joint(0, 0)
    columns = []
    for j, chans in enumerate(channels):
        rot = "".join(c[0] for c in chans if c.endswith("rotation"))
        angles = np.degrees(matrix_to_euler(motion.rotations[:, j], rot)) if rot else None
        for c in chans:
            if c.endswith("position"):
                columns.append(motion.translations[:, j, "XYZ".index(c[0])])
            else:
                columns.append(angles[:, rot.index(c[0])])
    out.write(f"MOTION\nFrames: {motion.n_frames}\nFrame Time: {1.0 / motion.fps:.10g}\n")
    if columns:
        table = np.stack(columns, axis=1)
        table[np.abs(table) < 0.5 * 10.0 ** -precision] = 0.0  # no "-0.000000"
        np.savetxt(out, table, fmt=f"%.{precision}f", delimiter=" ")
    return out.getvalue()


def write_bvh(path: str | Path, motion: Motion, *, precision: int = 9) -> None:
    """Write ``motion`` to a BVH file (native units, degrees, ``\\n`` line ends).

    Rotation channels keep each joint's order when it has three; other joints are written with
    ``Zrotation Yrotation Xrotation``. The root always carries position channels. The file is
    written whole or not at all (:func:`vrfighter.geom.atomic.write_atomic`).
    """
    text = format_bvh(motion, precision=precision)
    write_atomic(path, lambda fh: fh.write(text))
