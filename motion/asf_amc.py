"""Acclaim ASF skeletons and AMC motions (the CMU and HDM05 format).

An ASF file describes bones in the rest pose: each bone has a world ``direction`` and a
``length``, an ``axis`` (the orientation of the bone's own frame, in which its AMC rotations are
expressed) and its ``dof`` list. An AMC file gives, per frame, one line per bone with the values
of its dofs. We turn that into the joint-based data model of :mod:`vrfighter.motion.model`:

- joint 0 is ``root``; then one joint per bone, depth-first along ``:hierarchy``, each joint sitting
  at the START of its bone (its offset is the parent bone's ``direction * length``); every leaf
  bone gets an End Site ``<bone>_end`` at the bone's far end;
- the local rotation of bone b is ``L_b = C_b @ M_b @ C_b.T`` with ``C_b`` from the ASF axis and
  ``M_b`` from the AMC values, both composed so that the first listed axis acts first (for
  ``rx ry rz``: ``M_b = Rz @ Ry @ Rx``); the root likewise, with ``C_root`` from its
  ``orientation`` and ``axis`` and ``M_root`` from RX RY RZ in the root ``order``;
- the root translation is the root ``position`` plus the AMC TX TY TZ (world frame).

Lengths stay in the file's unit (``scale_to_m = 0.0254 / length``, 0.056444 for CMU's 0.45);
angles come out as matrices. Every malformed input raises :class:`MotionFormatError` naming the
file and the 1-based line.

AMC frame blocks are large (CMU 135_02: 5,202 frames x 30 lines), so frames are read by a NumPy
fast path when every frame lists the same bones in the same order; anything else goes through a
line-by-line reader that accepts the same files and points at the offending line.
"""

from __future__ import annotations

import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import MotionFormatError
from .limits import BYTES_PER_JOINT_FRAME, MAX_ABS_VALUE, MAX_HIERARCHY_DEPTH, check_motion_size, memory_bound
from .model import Motion, Skeleton
from .rotations import euler_to_matrix

DEFAULT_FPS = 120.0  # CMU and HDM05 both capture at 120 Hz; AMC files do not say.
CMU_LENGTH = 0.45  # ASF ":units length" of CMU/Vicon files: 1/0.45 inch per unit.
INCH_M = 0.0254

# Frame rates recognised in a trailing "_<fps>.amc" (HDM05 names files ..._<index>_<fps>.amc).
_NAME_FPS = re.compile(r"_\d+_(\d+)\.amc$", re.IGNORECASE)
_COMMON_RATES = {24, 25, 30, 48, 50, 60, 100, 120, 200, 240, 250, 480, 500}
_MAX_FRAME_DIGITS = 12  # keeps frame numbers within int64
# ":units length L" means 1/L inch per unit; beyond these the metre scale over- or underflows.
MIN_LENGTH_UNIT = 1e-6
MAX_LENGTH_UNIT = 1e6

_ROTATION_DOFS = {"rx": "Xrotation", "ry": "Yrotation", "rz": "Zrotation"}
_POSITION_DOFS = {"tx": "Xposition", "ty": "Yposition", "tz": "Zposition"}


@dataclass(frozen=True)
class AsfSkeleton(Skeleton):
    """A :class:`Skeleton` read from an ASF file, with what AMC reading needs on top.

    - ``axes``: ``(J, 3, 3)`` the ASF ``axis`` frame ``C`` of each joint in the rest/world frame
      (root: from ``orientation``/``axis``; identity for End Sites); AMC rotations of a joint are
      expressed in this frame;
    - ``angle_unit``: ``"deg"`` or ``"rad"``, the ASF ``:units angle``; AMC values use it unless the
      AMC says ``:DEGREES`` or ``:RADIANS``;
    - ``lengths``: ``(J,)`` ASF bone length of each bone joint, native units (0 for root and End
      Sites).

    ``offsets[0]`` holds the root ``position`` (the pre-set added to every AMC root translation).
    Channel names follow the dofs: ``rx`` -> ``Xrotation``, ``tx`` -> ``Xposition``, in file order.
    """

    axes: np.ndarray | None = None
    angle_unit: str = "deg"
    lengths: np.ndarray | None = None

    def __post_init__(self):
        super().__post_init__()
        n = len(self.names)
        axes = np.broadcast_to(np.eye(3), (n, 3, 3)) if self.axes is None else self.axes
        lengths = np.zeros(n) if self.lengths is None else self.lengths
        object.__setattr__(self, "axes", np.asarray(axes, dtype=np.float64).reshape(n, 3, 3).copy())
        object.__setattr__(self, "lengths", np.asarray(lengths, dtype=np.float64).reshape(n).copy())


# ---------------------------------------------------------------------------------------------
# shared text helpers


def _as_bytes(text: str | bytes) -> bytes:
    """File content as bytes; str is encoded Latin-1 (characters beyond it become '?')."""
    if isinstance(text, bytes):
        return text
    return text.encode("latin-1", errors="replace")


def _normalise_newlines(data: bytes) -> bytes:
    """CRLF and lone CR line ends to LF (HDM05 files mix CRLF and LF)."""
    if b"\r" not in data:
        return data
    return data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")


