"""The motion database: every strike clip of every actor, laid out for the search.

What the method's search needs (``../shared/docs/method.md``, "The database" and "Retrieval"
steps 3-5), built from the takes of a data directory:

- :class:`Actor`: one per distinct skeleton (takes sharing identical bones are one performer):
  its skeleton, body map and :class:`~vrfighter.motion.morphology.Morphology`, its
  :class:`~vrfighter.motion.mirep.BodyLayout` (``layout``: what its takes are encoded with and what the
  search decodes onto), and the actor **as a character** (``character``, ``character_layout``: the
  canonical topology with the actor's mean segment lengths, for drawing or playback). Everything
  per actor that the search compares (pose clouds, hit trajectories) is the captured skeleton's
  own canonical points (decoding a clip onto ``actor.layout`` reproduces the capture exactly), so
  "the current pose retargeted to the actor" is the current pose decoded onto ``actor.layout``
  (:func:`vrfighter.motion.mirep.canonical_targets`, or :class:`~vrfighter.motion.mirep.PoseDecoder` per pose).
- :class:`Clip`: one strike cut out of a take (segmentation plus the take's annotation sidecar,
  :mod:`vrfighter.motion.segmentation`, :mod:`vrfighter.motion.annotations`): actor, kind (semantics), hit point,
  bounds and hit frame; the clip in the morphology-independent representation (``mi``, capture
  frame, floor at y = 0); the **hit-point trajectory** and its axis-aligned **bounding box**
  in the clip's **root frame at its start** (origin on the floor under the pelvis, Y up, Z the
  facing direction, X the actor's left; :func:`vrfighter.motion.clustering.root_frames`), and the path of
  the root frame over the clip in that same frame (``root_position``, ``root_yaw``).
- **Poses** (the rows the search scans): every clip sampled at about :data:`POSE_RATE_HZ`; per
  pose its clip, frame, actor, whether it comes before the hit, its point cloud (the actor's
  canonical points :data:`~vrfighter.motion.clustering.POSE_POINTS`) in its own root frame (``pose_points``, metres, for the Kovar-Gleicher distance)
  and its clustering feature on the reference body (``pose_features``).
- :class:`~vrfighter.motion.clustering.Clustering` of all poses: centroids, members, similar-pose links.

Frames and conventions. A pose's root frame: origin (x, 0, z) under its pelvis, axes X (left),
Y (up), Z (facing) as columns of a rotation; a point ``p`` in root coordinates is
``axes.T @ (p - origin)``. Yaw is the angle about +Y with 0 along +Z and pi/2 along +X, so a
facing direction is ``(sin yaw, 0, cos yaw)``. ``root_yaw[i]`` / ``root_position[i]`` give frame
i's root frame in the start root frame. Metres, seconds, radians.

Building: :func:`build_database` (progress callback; reuses unchanged takes of a previous build,
see :mod:`vrfighter.motion.dbcache` for the cache file). Takes are every ``.bvh`` and ``.amc`` under the data
directory; when one capture is there both as ``.bvh`` and ``.amc`` (CMU ships both) the ``.bvh``
is used. A take that cannot be read is skipped and listed in :attr:`Database.skipped`; a broken
annotation sidecar is an error (:class:`DatabaseError`), since skipping it would give wrong clips.
"""

from __future__ import annotations

import hashlib
import re
import time
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from . import annotations as annotations_mod
from .bodymap import BodyMap, find_body_map
from .characters import Character, build_skeleton, character_from_skeleton
from .clustering import (DEFAULT_LINKS, POSE_POINTS, Clustering, cloud, cluster_poses, pose_features,
                         reference_layout, to_root, yaw_of)
from .errors import BodyMapError, MotionFormatError
from .fk import forward_kinematics
from .io import find_asf_for, load_motion
from .mirep import BodyLayout, MIClip, encode_positions, layout_of, reference_from_motion
from .model import Motion, Skeleton
from .morphology import Morphology, measure
from .retarget import floor_height
from .segmentation import SEGMENTATION_VERSION, DetectorParams, detect_strikes
from .strikes import HIT_POINT, KINDS, Strike, limb_of, side_of

POSE_RATE_HZ = 30.0
"""Poses per second of clip kept as search rows (every clip frame stays in ``Clip.mi``)."""
TAKE_SUFFIXES = (".bvh", ".amc")
MI_FIELDS = ("root", "pelvis", "chest", "spine", "neck", "clavicle", "limb_n", "swivel", "hand",
             "foot", "toe", "head_top")
"""The array fields of :class:`~vrfighter.motion.mirep.MIClip`."""
DATABASE_VERSION = 1
"""Bumped when what a build computes changes (part of every cache key)."""

