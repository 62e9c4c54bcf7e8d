"""Parser: one DTrack ASCII datagram (bytes) -> :class:`~vrfighter.drivers.dtrack.frame.Frame`.

Pure and total: :func:`parse` never raises, and its work is linear in the datagram's size
(counts are checked against the blocks present before anything is built). What it accepts:

- lines ended by any run of CR and LF (DTrack2 CR LF, bare LF, DTrack1's ``] \\r\\n``); the
  datagram ends at the first NUL; blank lines and trailing blanks are ignored;
- blocks located by their brackets, so ``][``, ``] [`` and any blanks between blocks are equal;
  empty ``[]`` blocks after a line's last record are ignored; extra values at the end of a block
  are ignored (as ART's SDK does);
- numbers as Python's ``float``/``int`` read them in the C locale (``.`` is the decimal point,
  never the user's locale), ASCII only; NaN, infinities, out-of-range numbers, integers longer
  than 18 digits and ``_`` digit separators are rejected.

What it reports: each bad line as a :class:`~vrfighter.drivers.dtrack.frame.ParseError` with the
1-based line, the 1-based column of the offending text and a reason starting with the line's
identifier; the rest of the frame is kept. Unknown identifiers (lowercase letters and digits,
e.g. ``6dcov``) are kept verbatim in ``Frame.unknown``. A datagram in which no line has a known
identifier is "not DTrack": its frame holds one error and nothing else. At most
:data:`MAX_ERRORS` errors are listed; the last one then says how many were left out.

Two readers, one grammar: the careful line parser below (it diagnoses; the fixed-shape lines
are read by handlers made from :data:`~vrfighter.drivers.dtrack.layouts.LAYOUTS`, the
value-dependent ones by hand-written handlers) and the fast path of :mod:`.fastpath` (derived
from the same table), which reads canonical datagrams in bulk or declines. :func:`parse` tries
the fast path, then the careful parser; both give the same frame (a property test checks).
"""

from __future__ import annotations

import re
from itertools import chain, repeat
from operator import getitem as _getitem
from operator import gt as _gt

from .fastpath import MAX_DIGITS as _MAX_DIGITS
from .fastpath import FastPath
from .frame import (CameraStatus, Finger, Flystick, Frame, Hand, Human, Joint, ParseError,
                    SystemStatus, Tool, buttons_from_bits)
from .layouts import LAYOUTS, Layout

MAX_ERRORS = 100
#: Limits on per-record counts that size allocations (far above any real device).
MAX_BUTTONS = 256
MAX_JOYSTICKS = 64
#: Limits on the records of the value-dependent lines (Flysticks, tools, hands and human
#: models per line, fingers per hand, joints per model, cameras, status groups): far above
#: any real setup, and they keep a crafted 32 KiB datagram within a few milliseconds.
MAX_RECORDS = 64
MAX_FINGERS = 5
MAX_JOINTS = 32
MAX_CAMERAS = 256
MAX_STATUS_GROUPS = 8

_IDENT = re.compile(r"[0-9a-z]+\Z")
_TOKEN = re.compile(r"\S+")
#: A line's blocks from its first '[': each closed, only blanks between and after them.
_BLOCKS_WELL_FORMED = re.compile(r"(?:\[[^\[\]]*+\]\s*+)*+")
#: Non-blank lines read per datagram; the rest is one error (DTrack sends about 20 kinds).
MAX_LINES = 1024


_new = tuple.__new__


class _Bad(Exception):
    """A malformed line. ``where`` locates it for :func:`_column`: ("head", token index) |
    ("block", block index, token index or None) | ("after", block index) | ("col", 0-based
    column) | ("end",)."""

    def __init__(self, reason: str, where: tuple):
        super().__init__(reason)
        self.reason = reason
        self.where = where


