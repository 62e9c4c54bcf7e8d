"""Inverse kinematics on the morphology-independent representation, in plain floats.

Two solvers, both written for one pose per call (the per-frame path; see
``../shared/docs/anchors.md``: plain floats are ~15x faster than NumPy on scalars):

- :func:`limb_reach`: the analytic limb. A limb of the representation is the normalized vector
  ``n = (p2 - p0) / (a + b)`` in its parent body frame plus a swivel angle; reaching a target
  ``X`` is therefore immediate: ``n = F^T (X - p0) / (a + b)``, the swivel kept (so the elbow or
  knee never flips). When ``|X - p0|`` exceeds the reach, the limb points at ``X`` at full reach
  (``REACH`` of ``a + b``, a hair short of straight so the middle joint stays defined).
- :func:`reach_with_groups`: the hybrid cyclic-coordinate-descent over **body groups** when the
  limb alone cannot reach. Each group is a rigid rotation of a subtree about its pivot (clavicle
  about its sternal end, upper body about the spine base, pelvis lean about the root or the
  support hip) and carries the limb's root ``s`` with it. Per group and pass the rotation is the
  *smallest* one (towards the target direction, about the pivot) that brings ``s`` within reach
  of ``X``, capped by what is left of the group's angle limit: on the great circle of ``s`` about
  pivot ``c``, ``|X - s'(t)|`` falls monotonically with the angle ``t``, and
  ``|X - s'|^2 = |X - c|^2 + r^2 - 2 |X - c| r cos(phi - t)`` gives ``t`` in closed form. Distal
  groups go first; passes repeat until reached or no progress. The caller then writes the
  accumulated world rotations back into the representation (:func:`group_fields`).
- :func:`center_of_mass` and :func:`balance_shift` for the balance step (segment masses after
  Winter's table).

Matrices are row-major 9-tuples; vectors 3-tuples; metres, radians.
"""

from __future__ import annotations

import math

from vrfighter.geom.mat3 import IDENTITY, mm, mv
from vrfighter.geom.rotation import axis_angle
from vrfighter.geom.vec3 import add, cross, dot, norm, sub

REACH = 0.9995
"""Fraction of ``a + b`` a limb extends to at most (straight limbs have no defined swivel)."""


# ----------------------------------------------------------------------------- small float kernels

def rotate_about(point, pivot, r):
    """``pivot + r (point - pivot)``."""
    return add(pivot, mv(r, sub(point, pivot)))


# ----------------------------------------------------------------------------- the analytic limb

def limb_reach(p0, frame, target, a: float, b: float):
    """The normalized limb vector (parent-frame coordinates) that puts the limb's end on ``target``.

    ``p0``: the limb root (shoulder, hip), world; ``frame``: the parent body frame (chest for
    arms, pelvis for legs), row-major world matrix; ``a``, ``b``: the segment lengths.
    Returns ``(n, reached, miss)``: ``n`` with ``|n| <= REACH``; ``reached`` when the end lands
    on the target; ``miss`` the distance left (m, 0 when reached). A target nearer than
    ``|a - b|`` (the folded limb) is reached as near as the limb can fold.
    """
    px, py, pz = p0
    tx, ty, tz = target
    x, y, z = tx - px, ty - py, tz - pz
    f0, f1, f2, f3, f4, f5, f6, f7, f8 = frame
    dx = f0 * x + f3 * y + f6 * z        # frame^T (target - p0)
    dy = f1 * x + f4 * y + f7 * z
    dz = f2 * x + f5 * y + f8 * z
    total = a + b
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    reach = REACH * total
    if dist <= reach:
        lo = abs(a - b)
        if dist >= lo or dist < 1e-12:
            return (dx / total, dy / total, dz / total), dist >= lo, (0.0 if dist >= lo else lo - dist)
        k = lo / dist / total
        return (dx * k, dy * k, dz * k), False, lo - dist
    k = reach / dist / total
    return (dx * k, dy * k, dz * k), False, dist - reach


