"""Characters: skeletons generated from body proportions, the library file, and morphing.

A :class:`Character` is a name plus the fourteen segment lengths of
:class:`vrfighter.motion.morphology.Morphology` (the symmetric mean fields, metres), a vertebra count, a
display colour and a description. :func:`build_skeleton` turns it into one canonical skeleton,
the same topology for every character, that :func:`vrfighter.motion.bodymap.find_body_map` recognises and
that :func:`vrfighter.motion.morphology.measure` measures back to the character's lengths exactly.

Segments (:data:`SEGMENTS`; same names and meanings as in :mod:`vrfighter.motion.morphology`):
``clavicle upper_arm forearm hand thigh shank foot hip_drop ankle_height spine neck head
shoulder_width hip_width``. ``hand`` is wrist -> hand point (the knuckles: where a fist
strikes), ``foot`` ankle -> ball of the foot, ``head`` the head joint (skull base) -> the top of
the head.

**Height.** A character's ``height_m`` is the morphology's standing height, the joint chain from
the sole to the top of the head: ``ankle_height + shank + thigh + hip_drop + spine + neck +
head`` (:data:`VERTICAL_SEGMENTS`). :func:`build_skeleton` stacks exactly these segments
vertically with the soles at y = 0, so the rest skeleton's head-top End Site is at
``y = height_m`` and :func:`~vrfighter.motion.morphology.measure` returns ``height_m`` to rounding. The top
of the head is the vertex (no hair), which is how stature is measured.

**Proportions from a height.** :data:`DEFAULT_RATIOS` gives every segment as a fraction of
stature ``H``, for joint centres, after the anthropometric table of Drillis & Contini (1966) as
reprinted by Winter (*Biomechanics and Motor Control of Human Movement*, fig. 4.1):

- ``ankle_height`` 0.039 H, ``shank`` 0.246 H (knee at 0.285 H), ``thigh`` 0.245 H (hip joint
  at the greater trochanter, 0.530 H): Winter's values;
- ``upper_arm`` 0.186 H, ``forearm`` 0.146 H: Winter's values;
- ``hand`` 0.060 H: wrist to knuckles, ~0.55 of Winter's 0.108 H wrist-to-fingertip hand;
- ``foot`` 0.085 H: ankle to the ball of the foot (half of Winter's 0.152 H foot length forward,
  0.039 H down);
- ``hip_drop`` 0.040 H, ``spine`` 0.248 H, ``neck`` 0.082 H, ``head`` 0.100 H: the neck base
  at shoulder height (Winter 0.818 H) and the skull base 0.10 H below the vertex, so that the
  vertical segments add up to exactly 1 H;
- ``shoulder_width`` 0.215 H and ``hip_width`` 0.100 H: distances between the joint centres (Winter's
  0.259 H and 0.191 H are outer breadths, over the deltoids and the trochanters);
  ``clavicle`` 0.090 H (sternal end to shoulder joint).

A character given by height keeps exactly that height: vertical segments given explicitly (as
ratios or metres) are kept, and the other vertical segments are stretched together so that the
stack adds up to ``height_m``. ``scale`` factors apply last and may change the height (a
character with shorter legs is shorter).

**The library file** (TOML; ``calibration/characters.toml`` is the shipped one), one table per
character::

    [characters.man]
    description = "adult man, 1.75 m"     # optional
    colour = [0.25, 0.45, 0.85]           # optional, RGB 0..1
    height_m = 1.75                       # stature; segments from DEFAULT_RATIOS ...
    ratios = { head = 0.11 }              # ... with these fractions of height_m instead
    segments = { foot = 0.15 }            # explicit lengths in metres (win over ratios)
    scale = { arm = 1.25 }                # factors applied last; "arm" = upper_arm and forearm,
                                          # "leg" = thigh and shank
    spine_joints = 3                      # joints between pelvis and chest, 1..6
    base = "man"                          # start from another character of the file

Without ``height_m`` every segment must be in ``segments``. With ``base``, the character starts
from the base's keys and its own keys replace them (``ratios``, ``segments`` and ``scale`` key
by key). Every mistake raises :class:`CharacterError` naming the file, the character and the
field.
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from vrfighter.geom.smooth import smoothstep

from .bodymap import BodyMap, find_body_map, joint_path
from .model import Skeleton
from .morphology import Morphology, measure

SEGMENTS: tuple[str, ...] = ("clavicle", "upper_arm", "forearm", "hand", "thigh", "shank", "foot",
                             "hip_drop", "ankle_height", "spine", "neck", "head",
                             "shoulder_width", "hip_width")
"""The segment lengths of a character, metres (Morphology's mean fields)."""
VERTICAL_SEGMENTS: tuple[str, ...] = ("ankle_height", "shank", "thigh", "hip_drop", "spine",
                                      "neck", "head")
"""The segments stacked from the sole to the top of the head: their sum is the height."""
SCALE_GROUPS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {"arm": ("upper_arm", "forearm"), "leg": ("thigh", "shank")})
"""Group names allowed in ``scale`` (same meaning as Morphology's ``arm`` and ``leg``)."""

