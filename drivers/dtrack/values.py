"""Reading one line's values carefully: the error type that locates a flaw, the blocks of a
well-formed line, and the number readers (bulk conversion first, diagnosis only on failure).

Shared by the careful readers of :mod:`.parse` (table-driven) and :mod:`.variable`
(value-dependent lines). Numbers read as Python's ``float``/``int`` read them in the C locale;
NaN, infinities and integers longer than :data:`MAX_DIGITS` digits are flaws.
"""

from __future__ import annotations

from .fastpath import MAX_DIGITS as _MAX_DIGITS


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