def _read_bytes(path: str | Path) -> bytes:
    """The bytes of ``path``; an unreadable file is a MotionFormatError naming it."""
    if Path(path).exists() and not Path(path).is_file():  # a folder, a device, a pipe: no size to bound
        raise MotionFormatError("not a regular file", str(path))
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise MotionFormatError(f"cannot read file: {exc.strerror or exc}", str(path)) from None


def _parse_float(token: str, what: str, file: str, line: int) -> float:
    """One finite number from ``token``, else MotionFormatError at ``line``."""
    try:
        value = float(token)
    except ValueError:
        raise MotionFormatError(f"{what}: {token!r} is not a number", file, line) from None
    if not math.isfinite(value):
        raise MotionFormatError(f"{what}: {token!r} is not a finite number", file, line)
    if abs(value) > MAX_ABS_VALUE:
        raise MotionFormatError(f"{what}: {token} is out of range (|value| <= {MAX_ABS_VALUE:g})", file, line)
    return value


def _parse_floats(tokens: list[str], n: int, what: str, file: str, line: int) -> list[float]:
    """Exactly ``n`` finite numbers from ``tokens``, else MotionFormatError at ``line``."""
    if len(tokens) != n:
        raise MotionFormatError(f"{what}: expected {n} number(s), found {len(tokens)}", file, line)
    return [_parse_float(t, what, file, line) for t in tokens]


def _axis_order(token: str, what: str, file: str, line: int) -> str:
    """An ASF rotation order such as ``XYZ`` (a permutation of X, Y, Z), upper case."""
    order = token.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise MotionFormatError(f"{what}: {token!r} is not an axis order like XYZ", file, line)
    return order


def axis_frame(angles_xyz: np.ndarray, order: str) -> np.ndarray:
    """The ASF ``axis`` frame ``C`` of a bone (or the root orientation).

    Takes angles about X, Y, Z in radians (``(3,)``, always x, y, z whatever the order) and the
    order in which they are applied, first letter first (``"XYZ"`` gives ``C = Rz @ Ry @ Rx``);
    returns ``(3, 3)``.
    """
    angles = np.asarray(angles_xyz, dtype=np.float64)
    by_axis = {"X": angles[0], "Y": angles[1], "Z": angles[2]}
    applied_last_first = order[::-1]
    return euler_to_matrix([by_axis[a] for a in applied_last_first], applied_last_first)


# ---------------------------------------------------------------------------------------------
# ASF


@dataclass
class _Bone:
    """One ``begin ... end`` block of ``:bonedata`` as read (angles still in the file's unit)."""

    line: int  # line of "begin"
    name: str = ""
    name_line: int = 0
    direction: tuple[float, float, float] | None = None
    length: float | None = None
    axis_angles: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis_order: str = "XYZ"
    dofs: tuple[str, ...] = ()


@dataclass
class _Asf:
    """The sections of an ASF file as read, before the skeleton is built."""

    file: str
    length_unit: float = 1.0
    angle_unit: str = "deg"
    root_order: tuple[str, ...] | None = None
    root_axis: str = "XYZ"
    root_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    root_orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bones: list[_Bone] = field(default_factory=list)
    hierarchy: list[tuple[int, list[str]]] = field(default_factory=list)  # (line, [parent, *children])
    seen: set[str] = field(default_factory=set)  # section keywords present


_READ_SECTIONS = (":units", ":root", ":bonedata", ":hierarchy")


def _asf_lines(data: bytes) -> list[tuple[int, str, tuple[str, ...]]]:
    """Non-blank lines of an ASF as ``(line number, "(" or "", tokens)``.

    Comments (``#`` to end of line) are dropped; commas and parentheses count as white space, as
    the Acclaim definition says. The middle item is ``"("`` for a line that starts with one (a
    continued ``limits`` list). Lines inside sections that are not read (``:documentation``,
    vendor sections) are left out but for their keyword line, and repeated words share one
    string, so the list stays within the readers' memory bound however the file is laid out.
    """
    out = []
    shared: dict[str, str] = {}
    skipping = False
    text = _normalise_newlines(data).decode("latin-1")
    for number, raw in enumerate(io.StringIO(text), start=1):  # lazily: no list of every line
        raw = raw.split("#", 1)[0]
        tokens = raw.replace(",", " ").replace("(", " ").replace(")", " ").split()
        if not tokens:
            continue
        if tokens[0].startswith(":"):
            skipping = tokens[0].lower() not in _READ_SECTIONS
        elif skipping:
            continue
        out.append((number, "(" if raw.lstrip().startswith("(") else "",
                    tuple(shared.setdefault(t, t) for t in tokens)))
    return out


def _read_units(asf: _Asf, number: int, tokens: list[str]) -> None:
    """One line of ``:units``: ``mass``, ``length`` (positive) or ``angle deg|rad``."""
    key = tokens[0].lower()
    if key == "length":
        (value,) = _parse_floats(tokens[1:], 1, "units length", asf.file, number)
        if value <= 0:
            raise MotionFormatError(f"units length must be positive, got {value:g}", asf.file, number)
        if not MIN_LENGTH_UNIT <= value <= MAX_LENGTH_UNIT:
            raise MotionFormatError(f"units length {value:g} is outside {MIN_LENGTH_UNIT:g}..{MAX_LENGTH_UNIT:g} "
                                    f"(1/length inch per unit; CMU writes 0.45)", asf.file, number)
        asf.length_unit = value
    elif key == "angle":
        unit = tokens[1].lower() if len(tokens) == 2 else ""
        if unit not in ("deg", "rad"):
            raise MotionFormatError(f"units angle must be 'deg' or 'rad', got {' '.join(tokens[1:])!r}",
                                    asf.file, number)
        asf.angle_unit = unit
    elif key == "mass":
        _parse_floats(tokens[1:], 1, "units mass", asf.file, number)
    else:
        raise MotionFormatError(f"unknown unit {tokens[0]!r} (expected mass, length or angle)",
                                asf.file, number)


