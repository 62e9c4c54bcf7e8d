"""The record layouts of DTrack's fixed-shape lines, written once.

One :class:`Layout` per identifier whose shape the counts alone fix (``fr``, ``ts``, ``ts2``,
``6dcal``, ``glcal``, ``6d``, ``6di``, ``3d``, ``6df``, ``6dmt``, ``6dmtr``). Both readers in
:mod:`.parse` are derived from this table: the careful line parser (which diagnoses) and the
whole-datagram fast path (which reads canonical datagrams in bulk). Lines whose shape depends
on their values (``6df2``, ``6dmt2``, ``gl``, ``6dj``, ``st``) have hand-written careful readers.

A record's values are numbered over its blocks in order (``[id qu][x y z]`` -> 0 1 2 3 4);
``ints`` names the integer columns (the rest are floats), ``fields`` says how the record type's
fields are taken from that flat list: an index is one value, a ``(start, stop)`` pair a tuple.
"""

from __future__ import annotations

from typing import NamedTuple

from .frame import Body, FlystickV1, InertialBody, Marker, Reference, ToolV1, Ts2


class Layout(NamedTuple):
    """How one line type reads.

    ``head``: the header values after the identifier, each (kind, Frame field, description);
    kind ``"i"`` a non-negative integer, ``"f"`` a finite float, ``"n"`` the number of records.
    ``head_type``: when set, all header values go into one field as this type (``ts2``).
    ``blocks``: values per block of one record (empty for a line without records).
    ``ints``: (value index, description) of the integer columns of a record.
    ``fields``: the record type's fields from the record's values (see the module docstring).
    ``record``: the record type; ``field``: the Frame field holding the tuple of records.
    """

    head: tuple
    head_type: type | None = None
    blocks: tuple = ()
    ints: tuple = ()
    fields: tuple = ()
    record: type | None = None
    field: str | None = None

    @property
    def stride(self) -> int:
        """Values per record."""
        return sum(self.blocks)


def _count(field: str, what: str) -> Layout:
    return Layout(head=(("i", field, what),))


LAYOUTS: dict[str, Layout] = {
    "fr": _count("fr", "frame counter"),
    "ts": Layout(head=(("f", "ts", "time stamp"),)),
    "ts2": Layout(head=(("i", "ts2", "seconds"), ("i", "ts2", "microseconds"),
                        ("i", "ts2", "latency")), head_type=Ts2),
    "6dcal": _count("bodies_calibrated", "number of calibrated bodies"),
    "glcal": _count("hands_calibrated", "number of calibrated hands"),
    # [id qu][sx sy sz a1 a2 a3][b0..b8]
    "6d": Layout(head=(("n", None, "number of bodies"),), blocks=(2, 6, 9), ints=((0, "id"),),
                 fields=(0, 1, (2, 5), (5, 8), (8, 17)), record=Body, field="bodies"),
    # [id st er][sx sy sz][b0..b8]
    "6di": Layout(head=(("n", None, "number of bodies"),), blocks=(3, 3, 9),
                  ints=((0, "id"), (1, "state")), fields=(0, 1, 2, (3, 6), (6, 15)),
                  record=InertialBody, field="inertial_bodies"),
    # [id qu][sx sy sz]
    "3d": Layout(head=(("n", None, "number of markers"),), blocks=(2, 3), ints=((0, "id"),),
                 fields=(0, 1, (2, 5)), record=Marker, field="markers"),
    # [id qu bt][sx sy sz a1 a2 a3][b0..b8]
    "6df": Layout(head=(("n", None, "number of Flysticks"),), blocks=(3, 6, 9),
                  ints=((0, "id"), (2, "button bits")), fields=(0, 1, 2, (3, 6), (6, 9), (9, 18)),
                  record=FlystickV1, field="flysticks_v1"),
    # [id qu bt][sx sy sz][b0..b8]
    "6dmt": Layout(head=(("n", None, "number of tools"),), blocks=(3, 3, 9),
                   ints=((0, "id"), (2, "button bits")), fields=(0, 1, 2, (3, 6), (6, 15)),
                   record=ToolV1, field="tools_v1"),
    # 6dmtr <ndef> <n> [id qu][sx sy sz][b0..b8]
    "6dmtr": Layout(head=(("i", "references_defined", "number of defined references"),
                          ("n", None, "number of references")), blocks=(2, 3, 9),
                    ints=((0, "id"),), fields=(0, 1, (2, 5), (5, 14)), record=Reference,
                    field="references"),
}