# the motion modules whose source decides what a build computes: any change rebuilds
_CODE_MODULES = ("database.py", "clustering.py", "segmentation.py", "annotations.py", "strikes.py",
                 "mirep.py", "bodymap.py", "morphology.py", "characters.py", "retarget.py", "io.py",
                 "bvh.py", "asf_amc.py", "limits.py", "fk.py", "model.py", "rotations.py")

Progress = Callable[[int, int, str], None]
"""``progress(done, total, what)``: called as takes are done (``total`` = takes + 1 for the
clustering step)."""


class DatabaseError(Exception):
    """A database that cannot be built as asked: bad annotation sidecar, strikes outside a take,
    no usable take. The message names the file."""


# ----------------------------------------------------------------------------- inputs

@dataclass(frozen=True)
class TakeFile:
    """One take of the data directory: ``rel`` (POSIX path relative to it, the take's name in
    strikes and sidecars), the file, its ASF skeleton (AMC takes) and its annotation sidecar."""

    rel: str
    path: Path
    asf: Path | None = None
    sidecar: Path | None = None

    @property
    def inputs(self) -> tuple[Path, ...]:
        """Every file the take's clips depend on."""
        return tuple(p for p in (self.path, self.asf, self.sidecar) if p is not None)


def discover_takes(data_dir: str | Path, annotation_dir: str | Path | None = None
                   ) -> tuple[list[TakeFile], list[tuple[str, str]]]:
    """The takes under ``data_dir``, sorted by relative path, and the files left out.

    Returns ``(takes, left_out)`` where ``left_out`` lists ``(rel, reason)``: an ``.amc`` whose
    capture is also there as ``.bvh`` in the same dataset folder (same file stem), or an ``.amc``
    without an ASF. Sidecars are looked up with :func:`vrfighter.motion.annotations.find_sidecar`.
    """
    root = Path(data_dir)
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in TAKE_SUFFIXES and p.is_file())
    rels = {p: p.relative_to(root).as_posix() for p in files}
    bvh_keys = {(PurePosixPath(rels[p]).parts[0], p.stem.lower()) for p in files
                if p.suffix.lower() == ".bvh"}
    takes, left_out = [], []
    for p in files:
        rel = rels[p]
        asf = None
        if p.suffix.lower() == ".amc":
            if (PurePosixPath(rel).parts[0], p.stem.lower()) in bvh_keys:
                left_out.append((rel, "the same capture is used as .bvh"))
                continue
            try:
                asf = find_asf_for(p)
            except MotionFormatError as err:
                left_out.append((rel, str(err)))
                continue
        sidecar = annotations_mod.find_sidecar(rel, take_path=p, annotation_dir=annotation_dir)
        takes.append(TakeFile(rel, p, asf, sidecar))
    return takes, left_out


def code_version() -> str:
    """A digest of the source of the modules a build runs (plus the version numbers), so a cache
    made by other code is never reused."""
    h = hashlib.sha256(f"db{DATABASE_VERSION}/seg{SEGMENTATION_VERSION}".encode())
    here = Path(__file__).resolve().parent
    for name in _CODE_MODULES:
        try:
            h.update(name.encode() + b"\0" + (here / name).read_bytes())
        except OSError:
            h.update(name.encode() + b"\0missing")
    return h.hexdigest()