def _read_root(asf: _Asf, number: int, tokens: list[str]) -> None:
    """One line of ``:root``: ``order``, ``axis``, ``position`` or ``orientation``."""
    key = tokens[0].lower()
    if key == "order":
        order = tuple(t.lower() for t in tokens[1:])
        for dof in order:
            if dof not in _ROTATION_DOFS and dof not in _POSITION_DOFS:
                raise MotionFormatError(f"root order: unknown token {dof!r} (expected TX TY TZ RX RY RZ)",
                                        asf.file, number)
        if len(set(order)) != len(order):
            raise MotionFormatError("root order lists a token twice", asf.file, number)
        asf.root_order = order
    elif key == "axis":
        if len(tokens) != 2:
            raise MotionFormatError("root axis: expected one order such as XYZ", asf.file, number)
        asf.root_axis = _axis_order(tokens[1], "root axis", asf.file, number)
    elif key == "position":
        asf.root_position = tuple(_parse_floats(tokens[1:], 3, "root position", asf.file, number))
    elif key == "orientation":
        asf.root_orientation = tuple(_parse_floats(tokens[1:], 3, "root orientation", asf.file, number))
    else:
        raise MotionFormatError(f"unknown root field {tokens[0]!r}", asf.file, number)


def _read_bone_field(asf: _Asf, bone: _Bone, number: int, tokens: list[str]) -> None:
    """One line inside a ``begin ... end`` bone block; limits, id, masses are not used."""
    key = tokens[0].lower()
    what = f"bone {bone.name or '?'} {key}"
    if key == "name":
        if len(tokens) != 2:
            raise MotionFormatError("bone name: expected one word", asf.file, number)
        bone.name, bone.name_line = tokens[1], number
    elif key == "direction":
        bone.direction = tuple(_parse_floats(tokens[1:], 3, what, asf.file, number))
    elif key == "length":
        (bone.length,) = _parse_floats(tokens[1:], 1, what, asf.file, number)
        if bone.length < 0:
            raise MotionFormatError(f"{what}: negative length", asf.file, number)
    elif key == "axis":
        if len(tokens) != 5:
            raise MotionFormatError(f"{what}: expected three angles and an order such as XYZ",
                                    asf.file, number)
        bone.axis_angles = tuple(_parse_floats(tokens[1:4], 3, what, asf.file, number))
        bone.axis_order = _axis_order(tokens[4], what, asf.file, number)
    elif key == "dof":
        dofs = tuple(t.lower() for t in tokens[1:])
        for dof in dofs:
            if dof == "l":
                raise MotionFormatError(f"{what}: the bone-length dof 'l' is not supported",
                                        asf.file, number)
            if dof not in _ROTATION_DOFS and dof not in _POSITION_DOFS:
                raise MotionFormatError(f"{what}: unknown dof {dof!r} (expected rx ry rz tx ty tz)",
                                        asf.file, number)
        if len(set(dofs)) != len(dofs):
            raise MotionFormatError(f"{what}: a dof is listed twice", asf.file, number)
        bone.dofs = dofs
    # "id", "limits" (and its continuation lines), "bodymass", "cofmass" and vendor fields: unused.


def _check_bone(asf: _Asf, bone: _Bone, end_line: int) -> None:
    """A finished bone block must have a name, a direction and a length."""
    for value, what in ((bone.name, "name"), (bone.direction, "direction"), (bone.length, "length")):
        if value is None or value == "":
            label = f"bone {bone.name}" if bone.name else "bone"
            raise MotionFormatError(f"{label} has no {what} (block lines {bone.line}-{end_line})",
                                    asf.file, bone.line)


def _read_bonedata(asf: _Asf, lines, i: int) -> int:
    """Read ``begin ... end`` blocks from ``lines[i]`` until the next keyword; returns the next index."""
    bone = None
    while i < len(lines) and not lines[i][2][0].startswith(":"):
        number, raw, tokens = lines[i]
        word = tokens[0].lower()
        if word == "begin":
            if bone is not None:
                raise MotionFormatError(f"'begin' inside the block opened on line {bone.line}",
                                        asf.file, number)
            bone = _Bone(line=number)
        elif word == "end":
            if bone is None:
                raise MotionFormatError("'end' without 'begin'", asf.file, number)
            _check_bone(asf, bone, number)
            asf.bones.append(bone)
            bone = None
        elif bone is None:
            raise MotionFormatError(f"{tokens[0]!r} outside a begin ... end bone block", asf.file, number)
        elif not raw.startswith("("):  # "(" lines continue a limits list
            _read_bone_field(asf, bone, number, tokens)
        i += 1
    if bone is not None:
        raise MotionFormatError("bone block without 'end'", asf.file, bone.line)
    return i


