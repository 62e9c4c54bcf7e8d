"""The glasses' marker constellation and what an optical tracker makes of it.

:class:`GlassesBody` is the rig's glasses model (:class:`vrfighter.rig.model.Glasses`: marker offsets
in the glasses frame, millimetres; X to the wearer's right, Y up, Z out of the back of the head, see
:mod:`vrfighter.sim.head_motion`) with the DTrack body id the controller outputs it as.
:class:`MarkerModel` says how the tracker sees it: Gaussian noise per coordinate, markers occluded
for the whole run or dropping out at random, stray reflections, shuffled (non-persistent) ids.
:func:`observe` applies the model to true marker positions with a given random generator, and
:func:`tracked_body` is what the controller does next: a least-squares rigid fit
(:func:`vrfighter.geom.fit.kabsch`) of the layout to the markers it saw, which becomes the ``6d`` body.

Everything here is pure: numpy in, numpy out, randomness only from the generator passed in.
Positions inside are metres; the layout is given in millimetres because people measure it so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from vrfighter.geom.fit import kabsch
from vrfighter.rig.model import DEFAULT_GLASSES_MM, Glasses
from vrfighter.rig.validate import layout_problem

from .head_motion import HeadPose


class ConstellationError(ValueError):
    """A marker layout that cannot be a tracked rigid body (the message says which field and why)."""


@dataclass(frozen=True, eq=False, init=False)
class GlassesBody:
    """The rig's glasses (:class:`vrfighter.rig.model.Glasses`, the one model of the marker layout)
    as the simulated controller outputs them: as DTrack body ``body_id`` (``6d`` id, 0-based).

    Built from a layout ``markers_mm`` (n, 3), mm in the body frame (default: the shipped
    :data:`~vrfighter.rig.model.DEFAULT_GLASSES_MM`), checked as a rig file's glasses are
    (:func:`vrfighter.rig.validate.layout_problem`), or from a :class:`Glasses` itself. The body
    origin is the glasses-frame origin, whatever the layout's centroid; the *target* of issue 8 is
    the layout's centroid under the pose (:meth:`target`).
    """

    glasses: Glasses
    body_id: int

    def __init__(self, markers_mm=DEFAULT_GLASSES_MM, body_id: int = 0):
        if isinstance(markers_mm, Glasses):
            glasses = markers_mm
        else:
            try:
                m = np.asarray(markers_mm, dtype=np.float64)
            except (TypeError, ValueError) as err:
                raise ConstellationError(f"markers_mm: not a list of number triples ({err})") from None
            problem = layout_problem(m)
            if problem is not None:
                raise ConstellationError(f"markers_mm: {problem}")
            glasses = Glasses(m)
        if body_id < 0:
            raise ConstellationError(f"body_id: must be >= 0, got {body_id}")
        object.__setattr__(self, "glasses", glasses)
        object.__setattr__(self, "body_id", int(body_id))

    @classmethod
    def from_mapping(cls, table: Mapping) -> "GlassesBody":
        """From a rig-file table such as ``{"markers_mm": [[x, y, z], ...], "body_id": 0}``."""
        if "markers_mm" not in table:
            raise ConstellationError("markers_mm: missing")
        return cls(table["markers_mm"], int(table.get("body_id", 0)))

    @property
    def markers_mm(self) -> np.ndarray:
        return self.glasses.markers_mm

    @property
    def count(self) -> int:
        return self.glasses.count

    def markers_in_room(self, pose: HeadPose) -> np.ndarray:
        """(n, 3) true marker positions in metres, room frame, for a body pose in the room."""
        return self.glasses.markers_at(pose.rotation, pose.position)

    def target(self, pose: HeadPose) -> np.ndarray:
        """(3,) the layout's centroid under ``pose``, metres, room frame (the head target)."""
        return self.glasses.target_at(pose.rotation, pose.position)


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


def tracked_body(glasses: GlassesBody, obs: Observation, model: MarkerModel) -> HeadPose | None:
    """The body pose the controller reports from ``obs``, or None when too few markers were seen.

    The fit uses the body's own markers (the controller has identified them), so stray reflections
    and missing markers change the pose only through the noise.
    """
    seen = np.flatnonzero(obs.visible)
    if seen.size < model.min_markers:
        return None
    r, t = kabsch(glasses.glasses.markers_m[seen], obs.body_markers)
    return HeadPose(t, r)

