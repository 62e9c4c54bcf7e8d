"""The fighter's body: a jointed mannequin of round cones, built per frame from joint positions.

A *round cone* is two spheres (radii ``ra`` at ``a``, ``rb`` at ``b``) and the cone tangent to
both; the scene ray-casts it exactly (``shaders.MESH``). Consecutive limb segments share the
sphere at their joint (the upper arm's ``rb`` is the forearm's ``ra``), so elbows and knees stay
closed at any angle.

The renderer gets only joint positions and parents, so the body plan is read off the skeleton
once per topology (:func:`body_layout`): the *chest* is the joint nearest the root that branches
into three (neck and two arms); of its branches the one reaching highest is the head, the other
two the arms; the root's other branches are the legs. In each limb the two longest consecutive
bones are upper/lower arm (thigh/shank); what lies beyond is the hand (foot). This holds for the
CMU skeletons, the library characters' skeletons and the built-in mannequin; a skeleton it does
not fit is drawn as plain capsules.

Sizes: segment lengths are the skeleton's own; girths are fractions of the stature ``H``
(:data:`GIRTHS`, radii, after the breadths and circumferences of adult anthropometric tables:
Winter, *Biomechanics and Motor Control of Human Movement*, and NASA-STD-3000), with ``H``
measured on the skeleton as the character library does (ankle height + shank + thigh + hip drop +
spine + neck + head). So a child is slimmer and smaller, a tall fighter longer and broader,
long arms are long.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Radii as fractions of stature (a 1.75 m man: the thigh 9 cm at the hip, the fist 4.6 cm).
GIRTHS = {
    "waist_half": 0.052, "waist_offset": 0.024,   # the torso: two round cones side by side
    "chest_half": 0.060, "chest_offset": 0.030,
    "pelvis": 0.052, "deltoid": 0.033, "neck": 0.027,
    "skull_top": 0.046, "jaw": 0.037, "head_height": 0.130,
    "upper_arm": (0.031, 0.023), "forearm": (0.023, 0.018), "fist": 0.027,
    "thigh": (0.052, 0.034), "shank": (0.034, 0.022), "shoe": (0.026, 0.020),
    "nose": 0.009, "visor": 0.012,
}
#: Ankle height (sole to ankle joint) as a fraction of stature (Drillis & Contini).
ANKLE_HEIGHT = 0.039
#: The face (visor and nose) colour: far in hue from every fighter, head and target colour.
FACE_COLOUR = (0.98, 0.86, 0.62)
#: Fists (wraps) and shoes: the fighter's colour darkened (same hue, so it reads as the fighter).
GLOVE_SHADE = 0.62
SHOE_SHADE = 0.42

# colour kinds of a primitive
_BODY, _GLOVE, _SHOE, _FACE = 0, 1, 2, 3
#: Kinds that cast a floor shadow (the face does not: it is inside the head's).
SHADOW_KINDS = (_BODY, _GLOVE, _SHOE)


@dataclass(frozen=True)
class BodyLayout:
    """Joint indices of the body plan of one skeleton (see the module docstring)."""

    root: int
    chest: int
    spine: tuple[int, ...]          # root .. chest, zero-length bones dropped
    neck: tuple[int, ...]           # chest .. head base
    head: tuple[int, int]           # head base, head top (the head chain's last bone)
    arms: tuple[tuple[int, ...], ...]   # (clavicle start.., shoulder, elbow, wrist, hand end)
    legs: tuple[tuple[int, ...], ...]   # (hip, knee, ankle, toe end); the pelvis side is legs[i][0]


def _chain(parents: np.ndarray, leaf: int, stop: int) -> list[int]:
    out = [leaf]
    while out[-1] != stop and parents[out[-1]] >= 0:
        out.append(int(parents[out[-1]]))
    return out[::-1]


def _distinct(chain: list[int], p: np.ndarray) -> list[int]:
    """The chain without joints sitting on their predecessor (zero-length bones)."""
    out = [chain[0]]
    for j in chain[1:]:
        if np.linalg.norm(p[j] - p[out[-1]]) > 1e-4:
            out.append(j)
    return out


def _limb(chain: list[int], p: np.ndarray) -> tuple[int, ...]:
    """``(..., proximal, middle, distal, end)``: the two longest consecutive bones and the end."""
    lengths = np.linalg.norm(p[chain[1:]] - p[chain[:-1]], axis=1)
    if len(lengths) < 3:
        raise ValueError("limb too short")
    pair = lengths[:-1] + lengths[1:]
    i = int(np.argmax(pair[:-1])) if len(pair) > 1 else 0  # leave one bone for the hand/foot
    return tuple(chain[: i + 3]) + (chain[-1],)


def body_layout(parents: np.ndarray, positions: np.ndarray) -> BodyLayout | None:
    """The body plan of a skeleton (``None`` if it is not a humanoid this module knows)."""
    parents = np.asarray(parents, dtype=np.int64)
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n = len(parents)
    children: list[list[int]] = [[] for _ in range(n)]
    for j, q in enumerate(parents):
        if q >= 0:
            children[q].append(j)
    roots = np.flatnonzero(parents < 0)
    if len(roots) != 1:
        return None
    root = int(roots[0])
    depth = np.zeros(n, dtype=int)
    for j in range(n):
        k = j
        while parents[k] >= 0:
            depth[j] += 1
            k = parents[k]
    branching = [j for j in range(n) if j != root and len(children[j]) >= 3]
    if not branching:
        return None
    chest = min(branching, key=lambda j: depth[j])

    def leaves(j):
        stack, out = [j], []
        while stack:
            k = stack.pop()
            if children[k]:
                stack += children[k]
            else:
                out.append(k)
        return out

    def far_leaf(j, start):
        # the leaf with the longest path from start (a hand's fingers beat its thumb)
        best, best_len = None, -1.0
        for leaf in leaves(j):
            c = _chain(parents, leaf, start)
            length = float(np.linalg.norm(np.diff(p[c], axis=0), axis=1).sum())
            if length > best_len:
                best, best_len = leaf, length
        return best

    up = p[chest] - p[root]
    if np.linalg.norm(up) < 1e-6:
        return None
    up = up / np.linalg.norm(up)
    try:
        branches = [(c, far_leaf(c, chest)) for c in children[chest]]
        head_branch = max(branches, key=lambda cl: float((p[cl[1]] - p[chest]) @ up))
        arms = tuple(_limb(_distinct(_chain(parents, leaf, chest), p), p)
                     for c, leaf in branches if c != head_branch[0])[:2]
        head_chain = _distinct(_chain(parents, head_branch[1], chest), p)
        spine = tuple(_distinct(_chain(parents, chest, root), p))
        legs = []
        for c in children[root]:
            if chest in leaves(c) or c == chest or c in spine:
                continue
            if c in _chain(parents, chest, root):
                continue
            leaf = far_leaf(c, root)
            legs.append(_limb(_distinct(_chain(parents, leaf, root), p), p)[-4:])
    except (ValueError, TypeError):
        return None
    if len(arms) != 2 or len(legs) != 2 or len(head_chain) < 2:
        return None
    return BodyLayout(root, chest, spine, tuple(head_chain[:-1]), (head_chain[-2], head_chain[-1]),
                      arms, tuple(legs))


def _unit(v: np.ndarray, fallback=(0.0, 0.0, 1.0)) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-9, v / np.where(n > 1e-9, n, 1.0), np.asarray(fallback, dtype=v.dtype))


def stature(layout: BodyLayout, p: np.ndarray) -> float:
    """Standing height ``H`` of the skeleton (pose-independent: bone lengths only)."""
    def length(chain):
        return float(np.linalg.norm(np.diff(p[list(chain)], axis=0), axis=1).sum())

    legs = [length(leg[:3]) for leg in layout.legs]             # thigh + shank
    spine_axis = _unit(p[layout.chest] - p[layout.root])
    hips = 0.5 * (p[layout.legs[0][0]] + p[layout.legs[1][0]])
    hip_drop = abs(float((p[layout.root] - hips) @ spine_axis))
    rest = (0.5 * sum(legs) + hip_drop + length(layout.spine) + length(layout.neck)
            + length(layout.head))
    return rest / (1.0 - ANKLE_HEIGHT)


def facing(layout: BodyLayout, p: np.ndarray) -> np.ndarray:
    """The body's forward direction (horizontal unit): the normal of the hip line, on the side
    the toes point to."""
    (ha, *_a, aa, ta), (hb, *_b, ab, tb) = layout.legs
    lateral = p[ha] - p[hb]
    f = np.array([-lateral[2], 0.0, lateral[0]])
    toes = (p[ta] - p[aa]) + (p[tb] - p[ab])
    toes[1] = 0.0
    if f @ toes < 0.0:
        f = -f
    return _unit(f)


def body_primitives(layout: BodyLayout, positions: np.ndarray, head_forward=None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Round cones of the body this frame: ``(a (N, 3), b (N, 3), ra (N,), rb (N,), kind (N,),
    casts (N,))`` with ``kind`` one of body, glove, shoe, face and ``casts`` whether the part
    casts a floor shadow (the trunk's one half, pelvis, head and legs do; the others' would
    be faint or inside those, and each shadow quad costs fill)."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    H = stature(layout, p)
    g = {k: (np.asarray(v) * H) for k, v in GIRTHS.items()}
    fwd = facing(layout, p)
    a_list, b_list, ra_list, rb_list, kinds, casts = [], [], [], [], [], []

    def add(a, b, ra, rb, kind=_BODY, cast=True):
        a_list.append(a)
        b_list.append(b)
        ra_list.append(ra)
        rb_list.append(rb)
        kinds.append(kind)
        casts.append(cast and kind != _FACE)

    # torso: along the spine, two round cones side by side (a flattened trunk), waist to chest
    # two segments per half (root, the spine's middle joint, the chest): the trunk bends with the
    # spine, and fewer, tighter boxes means less ray-casting overdraw
    spine_joints = list(layout.spine)
    if len(spine_joints) > 3:
        spine_joints = [spine_joints[0], spine_joints[len(spine_joints) // 2], spine_joints[-1]]
    spine = p[spine_joints]
    hip_l, hip_r = p[layout.legs[0][0]], p[layout.legs[1][0]]
    sh_l, sh_r = p[layout.arms[0][-4]], p[layout.arms[1][-4]]
    lat_low = _unit(hip_l - hip_r, (1.0, 0.0, 0.0))
    lat_high = _unit(sh_l - sh_r, (1.0, 0.0, 0.0))
    s = np.linspace(0.0, 1.0, len(spine))
    half = g["waist_half"] + s * (g["chest_half"] - g["waist_half"])
    offset = g["waist_offset"] + s ** 1.5 * (g["chest_offset"] - g["waist_offset"])
    lat = _unit(lat_low[None, :] * (1.0 - s[:, None]) + lat_high[None, :] * s[:, None])
    # the chest's top is below the shoulders: stop the trunk a deltoid's radius under them
    top = 0.5 * (sh_l + sh_r)
    axis = _unit(top - spine[0])
    spine = spine.copy()
    spine[-1] = top - axis * (g["chest_half"] * 0.9)
    for side in (1.0, -1.0):   # left and right halves: a flattened trunk, a sternum line between
        centres = spine + side * offset[:, None] * lat
        for i in range(len(spine) - 1):  # one half casts the trunk's shadow (fewer quads)
            add(centres[i], centres[i + 1], half[i], half[i + 1], cast=side > 0)
    # pelvis: across the hips, a little above the joints
    lift = 0.35 * (p[layout.root] - 0.5 * (hip_l + hip_r))
    add(hip_l + lift, hip_r + lift, g["pelvis"], g["pelvis"])
    # shoulders: a yoke over the clavicles
    add(sh_l - axis * 0.01 * H, sh_r - axis * 0.01 * H, g["deltoid"], g["deltoid"], cast=False)
    # neck: chest to the head's base (the first bone stops at the trunk's top)
    neck = [top] + [p[j] for j in layout.neck[1:]] + [p[layout.head[0]]]
    for q0, q1 in zip(neck[:-1], neck[1:]):
        if np.linalg.norm(q1 - q0) > 1e-4:
            add(q0, q1, g["neck"], g["neck"], cast=False)
    # head: jaw and skull spheres hung from the head's top, the face on the forward side
    head_top = p[layout.head[1]]
    u = _unit(head_top - p[layout.head[0]], (0.0, 1.0, 0.0))
    crown = head_top - u * g["skull_top"]
    jaw = head_top - u * (g["head_height"] - g["jaw"])
    add(jaw, crown, g["jaw"], g["skull_top"])
    f = fwd if head_forward is None else _unit(np.asarray(head_forward, dtype=np.float64))
    f = _unit(f - (f @ u) * u)
    side = np.cross(u, f)
    eyes = crown - u * 0.012 * H + f * 0.036 * H
    add(eyes - side * 0.020 * H, eyes + side * 0.020 * H, g["visor"], g["visor"], _FACE)
    nose = crown - u * 0.040 * H
    add(nose + f * 0.020 * H, nose + f * 0.043 * H, g["nose"] * 1.3, g["nose"], _FACE)
    # the limbs at once, arms then legs: (proximal, middle, distal, end) joints of each
    q = p[np.array([arm[-4:] for arm in layout.arms] + [list(leg) for leg in layout.legs])]  # (4, 4, 3)
    radii = np.array([[*g["upper_arm"], *g["forearm"]]] * 2 + [[*g["thigh"], *g["shank"]]] * 2)
    # upper arm and forearm (thigh and shank) share the elbow's (knee's) sphere
    seg_a, seg_b = q[:, 0:2].reshape(-1, 3), q[:, 1:3].reshape(-1, 3)
    seg_ra, seg_rb = radii[:, [0, 2]].reshape(-1), radii[:, [1, 3]].reshape(-1)
    seg_cast = np.repeat([False, False, True, True], 2)  # arms are thin and high: faint, skipped
    # fists along the hand, a little beyond the wrist
    wrist = q[:2, 2]
    hand = _unit(q[:2, 3] - wrist)
    fist = g["fist"]
    # shoes from the heel (under and behind the ankle) to the toes, resting on the sole
    knee, ankle, toe = q[2:, 1], q[2:, 2], q[2:, 3]
    down = _unit(knee - ankle, (0.0, 1.0, 0.0))
    along = _unit(toe - ankle)
    shoe = g["shoe"]
    heel = ankle - down * (0.012 * H) - along * (0.01 * H)
    tip = toe + down * (0.6 * shoe[1]) - along * (0.5 * shoe[1])
    return (np.concatenate([np.asarray(a_list), seg_a, wrist + hand * (0.02 * H), heel]),
            np.concatenate([np.asarray(b_list), seg_b, wrist + hand * (0.045 * H), tip]),
            np.concatenate([np.asarray(ra_list), seg_ra, [0.9 * fist] * 2, [shoe[0]] * 2]),
            np.concatenate([np.asarray(rb_list), seg_rb, [fist] * 2, [shoe[1]] * 2]),
            np.concatenate([np.asarray(kinds), np.full(8, _BODY), [_GLOVE] * 2, [_SHOE] * 2]),
            np.concatenate([np.asarray(casts), seg_cast, [False] * 2, [True] * 2]))


def kind_colours(colour) -> np.ndarray:
    """``(4, 3)`` colours of the kinds body, glove, shoe, face for a fighter colour."""
    c = np.asarray(colour, dtype=np.float64)
    return np.stack([c, c * GLOVE_SHADE, c * SHOE_SHADE, np.asarray(FACE_COLOUR)])