def _read_hierarchy(asf: _Asf, lines, i: int) -> int:
    """Read ``begin`` / ``parent child ...`` / ``end`` from ``lines[i]``; returns the next index."""
    opened = False
    while i < len(lines) and not lines[i][2][0].startswith(":"):
        number, _raw, tokens = lines[i]
        word = tokens[0].lower()
        if word == "begin" and len(tokens) == 1:
            opened = True
        elif word == "end" and len(tokens) == 1:
            opened = False
        elif not opened:
            raise MotionFormatError("hierarchy line outside begin ... end", asf.file, number)
        else:
            asf.hierarchy.append((number, tokens))
        i += 1
    return i


_SECTION_READERS = {":units": _read_units, ":root": _read_root}


def _read_sections(data: bytes, file: str) -> _Asf:
    """Split an ASF into its sections and read each; returns the raw :class:`_Asf`."""
    asf = _Asf(file=file)
    lines = _asf_lines(data)
    i = 0
    while i < len(lines):
        number, _raw, tokens = lines[i]
        keyword = tokens[0].lower()
        if not keyword.startswith(":"):
            raise MotionFormatError(f"expected a :keyword, found {tokens[0]!r}", file, number)
        if keyword in asf.seen and keyword in (":units", ":root", ":bonedata", ":hierarchy"):
            raise MotionFormatError(f"second {keyword} section", file, number)
        asf.seen.add(keyword)
        if keyword in _SECTION_READERS:
            reader = _SECTION_READERS[keyword]
            if len(tokens) > 1:  # e.g. ":units length 0.45" on one line is not Acclaim
                raise MotionFormatError(f"{keyword} takes its fields on the following lines", file, number)
            i += 1
            while i < len(lines) and not lines[i][2][0].startswith(":"):
                reader(asf, lines[i][0], lines[i][2])
                i += 1
        elif keyword == ":bonedata":
            i = _read_bonedata(asf, lines, i + 1)
        elif keyword == ":hierarchy":
            i = _read_hierarchy(asf, lines, i + 1)
        else:  # :version, :name, :documentation, :skin and vendor sections carry nothing we use
            i += 1
            while i < len(lines) and not lines[i][2][0].startswith(":"):
                i += 1
    for keyword in (":root", ":bonedata", ":hierarchy"):
        if keyword not in asf.seen:
            raise MotionFormatError(f"no {keyword} section", file)
    if asf.root_order is None:
        raise MotionFormatError(":root has no 'order' line", file)
    return asf


def _children_of(asf: _Asf) -> dict[str, list[str]]:
    """Children of every bone (and of ``root``) from ``:hierarchy``, checked against ``:bonedata``."""
    bones = {}
    for bone in asf.bones:
        if bone.name == "root":
            raise MotionFormatError("a bone cannot be called 'root' (the name of the root)", asf.file,
                                    bone.name_line)
        if bone.name in bones:
            raise MotionFormatError(f"bone name {bone.name!r} is used twice", asf.file, bone.name_line)
        bones[bone.name] = bone
    children: dict[str, list[str]] = {"root": []} | {name: [] for name in bones}
    parent_line: dict[str, int] = {}
    for number, tokens in asf.hierarchy:
        for name in tokens:
            if name not in children:
                raise MotionFormatError(f"hierarchy names unknown bone {name!r}", asf.file, number)
        for child in tokens[1:]:
            if child == "root":
                raise MotionFormatError("root cannot be a child", asf.file, number)
            if child in parent_line:
                raise MotionFormatError(f"bone {child!r} already has a parent (line {parent_line[child]})",
                                        asf.file, number)
            parent_line[child] = number
            children[tokens[0]].append(child)
    for bone in asf.bones:
        if bone.name not in parent_line:
            raise MotionFormatError(f"bone {bone.name!r} has no parent in :hierarchy", asf.file,
                                    bone.name_line)
    return children


def _depth_first(children: dict[str, list[str]]) -> list[tuple[str, str | None]]:
    """``(bone, parent)`` in depth-first order from ``root`` (children in hierarchy order)."""
    order = []
    stack = [("root", None)]
    while stack:
        name, parent = stack.pop()
        order.append((name, parent))
        stack.extend((child, name) for child in reversed(children[name]))
    return order


def _bone_vector(bone: _Bone, file: str) -> np.ndarray:
    """The bone's rest vector ``unit(direction) * length`` in the world frame, native units."""
    direction = np.asarray(bone.direction, dtype=np.float64)
    norm = float(np.linalg.norm(direction))
    if norm == 0.0:
        if bone.length == 0.0:
            return np.zeros(3)
        raise MotionFormatError(f"bone {bone.name} has a zero direction", file, bone.line)
    # Directions are printed to ~6 digits; normalising keeps FK bone lengths equal to `length`.
    return direction / norm * bone.length


def _dof_channels(dofs: tuple[str, ...]) -> tuple[str, ...]:
    """ASF dof tokens (``rx``, ``tz``, ...) to channel names (``Xrotation``, ``Zposition``, ...)."""
    return tuple(_ROTATION_DOFS.get(d) or _POSITION_DOFS[d] for d in dofs)


def _units_name(length_unit: float) -> str:
    """A name for the ASF length unit: ``cmu`` for 0.45, ``inch`` for 1, else ``inch/<L>``."""
    if length_unit == CMU_LENGTH:
        return "cmu"
    if length_unit == 1.0:
        return "inch"
    return f"inch/{length_unit:g}"


