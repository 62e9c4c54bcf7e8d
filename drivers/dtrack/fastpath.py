"""The fast path: a canonical datagram of fixed-shape lines read in bulk, derived from
:data:`~vrfighter.drivers.dtrack.layouts.LAYOUTS` (no generated code).

:func:`read` returns the :class:`~vrfighter.drivers.dtrack.frame.Frame` of a datagram or None;
None means "read it the careful way", never "bad". Whatever it returns equals the careful
parser's frame (a property test compares them). A datagram qualifies when every line is one
of the table's types, no identifier repeats, and it is canonical: single blanks, no blank
lines, blocks written ``][`` or ``] [`` holding exactly the values the type needs, each count
written plainly, at most one blank before a line end (DTrack1), every integer one the careful
path accepts (``int``, at most 18 characters, not negative), every float finite.

How: the skeleton (the datagram with its token characters deleted: blanks, brackets, CR, LF
and any odd byte remain) fixes where every value sits, so it is the cache key of a
:class:`_Shape` (which gaps hold values, per line the header size and block sizes). Cutting the
datagram at every blank, bracket, CR and LF gives one piece per gap. Per shape and identifiers
a :class:`_Plan` holds getters (``operator.itemgetter``) for the pieces that must equal given
bytes (identifiers, counts, empty gaps: one tuple comparison), the integers and the floats
(each converted by one ``map``), then three getters and one ``map`` that build every record
and the Frame from the converted values. Reading is about thirty C-level calls, whatever the
number of lines and records: no Python loop runs per line, record or value.
"""

from __future__ import annotations

from itertools import repeat
from operator import itemgetter

from .frame import Frame
from .layouts import LAYOUTS

MAX_DIGITS = 18  # DTrack's integers are 32-bit; longer digit strings are rejected, not converted
MAX_SKELETON = 4096  # larger datagrams (hundreds of records) are read the careful way
_MAX_SHAPES = 256
_MAX_PLANS = 16

_TO_CUT = bytes.maketrans(b" []\r\n", b"]]]]]")
#: The token characters: digits, letters, '.', '+', '-'. Everything else stays in the skeleton
#: (NUL, '_', tabs, control and non-ASCII bytes, other punctuation), so no shape is found.
_DELETE = bytes(b for b in range(256)
                if chr(b).isascii() and (chr(b).isalnum() or chr(b) in ".+-"))


class _Ints(dict):
    """Integer tokens -> int, as the careful path reads them (``int``, at most 18 characters,
    not negative; else KeyError or ValueError): the plain ones below 4096 are looked up, the
    others converted."""

    __slots__ = ()

    def __missing__(self, tok: bytes) -> int:
        if len(tok) > MAX_DIGITS:
            raise KeyError(tok)
        value = int(tok)  # ValueError when not an integer (or empty)
        if value < 0:
            raise KeyError(tok)
        return value


_SMALL_INTS = _Ints({str(i).encode(): i for i in range(4096)})
_int_of = _SMALL_INTS.__getitem__
_FIELDS = Frame._fields
_TEMPLATE = [None] * len(_FIELDS)
_TEMPLATE[_FIELDS.index("unknown")] = ()
_TEMPLATE[_FIELDS.index("errors")] = ()
_LAYOUTS = {k.encode(): v for k, v in LAYOUTS.items()}
_new = tuple.__new__


def _getter(positions):
    """A callable: sequence -> tuple of the items at ``positions`` (ints or slices)."""
    if len(positions) >= 2:
        return itemgetter(*positions)
    if positions:
        get = itemgetter(positions[0])
        return lambda items: (get(items),)
    return lambda items: ()


class _Shape:
    """What a canonical skeleton fixes: ``lines`` = per line (piece of its identifier, pieces
    of its header values, block sizes, pieces of its record values); ``values`` = the pieces
    that hold a value (all others must be empty)."""

    __slots__ = ("lines", "values", "n_pieces", "idents", "plans", "last")

    def __init__(self, lines, values, n_pieces):
        self.lines, self.values, self.n_pieces = lines, values, n_pieces
        self.idents = _getter([line[0] for line in lines])
        self.plans: dict = {}
        self.last = None  # the plan that read this shape last


