"""The ART DTrack2/DTRACK3 ASCII output protocol, pure (bytes in, bytes out; no sockets).

- :mod:`.frame`: the data model. :class:`Frame` (one datagram) and its records (:class:`Body`,
  :class:`Marker`, :class:`Flystick`, ...), in protocol units (mm, degrees, column-major
  rotation ``b0..b8``) with converted accessors (``pos_m``, ``rot_matrix``). See its docstring.
- :mod:`.layouts`: the table of the fixed-shape lines' record layouts (written once).
- :mod:`.parse`: ``parse(datagram: bytes) -> Frame``; never raises, lists bad lines in
  ``Frame.errors`` (line, column, reason). The careful line parser, made from the table;
  :mod:`.values` (careful value readers) and :mod:`.variable` (the value-dependent lines).
- :mod:`.fastpath`: the bulk reader of canonical datagrams, made from the same table.
- :mod:`.command`: the TCP command client (port 50105), a thin socket shell.
- :mod:`.health`: tracker health (silent / back, rate, markers, st, ts2 delay) as a pure
  state machine over arrival times, with the operator's alarm text.
- :mod:`.encode`: ``encode(frame, eol="\\r\\n", record_sep="") -> bytes``, the byte-exact lines a
  controller writes; ``parse(encode(f)) == f`` for frames at print precision.

Used by ``vrfighter.drivers.receiver`` (UDP shell), ``sim`` (the simulated controller) and
``vrfighter tracker listen|record``.
"""

from .encode import button_words, encode, encode_lines
from .frame import (LINE_ORDER, Body, CameraStatus, Finger, Flystick, FlystickV1, Frame, Hand,
                    Human, InertialBody, Joint, Marker, ParseError, Reference, SystemStatus, Tool,
                    ToolV1, Ts2, rot_from_matrix, rot_matrix, rot_rows, to_json_dict)
from .parse import KNOWN_IDENTIFIERS, parse

__all__ = [
    "parse", "encode", "encode_lines", "button_words", "to_json_dict", "rot_matrix", "rot_rows",
    "rot_from_matrix", "LINE_ORDER", "KNOWN_IDENTIFIERS", "Frame", "Body", "InertialBody",
    "Marker", "Flystick", "FlystickV1", "Tool", "ToolV1", "Reference", "Hand", "Finger", "Human",
    "Joint", "Ts2", "SystemStatus", "CameraStatus", "ParseError",
]
