"""The body map: which joint of a skeleton is the pelvis, the left wrist, the right toe, ...

Every skeleton names its joints its own way, and the same word means different things in
different conventions ("LeftShoulder" is the clavicle in CMU BVH but the shoulder joint in
Boxing_Toes; "LeftHand" is the wrist in BVH but ``lhand`` is the hand bone after the wrist in
CMU ASF). :func:`find_body_map` names a fixed set of canonical body points on any skeleton, so
that morphology, retargeting and IK speak about body points and never about joint names.

Canonical points (:data:`CANONICAL_POINTS`), with the joint each convention gives:

=============== ============== ============== ============ ============= ==================
point           CMU ASF        CMU BVH        Bandai       Boxing_Toes   Mixamo
=============== ============== ============== ============ ============= ==================
pelvis          root           Hips           Hips         Hips          Hips
spine_base      lowerback      LowerBack      Spine        Ab            Spine
chest           thorax         Spine1         Chest        Chest         Spine2
neck_base       lowerneck      Neck           Neck         Neck          Neck
head            head           Head           Head         Head          Head
left_clavicle   lclavicle      LeftShoulder   Shoulder_L   LeftCollar    LeftShoulder
left_shoulder   lhumerus       LeftArm        UpperArm_L   LeftShoulder  LeftArm
left_elbow      lradius        LeftForeArm    LowerArm_L   LeftElbow     LeftForeArm
left_wrist      lwrist         LeftHand       Hand_L       LeftWrist     LeftHand
left_hand       lhand          LeftFingerBase Hand_L_end   LeftWrist_end LeftHandMiddle1
left_hip        lfemur         LeftUpLeg      UpperLeg_L   LeftHip       LeftUpLeg
left_knee       ltibia         LeftLeg        LowerLeg_L   LeftKnee      LeftLeg
left_ankle      lfoot          LeftFoot       Foot_L       LeftAnkle     LeftFoot
left_toe        ltoes          LeftToeBase    Toes_L       LeftToes      LeftToeBase
=============== ============== ============== ============ ============= ==================

(``right_*`` likewise.) A joint is the point where its bone starts (ASF and BVH agree on this), so
"left_hip" is the hip joint centre, "left_ankle" the ankle, "left_toe" the ball of the foot.

How the points are found:

- *Limbs*, per side, by name and then by topology. A name is split into words (camel case,
  ``_ . - :`` and spaces; a namespace such as ``mixamorig:`` is dropped), a side is read from a
  leading or trailing ``Left/L/Right/R`` word (or a glued ``l``/``r`` before a known limb word,
  as in ``lfemur``), and the rest is looked up in a small vocabulary that lists, per word, the
  points it may mean (``shoulder`` -> shoulder or clavicle, ``hand`` -> wrist or hand, ``foot``
  -> ankle or toe, ``hipjoint`` -> the hip-drop bone or the hip). The chain solver then picks,
  among the candidates, the assignment that puts the points of a limb in order down one branch
  of the tree (clavicle above shoulder above elbow above wrist above hand) and explains the most
  joints, preferring each word's first meaning. That settles the known ambiguities: in CMU BVH
  ``LeftShoulder -> LeftArm`` makes the first the clavicle; in Boxing_Toes ``LeftCollar ->
  LeftShoulder`` makes the second the shoulder; CMU's ``LHipJoint -> LeftUpLeg`` makes the
  first the hip-drop bone (at the pelvis) and the second the hip. Points still missing are
  filled from topology (the shoulder is the elbow's parent, the wrist the elbow's child, ...).
- *Hand*: the joint after the wrist (CMU ``lhand``/``LeftFingerBase``; a middle then index finger
  base in rigs with no hand joint), else the wrist's End Site (which may have zero length, as in
  Bandai).
- *Axial points* by topology anchored on names: ``head`` is the root-most joint called head;
  ``neck_base`` the root-most neck-named ancestor of the head (else the head's parent);
  ``chest`` the joint where the arms branch off the pelvis-head chain (else a chest/thorax-named
  joint, else the neck base's parent); ``pelvis`` a hips/pelvis-named joint above both hips (else
  the joint where the legs meet); ``spine_base`` the first joint above the pelvis on the way to
  the chest. So CMU's ASF and BVH versions of one take map to corresponding joints.
- *Extras* (:data:`EXTRA_POINTS`, present only when the skeleton has them): ``head_top``, the
  head's End Site (or a child named head-top/head-end) of non-zero length; ``left_toe_tip``/
  ``right_toe_tip``, the toe's End Site (or ``*Toe_End`` child) of non-zero length.

An override (a TOML file with a ``[body_map]`` table, see :func:`load_body_map_override`) fixes
points by joint name before the search, so the automatic part builds around it.
"""