def _shape(sk: bytes):
    """The :class:`_Shape` of a skeleton, or None when it is not canonical."""
    # value gaps: after a line start, after '[', after a blank not followed by '['
    # or a line end (a blank after ']' before a line end or at the end is DTrack1's trailing
    # blank; in a line without blocks, read() and _Plan take the last gap as such)
    values = []
    prev = prev2 = 10
    for g, c in enumerate(sk):
        if prev == 91 or (prev == 32 and c != 91 and not (prev2 == 93 and c in b"\r\n")) or \
                (prev in (10, 13) and c not in (10, 13)):
            values.append(g)
        prev2, prev = prev, c
    if prev == 91 or (prev == 32 and prev2 != 93):
        values.append(len(sk))
    lines = []
    v = 0  # index into values
    offset = 0
    for ls in sk.splitlines(keepends=True):
        body = ls.rstrip(b"\r\n")
        if body[-2:] == b"] ":
            body = body[:-1]  # DTrack1's "] \r\n"
        if not body:
            return None  # a blank line, or a line of one token
        i = body.find(b"[")
        head = body if i < 0 else body[:i]
        if head.count(b" ") != len(head):
            return None
        if i < 0:
            nhead, sizes = len(head), ()
        else:
            if i == 0 or body[-1] != 93:
                return None
            sizes = []
            for piece in body[i + 1:-1].replace(b"] [", b"][").split(b"]["):
                if piece.count(b" ") != len(piece):
                    return None
                sizes.append(len(piece) + 1)
            nhead, sizes = len(head) - 1, tuple(sizes)
        count = 1 + nhead + sum(sizes)
        mine = values[v:v + count]
        if len(mine) != count or mine[0] != offset:
            return None
        lines.append((mine[0], tuple(mine[1:1 + nhead]), sizes, tuple(mine[1 + nhead:])))
        v += count
        offset += len(ls)
    if not lines or v != len(values):
        return None
    return _Shape(tuple(lines), values, len(sk) + 1)


class _Plan:
    """How to read the pieces of one shape with given identifiers (see the module docstring)."""

    __slots__ = ("fixed", "want", "ints", "floats", "fields", "records",
                 "kinds", "frame")

    def __init__(self, shape: _Shape, idents: tuple):
        fixed, want, head_ints, floats, record_ints = [], [], [], [], []
        head_slots, float_slots, steps = [], [], []
        dropped = []  # lines without blocks ending in a blank (DTrack1): their last gap is empty
        for (ident_at, head_at, sizes, value_at), ident in zip(shape.lines, idents):
            layout = _LAYOUTS.get(ident)
            if layout is not None and not sizes and len(head_at) == len(layout.head) + 1:
                dropped.append(head_at[-1])
                head_at = head_at[:-1]
            if layout is None or len(head_at) != len(layout.head):
                raise LookupError
            n = 0
            if layout.blocks:
                n, rem = divmod(len(sizes), len(layout.blocks))
                if rem or sizes != layout.blocks * n:
                    raise LookupError
            elif sizes:
                raise LookupError
            fixed.append(ident_at)
            want.append(ident)
            field_values = []
            for (kind, field, _what), at in zip(layout.head, head_at):
                if kind == "n":
                    fixed.append(at)
                    want.append(str(n).encode())
                elif kind == "i":
                    field_values.append(("i", len(head_ints)))
                    head_ints.append(at)
                else:
                    field_values.append(("f", len(floats)))
                    floats.append(at)
            if layout.head_type is not None:
                head_slots.append((_FIELDS.index(layout.head[0][1]), layout.head_type,
                                   [s for s in field_values]))
            else:
                named = [h for h in layout.head if h[0] != "n"]
                for (kind, field, _what), slot in zip(named, field_values):
                    (head_slots if kind == "i" else float_slots).append(
                        (_FIELDS.index(field), None, [slot]))
            if layout.record is None:
                continue
            stride = layout.stride
            int_cols = {c for c, _what in layout.ints}
            records = []
            for r in range(n):
                where = {}
                for c in range(stride):
                    at = value_at[r * stride + c]
                    if c in int_cols:
                        where[c] = ("r", len(record_ints))
                        record_ints.append(at)
                    else:
                        where[c] = ("f", len(floats))
                        floats.append(at)
                records.append((layout.fields, where))
            steps.append((_FIELDS.index(layout.field), layout.record, records))
        if len(set(idents)) != len(idents):
            raise LookupError
        # the identifiers and counts must be these, and every other gap than the values' empty
        # (a value gap holds text: an empty one fails its conversion)
        used = set(shape.values).difference(dropped)
        empty = [g for g in range(shape.n_pieces) if g not in used]
        self.fixed = _getter(fixed + empty)
        self.want = tuple(want) + (b"",) * len(empty)
        self.floats = _getter(floats)
        # converted values: header ints, then floats, then record ints, in one tuple
        nh, nf = len(head_ints), len(floats)
        base = {"i": 2, "r": 2 + nh, "f": 2 + nh + len(record_ints)}  # after (None, ())

        def at(slot):
            return base[slot[0]] + slot[1]

        # Building the frame takes three getters and one map (see read()): ``fields`` gets
        # every field of every record (a Ts2 is a record here) from the converted values, in
        # order; ``records`` cuts that into one tuple per record, made into records with
        # ``kinds``; ``frame`` picks the Frame's fields from ``values + records`` (a value, a
        # Ts2, or a slice: one line's records), where ``values`` is ``(None, ())`` + the header
        # integers + the floats + the record integers.
        n_values = 2 + nh + nf + len(record_ints)
        source = [0] * len(_FIELDS)  # None
        source[_FIELDS.index("unknown")] = source[_FIELDS.index("errors")] = 1  # ()
        parts, cuts, kinds = [], [], []

        def add_record(kind, items):
            cuts.append(slice(len(parts), len(parts) + len(items)))
            parts.extend(items)
            kinds.append(kind)

        for index, kind, slots in head_slots + float_slots:
            if kind is None:
                source[index] = at(slots[0])
            else:  # ts2: one record from header integers
                source[index] = n_values + len(kinds)
                add_record(kind, [at(slot) for slot in slots])
        for index, record, records in steps:
            if not records:
                source[index] = 1  # a count of 0: ()
                continue
            first = len(kinds)
            for fields, where in records:
                # float columns of one field are consecutive: a slice gives its tuple
                add_record(record, [slice(at(where[f[0]]), at(where[f[1] - 1]) + 1)
                                    if isinstance(f, tuple) else at(where[f]) for f in fields])
            source[index] = slice(n_values + first, n_values + len(kinds))
        self.fields = _getter(parts) if parts else None
        self.records, self.kinds = _getter(cuts), tuple(kinds)
        self.frame = itemgetter(*source)
        self.ints = _getter(head_ints + record_ints) if head_ints or record_ints else None