# ----------------------------------------------------------------------------- body groups

class Group:
    """One body group of the hybrid solver: a name, its pivot (world), its angle limit (rad) and
    its depth (0 the most distal); ``used`` accumulates the angle spent across passes.

    ``floor`` and ``axis`` (optional): the group turns at least ``floor`` rad about the unit world
    ``axis`` before the descent starts (the caller's rate limit: a group that leaned last frame
    unwinds at a bounded speed instead of snapping back); ``spin`` accumulates the group's own
    steps as a rotation vector (angle times axis, world), from which the caller takes the axis."""

    __slots__ = ("name", "pivot", "limit", "used", "rotation", "floor", "axis", "spin")

    def __init__(self, name: str, pivot, limit: float, floor: float = 0.0, axis=None):
        self.name, self.pivot, self.limit = name, pivot, limit
        self.used = 0.0
        self.rotation = IDENTITY   # accumulated world rotation applied at this group
        self.floor, self.axis = floor, axis
        self.spin = (0.0, 0.0, 0.0)


def _group_step(s, c, x, reach, budget):
    """The smallest rotation (axis, angle <= budget) about pivot ``c`` bringing ``s`` within
    ``reach`` of ``x``; (None, 0) when nothing helps."""
    cs, cx = sub(s, c), sub(x, c)
    r, dxc = norm(cs), norm(cx)
    if r < 1e-9 or dxc < 1e-9 or budget <= 1e-9:
        return None, 0.0
    axis = cross(cs, cx)
    na = norm(axis)
    cos_phi = dot(cs, cx) / (r * dxc)
    phi = math.atan2(na, dot(cs, cx))
    if na < 1e-12 or phi < 1e-9:
        return None, 0.0
    axis = (axis[0] / na, axis[1] / na, axis[2] / na)
    # |x - s'(t)|^2 = dxc^2 + r^2 - 2 dxc r cos(phi - t) = reach^2
    k = (dxc * dxc + r * r - reach * reach) / (2.0 * dxc * r)
    if k >= 1.0:
        t = phi                      # cannot reach: come as near as this group can
    elif k <= cos_phi:
        return None, 0.0             # already within reach
    else:
        t = phi - math.acos(k)
    t = min(t, budget)
    return axis, t if t > 1e-9 else 0.0


def reach_with_groups(s, target, reach: float, groups: list[Group], carried: dict,
                      passes: int = 4, tol: float = 1e-4):
    """Move the limb root ``s`` (world) by rotating body ``groups`` (distal first) until the
    target is within ``reach`` of it, or no group can help any more.

    ``carried``: name -> world point that moves with the groups: a point listed under a group
    name is carried by that group and every more proximal one (pivots of the distal groups are
    carried likewise and updated in place). Each group's ``rotation`` accumulates the world
    rotations applied at it. Returns ``(s, reached, passes_used)``.
    """
    n = len(groups)
    for g in range(n):               # the floors first (distal first, as a pass)
        group = groups[g]
        if group.floor > 1e-9 and group.axis is not None:
            s = _turn(groups, g, group.axis, min(group.floor, group.limit), s, carried)
    last = norm(sub(target, s)) - reach
    used_passes = 0
    for _ in range(passes):
        used_passes += 1
        for g in range(n):
            if norm(sub(target, s)) <= reach:
                return s, True, used_passes
            group = groups[g]
            axis, angle = _group_step(s, group.pivot, target, reach, group.limit - group.used)
            if axis is None or angle <= 0.0:
                continue
            s = _turn(groups, g, axis, angle, s, carried)
        miss = norm(sub(target, s)) - reach
        if miss <= 0.0:
            return s, True, used_passes
        if last - miss < tol:
            break
        last = miss
    return s, norm(sub(target, s)) <= reach, used_passes


