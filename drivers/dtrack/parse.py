"""Parser: one DTrack ASCII datagram (bytes) -> :class:`~vrfighter.drivers.dtrack.frame.Frame`.

Pure and total: :func:`parse` never raises, and its work is linear in the datagram's size
(counts are checked against the blocks present before anything is built). What it accepts:

- lines ended by any run of CR and LF (DTrack2 CR LF, bare LF, DTrack1's ``] \\r\\n``); the
  datagram ends at the first NUL; blank lines and trailing blanks are ignored;
- blocks located by their brackets, so ``][``, ``] [`` and any blanks between blocks are equal;
  empty ``[]`` blocks after a line's last record are ignored; extra values at the end of a block
  are ignored (as ART's SDK does);
- numbers as Python's ``float``/``int`` read them in the C locale (``.`` is the decimal point,
  never the user's locale), ASCII only; NaN, infinities, out-of-range numbers and ``_`` digit
  separators are rejected.

What it reports: each bad line as a :class:`~vrfighter.drivers.dtrack.frame.ParseError` with the 1-based
line, the 1-based column of the offending text and a reason starting with the line's identifier;
the rest of the frame is kept. Unknown identifiers (lowercase letters and digits, e.g. ``6dcov``)
are kept verbatim in ``Frame.unknown``. A datagram in which no line has a known identifier is
"not DTrack": its frame holds one error and nothing else. At most :data:`MAX_ERRORS` errors are
listed; the last one then says how many were left out.
"""

from __future__ import annotations

import re
from operator import itemgetter

from .frame import (Body, CameraStatus, Finger, Flystick, FlystickV1, Frame, Hand, Human,
                    InertialBody, Joint, Marker, ParseError, Reference, SystemStatus, Tool, ToolV1,
                    Ts2, buttons_from_bits)

MAX_ERRORS = 100
#: Limits on per-record counts that size allocations (far above any real device).
MAX_BUTTONS = 256
MAX_JOYSTICKS = 64

_MAX_DIGITS = 18  # DTrack's integers are 32-bit; longer digit strings are rejected, not converted
_IDENT = re.compile(r"[0-9a-z]+\Z")
_TOKEN = re.compile(r"\S+")


class _Bad(Exception):
    """A malformed line. ``where`` locates it for :func:`_column`: ("head", token index) |
    ("block", block index, token index or None) | ("after", block index) | ("col", 0-based
    column) | ("end",)."""

    def __init__(self, reason: str, where: tuple):
        super().__init__(reason)
        self.reason = reason
        self.where = where


# ---- number readers (the hot path: bulk conversion, diagnosis only on failure) -------------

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


def _no_blocks(blocks: list) -> None:
    if blocks:
        raise _Bad("unexpected block", ("block", 0, None))


# ---- one handler per line type: (head tokens, blocks) -> (field values, blocks used) --------

def _p_fr(head, blocks):
    _no_blocks(blocks)
    return {"fr": _head(head, 1, ("frame counter",))[0]}, 0


def _p_ts(head, blocks):
    _no_blocks(blocks)
    if len(head) != 1:
        _head(head, 1, ("time stamp",))  # raises the right message
    try:
        v = float(head[0])
    except ValueError:
        raise _Bad(f"not a number: {head[0][:20]!r}", ("head", 0)) from None
    if v - v != 0.0:
        raise _Bad(f"not a finite number: {head[0][:20]!r}", ("head", 0))
    return {"ts": v}, 0


def _p_ts2(head, blocks):
    _no_blocks(blocks)
    s, us, lat = _head(head, 3, ("seconds", "microseconds", "latency"))
    return {"ts2": Ts2(s, us, lat)}, 0


def _p_6dcal(head, blocks):
    _no_blocks(blocks)
    return {"bodies_calibrated": _head(head, 1, ("number of calibrated bodies",))[0]}, 0


def _p_glcal(head, blocks):
    _no_blocks(blocks)
    return {"hands_calibrated": _head(head, 1, ("number of calibrated hands",))[0]}, 0


def _p_6d(head, blocks):
    (n,) = _head(head, 1, ("number of bodies",))
    out = []
    for i in range(n):
        k = 3 * i
        ident, qu = _id_and_float(blocks, k, "id")
        p = _floats(blocks, k + 1, 6)
        out.append(Body(ident, qu, p[:3], p[3:], _floats(blocks, k + 2, 9)))
    return {"bodies": tuple(out)}, 3 * n


def _p_6di(head, blocks):
    (n,) = _head(head, 1, ("number of bodies",))
    out = []
    for i in range(n):
        k = 3 * i
        ident, state = _ints(blocks, k, 2, ("id", "state"))
        drift = _floats(blocks, k, 3)[2]
        out.append(InertialBody(ident, state, drift, _floats(blocks, k + 1, 3), _floats(blocks, k + 2, 9)))
    return {"inertial_bodies": tuple(out)}, 3 * n