class _Blocks:
    """A line's blocks, split into tokens when a handler looks at one (so thousands of empty
    ``[]`` cost one split, not one list each). ``parts``: the text after each '[' of a
    well-formed line (the block's values, its ']' and the blanks after it)."""

    __slots__ = ("parts", "text")

    def __init__(self, parts: list, text: str = ""):
        self.parts, self.text = parts, text

    def __len__(self) -> int:
        return len(self.parts)

    def __getitem__(self, k: int) -> list:
        return self.parts[k].partition("]")[0].split()

    def token_lists(self) -> list:
        """Every block's tokens, each list ending with the block's "]"."""
        return list(map(str.split, self.text.replace("]", " ]").split("[")[1:]))

    def first_nonblank(self, start: int):
        """Index of the first block from ``start`` that holds a value, or None."""
        rest = self.parts[start:]
        if not rest or not "".join(rest).replace("]", " ").strip():
            return None
        return next(k for k in range(start, len(self.parts)) if self[k])


# ---- number readers ------------------------------------------------------------------------

def _finite(vals) -> bool:
    s = sum(vals)
    if s - s == 0.0:
        return True
    return all(v - v == 0.0 for v in vals)  # the sum of finite values may still overflow

def _floats(blocks: list, k: int, n: int) -> tuple:
    """The first ``n`` values of block ``k`` as floats (extra values are ignored)."""
    toks = blocks[k]
    if len(toks) < n:
        raise _Bad(f"block has {len(toks)} values, {n} needed", ("block", k, len(toks)))
    if len(toks) > n:
        toks = toks[:n]
    try:
        vals = tuple(map(float, toks))
    except ValueError:
        for t, tok in enumerate(toks):
            try:
                float(tok)
            except ValueError:
                raise _Bad(f"not a number: {tok[:20]!r}", ("block", k, t)) from None
        raise  # unreachable: one token failed above
    if not _finite(vals):
        for t, v in enumerate(vals):
            if v - v != 0.0:
                raise _Bad(f"not a finite number: {toks[t][:20]!r}", ("block", k, t))
    return vals

def _int_at(tok: str, where: tuple, what: str) -> int:
    if len(tok) > _MAX_DIGITS:
        raise _Bad(f"{what} out of range: {tok[:20]!r}...", where)
    try:
        v = int(tok)
    except ValueError:
        raise _Bad(f"{what} is not an integer: {tok[:20]!r}", where) from None
    if v < 0:
        raise _Bad(f"{what} is negative: {tok[:20]!r}", where)
    return v

def _head(head: list, n: int, names: tuple) -> list:
    """Exactly ``n`` header values (counts, non-negative integers)."""
    if len(head) < n:
        raise _Bad(f"missing {names[len(head)]}", ("head", len(head)))
    if len(head) > n:
        raise _Bad(f"unexpected value {head[n][:20]!r} after the {names[n - 1]}", ("head", n))
    return [_int_at(head[i], ("head", i), names[i]) for i in range(n)]

def _ints(blocks: list, k: int, n: int, what: tuple) -> list:
    toks = blocks[k]
    if len(toks) < n:
        raise _Bad(f"block has {len(toks)} values, {n} needed", ("block", k, len(toks)))
    return [_int_at(toks[i], ("block", k, i), what[i]) for i in range(n)]

def _id_and_float(blocks: list, k: int, what: str) -> tuple[int, float]:
    """A block starting ``[id value ...]``, e.g. ``[id qu]``; ``what`` names the id."""
    toks = blocks[k]
    if len(toks) < 2:
        raise _Bad(f"block has {len(toks)} values, 2 needed", ("block", k, len(toks)))
    return _int_at(toks[0], ("block", k, 0), what), _floats(blocks, k, 2)[1]

def _at_most(value: int, limit: int, what: str, where: tuple) -> int:
    if value > limit:
        raise _Bad(f"{value} {what} (more than {limit})", where)
    return value


def _no_blocks(blocks: list) -> None:
    if blocks:
        raise _Bad("unexpected block", ("block", 0, None))

