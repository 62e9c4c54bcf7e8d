"""Encoder: a :class:`~vrfighter.drivers.dtrack.frame.Frame` -> the bytes a DTrack controller sends.

Pure (no sockets). The number formats are the ones DTrack prints (checked against the manual's
example lines, see ``tests/test_dtrack_encode.py``):

=================================  ========
value                              format
=================================  ========
ts                                 ``%.6f``
quality, positions (mm), 6di drift,  ``%.3f``
tip radius, finger values
Euler angles (6d, 6df)             ``%.4f``
6dj joint position and angles      ``%.4f``
rotation b0..b8                    ``%.6f``
6df2 joystick values               ``%.2f``
6dmt2 covariance (mm²)             ``%.3e``
counts, ids, button words          ``%d``
=================================  ========

Every finite float reads back finite: where the print format would round the largest floats up
past the range (``%.3e`` of ``1.7976931348623157e308``), the shortest exact form is written
instead. So ``parse(encode(frame)) == frame`` whenever the frame's numbers are already at print precision
(what ``parse`` produces), and ``encode(parse(data)) == data`` for a datagram DTrack wrote with
these separators. Lines are written in :data:`~vrfighter.drivers.dtrack.frame.LINE_ORDER`, then
``frame.unknown`` verbatim; ``frame.errors`` is not encoded.
"""

from __future__ import annotations

import math

from .frame import Frame, Rot9, Vec3


def _check(values, where: str) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{where}: cannot encode a non-finite number ({v!r})")


def _nums(fmt: str, values, where: str) -> str:
    _check(values, where)
    texts = [fmt % v for v in values]
    if "e" in fmt:  # %.3e rounds the largest floats up past the range (1.798e+308 reads as inf)
        texts = [t if abs(v) < 1e308 or math.isfinite(float(t)) else repr(float(v))
                 for t, v in zip(texts, values)]
    return " ".join(texts)


def _pos(pos: Vec3, where: str) -> str:
    return "[" + _nums("%.3f", pos, where + " pos_mm") + "]"


def _rot(rot: Rot9, where: str) -> str:
    if len(rot) != 9:
        raise ValueError(f"{where}: rot needs 9 values, got {len(rot)}")
    return "[" + _nums("%.6f", rot, where + " rot") + "]"


def _qu(q: float, where: str) -> str:
    _check((q,), where + " quality")
    return "%.3f" % q


