"""Adaptation: from a Selection to the frames the fighter plays, one frame at a time.

Implements "Adaptation" of ``../shared/docs/method.md``. Each :meth:`Adapter.step` (a display
frame of ``dt`` seconds) does, in plain floats on one packed representation row
(:func:`vrfighter.motion.mirep.pack` layout, spine and neck polylines re-sampled to :data:`CHAIN_VERTICES`
so rows of any actor blend):

1. **synchronize and blend**: the strike clip plays from its start frame, placed by the
   selection's alignment (rotation about Y and floor translation) onto the fighter's root frame
   at request time; it cross-fades (``blend_in`` s, smoothstep) from what was playing, which
   keeps playing during the fade, with the last IK correction riding on it so nothing pops;
   ``blend_out`` s before the clip ends it cross-fades to the guard pose (idle; or to the idle
   loop, e.g. :func:`guard_loop`, from its start), facing the clip's last facing and standing on
   a planted foot; the other foot then steps onto the guard's stance (``Adapter._walk``). Rows
   blend field by field: positions and polylines linearly, frames linearly then
   re-orthonormalized, unit vectors re-normalized, swivels on the short arc.
2. **retarget**: the row is decoded onto the current character's lengths
   (:class:`~vrfighter.motion.mirep.PoseDecoder`), with **feet**: the clip's foot contacts (detected once
   per strike on the clip retargeted to the character) pin the ankle where it was when the
   contact began (world); the pelvis drops where a pinned leg cannot reach; each pinned leg is
   re-solved analytically last; a released pin eases out over ``FOOT_RELEASE_S``.
3. **constraint**: with ``t_h`` the hit time, ``p`` the effector (hit point: wrist or ankle) of
   the un-adapted pose and ``X`` the target, the effector is driven to ``p(t) + d(t)``,
   ``d(t) = w(t) (X - p(t_h))`` with ``w`` easing 0 -> 1 from the strike's start to ``t_h`` and
   back to 0 over ``RECOVERY_S`` after it, applied as the rotation and stretch of the limb
   about its root that take the hit frame's limb onto ``X`` (weighted by ``w``; a world offset
   could pull a chambered leg through its hip), minus the balance shift; the approach lasts
   long enough for the limb's joints to stay under ``APPROACH_SPEED_MAX`` (planned at the
   command); the frame at ``t_h`` is always played (the clock snaps onto it) and aims at ``X``
   itself. Mode ``"fixed"``: ``X`` is where the target was at
   the command; ``"follow"``: :meth:`Adapter.set_target` moves it until the hit.
4. **IK on the mixed representation** (:mod:`vrfighter.motion.ik`): analytic limb when it reaches;
   otherwise body groups (arm: clavicle, spine, pelvis lean; leg: pelvis lean about the support
   hip) rotated by the hybrid CCD, written back into the clavicle, chest, spine and pelvis
   fields; then the limb again, its elbow or knee moving at ``MIDDLE_JOINT_SPEED`` at most
   (near full extension it would otherwise snap straight). Then **balance**: if the centre of mass leaves a disc of
   ``BALANCE_RADIUS_M`` around the support (pinned feet) the pelvis shifts horizontally back
   at ``BALANCE_SPEED`` at most (only if the limb still reaches), from the next frame's row on.
5. **character switch**: :meth:`Adapter.switch_character` morphs the decoder's lengths over
   ``morph_time`` s (smoothstep); root displacements are normalized by leg length about the
   strike's anchor, so the fighter neither jumps nor drifts; foot pins scale about the anchor.

Units: metres, seconds, radians; world frame Y up, floor at y = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vrfighter.geom.mat3 import mm, mtm, mtv, mv, transpose
from vrfighter.geom.rotation import axis_angle
from vrfighter.geom.smooth import smoothstep
from vrfighter.geom.vec3 import cross, dot, norm, sub, unit

from . import ik
from .characters import Character, build_skeleton
from .mirep import MIClip, PoseDecoder, _limb_joints, canonical_targets, decode, layout_of, pack
from .retarget import detect_contacts
from .strikes import HIT_POINT, KINDS

_sqrt, _cos, _sin = math.sqrt, math.cos, math.sin

CHAIN_VERTICES = 3
"""Vertices of the spine and neck polylines in adapted rows (every actor is re-sampled to it)."""
BLEND_IN_S = 0.15
BLEND_OUT_S = 0.25
RECOVERY_S = 0.35
MIN_APPROACH_S = 0.08
APPROACH_MARGIN_S = 0.05     # the cross-fade ends at least this long before the hit
CORRECTION_SPEED = 2.5       # m/s: mean speed of the constraint offset d(t) at most
APPROACH_SPEED_MAX = 11.0    # m/s: the strike limb's joints during the approach at most (see Adapter._plan_approach)
APPROACH_STRETCHES = (1.0, 1.1, 1.2, 1.35, 1.5, 1.75, 2.0, 2.5)
"""Approach times tried by :meth:`Adapter._plan_approach`, as multiples of the shortest one."""
MORPH_S = 0.4
FOOT_RELEASE_S = 0.1
_PIN_TOL2 = 1e-4 ** 2      # a planted ankle this near its pin (squared, m^2) is not re-solved
SWIVEL_TRUST_SINE = 0.35   # a source limb bent less than this (sine at its root) has a noisy swivel
_TRUST_COS2 = (1.0 - SWIVEL_TRUST_SINE ** 2) * (1.0 - 1e-9)
"""Only a limb whose bend cosine squared is over this (a margin below the exact bound) can have
a sine under :data:`SWIVEL_TRUST_SINE`: the cheap test before the square root."""
FOOT_LOW_M = 0.06          # a contact pins only a foot whose lowest point is this near the floor
BALANCE_RADIUS_M = 0.12
BALANCE_SPEED = 0.4        # m/s at most for the balance shift of the pelvis
RISE_MAX = 0.3             # the kick's rise/shift of the body moves the support hip this much of its leg at most
GROUP_LIMITS_DEG = {"clavicle": 25.0, "spine": 30.0, "pelvis": 25.0, "pelvis_kick": 40.0}
_GROUP_LIMITS = {k: math.radians(v) for k, v in GROUP_LIMITS_DEG.items()}
GROUP_RATE = 7.0           # rad/s: a body group's angle changes at most this fast (a 40 degree lean in 0.1 s)
RISE_SPEED = 3.0           # m/s: the kick's rise changes at most this fast
MIDDLE_JOINT_SPEED = 13.8  # m/s: the strike limb's elbow or knee at most (0.115 m per 1/120 s frame)
STEP_MIN_M = 0.05          # after a strike a planted foot this far (floor) from its guard spot steps there
STEP_SPEED = 1.5           # m/s: mean floor speed of that step, lasting STEP_S_MIN to STEP_S_MAX s
STEP_S_MIN, STEP_S_MAX = 0.2, 0.5
STEP_LIFT_M = 0.05         # the stepping ankle's lift at mid-step (at most half the step's length)

# offsets in a row with CHAIN_VERTICES spine and neck vertices
_I = 21 + 6 * CHAIN_VERTICES
ROW_CLAVICLE, ROW_LIMB, ROW_SWIVEL = _I, _I + 6, _I + 18
ROW_HAND, ROW_FOOT, ROW_TOE, ROW_HEAD_TOP = _I + 22, _I + 28, _I + 34, _I + 40
ROW_LENGTH = _I + 43
_UNITS = [ROW_CLAVICLE, ROW_CLAVICLE + 3, ROW_HAND, ROW_HAND + 3, ROW_FOOT, ROW_FOOT + 3,
          ROW_TOE, ROW_TOE + 3, ROW_HEAD_TOP]
_PRIMARY = ((0.0, -1.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, 1.0))   # as motion.mirep
_FALLBACK = ((0.0, 0.0, -1.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0))
# (both written out in _frame_of)
assert _PRIMARY[0] == _PRIMARY[1] == (0.0, -1.0, 0.0) and _PRIMARY[2] == _PRIMARY[3] == (0.0, 0.0, 1.0)
assert _FALLBACK[0] == _FALLBACK[1] == (0.0, 0.0, -1.0) and _FALLBACK[2] == _FALLBACK[3] == (0.0, 1.0, 0.0)
_LIMB_OF_KIND = {"left_punch": 0, "right_punch": 1, "left_kick": 2, "right_kick": 3}
_LIMB_FIELDS = tuple((k, ROW_LIMB + 3 * k, ROW_LIMB + 3 * k + 1, ROW_LIMB + 3 * k + 2, ROW_SWIVEL + k)
                     for k in range(4))
"""Per limb ``k``: ``(k, x, y, z, swivel)``, the row offsets of its axis and of its swivel."""
GUARD_LOOP_OVERLAP_S = 0.25
"""A looping guard clip's last this many seconds (at most a third of it) continue past its
period and are cross-faded into its first frames at the wrap (see :func:`guard_loop`)."""


def _loop_overlap(n: int, fps: float) -> int:
    """Frames of a looping clip of ``n`` frames that overlap its start (see :data:`GUARD_LOOP_OVERLAP_S`)."""
    return max(0, min(int(round(GUARD_LOOP_OVERLAP_S * fps)), (n - 1) // 3))


# ----------------------------------------------------------------------------- rows

def resample_chain(points: np.ndarray, count: int = CHAIN_VERTICES) -> np.ndarray:
    """Polylines ``(F, V, 3)`` re-sampled to ``count`` vertices evenly spaced along their length
    (first vertex kept; unchanged when V == count)."""
    f, v, _ = points.shape
    if v == count:
        return points
    seg = np.linalg.norm(np.diff(points, axis=1), axis=-1)
    cum = np.concatenate([np.zeros((f, 1)), np.cumsum(seg, axis=1)], axis=1)
    out = np.empty((f, count, 3))
    for i in range(f):
        total = cum[i, -1]
        at = np.linspace(0.0, total, count) if total > 0 else np.zeros(count)
        for k in range(3):
            out[i, :, k] = np.interp(at, cum[i], points[i, :, k])
    return out


def rows_of(mi: MIClip) -> list[list[float]]:
    """Packed rows (plain floats) of a clip with the chains re-sampled to :data:`CHAIN_VERTICES`."""
    fields = {k: getattr(mi, k) for k in ("root", "pelvis", "chest", "clavicle", "limb_n", "swivel",
                                          "hand", "foot", "toe", "head_top")}
    clip = MIClip(spine=resample_chain(mi.spine), neck=resample_chain(mi.neck), fps=mi.fps, **fields)
    rows = pack(clip).tolist()
    for row in rows:
        _fill_missing(row)
    return rows


_ARM_UPPER = 0.56
"""Upper-arm fraction of the arm used to guess the forearm direction of a clip without hands."""


def _fill_missing(row: list) -> None:
    """Give the unit fields a source does not have (zero: no hand, toe tip or head top markers)
    the direction of the segment they continue (forearm, foot, last neck segment), so rows of
    every dataset blend continuously (a zero blended with a unit vector would snap to it)."""
    for s in (0, 1):
        h = ROW_HAND + 3 * s
        if row[h] * row[h] + row[h + 1] * row[h + 1] + row[h + 2] * row[h + 2] < 0.25:
            i = ROW_LIMB + 3 * s
            n = row[i:i + 3]
            m = middle_direction(s, n, row[ROW_SWIVEL + s])
            u = unit(n)
            if u is not None and m is not None:
                length = min(norm(n), 1.0)
                a, b = _ARM_UPPER, 1.0 - _ARM_UPPER
                c = max(-1.0, min(1.0, (a * a + length * length - b * b) / (2 * a * length))) if length > 1e-9 else 1.0
                sn = math.sqrt(1.0 - c * c)
                mid = (a * c * u[0] + a * sn * m[0], a * c * u[1] + a * sn * m[1], a * c * u[2] + a * sn * m[2])
                d = unit((u[0] * length - mid[0], u[1] * length - mid[1], u[2] * length - mid[2]))
                if d is not None:
                    row[h:h + 3] = d
        t, f = ROW_TOE + 3 * s, ROW_FOOT + 3 * s
        if row[t] * row[t] + row[t + 1] * row[t + 1] + row[t + 2] * row[t + 2] < 0.25:
            row[t:t + 3] = row[f:f + 3]
    h = ROW_HEAD_TOP
    if row[h] * row[h] + row[h + 1] * row[h + 1] + row[h + 2] * row[h + 2] < 0.25:
        k = 21 + 3 * CHAIN_VERTICES + 3 * (CHAIN_VERTICES - 2)
        d = unit((row[k + 3] - row[k], row[k + 4] - row[k + 1], row[k + 5] - row[k + 2]))
        row[h:h + 3] = d if d is not None else (0.0, 1.0, 0.0)


def unpack(rows, fps: float = 120.0) -> MIClip:
    """Adapted rows (``(F, ROW_LENGTH)``) back to an :class:`MIClip`."""
    r = np.asarray(rows, dtype=np.float64).reshape(-1, ROW_LENGTH)
    f, v = r.shape[0], CHAIN_VERTICES
    i = 21

    def take(n, shape):
        nonlocal i
        out = r[:, i:i + n].reshape((f,) + shape)
        i += n
        return out

    root = r[:, 0:3]
    pelvis = r[:, 3:12].reshape(f, 3, 3)
    chest = r[:, 12:21].reshape(f, 3, 3)
    spine, neck = take(3 * v, (v, 3)), take(3 * v, (v, 3))
    clavicle, limb_n, swivel = take(6, (2, 3)), take(12, (4, 3)), take(4, (4,))
    hand, foot, toe, head_top = take(6, (2, 3)), take(6, (2, 3)), take(6, (2, 3)), take(3, (3,))
    return MIClip(root, pelvis, chest, spine, neck, clavicle, limb_n, swivel, hand, foot, toe, head_top, fps)


_UNIT_XYZ = tuple((i, i + 1, i + 2) for i in _UNITS)


def _renormalize(out: list) -> None:
    """A row blended linearly made a row again, in place: the pelvis and chest frames (row-major
    3x3, columns X, Y, Z) turned into the nearest-ish rotation (Y kept, X made perpendicular,
    Z = X x Y) and the unit fields re-normalized."""
    for b in (3, 12):
        yx, yy, yz = out[b + 1], out[b + 4], out[b + 7]
        n = _sqrt(yx * yx + yy * yy + yz * yz) or 1.0
        yx, yy, yz = yx / n, yy / n, yz / n
        xx, xy, xz = out[b], out[b + 3], out[b + 6]
        d = xx * yx + xy * yy + xz * yz
        xx, xy, xz = xx - d * yx, xy - d * yy, xz - d * yz
        n = _sqrt(xx * xx + xy * xy + xz * xz) or 1.0
        xx, xy, xz = xx / n, xy / n, xz / n
        out[b:b + 9] = xx, yx, xy * yz - xz * yy, xy, yy, xz * yx - xx * yz, xz, yz, xx * yy - xy * yx
    for i, j, k in _UNIT_XYZ:
        x, y, z = out[i], out[j], out[k]
        n = _sqrt(x * x + y * y + z * z)
        if n > 1e-9:
            out[i], out[j], out[k] = x / n, y / n, z / n


def blend_rows(a: list, b: list, w: float, ma=None, mb=None) -> list:
    """The row ``w`` of the way from ``a`` to ``b`` (see the module docstring); ``ma``, ``mb``:
    the rows' middle-joint directions (:func:`_mids`) when the caller has them cached."""
    return _blend(a, b, w, ma, mb)[0]