def file_digest(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@dataclass(frozen=True)
class BuildConfig:
    """What a build was asked for. ``take_key`` covers what changes the per-take data (pose rate,
    detector thresholds, annotation directory); ``k``, ``n_links`` and ``seed`` only change the
    clustering."""

    pose_rate: float = POSE_RATE_HZ
    detector: DetectorParams | None = None
    annotation_dir: str | None = None
    k: int | None = None
    n_links: int = DEFAULT_LINKS
    seed: int = 0

    def take_key(self) -> str:
        return f"rate={self.pose_rate!r};detector={self.detector!r};annotations={self.annotation_dir!r}"


def take_key(take: TakeFile, data_dir: Path, code: str, config: BuildConfig) -> str:
    """The cache key of one take: its files' contents (take, ASF, sidecar and where they are),
    the code version and the build settings that change per-take data."""
    h = hashlib.sha256(code.encode())
    h.update(config.take_key().encode())
    for role, path in (("take", take.path), ("asf", take.asf), ("sidecar", take.sidecar)):
        if path is None:
            h.update(f"{role}:none;".encode())
            continue
        try:
            where = Path(path).resolve().relative_to(Path(data_dir).resolve()).as_posix()
        except ValueError:
            where = str(Path(path).resolve())
        h.update(f"{role}:{where}:{file_digest(path)};".encode())
    return h.hexdigest()


# ----------------------------------------------------------------------------- actors

def skeleton_signature(skeleton: Skeleton) -> str:
    """Identity of a performer's skeleton: joint names, hierarchy and bone offsets in metres
    (to 1e-6 m). Takes with equal signatures belong to one actor."""
    h = hashlib.sha256("\0".join(skeleton.names).encode())
    h.update(np.asarray(skeleton.parents, dtype=np.int64).tobytes())
    h.update(np.round(skeleton.offsets * skeleton.scale_to_m, 6).astype(np.float64).tobytes())
    return h.hexdigest()[:16]


def _dataset(rel: str) -> str:
    parts = PurePosixPath(rel).parts
    if len(parts) < 2:
        return ""
    return re.split(r"[-_ ]", parts[0])[0]


def actor_label(skeleton_name: str, takes: Sequence[str]) -> str:
    """A readable name for the actor of ``takes``: ``<dataset>:<label>``.

    The label is the skeleton's own name when it is not just a take's file name (an ASF names its
    subject: ``135``, ``HDM_bd``), else the ``_``-separated words all the takes' file names begin
    with (``135_02.bvh``, ``135_04.bvh`` -> ``135``), else the file name. The dataset is the first
    word of the take's top folder (``cmu``, ``hdm05``, ``bandai``, ``assimp``).
    """
    stems = [PurePosixPath(t).stem for t in takes]
    if skeleton_name and skeleton_name not in stems:
        label = skeleton_name
    else:
        words = [s.split("_") for s in stems]
        common = []
        for group in zip(*words):
            if all(w == group[0] for w in group):
                common.append(group[0])
            else:
                break
        label = "_".join(common) if common and len(stems) > 1 else (stems[0] if stems else "actor")
    dataset = _dataset(takes[0]) if takes else ""
    return f"{dataset}:{label}" if dataset else label


@dataclass
class Actor:
    """One performer of the database (see the module docstring).

    ``skeleton``/``body_map``/``morphology``: the captured skeleton, metres via ``scale_to_m``;
    ``layout``: its :class:`~vrfighter.motion.mirep.BodyLayout`, which the takes were encoded with and on
    which pose clouds and hit trajectories are decoded; ``character``/``character_layout``: the
    actor as a character (canonical topology, the morphology's mean segment lengths);
    ``takes``: relative paths; ``reference_key``: which standing reference aligned ``layout``
    ("rest", or a digest of the reference frame when the rest pose is not upright).
    """

    name: str
    skeleton: Skeleton
    body_map: BodyMap
    morphology: Morphology
    layout: BodyLayout
    character: Character
    character_layout: BodyLayout
    takes: tuple[str, ...]
    signature: str
    reference_key: str = "rest"
    reference: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def height_m(self) -> float:
        """Estimated standing height of the performer (:attr:`Morphology.height_m`)."""
        return float(self.morphology.height_m)

    @property
    def chain_lengths(self) -> Mapping[str, float]:
        """Bone path lengths from the pelvis to each end effector (``left_wrist``,
        ``right_ankle``, ...), metres: the ``size(Limb)`` of the paper's eq. 1 for this actor."""
        return self.morphology.chain_lengths


def reference_key(reference: tuple[np.ndarray, np.ndarray] | None) -> str:
    if reference is None:
        return "rest"
    h = hashlib.sha256(np.ascontiguousarray(reference[0], dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(reference[1], dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def make_actor(name: str, skeleton: Skeleton, takes: Sequence[str],
               reference: tuple[np.ndarray, np.ndarray] | None) -> Actor:
    """An :class:`Actor` from its skeleton; ``reference`` is the standing pose that aligns the
    anatomical frames when the rest pose is not upright (None: the rest pose)."""
    bm = find_body_map(skeleton)
    morphology = measure(skeleton, bm)
    layout = layout_of(skeleton, bm, reference=reference)
    character = character_from_skeleton(skeleton, bm, morphology, name=name)
    return Actor(name, skeleton, bm, morphology, layout, character, layout_of(build_skeleton(character)),
                 tuple(takes), skeleton_signature(skeleton), reference_key(reference), reference)


# ----------------------------------------------------------------------------- per take

@dataclass
class TakeData:
    """Everything one take contributes, in plain arrays (the unit the cache stores and reuses).

    Clips of the take are concatenated: clip ``c`` owns frames ``frame_offsets[c]:frame_offsets[c+1]``
    of ``mi`` (MIClip field -> array), ``trajectory``, ``root_position``, ``root_yaw``, and poses
    ``pose_offsets[c]:pose_offsets[c+1]`` of ``pose_frame`` (frame in the clip), ``pose_points``,
    ``pose_features``. ``origin``/``axes`` ``(C, 3)``/``(C, 3, 3)``: each clip's start root frame in
    the capture frame (floor at y = 0). ``reference`` is the take's most upright frame (only for a
    skeleton whose rest pose is not upright); ``reference_key`` the actor reference the arrays were
    encoded with.
    """

    rel: str
    key: str
    fps: float
    n_frames: int
    skeleton: Skeleton
    reference: tuple[np.ndarray, np.ndarray] | None
    reference_key: str = "rest"
    floor: float = 0.0
    strikes: list[Strike] = field(default_factory=list)
    mi: dict[str, np.ndarray] = field(default_factory=dict)
    frame_offsets: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    root_position: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    root_yaw: np.ndarray = field(default_factory=lambda: np.zeros(0))
    origin: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    axes: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    pose_offsets: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))
    pose_frame: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int32))
    pose_points: np.ndarray = field(default_factory=lambda: np.zeros((0, len(POSE_POINTS), 3), np.float32))
    pose_features: np.ndarray = field(default_factory=lambda: np.zeros((0, 3 * len(POSE_POINTS)), np.float32))

    @property
    def n_clips(self) -> int:
        return len(self.strikes)


