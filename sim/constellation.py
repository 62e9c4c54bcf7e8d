"""The glasses' marker constellation and what an optical tracker makes of it.

:class:`GlassesBody` is the rigid layout: marker offsets in the glasses body frame (millimetres;
X to the wearer's right, Y up, Z out of the back of the head, see :mod:`vrfighter.sim.head_motion`).
:class:`MarkerModel` says how the tracker sees it: Gaussian noise per coordinate, markers occluded
for the whole run or dropping out at random, stray reflections, shuffled (non-persistent) ids.
:func:`observe` applies the model to true marker positions with a given random generator, and
:func:`fit_body` is what the controller does next: a least-squares rigid fit (Kabsch) of the layout
to the markers it saw, which becomes the ``6d`` body.

Everything here is pure: numpy in, numpy out, randomness only from the generator passed in.
Positions inside are metres; the layout is given in millimetres because people measure it so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .head_motion import HeadPose

#: Default five-marker layout, mm in the glasses body frame, centroid at the origin: two markers on
#: the temple arms, three on a small tree above the bridge, placed so that the ten pairwise distances
#: differ by at least 11 mm (a constellation is identified by that signature, like an ART target).
DEFAULT_GLASSES_MM = (
    (-92.2, -33.8, 12.8),   # left temple
    (76.8, -35.8, 16.8),    # right temple
    (-40.2, 26.2, -6.2),    # tree, left
    (53.8, 0.2, -21.2),     # tree, right front
    (1.8, 43.2, -2.2),      # tree, top
)


class ConstellationError(ValueError):
    """A marker layout that cannot be a tracked rigid body (the message says which field and why)."""


@dataclass(frozen=True, eq=False)
class GlassesBody:
    """The glasses as a rigid body: ``markers_mm`` (n, 3), n >= 3, in the body frame.

    ``body_id`` is the DTrack body number it is output as (``6d`` id, 0-based like DTrack's).
    The body origin is the body-frame origin, whatever the layout's centroid; the *target* of
    issue 8 is the layout's centroid under the pose (:meth:`target`).
    """

    markers_mm: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_GLASSES_MM))
    body_id: int = 0

    def __post_init__(self):
        m = np.asarray(self.markers_mm, dtype=np.float64)
        if m.ndim != 2 or m.shape[1] != 3:
            raise ConstellationError(f"markers_mm: expected a list of [x, y, z] triples, got shape {m.shape}")
        if m.shape[0] < 3:
            raise ConstellationError(f"markers_mm: a rigid body needs at least 3 markers, got {m.shape[0]}")
        if not np.all(np.isfinite(m)):
            raise ConstellationError("markers_mm: values must be finite")
        gaps = [float(np.linalg.norm(m[i] - m[j])) for i in range(len(m)) for j in range(i)]
        if min(gaps) < 1.0:
            raise ConstellationError("markers_mm: two markers less than 1 mm apart")
        if np.linalg.svd(m - m.mean(axis=0), compute_uv=False)[1] < 1.0:
            raise ConstellationError("markers_mm: the markers are collinear, orientation is undefined")
        if self.body_id < 0:
            raise ConstellationError(f"body_id: must be >= 0, got {self.body_id}")
        m.setflags(write=False)
        object.__setattr__(self, "markers_mm", m)

    @classmethod
    def from_mapping(cls, table: Mapping) -> "GlassesBody":
        """From a rig-file table such as ``{"markers_mm": [[x, y, z], ...], "body_id": 0}``."""
        if "markers_mm" not in table:
            raise ConstellationError("markers_mm: missing")
        try:
            markers = np.array(table["markers_mm"], dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ConstellationError(f"markers_mm: not a list of number triples ({err})") from None
        return cls(markers, int(table.get("body_id", 0)))

    @property
    def count(self) -> int:
        return int(self.markers_mm.shape[0])

    @property
    def markers_m(self) -> np.ndarray:
        """(n, 3) layout in metres, body frame."""
        return self.markers_mm / 1000.0

    def markers_in_room(self, pose: HeadPose) -> np.ndarray:
        """(n, 3) true marker positions in metres, room frame, for a body pose in the room."""
        return self.markers_m @ np.asarray(pose.rotation).T + np.asarray(pose.position)

    def target(self, pose: HeadPose) -> np.ndarray:
        """(3,) the layout's centroid under ``pose``, metres, room frame (the head target)."""
        return np.asarray(pose.rotation) @ self.markers_m.mean(axis=0) + np.asarray(pose.position)

    def distance_signature_mm(self) -> np.ndarray:
        """The sorted pairwise marker distances in mm (what identifies the constellation)."""
        m = self.markers_mm
        return np.sort([np.linalg.norm(m[i] - m[j]) for i in range(len(m)) for j in range(i)])


@dataclass(frozen=True)
class MarkerModel:
    """How the tracker sees the markers.

    ``noise_mm``: standard deviation of the Gaussian noise on each coordinate of each marker, mm.
    ``occluded``: indices into the layout (0-based) never seen. ``dropout``: probability per frame
    that any other marker is not seen. ``stray``: number of extra reflections per frame, uniform in a
    cube of ``stray_range_m`` half-width around the body. ``shuffle``: output markers in random order
    (DTrack ids are not persistent). ``min_markers``: fewest markers with which the body is tracked.
    """

    noise_mm: float = 0.5
    occluded: frozenset[int] = frozenset()
    dropout: float = 0.0
    stray: int = 0
    stray_range_m: float = 0.5
    shuffle: bool = False
    min_markers: int = 3

    def __post_init__(self):
        if not (self.noise_mm >= 0.0 and math.isfinite(self.noise_mm)):
            raise ValueError(f"noise_mm must be finite and >= 0, got {self.noise_mm}")
        if not 0.0 <= self.dropout <= 1.0:
            raise ValueError(f"dropout must be a probability, got {self.dropout}")
        if self.stray < 0 or self.min_markers < 3:
            raise ValueError("stray must be >= 0 and min_markers >= 3")
        object.__setattr__(self, "occluded", frozenset(int(i) for i in self.occluded))


@dataclass(frozen=True)
class Occlusion:
    """Markers hidden during a time window: ``start_s <= t < end_s`` seconds since the start of
    the run; ``markers`` are layout indices (0-based), None for all of them."""

    start_s: float
    end_s: float
    markers: frozenset[int] | None = None

    def __post_init__(self):
        if not self.end_s > self.start_s:
            raise ValueError(f"occlusion window {self.start_s}..{self.end_s} s: the end must follow the start")
        if self.markers is not None:
            object.__setattr__(self, "markers", frozenset(int(i) for i in self.markers))

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


def parse_occlusion(text: str, count: int | None = None) -> Occlusion:
    """``"START:END"`` (all markers) or ``"START:END:IDS"`` (e.g. ``"2:2.5:0,3"``), seconds."""
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise ValueError(f"{text!r}: expected START:END or START:END:IDS")
    try:
        start, end = float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(f"{text!r}: START and END must be numbers of seconds") from None
    markers = parse_marker_indices(parts[2], count) if len(parts) == 3 else None
    return Occlusion(start, end, markers)


def hidden_at(t: float, occlusions, count: int) -> frozenset[int]:
    """Layout indices hidden at ``t`` by any of ``occlusions``."""
    hidden: set[int] = set()
    for o in occlusions:
        if o.active(t):
            hidden.update(range(count) if o.markers is None else o.markers)
    return frozenset(hidden)


@dataclass(frozen=True, eq=False)
class Observation:
    """The markers the tracker reports in one frame.

    ``positions``: (k, 3) metres, in the frame of the input positions, in output order.
    ``source``: (k,) index into the layout of each reported marker, -1 for a stray reflection
    (ground truth, never sent). ``visible``: (n,) bool, which layout markers were seen.
    """

    positions: np.ndarray
    source: np.ndarray
    visible: np.ndarray

    @property
    def body_markers(self) -> np.ndarray:
        """(m, 3) positions of the reported markers that belong to the body, in layout order."""
        order = np.argsort(self.source)
        keep = order[self.source[order] >= 0]
        return self.positions[keep]


def parse_marker_indices(text: str, count: int | None = None) -> frozenset[int]:
    """``"0,3"`` or ``"0 3"`` -> ``{0, 3}``; indices are 0-based positions in the layout."""
    out = set()
    for word in text.replace(",", " ").split():
        try:
            i = int(word)
        except ValueError:
            raise ValueError(f"marker index {word!r} is not an integer") from None
        if i < 0 or (count is not None and i >= count):
            raise ValueError(f"marker index {i} outside 0..{(count or 1) - 1}")
        out.add(i)
    return frozenset(out)


def observe(true_m: np.ndarray, model: MarkerModel, rng: np.random.Generator) -> Observation:
    """Apply ``model`` to true marker positions ``true_m`` (n, 3) metres; randomness from ``rng``.

    The random draws happen in a fixed order and number for a given layout size and model, so two
    models differing only in ``noise_mm`` see the same dropouts, strays and order.
    """
    true_m = np.asarray(true_m, dtype=np.float64)
    n = true_m.shape[0]
    noise = rng.normal(0.0, 1.0, (n, 3)) * (model.noise_mm / 1000.0)
    dropped = rng.random(n) < model.dropout
    visible = ~dropped
    for i in model.occluded:
        if 0 <= i < n:
            visible[i] = False
    idx = np.flatnonzero(visible)
    positions = true_m[idx] + noise[idx]
    source = idx.astype(np.int64)
    if model.stray:
        centre = true_m.mean(axis=0)
        strays = centre + rng.uniform(-model.stray_range_m, model.stray_range_m, (model.stray, 3))
        positions = np.vstack([positions, strays])
        source = np.concatenate([source, np.full(model.stray, -1, dtype=np.int64)])
    if model.shuffle:
        order = rng.permutation(len(source))
        positions, source = positions[order], source[order]
    return Observation(positions.reshape(-1, 3), source, visible)


def fit_body(model_m: np.ndarray, seen_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid fit (Kabsch): ``(R, t)`` with ``seen ≈ R @ model + t``.

    ``model_m`` and ``seen_m`` are corresponding (m, 3) points, m >= 3, not collinear. Returns the
    rotation (3, 3) with det +1 and the translation (3,) in the units of ``seen_m``.
    """
    a = np.asarray(model_m, dtype=np.float64)
    b = np.asarray(seen_m, dtype=np.float64)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ca).T @ (b - cb)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, cb - r @ ca


def tracked_body(glasses: GlassesBody, obs: Observation, model: MarkerModel) -> HeadPose | None:
    """The body pose the controller reports from ``obs``, or None when too few markers were seen.

    The fit uses the body's own markers (the controller has identified them), so stray reflections
    and missing markers change the pose only through the noise.
    """
    seen = np.flatnonzero(obs.visible)
    if seen.size < model.min_markers:
        return None
    r, t = fit_body(glasses.markers_m[seen], obs.body_markers)
    return HeadPose(t, r)