_NONE_EMPTY = (None, ())
_UNSEEN = object()


class FastPath:
    """The fast path with its caches (bounded: at most 256 shapes, 16 plans each)."""

    def __init__(self):
        self._shapes: dict = {}

    def read(self, d: bytes):
        """The frame of a canonical datagram, or None (read it the careful way)."""
        sk = d.translate(None, _DELETE)
        shape = self._shapes.get(sk, _UNSEEN)
        if shape is _UNSEEN:
            if len(sk) > MAX_SKELETON:
                return None
            if len(self._shapes) >= _MAX_SHAPES:
                self._shapes.clear()
            shape = self._shapes[sk] = _shape(sk)
        if shape is None:
            return None
        pieces = d.translate(_TO_CUT).split(b"]")
        plan = shape.last  # its check covers the identifiers: try it first
        if plan is None or plan.fixed(pieces) != plan.want:
            idents = shape.idents(pieces)
            plan = shape.plans.get(idents, _UNSEEN)
            if plan is _UNSEEN:
                if len(shape.plans) >= _MAX_PLANS:
                    shape.plans.clear()
                try:
                    plan = _Plan(shape, idents)
                except LookupError:
                    plan = None
                shape.plans[idents] = plan
            if plan is None or plan.fixed(pieces) != plan.want:
                return None
            shape.last = plan
        try:
            floats = tuple(map(float, plan.floats(pieces)))
        except ValueError:
            return None
        total = sum(floats)
        if total - total != 0.0:  # a NaN or infinity (or an overflowing sum): careful way
            return None
        get = plan.ints
        if get is None:
            values = _NONE_EMPTY + floats
        else:
            try:
                values = _NONE_EMPTY + tuple(map(_int_of, get(pieces))) + floats
            except (KeyError, ValueError):
                return None
        get = plan.fields
        if get is None:
            return _new(Frame, plan.frame(values))
        records = tuple(map(_new, plan.kinds, plan.records(get(values))))
        return _new(Frame, plan.frame(values + records))