def pose_stride(fps: float, pose_rate: float = POSE_RATE_HZ) -> int:
    """Frames between two search poses: ``round(fps / pose_rate)``, at least 1."""
    return max(1, int(round(float(fps) / float(pose_rate)))) if pose_rate > 0 else 1


def take_strikes(take: TakeFile, motion: Motion, positions: np.ndarray, rotations: np.ndarray,
                 body_map: BodyMap, params: DetectorParams | None = None) -> list[Strike]:
    """The strikes of a take: automatic detection with its sidecar applied (what
    :func:`vrfighter.motion.annotations.annotated_strikes` does, reusing this take's forward kinematics).
    Raises :class:`DatabaseError` for a bad sidecar."""
    sidecar = None
    if take.sidecar is not None:
        try:
            sidecar = annotations_mod.read_sidecar(take.sidecar, take.rel, motion.fps,
                                                   n_frames=motion.n_frames)
        except annotations_mod.AnnotationError as err:
            raise DatabaseError(f"annotation sidecar of {take.rel}: {err}") from err
    if sidecar is not None and sidecar.mode == "replace":
        return annotations_mod.merge_strikes([], sidecar)
    automatic = detect_strikes(motion, take.rel, positions=positions, rotations=rotations,
                               body_map=body_map, params=params)
    return annotations_mod.merge_strikes(automatic, sidecar)


def compute_take(take: TakeFile, key: str, motion: Motion, actor: Actor,
                 config: BuildConfig, reference: tuple[np.ndarray, np.ndarray] | None) -> TakeData:
    """The per-take arrays of :class:`TakeData` for ``motion`` performed by ``actor``."""
    positions, rotations = forward_kinematics(motion)
    strikes = take_strikes(take, motion, positions, rotations, actor.body_map, config.detector)
    for s in strikes:
        if s.stop > motion.n_frames:
            raise DatabaseError(f"{take.rel}: strike {s.kind} at frame {s.hit_frame} ends at frame "
                                f"{s.stop}, beyond the take's {motion.n_frames} frames")
    source = actor.layout
    floor = floor_height(positions, source)
    full = encode_positions(source, positions, rotations, fps=motion.fps)
    full.root = full.root - np.array([0.0, floor / source.leg_scale, 0.0])
    data = TakeData(take.rel, key, float(motion.fps), motion.n_frames, motion.skeleton, reference,
                    actor.reference_key, float(floor), list(strikes))
    stride = pose_stride(motion.fps, config.pose_rate)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in MI_FIELDS}
    traj, root_pos, root_yaw, origins0, axes0 = [], [], [], [], []
    pose_frame, pose_points, pose_feats = [], [], []
    frame_offsets, pose_offsets = [0], [0]
    hit_columns = {kind: POSE_POINTS.index(point) for kind, point in HIT_POINT.items()}
    for s in strikes:
        sub = full.frames(slice(s.start, s.stop))
        world, origins, axes = cloud(source, sub)
        o0, a0 = origins[0], axes[0]
        for k in MI_FIELDS:
            parts[k].append(getattr(sub, k))
        traj.append((world[:, hit_columns[s.kind]] - o0) @ a0)
        root_pos.append((origins - o0) @ a0)
        root_yaw.append(yaw_of(np.einsum("ba,fb->fa", a0, axes[:, :, 2])))
        origins0.append(o0)
        axes0.append(a0)
        frames = np.arange(0, sub.n_frames, stride)
        pose_frame.append(frames.astype(np.int32))
        pose_points.append(to_root(world[frames], origins[frames], axes[frames]).astype(np.float32))
        pose_feats.append(pose_features(sub.frames(frames)))
        frame_offsets.append(frame_offsets[-1] + sub.n_frames)
        pose_offsets.append(pose_offsets[-1] + len(frames))
    if strikes:
        data.mi = {k: np.concatenate(v) for k, v in parts.items()}
        data.trajectory = np.concatenate(traj)
        data.root_position = np.concatenate(root_pos)
        data.root_yaw = np.concatenate(root_yaw)
        data.origin = np.stack(origins0)
        data.axes = np.stack(axes0)
        data.pose_frame = np.concatenate(pose_frame)
        data.pose_points = np.concatenate(pose_points)
        data.pose_features = np.concatenate(pose_feats)
    else:
        empty = full.frames(slice(0, 0))
        data.mi = {k: getattr(empty, k) for k in MI_FIELDS}
    data.frame_offsets = np.array(frame_offsets, dtype=np.int64)
    data.pose_offsets = np.array(pose_offsets, dtype=np.int64)
    return data