def _float_columns(toks: list, cols: tuple, k: int) -> list:
    """The values at ``cols`` of block ``k`` (tokens ``toks``) as finite floats."""
    try:
        vals = [float(toks[c]) for c in cols]
    except ValueError:
        for c in cols:
            try:
                float(toks[c])
            except ValueError:
                raise _Bad(f"not a number: {toks[c][:20]!r}", ("block", k, c)) from None
        raise  # unreachable: one token failed above
    if not _finite(vals):
        for c, v in zip(cols, vals):
            if v - v != 0.0:
                raise _Bad(f"not a finite number: {toks[c][:20]!r}", ("block", k, c))
    return vals


# ---- the fixed-shape lines: one handler per layout of the table --------------------------

def _layout_handler(layout: Layout):
    """The careful reader of one :class:`~vrfighter.drivers.dtrack.layouts.Layout`:
    (head tokens, blocks) -> (Frame field values, blocks used)."""
    names = tuple(h[2] for h in layout.head)
    int_names = dict(layout.ints)
    per_block = []  # (size, integer columns (column, flat index, name), float columns, first flat)
    first = 0
    for size in layout.blocks:
        cols = range(size)
        ints = tuple((c, first + c, int_names[first + c]) for c in cols if first + c in int_names)
        floats = tuple(c for c in cols if first + c not in int_names)
        per_block.append((size, ints, floats, first))
        first += size
    stride = first
    nb = len(layout.blocks)
    fields = layout.fields
    sizes = tuple(layout.blocks)
    int_columns = tuple(sorted(int_names))
    need = layout.blocks  # a block's token list holds its values and its "]"
    cuts = tuple(slice(0, size) for size in layout.blocks)
    is_int_column = tuple(c in int_names for c in range(stride))

    def handler(head, blocks):
        if not nb:
            _no_blocks(blocks)
        if len(head) != len(names):
            _head(head, len(names), names)  # raises the right message
        n = 0
        values = []
        for i, (kind, field, what) in enumerate(layout.head):
            if kind == "f":
                try:
                    v = float(head[i])
                except ValueError:
                    raise _Bad(f"not a number: {head[i][:20]!r}", ("head", i)) from None
                if v - v != 0.0:
                    raise _Bad(f"not a finite number: {head[i][:20]!r}", ("head", i))
                values.append((field, v))
            else:
                v = _int_at(head[i], ("head", i), what)
                if kind == "n":
                    n = v
                else:
                    values.append((field, v))
        if layout.head_type is not None:
            out = {layout.head[0][1]: layout.head_type(*(v for _f, v in values))}
        else:
            out = dict(values)
        if not nb:
            return out, 0
        if len(blocks) < nb * n:  # the line ends early, unless an earlier record has a flaw
            complete = len(blocks) // nb
            if _records_in_bulk(blocks, complete) is None:
                _records_one_by_one(blocks, complete)
            _records_one_by_one(blocks, complete + 1, complete)  # raises at its flaw or its end
        out[layout.field] = _records_in_bulk(blocks, n) or _records_one_by_one(blocks, n)
        return out, nb * n

    def _records_one_by_one(blocks, n, first=0):
        """Records ``first``..n-1 read value by value: raises :class:`_Bad` at the first flaw."""
        records = []
        for r in range(first, n):
            flat = [None] * stride
            for b, (size, ints, floats, at) in enumerate(per_block):
                k = nb * r + b
                toks = blocks[k]
                if len(toks) < size:
                    raise _Bad(f"block has {len(toks)} values, {size} needed",
                               ("block", k, len(toks)))
                for c, j, what in ints:
                    flat[j] = _int_at(toks[c], ("block", k, c), what)
                for c, v in zip(floats, _float_columns(toks, floats, k)):
                    flat[at + c] = v
            records.append(layout.record(*[flat[f] if f.__class__ is int else tuple(flat[f[0]:f[1]])
                                           for f in fields]))
        return tuple(records)

    def _records_in_bulk(blocks, n):
        """The same records read column by column with whole-line conversions, or None when
        anything is off (then :func:`_records_one_by_one` finds and reports the flaw)."""
        if not n:
            return ()
        lists = blocks.token_lists()[:nb * n]  # each ends with its "]"
        if len(lists) < nb * n or not all(map(_gt, map(len, lists), need * n)):
            return None
        flat = list(chain.from_iterable(map(_getitem, lists, cuts * n)))
        columns = []
        try:
            for c, is_int in enumerate(is_int_column):
                col = flat[c::stride]
                if is_int:
                    if max(map(len, col)) > _MAX_DIGITS:
                        return None
                    col = list(map(int, col))
                    if min(col) < 0:
                        return None
                else:
                    col = list(map(float, col))
                    total = sum(col)
                    if total - total != 0.0:
                        return None
                columns.append(col)
        except ValueError:
            return None
        parts = [columns[f] if f.__class__ is int else zip(*columns[f[0]:f[1]]) for f in fields]
        return tuple(map(_new, repeat(layout.record, n), zip(*parts)))

    return handler