def _p_3d(head, blocks):
    (n,) = _head(head, 1, ("number of markers",))
    out = []
    for i in range(n):
        k = 2 * i
        ident, qu = _id_and_float(blocks, k, "id")
        out.append(Marker(ident, qu, _floats(blocks, k + 1, 3)))
    return {"markers": tuple(out)}, 2 * n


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


def _p_6df(head, blocks):
    (n,) = _head(head, 1, ("number of Flysticks",))
    out = []
    for i in range(n):
        k = 3 * i
        ident, qu = _id_and_float(blocks, k, "id")
        if len(blocks[k]) < 3:
            raise _Bad(f"block has {len(blocks[k])} values, 3 needed", ("block", k, len(blocks[k])))
        bits = _int_at(blocks[k][2], ("block", k, 2), "button bits")
        p = _floats(blocks, k + 1, 6)
        out.append(FlystickV1(ident, qu, bits, p[:3], p[3:], _floats(blocks, k + 2, 9)))
    return {"flysticks_v1": tuple(out)}, 3 * n


def _p_6dmt2(head, blocks):
    ncal, n = _head(head, 2, ("number of calibrated tools", "number of tools"))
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


def _p_6dmt(head, blocks):
    (n,) = _head(head, 1, ("number of tools",))
    out = []
    for i in range(n):
        k = 3 * i
        ident, qu = _id_and_float(blocks, k, "id")
        if len(blocks[k]) < 3:
            raise _Bad(f"block has {len(blocks[k])} values, 3 needed", ("block", k, len(blocks[k])))
        bits = _int_at(blocks[k][2], ("block", k, 2), "button bits")
        out.append(ToolV1(ident, qu, bits, _floats(blocks, k + 1, 3), _floats(blocks, k + 2, 9)))
    return {"tools_v1": tuple(out)}, 3 * n


def _p_6dmtr(head, blocks):
    ndef, n = _head(head, 2, ("number of defined references", "number of references"))
    out = []
    for i in range(n):
        k = 3 * i
        ident, qu = _id_and_float(blocks, k, "id")
        out.append(Reference(ident, qu, _floats(blocks, k + 1, 3), _floats(blocks, k + 2, 9)))
    return {"references_defined": ndef, "references": tuple(out)}, 3 * n


def _p_gl(head, blocks):
    (n,) = _head(head, 1, ("number of hands",))
    out = []
    k = 0
    for _ in range(n):
        toks = blocks[k]
        if len(toks) < 4:
            raise _Bad(f"block has {len(toks)} values, 4 needed", ("block", k, len(toks)))
        ident = _int_at(toks[0], ("block", k, 0), "id")
        right = _int_at(toks[2], ("block", k, 2), "left/right")
        nf = _int_at(toks[3], ("block", k, 3), "number of fingers")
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
    out = []
    k = 0
    for _ in range(n):
        ident, nj = _ints(blocks, k, 2, ("id", "number of joints"))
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


_HANDLERS = {
    "fr": _p_fr, "ts": _p_ts, "ts2": _p_ts2, "6dcal": _p_6dcal, "6d": _p_6d, "6di": _p_6di,
    "3d": _p_3d, "6df2": _p_6df2, "6df": _p_6df, "6dmt2": _p_6dmt2, "6dmt": _p_6dmt,
    "6dmtr": _p_6dmtr, "glcal": _p_glcal, "gl": _p_gl, "6dj": _p_6dj, "st": _p_st,
}

#: The identifiers :func:`parse` decodes.
KNOWN_IDENTIFIERS = tuple(_HANDLERS)


# ---- line and datagram level --------------------------------------------------------------

def _split_blocks(line: str, start: int) -> tuple[list, list]:
    """Header tokens after ``start`` and the blocks of ``line`` (each a list of tokens)."""
    parts = line.split("[")
    head_text = parts[0][start:]
    if "]" in head_text:
        raise _Bad("']' without '['", ("col", start + head_text.index("]")))
    head = head_text.split()
    blocks = []
    for k in range(1, len(parts)):
        p = parts[k]
        close = p.find("]")
        if close < 0:
            raise _Bad("block not closed: missing ']'", ("block", k - 1, None))
        if close + 1 < len(p) and not p[close + 1:].isspace():
            raise _Bad(f"unexpected text {p[close + 1:close + 21]!r} after ']'",
                       ("after", k - 1))
        blocks.append(p[:close].split())
    return head, blocks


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
    for k in range(used, len(blocks)):
        if blocks[k]:
            raise _Bad("more blocks than its counts say", ("block", k, None))
    fields.update(values)


# ---- the fast path: canonical lines of the common fixed-layout types, read in bulk ----------
#
# A line qualifies when its blocks have exactly the expected number of values with single
# spaces, written ``][`` or ``] [``. The check is on the line's skeleton (the line with every
# byte except blanks and brackets deleted), which fixes where every value sits; any other line
# (and every bad one) goes through the careful path above, which tolerates and diagnoses.