# ----------------------------------------------------------------------------- the database

@dataclass
class Clip:
    """One strike clip (see the module docstring for frames and conventions).

    ``start``, ``hit_frame``, ``stop`` are frames of the take (``stop`` exclusive); ``mi`` holds
    frames ``start:stop`` (capture frame, floor at y = 0); ``trajectory`` ``(F, 3)`` is the
    captured hit point in the start root frame, ``box`` ``(2, 3)`` its min and max
    corners; ``origin``/``axes`` the start root frame in the capture frame; ``poses`` the slice of
    the database's pose rows that belong to this clip.
    """

    index: int
    name: str
    take: str
    actor: int
    kind: str
    start: int
    hit_frame: int
    stop: int
    fps: float
    source: str
    score: float
    mi: MIClip
    trajectory: np.ndarray
    box: np.ndarray
    root_position: np.ndarray
    root_yaw: np.ndarray
    origin: np.ndarray
    axes: np.ndarray
    poses: slice

    @property
    def n_frames(self) -> int:
        return self.stop - self.start

    @property
    def hit_index(self) -> int:
        """The hit frame counted from the clip's first frame."""
        return self.hit_frame - self.start

    @property
    def hit_time(self) -> float:
        """Seconds from the take's first frame to the hit."""
        return self.hit_frame / self.fps

    @property
    def duration(self) -> float:
        return self.n_frames / self.fps

    @property
    def hit_point(self) -> str:
        """The canonical body point that strikes (``left_wrist``, ``right_ankle``, ...)."""
        return HIT_POINT[self.kind]

    @property
    def hit_position(self) -> np.ndarray:
        """The hit point at the hit frame, start root frame, metres."""
        return self.trajectory[self.hit_index]

    @property
    def side(self) -> str:
        return side_of(self.kind)

    @property
    def limb(self) -> str:
        return limb_of(self.kind)

    def strike(self) -> Strike:
        """The clip as the :class:`~vrfighter.motion.strikes.Strike` it was cut from."""
        return Strike(self.take, self.kind, self.start, self.hit_frame, self.stop, self.source, self.score)