def _build_skeleton(asf: _Asf, name: str) -> AsfSkeleton:
    """Joints, offsets, channels and axis frames from the read sections (see the module doc)."""
    by_name = {bone.name: bone for bone in asf.bones}
    children = _children_of(asf)
    to_rad = math.pi / 180.0 if asf.angle_unit == "deg" else 1.0
    joints = {k: [] for k in ("names", "parents", "offsets", "channels", "end_site", "axes", "lengths")}
    index: dict[str, int] = {}
    vectors: dict[str, np.ndarray] = {}

    def add(joint: str, parent: int, offset, chans, is_end: bool, axis, length: float, line) -> None:
        if joint in index:  # e.g. a bone "lhand_end" beside the End Site of leaf bone "lhand"
            raise MotionFormatError(f"joint name {joint!r} is used twice", asf.file, line)
        index[joint] = len(joints["names"])
        for key, value in zip(joints, (joint, parent, offset, chans, is_end, axis, length)):
            joints[key].append(value)

    order = _depth_first(children)
    reached = {bone_name for bone_name, _ in order}
    depth = {"root": 0}
    for bone_name, parent in order[1:]:
        depth[bone_name] = depth[parent] + 1
        if depth[bone_name] + (not children[bone_name]) > MAX_HIERARCHY_DEPTH:  # + its End Site
            raise MotionFormatError(f"bones nested more than {MAX_HIERARCHY_DEPTH} deep in :hierarchy",
                                    asf.file, by_name[bone_name].name_line)
    for bone in asf.bones:
        if bone.name not in reached:  # its parent chain loops instead of reaching root
            raise MotionFormatError(f"bone {bone.name!r} is not connected to root (cycle in :hierarchy)",
                                    asf.file, bone.name_line)
    for bone_name, parent in order:
        if parent is None:
            add("root", -1, np.asarray(asf.root_position, dtype=np.float64), _dof_channels(asf.root_order),
                False, axis_frame(np.asarray(asf.root_orientation) * to_rad, asf.root_axis), 0.0, None)
            continue
        bone = by_name[bone_name]
        # Children of root start at the root (its pre-set position is in the root translation).
        offset = np.zeros(3) if parent == "root" else vectors[parent]
        add(bone_name, index[parent], offset, _dof_channels(bone.dofs), False,
            axis_frame(np.asarray(bone.axis_angles) * to_rad, bone.axis_order), bone.length,
            bone.name_line)
        vectors[bone_name] = _bone_vector(bone, asf.file)
        if not children[bone_name]:  # a leaf: its End Site is its only child, next in depth-first order
            add(f"{bone_name}_end", index[bone_name], vectors[bone_name], (), True, np.eye(3), 0.0,
                bone.name_line)
    return AsfSkeleton(
        names=tuple(joints["names"]), parents=np.array(joints["parents"]),
        offsets=np.array(joints["offsets"]), channels=tuple(joints["channels"]),
        end_site=tuple(joints["end_site"]), units=_units_name(asf.length_unit),
        scale_to_m=INCH_M / asf.length_unit, name=name, axes=np.array(joints["axes"]),
        angle_unit=asf.angle_unit, lengths=np.array(joints["lengths"]))


def parse_asf(text: str | bytes, name: str = "<text>") -> AsfSkeleton:
    """Read ASF content (``str`` or raw ``bytes``; bytes are decoded Latin-1) into a skeleton.

    ``name`` is used in error messages and as the skeleton's name. Offsets are in the ASF length
    unit, world-aligned rest frame, Y up. Raises :class:`MotionFormatError` for malformed content.
    """
    asf = _read_sections(_as_bytes(text), name)
    return _build_skeleton(asf, Path(name).stem if name != "<text>" else name)


def read_asf(path: str | Path) -> AsfSkeleton:
    """Read an ASF file into an :class:`AsfSkeleton` (a :class:`Skeleton`; see the module doc)."""
    return parse_asf(_read_bytes(path), str(path))


# ---------------------------------------------------------------------------------------------
# AMC


@dataclass(frozen=True)
class _Slot:
    """Where one AMC bone line goes: its joint, its first column in the value table, its count."""

    joint: int
    start: int
    count: int


def _amc_slots(skeleton: AsfSkeleton) -> tuple[dict[bytes, _Slot], int]:
    """Bone name (bytes, as in the AMC) -> :class:`_Slot`, and the number of value columns."""
    slots = {}
    column = 0
    for j, joint in enumerate(skeleton.names):
        if skeleton.end_site[j]:
            continue
        n = len(skeleton.channels[j])
        slots[joint.encode("latin-1", errors="replace")] = _Slot(j, column, n)
        column += n
    return slots, column


@dataclass(frozen=True)
class _SizeLimit:
    """The memory bound of one AMC read (:mod:`vrfighter.motion.limits`): joints and value
    columns per frame, the input's size in bytes, where to point an error."""

    n_joints: int
    n_columns: int
    input_bytes: int
    file: str
    line: int

    def max_frames(self) -> int:
        """The most frames the bound allows."""
        per_frame = self.n_joints * BYTES_PER_JOINT_FRAME + 8 * self.n_columns
        return memory_bound(self.input_bytes) // max(1, per_frame)

    def check(self, n_frames: int, line: int | None = None) -> None:
        """Raise :class:`MotionFormatError` when ``n_frames`` frames exceed the bound."""
        check_motion_size(n_frames, self.n_joints, self.n_columns, self.input_bytes, self.file,
                          line or self.line)