_SKELETON_DELETE = bytes(b for b in range(256) if b not in b" []\t\n\r\x0b\x0c")
_BRACKETS_TO_BLANKS = bytes.maketrans(b"[]", b"  ")
_tuple_new = tuple.__new__


def _skeleton(sizes: tuple) -> bytes:
    return b"".join(b"[" + b" " * (n - 1) + b"]" for n in sizes)


def _bulk(rest: bytes, nhead: int, skel: bytes, stride: int, int_offsets: tuple):
    """(header counts, int columns, floats) of a canonical line body, or None to go careful."""
    parts = rest.split(b" ", nhead)
    if len(parts) < nhead:
        return None
    heads = []
    for h in parts[:nhead]:
        if not h.isdigit() or len(h) > _MAX_DIGITS:
            return None
        heads.append(int(h))
    n = heads[-1]
    body = parts[nhead] if len(parts) > nhead else b""
    if n == 0:
        return (heads, None, None) if not body else None
    sk = body.translate(None, _SKELETON_DELETE)
    width = len(skel)
    if len(sk) == n * width:
        if sk != skel * n:
            return None
    elif len(sk) == n * (width + 1) - 1:
        if sk != b" ".join([skel] * n):
            return None
    else:
        return None
    # the skeleton hides text outside the blocks (``[1 ]7[...``): the body must start with '[',
    # end with ']', and every boundary between blocks must be exactly ``][`` or ``] [``
    if body[0] != 91 or body[-1] != 93 or \
            body.count(b"][") + body.count(b"] [") != n * skel.count(b"[") - 1:
        return None
    toks = body.translate(_BRACKETS_TO_BLANKS).split()
    if len(toks) != stride * n:
        return None
    try:
        f = list(map(float, toks))
    except ValueError:
        return None
    total = sum(f)
    if total - total != 0.0:
        return None
    columns = []
    for off in int_offsets:
        col = toks[off::stride]
        digits = b"".join(col)
        if not digits.isdigit():
            return None
        if len(digits) > 4 * len(col) and max(map(len, col)) > 15:
            return None  # beyond what a float holds exactly: let the careful path decide
        columns.append(list(map(int, f[off::stride])))
    return heads, columns, f


_SK_6D, _SK_3D = _skeleton((2, 6, 9)), _skeleton((2, 3))
_SK_6DI, _SK_6DF, _SK_6DMT = _skeleton((3, 3, 9)), _skeleton((3, 6, 9)), _skeleton((3, 3, 9))
_SK_6DMTR = _skeleton((2, 3, 9))


def _fast_6d(rest):
    r = _bulk(rest, 1, _SK_6D, 17, (0,))
    if r is None:
        return None
    _, cols, f = r
    if cols is None:
        return {"bodies": ()}
    return {"bodies": tuple([_tuple_new(Body, (ident, f[j + 1], (f[j + 2], f[j + 3], f[j + 4]),
                                               (f[j + 5], f[j + 6], f[j + 7]), tuple(f[j + 8:j + 17])))
                             for ident, j in zip(cols[0], range(0, len(f), 17))])}


def _fast_3d(rest):
    r = _bulk(rest, 1, _SK_3D, 5, (0,))
    if r is None:
        return None
    _, cols, f = r
    if cols is None:
        return {"markers": ()}
    return {"markers": tuple([_tuple_new(Marker, (ident, f[j + 1], (f[j + 2], f[j + 3], f[j + 4])))
                              for ident, j in zip(cols[0], range(0, len(f), 5))])}


def _fast_6di(rest):
    r = _bulk(rest, 1, _SK_6DI, 15, (0, 1))
    if r is None:
        return None
    _, cols, f = r
    if cols is None:
        return {"inertial_bodies": ()}
    return {"inertial_bodies": tuple([
        _tuple_new(InertialBody, (ident, state, f[j + 2], (f[j + 3], f[j + 4], f[j + 5]),
                                  tuple(f[j + 6:j + 15])))
        for ident, state, j in zip(cols[0], cols[1], range(0, len(f), 15))])}


def _fast_6df(rest):
    r = _bulk(rest, 1, _SK_6DF, 18, (0, 2))
    if r is None:
        return None
    _, cols, f = r
    if cols is None:
        return {"flysticks_v1": ()}
    return {"flysticks_v1": tuple([
        _tuple_new(FlystickV1, (ident, f[j + 1], bits, (f[j + 3], f[j + 4], f[j + 5]),
                                (f[j + 6], f[j + 7], f[j + 8]), tuple(f[j + 9:j + 18])))
        for ident, bits, j in zip(cols[0], cols[1], range(0, len(f), 18))])}


def _fast_6dmt(rest):
    r = _bulk(rest, 1, _SK_6DMT, 15, (0, 2))
    if r is None:
        return None
    _, cols, f = r
    if cols is None:
        return {"tools_v1": ()}
    return {"tools_v1": tuple([
        _tuple_new(ToolV1, (ident, f[j + 1], bits, (f[j + 3], f[j + 4], f[j + 5]), tuple(f[j + 6:j + 15])))
        for ident, bits, j in zip(cols[0], cols[1], range(0, len(f), 15))])}