@dataclass
class Database:
    """The built database (see the module docstring). Pose rows ``(N, ...)``: ``pose_clip``,
    ``pose_frame`` (frame within the clip), ``pose_actor``, ``pose_before_hit``, ``pose_points``
    ``(N, P, 3)`` float32, the actor's canonical points in the pose's root frame, ``pose_features``
    ``(N, 3 P)`` float32 on the reference body (:func:`vrfighter.motion.clustering.pose_features`)."""

    actors: list[Actor]
    clips: list[Clip]
    pose_clip: np.ndarray
    pose_frame: np.ndarray
    pose_actor: np.ndarray
    pose_before_hit: np.ndarray
    pose_points: np.ndarray
    pose_features: np.ndarray
    clustering: Clustering
    config: BuildConfig
    take_data: list[TakeData]
    data_dir: str = ""
    skipped: list[tuple[str, str]] = field(default_factory=list)
    left_out: list[tuple[str, str]] = field(default_factory=list)
    build_seconds: float = 0.0
    rebuilt_takes: int = 0
    reclustered: bool = True
    clustering_key: str = ""
    code: str = ""
    take_keys: dict[str, str] = field(default_factory=dict)
    cache: str = ""
    cache_status: str = ""
    subset: bool = False

    @property
    def n_poses(self) -> int:
        return int(len(self.pose_clip))

    @property
    def reference(self) -> BodyLayout:
        """The body the clustering features are computed on."""
        return reference_layout()

    def actor_index(self, name: str) -> int:
        """Index of the actor called ``name``; KeyError listing the names otherwise."""
        for i, a in enumerate(self.actors):
            if a.name == name:
                return i
        raise KeyError(f"no actor {name!r}; actors: {', '.join(a.name for a in self.actors)}")

    def clips_of(self, kind: str | None = None, actor: int | str | None = None) -> list[Clip]:
        """Clips of one kind and/or one actor (index or name)."""
        if kind is not None and kind not in KINDS:
            raise ValueError(f"unknown strike kind {kind!r}; expected one of {', '.join(KINDS)}")
        if isinstance(actor, str):
            actor = self.actor_index(actor)
        return [c for c in self.clips if (kind is None or c.kind == kind)
                and (actor is None or c.actor == actor)]

    def clip(self, name: str) -> Clip:
        """The clip called ``name``; KeyError otherwise."""
        for c in self.clips:
            if c.name == name:
                return c
        raise KeyError(f"no clip {name!r}")

    def kind_counts(self) -> dict[str, int]:
        return {k: sum(1 for c in self.clips if c.kind == k) for k in KINDS}

    def features_of(self, clip: MIClip) -> np.ndarray:
        """Clustering features of the frames of a representation clip (e.g. the current pose)."""
        return pose_features(clip)

    def info(self) -> dict:
        """The ``db info --json`` object: clips, actors (name, height_m, clips), kinds, poses,
        clusters, build_seconds."""
        per_actor = np.bincount([c.actor for c in self.clips], minlength=len(self.actors))
        return {
            "clips": len(self.clips),
            "actors": [{"name": a.name, "height_m": round(a.height_m, 3), "clips": int(per_actor[i])}
                       for i, a in enumerate(self.actors)],
            "kinds": self.kind_counts(),
            "poses": self.n_poses,
            "clusters": self.clustering.k,
            "build_seconds": round(float(self.build_seconds), 3),
        }

    def recluster(self, k: int | None = None, *, n_links: int | None = None,
                  seed: int | None = None) -> "Database":
        """The same clips with a new clustering (``k`` clusters; None: the default for the
        number of poses). The other fields are shared with this database."""
        n_links = self.config.n_links if n_links is None else n_links
        seed = self.config.seed if seed is None else seed
        config = BuildConfig(self.config.pose_rate, self.config.detector, self.config.annotation_dir,
                             k, n_links, seed)
        clustering = cluster_poses(self.pose_features, k, n_links=n_links, groups=self.pose_clip, seed=seed)
        return Database(**{**self.__dict__, "clustering": clustering, "config": config, "reclustered": True,
                           "clustering_key": clustering_key(self.take_data, config)})

    def select(self, clips: Iterable[int], *, k: int | None = None) -> "Database":
        """A database of only the given clips (indices), re-indexed and re-clustered (``k``:
        None for the default) -- for measuring how the search scales with the number of clips.
        It is marked ``subset`` and cannot be saved as a cache."""
        keep = sorted(set(int(i) for i in clips))
        new_clips, rows = [], []
        start = 0
        for new_index, i in enumerate(keep):
            c = self.clips[i]
            n = c.poses.stop - c.poses.start
            rows.append(np.arange(c.poses.start, c.poses.stop))
            new_clips.append(Clip(**{**c.__dict__, "index": new_index, "poses": slice(start, start + n)}))
            start += n
        rows = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
        pose_clip = np.repeat(np.arange(len(keep), dtype=np.int32),
                              [c.poses.stop - c.poses.start for c in new_clips]) if keep else \
            np.zeros(0, dtype=np.int32)
        config = BuildConfig(self.config.pose_rate, self.config.detector, self.config.annotation_dir,
                             k, self.config.n_links, self.config.seed)
        clustering = cluster_poses(self.pose_features[rows], k, n_links=config.n_links,
                                   groups=pose_clip, seed=config.seed)
        return Database(**{**self.__dict__, "clips": new_clips, "pose_clip": pose_clip,
                           "pose_frame": self.pose_frame[rows], "pose_actor": self.pose_actor[rows],
                           "pose_before_hit": self.pose_before_hit[rows],
                           "pose_points": self.pose_points[rows], "pose_features": self.pose_features[rows],
                           "clustering": clustering, "config": config, "reclustered": True, "subset": True})


# ----------------------------------------------------------------------------- assembly

def _clip_name(take: str, kind: str, hit_time: float, used: set[str]) -> str:
    name = f"{PurePosixPath(take).stem}:{kind}@{hit_time:.2f}s"
    base, n = name, 2
    while name in used:
        name, n = f"{base}#{n}", n + 1
    used.add(name)
    return name


def clustering_key(takes: Sequence[TakeData], config: BuildConfig) -> str:
    """Identity of the clustering input: every take's key and reference, k, links and seed."""
    h = hashlib.sha256(f"k={config.k};links={config.n_links};seed={config.seed}".encode())
    for t in takes:
        h.update(f"{t.rel}:{t.key}:{t.reference_key};".encode())
    return h.hexdigest()


