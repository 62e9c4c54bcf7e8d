"""The data model: a `Skeleton` (joints, parents, offsets) and a `Motion` played on it.

Both keep the file's native length unit and record ``scale_to_m``, the factor that turns it into
metres; consumers that want metres call :func:`vrfighter.motion.fk.forward_kinematics` (metres by default)
or :meth:`Skeleton.offsets_m`. Y is up in every format we read.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")


@dataclass(frozen=True)
class Skeleton:
    """A joint hierarchy in its rest pose.

    - ``names``: joint names as written in the file (End Sites are joints too, named
      ``<parent>_end``, with ``end_site`` True and no channels);
    - ``parents``: int array ``(J,)``, index of each joint's parent, -1 for the root; every
      parent index is smaller than its child's (depth-first file order);
    - ``offsets``: ``(J, 3)`` rest translation of each joint in its parent's frame, native units;
    - ``channels``: per joint, the BVH-style channel names in file order (e.g.
      ``("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")``);
      ASF/AMC skeletons describe their dofs in the same words;
    - ``units``: name of the native length unit (``"cmu"``, ``"cm"``, ``"m"``, ...);
    - ``scale_to_m``: metres per native unit.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_site: tuple[bool, ...]
    units: str = "unknown"
    scale_to_m: float = 1.0
    name: str = ""

    def __post_init__(self):
        n = len(self.names)
        parents = np.asarray(self.parents, dtype=np.int64)
        offsets = np.asarray(self.offsets, dtype=np.float64).reshape(n, 3)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)
        if not (len(parents) == len(self.channels) == len(self.end_site) == n):
            raise ValueError("names, parents, channels and end_site differ in length")
        if n and parents[0] != -1:
            raise ValueError("joint 0 must be the root")
        if np.any(parents[1:] >= np.arange(1, n)) or np.any(parents[1:] < 0):
            raise ValueError("every parent must precede its child")

    @property
    def n_joints(self) -> int:
        """Number of joints including End Sites."""
        return len(self.names)

    @property
    def channel_joints(self) -> list[int]:
        """Indices of the joints that carry at least one channel."""
        return [j for j, ch in enumerate(self.channels) if ch]

    @property
    def n_channels(self) -> int:
        """Total number of channels (values per motion frame)."""
        return sum(len(ch) for ch in self.channels)

    def index(self, name: str) -> int:
        """Index of the joint called ``name`` (exact match); KeyError if absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(name) from None

    def children(self, j: int) -> list[int]:
        """Indices of the direct children of joint ``j``."""
        return [int(c) for c in np.flatnonzero(self.parents == j)]

    def offsets_m(self) -> np.ndarray:
        """Rest offsets in metres, ``(J, 3)``."""
        return self.offsets * self.scale_to_m

    def rest_positions(self) -> np.ndarray:
        """World positions of the rest pose (all rotations identity), native units, ``(J, 3)``."""
        pos = np.zeros((self.n_joints, 3))
        for j in range(1, self.n_joints):
            pos[j] = pos[self.parents[j]] + self.offsets[j]
        return pos

    def with_scale(self, scale_to_m: float, units: str) -> "Skeleton":
        """The same skeleton with another declared unit (offsets unchanged)."""
        return Skeleton(self.names, self.parents, self.offsets, self.channels, self.end_site,
                        units=units, scale_to_m=float(scale_to_m), name=self.name)


@dataclass
class Motion:
    """A motion: per-frame local transforms of every joint of a skeleton.

    - ``rotations``: ``(F, J, 3, 3)`` local rotation of each joint relative to its parent
      (identity for End Sites and joints without rotation channels);
    - ``translations``: ``(F, J, 3)`` local translation of each joint in its parent's frame,
      native units: the root's is the root trajectory; joints without position channels hold
      their rest offset; position channels on non-root joints replace the offset;
    - ``fps``: frames per second.
    """

    skeleton: Skeleton
    fps: float
    rotations: np.ndarray
    translations: np.ndarray
    source: str = ""
    notes: list[str] = field(default_factory=list)

    def __post_init__(self):
        f = self.rotations.shape[0]
        j = self.skeleton.n_joints
        if self.rotations.shape != (f, j, 3, 3):
            raise ValueError(f"rotations shape {self.rotations.shape}, expected ({f}, {j}, 3, 3)")
        if self.translations.shape != (f, j, 3):
            raise ValueError(f"translations shape {self.translations.shape}, expected ({f}, {j}, 3)")

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.rotations.shape[0])

    @property
    def duration(self) -> float:
        """Duration in seconds: frames / fps."""
        return self.n_frames / self.fps if self.fps > 0 else 0.0

    @property
    def root_translation(self) -> np.ndarray:
        """Root trajectory ``(F, 3)``, native units."""
        return self.translations[:, 0]

    def times(self) -> np.ndarray:
        """Time of each frame in seconds, ``(F,)``, starting at 0."""
        return np.arange(self.n_frames) / self.fps

    def slice(self, start: int, stop: int) -> "Motion":
        """Frames ``start:stop`` as a new motion (arrays copied)."""
        return Motion(self.skeleton, self.fps, self.rotations[start:stop].copy(),
                      self.translations[start:stop].copy(), self.source, list(self.notes))