def _turn(groups, g, axis, angle, s, carried):
    """Rotate group ``g`` by ``angle`` about unit ``axis`` (through its pivot), carrying ``s``,
    the distal groups and the ``carried`` points; returns the new ``s``."""
    r = axis_angle(axis, angle)
    group = groups[g]
    group.used += angle
    group.rotation = mm(r, group.rotation)
    sp = group.spin
    group.spin = (sp[0] + angle * axis[0], sp[1] + angle * axis[1], sp[2] + angle * axis[2])
    c = group.pivot
    s = rotate_about(s, c, r)
    for h in range(g):       # the distal groups ride along
        groups[h].pivot = rotate_about(groups[h].pivot, c, r)
        groups[h].rotation = mm(r, groups[h].rotation)
    for name, point in list(carried.items()):
        if name in _DISTAL_OF[group.name]:
            carried[name] = rotate_about(point, c, r)
    return s


# what each group's rotation carries (points of ``carried`` by name)
_DISTAL_OF = {
    "clavicle": ("shoulder",),
    "spine": ("shoulder", "clavicle", "chest"),
    "pelvis": ("shoulder", "clavicle", "chest", "spine_base", "root", "hip"),
}


def world_rotation_of(groups: list[Group], level: str):
    """The total world rotation a body got from the groups: ``level`` is ``"clavicle"`` (the
    clavicle segment: every group), ``"chest"`` (spine and pelvis) or ``"pelvis"``."""
    take = {"clavicle": ("clavicle", "spine", "pelvis"), "chest": ("spine", "pelvis"),
            "pelvis": ("pelvis",)}[level]
    # groups are distal first and each group's rotation already includes the proximal
    # rotations applied after it; the most distal group present carries the full product
    for g in groups:
        if g.name in take:
            return g.rotation
    return IDENTITY


# ----------------------------------------------------------------------------- balance

# segment mass fractions (Winter, table 4.1), lumped onto joints of the canonical body
MASS_POINTS = (
    ("pelvis", 0.142), ("chest", 0.355), ("head", 0.081),
    ("left_shoulder", 0.014), ("left_elbow", 0.022), ("left_wrist", 0.006),
    ("right_shoulder", 0.014), ("right_elbow", 0.022), ("right_wrist", 0.006),
    ("left_hip", 0.05), ("left_knee", 0.075), ("left_ankle", 0.0325), ("left_toe", 0.0145),
    ("right_hip", 0.05), ("right_knee", 0.075), ("right_ankle", 0.0325), ("right_toe", 0.0145),
)


def center_of_mass(positions: dict, mass_joints: list[tuple[int, float]]):
    """Weighted mean of joint positions ``{joint: (x, y, z)}`` with ``mass_joints`` (joint, weight)."""
    x = y = z = w = 0.0
    for j, m in mass_joints:
        px, py, pz = positions[j]
        x += m * px
        y += m * py
        z += m * pz
        w += m
    return (x / w, y / w, z / w)


def balance_shift(com, supports: list, radius: float):
    """Horizontal shift (dx, dz) that brings the centre of mass's floor projection back within
    ``radius`` of the support (the segment between the support points, or the single point);
    (0, 0) when it is already there or there is no support."""
    if not supports:
        return 0.0, 0.0
    cx, cz = com[0], com[2]
    if len(supports) == 1:
        qx, qz = supports[0][0], supports[0][2]
    else:
        ax, az = supports[0][0], supports[0][2]
        bx, bz = supports[1][0], supports[1][2]
        ex, ez = bx - ax, bz - az
        ee = ex * ex + ez * ez
        t = 0.0 if ee < 1e-12 else max(0.0, min(1.0, ((cx - ax) * ex + (cz - az) * ez) / ee))
        qx, qz = ax + t * ex, az + t * ez
    dx, dz = qx - cx, qz - cz
    d = math.hypot(dx, dz)
    if d <= radius:
        return 0.0, 0.0
    k = (d - radius) / d
    return dx * k, dz * k


__all__ = ["REACH", "Group", "limb_reach", "reach_with_groups", "world_rotation_of", "rotate_about",
           "center_of_mass", "balance_shift", "MASS_POINTS"]