# ---- the value-dependent lines: hand-written handlers -------------------------------------

def _buttons(words: list, nbt: int) -> tuple[bool, ...]:
    out = []
    for w, word in enumerate(words):
        out.extend(buttons_from_bits(word & 0xFFFFFFFF, min(32, nbt - 32 * w)))
    return tuple(out)


def _words(blocks, k, count):
    toks = blocks[k]
    words = []
    for t in range(count):
        tok = toks[t]
        if len(tok) > _MAX_DIGITS:
            raise _Bad(f"button word out of range: {tok[:20]!r}...", ("block", k, t))
        try:
            words.append(int(tok))
        except ValueError:
            raise _Bad(f"button word is not an integer: {tok[:20]!r}", ("block", k, t)) from None
    return words


def _limits(nbt: int, nct: int, k: int) -> None:
    if nbt > MAX_BUTTONS:
        raise _Bad(f"{nbt} buttons (more than {MAX_BUTTONS})", ("block", k, 2))
    if nct > MAX_JOYSTICKS:
        raise _Bad(f"{nct} joystick values (more than {MAX_JOYSTICKS})", ("block", k, 3))


def _p_6df2(head, blocks):
    ncal, n = _head(head, 2, ("number of calibrated Flysticks", "number of Flysticks"))
    _at_most(n, MAX_RECORDS, "Flysticks", ("head", 1))
    out = []
    for i in range(n):
        k = 4 * i
        ident, nbt, nct = _flystick_head(blocks, k)
        qu = _floats(blocks, k, 2)[1]
        _limits(nbt, nct, k)
        pos = _floats(blocks, k + 1, 3)
        rot = _floats(blocks, k + 2, 9)
        nw = (nbt + 31) // 32
        toks = blocks[k + 3]
        if len(toks) < nw + nct:
            raise _Bad(f"block has {len(toks)} values, {nw + nct} needed ({nw} button words, "
                       f"{nct} joystick values)", ("block", k + 3, len(toks)))
        words = _words(blocks, k + 3, nw)
        joys = _floats([toks[nw:]], 0, nct) if nct else ()
        out.append(Flystick(ident, qu, pos, rot, _buttons(words, nbt), joys))
    return {"flysticks_calibrated": ncal, "flysticks": tuple(out)}, 4 * n


def _flystick_head(blocks, k):
    """``[id qu nbt nct]`` -> (id, nbt, nct); the quality is read as a float separately."""
    toks = blocks[k]
    if len(toks) < 4:
        raise _Bad(f"block has {len(toks)} values, 4 needed", ("block", k, len(toks)))
    return (_int_at(toks[0], ("block", k, 0), "id"),
            _int_at(toks[2], ("block", k, 2), "number of buttons"),
            _int_at(toks[3], ("block", k, 3), "number of joystick values"))