from __future__ import annotations

import difflib
import os
import re
import tomllib
from dataclasses import dataclass
from functools import cached_property
from types import MappingProxyType
from typing import Iterator, Mapping

import numpy as np

from .errors import BodyMapError
from .model import Skeleton

SIDES = ("left", "right")
AXIAL_POINTS = ("pelvis", "spine_base", "chest", "neck_base", "head")
ARM_POINTS = ("clavicle", "shoulder", "elbow", "wrist", "hand")
LEG_POINTS = ("hip", "knee", "ankle", "toe")
SIDED_POINTS = ARM_POINTS + LEG_POINTS
CANONICAL_POINTS: tuple[str, ...] = AXIAL_POINTS + tuple(
    f"{side}_{p}" for side in SIDES for p in SIDED_POINTS)
EXTRA_POINTS: tuple[str, ...] = ("head_top", "left_toe_tip", "right_toe_tip")
"""Optional points: present in a :class:`BodyMap` only when the skeleton has them."""

# word -> ((point, preference), ...): the points a limb word may name, first meaning first.
_ARM_WORDS: dict[str, tuple[tuple[str, float], ...]] = {
    "clavicle": (("clavicle", 1.0),), "collar": (("clavicle", 1.0),),
    "collarbone": (("clavicle", 1.0),), "clav": (("clavicle", 1.0),),
    "scapula": (("clavicle", 1.0),),
    "shoulder": (("shoulder", 1.0), ("clavicle", 0.9)),
    "shldr": (("shoulder", 1.0), ("clavicle", 0.9)),
    "arm": (("shoulder", 1.0),), "upperarm": (("shoulder", 1.0),), "uparm": (("shoulder", 1.0),),
    "humerus": (("shoulder", 1.0),),
    "forearm": (("elbow", 1.0),), "lowerarm": (("elbow", 1.0),), "loarm": (("elbow", 1.0),),
    "elbow": (("elbow", 1.0),), "radius": (("elbow", 1.0),), "ulna": (("elbow", 1.0),),
    "wrist": (("wrist", 1.0),),
    "hand": (("wrist", 1.0), ("hand", 0.9)),
    "fingerbase": (("hand", 1.0),), "palm": (("hand", 1.0),), "metacarpal": (("hand", 1.0),),
}
_LEG_WORDS: dict[str, tuple[tuple[str, float], ...]] = {
    "hipjoint": (("hipdrop", 1.0), ("hip", 0.5)),
    "hip": (("hip", 1.0), ("hipdrop", 0.5)),
    "upleg": (("hip", 1.0),), "upperleg": (("hip", 1.0),), "thigh": (("hip", 1.0),),
    "femur": (("hip", 1.0),),
    "leg": (("knee", 1.0),), "lowerleg": (("knee", 1.0),), "loleg": (("knee", 1.0),),
    "knee": (("knee", 1.0),), "shin": (("knee", 1.0),), "calf": (("knee", 1.0),),
    "tibia": (("knee", 1.0),),
    "ankle": (("ankle", 1.0),),
    "foot": (("ankle", 1.0), ("toe", 0.8)),
    "toe": (("toe", 1.0),), "toes": (("toe", 1.0),), "toebase": (("toe", 1.0),),
    "ball": (("toe", 1.0),), "metatarsals": (("toe", 0.9),),
}
_ARM_ORDER = ARM_POINTS
_LEG_ORDER = ("hipdrop",) + LEG_POINTS
# Words that only help to read a side off glued names such as "lthumb".
_OTHER_SIDED_WORDS = {"thumb", "fingers", "finger", "handindex", "handthumb", "handmiddle"}
_LIMB_WORDS = set(_ARM_WORDS) | set(_LEG_WORDS) | _OTHER_SIDED_WORDS

