"""Morphology: the segment lengths and size of a skeleton, in metres.

What a retargeter and the reach constraints need to know about a performer's body, measured on
the rest skeleton through its :class:`~vrfighter.motion.bodymap.BodyMap`. Lengths are *bone path lengths*:
the sum of the rest-offset norms of the joints walked from one body point to the next, so they
do not depend on the rest pose's joint angles (Bandai's rest pose is not upright, its spine runs
along +X and its legs along +-X).

Segments (each per side where there are sides: ``left_x``, ``right_x`` and ``x`` their mean):

============== =========================================================================
clavicle       clavicle -> shoulder (chest -> shoulder when the skeleton has no clavicle joint)
upper_arm      shoulder -> elbow
forearm        elbow -> wrist
hand           wrist -> hand point (the joint after the wrist, see the body map)
arm            upper_arm + forearm (shoulder -> wrist)
thigh          hip -> knee
shank          knee -> ankle
foot           ankle -> toe (the ball of the foot)
leg            thigh + shank (hip -> ankle; the README's "femur+tibia")
hip_drop       how far the hip joint sits below the pelvis joint, along the spine
ankle_height   how far the ankle sits above the toe joint, along the leg
spine          pelvis -> neck_base, summed along the chain (CMU: lowerback+upperback+thorax)
neck           neck_base -> head
head           head -> head_top End Site (estimated when there is none, see below)
shoulder_width distance between the left and right shoulder joints
hip_width      distance between the left and right hip joints
height_m       estimated standing height, sole to head top (see below; also per leg)
============== =========================================================================

Height is the joint chain from the sole to the top of the head, as a standing performer would
stack it: ``left_height_m = left_ankle_height + left_shank + left_thigh + left_hip_drop + spine
+ neck + head`` (likewise on the right; ``height_m`` is their mean). The two "drops" are
components, not bone lengths, so that a rest pose that is not upright still works:
``hip_drop`` is the hip joint's offset from the pelvis projected on the spine's downward
direction (pelvis -> neck_base in the rest skeleton), and ``ankle_height`` the ankle -> toe
vector projected on the leg direction (hip -> ankle). The data READMEs use the same sum with
world-vertical drops on the left leg (CMU 13: 1.67 m, 135: 1.63 m, HDM05 bk: 1.80 m);
``left_height_m`` is within 0.01 m of their unrounded sums (a few mm more, as CMU-style rest
legs are splayed), and ``height_m`` also averages in the right leg (CMU 13: 1.68 m). It is a
lower bound of stature for CMU-style skeletons, whose torso chain is short; leg length is the
more reliable size cue.

Estimates (named in :attr:`Morphology.estimated`), used when the skeleton cannot give a value:

- ``head`` without a non-zero head-top End Site: ``0.204 x leg``. Anthropometric tables (Winter,
  *Biomechanics and Motor Control of Human Movement*, segment lengths as fractions of stature
  H) put the skull base about 0.10 H below the vertex and the hip joint to ankle at
  0.530 - 0.039 = 0.491 H; Boxing_Toes' head End Site gives 0.198 x leg.
- ``ankle_height`` when the toe joint is not below the ankle along the leg (Bandai's rest foot
  continues the shank line, so the rest pose cannot show the ankle's height): ``0.159 x shank``
  (Winter: ankle 0.039 H, shank 0.246 H; Boxing_Toes measures 0.150).
- ``hand`` when the hand point has zero length (Bandai's wrist End Site): ``0.5 x forearm``
  (CMU 13's wrist bone is 0.50 of its forearm).
- ``shoulder_width``/``hip_width`` when the left and right rest chains are not mirror images
  (Bandai's right arm offsets point along -X in frames mirrored differently from the left's, so
  the rest-pose distance is meaningless): the distance between the first joints below the
  common parent (which share its frame) plus the remaining bone lengths on both sides, i.e. the
  outer bones taken as pointing outwards, as in a T-pose (Bandai: 0.207 m; its motion frames
  give 0.204 m).

:attr:`Morphology.chain_lengths` are never estimated: the bone path length from the pelvis to
each end effector, through the tree (to a wrist: up the spine to the chest, then out along the
clavicle and the arm), for normalising reach.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .bodymap import SIDES, BodyMap, joint_path
from .model import Skeleton

HEAD_PER_LEG = 0.204
ANKLE_HEIGHT_PER_SHANK = 0.159
HAND_PER_FOREARM = 0.5
CHAIN_END_POINTS = ("left_wrist", "left_hand", "right_wrist", "right_hand",
                    "left_ankle", "left_toe", "right_ankle", "right_toe", "head")
"""End effectors of :attr:`Morphology.chain_lengths` (plus ``head_top`` when the map has it)."""

_SIDED = ("clavicle", "upper_arm", "forearm", "hand", "arm", "thigh", "shank", "foot", "leg",
          "hip_drop", "ankle_height")
_DEGENERATE_M = 1e-6
_FOOT_ALONG_LEG_COS = 0.8  # ankle->toe within ~37 deg of the leg line: not a standing foot


@dataclass(frozen=True)
class Morphology:
    """Segment lengths of one skeleton in metres (definitions in the module docstring).

    Sided segments come as ``left_<segment>``, ``right_<segment>`` and ``<segment>`` (the mean of
    the two). ``chain_lengths`` maps each end effector (:data:`CHAIN_END_POINTS`, plus
    ``head_top`` if present) to its bone path length from the pelvis, metres. ``estimated`` names
    the fields that are estimates rather than measurements. ``skeleton`` is the skeleton's name.
    """

    left_clavicle: float
    right_clavicle: float
    clavicle: float
    left_upper_arm: float
    right_upper_arm: float
    upper_arm: float
    left_forearm: float
    right_forearm: float
    forearm: float
    left_hand: float
    right_hand: float
    hand: float
    left_arm: float
    right_arm: float
    arm: float
    left_thigh: float
    right_thigh: float
    thigh: float
    left_shank: float
    right_shank: float
    shank: float
    left_foot: float
    right_foot: float
    foot: float
    left_leg: float
    right_leg: float
    leg: float
    left_hip_drop: float
    right_hip_drop: float
    hip_drop: float
    left_ankle_height: float
    right_ankle_height: float
    ankle_height: float
    spine: float
    neck: float
    head: float
    shoulder_width: float
    hip_width: float
    left_height_m: float
    right_height_m: float
    height_m: float
    chain_lengths: Mapping[str, float] = field(default_factory=dict)
    estimated: tuple[str, ...] = ()
    skeleton: str = ""

    def __post_init__(self):
        object.__setattr__(self, "chain_lengths", MappingProxyType(dict(self.chain_lengths)))
        object.__setattr__(self, "estimated", tuple(self.estimated))

    def as_dict(self) -> dict[str, float]:
        """Every scalar segment and ``height_m`` -> metres (JSON-friendly, field order).

        ``chain_lengths`` and ``estimated`` are not included; read them from the attributes.
        """
        return {f.name: float(getattr(self, f.name)) for f in fields(self)
                if f.name not in ("chain_lengths", "estimated", "skeleton")}


def _mean(a: float, b: float) -> float:
    return 0.5 * (a + b)


def _unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else None


def _mirrored(left: list[np.ndarray], right: list[np.ndarray], lateral: np.ndarray,
              max_deg: float = 30.0) -> bool:
    """True if the two offset chains are mirror images across the plane normal to ``lateral``.

    Each right offset must be within ``max_deg`` of the mirrored left one (short offsets, under
    5 % of the longest, are skipped), so real skeletons' small asymmetries pass.
    """
    if len(left) != len(right):
        return False
    n = _unit(lateral)
    if n is None:
        return True
    mirror = np.eye(3) - 2.0 * np.outer(n, n)
    scale = max(float(np.linalg.norm(v)) for v in left + right)
    cos_max = np.cos(np.radians(max_deg))
    for a, b in zip(left, right):
        na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
        if na < 0.05 * scale and nb < 0.05 * scale:
            continue
        if na < 1e-12 or nb < 1e-12 or float(mirror @ a @ b) / (na * nb) < cos_max:
            return False
    return True


def _width(skeleton: Skeleton, rest: np.ndarray, a: int, b: int) -> tuple[float, bool]:
    """Distance between joints ``a`` and ``b`` (native units) and whether it is an estimate."""
    path = joint_path(skeleton, a, b)
    path_set = set(path)

    def chain(j: int) -> list[int]:  # joints from below the common parent down to j
        out = []
        while j in path_set:
            out.append(j)
            j = int(skeleton.parents[j])
        return out[::-1]

    ca, cb = chain(a), chain(b)
    if not ca or not cb:
        return float(np.linalg.norm(rest[a] - rest[b])), False
    if _mirrored([skeleton.offsets[j] for j in ca], [skeleton.offsets[j] for j in cb],
                 rest[a] - rest[b]):
        return float(np.linalg.norm(rest[a] - rest[b])), False
    norms = np.linalg.norm(skeleton.offsets, axis=1)
    first = float(np.linalg.norm(skeleton.offsets[ca[0]] - skeleton.offsets[cb[0]]))
    return first + float(sum(norms[j] for j in ca[1:]) + sum(norms[j] for j in cb[1:])), True


def measure(skeleton: Skeleton, body_map: BodyMap) -> Morphology:
    """Measure a skeleton's segments.

    Takes the rest :class:`Skeleton` (native units, any rest pose) and its :class:`BodyMap`;
    returns a :class:`Morphology` in metres (the skeleton's ``scale_to_m`` applied). Lengths are
    bone path lengths between body points; drops, widths and height follow the module docstring.
    Raises ValueError if ``body_map`` was found on a skeleton with other joint names.
    """
    if tuple(body_map.joint_names) != tuple(skeleton.names):
        raise ValueError(f"the body map was made for another skeleton than {skeleton.name!r}")
    to_m = float(skeleton.scale_to_m)
    norms = np.linalg.norm(skeleton.offsets, axis=1)
    rest = skeleton.rest_positions()
    estimated: list[str] = []

    def length(p: str, q: str) -> float:
        return float(sum(norms[j] for j in joint_path(skeleton, body_map[p], body_map[q]))) * to_m

    values: dict[str, float] = {}
    spine_up = _unit(rest[body_map["neck_base"]] - rest[body_map["pelvis"]])
    for side in SIDES:
        def pt(name: str) -> str:
            return f"{side}_{name}"

        v = {
            "clavicle": length(pt("clavicle"), pt("shoulder")),
            "upper_arm": length(pt("shoulder"), pt("elbow")),
            "forearm": length(pt("elbow"), pt("wrist")),
            "hand": length(pt("wrist"), pt("hand")),
            "thigh": length(pt("hip"), pt("knee")),
            "shank": length(pt("knee"), pt("ankle")),
            "foot": length(pt("ankle"), pt("toe")),
        }
        if v["hand"] < _DEGENERATE_M:
            v["hand"] = HAND_PER_FOREARM * v["forearm"]
            estimated.append(pt("hand"))
        v["arm"] = v["upper_arm"] + v["forearm"]
        v["leg"] = v["thigh"] + v["shank"]

        hip_offset = rest[body_map[pt("hip")]] - rest[body_map["pelvis"]]
        v["hip_drop"] = max(0.0, -float(hip_offset @ spine_up)) * to_m if spine_up is not None else 0.0

        leg_dir = _unit(rest[body_map[pt("ankle")]] - rest[body_map[pt("hip")]])
        foot_vec = rest[body_map[pt("toe")]] - rest[body_map[pt("ankle")]]
        foot_len = float(np.linalg.norm(foot_vec))
        drop = float(foot_vec @ leg_dir) if leg_dir is not None else 0.0
        if foot_len > 1e-12 and 0.0 < drop < _FOOT_ALONG_LEG_COS * foot_len:
            v["ankle_height"] = drop * to_m
        else:
            v["ankle_height"] = ANKLE_HEIGHT_PER_SHANK * v["shank"]
            estimated.append(pt("ankle_height"))
        for k, x in v.items():
            values[pt(k)] = x
    for k in _SIDED:
        values[k] = _mean(values[f"left_{k}"], values[f"right_{k}"])
        if f"left_{k}" in estimated or f"right_{k}" in estimated:
            estimated.append(k)

    values["spine"] = length("pelvis", "neck_base")
    values["neck"] = length("neck_base", "head")
    if "head_top" in body_map and length("head", "head_top") > _DEGENERATE_M:
        values["head"] = length("head", "head_top")
    else:
        values["head"] = HEAD_PER_LEG * values["leg"]
        estimated.append("head")

    for name, p in (("shoulder_width", "shoulder"), ("hip_width", "hip")):
        w, guess = _width(skeleton, rest, body_map[f"left_{p}"], body_map[f"right_{p}"])
        values[name] = w * to_m
        if guess:
            estimated.append(name)

    upper = values["spine"] + values["neck"] + values["head"]
    for side in SIDES:
        values[f"{side}_height_m"] = upper + sum(values[f"{side}_{k}"] for k in
                                                 ("ankle_height", "shank", "thigh", "hip_drop"))
    values["height_m"] = _mean(values["left_height_m"], values["right_height_m"])
    for side in SIDES + (None,):
        pre = f"{side}_" if side else ""
        if {f"{pre}ankle_height", "head"} & set(estimated):
            estimated.append(f"{pre}height_m")

    ends = CHAIN_END_POINTS + (("head_top",) if "head_top" in body_map else ())
    chains = {p: length("pelvis", p) for p in ends}
    return Morphology(**values, chain_lengths=chains, estimated=tuple(estimated),
                      skeleton=skeleton.name)


def morphology_table(morphologies: Mapping[str, Morphology], keys: tuple[str, ...] | None = None
                     ) -> str:
    """A plain-text table of several morphologies (rows = segments, columns = skeletons), metres."""
    names = list(morphologies)
    if keys is None:
        keys = tuple(morphologies[names[0]].as_dict()) if names else ()
    width = max([len(n) for n in names] + [8])
    lines = ["segment".ljust(16) + "".join(n.rjust(width + 1) for n in names)]
    for k in keys:
        cells = []
        for n in names:
            m = morphologies[n]
            mark = "*" if k in m.estimated else " "
            cells.append(f"{getattr(m, k):.3f}{mark}".rjust(width + 1))
        lines.append(k.ljust(16) + "".join(cells))
    return "\n".join(lines)


__all__ = ["Morphology", "measure", "morphology_table", "CHAIN_END_POINTS", "HEAD_PER_LEG",
           "ANKLE_HEIGHT_PER_SHANK", "HAND_PER_FOREARM"]