def _p_6dmt2(head, blocks):
    ncal, n = _head(head, 2, ("number of calibrated tools", "number of tools"))
    _at_most(n, MAX_RECORDS, "tools", ("head", 1))
    out = []
    for i in range(n):
        k = 5 * i
        toks = blocks[k]
        if len(toks) < 4:
            raise _Bad(f"block has {len(toks)} values, 4 needed", ("block", k, len(toks)))
        ident = _int_at(toks[0], ("block", k, 0), "id")
        nbt = _int_at(toks[2], ("block", k, 2), "number of buttons")
        _limits(nbt, 0, k)
        head_f = _floats([[toks[1], toks[3]]], 0, 2)
        nw = (nbt + 31) // 32
        if len(blocks[k + 3]) < nw:
            raise _Bad(f"block has {len(blocks[k + 3])} values, {nw} button words needed",
                       ("block", k + 3, len(blocks[k + 3])))
        pos = _floats(blocks, k + 1, 3)
        rot = _floats(blocks, k + 2, 9)
        words = _words(blocks, k + 3, nw)
        out.append(Tool(ident, head_f[0], head_f[1], pos, rot, _buttons(words, nbt),
                        _floats(blocks, k + 4, 6)))
    return {"tools_calibrated": ncal, "tools": tuple(out)}, 5 * n


def _p_gl(head, blocks):
    (n,) = _head(head, 1, ("number of hands",))
    _at_most(n, MAX_RECORDS, "hands", ("head", 0))
    out = []
    k = 0
    for _ in range(n):
        toks = blocks[k]
        if len(toks) < 4:
            raise _Bad(f"block has {len(toks)} values, 4 needed", ("block", k, len(toks)))
        ident = _int_at(toks[0], ("block", k, 0), "id")
        right = _int_at(toks[2], ("block", k, 2), "left/right")
        nf = _at_most(_int_at(toks[3], ("block", k, 3), "number of fingers"), MAX_FINGERS,
                      "fingers", ("block", k, 3))
        qu = _floats(blocks, k, 2)[1]
        pos, rot = _floats(blocks, k + 1, 3), _floats(blocks, k + 2, 9)
        k += 3
        fingers = []
        for _f in range(nf):
            blocks[k + 2]  # IndexError -> "line ends early" before any work
            v = _floats(blocks, k + 2, 6)
            fingers.append(Finger(_floats(blocks, k, 3), _floats(blocks, k + 1, 9), *v))
            k += 3
        out.append(Hand(ident, qu, right, pos, rot, tuple(fingers)))
    return {"hands": tuple(out)}, k


def _p_6dj(head, blocks):
    ncal, n = _head(head, 2, ("number of calibrated human models", "number of human models"))
    _at_most(n, MAX_RECORDS, "human models", ("head", 1))
    out = []
    k = 0
    for _ in range(n):
        ident, nj = _ints(blocks, k, 2, ("id", "number of joints"))
        _at_most(nj, MAX_JOINTS, "joints", ("block", k, 1))
        k += 1
        joints = []
        for _j in range(nj):
            blocks[k + 2]
            jid, qu = _id_and_float(blocks, k, "joint id")
            p = _floats(blocks, k + 1, 6)
            joints.append(Joint(jid, qu, p[:3], p[3:], _floats(blocks, k + 2, 9)))
            k += 3
        out.append(Human(ident, tuple(joints)))
    return {"humans_calibrated": ncal, "humans": tuple(out)}, k


def _p_st(head, blocks):
    (ngrp,) = _head(head, 1, ("number of status groups",))
    _at_most(ngrp, MAX_STATUS_GROUPS, "status groups", ("head", 0))
    general = messages = cameras = None
    k = 0
    for _ in range(ngrp):
        toks = blocks[k]
        gid = _int_at(toks[0], ("block", k, 0), "status group id") if toks else None
        if gid == 0:
            _ints(blocks, k, 2, ("group id", "number of values"))
            general = tuple(_ints(blocks, k + 1, 3, ("cameras", "bodies", "markers")))
            k += 2
        elif gid == 1:
            _ints(blocks, k, 2, ("group id", "number of values"))
            messages = tuple(_ints(blocks, k + 1, 5, ("camera errors", "camera warnings",
                                                      "other errors", "other warnings", "infos")))
            k += 2
        elif gid == 2:
            _, ncam, _nv = _ints(blocks, k, 3, ("group id", "number of cameras", "number of values"))
            _at_most(ncam, MAX_CAMERAS, "cameras", ("block", k, 1))
            k += 1
            cams = []
            for _c in range(ncam):
                cams.append(CameraStatus(*_ints(blocks, k, 4, ("camera id", "reflections",
                                                               "reflections used", "max intensity"))))
                k += 1
            cameras = tuple(cams)
        else:
            # a future status type: its layout is unknown, so the rest of the line is skipped
            return {"status": SystemStatus(general, messages, cameras)}, len(blocks)
    return {"status": SystemStatus(general, messages, cameras)}, k