def _fast_6dmtr(rest):
    r = _bulk(rest, 2, _SK_6DMTR, 14, (0,))
    if r is None:
        return None
    heads, cols, f = r
    if cols is None:
        return {"references_defined": heads[0], "references": ()}
    return {"references_defined": heads[0], "references": tuple([
        _tuple_new(Reference, (ident, f[j + 1], (f[j + 2], f[j + 3], f[j + 4]), tuple(f[j + 5:j + 14])))
        for ident, j in zip(cols[0], range(0, len(f), 14))])}


def _fast_count(key):
    def fast(rest):
        return {key: int(rest)} if rest.isdigit() and len(rest) <= _MAX_DIGITS else None
    return fast


def _fast_ts(rest):
    try:
        v = float(rest)
    except ValueError:
        return None
    return {"ts": v} if v - v == 0.0 and b" " not in rest else None


def _fast_ts2(rest):
    parts = rest.split(b" ")
    if len(parts) != 3 or not all(map(bytes.isdigit, parts)) or len(rest) > 3 * _MAX_DIGITS:
        return None
    return {"ts2": _tuple_new(Ts2, tuple(map(int, parts)))}


_FAST = {
    b"fr": _fast_count("fr"), b"ts": _fast_ts, b"ts2": _fast_ts2,
    b"6dcal": _fast_count("bodies_calibrated"), b"glcal": _fast_count("hands_calibrated"),
    b"6d": _fast_6d, b"3d": _fast_3d, b"6di": _fast_6di, b"6df": _fast_6df, b"6dmt": _fast_6dmt,
    b"6dmtr": _fast_6dmtr,
}


# ---- the whole-datagram fast path: a canonical datagram of common line types, read at once --
#
# A datagram qualifies when every line is one of the fixed-layout types in :data:`_WHOLE`, no
# identifier repeats, and it is canonical: single spaces, no blank lines, blocks written ``][``
# or ``] [`` holding exactly the values the type needs, each count written plainly, and at most
# DTrack1's one blank before a line end. Anything else (including every bad datagram) returns
# None and is read line by line (the per-line fast path above, else the careful parser); the
# results are the same (a test compares all three ways).
#
# How: the skeleton (the datagram with its ASCII token characters deleted: blanks, brackets,
# CR, LF and any odd byte remain) is the cache key of a layout. Cutting the datagram at every
# blank, bracket, CR and LF (one translate, one split) gives one piece per gap of the skeleton,
# and a canonical skeleton says which gaps hold a value and which are empty. Exactly those
# must be empty (a value where a gap must be empty, e.g. ``[1 ]7[``, leaves a value gap empty,
# which no reader accepts). The layout then gives the index of every value. Per layout and
# set of identifiers (a "program") there is a reader: at first getters and loops, and once the
# program has read a few datagrams, generated code: one function, every piece index a
# constant, that checks the identifiers, counts and empty pieces in one tuple comparison,
# converts each value into a local and builds the Frame in one expression. The reader that
# last served a skeleton is remembered (:data:`_readers`), so a datagram like the previous
# one costs two translates, one split and that one call; when the reader declines (other
# identifiers, a bad value) the datagram is looked at again from its layout.

_TO_CUT = bytes.maketrans(b" []\r\n", b"]]]]]")
#: The ASCII token characters. '_' (rejected by the protocol) is not one: it stays in the
#: skeleton, as do NUL, control bytes and non-ASCII bytes, so no layout is found for them.
_WHOLE_DELETE = bytes(b for b in range(0x21, 0x7F) if b not in b"[]_")
_SMALL_INTS = {str(i).encode(): i for i in range(4096)}
_FRAME_FIELDS = Frame._fields
_FRAME_TEMPLATE = [None] * len(_FRAME_FIELDS)
_FRAME_TEMPLATE[_FRAME_FIELDS.index("unknown")] = ()
_FRAME_TEMPLATE[_FRAME_FIELDS.index("errors")] = ()
_MAX_LAYOUTS = 256
_MAX_CACHED_SKELETON = 4096
_MAX_PROGRAMS = 16
_layouts: dict = {}
_readers: dict = {}  # skeleton -> the reader of the program that last read it
_TRAILING_BLANK = object()  # the "layout" of a skeleton with DTrack1's "] " line ends


def _b_6d(fl, iv, fo, io, n):  # per record: [id] ints; qu, 3 pos, 3 euler, 9 rot floats
    if n == 1:
        return (_tuple_new(Body, (iv[io], fl[fo], fl[fo + 1:fo + 4], fl[fo + 4:fo + 7], fl[fo + 7:fo + 16])),)
    return tuple([_tuple_new(Body, (ident, fl[j], fl[j + 1:j + 4], fl[j + 4:j + 7], fl[j + 7:j + 16]))
                  for ident, j in zip(iv[io:io + n], range(fo, fo + 16 * n, 16))])