DEFAULT_RATIOS: Mapping[str, float] = MappingProxyType({
    "clavicle": 0.090, "upper_arm": 0.186, "forearm": 0.146, "hand": 0.060,
    "thigh": 0.245, "shank": 0.246, "foot": 0.085, "hip_drop": 0.040, "ankle_height": 0.039,
    "spine": 0.248, "neck": 0.082, "head": 0.100, "shoulder_width": 0.215, "hip_width": 0.100,
})
"""Segment lengths as fractions of stature (sources in the module docstring); the vertical ones
add up to 1."""

DEFAULT_SPINE_JOINTS = 3
SPINE_JOINTS_RANGE = (1, 6)
DEFAULT_COLOUR = (0.6, 0.6, 0.6)
HEIGHT_RANGE_M = (0.3, 3.0)
"""Plausible statures; outside it the file is probably not in metres."""

CHEST_FRACTION = 0.85
"""Where the chest joint (the clavicles' root) sits along the spine, from the pelvis."""
CLAVICLE_RISE_DEG = 10.0
"""Rest elevation of the clavicle; steeper when the clavicle is longer than half the shoulder
width allows."""
TOE_PER_FOOT = 0.45
"""Toe length (ball of the foot -> toe tip End Site) as a fraction of ``foot``."""
ANKLE_PER_FOOT_MAX = 0.8
"""``ankle_height`` must stay below this fraction of ``foot``, so that the rest foot reaches
forward from the ankle (as :func:`vrfighter.motion.morphology.measure` requires to measure it)."""

ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
JOINT_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")

_CHARACTER_KEYS = ("base", "description", "colour", "height_m", "ratios", "segments", "scale",
                   "spine_joints")


class CharacterError(ValueError):
    """A character (or library file) that cannot be used.

    ``file`` is the library file (None for a character built in code), ``character`` the
    character's name and ``field`` the offending key, dotted for sub-tables
    (``"segments.thigh"``); the message starts with all three that are known.
    """

    def __init__(self, message: str, file: str | None = None, character: str | None = None,
                 field: str | None = None):
        self.file = file
        self.character = character
        self.field = field
        self.reason = message
        where = [file] if file else []
        if character is not None:
            where.append(f"character {character!r}")
        if field is not None:
            where.append(field)
        super().__init__(": ".join(where + [message]))