def _blend(a, b, w, ma=None, mb=None):
    """:func:`blend_rows` and the blended row's middle-joint directions (entries
    :data:`_UNK` where not computed)."""
    if w <= 0.0:
        return list(a), (ma or _UNK4)
    if w >= 1.0:
        return list(b), (mb or _UNK4)
    u = 1.0 - w
    out = [u * x + w * y for x, y in zip(a, b)]
    _renormalize(out)
    return out, _blend_swivels(out, a, b, w, ma, mb)


def _frame_of(k, ux, uy, uz):
    """Swivel reference of unit limb axis ``u`` (as :func:`vrfighter.motion.mirep.limb_decode`), flat:
    ``(rx, ry, rz, qx, qy, qz)`` with ``q = u x r``. The reference ``r`` is the part of
    :data:`_PRIMARY` (or :data:`_FALLBACK`) perpendicular to ``u``, ``r - (r . u) u``, written
    out for those axis-aligned references (the same floats, without the products by 0 and 1)."""
    if k < 2:                    # (0, -1, 0), else (0, 0, -1)
        px, py, pz = uy * ux, uy * uy - 1.0, uy * uz
        n = _sqrt(px * px + py * py + pz * pz)
        if n < 0.2:
            px, py, pz = uz * ux, uz * uy, uz * uz - 1.0
            n = _sqrt(px * px + py * py + pz * pz)
    else:                        # (0, 0, 1), else (0, 1, 0)
        px, py, pz = -uz * ux, -uz * uy, 1.0 - uz * uz
        n = _sqrt(px * px + py * py + pz * pz)
        if n < 0.2:
            px, py, pz = -uy * ux, 1.0 - uy * uy, -uy * uz
            n = _sqrt(px * px + py * py + pz * pz)
    if n <= 1e-12:
        n = 1e-12
    px, py, pz = px / n, py / n, pz / n
    return px, py, pz, uy * pz - uz * py, uz * px - ux * pz, ux * py - uy * px


def _basis(u, primary, fallback):
    """Swivel reference (r_hat, u x r_hat) of unit limb axis ``u`` (as :func:`vrfighter.motion.mirep.limb_decode`)."""
    rx, ry, rz = primary
    d = rx * u[0] + ry * u[1] + rz * u[2]
    px, py, pz = rx - d * u[0], ry - d * u[1], rz - d * u[2]
    n = math.sqrt(px * px + py * py + pz * pz)
    if n < 0.2:
        rx, ry, rz = fallback
        d = rx * u[0] + ry * u[1] + rz * u[2]
        px, py, pz = rx - d * u[0], ry - d * u[1], rz - d * u[2]
        n = math.sqrt(px * px + py * py + pz * pz)
    n = n if n > 1e-12 else 1e-12
    r = (px / n, py / n, pz / n)
    return r, cross(u, r)


def _mid(k, x, y, z, swivel):
    """:func:`middle_direction` of limb ``k`` with axis ``(x, y, z)``, in plain floats."""
    n = _sqrt(x * x + y * y + z * z)
    if n <= 1e-12:
        return None
    px, py, pz, qx, qy, qz = _frame_of(k, x / n, y / n, z / n)
    c, s = _cos(swivel), _sin(swivel)
    return (c * px + s * qx, c * py + s * qy, c * pz + s * qz)


_UNK = object()
"""A middle-joint direction not computed yet (see :func:`_mid_of`)."""
_UNK4 = (_UNK, _UNK, _UNK, _UNK)


def _mid_of(mids, k, row):
    """``mids[k]`` (a cached direction, None for none) or, when unknown, computed from ``row``."""
    m = mids[k]
    if m is _UNK:
        i = ROW_LIMB + 3 * k
        m = _mid(k, row[i], row[i + 1], row[i + 2], row[ROW_SWIVEL + k])
    return m


def _mids(row):
    """The middle-joint directions of the four limbs of ``row`` (see :func:`middle_direction`)."""
    i, s = ROW_LIMB, ROW_SWIVEL
    return (_mid(0, row[i], row[i + 1], row[i + 2], row[s]),
            _mid(1, row[i + 3], row[i + 4], row[i + 5], row[s + 1]),
            _mid(2, row[i + 6], row[i + 7], row[i + 8], row[s + 2]),
            _mid(3, row[i + 9], row[i + 10], row[i + 11], row[s + 3]))


def _mids_table(rows) -> list:
    """:func:`_mids` of every row of ``rows`` at once (NumPy: the strike command pays for it,
    not the frames that play it)."""
    if len(rows) < 4:
        return [_mids(row) for row in rows]
    r = np.asarray(rows, dtype=np.float64)
    cols = []
    for k in range(4):
        i = ROW_LIMB + 3 * k
        v = r[:, i:i + 3]
        n = np.sqrt(np.einsum("ij,ij->i", v, v))
        ok = n > 1e-12
        u = v / np.where(ok, n, 1.0)[:, None]
        frames = []
        for ref in (_PRIMARY[k], _FALLBACK[k]):
            ref = np.asarray(ref)
            p = ref[None, :] - (u @ ref)[:, None] * u
            frames.append((p, np.sqrt(np.einsum("ij,ij->i", p, p))))
        (p, pn), (pf, pnf) = frames
        fall = pn < 0.2
        p = np.where(fall[:, None], pf, p)
        pn = np.maximum(np.where(fall, pnf, pn), 1e-12)
        p = p / pn[:, None]
        q = np.cross(u, p)
        sw = r[:, ROW_SWIVEL + k]
        m = np.cos(sw)[:, None] * p + np.sin(sw)[:, None] * q
        cols.append([tuple(x) if good else None for x, good in zip(m.tolist(), ok.tolist())])
    return list(zip(*cols))


def middle_direction(k: int, n, swivel: float):
    """Unit direction (parent frame) of limb ``k``'s middle joint off its axis, or None."""
    return _mid(k, n[0], n[1], n[2], swivel)


def _swivel_to(k, x, y, z, m, default):
    """:func:`swivel_towards` with the axis as three floats."""
    return _swivel_mid(k, x, y, z, m, default)[0]


def _swivel_mid(k, x, y, z, m, default):
    """:func:`_swivel_to` and the middle-joint direction it gives (:data:`_UNK` when ``default``)."""
    if m is None:
        return default, _UNK
    n = _sqrt(x * x + y * y + z * z)
    if n <= 1e-12:
        return default, _UNK
    ux, uy, uz = x / n, y / n, z / n
    mx, my, mz = m
    d = mx * ux + my * uy + mz * uz
    ex, ey, ez = mx - d * ux, my - d * uy, mz - d * uz
    en = _sqrt(ex * ex + ey * ey + ez * ez)
    if en < 1e-6:
        return default, _UNK
    px, py, pz, qx, qy, qz = _frame_of(k, ux, uy, uz)
    # e is perpendicular to the axis: cos(t) p + sin(t) q is e itself, normalized
    return math.atan2(ex * qx + ey * qy + ez * qz, ex * px + ey * py + ez * pz), (ex / en, ey / en, ez / en)


def swivel_towards(k: int, n, m, default: float) -> float:
    """The swivel that puts limb ``k``'s middle joint (axis ``n``) as near direction ``m`` as
    possible: keeps the elbow or knee plane when the axis moves (the reference of the swivel
    switches near its singular direction, the plane must not)."""
    return _swivel_to(k, n[0], n[1], n[2], m, default)


_TWO_PI = 2 * math.pi


def _blend_swivels(out, a, b, w, ma=None, mb=None):
    """Swivels of a blended row: both rows' elbow or knee directions are expressed as angles in
    the swivel basis of the blended axis and interpolated on the short arc (a linear blend of
    the directions could pass near the axis, where the swivel is undefined, and flip).
    ``ma``, ``mb``: the rows' middle directions (:func:`_mids`) when known. Returns the blended
    row's middle directions."""
    if ma is None:
        ma = _UNK4
    if mb is None:
        mb = _UNK4
    pi = math.pi
    atan2 = math.atan2
    mo = [_UNK, _UNK, _UNK, _UNK]
    for k, i, i1, i2, s in _LIMB_FIELDS:
        x, y, z = out[i], out[i1], out[i2]
        n = _sqrt(x * x + y * y + z * z)
        mak, mbk = ma[k], mb[k]
        if mak is _UNK:
            mak = _mid(k, a[i], a[i1], a[i2], a[s])
        if mbk is _UNK:
            mbk = _mid(k, b[i], b[i1], b[i2], b[s])
        if n <= 1e-12 or mak is None or mbk is None:
            out[s] = a[s] + w * ((b[s] - a[s] + pi) % _TWO_PI - pi)
            continue
        rx, ry, rz, qx, qy, qz = _frame_of(k, x / n, y / n, z / n)
        vx, vy, vz = mak
        xa, ya = vx * rx + vy * ry + vz * rz, vx * qx + vy * qy + vz * qz
        vx, vy, vz = mbk
        xb, yb = vx * rx + vy * ry + vz * rz, vx * qx + vy * qy + vz * qz
        if xa * xa + ya * ya < 1e-8 or xb * xb + yb * yb < 1e-8:
            out[s] = a[s] + w * ((b[s] - a[s] + pi) % _TWO_PI - pi)
            continue
        ta = atan2(ya, xa)
        t = out[s] = ta + w * ((atan2(yb, xb) - ta + pi) % _TWO_PI - pi)
        c, sn = _cos(t), _sin(t)
        mo[k] = (c * rx + sn * qx, c * ry + sn * qy, c * rz + sn * qz)
    return mo