def _split_amc_header(data: bytes) -> tuple[str | None, int, bytes]:
    """Read the AMC header (``#`` comments and ``:`` keywords).

    Returns ``(angle unit or None, 1-based line number of the first frame line, frame block)``;
    the frame block runs from that line to the end of the data.
    """
    unit = None
    start = 0
    number = 1
    while start < len(data):
        stop = data.find(b"\n", start)
        stop = len(data) if stop < 0 else stop
        line = data[start:stop].strip()
        if line and not line.startswith((b"#", b":")):
            break
        word = line.split()[0].upper() if line.startswith(b":") else b""
        if word in (b":DEGREES", b":DEGREE"):
            unit = "deg"
        elif word in (b":RADIANS", b":RADIAN"):
            unit = "rad"
        start = stop + 1
        number += 1
    return unit, number, data[start:]


def _frame_values_fast(block: bytes, slots: dict[bytes, _Slot], n_columns: int, *,
                       limit: "_SizeLimit | None" = None):
    """Vectorised reading of a frame block in which every frame has the same layout.

    Takes the frame block (LF line ends, no header) and the bone slots; returns
    ``(frame numbers (F,), values (F, n_columns))`` in file units, or None when the block is not
    perfectly regular (blank or comment lines, bones missing or reordered in some frame, bad
    numbers...) so that :func:`_frame_values_exact` must read it and find the fault. With
    ``limit``, a frame count beyond the memory bound raises :class:`MotionFormatError` before the
    table is allocated.
    """
    block = block.rstrip()
    if not block or b"#" in block:
        return None
    tokens = block.split()
    counts = _tokens_per_line(block, len(tokens))
    if counts is None or counts[0] != 1 or counts.min() == 0:
        return None
    line_starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    period = len(counts)  # lines per frame: up to the next lone integer
    for i in range(1, len(counts)):
        if counts[i] == 1 and tokens[line_starts[i]].isdigit():
            period = i
            break
    n_frames, rest = divmod(len(counts), period)
    if rest or not (counts.reshape(n_frames, period) == counts[:period]).all():
        return None
    stride = int(counts[:period].sum())  # tokens per frame
    frame_tokens = tokens[0::stride]
    if not all(t.isdigit() and len(t) <= _MAX_FRAME_DIGITS for t in frame_tokens):
        return None
    numbers = np.array(list(map(int, frame_tokens)), dtype=np.int64)
    if not np.array_equal(numbers, numbers[0] + np.arange(n_frames)):
        return None
    if limit is not None:
        limit.check(n_frames)
    source, target = _frame_columns(tokens, counts[:period], line_starts[:period], stride, n_frames, slots)
    if source is None:
        return None
    try:
        numeric = np.array(tokens, dtype=object).reshape(n_frames, stride)[:, source].astype(np.float64)
    except (ValueError, TypeError):
        return None
    if not (np.abs(numeric) <= MAX_ABS_VALUE).all():  # also nan, inf
        return None
    values = np.zeros((n_frames, n_columns))
    values[:, target] = numeric
    return numbers, values


def _tokens_per_line(block: bytes, n_tokens: int) -> np.ndarray | None:
    """Number of white-space separated tokens on each line of ``block`` (LF line ends), or None.

    Bytes up to 32 count as white space; if that disagrees with ``bytes.split`` (some other
    control byte in the text) the token totals differ and None is returned.
    """
    chars = np.frombuffer(block, dtype=np.uint8)
    space = chars <= 32
    starts = ~space
    starts[1:] &= space[:-1]
    token_at = np.flatnonzero(starts)
    if len(token_at) != n_tokens:
        return None
    newline_at = np.flatnonzero(chars == 10)
    line_of_token = np.searchsorted(newline_at, token_at)
    return np.bincount(line_of_token, minlength=len(newline_at) + 1)


def _frame_columns(tokens, counts, line_starts, stride, n_frames, slots):
    """Token columns of the values of a regular frame layout and their value-table columns.

    Checks, for the layout of the first frame (``counts``/``line_starts`` of its lines), that each
    bone line names a known bone once with the right number of values, and that every frame has
    that bone name in the same column. Returns ``(source, target)`` column lists, or
    ``(None, None)`` when the layout does not hold.
    """
    source, target, seen = [], [], set()
    for count, column in zip(counts[1:], line_starts[1:]):
        column = int(column)
        bone = tokens[column]
        slot = slots.get(bone)
        if slot is None or bone in seen or count - 1 != slot.count:
            return None, None
        seen.add(bone)
        if tokens[column::stride].count(bone) != n_frames:
            return None, None
        source.extend(range(column + 1, column + 1 + slot.count))
        target.extend(range(slot.start, slot.start + slot.count))
    return source, target