_PELVIS_WORDS = {"hips", "hip", "pelvis"}
_NECK_WORDS = {"neck", "lowerneck", "upperneck", "necklower", "neckupper", "neckbase"}
_CHEST_WORDS = {"chest", "thorax", "upperchest", "chestupper", "chestlower", "breast"}
_HEAD_TOP_WORDS = {"headtop", "headend", "headnub", "headtopend", "headtip", "top"}
_TOE_TIP_WORDS = {"toeend", "toesend", "toetip", "toenub", "toebaseend"}

# Helper joints that are never a body point (twist/roll bones, IK targets, tips).
_HELPER_WORDS = {"roll", "twist", "end", "nub", "tip", "site", "helper", "ik", "pole", "target",
                 "aux", "corrective", "share", "dummy", "null"}
_PREFIX_WORDS = {"mixamorig", "bip", "bip01", "bip001", "def", "org", "mch", "cc", "base", "jnt",
                 "j", "bn", "b"}
_LEFT_WORDS = {"left", "l", "lft"}
_RIGHT_WORDS = {"right", "r", "rgt"}

_WORD_RE = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


class BodyMapOverrideError(BodyMapError):
    """A body-map override that cannot be used: bad file, unknown canonical point or joint.

    ``file`` is the override file (None for an in-memory mapping) and ``key`` the offending
    ``[body_map]`` key (None when the problem is the whole file); both are in the message.
    """

    def __init__(self, message: str, file: str | None = None, key: str | None = None):
        self.file = file
        self.key = key
        where = file or "<override>"
        if key is not None:
            where = f"{where}: [body_map] {key}"
        super().__init__(f"{where}: {message}", [key] if key else [])


@dataclass(frozen=True)
class NameParts:
    """A joint name read as words: ``side`` ("left", "right" or None) and ``core``, the other
    words lower-cased and run together (``"LeftUpLeg"`` -> ("left", "upleg")), ``stem`` the core
    without trailing digits and ``words`` the individual lower-case words."""

    side: str | None
    core: str
    stem: str
    words: tuple[str, ...]


def split_name(name: str) -> NameParts:
    """Read a joint name as side + words (see :class:`NameParts`).

    Takes any joint name; a namespace (``mixamorig:``, ``Armature|``) and rig prefixes such as
    ``Bip01`` or ``DEF`` are dropped. Case-insensitive.
    """
    base = re.split(r"[:|]", name)[-1]
    words = [w.lower() for part in re.split(r"[\s_.\-]+", base) if part
             for w in _WORD_RE.findall(part)]
    while len(words) > 1 and (words[0] in _PREFIX_WORDS or words[0].isdigit()):
        words.pop(0)
    side = None
    if len(words) > 1 and words[0] in _LEFT_WORDS | _RIGHT_WORDS:
        side = "left" if words.pop(0) in _LEFT_WORDS else "right"
    elif len(words) > 1 and words[-1] in _LEFT_WORDS | _RIGHT_WORDS:
        side = "left" if words.pop() in _LEFT_WORDS else "right"
    elif words:
        first = words[0]
        rest = "".join(words[1:])
        for prefix, which in (("left", "left"), ("right", "right"), ("l", "left"), ("r", "right")):
            tail = first[len(prefix):]
            if first.startswith(prefix) and tail and re.sub(r"\d+$", "", tail + rest) in _LIMB_WORDS:
                side = which
                words[0] = tail
                break
            if prefix in ("left", "right") and first.startswith(prefix) and tail:
                side = which
                words[0] = tail
                break
    while len(words) > 1 and words[-1] == "bend":  # DAZ lThighBend, lShldrBend
        words.pop()
    core = "".join(words)
    return NameParts(side, core, re.sub(r"\d+$", "", core), tuple(words))


def _is_helper(parts: NameParts) -> bool:
    return any(w in _HELPER_WORDS for w in parts.words)