def _b_3d(fl, iv, fo, io, n):  # [id]; qu, 3 pos
    out = []
    j = fo
    for ident in iv[io:io + n]:
        out.append(_tuple_new(Marker, (ident, fl[j], fl[j + 1:j + 4])))
        j += 4
    return tuple(out)


def _b_6di(fl, iv, fo, io, n):  # [id, state]; drift, 3 pos, 9 rot
    return tuple([_tuple_new(InertialBody, (iv[i], iv[i + 1], fl[j], fl[j + 1:j + 4], fl[j + 4:j + 13]))
                  for i, j in zip(range(io, io + 2 * n, 2), range(fo, fo + 13 * n, 13))])


def _b_6df(fl, iv, fo, io, n):  # [id, bits]; qu, 3 pos, 3 euler, 9 rot
    return tuple([_tuple_new(FlystickV1, (iv[i], fl[j], iv[i + 1], fl[j + 1:j + 4], fl[j + 4:j + 7],
                                          fl[j + 7:j + 16]))
                  for i, j in zip(range(io, io + 2 * n, 2), range(fo, fo + 16 * n, 16))])


def _b_6dmt(fl, iv, fo, io, n):  # [id, bits]; qu, 3 pos, 9 rot
    return tuple([_tuple_new(ToolV1, (iv[i], fl[j], iv[i + 1], fl[j + 1:j + 4], fl[j + 4:j + 13]))
                  for i, j in zip(range(io, io + 2 * n, 2), range(fo, fo + 13 * n, 13))])


def _b_6dmtr(fl, iv, fo, io, n):  # [id]; qu, 3 pos, 9 rot
    return tuple([_tuple_new(Reference, (ident, fl[j], fl[j + 1:j + 4], fl[j + 4:j + 13]))
                  for ident, j in zip(iv[io:io + n], range(fo, fo + 13 * n, 13))])


#: ident -> (header values: "i" integer, "f" float, "n" the record count; the blocks of one
#: record; the integer columns of a record (the rest are floats); the Frame field of each
#: header integer/float in order; the Frame field and builder of the records)
_WHOLE = {
    b"fr": ("i", (), (), ("fr",), None),
    b"ts": ("f", (), (), ("ts",), None),
    b"ts2": ("iii", (), (), (), None),  # built as Ts2, see _program
    b"6dcal": ("i", (), (), ("bodies_calibrated",), None),
    b"glcal": ("i", (), (), ("hands_calibrated",), None),
    b"6d": ("n", (2, 6, 9), (0,), (), ("bodies", _b_6d)),
    b"3d": ("n", (2, 3), (0,), (), ("markers", _b_3d)),
    b"6di": ("n", (3, 3, 9), (0, 1), (), ("inertial_bodies", _b_6di)),
    b"6df": ("n", (3, 6, 9), (0, 2), (), ("flysticks_v1", _b_6df)),
    b"6dmt": ("n", (3, 3, 9), (0, 2), (), ("tools_v1", _b_6dmt)),
    b"6dmtr": ("in", (2, 3, 9), (0,), ("references_defined",), ("references", _b_6dmtr)),
}


def _getter(positions: list):
    """A callable: list -> tuple of the items at ``positions``."""
    if len(positions) >= 2:
        return itemgetter(*positions)
    if positions:
        i = positions[0]
        return lambda items: (items[i],)
    return lambda items: ()


class _Layout:
    """What a canonical skeleton fixes: per line (index of its first value, number of header
    values, block sizes), values counted from 0 over the datagram; ``pos[k]``: the piece
    holding value k; ``empty``: the pieces that must be empty; ``programs``: identifiers ->
    reader (see :func:`_program`)."""

    __slots__ = ("lines", "pos", "empty", "idents", "programs")

    def __init__(self, lines, pos, empty):
        self.lines, self.pos, self.empty = lines, pos, empty
        self.idents = _getter([pos[line[0]] for line in lines])
        self.programs: dict = {}


def _layout(sk: bytes):
    """The :class:`_Layout` of a canonical skeleton, :data:`_TRAILING_BLANK`, or None."""
    if (b"] \r" in sk or b"] \n" in sk or sk[-2:] == b"] ") and b"]  " not in sk:
        return _TRAILING_BLANK
    lines = []
    tok = 0
    for ls in sk.splitlines():
        if not ls:  # a blank line, or a line of one token
            return None
        i = ls.find(b"[")
        head = ls if i < 0 else ls[:i]
        if head.count(b" ") != len(head):  # tabs, form feeds, odd bytes ...
            return None
        if i < 0:
            lines.append((tok, len(head), ()))
            tok += 1 + len(head)
            continue
        if i == 0 or ls[-1] != 93:
            return None
        sizes = []
        for piece in ls[i + 1:-1].replace(b"] [", b"][").split(b"]["):
            if piece.count(b" ") != len(piece):
                return None
            sizes.append(len(piece) + 1)
        lines.append((tok, len(head) - 1, tuple(sizes)))
        tok += len(head) + sum(sizes)
    if not lines:
        return None
    # which gaps of the (now known canonical) skeleton hold a value: the one after a line start,
    # after '[' and after a blank that is not followed by '['
    pos = []
    prev = 10
    for g, nxt in enumerate(sk + b"\n"):
        if prev == 91 or (prev == 32 and nxt != 91) or (prev in (10, 13) and nxt not in (10, 13)):
            if g == len(sk) and prev in (10, 13):
                break
            pos.append(g)
        prev = nxt
    if len(pos) != tok:
        return None  # cannot happen for a canonical skeleton
    taken = set(pos)
    return _Layout(tuple(lines), pos, [g for g in range(len(sk) + 1) if g not in taken])


