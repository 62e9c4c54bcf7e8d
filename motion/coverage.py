"""Coverage of the database: which targets some clip's hit box holds, per kind and actor (issue 20).

The search's filter keeps a clip when the target, brought into the clip's start root frame,
lies in the clip's hit-trajectory bounding box grown by the margin
(:mod:`vrfighter.motion.retrieval`). Seen from the clip's start (no alignment), a target straight
ahead at height ``y`` and distance ``z`` (the fighter's root frame: origin on the floor under
the pelvis, Y up, Z the facing direction, X the left; metres, the actor's own scale) is
**covered** for a kind and an actor when at least one of that actor's clips of that kind has a
box holding ``(x, y, z)``. :func:`coverage` returns the grid as arrays, for a picture (``db
report``) or a table; mirrored clips are counted apart so the picture can show what mirroring
adds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .strikes import KINDS

DEFAULT_HEIGHTS = tuple(np.round(np.arange(0.2, 2.21, 0.1), 2))
"""Target heights of the grid (m)."""
DEFAULT_DISTANCES = tuple(np.round(np.arange(0.1, 1.61, 0.1), 2))
"""Target distances ahead of the grid (m)."""


@dataclass(frozen=True)
class Coverage:
    """The coverage grid: ``heights (H,)``, ``distances (D,)`` (m), ``kinds``, ``actors`` (names);
    ``clips (K, A, H, D)``: how many clips of kind k and actor a hold the target at (height h,
    distance d) in their grown box; ``mirrored (K, A, H, D)``: how many of those are mirrored
    clips; ``lateral`` (m, X of every target) and ``margin`` (m) it was computed with."""

    heights: np.ndarray
    distances: np.ndarray
    kinds: tuple[str, ...]
    actors: tuple[str, ...]
    clips: np.ndarray
    mirrored: np.ndarray
    lateral: float
    margin: float

    @property
    def covered(self) -> np.ndarray:
        """``(K, A, H, D)`` bool: some clip holds the target."""
        return self.clips > 0

    @property
    def covered_by_captured(self) -> np.ndarray:
        """``(K, A, H, D)`` bool: some captured (not mirrored) clip holds the target."""
        return (self.clips - self.mirrored) > 0

    def share(self, kind: str, actor: str | None = None) -> float:
        """Share of the grid covered for a kind (by one actor, or by any)."""
        k = self.kinds.index(kind)
        grid = self.covered[k].any(axis=0) if actor is None else self.covered[k, self.actors.index(actor)]
        return float(grid.mean())

    def to_json(self) -> dict:
        """Plain JSON types: the grid as nested lists of counts."""
        return {"heights": [float(v) for v in self.heights], "distances": [float(v) for v in self.distances],
                "kinds": list(self.kinds), "actors": list(self.actors), "lateral": self.lateral,
                "margin": self.margin, "clips": self.clips.tolist(), "mirrored": self.mirrored.tolist()}


def coverage(db, *, heights=DEFAULT_HEIGHTS, distances=DEFAULT_DISTANCES, lateral: float = 0.0,
             margin: float = 0.10) -> Coverage:
    """The coverage grid of a :class:`~vrfighter.motion.database.Database` (see the module
    docstring): every clip's box grown by ``margin`` against every target ``(lateral, h, d)``,
    one vectorised comparison."""
    h = np.asarray(heights, dtype=np.float64)
    d = np.asarray(distances, dtype=np.float64)
    hh, dd = np.meshgrid(h, d, indexing="ij")
    targets = np.stack([np.full(hh.size, float(lateral)), hh.ravel(), dd.ravel()], axis=1)   # (T, 3)
    boxes = np.stack([c.box for c in db.clips]) if db.clips else np.zeros((0, 2, 3))
    lo, hi = boxes[:, None, 0] - margin, boxes[:, None, 1] + margin                           # (C, 1, 3)
    inside = np.all((targets[None] >= lo) & (targets[None] <= hi), axis=2)                    # (C, T)
    kind = np.array([KINDS.index(c.kind) for c in db.clips], dtype=np.int64)
    actor = np.array([c.actor for c in db.clips], dtype=np.int64)
    mirrored = np.array([bool(getattr(c, "mirrored", False)) for c in db.clips])
    n_actors = len(db.actors)
    clips = np.zeros((len(KINDS), n_actors, targets.shape[0]), dtype=np.int64)
    mirr = np.zeros_like(clips)
    np.add.at(clips, (kind, actor), inside.astype(np.int64))
    np.add.at(mirr, (kind[mirrored], actor[mirrored]), inside[mirrored].astype(np.int64))
    shape = (len(KINDS), n_actors, len(h), len(d))
    return Coverage(h, d, tuple(KINDS), tuple(a.name for a in db.actors), clips.reshape(shape),
                    mirr.reshape(shape), float(lateral), float(margin))


__all__ = ["DEFAULT_HEIGHTS", "DEFAULT_DISTANCES", "Coverage", "coverage"]