class _Tree:
    """Parent/child/depth bookkeeping of a skeleton, for ancestor and path queries."""

    def __init__(self, skeleton: Skeleton):
        self.skeleton = skeleton
        self.parents = [int(p) for p in skeleton.parents]
        n = len(self.parents)
        self.depth = [0] * n
        self.kids: list[list[int]] = [[] for _ in range(n)]
        for j in range(1, n):
            self.depth[j] = self.depth[self.parents[j]] + 1
            self.kids[self.parents[j]].append(j)
        self.end = list(skeleton.end_site)

    @cached_property
    def parts(self) -> list[NameParts]:
        return [split_name(nm) for nm in self.skeleton.names]

    def ancestors(self, j: int) -> list[int]:
        """Strict ancestors of ``j``, nearest first."""
        out = []
        while self.parents[j] >= 0:
            j = self.parents[j]
            out.append(j)
        return out

    def below(self, a: int, b: int) -> bool:
        """True if ``b`` is a strict descendant of ``a``."""
        if self.depth[b] <= self.depth[a]:
            return False
        while self.depth[b] > self.depth[a]:
            b = self.parents[b]
        return b == a

    def common_ancestor(self, a: int, b: int) -> int:
        """Nearest common ancestor of ``a`` and ``b`` (either one itself if it is above the other)."""
        while self.depth[a] > self.depth[b]:
            a = self.parents[a]
        while self.depth[b] > self.depth[a]:
            b = self.parents[b]
        while a != b:
            a, b = self.parents[a], self.parents[b]
        return a

    def real_children(self, j: int) -> list[int]:
        """Children of ``j`` that are neither End Sites nor helper joints."""
        return [c for c in self.kids[j] if not self.end[c] and not _is_helper(self.parts[c])]

    def real_parent(self, j: int) -> int:
        """Nearest ancestor of ``j`` that is not a helper joint (-1 at the root)."""
        p = self.parents[j]
        while p >= 0 and _is_helper(self.parts[p]):
            p = self.parents[p]
        return p


def joint_path(skeleton: Skeleton, a: int, b: int) -> list[int]:
    """The joints whose offsets make up the tree path from joint ``a`` to joint ``b``.

    Takes two joint indices; returns the joints on the path excluding their common ancestor,
    i.e. the joints whose rest offsets are the bones walked between ``a`` and ``b`` (``[]`` when
    ``a == b``). The path length in native units is the sum of those joints' offset norms.
    """
    tree = _Tree(skeleton)
    c = tree.common_ancestor(a, b)
    out = []
    for j in (a, b):
        while j != c:
            out.append(j)
            j = tree.parents[j]
    return out


def path_length(skeleton: Skeleton, a: int, b: int) -> float:
    """Length of the bone path between joints ``a`` and ``b`` in the rest skeleton, native units.

    The sum of the rest-offset norms of the joints on :func:`joint_path`; independent of the
    rest pose's joint angles.
    """
    lengths = np.linalg.norm(skeleton.offsets, axis=1)
    return float(sum(lengths[j] for j in joint_path(skeleton, a, b)))


@dataclass(frozen=True, eq=False)
class BodyMap:
    """Canonical body points of one skeleton.

    - ``joints``: every point of :data:`CANONICAL_POINTS` -> joint index in the skeleton;
    - ``extras``: those of :data:`EXTRA_POINTS` the skeleton has -> joint index;
    - ``joint_names``: the skeleton's joint names (so a map can be printed without it);
    - ``notes``: how fallbacks were used (e.g. "left_hand: the wrist's End Site"), for messages.

    ``body_map["left_wrist"]`` gives the joint index of a canonical or extra point,
    :meth:`name` its joint name, :meth:`as_dict` point -> joint name for JSON.
    """

    joints: Mapping[str, int]
    extras: Mapping[str, int]
    joint_names: tuple[str, ...]
    notes: tuple[str, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "joints", MappingProxyType(dict(self.joints)))
        object.__setattr__(self, "extras", MappingProxyType(dict(self.extras)))
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        object.__setattr__(self, "notes", tuple(self.notes))

    def __getitem__(self, point: str) -> int:
        if point in self.joints:
            return self.joints[point]
        if point in self.extras:
            return self.extras[point]
        raise KeyError(point)

    def __contains__(self, point: object) -> bool:
        return point in self.joints or point in self.extras

    def __iter__(self) -> Iterator[str]:
        yield from self.joints
        yield from self.extras

    def get(self, point: str, default: int | None = None) -> int | None:
        """Joint index of ``point``, or ``default`` if the map lacks it (extras)."""
        return self[point] if point in self else default

    def name(self, point: str) -> str:
        """Joint name of a canonical or extra point."""
        return self.joint_names[self[point]]

    def as_dict(self) -> dict[str, str]:
        """Point -> joint name, canonical points first then extras (JSON-friendly)."""
        return {p: self.joint_names[j] for p, j in list(self.joints.items()) + list(self.extras.items())}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BodyMap):
            return NotImplemented
        return dict(self.joints) == dict(other.joints) and dict(self.extras) == dict(other.extras) \
            and self.joint_names == other.joint_names