def _program(layout: _Layout, idents: tuple, sk: bytes):
    """How to read a datagram of ``layout`` (skeleton ``sk``) with these identifiers: a reader,
    pieces -> Frame, or None when the pieces do not qualify (wrong identifiers or counts, a
    value where none may be, a bad number ...); or None when the layout is not supported."""
    spec = _program_spec(layout, idents)
    if spec is None:
        return None
    looping = _looping_reader(*spec)
    if sum(step[4] for step in spec[-1]) > _MAX_GENERATED_RECORDS:
        return looping
    reads = [0]

    def read(p):  # the looping reader until the program has proved common, then generated code
        frame = looping(p)
        if frame is not None:
            reads[0] += 1
            if reads[0] == _GENERATE_AFTER:
                fast = _generated_reader(*spec)
                if layout.programs.get(idents) is read:
                    layout.programs[idents] = fast
                if _readers.get(sk) is read:
                    _readers[sk] = fast
        return frame
    return read


def _program_spec(layout: _Layout, idents: tuple):
    """What both readers of a program are made from (see :func:`_generated_reader`), or None
    when the layout with these identifiers is not supported."""
    if len(set(idents)) != len(idents):
        return None
    pos = layout.pos
    floats, hints, rints, counts, expected = [], [], [], [], []
    int_fields, float_fields, ts2_fields, record_steps = [], [], [], []
    for (tok, nhead, sizes), ident in zip(layout.lines, idents):
        spec = _WHOLE.get(ident)
        if spec is None:
            return None
        kinds, record, int_cols, head_fields, records = spec
        if nhead != len(kinds):
            return None
        n = 0
        if record:
            n, rem = divmod(len(sizes), len(record))
            if rem or sizes != record * n:
                return None
        elif sizes:
            return None
        if ident == b"ts2":
            ts2_fields.append((_FRAME_FIELDS.index("ts2"), len(hints)))
        names = iter(head_fields)
        for k, kind in enumerate(kinds):
            p = pos[tok + 1 + k]
            if kind == "n":
                counts.append(p)
                expected.append(str(n).encode())
            elif kind == "i":
                if ident != b"ts2":
                    int_fields.append((_FRAME_FIELDS.index(next(names)), len(hints)))
                hints.append(p)
            else:
                float_fields.append((_FRAME_FIELDS.index(next(names)), len(floats)))
                floats.append(p)
        if records:
            record_steps.append([_FRAME_FIELDS.index(records[0]), records[1], len(floats), len(rints), n])
            stride = sum(record)
            first = tok + 1 + nhead
            for r in range(n):
                for c in range(stride):
                    (rints if c in int_cols else floats).append(pos[first + r * stride + c])
    # one look checks the identifiers, the counts and the pieces that must be empty
    fixed = [pos[line[0]] for line in layout.lines] + counts + layout.empty
    want = tuple(idents) + tuple(expected) + (b"",) * len(layout.empty)
    return (fixed, want, hints, rints, floats, int_fields, float_fields, ts2_fields,
            tuple(map(tuple, record_steps)))


#: builder -> (record type, its values: ("i", integer offset) | ("f", float offset) |
#: ("s", first, end) float slice, integers per record, floats per record)
_SHAPES = {
    _b_6d: (Body, (("i", 0), ("f", 0), ("s", 1, 4), ("s", 4, 7), ("s", 7, 16)), 1, 16),
    _b_3d: (Marker, (("i", 0), ("f", 0), ("s", 1, 4)), 1, 4),
    _b_6di: (InertialBody, (("i", 0), ("i", 1), ("f", 0), ("s", 1, 4), ("s", 4, 13)), 2, 13),
    _b_6df: (FlystickV1, (("i", 0), ("f", 0), ("i", 1), ("s", 1, 4), ("s", 4, 7), ("s", 7, 16)), 2, 16),
    _b_6dmt: (ToolV1, (("i", 0), ("f", 0), ("i", 1), ("s", 1, 4), ("s", 4, 13)), 2, 13),
    _b_6dmtr: (Reference, (("i", 0), ("f", 0), ("s", 1, 4), ("s", 4, 13)), 1, 13),
}
_MAX_GENERATED_RECORDS = 64
#: A program's reader is generated code only after this many datagrams read the looping way:
#: generating takes about 1 ms per 40 values on the bench machine (once per program), which
#: layouts seen once or twice (a marker count that comes and goes) are spared.
_GENERATE_AFTER = 3


