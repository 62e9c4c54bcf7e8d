"""Field-naming errors of rig files, and the reader that collects them.

:class:`Problem` is one bad field (its dotted name and why); :class:`RigFileError` carries every
problem of one file. :class:`Checker` reads typed fields out of nested TOML tables and collects
problems instead of raising, so a file's errors are all reported at once.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass
from typing import Mapping


@dataclass(frozen=True)
class Problem:
    """One bad field: its dotted name (``screens[1].upper_left``) and why."""

    field: str
    reason: str

    def __str__(self) -> str:
        return f"{self.field}: {self.reason}" if self.field else self.reason


class RigFileError(ValueError):
    """A rig file that cannot be used. ``problems`` lists every bad field; ``file`` names it;
    ``line`` is set for TOML syntax errors. ``str()`` gives one line per problem, each starting
    with ``file: field: reason``."""

    def __init__(self, problems, file: str | None = None, line: int | None = None):
        self.problems = tuple(problems)
        self.file = file
        self.line = line
        where = file or "<rig>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__("\n".join(f"{where}: {p}" for p in self.problems))

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(p.field for p in self.problems)


MISSING = object()


class Checker:
    """Reads typed fields out of nested tables, collecting :class:`Problem` s instead of raising."""

    def __init__(self):
        self.problems: list[Problem] = []
        self.warnings: list[str] = []

    def bad(self, where: str, reason: str) -> None:
        self.problems.append(Problem(where, reason))

    def warn(self, where: str, reason: str) -> None:
        self.warnings.append(f"{where}: {reason}")

    def table(self, doc: Mapping, key: str, where: str, required: bool = False) -> dict | None:
        value = doc.get(key, MISSING)
        if value is MISSING:
            if required:
                self.bad(where, "missing table")
            return None
        if not isinstance(value, dict):
            self.bad(where, f"expected a table, got {kind_of(value)}")
            return None
        return value

    def unknown(self, table: Mapping, known, where: str) -> None:
        for key in table:
            if key not in known:
                close = difflib.get_close_matches(key, list(known), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else f" (known: {', '.join(sorted(known))})"
                self.bad(join_field(where, key), f"unknown field{hint}")

    def get(self, table: Mapping | None, key: str, where: str, kind: str, default=MISSING):
        """A field of ``kind``; ``default`` when absent (``MISSING`` = required). None on error."""
        path = join_field(where, key)
        if table is None or key not in table:
            if default is MISSING:
                if table is not None:
                    self.bad(path, "missing field")
                return None
            return default
        value = table[key]
        out = convert(value, kind)
        if isinstance(out, Bad):
            self.bad(path, out.reason)
            return None
        return out


class Bad:
    def __init__(self, reason: str):
        self.reason = reason


def kind_of(value) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a float"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def number(value) -> float | Bad:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return Bad(f"expected a number, got {kind_of(value)} {value!r}")
    if not math.isfinite(value):
        return Bad(f"must be finite, got {value!r}")
    return float(value)


def convert(value, kind: str):
    if kind == "float":
        return number(value)
    if kind in ("int", "u16", "byte"):
        if isinstance(value, bool) or not isinstance(value, int):
            return Bad(f"expected an integer, got {kind_of(value)} {value!r}")
        if kind == "u16" and not 0 <= value <= 0xFFFF:
            return Bad(f"must be 0..0xFFFF, got {value}")
        if kind == "byte" and not 0 <= value <= 255:
            return Bad(f"must be a byte 0..255, got {value}")
        return int(value)
    if kind == "bool":
        if not isinstance(value, bool):
            return Bad(f"expected true or false, got {kind_of(value)} {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            return Bad(f"expected a string, got {kind_of(value)} {value!r}")
        return value
    if kind == "strlist":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            return Bad(f"expected an array of strings, got {value!r}")
        return tuple(value)
    if kind == "vec3":
        return vector(value, 3)
    if kind == "pair":
        return vector(value, 2)
    if kind == "intpair":
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
            return Bad(f"expected two integers [width, height], got {value!r}")
        return (int(value[0]), int(value[1]))
    if kind == "matrix3":
        if not isinstance(value, list) or len(value) != 3:
            return Bad(f"expected three rows of three numbers, got {value!r}")
        rows = [vector(r, 3) for r in value]
        for r in rows:
            if isinstance(r, Bad):
                return Bad(f"expected three rows of three numbers: {r.reason}")
        return tuple(rows)
    if kind == "points":
        if not isinstance(value, list):
            return Bad(f"expected an array of [x, y, z] triples, got {kind_of(value)}")
        pts = []
        for i, p in enumerate(value):
            v = vector(p, 3)
            if isinstance(v, Bad):
                return Bad(f"point {i}: {v.reason}")
            pts.append(v)
        return tuple(pts)
    if kind == "table":
        if not isinstance(value, dict):
            return Bad(f"expected a table, got {kind_of(value)}")
        return value
    raise AssertionError(kind)


def vector(value, n: int):
    if not isinstance(value, list) or len(value) != n:
        got = f"{len(value)} values" if isinstance(value, list) else f"{kind_of(value)} {value!r}"
        return Bad(f"expected {n} numbers, got {got}")
    out = []
    for v in value:
        x = number(v)
        if isinstance(x, Bad):
            return x
        out.append(x)
    return tuple(out)


def join_field(where: str, key: str) -> str:
    if not where:
        return key
    return f"{where}.{key}" if re.match(r"^[A-Za-z0-9_-]+$", key) else f'{where}."{key}"'