_ARC_SINE = 0.2
_ARC_SINE2 = _ARC_SINE * _ARC_SINE
"""Cross-faded limb axes further apart than twice this (sine of the angle, about 24 degrees)
turn on the great-circle arc (see :meth:`Adapter._crossfade`), nearer than this (11.5 degrees)
they blend linearly (which differs from the arc by at most 0.5% of the limb's length), and in
between the arc takes over smoothly."""
_INV_ARC_SINE = 1.0 / _ARC_SINE
_ARC_COS2 = 1.0 - _ARC_SINE2


def _carry(src, dst, m):
    """Direction ``m`` turned by the smallest rotation taking axis ``src`` onto axis ``dst``
    (inlined in :meth:`Adapter._crossfade`)."""
    sx, sy, sz = src
    dx, dy, dz = dst
    ns2, nd2 = sx * sx + sy * sy + sz * sz, dx * dx + dy * dy + dz * dz
    dot = sx * dx + sy * dy + sz * dz
    if dot > 0.0 and dot * dot > 0.99 * ns2 * nd2:     # under 6 degrees: a projection does as well
        return m
    if ns2 <= 1e-24 or nd2 <= 1e-24:
        return m
    # Rodrigues about k = src x dst unnormalized: cos = dot / (|src| |dst|), and
    # sin / |k| = 1 / (|src| |dst|)
    kx, ky, kz = sy * dz - sz * dy, sz * dx - sx * dz, sx * dy - sy * dx
    kk = kx * kx + ky * ky + kz * kz
    nn2 = ns2 * nd2
    if kk <= 1e-18 * nn2:
        return m
    inv = 1.0 / _sqrt(nn2)
    c = dot * inv
    vx, vy, vz = m
    d = (kx * vx + ky * vy + kz * vz) * (1.0 - c) / kk
    return (vx * c + (ky * vz - kz * vy) * inv + kx * d, vy * c + (kz * vx - kx * vz) * inv + ky * d,
            vz * c + (kx * vy - ky * vx) * inv + kz * d)


def _swivel_trust(a: float, b: float, x: float, y: float, z: float) -> float:
    """How far a source limb's swivel can be trusted: the sine of the angle at its root between
    its axis and its first segment (0: straight) over :data:`SWIVEL_TRUST_SINE`, 1 or more when
    fully. ``a``, ``b``: the segment lengths (m); ``(x, y, z)``: the normalized limb vector."""
    length = (a + b) * _sqrt(x * x + y * y + z * z)
    if length <= 1e-9:
        return 1.0
    c = (a * a + length * length - b * b) / (2.0 * a * length)
    if c * c <= _TRUST_COS2:       # the cheap test first: bent enough
        return 1.0
    return _sqrt(1.0 - c * c) / SWIVEL_TRUST_SINE if -1.0 < c < 1.0 else 0.0


def root_axes(m) -> tuple[float, float]:
    """Facing (fx, fz) on the floor of a pelvis frame (row-major 9 floats): the mean of the pelvis
    Z axis and up x X, as :func:`vrfighter.motion.clustering.facing` (and the retrieval) compute it."""
    zx, zz = m[2], m[8]
    fx, fz = -m[6], m[0]
    nz = max(math.hypot(zx, zz), 1e-12)
    nf = max(math.hypot(fx, fz), 1e-12)
    x, z = zx / nz + fx / nf, zz / nz + fz / nf
    n = math.hypot(x, z)
    return (x / n, z / n) if n > 1e-9 else (0.0, 1.0)


def _yaw(fx, fz):
    """Row-major matrix taking local root-frame axes (X left, Y up, Z facing) to world."""
    return (fz, 0.0, fx, 0.0, 1.0, 0.0, -fx, 0.0, fz)


# ----------------------------------------------------------------------------- the guard loop

GUARD_SWAY_LEGS = 0.012
"""Side-to-side weight shift of the guard loop's pelvis (amplitude, leg lengths: about 1 cm)."""
GUARD_BOB_LEGS = 0.004
"""Dip of the pelvis as the weight passes over either foot (leg lengths: about 4 mm)."""
GUARD_BREATH_DEG = 1.5
"""Chest pitch of a breath (amplitude, degrees)."""


def guard_loop(db, seconds: float = 2.0, fps: float = 120.0) -> MIClip:
    """An idle loop for :class:`Adapter` (its ``guard``): the database's guard pose
    (:func:`vrfighter.motion.retrieval.guard_pose`, a typical stance of the performers) with a slow weight
    shift side to side (:data:`GUARD_SWAY_LEGS`), the pelvis dipping a little as the weight
    passes over each foot (:data:`GUARD_BOB_LEGS`) and a breath of the chest
    (:data:`GUARD_BREATH_DEG`), one cycle per ``seconds``. Only the pelvis and chest move: the
    arms keep their guard, and the adapter keeps both feet planted (the legs follow by IK).

    The clip plays ``seconds`` and has :func:`_loop_overlap` frames more, which continue the cycle
    past the period; the adapter cross-fades them into the first frames at the wrap (here the
    poses agree, so the loop is seamless; a captured loop would be faded the same way)."""
    from .retrieval import guard_pose

    base = guard_pose(db)
    period = max(3, int(round(seconds * fps)))
    overlap = next(w for w in range(int(round(GUARD_LOOP_OVERLAP_S * fps)), -1, -1)
                   if _loop_overlap(period + w, fps) == w)
    n = period + overlap
    phase = 2.0 * math.pi * np.arange(n) / period
    pel = np.asarray(base.pelvis[0], dtype=np.float64)
    side = np.array([pel[0, 0], 0.0, pel[2, 0]])          # the pelvis X axis on the floor
    side /= max(float(np.linalg.norm(side)), 1e-12)
    root = np.repeat(np.asarray(base.root[:1], dtype=np.float64), n, axis=0)
    root += GUARD_SWAY_LEGS * np.sin(phase)[:, None] * side[None, :]
    root[:, 1] -= GUARD_BOB_LEGS * 0.5 * (1.0 - np.cos(2.0 * phase))
    a = math.radians(GUARD_BREATH_DEG) * np.sin(phase)
    c, s_ = np.cos(a), np.sin(a)
    rx = np.zeros((n, 3, 3))
    rx[:, 0, 0] = 1.0
    rx[:, 1, 1], rx[:, 1, 2], rx[:, 2, 1], rx[:, 2, 2] = c, -s_, s_, c
    chest = np.asarray(base.chest[0], dtype=np.float64)[None] @ rx     # about the chest's own X axis
    rep = {k: np.repeat(np.asarray(getattr(base, k)[:1]), n, axis=0)
           for k in ("pelvis", "spine", "neck", "clavicle", "limb_n", "swivel", "hand", "foot", "toe", "head_top")}
    return MIClip(root=root, chest=chest, fps=fps, **rep)


# ----------------------------------------------------------------------------- bodies

class Body:
    """A character as the per-frame path sees it: its decoder (lengths), layout and joint indices.
    :meth:`between` makes the body a fraction of the way to another (same topology) by
    interpolating the decoder's lengths and offsets: exact at both ends, continuous between."""

    def __init__(self, character: Character, layout=None, decoder: PoseDecoder | None = None):
        self.character = character
        self.layout = layout if layout is not None else layout_of(build_skeleton(character))
        self.decoder = decoder if decoder is not None else PoseDecoder(self.layout)
        p = self.layout.points
        self.points = p
        self.leg_scale = self.decoder.leg_scale
        self.limb_a, self.limb_b = list(self.decoder.a), list(self.decoder.b)
        self.mass = [(p[name], m) for name, m in ik.MASS_POINTS]
        self.n_joints = self.layout.skeleton.n_joints
        self._exact = self.layout
        # per-limb joints (root, middle, end, distal, toe tip or -1) and per-foot (ankle, toe, tip)
        self.limb_joints = []
        for k in range(4):
            side = ("left", "right")[k % 2]
            names = ("shoulder", "elbow", "wrist", "hand") if k < 2 else ("hip", "knee", "ankle", "toe")
            tip = p.get(f"{side}_toe_tip", -1) if k >= 2 else -1
            self.limb_joints.append(tuple(p[f"{side}_{x}"] for x in names) + (tip,))
        self.limb_roots = tuple(j[0] for j in self.limb_joints)
        self.feet = tuple((p[f"{s}_ankle"], p[f"{s}_toe"], p.get(f"{s}_toe_tip", p[f"{s}_toe"])) for s in ("left", "right"))

    def between(self, other: "Body", alpha: float, character: Character) -> "Body":
        a, b = self.decoder, other.decoder
        if a.spine_joints != b.spine_joints or alpha <= 0.0:
            return self if alpha < 0.5 else other
        if alpha >= 1.0:
            return other
        d = PoseDecoder.__new__(PoseDecoder)
        d.__dict__.update(a.__dict__)

        def lerp(x, y):
            if isinstance(x, (tuple, list)):
                return type(x)(lerp(u, v) for u, v in zip(x, y))
            if isinstance(x, float):
                return x + alpha * (y - x)
            return x

        for name in ("leg_scale", "spine_base", "neck_base", "clav", "hips", "spine_lengths", "neck_lengths",
                     "spine_length", "neck_length", "clavicle", "a", "b", "hand", "foot", "toe", "head_top"):
            setattr(d, name, lerp(getattr(a, name), getattr(b, name)))
        d.sides = [(d.side_joints[s], d.clav[s], d.clavicle[s], d.hips[s], d.hand[s], d.foot[s], d.toe[s],
                    d.toe_tips[s]) for s in (0, 1)]
        d.limbs = [(x, y, x + y, max(abs(x - y), 1e-9), d.primary[k], d.fallback[k])
                   for k, (x, y) in enumerate(zip(d.a, d.b))]
        d._packed = None
        body = Body.__new__(Body)
        body.__dict__.update(self.__dict__)
        body.character, body.decoder = character, d
        body.leg_scale = d.leg_scale
        body.limb_a, body.limb_b = list(d.a), list(d.b)
        body._exact = None
        return body

    def exact_layout(self):
        """The layout of this body's character (built on demand for a morph in between)."""
        if self._exact is None:
            self._exact = layout_of(build_skeleton(self.character))
        return self._exact


# ----------------------------------------------------------------------------- layers