def _generated_reader(fixed, want, hints, rints, floats, int_fields, float_fields, ts2_fields,
                      record_steps):
    """The reader of one program as generated code: every piece index a constant, the checks
    in a row, every value in a local, the Frame built in one tuple display (no loops, no calls
    but the conversions and the records'). ``fixed``: the pieces that must equal ``want`` (the
    identifiers, the counts, the empty pieces); ``hints``, ``rints``, ``floats``: the pieces of
    the header integers, the record integers and the floats; ``int_fields``, ``float_fields``,
    ``ts2_fields``: (Frame field index, first value); ``record_steps``: (Frame field index,
    record builder, first float, first record integer, number of records)."""
    names = {"_new": _tuple_new, "_Frame": Frame, "_Ts2": Ts2, "_want": want, "_float": float,
             "_S": _SMALL_INTS, "_plain_ints": _plain_ints}
    src = ["def read(p):",
           "    if (" + "".join(f"p[{i}], " for i in fixed) + ") != _want:",
           "        return None"]
    for k, i in enumerate(hints):  # frame counters, calibrated counts: plain decimals
        src += [f"    i{k} = p[{i}]",
                f"    if not i{k}.isdigit() or len(i{k}) > {_MAX_DIGITS}:",
                "        return None",
                f"    i{k} = int(i{k})"]
    if floats:  # a NaN or infinity (or an overflowing sum) goes the careful way
        src.append("    try:")
        src += [f"        f{k} = _float(p[{i}])" for k, i in enumerate(floats)]
        src += ["    except ValueError:",
                "        return None"]
        terms = [f"f{k}" for k in range(len(floats))]  # chained adds: no tuple, no call
        chunks = ["(" + " + ".join(terms[c:c + 16]) + ")" for c in range(0, len(terms), 16)]
        src += [f"    t = {' + '.join(chunks)}",
                "    if t - t != 0.0:",
                "        return None"]
    if rints:  # ids and the like: usually small
        targets = "".join(f"r{k}, " for k in range(len(rints)))
        src += ["    try:",
                f"        {targets}= " + "".join(f"_S[p[{i}]], " for i in rints),
                "    except KeyError:",
                "        r = _plain_ints((" + "".join(f"p[{i}], " for i in rints) + "))",
                "        if r is None:",
                "            return None",
                f"        {targets}= r"]
    vals = [repr(v) for v in _FRAME_TEMPLATE]
    for index, i in int_fields:
        vals[index] = f"i{i}"
    for index, i in float_fields:
        vals[index] = f"f{i}"
    for index, i in ts2_fields:
        vals[index] = f"_new(_Ts2, (i{i}, i{i + 1}, i{i + 2}))"
    for index, make, fo, io, n in record_steps:
        cls, values, ni, nf = _SHAPES[make]
        names["_" + cls.__name__] = cls
        records = []
        for k in range(n):
            i, j = io + k * ni, fo + k * nf
            parts = [f"r{i + v[1]}" if v[0] == "i" else f"f{j + v[1]}" if v[0] == "f"
                     else "(" + "".join(f"f{m}, " for m in range(j + v[1], j + v[2])) + ")"
                     for v in values]
            records.append(f"_new(_{cls.__name__}, ({', '.join(parts)})), ")
        vals[index] = "(" + "".join(records) + ")"
    src.append(f"    return _new(_Frame, ({', '.join(vals)}))")
    exec("\n".join(src) + "\n", names)  # noqa: S102
    return names["read"]


def _looping_reader(fixed, want, hints, rints, floats, int_fields, float_fields, ts2_fields,
                    record_steps):
    """The reader of one program as getters and loops over the generic record builders (the
    same checks as :func:`_generated_reader`)."""
    fixed, head_ints, record_ints, get_floats = map(_getter, (fixed, hints, rints, floats))
    # here the record integers follow the header integers
    record_steps = [(i, make, fo, io + len(hints), n) for i, make, fo, io, n in record_steps]

    def read(p):
        if fixed(p) != want:
            return None
        itoks = head_ints(p)
        if not all(t.isdigit() and len(t) <= _MAX_DIGITS for t in itoks):
            return None
        iv = tuple(map(int, itoks))
        try:
            fl = tuple(map(float, get_floats(p)))
        except ValueError:
            return None
        total = sum(fl)
        if total - total != 0.0:
            return None
        itoks = record_ints(p)
        try:
            iv += tuple([_SMALL_INTS[t] for t in itoks])
        except KeyError:
            more = _plain_ints(itoks)
            if more is None:
                return None
            iv += more
        vals = _FRAME_TEMPLATE.copy()
        for index, i in int_fields:
            vals[index] = iv[i]
        for index, i in float_fields:
            vals[index] = fl[i]
        for index, i in ts2_fields:
            vals[index] = _tuple_new(Ts2, iv[i:i + 3])
        for index, make, fo, io, n in record_steps:
            vals[index] = make(fl, iv, fo, io, n)
        return _tuple_new(Frame, vals)
    return read