# ---------------------------------------------------------------------------------------------
# The character


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_segments(segments: Mapping[str, float], spine_joints: object, colour: object,
                    file: str | None, name: str | None) -> None:
    """Every check on a complete character; raises CharacterError naming the field."""
    def fail(field: str, message: str):
        raise CharacterError(message, file, name, field)

    for key in segments:
        if key not in SEGMENTS:
            fail(key, f"unknown segment{_hint(key, SEGMENTS)}; segments: {', '.join(SEGMENTS)}")
    missing = [k for k in SEGMENTS if k not in segments]
    if missing:
        fail(missing[0], f"missing segment length(s) {', '.join(missing)}")
    for key in SEGMENTS:
        value = segments[key]
        if not _is_number(value):
            fail(key, f"must be a number of metres, got {value!r}")
        if not math.isfinite(value):
            fail(key, f"must be a finite length in metres, got {value!r}")
        # hip_drop is a drop, not a bone: hip joints level with the pelvis joint are a real
        # convention (Boxing_Toes), so 0 is allowed there and only there
        if value < 0 or (value == 0 and key != "hip_drop"):
            fail(key, f"must be a positive length in metres, got {value!r}")
    height = sum(segments[k] for k in VERTICAL_SEGMENTS)
    lo, hi = HEIGHT_RANGE_M
    if not lo <= height <= hi:
        fail("height_m", f"standing height {height:.4g} m (sum of {' + '.join(VERTICAL_SEGMENTS)}) "
                         f"is not a plausible stature ({lo}..{hi} m); lengths are in metres")
    arm = segments["upper_arm"] + segments["forearm"] + segments["hand"]
    if arm >= height:
        fail("upper_arm + forearm + hand", f"the arm ({arm:.4g} m) is longer than the "
                                           f"character's height ({height:.4g} m)")
    for key in ("clavicle", "foot", "shoulder_width", "hip_width"):
        if segments[key] >= height:
            fail(key, f"{segments[key]:.4g} m is more than the character's height "
                      f"({height:.4g} m)")
    if segments["ankle_height"] >= ANKLE_PER_FOOT_MAX * segments["foot"]:
        fail("ankle_height", f"{segments['ankle_height']:.4g} m is too high for a foot of "
                             f"{segments['foot']:.4g} m (must be under {ANKLE_PER_FOOT_MAX} x foot, "
                             "so that the foot reaches forward from the ankle)")
    lo_j, hi_j = SPINE_JOINTS_RANGE
    if not isinstance(spine_joints, int) or isinstance(spine_joints, bool) \
            or not lo_j <= spine_joints <= hi_j:
        fail("spine_joints", f"must be an integer {lo_j}..{hi_j}, got {spine_joints!r}")
    if not (isinstance(colour, (tuple, list)) and len(colour) == 3
            and all(_is_number(c) and 0.0 <= c <= 1.0 for c in colour)):
        fail("colour", f"must be three numbers 0..1 (RGB), got {colour!r}")