class _Layer:
    """Something that plays: a clip from a frame (rows, fps) placed in the world, or a held pose.

    Placement: ``root_world = anchor + R (root_row * ls - anchor_src * ls)`` (floor components of
    the anchor only), pelvis frame ``R @ pelvis``: displacements scale with the character's leg
    length about the anchor, so a morph never moves the fighter as a whole."""

    def __init__(self, rows, fps, start, yaw, anchor_src, anchor_world, contacts, loop=False, mids=None):
        self.rows, self.fps = rows, fps
        self.frame = float(start)
        self.last = len(rows) - 1
        self.yaw = yaw
        self.anchor_src = anchor_src        # (x, z) normalized by leg length
        self.anchor_world = anchor_world    # (x, z) metres
        self.contacts = contacts            # list of (left, right) bools per frame
        self.loop = loop
        self._mids = mids if mids is not None else _mids_table(rows)   # middle-joint directions per row
        # a looping layer of several frames plays frames [0, period) over and over; its last
        # ``overlap`` frames continue past the period and are cross-faded into its first ones
        self.overlap = _loop_overlap(len(rows), fps) if loop and len(rows) > 1 else 0
        self.period = float(len(rows) - self.overlap)
        self._held = None                   # (leg scale, placed row, mids) of the held last frame

    def mids(self, i):
        m = self._mids[i]
        if m is None:
            m = self._mids[i] = _mids(self.rows[i])
        return m

    def advance(self, dt):
        if self.loop and self.last > 0:
            self.frame = (self.frame + dt * self.fps) % self.period
        else:
            self.frame = min(self.frame + dt * self.fps, float(self.last))

    @property
    def time(self):
        return self.frame / self.fps

    def at_end(self):
        return self.frame >= self.last

    def contact(self, side):
        return self.contacts[min(int(round(self.frame)), self.last)][side]

    def sample(self, ls, frame=None):
        return self.sample_mids(ls, frame)[0]

    def _raw(self, f):
        """The row at (fractional) frame ``f``, unplaced, and its middle-joint directions."""
        i = int(f)
        if i >= self.last:
            return list(self.rows[self.last]), self.mids(self.last)
        frac = f - i
        if frac > 1e-9:
            return _blend(self.rows[i], self.rows[i + 1], frac, self.mids(i), self.mids(i + 1))
        return list(self.rows[i]), self.mids(i)

    def sample_mids(self, ls, frame=None):
        """:meth:`sample` and the row's middle-joint directions (limbs are in their parent frames:
        the placement does not change them). A held frame (the last one: a one-frame guard, a
        clip played out) is placed once per leg scale and handed out as copies (callers change
        the row they get)."""
        f = self.frame if frame is None else frame
        held = f >= self.last
        if held and self._held is not None and self._held[0] == ls:
            return list(self._held[1]), self._held[2]
        row, mids = self._raw(f)
        if self.overlap and f < self.overlap:     # the wrap: the overlap's end fades into the start
            a, ma = self._raw(min(f + self.period, float(self.last)))
            row, mids = _blend(a, row, smoothstep(f / self.overlap), ma, mids)
        m = self.yaw
        ax, az = self.anchor_src
        dx, dy, dz = (row[0] - ax) * ls, row[1] * ls, (row[2] - az) * ls
        wx = self.anchor_world[0] + m[0] * dx + m[2] * dz
        wz = self.anchor_world[1] + m[6] * dx + m[8] * dz
        row[0], row[1], row[2] = wx / ls, dy / ls, wz / ls
        # R @ pelvis frame with R a turn about Y (m[1], m[3], m[5], m[7] are 0, m[4] is 1): the
        # frame's middle row stays, the X and Z rows mix (the products ik.mm would add are zeros)
        c, s, mc, ms = m[0], m[2], m[8], m[6]
        x0, x1, x2, _, _, _, z0, z1, z2 = row[3:12]
        row[3], row[4], row[5] = c * x0 + s * z0, c * x1 + s * z1, c * x2 + s * z2
        row[9], row[10], row[11] = ms * x0 + mc * z0, ms * x1 + mc * z1, ms * x2 + mc * z2
        if held:
            self._held = (ls, list(row), mids)
        return row, mids


# ----------------------------------------------------------------------------- output

@dataclass
class Pose:
    """One adapted frame: world joint positions (joint index -> (x, y, z), m) of the character's
    skeleton, the adapted representation row, and what the constraint did."""

    positions: dict
    row: list
    body: Body
    time: float
    state: str
    effector: tuple | None = None
    target: tuple | None = None
    hit: bool = False
    reached: bool = True
    groups: tuple = ()

    def array(self) -> np.ndarray:
        """Positions as ``(J, 3)``."""
        out = np.empty((self.body.n_joints, 3))
        for j, p in self.positions.items():
            out[j] = p
        return out

    def rotations(self):
        """Local rotations and translations of the character skeleton (vectorised decode of
        this row; not on the per-frame path): a :class:`vrfighter.motion.mirep.Decoded` of one frame."""
        return decode(self.body.exact_layout(), unpack([self.row]))


@dataclass(frozen=True)
class PreparedClip:
    """A clip made ready to play by :meth:`Adapter.prepare`: its packed ``rows`` (chains
    re-sampled), the knee/elbow directions per row (``mids``) and the foot ``contacts`` per frame
    on ``character``'s body."""

    clip: str
    character: str
    rows: list
    mids: list
    contacts: list
    path: "np.ndarray | None" = None
    """``(F, K, 3)``: the strike limb's middle joint, end, distal joint (and toe tip) per frame
    on ``character``'s body, in the clip's own frame (m): the approach planning's input (see
    :meth:`Adapter._plan_approach`)."""


@dataclass
class HitEvent:
    """The frame at the clip's hit time: target and effector (world, m), error (m), time (s)."""

    time: float
    target: tuple
    effector: tuple
    error: float
    reached: bool
    groups: tuple = ()


@dataclass
class _Strike:
    kind: str
    limb: int
    effector: int
    hit_frame: float
    start_frame: float
    target: tuple
    mode: str
    hit_done: bool = False
    p_hit: tuple | None = None
    p_hit_ls: float = -1.0
    root_hit: tuple | None = None
    hit_groups: tuple = ()   # the body groups the hit frame needed
    t0: float = 0.0          # display time of the command (s)
    approach: float = 1.0    # display time from the command to the hit (s)
    rate: float = 1.0        # clip playback rate until the hit


@dataclass
class _Pin:
    point: tuple
    release: float = 0.0   # seconds of easing left (0: held)
    free: bool = False
    step: tuple | None = None   # (start, end, t0, duration): the pin walks to ``end`` (Adapter._walk)


# ----------------------------------------------------------------------------- the adapter