def _plain_ints(toks: tuple):
    """The integers of ``toks`` when all are plain non-negative decimals, else None."""
    if not toks:
        return ()
    digits = b"".join(toks)
    if not digits.isdigit() or not all(toks) or (
            len(digits) > _MAX_DIGITS and max(map(len, toks)) > _MAX_DIGITS):
        return None
    return tuple(map(int, toks))


def _lookup(sk: bytes):
    layout = _layouts.get(sk, 0)
    if layout == 0:
        layout = _layout(sk)
        if len(sk) <= _MAX_CACHED_SKELETON:
            if len(_layouts) >= _MAX_LAYOUTS:
                _layouts.clear()
                _readers.clear()
            _layouts[sk] = layout
    return layout


def _whole(d: bytes):
    """The frame of a canonical datagram (see above), or None."""
    sk = d.translate(None, _WHOLE_DELETE)
    read = _readers.get(sk)  # the reader that last served this skeleton
    if read is not None:
        frame = read(d.translate(_TO_CUT).split(b"]"))
        if frame is not None:
            return frame
    return _whole_by_layout(d, sk)


def _whole_by_layout(d: bytes, sk: bytes):
    """:func:`_whole` without the last reader: find the layout and the program (and remember
    the program's reader for this skeleton)."""
    layout = _lookup(sk)
    if layout is _TRAILING_BLANK:  # DTrack1's "] \r\n": drop that blank, then look again
        d = d.replace(b"] \r", b"]\r").replace(b"] \n", b"]\n")
        if d[-2:] == b"] ":
            d = d[:-1]
        sk = d.translate(None, _WHOLE_DELETE)
        layout = _lookup(sk)  # (its reader is remembered for this skeleton, not the first)
    if layout.__class__ is not _Layout:
        return None
    pieces = d.translate(_TO_CUT).split(b"]")
    idents = layout.idents(pieces)
    read = layout.programs.get(idents, 0)
    if read == 0:
        if len(layout.programs) >= _MAX_PROGRAMS:
            layout.programs.clear()
        read = layout.programs[idents] = _program(layout, idents, sk)
    if read is None:
        return None
    if sk in _layouts:
        _readers[sk] = read
    return read(pieces)


# ---- datagram level -----------------------------------------------------------------------
#
# Any non-ASCII byte or '_' in a datagram sends all its lines the careful way (the fast path
# relies on ASCII-only, separator-free number tokens).

def _error_frame(reason: str) -> Frame:
    return Frame(errors=(ParseError(1, 1, reason),))


def parse(datagram: bytes) -> Frame:
    """Decode one DTrack datagram. Never raises; bad lines become ``Frame.errors``."""
    try:
        if type(datagram) is not bytes:
            datagram = bytes(datagram)
        return _whole(datagram) or _parse(datagram, whole=False)
    except Exception as exc:  # noqa: BLE001 - the guarantee is "never raises"; tests check this is unused
        return _error_frame(f"internal parser error ({type(exc).__name__}: {exc})")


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
    key = ident.encode()  # ``seen`` holds identifiers as bytes, as the fast path meets them
    if key in seen:
        return True, (1 + lead, f"{ident}: second '{ident}' line in one datagram")
    seen.add(key)
    try:
        _parse_line(ident, text, len(ident), fields)
    except _Bad as bad:
        return True, (_column(text, len(ident), bad.where) + lead, f"{ident}: {bad.reason}")
    return True, None


def _parse(data: bytes, whole: bool = True, lines: bool = True) -> Frame:
    """``whole``/``lines`` switch the whole-datagram and the per-line fast paths (tests compare
    all three ways; the results must be identical)."""
    if whole and data:  # NUL bytes, non-ASCII bytes and '_' send it on (see _WHOLE_DELETE)
        frame = _whole(data)
        if frame is not None:
            return frame
    nul = data.find(b"\0")
    if nul >= 0:
        data = data[:nul]
    fast_ok = lines and data.isascii() and b"_" not in data
    if b"\r" in data:
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    fields: dict = {}
    seen: set = set()
    unknown: list[str] = []
    errors: list[ParseError] = []
    n_errors = 0
    known = False
    number = 0
    for line in data.split(b"\n"):
        number += 1
        if not line:
            continue
        if line[-1] in b" \t":
            line = line.rstrip()
            if not line:
                continue
        if fast_ok:
            sp = line.find(b" ")
            if sp > 0:
                ident = line[:sp]
                fast = _FAST.get(ident)
                if fast is not None and ident not in seen:
                    values = fast(line[sp + 1:])
                    if values is not None:
                        seen.add(ident)
                        fields.update(values)
                        known = True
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