_HANDLERS = {ident: _layout_handler(layout) for ident, layout in LAYOUTS.items()}
_HANDLERS.update({"6df2": _p_6df2, "6dmt2": _p_6dmt2, "gl": _p_gl, "6dj": _p_6dj, "st": _p_st})

#: The identifiers :func:`parse` decodes.
KNOWN_IDENTIFIERS = ("fr", "ts", "ts2", "6dcal", "6d", "6di", "3d", "6df2", "6df", "6dmt2", "6dmt",
                     "6dmtr", "glcal", "gl", "6dj", "st")
assert set(KNOWN_IDENTIFIERS) == set(_HANDLERS)


# ---- line level ----------------------------------------------------------------------------

def _split_blocks(line: str, start: int) -> tuple[list, _Blocks]:
    """Header tokens after ``start`` and the blocks of ``line``."""
    i = line.find("[", start)
    head_text = line[start:] if i < 0 else line[start:i]
    if "]" in head_text:
        raise _Bad("']' without '['", ("col", start + head_text.index("]")))
    head = head_text.split()
    if i < 0:
        return head, _Blocks([])
    if _BLOCKS_WELL_FORMED.fullmatch(line, i):
        return head, _Blocks(line[i + 1:].split("["), line[i:])
    parts = line[i:].split("[")  # find the first flaw, for its message
    for k in range(1, len(parts)):
        p = parts[k]
        close = p.find("]")
        if close < 0:
            raise _Bad("block not closed: missing ']'", ("block", k - 1, None))
        if close + 1 < len(p) and not p[close + 1:].isspace():
            raise _Bad(f"unexpected text {p[close + 1:close + 21]!r} after ']'", ("after", k - 1))
    raise _Bad("malformed blocks", ("col", i))  # unreachable: the regex and the loop agree


def _column(line: str, start: int, where: tuple) -> int:
    """1-based column of ``where`` (see :class:`_Bad`) in ``line``."""
    kind = where[0]
    if kind == "col":
        return where[1] + 1
    if kind == "end":
        return len(line) + 1
    parts = line.split("[")
    if kind == "head":
        toks = list(_TOKEN.finditer(parts[0], start))
        t = where[1]
        return toks[t].start() + 1 if t < len(toks) else len(parts[0].rstrip()) + 1
    k = where[1]
    offset = len(parts[0])  # index of the '[' opening block 0
    for j in range(1, k + 1):
        offset += 1 + len(parts[j])
    if kind == "after":
        return offset + 1 + parts[k + 1].find("]") + 2
    t = where[2] if len(where) > 2 else None
    if t is None:
        return offset + 1
    content = parts[k + 1].split("]", 1)[0]
    toks = list(_TOKEN.finditer(content))
    if t < len(toks):
        return offset + 2 + toks[t].start()
    return offset + 2 + len(content)  # where the missing value should have been (at ']')


def _parse_line(ident: str, line: str, start: int, fields: dict) -> None:
    head, blocks = _split_blocks(line, start)
    try:
        values, used = _HANDLERS[ident](head, blocks)
    except IndexError:
        raise _Bad("line ends early: fewer blocks than its counts need", ("end",)) from None
    k = blocks.first_nonblank(used)
    if k is not None:
        raise _Bad("more blocks than its counts say", ("block", k, None))
    fields.update(values)


