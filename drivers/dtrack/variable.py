"""The careful readers of the value-dependent lines (``6df2``, ``6dmt2``, ``gl``, ``6dj``,
``st``), whose shape depends on counts inside their records, so they cannot come from the
layout table. Each is (header tokens, blocks) -> (Frame field values, blocks used) and raises
:class:`~.values._Bad` at the first flaw. Counts that size work are bounded (``MAX_*``): far
above any real setup, they keep a crafted 32 KiB datagram within a few milliseconds.
"""

from __future__ import annotations

from .frame import (CameraStatus, Finger, Flystick, Hand, Human, Joint, SystemStatus, Tool,
                    buttons_from_bits)
from .values import (_MAX_DIGITS, _Bad, _at_most, _floats, _head,
                     _id_and_float, _int_at, _ints)

MAX_BUTTONS = 256
MAX_JOYSTICKS = 64
MAX_RECORDS = 64          # Flysticks, tools, hands, human models per line
MAX_FINGERS = 5
MAX_JOINTS = 32
MAX_CAMERAS = 256
MAX_STATUS_GROUPS = 8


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


#: identifier -> careful reader
HANDLERS = {"6df2": _p_6df2, "6dmt2": _p_6dmt2, "gl": _p_gl, "6dj": _p_6dj, "st": _p_st}