def assemble(takes: Sequence[TakeData], actors: Sequence[Actor], actor_of: Mapping[str, int],
             config: BuildConfig, clustering: Clustering | None = None) -> Database:
    """The :class:`Database` from per-take arrays (clusters them unless ``clustering`` is given)."""
    clips: list[Clip] = []
    pose_clip, pose_frame, pose_actor, before_hit, points, feats = [], [], [], [], [], []
    used: set[str] = set()
    n_poses = 0
    for t in takes:
        actor = actor_of[t.rel]
        fo, po = t.frame_offsets, t.pose_offsets
        for c, s in enumerate(t.strikes):
            a, b = int(fo[c]), int(fo[c + 1])
            mi = MIClip(**{k: t.mi[k][a:b] for k in MI_FIELDS}, fps=t.fps)
            traj = t.trajectory[a:b]
            box = np.stack([traj.min(axis=0), traj.max(axis=0)])
            pa, pb = int(po[c]), int(po[c + 1])
            index = len(clips)
            clips.append(Clip(index, _clip_name(t.rel, s.kind, s.hit_frame / t.fps, used), t.rel, actor,
                              s.kind, s.start, s.hit_frame, s.stop, t.fps, s.source, s.score, mi, traj, box,
                              t.root_position[a:b], t.root_yaw[a:b], t.origin[c], t.axes[c],
                              slice(n_poses + pa, n_poses + pb)))
            frames = t.pose_frame[pa:pb]
            pose_clip.append(np.full(pb - pa, index, dtype=np.int32))
            pose_frame.append(frames)
            pose_actor.append(np.full(pb - pa, actor, dtype=np.int32))
            before_hit.append(frames <= s.hit_frame - s.start)
        points.append(t.pose_points)
        feats.append(t.pose_features)
        n_poses += int(po[-1])
    width = 3 * len(POSE_POINTS)
    cat = (lambda parts, empty: np.concatenate(parts) if parts else empty)
    pose_features_all = cat(feats, np.zeros((0, width), np.float32))
    pose_clip_all = cat(pose_clip, np.zeros(0, np.int32))
    if clustering is None:
        if len(pose_features_all) == 0:
            raise DatabaseError("no strike clips found: nothing to cluster")
        clustering = cluster_poses(pose_features_all, config.k, n_links=config.n_links,
                                   groups=pose_clip_all, seed=config.seed)
    return Database(list(actors), clips, pose_clip_all, cat(pose_frame, np.zeros(0, np.int32)),
                    cat(pose_actor, np.zeros(0, np.int32)), cat(before_hit, np.zeros(0, bool)),
                    cat(points, np.zeros((0, len(POSE_POINTS), 3), np.float32)), pose_features_all,
                    clustering, config, list(takes))


@dataclass
class Previous:
    """What a previous build left (from the cache): take data by relative path, the takes that
    could not be used (rel -> (key, reason)), its clustering and the key it was made for."""

    takes: dict[str, TakeData] = field(default_factory=dict)
    skipped: dict[str, tuple[str, str]] = field(default_factory=dict)
    clustering: Clustering | None = None
    clustering_key: str = ""
    build_seconds: float = 0.0


def _load(take: TakeFile) -> Motion:
    return load_motion(take.path, asf=take.asf) if take.asf is not None else load_motion(take.path)