def _careful_line(text: str, fields: dict, seen: set, unknown: list):
    """Parse one line (str, ends stripped) the careful way: (known identifier?, problem|None),
    problem = (1-based column, reason)."""
    lead = 0
    if text[0] in " \t\f\v":
        stripped = text.lstrip()
        lead, text = len(text) - len(stripped), stripped
    sp = text.find(" ")
    ident = text if sp < 0 else text[:sp]
    known = ident in _HANDLERS
    if not text.isascii():
        col = next(i for i, c in enumerate(text) if ord(c) > 127)
        return known, (col + 1 + lead, f"non-ASCII byte 0x{ord(text[col]):02x}")
    if "_" in text:
        return known, (text.index("_") + 1 + lead, "'_' is not allowed in DTrack output")
    if not known:
        if _IDENT.match(ident):
            unknown.append(text)
            return False, None
        return False, (1 + lead, f"line does not start with an identifier: {text[:20]!r}")
    key = ident.encode()  # ``seen`` holds identifiers as bytes
    if key in seen:
        return True, (1 + lead, f"{ident}: second '{ident}' line in one datagram")
    seen.add(key)
    try:
        _parse_line(ident, text, len(ident), fields)
    except _Bad as bad:
        return True, (_column(text, len(ident), bad.where) + lead, f"{ident}: {bad.reason}")
    return True, None


# ---- datagram level --------------------------------------------------------------------

def _error_frame(reason: str) -> Frame:
    return Frame(errors=(ParseError(1, 1, reason),))


def parse(datagram: bytes, fast: FastPath | None = None) -> Frame:
    """Decode one DTrack datagram. Never raises; bad lines become ``Frame.errors``.

    ``fast``: the fast path (and its caches) to try first; default one per process.
    """
    try:
        if type(datagram) is not bytes:
            datagram = bytes(datagram)
        return (fast or _FAST).read(datagram) or parse_careful(datagram)
    except Exception as exc:  # noqa: BLE001 - the guarantee is "never raises"; tests check this is unused
        return _error_frame(f"internal parser error ({type(exc).__name__}: {exc})")


#: The process's fast path; its caches are bounded (see :class:`~.fastpath.FastPath`).
_FAST = FastPath()


def parse_careful(data: bytes) -> Frame:
    """:func:`parse` without the fast path: every line through the careful reader (the
    reference the fast path is tested against)."""
    nul = data.find(b"\0")
    if nul >= 0:
        data = data[:nul]
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    fields: dict = {}
    seen: set = set()
    unknown: list[str] = []
    errors: list[ParseError] = []
    n_errors = 0
    known = False
    number = 0
    lines = 0
    for line in data.split(b"\n"):
        number += 1
        if not line:
            continue
        if line[-1] in b" \t":
            line = line.rstrip()
            if not line:
                continue
        lines += 1
        if lines > MAX_LINES:
            n_errors += 1
            if n_errors <= MAX_ERRORS:
                errors.append(ParseError(number, 1, f"more than {MAX_LINES} lines: the rest of "
                                                    "the datagram is not read"))
            break
        sp = line.find(b" ")
        if sp > 0 and line[:sp] in seen and line.isascii() and b"_" not in line:
            # a repeated identifier (cheap, so a datagram of repeats stays cheap)
            n_errors += 1
            known = True
            if n_errors <= MAX_ERRORS:
                ident = line[:sp].decode()
                errors.append(ParseError(number, 1, f"{ident}: second '{ident}' line in one datagram"))
            continue
        is_known, problem = _careful_line(line.decode("latin-1"), fields, seen, unknown)
        known = known or is_known
        if problem is not None:
            n_errors += 1
            if n_errors <= MAX_ERRORS:
                errors.append(ParseError(number, problem[0], problem[1]))
    if not known:
        if not data.strip():
            return _error_frame("empty datagram")
        return _error_frame("not a DTrack datagram: no line starts with a DTrack identifier "
                            "(fr, ts, 6d, 3d, ...)")
    if n_errors > MAX_ERRORS:
        errors.append(ParseError(errors[-1].line, 1, f"{n_errors - MAX_ERRORS} further errors not listed"))
    return Frame(unknown=tuple(unknown), errors=tuple(errors), **fields)