def button_words(buttons) -> list[int]:
    """Pack button states into 32-bit words, button ``i`` -> bit ``i % 32`` of word ``i // 32``."""
    words = [0] * ((len(buttons) + 31) // 32)
    for i, pressed in enumerate(buttons):
        if pressed:
            words[i // 32] |= 1 << (i % 32)
    return words


def _line_6d(f: Frame, sep: str) -> str:
    parts = []
    for b in f.bodies:
        w = f"6d body {b.id}"
        parts.append(f"[{b.id} {_qu(b.quality, w)}][{_nums('%.3f', b.pos_mm, w)} "
                     f"{_nums('%.4f', b.euler_deg, w + ' euler_deg')}]{_rot(b.rot, w)}")
    return f"6d {len(f.bodies)}" + _records(parts, sep)


def _records(parts: list[str], sep: str) -> str:
    return (" " + sep.join(parts)) if parts else ""


def _line_6di(f: Frame, sep: str) -> str:
    parts = []
    for b in f.inertial_bodies:
        w = f"6di body {b.id}"
        _check((b.drift_deg,), w + " drift_deg")
        parts.append(f"[{b.id} {b.state} {b.drift_deg:.3f}]{_pos(b.pos_mm, w)}{_rot(b.rot, w)}")
    return f"6di {len(f.inertial_bodies)}" + _records(parts, sep)


def _line_3d(f: Frame, sep: str) -> str:
    parts = [f"[{m.id} {_qu(m.quality, f'3d marker {m.id}')}]{_pos(m.pos_mm, f'3d marker {m.id}')}"
             for m in f.markers]
    return f"3d {len(f.markers)}" + _records(parts, sep)


def _line_6df2(f: Frame, sep: str) -> str:
    parts = []
    for s in f.flysticks:
        w = f"6df2 flystick {s.id}"
        values = [str(v) for v in button_words(s.buttons)]
        if s.joysticks:
            values.append(_nums("%.2f", s.joysticks, w + " joysticks"))
        parts.append(f"[{s.id} {_qu(s.quality, w)} {len(s.buttons)} {len(s.joysticks)}]"
                     f"{_pos(s.pos_mm, w)}{_rot(s.rot, w)}[{' '.join(values)}]")
    cal = len(f.flysticks) if f.flysticks_calibrated is None else f.flysticks_calibrated
    return f"6df2 {cal} {len(f.flysticks)}" + _records(parts, sep)


def _line_6df(f: Frame, sep: str) -> str:
    parts = []
    for s in f.flysticks_v1:
        w = f"6df flystick {s.id}"
        parts.append(f"[{s.id} {_qu(s.quality, w)} {s.button_bits}][{_nums('%.3f', s.pos_mm, w)} "
                     f"{_nums('%.4f', s.euler_deg, w + ' euler_deg')}]{_rot(s.rot, w)}")
    return f"6df {len(f.flysticks_v1)}" + _records(parts, sep)


def _line_6dmt2(f: Frame, sep: str) -> str:
    parts = []
    for t in f.tools:
        w = f"6dmt2 tool {t.id}"
        _check((t.tip_radius_mm,), w + " tip_radius_mm")
        words = " ".join(str(v) for v in button_words(t.buttons))
        parts.append(f"[{t.id} {_qu(t.quality, w)} {len(t.buttons)} {t.tip_radius_mm:.3f}]"
                     f"{_pos(t.pos_mm, w)}{_rot(t.rot, w)}[{words}]"
                     f"[{_nums('%.3e', t.covariance_mm2, w + ' covariance_mm2')}]")
    cal = len(f.tools) if f.tools_calibrated is None else f.tools_calibrated
    return f"6dmt2 {cal} {len(f.tools)}" + _records(parts, sep)


def _line_6dmt(f: Frame, sep: str) -> str:
    parts = [f"[{t.id} {_qu(t.quality, f'6dmt tool {t.id}')} {t.button_bits}]"
             f"{_pos(t.pos_mm, f'6dmt tool {t.id}')}{_rot(t.rot, f'6dmt tool {t.id}')}"
             for t in f.tools_v1]
    return f"6dmt {len(f.tools_v1)}" + _records(parts, sep)


def _line_6dmtr(f: Frame, sep: str) -> str:
    parts = [f"[{r.id} {_qu(r.quality, f'6dmtr reference {r.id}')}]"
             f"{_pos(r.pos_mm, f'6dmtr reference {r.id}')}{_rot(r.rot, f'6dmtr reference {r.id}')}"
             for r in f.references]
    ndef = len(f.references) if f.references_defined is None else f.references_defined
    return f"6dmtr {ndef} {len(f.references)}" + _records(parts, sep)


def _line_gl(f: Frame, sep: str) -> str:
    parts = []
    for h in f.hands:
        w = f"gl hand {h.id}"
        text = f"[{h.id} {_qu(h.quality, w)} {h.right} {len(h.fingers)}]{_pos(h.pos_mm, w)}{_rot(h.rot, w)}"
        for k, g in enumerate(h.fingers):
            wf = f"{w} finger {k}"
            text += (f"{_pos(g.pos_mm, wf)}{_rot(g.rot, wf)}[" + _nums(
                "%.3f", (g.tip_radius_mm, g.outer_length_mm, g.outer_middle_deg, g.middle_length_mm,
                         g.middle_inner_deg, g.inner_length_mm), wf) + "]")
        parts.append(text)
    return f"gl {len(f.hands)}" + _records(parts, sep)


def _line_6dj(f: Frame, sep: str) -> str:
    parts = []
    for h in f.humans:
        text = f"[{h.id} {len(h.joints)}]"
        for j in h.joints:
            w = f"6dj human {h.id} joint {j.id}"
            text += (f"[{j.id} {_qu(j.quality, w)}][{_nums('%.4f', j.pos_mm, w)} "
                     f"{_nums('%.4f', j.angles_deg, w + ' angles_deg')}]{_rot(j.rot, w)}")
        parts.append(text)
    cal = len(f.humans) if f.humans_calibrated is None else f.humans_calibrated
    return f"6dj {cal} {len(f.humans)}" + _records(parts, sep)


def _line_st(f: Frame, sep: str) -> str:
    s = f.status
    groups = []
    if s.general is not None:
        groups.append(f"[0 {len(s.general)}][{' '.join(str(v) for v in s.general)}]")
    if s.messages is not None:
        groups.append(f"[1 {len(s.messages)}][{' '.join(str(v) for v in s.messages)}]")
    if s.cameras is not None:
        groups.append(f"[2 {len(s.cameras)} 4]" + "".join(
            f"[{c.id} {c.reflections} {c.reflections_used} {c.max_intensity}]" for c in s.cameras))
    return f"st {len(groups)}" + (" " + " ".join(groups) if groups else "")


def encode_lines(frame: Frame, record_sep: str = "") -> list[str]:
    """The frame's lines without line ends, in :data:`LINE_ORDER`, then ``frame.unknown``.

    ``record_sep`` goes between the records of one line (``""`` gives ``][``, ``" "`` gives the
    ``] [`` some controllers write). Raises ValueError naming the record for a non-finite value.
    """
    f = frame
    lines = []
    if f.fr is not None:
        lines.append(f"fr {f.fr:d}")
    if f.ts is not None:
        _check((f.ts,), "ts")
        lines.append(f"ts {f.ts:.6f}")
    if f.ts2 is not None:
        lines.append(f"ts2 {f.ts2.unix_s:d} {f.ts2.us:d} {f.ts2.latency_us:d}")
    if f.bodies_calibrated is not None:
        lines.append(f"6dcal {f.bodies_calibrated:d}")
    if f.bodies is not None:
        lines.append(_line_6d(f, record_sep))
    if f.inertial_bodies is not None:
        lines.append(_line_6di(f, record_sep))
    if f.markers is not None:
        lines.append(_line_3d(f, record_sep))
    if f.flysticks is not None:
        lines.append(_line_6df2(f, record_sep))
    if f.flysticks_v1 is not None:
        lines.append(_line_6df(f, record_sep))
    if f.tools is not None:
        lines.append(_line_6dmt2(f, record_sep))
    if f.tools_v1 is not None:
        lines.append(_line_6dmt(f, record_sep))
    if f.references is not None:
        lines.append(_line_6dmtr(f, record_sep))
    if f.hands_calibrated is not None:
        lines.append(f"glcal {f.hands_calibrated:d}")
    if f.hands is not None:
        lines.append(_line_gl(f, record_sep))
    if f.humans is not None:
        lines.append(_line_6dj(f, record_sep))
    if f.status is not None:
        lines.append(_line_st(f, record_sep))
    lines.extend(f.unknown)
    return lines


def encode(frame: Frame, eol: str = "\r\n", record_sep: str = "") -> bytes:
    """The datagram for ``frame``: ASCII lines, each ending in ``eol`` (CR LF like DTrack2;
    ``" \\r\\n"`` imitates DTrack1, ``"\\n"`` a bare LF)."""
    return "".join([line + eol for line in encode_lines(frame, record_sep)]).encode("ascii")