def build_database(data_dir: str | Path, *, annotation_dir: str | Path | None = None,
                   previous: Previous | None = None, progress: Progress | None = None,
                   k: int | None = None, n_links: int = DEFAULT_LINKS, seed: int = 0,
                   pose_rate: float = POSE_RATE_HZ, detector: DetectorParams | None = None,
                   takes: Iterable[str] | None = None) -> Database:
    """Build the database of the takes under ``data_dir``.

    - ``annotation_dir``: where annotation sidecars mirror the data directory (see
      :mod:`vrfighter.motion.annotations`; sidecars beside the takes are used too);
    - ``previous``: a previous build's data (:class:`Previous`); takes whose files, settings and
      actor reference are unchanged are reused, not recomputed, and the clustering is reused when
      nothing it depends on changed;
    - ``progress``: ``progress(done, total, what)``;
    - ``k`` (clusters; None: :func:`vrfighter.motion.clustering.default_k`), ``n_links``, ``seed``: the
      clustering; ``pose_rate``: search poses per second of clip; ``detector``: segmentation
      thresholds; ``takes``: only these relative paths (default: every take).

    Raises :class:`DatabaseError` for a bad annotation sidecar or when no clip is found.
    """
    started = time.perf_counter()
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise DatabaseError(f"data directory does not exist: {data_dir}")
    config = BuildConfig(float(pose_rate), detector, None if annotation_dir is None else str(annotation_dir),
                         k, int(n_links), int(seed))
    found, left_out = discover_takes(data_dir, annotation_dir)
    if takes is not None:
        wanted = {PurePosixPath(str(t).replace("\\", "/")).as_posix() for t in takes}
        found = [t for t in found if t.rel in wanted]
    previous = previous or Previous()
    code = code_version()
    total = len(found) + 1
    done = 0

    def tick(what: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total, what)

    # phase 1: the skeleton (and reference frame) of every take, from the cache or the file
    keys: dict[str, str] = {}
    skeletons: dict[str, Skeleton] = {}
    references: dict[str, tuple[np.ndarray, np.ndarray] | None] = {}
    motions: dict[str, Motion] = {}
    skipped: list[tuple[str, str]] = []
    for take in found:
        key = take_key(take, data_dir, code, config)
        keys[take.rel] = key
        cached = previous.takes.get(take.rel)
        if cached is not None and cached.key == key:
            skeletons[take.rel], references[take.rel] = cached.skeleton, cached.reference
            continue
        failed = previous.skipped.get(take.rel)
        if failed is not None and failed[0] == key:
            skipped.append((take.rel, failed[1]))
            continue
        try:
            motion = _load(take)
            bm = find_body_map(motion.skeleton)
            try:
                layout_of(motion.skeleton, bm)
                reference = None
            except ValueError:
                reference = reference_from_motion(motion, bm)
            if motion.n_frames < 2:
                raise MotionFormatError("fewer than two frames", take.rel)
        except (MotionFormatError, BodyMapError, ValueError, OSError) as err:
            skipped.append((take.rel, str(err)))
            continue
        motions[take.rel], skeletons[take.rel], references[take.rel] = motion, motion.skeleton, reference

    # actors: one per distinct skeleton; a non-upright rest pose is aligned on the actor's first take
    groups: dict[str, list[str]] = {}
    for rel in sorted(skeletons):
        groups.setdefault(skeleton_signature(skeletons[rel]), []).append(rel)
    actors: list[Actor] = []
    actor_of: dict[str, int] = {}
    names: set[str] = set()
    for rels in sorted(groups.values(), key=lambda r: r[0]):
        skeleton = skeletons[rels[0]]
        name = actor_label(skeleton.name, rels)
        base, n = name, 2
        while name in names:
            name, n = f"{base}#{n}", n + 1
        names.add(name)
        reference = references[rels[0]]
        try:
            actor = make_actor(name, skeleton, rels, reference)
        except (BodyMapError, ValueError) as err:
            skipped += [(rel, f"actor skeleton unusable: {err}") for rel in rels]
            continue
        actors.append(actor)
    actors.sort(key=lambda a: a.name)
    for i, actor in enumerate(actors):
        for rel in actor.takes:
            actor_of[rel] = i

    # phase 2: the clips of every take, reused when the take and its actor reference are unchanged
    take_data: list[TakeData] = []
    rebuilt = 0
    for take in found:
        rel = take.rel
        if rel not in actor_of:
            tick(rel)
            continue
        actor = actors[actor_of[rel]]
        cached = previous.takes.get(rel)
        if cached is not None and cached.key == keys[rel] and cached.reference_key == actor.reference_key:
            take_data.append(cached)
            tick(rel)
            continue
        motion = motions.pop(rel, None)
        if motion is None:
            motion = _load(take)
        take_data.append(compute_take(take, keys[rel], motion, actor, config, references[rel]))
        rebuilt += 1
        del motion
        tick(rel)
    motions.clear()

    ckey = clustering_key(take_data, config)
    reuse = previous.clustering if (previous.clustering is not None and previous.clustering_key == ckey) else None
    if not any(t.n_clips for t in take_data):
        raise DatabaseError(f"no strike clips found in {data_dir} ({len(found)} takes, "
                            f"{len(skipped)} skipped)")
    db = assemble(take_data, actors, actor_of, config, reuse)
    tick("clustering")
    db.data_dir = str(data_dir)
    db.skipped = skipped
    db.left_out = left_out
    db.rebuilt_takes = rebuilt
    db.reclustered = reuse is None
    db.clustering_key = ckey
    db.code = code
    db.take_keys = keys
    changed = (rebuilt or reuse is None or set(previous.takes) != {t.rel for t in take_data}
               or set(previous.skipped) != {rel for rel, _ in skipped})
    db.build_seconds = time.perf_counter() - started if changed else previous.build_seconds
    return db


__all__ = ["POSE_RATE_HZ", "MI_FIELDS", "DATABASE_VERSION", "DatabaseError", "TakeFile", "discover_takes",
           "code_version", "BuildConfig", "take_key", "skeleton_signature", "actor_label", "Actor",
           "make_actor", "TakeData", "pose_stride", "take_strikes", "compute_take", "Clip", "Database",
           "clustering_key", "assemble", "Previous", "build_database"]
