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
from math import isfinite
from operator import getitem as _getitem
from operator import gt as _gt

from .fastpath import FastPath
from .frame import Frame, ParseError
from .layouts import LAYOUTS, Layout
from .values import (_MAX_DIGITS, _Bad, _Blocks, _float_columns, _head, _int_at,
                     _no_blocks)
from .variable import HANDLERS as _VARIABLE_HANDLERS
from .variable import MAX_BUTTONS, MAX_JOYSTICKS  # noqa: F401 - part of this module's API

MAX_ERRORS = 100
#: Limits on per-record counts that size allocations (far above any real device).

_IDENT = re.compile(r"[0-9a-z]+\Z")
_TOKEN = re.compile(r"\S+")
#: A line's blocks from its first '[': each closed, only blanks between and after them.
_BLOCKS_WELL_FORMED = re.compile(r"(?:\[[^\[\]]*+\]\s*+)*+")
#: Non-blank lines read per datagram; the rest is one error (DTrack sends about 20 kinds).
MAX_LINES = 1024


_new = tuple.__new__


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
    one = (1,) * nb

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
            _records_in_bulk(blocks, complete, build=False)  # raises at a flaw
            _records_one_by_one(blocks, complete + 1, complete)  # raises at its flaw or its end
        out[layout.field] = _records_in_bulk(blocks, n)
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


    def _records_in_bulk(blocks, n, build=True):
        """Records 0..n-1 (the line has at least ``nb * n`` blocks) read column by column
        with whole-column conversions; at a flaw, raises :class:`_Bad` for the first flawed
        record (found by converting in chunks, then read by :func:`_records_one_by_one`).
        ``build=False``: only check them (returns None)."""
        if not n:
            return ()
        complete = n
        # the common case: every record's blocks hold as many values as the first record's
        # (the values needed, or more: extra values are ignored); each block ends with "]"
        have = [len(blocks[k]) for k in range(nb)]
        starts = _starts(have)
        per_record = sum(have) + nb
        toks = blocks.text.replace("]", " ] ").replace("[", " ").split()
        if len(toks) > n * per_record:  # more blocks than records (an error, read later)
            toks = toks[:n * per_record]
            closes = toks.count("]")
        else:  # every "]" of the line is a token of its own
            closes = blocks.text.count("]")
        if all(map(_gt, map(int.__add__, have, one), sizes)) and \
                len(toks) == n * per_record and closes == n * nb and \
                all(toks[at + h::per_record].count("]") == n for at, h in zip(starts, have)):
            columns = [toks[at + c::per_record] for at, size in zip(starts, sizes)
                       for c in range(size)]
        else:  # blocks of varying sizes, or too few values
            lists = blocks.token_lists()[:nb * n]  # each ends with its "]"
            if not all(map(_gt, map(len, lists), need * n)):
                short = next(k for k, (have, size) in enumerate(zip(map(len, lists), need * n))
                             if have <= size)
                complete = short // nb  # records before it are complete
                lists = lists[:nb * complete]
            flat = list(chain.from_iterable(map(_getitem, lists, cuts * complete)))
            columns = [flat[c::stride] for c in range(stride)]
        bad = complete  # the first record with a bad value
        for c, is_int in enumerate(is_int_column):
            col = columns[c]
            ok = _int_column(col) if is_int else _float_column(col)
            if ok is None:
                bad = min(bad, _first_bad(col, is_int, bad))
            columns[c] = ok
        if bad < n:
            _records_one_by_one(blocks, bad + 1, bad)  # raises at the flaw in record ``bad``
            return _records_one_by_one(blocks, n)  # not reached: the record has a flaw
        if not build:
            return None
        parts = [columns[f] if f.__class__ is int else zip(*columns[f[0]:f[1]]) for f in fields]
        return tuple(map(_new, repeat(layout.record, n), zip(*parts)))

    return handler


def _starts(sizes):
    """Where each block's values start among a record's tokens (each block ends with "]")."""
    out, at = [], 0
    for size in sizes:
        out.append(at)
        at += size + 1
    return out


def _int_column(col: list):
    """The integers of ``col`` as :func:`_int_at` reads them, or None at any flaw."""
    try:
        return list(map(_small_int, col))  # ids: usually plain and small
    except KeyError:
        pass
    if max(map(len, col)) > _MAX_DIGITS:
        return None
    try:
        vals = list(map(int, col))
    except ValueError:
        return None
    return vals if min(vals) >= 0 else None


def _float_column(col: list):
    """The finite floats of ``col``, or None at any flaw."""
    try:
        vals = list(map(float, col))
    except ValueError:
        return None
    total = sum(vals)
    if total - total != 0.0 and not all(map(isfinite, vals)):
        return None
    return vals


def _first_bad(col: list, is_int: bool, limit: int) -> int:
    """Index of the first flawed token of ``col`` below ``limit`` (else ``limit``): converts
    chunks in bulk, then one chunk token by token."""
    check = _int_column if is_int else _float_column
    for lo in range(0, limit, _CHUNK):
        chunk = col[lo:min(lo + _CHUNK, limit)]
        if check(chunk) is None:
            return lo + next(k for k, tok in enumerate(chunk) if check([tok]) is None)
    return limit


_CHUNK = 64
_small_int = {str(i): i for i in range(4096)}.__getitem__


# ---- the value-dependent lines: hand-written handlers -------------------------------------


_HANDLERS = {ident: _layout_handler(layout) for ident, layout in LAYOUTS.items()}
_HANDLERS.update(_VARIABLE_HANDLERS)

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