def _frame_values_exact(block: bytes, first_line: int, slots: dict[bytes, _Slot], n_columns: int,
                        file: str, *, limit: "_SizeLimit | None" = None,
                        notes: list[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Line-by-line reading of a frame block; the reference for what an AMC may contain.

    A frame is a line holding only its number (consecutive, ASCII digits) followed by bone lines
    ``name v1 ... vn`` with exactly the bone's dof count; bones absent from a frame stay 0; blank
    lines and ``#`` comments are skipped. Returns ``(frame numbers (F,), values (F, n_columns))``;
    raises :class:`MotionFormatError` at the first offending line (``first_line`` is the 1-based
    number of the block's first line).

    A cut file is told apart from a sparse one at its end: a last frame that lists fewer bones
    than the frame before it, or whose last line is malformed in a block that does not end with a
    line break, is dropped and said so in ``notes`` (with its line). With ``limit``, a frame count
    beyond the memory bound raises :class:`MotionFormatError`.
    """
    numbers: list[int] = []
    rows: list[np.ndarray] = []
    row = None
    listed: set[bytes] = set()
    previous_listed: set[bytes] | None = None
    frame_line = 0
    stripped = block.rstrip()
    last_line = first_line + stripped.count(b"\n")  # the last line holding anything
    cut_mid_line = bool(stripped) and not block.endswith(b"\n")
    max_frames = limit.max_frames() if limit is not None else None
    for number, line in enumerate(block.split(b"\n"), start=first_line):
        tokens = line.split(b"#", 1)[0].split()
        if not tokens:
            continue
        head = tokens[0]
        if len(tokens) == 1 and head.isdigit():
            if len(head) > _MAX_FRAME_DIGITS:
                raise MotionFormatError(f"frame number {head.decode()} is out of range", file, number)
            frame = int(head)
            if numbers and frame != numbers[-1] + 1:
                raise MotionFormatError(f"frame {frame} follows frame {numbers[-1]}", file, number)
            if max_frames is not None and len(numbers) >= max_frames:
                limit.check(_count_frame_lines(block), number)
            numbers.append(frame)
            row = np.zeros(n_columns)
            rows.append(row)
            previous_listed, listed = (listed if len(rows) > 1 else None), set()
            frame_line = number
            continue
        if number == last_line and cut_mid_line and row is not None:
            try:
                _bone_line(tokens, slots, row, listed, numbers, line, file, number)
            except MotionFormatError as err:
                _drop_cut_frame(numbers, rows, notes, file, frame_line,
                                f"its last line {number} is cut short ({err.reason})")
                break
            continue
        _bone_line(tokens, slots, row, listed, numbers, line, file, number)
    else:
        if previous_listed is not None and listed < previous_listed:
            _drop_cut_frame(numbers, rows, notes, file, frame_line,
                            f"it lists {len(listed)} of the {len(previous_listed)} bones of the frame "
                            f"before it (file cut at line {last_line}?)")
    if not rows:
        raise MotionFormatError("no frames", file)
    return np.array(numbers, dtype=np.int64), np.array(rows).reshape(len(rows), n_columns)


def _drop_cut_frame(numbers: list[int], rows: list, notes: list[str] | None, file: str,
                    frame_line: int, why: str) -> None:
    """Remove the last frame of a cut file, noting it (an only frame cut short is an error)."""
    if len(rows) == 1:
        raise MotionFormatError(f"the only frame is incomplete: {why}", file, frame_line)
    frame = numbers.pop()
    rows.pop()
    if notes is not None:
        notes.append(f"{file}:{frame_line}: last frame {frame} dropped, the file looks truncated: {why}")


def _count_frame_lines(block: bytes) -> int:
    """Number of lines of a frame block holding only a frame number."""
    return sum(1 for _ in re.finditer(rb"(?m)^[ \t]*\d+[ \t]*$", block))


def _bone_line(tokens: list[bytes], slots: dict[bytes, _Slot], row, listed: set[bytes], numbers: list[int],
               line: bytes, file: str, number: int) -> None:
    """Read one bone line ``name v1 ... vn`` into ``row`` (the current frame), or raise at ``number``."""
    head = tokens[0]
    slot = slots.get(head)
    text = head.decode("latin-1")
    if slot is None:
        if _looks_numeric(head):
            what = ("a frame number must be a whole number on its own line" if len(tokens) == 1
                    else "expected a bone name or a frame number on its own line")
            raise MotionFormatError(f"{what}, found {line.strip().decode('latin-1')!r}", file, number)
        if len(tokens) == 1:
            raise MotionFormatError(f"{text!r} is neither a frame number nor a known bone", file, number)
        raise MotionFormatError(f"unknown bone {text!r}", file, number)
    if row is None:
        raise MotionFormatError(f"bone line {text!r} before the first frame number", file, number)
    if head in listed:
        raise MotionFormatError(f"bone {text!r} appears twice in frame {numbers[-1]}", file, number)
    listed.add(head)
    if len(tokens) - 1 != slot.count:
        raise MotionFormatError(f"bone {text!r} has {slot.count} dof(s) but {len(tokens) - 1} value(s)",
                                file, number)
    for k, token in enumerate(tokens[1:]):
        row[slot.start + k] = _parse_float(token.decode("latin-1"), f"bone {text} value {k + 1}",
                                           file, number)


def _looks_numeric(token: bytes) -> bool:
    """Whether a token parses as a number (to word the error for a misplaced frame number)."""
    try:
        float(token)
    except ValueError:
        return False
    return True


def local_transforms(skeleton: AsfSkeleton, values: np.ndarray, angle_scale: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations and translations of every joint from AMC dof values.

    Takes the skeleton, ``values (F, n_columns)`` (bone by bone in joint order, each bone's dofs
    in file order, lengths in native units, angles in the unit that ``angle_scale`` turns into
    radians); returns ``rotations (F, J, 3, 3)`` and ``translations (F, J, 3)`` in the parent's
    frame, native units. ``L = C @ M @ C.T`` per joint, the first listed axis acting first in
    ``M``; root translation = root position + (TX, TY, TZ); bone ``tx ty tz`` move the bone's start
    along its own axis frame: offset + ``C @ t``.
    """
    n_frames = values.shape[0]
    rotations = np.empty((n_frames, skeleton.n_joints, 3, 3))
    rotations[:] = np.eye(3)
    translations = np.empty((n_frames, skeleton.n_joints, 3))
    translations[:] = skeleton.offsets
    rotation_groups, shifts = _dof_columns(skeleton)
    for order, (joints, columns) in rotation_groups.items():
        dof_rotations = euler_to_matrix(values[:, columns] * angle_scale, order)  # (F, n, 3, 3)
        axes = skeleton.axes[joints]
        rotations[:, joints] = np.einsum("nij,fnjk,nlk->fnil", axes, dof_rotations, axes, optimize=True)
    for j, columns, xyz in shifts:
        shift = np.zeros((n_frames, 3))
        shift[:, xyz] = values[:, columns]
        translations[:, j] += shift if j == 0 else shift @ skeleton.axes[j].T
    return rotations, translations


def _dof_columns(skeleton: AsfSkeleton):
    """Where each joint's dofs sit in the value table, grouped for batched rotation maths.

    Returns ``rotation_groups``: Euler order (as :func:`euler_to_matrix` reads it, i.e. the dof
    order reversed) -> ``(joints, columns (n, k))``; and ``shifts``: ``(joint, columns, axes)`` for
    the position dofs (axis indices 0..2).
    """
    rotation_groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    shifts = []
    column = 0
    for j, chans in enumerate(skeleton.channels):
        if skeleton.end_site[j]:
            continue
        rot = [(column + k, c[0]) for k, c in enumerate(chans) if c.endswith("rotation")]
        pos = [(column + k, "XYZ".index(c[0])) for k, c in enumerate(chans) if c.endswith("position")]
        column += len(chans)
        if rot:
            order = "".join(axis for _, axis in reversed(rot))  # first listed acts first
            joints, columns = rotation_groups.setdefault(order, ([], []))
            joints.append(j)
            columns.append([c for c, _ in reversed(rot)])
        if pos:
            shifts.append((j, [c for c, _ in pos], [a for _, a in pos]))
    return rotation_groups, shifts


def fps_from_name(path: str | Path) -> float | None:
    """Frame rate written in an HDM05-style name ``..._<index>_<fps>.amc`` (e.g. 120), else None.

    Only common capture rates count, so CMU names such as ``135_02.amc`` are not misread.
    """
    match = _NAME_FPS.search(Path(path).name)
    if match and int(match.group(1)) in _COMMON_RATES:
        return float(match.group(1))
    return None


def parse_amc(text: str | bytes, skeleton: AsfSkeleton, name: str = "<text>", *,
              fps: float | None = None) -> Motion:
    """Read AMC content (``str`` or raw ``bytes``, headers may hold any Latin-1 bytes).

    ``skeleton`` must come from :func:`read_asf`/:func:`parse_asf` (it carries the axis frames).
    ``fps``: frames per second; None takes it from an HDM05-style ``name`` or uses 120.
    Returns a :class:`Motion` in native units (see :func:`local_transforms`). Raises
    :class:`MotionFormatError` with file and line for malformed content.
    """
    if not isinstance(skeleton, AsfSkeleton):
        raise TypeError("parse_amc needs the AsfSkeleton from read_asf/parse_asf (it holds the ASF axes)")
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    data = _normalise_newlines(_as_bytes(text))
    unit, first_line, block = _split_amc_header(data)
    slots, n_columns = _amc_slots(skeleton)
    limit = _SizeLimit(skeleton.n_joints, n_columns, len(data), name, first_line)
    notes: list[str] = []
    fast = _frame_values_fast(block, slots, n_columns, limit=limit)
    numbers, values = fast if fast is not None else _frame_values_exact(block, first_line, slots,
                                                                        n_columns, name, limit=limit,
                                                                        notes=notes)
    unit = unit or skeleton.angle_unit
    rotations, translations = local_transforms(skeleton, values, math.pi / 180.0 if unit == "deg" else 1.0)
    if fps is None:
        fps = fps_from_name(name)
        notes.append(f"fps {fps:g} from the file name" if fps
                     else f"fps {DEFAULT_FPS:g} assumed (AMC has no rate)")
        fps = fps or DEFAULT_FPS
    if numbers[0] != 1:
        notes.append(f"frames numbered from {numbers[0]}")
    return Motion(skeleton, float(fps), rotations, translations, source=name, notes=notes)


def read_amc(path: str | Path, skeleton: AsfSkeleton, *, fps: float | None = None) -> Motion:
    """Read an AMC file played on ``skeleton`` (from :func:`read_asf`); see :func:`parse_amc`."""
    return parse_amc(_read_bytes(path), skeleton, str(path), fps=fps)


def load_asf_amc(amc_path: str | Path, asf_path: str | Path, *, fps: float | None = None) -> Motion:
    """Read an ASF skeleton and an AMC motion on it in one call; see :func:`parse_amc`."""
    return read_amc(amc_path, read_asf(asf_path), fps=fps)