class Adapter:
    """Per-frame strike control for one fighter (see the module docstring).

    ``character``: the fighter's :class:`~vrfighter.motion.characters.Character`; ``guard``: what plays
    when idle, placed with its root (first frame) at ``origin`` (x, z) facing ``facing`` (x, z)
    on the floor: a one-frame clip (e.g. :func:`vrfighter.motion.retrieval.guard_pose`) is held; a clip of
    several frames (e.g. :func:`guard_loop`) loops, its last :func:`_loop_overlap` frames
    cross-faded into its first at the wrap, with both feet planted throughout.
    """

    def __init__(self, character: Character, guard: MIClip, *, origin=(0.0, 0.0), facing=(0.0, 1.0),
                 blend_in: float = BLEND_IN_S, blend_out: float = BLEND_OUT_S, morph_time: float = MORPH_S,
                 balance: bool = True, body: Body | None = None):
        self.body = body or Body(character)
        self.blend_in, self.blend_out, self.morph_time = blend_in, blend_out, morph_time
        self.balance = balance
        self.guard_rows = rows_of(guard)
        self.guard_fps = float(guard.fps) if guard.n_frames > 1 else 120.0
        self._guard_mids = _mids_table(self.guard_rows)
        self.time = 0.0
        self.strike_state: _Strike | None = None
        self.hits: list[HitEvent] = []
        self._bodies: dict[str, Body] = {character.name: self.body}
        self._morph = None               # (from Body, to Body, start time, duration)
        self._pins: dict[int, _Pin] = {}
        self._prev: _Layer | None = None
        self._offset = None
        self._offset_mid = []
        self._fade = 1.0                 # progress of the cross-fade (1: done)
        self._fade_time = 0.0
        self._fade_turn = [None] * 4     # per limb: the last frame's swivel difference of the cross-fade
        self._last_src = None
        self._last_out = None
        self._last_pos = None            # joint positions of the last output
        self._lmids = None               # middle directions of _last_out (on demand)
        self._rm = [_UNK] * 4            # middle directions of the row being adapted
        self._chest = (None, None)       # (pelvis and chest fields, chest frame) (see _limb_frame)
        self._body_now: Body | None = None
        self._shift = (0.0, 0.0)
        self._dt = 1 / 120
        self._gstate: dict = {}          # body group -> (angle, world axis) of the last frame (rate limit)
        self._rise_prev = None           # the kick's rise of the last frame (world displacement, m)
        self._spots = None               # after a strike: side -> where the guard's ankle stands (world)
        self._walking = False            # a foot pin is stepping (see _walk)
        fx, fz = facing
        n = math.hypot(fx, fz) or 1.0
        self.layer = self._guard_layer(origin, (fx / n, fz / n))

    # ------------------------------------------------------------------ placement

    def _guard_layer(self, origin, facing, anchor_src=None) -> _Layer:
        """The guard (idle) layer facing ``facing`` with its point ``anchor_src`` (x, z of its
        first row, normalized by leg length; default its root) at ``origin`` (world x, z)."""
        row = self.guard_rows[0]
        g = root_axes(row[3:12])
        # R = yaw(facing) @ yaw(g)^T: the guard's root frame onto the wanted one
        r = mm(_yaw(*facing), transpose(_yaw(*g)))
        return _Layer(self.guard_rows, self.guard_fps, 0, r, anchor_src or (row[0], row[2]), tuple(origin),
                      [(True, True)] * len(self.guard_rows), loop=True, mids=self._guard_mids)

    def _guard_on_feet(self, last) -> tuple[_Layer, dict]:
        """The guard layer to blend out to after a strike whose clip ends on row ``last``
        (placed), and where the guard's ankles stand (side -> world point).

        The guard faces the clip's last facing and stands on a planted foot: the one that
        leaves the other foot the shorter step (both planted), the only one, or, with no foot
        planted, it stands on the clip's last root. Placed on the clip's root instead, the
        guard's stance would rarely fit where the strike left the feet (a kick that lands
        forward leaves them a lunge apart): the pinned legs could not reach and the pelvis
        would sink between them. The other foot then steps to its guard spot (:meth:`_walk`)."""
        body = self._body_now or self.body
        ls = body.leg_scale
        facing = root_axes(last[3:12])
        src = body.decoder.positions_from_row(list(self.guard_rows[0]), CHAIN_VERTICES, CHAIN_VERTICES)
        ankles = [src[body.feet[s][0]] for s in (0, 1)]
        held = {s: p.point for s, p in self._pins.items() if not p.free and p.step is None}
        best = None
        for a in held:
            layer = self._guard_layer((held[a][0], held[a][2]), facing, (ankles[a][0] / ls, ankles[a][2] / ls))
            spots = _spots_of(layer, ankles, ls)
            step = max((_floor_dist(spots[b], held[b]) for b in held if b != a), default=0.0)
            if best is None or step < best[0]:
                best = (step, layer, spots)
        if best is None:
            layer = self._guard_layer((last[0] * ls, last[2] * ls), facing)
            return layer, _spots_of(layer, ankles, ls)
        return best[1], best[2]

    @property
    def idle(self) -> bool:
        """True when no strike is active, no cross-fade is in progress and no character morph is
        in progress (the fighter holds its guard: it can be re-placed)."""
        return self.strike_state is None and self._prev is None and self._morph is None and not self._walking

    @property
    def playing(self) -> bool:
        """True while a strike plays or its fade back to the guard is in progress."""
        return self.strike_state is not None or self._prev is not None

    @property
    def last_row(self):
        """The morphology-independent row of the last output pose (before the first step: the
        current layer's), as :func:`unpack` takes it."""
        return self._last_out or self.layer.sample(self.body.leg_scale)

    def root_frame(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The fighter's current root frame: floor origin under the pelvis (x, z) and facing (x, z)."""
        row = self._last_out or self.layer.sample(self.body.leg_scale)
        ls = self.body.leg_scale
        return (row[0] * ls, row[2] * ls), root_axes(row[3:12])

    def to_world(self, local, root_frame=None):
        """A point in a root frame (default: the current one; X left, Y up, Z facing) -> world."""
        (ox, oz), (fx, fz) = root_frame or self.root_frame()
        x, y, z = local
        return (ox + fz * x + fx * z, y, oz - fx * x + fz * z)

    def current_pose(self) -> MIClip:
        """The fighter's current pose as a one-frame clip (what the retrieval searches from)."""
        row = self._last_out or self.layer.sample(self.body.leg_scale)
        return unpack([row])

    # ------------------------------------------------------------------ commands

    def prepare(self, clip, body: "Body | None" = None, rows: "PreparedClip | None" = None) -> "PreparedClip":
        """What :meth:`strike` computes of a clip before it plays (packed rows, knee/elbow
        directions, foot contacts on ``body``, default the current one): a few milliseconds, so a
        runtime does it in its search thread (or ahead of time) and passes the result to
        :meth:`strike`. ``rows``: an earlier preparation of the same clip for any character (its
        rows and directions are reused; only the contacts depend on the body). Pure: it changes
        nothing in the adapter."""
        body = body or self.body
        if rows is not None and rows.clip == clip.name:
            packed, mids = rows.rows, rows.mids
        else:
            packed = rows_of(clip.mi)
            mids = _mids_table(packed)
        positions = self._positions(clip.mi, body)
        contacts = self._contacts(clip.mi, clip.fps, body, positions)
        path = None
        if clip.kind in _LIMB_OF_KIND:
            path = positions[:, [j for j in body.limb_joints[_LIMB_OF_KIND[clip.kind]][1:] if j >= 0]]
        return PreparedClip(clip.name, body.character.name, packed, mids, contacts, path)

    def strike(self, clip, start_frame: int, hit_frame: int, fit, target_world, *, mode: str = "fixed",
               root_frame=None, prepared: "PreparedClip | None" = None) -> None:
        """Start a strike: database ``clip`` (:class:`vrfighter.motion.database.Clip`) from ``start_frame`` with
        its hit at ``hit_frame`` (clip frames), ``fit`` (theta, x0, z0: the clip's start root
        frame onto the fighter's root frame ``root_frame`` at request time, default now), aiming
        at ``target_world`` (x, y, z). ``mode``: ``"fixed"`` or ``"follow"``. ``prepared``: the
        clip's :meth:`prepare` (used when it is of this clip and the current character)."""
        if mode not in ("fixed", "follow"):
            raise ValueError(f"mode must be 'fixed' or 'follow', got {mode!r}")
        if clip.kind not in KINDS:
            raise ValueError(f"unknown strike kind {clip.kind!r}")
        target = tuple(float(v) for v in target_world)
        if len(target) != 3 or not all(math.isfinite(v) for v in target):
            raise ValueError(f"target must be three finite numbers, got {target_world!r}")
        if not 0 <= start_frame <= hit_frame < clip.n_frames:
            raise ValueError(f"frames must satisfy 0 <= start {start_frame} <= hit {hit_frame} < {clip.n_frames}")
        if prepared is None or prepared.clip != clip.name or prepared.character != self.body.character.name:
            prepared = self.prepare(clip)
        rows = prepared.rows
        row_s = rows[start_frame]
        f = root_axes(row_s[3:12])
        (ox, oz), g = root_frame or self.root_frame()
        theta, x0, z0 = (fit.theta, fit.x0, fit.z0) if hasattr(fit, "theta") else fit
        c, s = math.cos(theta), math.sin(theta)
        local = (f[1], 0.0, -f[0], 0.0, 1.0, 0.0, f[0], 0.0, f[1])     # world -> clip start root frame
        r = mm(_yaw(*g), mm((c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c), local))
        wx, wz = ox + g[1] * x0 + g[0] * z0, oz - g[0] * x0 + g[1] * z0
        layer = _Layer(rows, clip.fps, start_frame, r, (row_s[0], row_s[2]), (wx, wz), prepared.contacts,
                       mids=prepared.mids)
        self._transition(layer, self.blend_in)
        limb = _LIMB_OF_KIND[clip.kind]
        st = _Strike(clip.kind, limb, self.body.points[HIT_POINT[clip.kind]], float(hit_frame),
                     float(start_frame), target, mode)
        # the approach lasts long enough for the cross-fade to end before the hit (so the hit
        # frame is the clip's own) and for the offset d to be covered at a plausible speed:
        # a clip whose hit comes sooner plays slower until it
        clip_time = (hit_frame - start_frame) / clip.fps
        d = norm(sub(target, self._hit_point(st, layer, self.body)))
        st.t0 = self.time
        st.approach = max(clip_time, self.blend_in + APPROACH_MARGIN_S, MIN_APPROACH_S, d / CORRECTION_SPEED)
        if prepared.path is not None and self._last_pos is not None:
            st.approach = self._plan_approach(st, layer, prepared.path, clip.fps, st.approach)
        st.rate = clip_time / st.approach
        self.strike_state = st
        self._gstate, self._rise_prev = {}, None
        self._spots = None

    def _plan_approach(self, st: _Strike, layer: _Layer, path, fps: float, approach: float) -> float:
        """The approach time (s, at least ``approach``) for which the strike limb's joints stay
        under :data:`APPROACH_SPEED_MAX` (or the clip's own fastest speed over the approach, if
        faster): the cross-fade from what plays, the clip slowed to fit the approach and the
        offset to the target add up (a clip already fast at its start frame, faded in while the
        offset pulls the same way, would move the foot twice as fast as any performer). The
        limb is modelled as positions: ``(1 - f) g + f c(t) + w D`` with ``g`` the limb now,
        ``c`` the clip's path placed in the world, ``f`` and ``w`` the fade and the offset's
        weight, ``D`` the offset; candidates up to :data:`APPROACH_STRETCH_MAX` times the
        approach, in one NumPy pass at the command."""
        dt = self._dt
        start, hit = st.start_frame, st.hit_frame
        clip_time = (hit - start) / fps
        if clip_time <= 0.0 or dt <= 0.0:
            return approach
        ls = self.body.leg_scale
        m = layer.yaw
        r = np.array([[m[0], m[1], m[2]], [m[3], m[4], m[5]], [m[6], m[7], m[8]]])
        ax, az = layer.anchor_src
        off = np.array([layer.anchor_world[0], 0.0, layer.anchor_world[1]]) - r @ np.array([ax * ls, 0.0, az * ls])
        i0, i1 = int(start), min(int(math.ceil(hit)) + 1, len(path))
        seg = path[i0:i1] @ r.T + off                                  # (S, K, 3) world
        own = np.linalg.norm(np.diff(seg, axis=0), axis=-1).max() * fps if len(seg) > 1 else 0.0
        limit = max(APPROACH_SPEED_MAX, own) * dt
        g = np.array([self._last_pos[j] for j in self.body.limb_joints[st.limb][1:] if j >= 0])
        d = np.subtract(st.target, self._hit_point(st, layer, self.body))
        cands = approach * np.array(APPROACH_STRETCHES)                   # (C,)
        n = int(math.ceil(cands[-1] / dt)) + 1
        t = np.arange(n + 1) * dt                                          # (N,)
        u = np.clip(t[None, :] / cands[:, None], 0.0, 1.0)                # (C, N)
        w = u * u * (3.0 - 2.0 * u)
        fb = np.clip(t / self.blend_in, 0.0, 1.0) if self.blend_in > 0 else np.ones_like(t)
        f = (fb * fb * (3.0 - 2.0 * fb))[None, :, None, None]
        phi = np.clip(u * (hit - start), 0.0, len(seg) - 1.0)             # clip frames from start
        k = np.minimum(phi.astype(int), len(seg) - 2) if len(seg) > 1 else np.zeros_like(phi, dtype=int)
        a = (phi - k)[..., None, None]
        c = seg[k] * (1.0 - a) + seg[np.minimum(k + 1, len(seg) - 1)] * a   # (C, N, K, 3)
        e = (1.0 - f) * g[None, None] + f * c + w[..., None, None] * d[None, None, None, :]
        step = np.linalg.norm(np.diff(e, axis=1), axis=-1).max(axis=(1, 2))   # (C,)
        ok = np.nonzero(step <= limit)[0]
        return float(cands[ok[0]] if len(ok) else cands[int(np.argmin(step))])

    def strike_selection(self, selection, db, *, mode: str = "fixed", root_frame=None,
                         prepared: "PreparedClip | None" = None) -> None:
        """Start the strike a :class:`vrfighter.motion.retrieval.Selection` chose (target: its request's,
        in the root frame the search was made from: ``root_frame``, default the current one)."""
        rf = root_frame or self.root_frame()
        clip = db.clips[selection.clip_index]
        self.strike(clip, selection.start_frame, selection.hit_frame, selection.alignment,
                    self.to_world(selection.request.target, rf), mode=mode, root_frame=rf, prepared=prepared)

    def set_target(self, target_world) -> None:
        """Follow mode: the target moved (world). Ignored in fixed mode or after the hit."""
        st = self.strike_state
        if st is not None and st.mode == "follow" and not st.hit_done:
            st.target = tuple(float(v) for v in target_world)

    def switch_character(self, character: Character, duration: float | None = None,
                         body: Body | None = None) -> None:
        """Switch to ``character`` now, morphing lengths over ``duration`` s (default ``morph_time``)."""
        target = body or self._bodies.get(character.name) or Body(character)
        self._bodies[character.name] = target
        start = self._current_body()
        duration = self.morph_time if duration is None else duration
        if duration <= 0:
            self.body, self._morph = target, None
        else:
            self._morph = (start, target, self.time, duration)

    # ------------------------------------------------------------------ internals

    @staticmethod
    def _positions(mi: MIClip, body: Body) -> np.ndarray:
        """Joint positions ``(F, J, 3)`` of a clip on ``body`` (its own frame, vectorised)."""
        targets = canonical_targets(body.layout, mi)
        positions = np.zeros((mi.n_frames, body.n_joints, 3))
        for j, v in targets.items():
            if not isinstance(j, str):
                positions[:, j] = v
        return positions

    def _contacts(self, mi: MIClip, fps: float, body: "Body | None" = None, positions=None):
        body = body or self.body
        if positions is None:
            positions = self._positions(mi, body)
        mask = detect_contacts(positions, body.layout, fps, floor=0.0).mask
        return [tuple(bool(x) for x in m) for m in mask]

    def _transition(self, layer: _Layer, duration: float) -> None:
        if self._last_out is not None and duration > 0:
            self._prev = self.layer
            out, src = self._last_out, self._last_src
            self._offset = [o - s for o, s in zip(out, src)]
            # elbows and knees: the offset of their directions (a swivel offset would mean
            # something else once the axis moved and its swivel reference switched)
            self._offset_mid = []
            for k in range(4):
                i, sw = ROW_LIMB + 3 * k, ROW_SWIVEL + k
                mo, ms = middle_direction(k, out[i:i + 3], out[sw]), middle_direction(k, src[i:i + 3], src[sw])
                self._offset_mid.append(None if mo is None or ms is None else sub(mo, ms))
            self._fade, self._fade_time = 0.0, duration
            self._fade_turn = [None] * 4
        else:
            self._prev, self._fade = None, 1.0
        self.layer = layer

    def _carried(self, src: list, src_m=_UNK4):
        """A row of the layer being faded out with the last correction it had riding on it, and
        its middle-joint directions (``src_m``: those of ``src``)."""
        old = [a + b for a, b in zip(src, self._offset)]
        old_m = [_UNK, _UNK, _UNK, _UNK]
        last = self._last_out
        body = self._body_now or self.body
        for k, dm in enumerate(self._offset_mid):
            i, sw = ROW_LIMB + 3 * k, ROW_SWIVEL + k
            x, y, z = src[i], src[i + 1], src[i + 2]
            m = _mid_of(src_m, k, src)
            if m is None or dm is None:
                old[sw] = src[sw]
                continue
            m = (m[0] + dm[0], m[1] + dm[1], m[2] + dm[2])
            a, b = body.limb_a[k], body.limb_b[k]
            r = smoothstep(_swivel_trust(a, b, x, y, z))
            mp = self._last_mid(k) if r < 1.0 and last is not None else None
            if mp is not None:      # a straight source limb's swivel is noise (see _apply_limb)
                mp = _carry(last[i:i + 3], old[i:i + 3], mp)
                m = (r * m[0] + (1.0 - r) * mp[0], r * m[1] + (1.0 - r) * mp[1], r * m[2] + (1.0 - r) * mp[2])
            old[sw], old_m[k] = _swivel_mid(k, old[i], old[i + 1], old[i + 2], m, src[sw])
        return old, old_m

    def _crossfade(self, prev: list, prev_m, src: list, src_m, w: float):
        """``_blend(*self._carried(prev, prev_m), src, w, ..., src_m)`` without building the
        carried row: one pass for the linear part, and the carried elbow and knee directions
        taken straight as the projections :func:`_swivel_mid` would give (their swivel angles are
        only computed where the blend falls back on them)."""
        if w <= 0.0 or w >= 1.0:
            old, old_m = self._carried(prev, prev_m)
            return _blend(old, src, w, old_m, src_m)
        u = 1.0 - w
        off = self._offset
        out = [u * (x + o) + w * y for x, o, y in zip(prev, off, src)]
        _renormalize(out)
        last = self._last_out
        body = self._body_now or self.body
        la, lb = body.limb_a, body.limb_b
        offm = self._offset_mid
        turns = self._fade_turn
        pi, atan2 = math.pi, math.atan2
        mo = [_UNK, _UNK, _UNK, _UNK]
        for k, i, i1, i2, s in _LIMB_FIELDS:
            x, y, z = prev[i], prev[i1], prev[i2]
            ox, oy, oz = x + off[i], y + off[i1], z + off[i2]
            na2 = ox * ox + oy * oy + oz * oz
            # the carried row's middle direction (as _carried) and, lazily, its swivel
            m, dm = prev_m[k], offm[k]
            if m is _UNK:
                m = _mid(k, x, y, z, prev[s])
            old_sw = None
            if m is None or dm is None:
                old_sw = prev[s]
                mak = _mid(k, ox, oy, oz, old_sw)
            else:
                mx, my, mz = m[0] + dm[0], m[1] + dm[1], m[2] + dm[2]
                if last is not None:
                    t = _swivel_trust(la[k], lb[k], x, y, z)
                    if t < 1.0:
                        mp = self._last_mid(k)
                        if mp is not None:
                            # the last output's elbow or knee, turned from its axis onto the
                            # carried one (a projection flips it beyond a quarter turn); the
                            # test of _carry first, inlined (axes under 6 degrees apart keep it)
                            # (_carry, inlined)
                            lx, ly, lz = last[i], last[i1], last[i2]
                            vx, vy, vz = mp
                            ns2 = lx * lx + ly * ly + lz * lz
                            dot = lx * ox + ly * oy + lz * oz
                            if (dot <= 0.0 or dot * dot <= 0.99 * ns2 * na2) and ns2 > 1e-24 and na2 > 1e-24:
                                kx, ky, kz = ly * oz - lz * oy, lz * ox - lx * oz, lx * oy - ly * ox
                                kk = kx * kx + ky * ky + kz * kz
                                nn2 = ns2 * na2
                                if kk > 1e-18 * nn2:
                                    sk = 1.0 / _sqrt(nn2)
                                    c = dot * sk
                                    d = (kx * vx + ky * vy + kz * vz) * (1.0 - c) / kk
                                    vx, vy, vz = (vx * c + (ky * vz - kz * vy) * sk + kx * d,
                                                  vy * c + (kz * vx - kx * vz) * sk + ky * d,
                                                  vz * c + (kx * vy - ky * vx) * sk + kz * d)
                            r = t * t * (3.0 - 2.0 * t) if t > 0.0 else 0.0
                            q = 1.0 - r
                            mx, my, mz = r * mx + q * vx, r * my + q * vy, r * mz + q * vz
                mak = None
                if na2 > 1e-24:              # m's part perpendicular to the carried axis
                    d = (mx * ox + my * oy + mz * oz) / na2
                    ex, ey, ez = mx - d * ox, my - d * oy, mz - d * oz
                    en = _sqrt(ex * ex + ey * ey + ez * ez)
                    if en >= 1e-6:
                        mak = (ex / en, ey / en, ez / en)
                if mak is None:
                    old_sw = prev[s]
                    mak = _mid(k, ox, oy, oz, old_sw)
            mbk = src_m[k]
            if mbk is _UNK:
                mbk = _mid(k, src[i], src[i1], src[i2], src[s])
            # the limb turns on the great-circle arc from the carried axis to the clip's (its
            # length blends linearly), and the elbow or knee directions turn with it: a linear
            # blend of two axes far apart (an arm reaching up, the guard's pointing down) would
            # pass near zero length, where the elbow whips round
            bx, by, bz = src[i], src[i1], src[i2]
            nb2 = bx * bx + by * by + bz * bz
            dot = ox * bx + oy * by + oz * bz
            # the angle's sine over _ARC_SINE (its cosine under _ARC_COS2) first: no cross
            # product, sqrt or trig for axes nearer than that
            if (dot <= 0.0 or dot * dot < _ARC_COS2 * na2 * nb2) and na2 > 1e-24 and nb2 > 1e-24:
                kx, ky, kz = oy * bz - oz * by, oz * bx - ox * bz, ox * by - oy * bx
                kn = _sqrt(kx * kx + ky * ky + kz * kz)
                na, nb = _sqrt(na2), _sqrt(nb2)
                nab = na * nb
                sn, cs = kn / nab, dot / nab                  # sine and cosine of the angle
                t1 = w * atan2(kn, dot)
                c1, s1 = _cos(t1), _sin(t1)
                # the arc's point (slerp of the unit axes, the length blended linearly) as
                # pa a + pb b: cos t1 a^ + sin t1 (k^ x a^), where k^ x a^ = (b^ - cs a^) / sn
                q = s1 / sn
                f = u * na + w * nb
                pa, pb = f * (c1 - q * cs) / na, f * q / nb
                # the elbow or knee directions turn about k^ = k / kn (Rodrigues, inlined): the
                # old one by t1, the new one by t1 - th
                ik_ = 1.0 / kn
                ik2 = ik_ * ik_
                c2, s2 = c1 * cs + s1 * sn, s1 * cs - c1 * sn     # cos, sin of t1 - th
                # between _ARC_SINE and twice it the arc takes over from the linear blend smoothly
                # (beyond, h = 1 and g = 0 give the arc's floats exactly)
                h = (sn - _ARC_SINE) * _INV_ARC_SINE
                h = 1.0 if h >= 1.0 else h * h * (3.0 - 2.0 * h)
                g = 1.0 - h
                pa, pb = h * pa, h * pb
                out[i] = g * out[i] + pa * ox + pb * bx
                out[i1] = g * out[i1] + pa * oy + pb * by
                out[i2] = g * out[i2] + pa * oz + pb * bz
                if mak is not None:
                    vx, vy, vz = mak
                    sk = s1 * ik_
                    d = (kx * vx + ky * vy + kz * vz) * (1.0 - c1) * ik2
                    mak = (g * vx + h * (vx * c1 + (ky * vz - kz * vy) * sk + kx * d),
                           g * vy + h * (vy * c1 + (kz * vx - kx * vz) * sk + ky * d),
                           g * vz + h * (vz * c1 + (kx * vy - ky * vx) * sk + kz * d))
                if mbk is not None:
                    vx, vy, vz = mbk
                    sk = s2 * ik_
                    d = (kx * vx + ky * vy + kz * vz) * (1.0 - c2) * ik2
                    mbk = (g * vx + h * (vx * c2 + (ky * vz - kz * vy) * sk + kx * d),
                           g * vy + h * (vy * c2 + (kz * vx - kx * vz) * sk + ky * d),
                           g * vz + h * (vz * c2 + (kx * vy - ky * vx) * sk + kz * d))
            x, y, z = out[i], out[i1], out[i2]
            n = _sqrt(x * x + y * y + z * z)
            fallback = n <= 1e-12 or mak is None or mbk is None
            if not fallback:
                # the swivel reference of the blended axis
                rx, ry, rz, qx, qy, qz = _frame_of(k, x / n, y / n, z / n)
                vx, vy, vz = mak
                xa, ya = vx * rx + vy * ry + vz * rz, vx * qx + vy * qy + vz * qz
                vx, vy, vz = mbk
                xb, yb = vx * rx + vy * ry + vz * rz, vx * qx + vy * qy + vz * qz
                fallback = xa * xa + ya * ya < 1e-8 or xb * xb + yb * yb < 1e-8
            if fallback:
                if old_sw is None:
                    old_sw = _swivel_mid(k, ox, oy, oz, (mx, my, mz), prev[s])[0]
                out[s] = old_sw + w * ((src[s] - old_sw + pi) % _TWO_PI - pi)
                continue
            ta = atan2(ya, xa)
            d = (atan2(yb, xb) - ta + pi) % _TWO_PI - pi
            dp = turns[k]
            if dp is not None and abs(d - dp) > pi:     # keep turning the way it turned (no flip at a half turn)
                d += _TWO_PI if dp > d else -_TWO_PI
            turns[k] = d
            t = out[s] = ta + w * d
            c, sn = _cos(t), _sin(t)
            mo[k] = (c * rx + sn * qx, c * ry + sn * qy, c * rz + sn * qz)
        return out, mo

    def _current_body(self) -> Body:
        if self._morph is None:
            return self.body
        start, end, t0, dur = self._morph
        u = (self.time - t0) / dur
        if u >= 1.0:
            self.body, self._morph = end, None
            return end
        if u <= 0.0:
            return start
        from .characters import morph as morph_character
        alpha = smoothstep(u)
        return start.between(end, alpha, morph_character(start.character, end.character, alpha))

    # ------------------------------------------------------------------ the frame

    def step(self, dt: float) -> Pose:
        """Advance ``dt`` seconds and return the adapted pose."""
        old_body = self._body_now or self.body
        self._dt = dt
        self.time += dt
        body = self._current_body()
        self._body_now = body
        ls = body.leg_scale
        st = self.strike_state
        layer = self.layer
        hit_now = False
        if st is not None and not st.hit_done:
            if self.time >= st.t0 + st.approach - 1e-9 or layer.frame + dt * layer.fps * st.rate >= st.hit_frame:
                layer.frame = st.hit_frame          # play the hit frame itself
                hit_now = True
            else:
                layer.advance(dt * st.rate)
        else:
            layer.advance(dt)
        if self._prev is not None:
            self._prev.advance(dt)
            self._fade = min(1.0, self._fade + dt / self._fade_time)
        # foot pins scale with the character about the strike's anchor
        if old_body is not body and abs(old_body.leg_scale - ls) > 0:
            self._scale_feet(ls / old_body.leg_scale, layer.anchor_world)

        # 1. sample and blend
        src, src_m = layer.sample_mids(ls)
        if self._prev is not None and self._fade < 1.0:
            row, row_m = self._crossfade(*self._prev.sample_mids(ls), src, src_m, smoothstep(self._fade))
        else:
            self._prev = None
            row, row_m = src, src_m
        sx, sz = self._shift             # the balance shift so far (see _balance); ``row`` is fresh
        if sx != 0.0 or sz != 0.0:
            row[0] += sx / ls
            row[2] += sz / ls
        self._last_src = row             # the cross-fade's offsets are of the IK, the shift stays
        row = list(row)
        self._rm = list(row_m)           # middle directions of ``row`` as the IK changes it
        dec = body.decoder
        pos = dec.positions_from_row(row, CHAIN_VERTICES, CHAIN_VERTICES, self._rm)

        # 2. feet: pins and pelvis drop
        pins = self._update_pins(body, pos, layer, dt, st)
        drop = self._pelvis_drop(body, pos, pins)
        if drop > 0.0:
            row[1] -= drop / ls
            pos = {j: (p[0], p[1] - drop, p[2]) for j, p in pos.items()}

        # 3-4. constraint and IK
        effector = target = None
        reached, groups = True, ()
        if st is not None:
            e = pos[st.effector]
            p = (e[0], e[1] + drop, e[2])
            w = self._weight(st, layer)
            if hit_now:
                target = st.target
            elif w > 0.0 or self._gstate or self._rise_prev is not None:     # a lean still unwinding
                target = self._limb_target(st, layer, body, pos, p, drop, w)
            if target is not None:
                pos, reached, groups = self._reach(body, row, pos, st, target)
                if self.balance and pins:
                    pos, reached = self._balance(body, row, pos, st, target, pins, reached)
            effector = pos[st.effector]
        elif self.balance and pins:
            pos, _ = self._balance(body, row, pos, None, None, pins, True)

        # 5. planted legs last
        for side, pin in pins.items():
            if st is not None and st.limb == 2 + side:
                continue
            pos = self._solve_leg(body, row, pos, side, pin)

        self._last_out = row
        self._last_pos = pos
        self._lmids = self._rm
        if hit_now:
            st.hit_done = True
            st.hit_groups = groups
            err = norm(sub(effector, st.target))
            self.hits.append(HitEvent(self.time, st.target, effector, err, reached, groups))
        state = "idle" if st is None else "strike"
        pose = Pose(pos, row, body, self.time, state, effector, target, hit_now, reached, groups)
        self._schedule(layer)
        return pose

    def _schedule(self, layer: _Layer) -> None:
        """Blend out to the guard near the clip's end; the strike is over when the clip is."""
        if self.strike_state is None:
            return
        remaining = (layer.last - layer.frame) / layer.fps
        if remaining <= self.blend_out:
            last = layer.sample((self._body_now or self.body).leg_scale, float(layer.last))
            guard, self._spots = self._guard_on_feet(last)
            self._transition(guard, max(remaining, 1e-3))
            self.strike_state = None
            self._gstate, self._rise_prev = {}, None

    def _weight(self, st: _Strike, layer: _Layer) -> float:
        f = layer.frame
        fps = layer.fps
        if not st.hit_done:
            return smoothstep((self.time - st.t0) / st.approach)
        return 1.0 - smoothstep((f - st.hit_frame) / (RECOVERY_S * fps))

    def _hit_point(self, st: _Strike, layer: _Layer, body: Body):
        if st.p_hit is None or st.p_hit_ls != body.leg_scale:
            row = layer.sample(body.leg_scale, st.hit_frame)
            pos = body.decoder.positions_from_row(row, CHAIN_VERTICES, CHAIN_VERTICES)
            st.p_hit = pos[st.effector]
            st.root_hit = pos[self._limb_root(body, st.limb)]
            st.p_hit_ls = body.leg_scale
        return st.p_hit

    @staticmethod
    def _limb_root(body: Body, limb: int) -> int:
        return body.points[("left_shoulder", "right_shoulder", "left_hip", "right_hip")[limb]]

    def _limb_target(self, st: _Strike, layer: _Layer, body: Body, pos, p, drop, w):
        """The constraint's target for the effector at weight ``w`` (before and after the hit):
        the offset from the clip's hit point to the target, taken as a rotation and stretch of
        the limb about its root (those that take the hit frame's limb onto the target, weighted
        by ``w``) rather than as a world offset: a world offset added to a chambered leg or a
        retracting arm can pull its end through its root (the knee or elbow then folds and
        whips round in a frame or two); the rotation keeps the limb's own bend. The balance
        shift so far (in ``p``, not in the hit point) is taken off with the same weight, so the
        frame before the hit lands where the hit frame does. After a hit that the limb alone
        reached, the stretch alone must not call for the body groups."""
        ph = self._hit_point(st, layer, body)
        rh = st.root_hit
        u1, u2 = sub(ph, rh), sub(st.target, rh)
        n1, n2 = norm(u1), norm(u2)
        sx, sz = self._shift
        r = pos[body.limb_roots[st.limb]]
        r = (r[0], r[1] + drop, r[2])
        v = sub(p, r)
        if n1 < 1e-9 or n2 < 1e-9:
            d = sub(st.target, ph)
            return (p[0] + w * (d[0] - sx), p[1] + w * d[1], p[2] + w * (d[2] - sz))
        axis = cross(u1, u2)
        na = norm(axis)
        if na > 1e-12:
            v = mv(axis_angle((axis[0] / na, axis[1] / na, axis[2] / na),
                                    w * math.atan2(na, dot(u1, u2))), v)
        # a shorter limb at the hit shrinks the limb by a factor (which slows it); a longer one
        # lengthens it by a length (a factor would amplify the clip's own extension speed)
        nv = norm(v)
        if n2 <= n1 or nv < 1e-9:
            k = (n2 / n1) ** w
        else:
            k = 1.0 + w * (n2 - n1) / nv
        ex, ey, ez = k * v[0] - w * sx, k * v[1], k * v[2] - w * sz
        # the body groups are called for only as far as the target itself needs them, weighted
        # by w: the stretch of a limb that straightens after the hit must not call them
        reach = ik.REACH * (body.limb_a[st.limb] + body.limb_b[st.limb])
        tx, ty, tz = st.target
        need = _sqrt((tx - r[0]) ** 2 + (ty - r[1]) ** 2 + (tz - r[2]) ** 2)
        # (just inside the reach: a goal on the sphere itself may test as out of reach on
        # rounding alone and call a body-group solve that turns nothing)
        most = reach + w * (need - reach) if need > reach else reach * (1.0 - 1e-12)
        e = _sqrt(ex * ex + ey * ey + ez * ez)
        if e > most:
            ex, ey, ez = ex * most / e, ey * most / e, ez * most / e
        return (r[0] + ex, r[1] + ey, r[2] + ez)

    def _update_pins(self, body: Body, pos, layer: _Layer, dt: float, st) -> dict:
        out = {}
        contacts = layer.contacts[min(int(round(layer.frame)), layer.last)]
        for side, (j_ankle, j_toe, j_tip) in enumerate(body.feet):
            if st is not None and st.limb == 2 + side:
                self._pins.pop(side, None)
                continue
            pin = self._pins.get(side)
            contact = contacts[side]
            if contact and pin is not None and not pin.free:
                out[side] = pin
            elif contact and min(pos[j_toe][1], pos[j_tip][1]) < FOOT_LOW_M and (pin is None or pin.free):
                pin = self._pins[side] = _Pin(pos[j_ankle])
                out[side] = pin
            elif pin is not None:
                if not pin.free:
                    pin.free, pin.release = True, FOOT_RELEASE_S
                pin.release -= dt
                if pin.release <= 0.0:
                    del self._pins[side]
                else:
                    out[side] = pin
        if self._walking or (st is None and self._spots is not None):
            self._walk(out)
        return out

    def _scale_feet(self, k: float, anchor) -> None:
        """Foot pins, steps and guard spots scaled by ``k`` about ``anchor`` (world x, z) and the
        floor, as a morph scales the layers' displacements."""
        ax, az = anchor

        def scaled(p):
            return (ax + (p[0] - ax) * k, p[1] * k, az + (p[2] - az) * k)

        for pin in self._pins.values():
            pin.point = scaled(pin.point)
            if pin.step is not None:
                a, b, t0, duration = pin.step
                pin.step = (scaled(a), scaled(b), t0, duration)
        if self._spots is not None:
            self._spots = {side: scaled(p) for side, p in self._spots.items()}

    def _walk(self, pins: dict) -> None:
        """After a strike, the feet walk onto the guard's stance (:meth:`_guard_on_feet`): with
        both feet planted, the one farthest from its guard spot steps there if it is more than
        :data:`STEP_MIN_M` away (one foot at a time); a step under way moves its pin along the
        floor (smoothstep, at :data:`STEP_SPEED` on average) lifted by up to :data:`STEP_LIFT_M`
        at mid-step. Once both stand on their spots there is nothing left to walk."""
        moving = False
        for pin in self._pins.values():
            if pin.step is None:
                continue
            (x0, y0, z0), (x1, y1, z1), t0, duration = pin.step
            u = (self.time - t0) / duration
            if u >= 1.0:
                pin.point, pin.step = (x1, y1, z1), None
                continue
            moving = True
            s = smoothstep(u)
            lift = min(STEP_LIFT_M, 0.5 * math.hypot(x1 - x0, z1 - z0)) * math.sin(math.pi * u)
            pin.point = (x0 + s * (x1 - x0), y0 + s * (y1 - y0) + lift, z0 + s * (z1 - z0))
        self._walking = moving
        spots = self._spots
        if moving or spots is None or self.strike_state is not None or len(pins) < 2 or any(p.free for p in pins.values()):
            return
        far, side = max((_floor_dist(spots[side], pin.point), side) for side, pin in pins.items())
        if far <= STEP_MIN_M:
            self._spots = None
            return
        pin = pins[side]
        pin.step = (pin.point, spots[side], self.time, min(STEP_S_MAX, max(STEP_S_MIN, far / STEP_SPEED)))
        self._walking = True

    def _pelvis_drop(self, body: Body, pos, pins) -> float:
        drop = 0.0
        p = body.points
        for side, pin in pins.items():
            hip = pos[p["left_hip" if side == 0 else "right_hip"]]
            reach = ik.REACH * (body.limb_a[2 + side] + body.limb_b[2 + side])
            vx, vy, vz = sub(hip, pin.point)
            if vx * vx + vy * vy + vz * vz <= reach * reach:
                continue
            disc = reach * reach - vx * vx - vz * vz
            need = vy - math.sqrt(disc) if disc >= 0 else vy
            if pin.free:
                need *= pin.release / FOOT_RELEASE_S
            drop = max(drop, need)
        return drop

    def _limb_frame(self, row, limb):
        """The parent frame (world) of limb ``limb`` in ``row``: the pelvis frame of a leg, the
        chest frame (pelvis frame @ chest rotation) of an arm. The arm's reach, its IK and the
        balance test ask for the same chest frame within a frame: it is kept until the row's
        frames change (the body groups turn them)."""
        if limb >= 2:
            return tuple(row[3:12])
        frames = row[3:21]
        if frames != self._chest[0]:
            self._chest = (frames, mm(frames[:9], frames[9:]))
        return self._chest[1]

    def _last_mid(self, k):
        """Middle-joint direction of limb ``k`` in the last output row (computed once per frame)."""
        m = self._lmids
        if m is None:
            m = self._lmids = [_UNK] * 4
        d = m[k]
        if d is _UNK:
            d = m[k] = _mid_of(m, k, self._last_out)
        return d

    def _apply_limb(self, body: Body, row, pos, limb: int, n) -> dict:
        """Write limb ``limb``'s normalized vector ``n`` into ``row`` and move its joints in ``pos``
        (in place; returned for convenience)."""
        _, i, i1, i2, sw = _LIMB_FIELDS[limb]
        x, y, z = row[i], row[i1], row[i2]
        m = self._rm[limb]
        if m is _UNK:
            m = _mid(limb, x, y, z, row[sw])
        if m is not None and self._last_out is not None:
            # the elbow or knee plane of a (nearly) straight source limb is noise that a bent
            # adapted limb would show as a flip: lean on the last output's plane instead
            t = _swivel_trust(body.limb_a[limb], body.limb_b[limb], x, y, z)
            if t < 1.0:
                mp = self._last_mid(limb)
                if mp is not None:
                    r = t * t * (3.0 - 2.0 * t) if t > 0.0 else 0.0
                    q = 1.0 - r
                    m = (r * m[0] + q * mp[0], r * m[1] + q * mp[1], r * m[2] + q * mp[2])
        nx, ny, nz = n
        s, md = _swivel_mid(limb, nx, ny, nz, m, row[sw])
        self._rm[limb] = md
        row[sw] = s
        row[i], row[i1], row[i2] = nx, ny, nz
        j0, j1, j2, j3, tip = body.limb_joints[limb]
        frame = self._limb_frame(row, limb) if limb < 2 else row[3:12]
        if md is _UNK:
            mid, end = body.decoder._limb(limb, pos[j0], frame, nx, ny, nz, s)
        else:
            mid, end = _limb_joints(body.decoder.limbs[limb], pos[j0], frame, nx, ny, nz, md)
        ex, ey, ez = end
        ox, oy, oz = pos[j2]
        dx, dy, dz = ex - ox, ey - oy, ez - oz     # the distal joints ride along with the end
        pos[j1], pos[j2] = mid, end
        qx, qy, qz = pos[j3]
        pos[j3] = (qx + dx, qy + dy, qz + dz)
        if tip >= 0:
            qx, qy, qz = pos[tip]
            pos[tip] = (qx + dx, qy + dy, qz + dz)
        return pos

    def _reach(self, body: Body, row, pos, st: _Strike, target):
        limb = st.limb
        p = body.points
        side = ("left", "right")[limb % 2]
        root_joint = p[f"{side}_shoulder"] if limb < 2 else p[f"{side}_hip"]
        a, b = body.limb_a[limb], body.limb_b[limb]
        n, reached, _ = ik.limb_reach(pos[root_joint], self._limb_frame(row, limb), target, a, b)
        gs = self._gstate
        if reached and not gs and self._rise_prev is None:
            return self._strike_limb(body, row, pos, limb, n, True, ())
        # hybrid CCD over body groups, each group's angle within GROUP_RATE of the last frame's
        # (it grows at most that fast, and unwinds no faster about the axis it had)
        rate = GROUP_RATE * self._dt
        lim = _GROUP_LIMITS
        if limb < 2:
            names = (("clavicle", p[f"{side}_clavicle"], lim["clavicle"]), ("spine", p["spine_base"], lim["spine"]),
                     ("pelvis", p["pelvis"], lim["pelvis"]))
        else:
            names = (("pelvis", p[("right_hip", "left_hip")[limb % 2]], lim["pelvis_kick"]),)
        groups = []
        for name, joint, limit in names:
            prev = gs.get(name)
            if prev is None:
                groups.append(ik.Group(name, pos[joint], min(limit, rate)))
            else:
                groups.append(ik.Group(name, pos[joint], min(limit, prev[0] + rate), prev[0] - rate, prev[1]))
        carried = {"root": pos[p["pelvis"]]}
        reach = ik.REACH * (a + b)
        _, _, _ = ik.reach_with_groups(pos[root_joint], target, reach, groups, carried)
        gs.clear()
        for g in groups:
            x, y, z = g.spin
            t = _sqrt(x * x + y * y + z * z)
            if t > 1e-6:
                gs[g.name] = (t, (x / t, y / t, z / t))
        used = tuple(g.name for g in groups if g.used > 0)
        ankles = {k: pos[p[f"{x}_ankle"]] for k, x in ((2, "left"), (3, "right")) if k != limb}
        if used:
            self._write_groups(body, row, groups, carried["root"], limb)
            pos = body.decoder.positions_from_row(row, CHAIN_VERTICES, CHAIN_VERTICES, self._rm)
            if "pelvis" in used:     # the lean is of the body above the legs: feet stay put
                for k, ankle in ankles.items():
                    n2, _, _ = ik.limb_reach(pos[p[("left_hip", "right_hip")[k - 2]]], tuple(row[3:12]), ankle,
                                             body.limb_a[k], body.limb_b[k])
                    pos = self._apply_limb(body, row, pos, k, n2)
        if limb >= 2:
            pos, rose = self._rise(body, row, pos, limb, target, reach, ankles)
            if rose:
                used += ("rise",)
        n, reached, _ = ik.limb_reach(pos[root_joint], self._limb_frame(row, limb), target, a, b)
        return self._strike_limb(body, row, pos, limb, n, reached, used)

    def _strike_limb(self, body: Body, row, pos, limb: int, n, reached: bool, used):
        """:meth:`_apply_limb` for the strike limb, its elbow or knee moving at most
        :data:`MIDDLE_JOINT_SPEED`: near full extension the middle joint moves without bound for
        a limb that straightens (or bends) at a finite rate, so a strike stretched onto a target
        beyond the clip's own reach (a target set for a bigger character, a switch mid-strike)
        would snap straight in one frame. The limb's length then changes from the last frame's
        only as far as that speed allows (bisection on the length, the direction kept); the
        strike misses by what is left. Returns ``(pos, reached, used)`` as :meth:`_reach`."""
        pos = self._apply_limb(body, row, pos, limb, n)
        last = self._last_pos
        if last is None:
            return pos, reached, used
        j0, j1 = body.limb_joints[limb][:2]
        lim = MIDDLE_JOINT_SPEED * self._dt
        mid, q = pos[j1], last[j1]
        if (mid[0] - q[0]) ** 2 + (mid[1] - q[1]) ** 2 + (mid[2] - q[2]) ** 2 <= lim * lim:
            return pos, reached, used
        md = self._rm[limb]
        i = ROW_LIMB + 3 * limb
        old = self._last_out
        l0 = _sqrt(old[i] ** 2 + old[i + 1] ** 2 + old[i + 2] ** 2)
        nx, ny, nz = n
        l1 = _sqrt(nx * nx + ny * ny + nz * nz)
        if type(md) is not tuple or l1 <= 1e-9:
            return pos, reached, used
        frame = mm(row[3:12], row[12:21]) if limb < 2 else row[3:12]
        lengths, p0 = body.decoder.limbs[limb], pos[j0]
        lo, hi = 0.0, 1.0
        for _ in range(8):
            s = 0.5 * (lo + hi)
            k = (l0 + s * (l1 - l0)) / l1
            mid = _limb_joints(lengths, p0, frame, nx * k, ny * k, nz * k, md)[0]
            if (mid[0] - q[0]) ** 2 + (mid[1] - q[1]) ** 2 + (mid[2] - q[2]) ** 2 <= lim * lim:
                lo = s
            else:
                hi = s
        k = (l0 + lo * (l1 - l0)) / l1
        return self._apply_limb(body, row, pos, limb, (nx * k, ny * k, nz * k)), False, used

    def _rise(self, body: Body, row, pos, limb: int, target, reach: float, ankles):
        """The last group of a kick: the body above the legs translates towards the target
        (the support leg extends, its foot stays put) by what the kicking leg still lacks, as far
        as the support leg reaches."""
        p = body.points
        hip = pos[p[("left_hip", "right_hip")[limb - 2]]]
        v = sub(target, hip)
        dist = norm(v)
        miss = dist - reach
        k = 5 - limb
        sh = pos[p[("left_hip", "right_hip")[k - 2]]]
        ankle = ankles[k]
        ls_reach = ik.REACH * (body.limb_a[k] + body.limb_b[k])
        if miss > 1e-9:
            u = (v[0] / dist, v[1] / dist, v[2] / dist)
            # the support hip goes where the kick wants it, projected back onto the support leg's
            # reach about its (planted) ankle; at most RISE_MAX of the support leg
            t = min(miss, RISE_MAX * ls_reach)
            gx, gy, gz = sh[0] + u[0] * t - ankle[0], sh[1] + u[1] * t - ankle[1], sh[2] + u[2] * t - ankle[2]
            g = math.sqrt(gx * gx + gy * gy + gz * gz)
            if g > ls_reach:
                gx, gy, gz = gx * ls_reach / g, gy * ls_reach / g, gz * ls_reach / g
            dx, dy, dz = ankle[0] + gx - sh[0], ankle[1] + gy - sh[1], ankle[2] + gz - sh[2]
        else:
            dx = dy = dz = 0.0
        # within RISE_SPEED of the last frame's rise (it grows and settles at a bounded speed)
        px, py, pz = self._rise_prev or (0.0, 0.0, 0.0)
        ex, ey, ez = dx - px, dy - py, dz - pz
        e = math.sqrt(ex * ex + ey * ey + ez * ez)
        step = RISE_SPEED * self._dt
        if e > step:
            dx, dy, dz = px + ex * step / e, py + ey * step / e, pz + ez * step / e
            gx, gy, gz = sh[0] + dx - ankle[0], sh[1] + dy - ankle[1], sh[2] + dz - ankle[2]
            g = math.sqrt(gx * gx + gy * gy + gz * gz)
            if g > ls_reach:
                gx, gy, gz = gx * ls_reach / g, gy * ls_reach / g, gz * ls_reach / g
                dx, dy, dz = ankle[0] + gx - sh[0], ankle[1] + gy - sh[1], ankle[2] + gz - sh[2]
        if dx * dx + dy * dy + dz * dz < 1e-18:
            self._rise_prev = None
            return pos, False
        self._rise_prev = (dx, dy, dz)
        ls = body.leg_scale
        row[0] += dx / ls
        row[1] += dy / ls
        row[2] += dz / ls
        pos = {j: (x + dx, y + dy, z + dz) for j, (x, y, z) in pos.items()}
        n2, _, _ = ik.limb_reach(pos[p[("left_hip", "right_hip")[k - 2]]], tuple(row[3:12]), ankle,
                                 body.limb_a[k], body.limb_b[k])
        return self._apply_limb(body, row, pos, k, n2), True

    def _write_groups(self, body: Body, row, groups, root, limb) -> None:
        ls = body.leg_scale
        fp = tuple(row[3:12])
        cr = tuple(row[12:21])
        fc = mm(fp, cr)
        r_pel = ik.world_rotation_of(groups, "pelvis")
        r_ch = ik.world_rotation_of(groups, "chest")
        r_cl = ik.world_rotation_of(groups, "clavicle")
        fp2 = mm(r_pel, fp)
        q = mtm(fp2, mm(r_ch, fp))
        row[3:12] = fp2
        row[12:21] = mm(q, cr)
        for k in range(21, 21 + 3 * CHAIN_VERTICES, 3):
            row[k:k + 3] = mv(q, row[k:k + 3])
        row[0], row[1], row[2] = root[0] / ls, root[1] / ls, root[2] / ls
        if limb < 2:
            fc2 = mm(r_ch, fc)
            i = ROW_CLAVICLE + 3 * limb
            world = mv(r_cl, mv(fc, row[i:i + 3]))
            row[i:i + 3] = mtv(fc2, world)

    def _balance(self, body: Body, row, pos, st, target, pins, reached):
        """The balance step. The pose arrives carrying the shift so far (see :meth:`step`: added
        to the row before decoding, so that pins and the pelvis drop see the feet where they
        will be drawn); the shift's goal is taken on the unshifted pose, as an absolute shift,
        and the shift moves towards it at a bounded speed. The change takes effect from the next
        frame on (it rides on that frame's row for free; a lag of one frame of a few mm/frame),
        and waits when it would cost a strike its reach."""
        supports = [pin.point for pin in pins.values() if not pin.free and pin.step is None]
        bx, bz = self._shift
        cx, cy, cz = ik.center_of_mass(pos, body.mass)
        wx, wz = ik.balance_shift((cx - bx, cy, cz - bz), supports, BALANCE_RADIUS_M)
        # the shift follows its goal at a bounded speed: the support changes when a foot lands
        step = BALANCE_SPEED * self._dt
        ex, ez = wx - bx, wz - bz
        e = math.hypot(ex, ez)
        if e > step:
            ex, ez = ex * step / e, ez * step / e
        if ex == 0.0 and ez == 0.0:
            return pos, reached
        if st is not None and reached:
            limb = st.limb
            r = pos[body.limb_roots[limb]]
            _, ok, _ = ik.limb_reach((r[0] + ex, r[1], r[2] + ez), self._limb_frame(row, limb), target,
                                     body.limb_a[limb], body.limb_b[limb])
            if not ok:      # balance must not cost the hit: the shift waits
                return pos, reached
        self._shift = (bx + ex, bz + ez)
        return pos, reached

    def _solve_leg(self, body: Body, row, pos, side: int, pin: _Pin):
        limb = 2 + side
        ankle = pos[body.feet[side][0]]
        gx, gy, gz = pin.point
        if pin.free:
            u = smoothstep(1.0 - pin.release / FOOT_RELEASE_S)
            gx, gy, gz = gx + u * (ankle[0] - gx), gy + u * (ankle[1] - gy), gz + u * (ankle[2] - gz)
        dx, dy, dz = gx - ankle[0], gy - ankle[1], gz - ankle[2]
        if dx * dx + dy * dy + dz * dz < _PIN_TOL2:     # already on its pin (0.1 mm)
            return pos
        n, _, _ = ik.limb_reach(pos[body.limb_roots[limb]], row[3:12], (gx, gy, gz), body.limb_a[limb], body.limb_b[limb])
        return self._apply_limb(body, row, pos, limb, n)


def _spots_of(layer: _Layer, ankles, ls: float) -> dict:
    """Where ``layer`` puts the ankles ``ankles`` (per side, decoded from its first row at leg
    scale ``ls``, the row's own frame): side -> world point (floor placement as
    :meth:`_Layer.sample_mids`, height as decoded)."""
    m, (ax, az), (ox, oz) = layer.yaw, layer.anchor_src, layer.anchor_world
    out = {}
    for side, (x, y, z) in enumerate(ankles):
        dx, dz = x - ax * ls, z - az * ls
        out[side] = (ox + m[0] * dx + m[2] * dz, y, oz + m[6] * dx + m[8] * dz)
    return out


def _floor_dist(p, q) -> float:
    """Distance of two points on the floor (x, z), m."""
    return math.hypot(p[0] - q[0], p[2] - q[2])


__all__ = ["Adapter", "Body", "Pose", "HitEvent", "PreparedClip", "guard_loop", "blend_rows", "rows_of", "unpack", "resample_chain",
           "root_axes", "CHAIN_VERTICES", "ROW_LENGTH", "BLEND_IN_S", "BLEND_OUT_S", "RECOVERY_S", "MORPH_S",
           "BALANCE_RADIUS_M", "GROUP_LIMITS_DEG"]