# ---------------------------------------------------------------------------------------------
# Override files


def _resolve_joint(name: object, names: tuple[str, ...]) -> int | None:
    """Index of joint ``name``: exact match, else the only case-insensitive match, else None."""
    if not isinstance(name, str):
        return None
    if name in names:
        return names.index(name)
    folded = [i for i, n in enumerate(names) if n.casefold() == name.casefold()]
    return folded[0] if len(folded) == 1 else None


def _check_override(entries: Mapping[str, object], skeleton: Skeleton | None,
                    file: str | None) -> dict[str, str]:
    allowed = CANONICAL_POINTS + EXTRA_POINTS
    out: dict[str, str] = {}
    for key, value in entries.items():
        if key not in allowed:
            close = difflib.get_close_matches(key, allowed, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise BodyMapOverrideError(
                f"unknown canonical point {key!r}{hint}; known points: {', '.join(allowed)}",
                file, key)
        if not isinstance(value, str) or not value:
            raise BodyMapOverrideError(f"value must be a joint name string, got {value!r}", file, key)
        if skeleton is not None and _resolve_joint(value, skeleton.names) is None:
            close = difflib.get_close_matches(value, skeleton.names, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise BodyMapOverrideError(
                f"no joint named {value!r} in skeleton {skeleton.name!r}{hint}; joints: "
                f"{', '.join(skeleton.names)}", file, key)
        out[key] = value
    return out


def load_body_map_override(path: str | os.PathLike, skeleton: Skeleton | None = None) -> dict[str, str]:
    """Read a body-map override file.

    Takes the path of a TOML file with a ``[body_map]`` table of ``canonical point = "joint
    name"`` entries, e.g. ``left_wrist = "LeftHand"`` (canonical or extra points; joint names
    exact or case-insensitively unique). With ``skeleton`` given, the joint names are checked
    against it too. Returns point -> joint name. Raises :class:`BodyMapOverrideError` naming the
    file (and the key) for an unreadable or invalid file, a missing table, an unknown canonical
    point, a value that is not a string, or an unknown joint.
    """
    file = str(path)
    if os.path.exists(path) and not os.path.isfile(path):
        raise BodyMapOverrideError("cannot read file: not a regular file", file)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise BodyMapOverrideError(f"cannot read file: {exc.strerror or exc}", file) from None
    except tomllib.TOMLDecodeError as exc:
        raise BodyMapOverrideError(f"not valid TOML: {exc}", file) from None
    except UnicodeDecodeError as exc:
        raise BodyMapOverrideError(f"not UTF-8 text (byte {exc.start}): save the file as UTF-8", file) from None
    except RecursionError:  # tomllib recurses into nested arrays and inline tables
        raise BodyMapOverrideError("not valid TOML: arrays or tables nested too deep", file) from None
    table = data.get("body_map")
    if not isinstance(table, dict):
        raise BodyMapOverrideError("no [body_map] table (expected: [body_map] then "
                                   "lines like left_wrist = \"LeftHand\")", file)
    return _check_override(table, skeleton, file)


# ---------------------------------------------------------------------------------------------
# The search


def _limb_candidates(tree: _Tree, side: str, words: Mapping[str, tuple[tuple[str, float], ...]]
                     ) -> dict[str, list[tuple[int, float]]]:
    """Per limb point, the joints on ``side`` whose name may mean it, with the preference."""
    out: dict[str, list[tuple[int, float]]] = {}
    for j, parts in enumerate(tree.parts):
        if tree.end[j] or parts.side != side or _is_helper(parts):
            continue
        for point, pref in words.get(parts.stem, ()):
            out.setdefault(point, []).append((j, pref))
    return out


def _solve_chain(tree: _Tree, order: tuple[str, ...], candidates: dict[str, list[tuple[int, float]]],
                 fixed: Mapping[str, int]) -> dict[str, int]:
    """Place the points of one limb on the skeleton, in order down one branch.

    Each point takes one of its candidate joints or stays empty (fixed points must take their
    joint); every placed point must lie strictly below the previous placed one. The best
    placement has the largest total preference, then the fewest joints skipped between placed
    neighbours.
    """
    options = []
    for point in order:
        if point in fixed:
            options.append([(fixed[point], 10.0)])
        else:
            options.append(candidates.get(point, []) + [(None, 0.0)])
    best: tuple[float, float, list] = (-1.0, 0.0, [])

    def walk(k: int, last: int | None, score: float, gaps: float, chosen: list):
        nonlocal best
        if k == len(order):
            if (score, -gaps) > (best[0], -best[1]):
                best = (score, gaps, list(chosen))
            return
        for joint, pref in options[k]:
            if joint is None:
                walk(k + 1, last, score, gaps, chosen + [None])
            elif last is None or tree.below(last, joint):
                gap = 0.0 if last is None else tree.depth[joint] - tree.depth[last] - 1
                walk(k + 1, joint, score + pref, gaps + gap, chosen + [joint])

    walk(0, None, 0.0, 0.0, [])
    return {p: j for p, j in zip(order, best[2]) if j is not None}


def _only(items: list[int]) -> int | None:
    return items[0] if len(items) == 1 else None


def _child_towards(tree: _Tree, a: int, b: int) -> int:
    """The child of ``a`` on the way down to its descendant ``b``."""
    while tree.parents[b] != a:
        b = tree.parents[b]
    return b


def _end_site_child(tree: _Tree, j: int) -> int | None:
    ends = [c for c in tree.kids[j] if tree.end[c]]
    return ends[0] if ends else None


def _nonzero(tree: _Tree, j: int | None) -> int | None:
    if j is None:
        return None
    return j if np.linalg.norm(tree.skeleton.offsets[j]) > 1e-9 else None


def _fill_arm(tree: _Tree, side: str, got: dict[str, int], notes: list[str]) -> None:
    if "shoulder" not in got and "elbow" in got:
        p = tree.real_parent(got["elbow"])
        if p >= 0 and ("clavicle" not in got or tree.below(got["clavicle"], p)):
            got["shoulder"] = p
            notes.append(f"{side}_shoulder: the elbow's parent")
    if "elbow" not in got and "wrist" in got:
        p = tree.real_parent(got["wrist"])
        if p >= 0 and ("shoulder" in got and tree.below(got["shoulder"], p)):
            got["elbow"] = p
            notes.append(f"{side}_elbow: the wrist's parent")
    if "elbow" not in got and "shoulder" in got:
        c = _only(tree.real_children(got["shoulder"]))
        if c is not None:
            got["elbow"] = c
            notes.append(f"{side}_elbow: the shoulder's only child")
    if "wrist" not in got and "elbow" in got:
        c = _only(tree.real_children(got["elbow"]))
        if c is not None:
            got["wrist"] = c
            notes.append(f"{side}_wrist: the elbow's only child")
    if "hand" not in got and "wrist" in got:
        w = got["wrist"]
        kids = tree.real_children(w)
        middle = [c for c in kids if "middle" in tree.parts[c].core]
        index = [c for c in kids if "index" in tree.parts[c].core]
        end = _end_site_child(tree, w)
        if middle:
            got["hand"] = middle[0]
            notes.append(f"{side}_hand: the middle finger's base")
        elif index:
            got["hand"] = index[0]
            notes.append(f"{side}_hand: the index finger's base")
        elif end is not None:
            got["hand"] = end
            notes.append(f"{side}_hand: the wrist's End Site"
                         + (" (zero length)" if _nonzero(tree, end) is None else ""))
        elif _only(kids) is not None:
            got["hand"] = kids[0]
            notes.append(f"{side}_hand: the wrist's only child")


def _fill_leg(tree: _Tree, side: str, got: dict[str, int], notes: list[str]) -> None:
    if "hip" not in got and "knee" in got:
        p = tree.real_parent(got["knee"])
        if p >= 0:
            got["hip"] = p
            notes.append(f"{side}_hip: the knee's parent")
    if "knee" not in got and "ankle" in got:
        p = tree.real_parent(got["ankle"])
        if p >= 0 and ("hip" in got and tree.below(got["hip"], p)):
            got["knee"] = p
            notes.append(f"{side}_knee: the ankle's parent")
    if "knee" not in got and "hip" in got:
        c = _only(tree.real_children(got["hip"]))
        if c is not None:
            got["knee"] = c
            notes.append(f"{side}_knee: the hip's only child")
    if "ankle" not in got and "knee" in got:
        c = _only(tree.real_children(got["knee"]))
        if c is not None:
            got["ankle"] = c
            notes.append(f"{side}_ankle: the knee's only child")
    if "toe" not in got and "ankle" in got:
        c = _only(tree.real_children(got["ankle"]))
        end = _end_site_child(tree, got["ankle"])
        if c is not None:
            got["toe"] = c
            notes.append(f"{side}_toe: the ankle's only child")
        elif end is not None:
            got["toe"] = end
            notes.append(f"{side}_toe: the ankle's End Site")


def _find_limbs(tree: _Tree, fixed: Mapping[str, int], notes: list[str]) -> dict[str, int]:
    found: dict[str, int] = {}
    for side in SIDES:
        for order, words, fill in ((_ARM_ORDER, _ARM_WORDS, _fill_arm),
                                   (_LEG_ORDER, _LEG_WORDS, _fill_leg)):
            mine = {p[len(side) + 1:]: j for p, j in fixed.items() if p.startswith(side + "_")}
            got = _solve_chain(tree, order, _limb_candidates(tree, side, words), mine)
            fill(tree, side, got, notes)
            found.update({f"{side}_{p}": j for p, j in got.items() if p != "hipdrop"})
    return found


def _find_axial(tree: _Tree, found: dict[str, int], fixed: Mapping[str, int],
                notes: list[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    parts = tree.parts
    real = [j for j in range(len(parts)) if not tree.end[j] and not _is_helper(parts[j])]

    head = fixed.get("head")
    if head is None:
        heads = [j for j in real if parts[j].side is None and parts[j].stem == "head"]
        if heads:
            head = min(heads, key=lambda j: tree.depth[j])
    if head is None:
        return out
    out["head"] = head
    above_head = tree.ancestors(head)

    # pelvis: a hips/pelvis-named joint above both hips, else where the legs meet
    pelvis = fixed.get("pelvis")
    hips = [found.get(f"{s}_hip") for s in SIDES]
    meet = tree.common_ancestor(hips[0], hips[1]) if None not in hips else None
    if pelvis is None:
        named = [j for j in real if parts[j].side is None and parts[j].stem in _PELVIS_WORDS
                 and j in above_head and (meet is None or j == meet or tree.below(j, meet))]
        if named:
            pelvis = max(named, key=lambda j: tree.depth[j])
        elif meet is not None and meet in above_head:
            pelvis = meet
            notes.append("pelvis: the joint where the legs meet")
        elif above_head:
            pelvis = above_head[-1]
            notes.append("pelvis: the skeleton root")
    if pelvis is None:
        return out
    out["pelvis"] = pelvis
    between = [j for j in above_head if tree.below(pelvis, j)]  # strictly between, nearest head first

    neck = fixed.get("neck_base")
    if neck is None:
        necks = [j for j in between if parts[j].stem in _NECK_WORDS]
        if necks:
            neck = necks[-1]
        elif between:
            neck = between[0]
            notes.append("neck_base: the head's parent")
    if neck is None:
        return out
    out["neck_base"] = neck

    chest = fixed.get("chest")
    if chest is None:
        roots = [found.get(f"{s}_clavicle", found.get(f"{s}_shoulder")) for s in SIDES]
        below_neck = [j for j in between if tree.below(j, neck)]
        if None not in roots:
            branch = tree.common_ancestor(tree.common_ancestor(roots[0], roots[1]), head)
            if branch in below_neck:
                chest = branch
        if chest is None:
            named = [j for j in below_neck if parts[j].stem in _CHEST_WORDS]
            if named:
                chest = named[0]
            elif below_neck:
                chest = below_neck[0]
                notes.append("chest: the neck base's parent")
    if chest is None:
        return out
    out["chest"] = chest

    spine = fixed.get("spine_base")
    if spine is None:
        if tree.below(pelvis, chest) and tree.parents[chest] != pelvis:
            spine = _child_towards(tree, pelvis, chest)
        else:
            spine = pelvis
            notes.append("spine_base: the pelvis (no joint between pelvis and chest)")
    out["spine_base"] = spine
    return out


def _find_clavicle_fallback(tree: _Tree, found: dict[str, int], notes: list[str]) -> None:
    """A skeleton without clavicle joints: the clavicle point is the chest (its sternal end)."""
    for side in SIDES:
        key = f"{side}_clavicle"
        if key not in found and f"{side}_shoulder" in found and "chest" in found:
            if tree.below(found["chest"], found[f"{side}_shoulder"]):
                found[key] = found["chest"]
                notes.append(f"{key}: the chest (no clavicle joint)")


def _find_extras(tree: _Tree, found: dict[str, int], fixed: Mapping[str, int]) -> dict[str, int]:
    extras: dict[str, int] = {}

    def tip(j: int, words: set[str]) -> int | None:
        named = [c for c in tree.kids[j] if tree.parts[c].stem in words or
                 tree.parts[c].core in words]
        for c in named + [c for c in tree.kids[j] if tree.end[c]]:
            if _nonzero(tree, c) is not None:
                return c
        return None

    if "head" in found:
        t = fixed.get("head_top", tip(found["head"], _HEAD_TOP_WORDS))
        if t is not None:
            extras["head_top"] = t
    for side in SIDES:
        key = f"{side}_toe_tip"
        toe = found.get(f"{side}_toe")
        t = fixed.get(key)
        if t is None and toe is not None and not tree.end[toe]:
            t = tip(toe, _TOE_TIP_WORDS)
        if t is not None:
            extras[key] = t
    return extras


def find_body_map(skeleton: Skeleton, override: Mapping[str, str] | str | os.PathLike | None = None
                  ) -> BodyMap:
    """Find the canonical body points of a skeleton.

    Takes a :class:`Skeleton` (any convention; names are matched case-insensitively, see the
    module docstring) and optionally an override: a mapping canonical point -> joint name, or the
    path of a TOML override file (:func:`load_body_map_override`). Override entries win; the
    search builds the rest around them. Returns a :class:`BodyMap` of joint indices.

    Raises :class:`BodyMapOverrideError` for an invalid override (naming file and key) and
    :class:`BodyMapError` when some canonical points cannot be found; its ``missing`` lists all
    of them and the message lists the skeleton's joint names.
    """
    if override is None:
        wanted: dict[str, str] = {}
    elif isinstance(override, (str, os.PathLike)):
        wanted = load_body_map_override(override, skeleton)
    else:
        wanted = _check_override(override, skeleton, None)
    fixed = {p: _resolve_joint(n, skeleton.names) for p, n in wanted.items()}

    tree = _Tree(skeleton)
    notes: list[str] = []
    limb_fixed = {p: j for p, j in fixed.items() if p in CANONICAL_POINTS and p not in AXIAL_POINTS}
    found = _find_limbs(tree, limb_fixed, notes)
    found.update(_find_axial(tree, found, fixed, notes))
    _find_clavicle_fallback(tree, found, notes)
    found.update({p: j for p, j in fixed.items() if p in CANONICAL_POINTS})

    missing = [p for p in CANONICAL_POINTS if p not in found]
    if missing:
        label = f"skeleton {skeleton.name!r}" if skeleton.name else "skeleton"
        raise BodyMapError(
            f"{label}: cannot find canonical body points {', '.join(missing)} "
            f"(joints: {', '.join(skeleton.names)}); name them in a [body_map] override file",
            missing)
    extras = _find_extras(tree, found, fixed)
    return BodyMap({p: found[p] for p in CANONICAL_POINTS},
                   {p: extras[p] for p in EXTRA_POINTS if p in extras},
                   skeleton.names, notes)