@dataclass(frozen=True)
class Character:
    """A fighter's body: ``segments`` maps every name of :data:`SEGMENTS` to metres.

    ``spine_joints`` is the number of vertebra joints between pelvis and chest (1..6),
    ``colour`` an RGB triple 0..1 for display, ``description`` free text and ``source`` where the
    character comes from (a file, a skeleton). Validated on construction
    (:class:`CharacterError` naming the field). Hashable; equal when every field is equal.
    """

    name: str
    segments: Mapping[str, float]
    spine_joints: int = DEFAULT_SPINE_JOINTS
    colour: tuple[float, float, float] = DEFAULT_COLOUR
    description: str = ""
    source: str = ""

    def __post_init__(self):
        file = self.source or None
        if not isinstance(self.name, str) or not self.name.strip():
            raise CharacterError(f"a character needs a non-empty name, got {self.name!r}", file)
        _check_segments(self.segments, self.spine_joints, self.colour, file, self.name)
        object.__setattr__(self, "segments",
                           MappingProxyType({k: float(self.segments[k]) for k in SEGMENTS}))
        object.__setattr__(self, "colour", tuple(float(c) for c in self.colour))

    @classmethod
    def _unchecked(cls, name: str, segments: dict[str, float], spine_joints: int,
                   colour: tuple[float, float, float], description: str, source: str
                   ) -> "Character":
        # for morph(): every check is a linear inequality on the lengths, so a convex
        # combination of two valid characters is valid and need not be checked each frame
        self = object.__new__(cls)
        for key, value in (("name", name), ("segments", MappingProxyType(segments)),
                           ("spine_joints", spine_joints), ("colour", colour),
                           ("description", description), ("source", source)):
            object.__setattr__(self, key, value)
        return self

    def __hash__(self) -> int:
        return hash((self.name, tuple(self.segments.values()), self.spine_joints, self.colour,
                     self.description, self.source))

    @property
    def height_m(self) -> float:
        """Standing height, sole to top of the head: the sum of :data:`VERTICAL_SEGMENTS`."""
        return float(sum(self.segments[k] for k in VERTICAL_SEGMENTS))

    @property
    def pelvis_height(self) -> float:
        """Height of the pelvis joint in the rest pose: hip_drop + thigh + shank + ankle_height."""
        s = self.segments
        return s["hip_drop"] + s["thigh"] + s["shank"] + s["ankle_height"]

    @property
    def arm(self) -> float:
        """upper_arm + forearm (shoulder -> wrist), as Morphology's ``arm``."""
        return self.segments["upper_arm"] + self.segments["forearm"]

    @property
    def leg(self) -> float:
        """thigh + shank (hip -> ankle), as Morphology's ``leg``."""
        return self.segments["thigh"] + self.segments["shank"]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: name, height_m, segments (name -> m), spine_joints, colour, description."""
        return {"name": self.name, "height_m": self.height_m,
                "segments": dict(self.segments), "spine_joints": self.spine_joints,
                "colour": list(self.colour), "description": self.description,
                "source": self.source}

    def with_name(self, name: str, description: str | None = None) -> "Character":
        """The same body under another name."""
        return Character(name, self.segments, self.spine_joints, self.colour,
                         self.description if description is None else description, self.source)


def _hint(key: str, choices) -> str:
    close = difflib.get_close_matches(key, list(choices), n=3)
    return f" (did you mean {', '.join(close)}?)" if close else ""


# ---------------------------------------------------------------------------------------------
# Library files


def _segments_from_spec(spec: Mapping[str, Any], file: str | None, name: str) -> dict[str, float]:
    """Resolve one merged character table (see the module docstring) into segment lengths."""
    def fail(field: str, message: str):
        raise CharacterError(message, file, name, field)

    def table(key: str, allowed) -> dict[str, float]:
        value = spec.get(key, {})
        if not isinstance(value, dict):
            fail(key, f"must be a table of segment = number, got {value!r}")
        for k, v in value.items():
            if k not in allowed:
                fail(f"{key}.{k}", f"unknown segment{_hint(k, allowed)}; allowed: {', '.join(allowed)}")
            if not _is_number(v) or not math.isfinite(v):
                fail(f"{key}.{k}", f"must be a finite number, got {v!r}")
            zero_ok = key != "scale" and k == "hip_drop"  # see _check_segments
            if v < 0 or (v == 0 and not zero_ok):
                fail(f"{key}.{k}", f"must be positive, got {v!r}")
        return {k: float(v) for k, v in value.items()}

    ratios = table("ratios", SEGMENTS)
    explicit = table("segments", SEGMENTS)
    scale = table("scale", SEGMENTS + tuple(SCALE_GROUPS))

    height = spec.get("height_m")
    if height is None:
        if ratios:
            fail("ratios", "ratios are fractions of height_m; give height_m too")
        missing = [k for k in SEGMENTS if k not in explicit]
        if missing:
            fail(f"segments.{missing[0]}",
                 f"missing segment length(s) {', '.join(missing)} (give them in metres under "
                 "segments, or give height_m for anthropometric defaults)")
        lengths = dict(explicit)
    else:
        if not _is_number(height) or not math.isfinite(height):
            fail("height_m", f"must be a finite number of metres, got {height!r}")
        lo, hi = HEIGHT_RANGE_M
        if not lo <= height <= hi:
            fail("height_m", f"{height!r} is not a plausible stature in metres ({lo}..{hi})")
        fractions = {**DEFAULT_RATIOS, **ratios}
        lengths = {k: fractions[k] * height for k in SEGMENTS}
        lengths.update(explicit)
        fixed = [k for k in VERTICAL_SEGMENTS if k in ratios or k in explicit]
        free = [k for k in VERTICAL_SEGMENTS if k not in fixed]
        taken = sum(lengths[k] for k in fixed)
        if free:
            room = height - taken
            if room <= 0:
                fail("height_m", f"the given vertical segments ({', '.join(fixed)}) add up to "
                                 f"{taken:.4g} m, leaving nothing of height_m = {height} m for "
                                 f"{', '.join(free)}")
            stretch = room / sum(lengths[k] for k in free)
            for k in free:
                lengths[k] *= stretch
        elif abs(taken - height) > 1e-6 * height:
            fail("height_m", f"all vertical segments are given and add up to {taken:.6g} m, not "
                             f"height_m = {height} m; leave one out or drop height_m")
    for key, factor in scale.items():
        for k in SCALE_GROUPS.get(key, (key,)):
            lengths[k] *= factor
    return lengths


def _merged_spec(name: str, tables: Mapping[str, Any], file: str | None,
                 seen: tuple[str, ...] = ()) -> dict[str, Any]:
    """The character's own table over its base's (recursively), sub-tables merged by key."""
    own = tables[name]
    if not isinstance(own, dict):
        raise CharacterError(f"must be a table, got {own!r}", file, name)
    for key in own:
        if key not in _CHARACTER_KEYS:
            raise CharacterError(f"unknown field{_hint(key, _CHARACTER_KEYS)}; fields: "
                                 f"{', '.join(_CHARACTER_KEYS)}", file, name, key)
    base_name = own.get("base")
    if base_name is None:
        return dict(own)
    if not isinstance(base_name, str):
        raise CharacterError(f"must be the name of another character, got {base_name!r}",
                             file, name, "base")
    if base_name not in tables:
        raise CharacterError(f"no character {base_name!r} in the file{_hint(base_name, tables)}",
                             file, name, "base")
    if base_name == name or base_name in seen:
        raise CharacterError(f"circular base: {' -> '.join(seen + (name, base_name))}",
                             file, name, "base")
    merged = _merged_spec(base_name, tables, file, seen + (name,))
    merged.pop("base", None)
    for key, value in own.items():
        if key in ("ratios", "segments", "scale") and isinstance(value, dict) \
                and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def character_from_spec(name: str, spec: Mapping[str, Any], file: str | None = None,
                        library: Mapping[str, Any] | None = None) -> Character:
    """One character from its TOML table ``spec`` (``library``: the other tables, for ``base``).

    Raises :class:`CharacterError` naming ``file``, the character and the field.
    """
    tables = dict(library or {})
    tables[name] = spec
    merged = _merged_spec(name, tables, file)
    lengths = _segments_from_spec(merged, file, name)
    description = merged.get("description", "")
    if not isinstance(description, str):
        raise CharacterError(f"must be a string, got {description!r}", file, name, "description")
    colour = merged.get("colour", DEFAULT_COLOUR)
    spine_joints = merged.get("spine_joints", DEFAULT_SPINE_JOINTS)
    if isinstance(colour, list):
        colour = tuple(colour)
    # proportions, spine_joints and colour: the same checks as in code, with the file named
    _check_segments(lengths, spine_joints, colour, file, name)
    return Character(name, lengths, spine_joints, colour, description, file or "")


def parse_characters(data: Mapping[str, Any], file: str | None = None) -> dict[str, Character]:
    """Characters of a parsed library (``{"characters": {name: table}}``), in file order."""
    for key in data:
        if key != "characters":
            raise CharacterError(f"unknown top-level key {key!r}; characters go in "
                                 "[characters.NAME] tables", file, field=key)
    tables = data.get("characters")
    if not isinstance(tables, dict) or not tables:
        raise CharacterError("no characters: expected [characters.NAME] tables", file)
    return {name: character_from_spec(name, tables[name], file, tables) for name in tables}


def load_characters(path: str | os.PathLike) -> dict[str, Character]:
    """Read a character library TOML file (schema in the module docstring).

    Returns name -> :class:`Character` in file order. Raises :class:`CharacterError` naming the
    file (and character and field) for an unreadable file, bad TOML or a bad character.
    """
    file = str(path)
    if os.path.exists(path) and not os.path.isfile(path):
        raise CharacterError("cannot read file: not a regular file", file)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise CharacterError(f"cannot read file: {exc.strerror or exc}", file) from None
    except tomllib.TOMLDecodeError as exc:
        raise CharacterError(f"not valid TOML: {exc}", file) from None
    except UnicodeDecodeError as exc:
        raise CharacterError(f"not UTF-8 text (byte {exc.start}): save the file as UTF-8", file) from None
    except RecursionError:  # tomllib recurses into nested arrays and inline tables
        raise CharacterError("not valid TOML: arrays or tables nested too deep", file) from None
    return parse_characters(data, file)


def find_character(characters: Mapping[str, Character], name: str) -> Character:
    """``characters[name]``, or a CharacterError listing the known names (and close ones)."""
    if name in characters:
        return characters[name]
    raise CharacterError(f"unknown character{_hint(name, characters)}; known: "
                         f"{', '.join(characters)}", character=name)


# ---------------------------------------------------------------------------------------------
# An actor of the database as a character


def _spine_joints_of(skeleton: Skeleton, body_map: BodyMap) -> int:
    bones = len(joint_path(skeleton, body_map["pelvis"], body_map["chest"]))
    lo, hi = SPINE_JOINTS_RANGE
    return int(min(max(bones - 1, lo), hi))


def character_from_skeleton(skeleton: Skeleton, body_map: BodyMap | None = None,
                            morphology: Morphology | None = None, *, name: str | None = None,
                            spine_joints: int | None = None,
                            colour: tuple[float, float, float] = DEFAULT_COLOUR) -> Character:
    """An actor's body as a character: the canonical topology with that actor's lengths.

    Takes the actor's rest :class:`Skeleton`, optionally its body map and morphology (found and
    measured if not given); the segments are the morphology's left/right means.
    ``spine_joints`` defaults to the actor's own count of joints between pelvis and chest
    (clamped to 1..6). Raises :class:`CharacterError` if the lengths are impossible.
    """
    body_map = body_map or find_body_map(skeleton)
    morphology = morphology or measure(skeleton, body_map)
    label = name or skeleton.name or "actor"
    estimated = [k for k in SEGMENTS if k in morphology.estimated]
    description = f"actor skeleton {skeleton.name or label}"
    if estimated:
        description += f" (estimated: {', '.join(estimated)})"
    return Character(label, {k: float(getattr(morphology, k)) for k in SEGMENTS},
                     _spine_joints_of(skeleton, body_map) if spine_joints is None else spine_joints,
                     colour, description, f"skeleton {skeleton.name}" if skeleton.name else "skeleton")


# ---------------------------------------------------------------------------------------------
# The canonical skeleton

CANONICAL_JOINTS: Mapping[str, str] = MappingProxyType({
    "pelvis": "Hips", "spine_base": "Spine", "chest": "Chest", "neck_base": "Neck", "head": "Head",
    **{f"{side}_{point}": f"{Side}{joint}" for side, Side in (("left", "Left"), ("right", "Right"))
       for point, joint in (("clavicle", "Shoulder"), ("shoulder", "Arm"),
                            ("elbow", "ForeArm"), ("wrist", "Hand"), ("hand", "Hand_end"),
                            ("hip", "UpLeg"), ("knee", "Leg"), ("ankle", "Foot"),
                            ("toe", "ToeBase"))},
    "head_top": "Head_end", "left_toe_tip": "LeftToeBase_end", "right_toe_tip": "RightToeBase_end",
})
"""Canonical (and extra) body point -> joint name on every built skeleton."""


def spine_joint_names(spine_joints: int) -> tuple[str, ...]:
    """Names of the vertebra joints between pelvis and chest: Spine, Spine1, Spine2, ..."""
    return ("Spine",) + tuple(f"Spine{i}" for i in range(1, spine_joints))


def _clavicle_offsets(clavicle: float, shoulder_width: float) -> tuple[float, float, float]:
    """(sternal end x from the chest, clavicle dx, dy) for a left clavicle in the T-pose.

    The clavicle rises by :data:`CLAVICLE_RISE_DEG` from a sternal end beside the chest joint;
    if it is too long for half the shoulder width at that angle, its sternal end is on the chest
    joint and it rises more steeply.
    """
    half = 0.5 * shoulder_width
    rise = math.radians(CLAVICLE_RISE_DEG)
    dx = clavicle * math.cos(rise)
    if dx <= half:
        return half - dx, dx, clavicle * math.sin(rise)
    return 0.0, half, math.sqrt(max(clavicle * clavicle - half * half, 0.0))


def build_skeleton(character: Character) -> Skeleton:
    """The character's skeleton in a clean T-pose (metres, Y up, facing +Z, its left = +X).

    Topology (every character the same, except for the number of vertebrae)::

        Hips (root, 6 channels) -> Spine, Spine1, ... (spine_joints) -> Chest -> Neck -> Head -> Head_end
        Chest -> LeftShoulder (clavicle) -> LeftArm (shoulder) -> LeftForeArm -> LeftHand (wrist)
              -> LeftHand_end (hand point)
        Hips -> LeftUpLeg (hip) -> LeftLeg (knee) -> LeftFoot (ankle) -> LeftToeBase (ball)
             -> LeftToeBase_end (toe tip)
        and Right* likewise, mirrored in X.

    The root offset puts the pelvis at ``character.pelvis_height`` so the soles (ankle height
    below the ankle, the ball of the foot) are at y = 0. The spine runs straight up: the
    vertebrae share :data:`CHEST_FRACTION` of ``spine`` evenly up to the chest, the rest goes
    from the chest to the neck base. Arms are horizontal along +-X, feet point along +Z.
    Channels: the root ``Xposition Yposition Zposition Zrotation Yrotation Xrotation``, every other
    joint ``Zrotation Yrotation Xrotation``, End Sites none. Measuring the result with
    :func:`vrfighter.motion.morphology.measure` gives back the character's segments and height.
    """
    s = character.segments
    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    ends: list[bool] = []

    def add(name: str, parent: int, offset, end: bool = False) -> int:
        names.append(name)
        parents.append(parent)
        offsets.append(tuple(float(v) for v in offset))
        ends.append(end)
        return len(names) - 1

    hips = add("Hips", -1, (0.0, character.pelvis_height, 0.0))
    toe_z = math.sqrt(s["foot"] ** 2 - s["ankle_height"] ** 2)
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        j = add(f"{side}UpLeg", hips, (sign * 0.5 * s["hip_width"], -s["hip_drop"], 0.0))
        j = add(f"{side}Leg", j, (0.0, -s["thigh"], 0.0))
        j = add(f"{side}Foot", j, (0.0, -s["shank"], 0.0))
        j = add(f"{side}ToeBase", j, (0.0, -s["ankle_height"], toe_z))
        add(f"{side}ToeBase_end", j, (0.0, 0.0, TOE_PER_FOOT * s["foot"]), end=True)

    n = character.spine_joints
    vertebra = CHEST_FRACTION * s["spine"] / (n + 1)
    j = hips
    for name in spine_joint_names(n):
        j = add(name, j, (0.0, vertebra, 0.0))
    chest = add("Chest", j, (0.0, vertebra, 0.0))
    neck = add("Neck", chest, (0.0, (1.0 - CHEST_FRACTION) * s["spine"], 0.0))
    head = add("Head", neck, (0.0, s["neck"], 0.0))
    add("Head_end", head, (0.0, s["head"], 0.0), end=True)

    sternal_x, clav_dx, clav_dy = _clavicle_offsets(s["clavicle"], s["shoulder_width"])
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        j = add(f"{side}Shoulder", chest, (sign * sternal_x, 0.0, 0.0))
        j = add(f"{side}Arm", j, (sign * clav_dx, clav_dy, 0.0))
        j = add(f"{side}ForeArm", j, (sign * s["upper_arm"], 0.0, 0.0))
        j = add(f"{side}Hand", j, (sign * s["forearm"], 0.0, 0.0))
        add(f"{side}Hand_end", j, (sign * s["hand"], 0.0, 0.0), end=True)

    channels = tuple(() if e else (ROOT_CHANNELS if k == 0 else JOINT_CHANNELS)
                     for k, e in enumerate(ends))
    return Skeleton(tuple(names), np.array(parents), np.array(offsets), channels, tuple(ends),
                    units="m", scale_to_m=1.0, name=character.name)


# ---------------------------------------------------------------------------------------------
# Morphing


def morph(a: Character, b: Character, alpha: float) -> Character:
    """The character ``alpha`` of the way from ``a`` to ``b`` (lengths and colour linear).

    ``alpha`` is clamped to [0, 1]; ``alpha = 0`` returns ``a``. The result keeps ``a``'s
    topology (``spine_joints``): when ``b`` has another vertebra count its total spine length is
    reached all the same; at ``alpha = 1`` the result is ``b`` itself if the counts match, else
    ``b``'s lengths on ``a``'s topology (switch to ``b`` once the morph is over). Raises
    ValueError for a NaN ``alpha``.
    """
    alpha = float(alpha)
    if math.isnan(alpha):
        raise ValueError("morph: alpha is NaN")
    if alpha <= 0.0:
        return a
    if alpha >= 1.0:
        if a.spine_joints == b.spine_joints:
            return b
        return Character._unchecked(f"{a.name}>{b.name}", dict(b.segments), a.spine_joints,
                                    b.colour, f"{b.name}'s lengths on {a.name}'s spine", "morph")
    segments = {k: a.segments[k] + alpha * (b.segments[k] - a.segments[k]) for k in SEGMENTS}
    colour = tuple(float(ca + alpha * (cb - ca)) for ca, cb in zip(a.colour, b.colour))
    return Character._unchecked(f"{a.name}>{b.name}", segments, a.spine_joints, colour,
                                f"{alpha:.3f} of the way from {a.name} to {b.name}", "morph")

@dataclass(frozen=True)
class Morph:
    """A switch from character ``start`` to ``end`` spread over ``duration`` seconds.

    :meth:`at` gives the character at time ``t`` (same clock as ``start_time``): ``start``
    before ``start_time``, ``end`` itself from ``start_time + duration`` on, and in between
    :func:`morph` with a :func:`smoothstep` easing, so bone lengths change continuously and
    without a jolt at either end. A zero duration switches at once. To switch again during a
    morph, start a new one from ``morph.at(now)``.
    """

    start: Character
    end: Character
    start_time: float
    duration: float

    def __post_init__(self):
        if not math.isfinite(self.start_time):
            raise ValueError(f"Morph: start_time must be finite, got {self.start_time!r}")
        if not math.isfinite(self.duration) or self.duration < 0:
            raise ValueError(f"Morph: duration must be >= 0 seconds, got {self.duration!r}")

    @property
    def end_time(self) -> float:
        return self.start_time + self.duration

    def alpha(self, t: float) -> float:
        """Eased progress in [0, 1] at time ``t``."""
        if t >= self.end_time:
            return 1.0
        if t <= self.start_time:
            return 0.0
        return smoothstep((t - self.start_time) / self.duration)

    def finished(self, t: float) -> bool:
        """True from ``end_time`` on (then :meth:`at` returns ``end``)."""
        return t >= self.end_time

    def at(self, t: float) -> Character:
        """The character at time ``t``."""
        if self.finished(t):
            return self.end
        return morph(self.start, self.end, self.alpha(t))


__all__ = ["Character", "CharacterError", "Morph", "SEGMENTS", "VERTICAL_SEGMENTS",
           "SCALE_GROUPS", "DEFAULT_RATIOS", "DEFAULT_SPINE_JOINTS", "DEFAULT_COLOUR",
           "CANONICAL_JOINTS", "build_skeleton", "character_from_skeleton", "character_from_spec",
           "find_character", "load_characters", "morph", "parse_characters",
           "spine_joint_names"]
