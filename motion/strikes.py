"""What a strike clip is: the shared vocabulary of segmentation, annotation, the database,
retrieval and the fighter (the one place the strike kinds, their limbs and their mappings live).

A :class:`Strike` names a cut of a take: which limb strikes (``kind``), the frame of contact
(``hit_frame``: the hitting point at its maximum extension towards the front, speed near zero),
and the clip bounds ``[start, stop)`` (from a guard/neutral pose before the strike to after its
recovery). Frames are indices into the take; times are ``frame / fps`` seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

KINDS = ("left_punch", "right_punch", "left_kick", "right_kick")
PUNCHES = ("left_punch", "right_punch")
KICKS = ("left_kick", "right_kick")

LIMBS: Mapping[str, str] = {"left_hand": "left_punch", "right_hand": "right_punch",
                            "left_foot": "left_kick", "right_foot": "right_kick"}
"""Request limb (what a supervisor or a retrieval request names) -> the strike kind it asks for."""
KIND_LIMB: Mapping[str, str] = {kind: limb for limb, kind in LIMBS.items()}
"""Strike kind -> the limb of a retrieval request (:data:`LIMBS` inverted)."""

# the body point that hits, per kind (canonical points of motion.bodymap)
HIT_POINT = {"left_punch": "left_wrist", "right_punch": "right_wrist",
             "left_kick": "left_ankle", "right_kick": "right_ankle"}


def side_of(kind: str) -> str:
    """``"left"`` or ``"right"`` of a strike kind."""
    return kind.split("_")[0]


def limb_of(kind: str) -> str:
    """``"punch"`` or ``"kick"`` of a strike kind."""
    return kind.split("_")[1]


@dataclass(frozen=True)
class Strike:
    """One strike cut out of a take.

    - ``take``: the take's path relative to the data directory (e.g. ``cmu-mocap/bvh/135_04.bvh``);
    - ``kind``: one of :data:`KINDS`;
    - ``start``, ``hit_frame``, ``stop``: frame indices, ``start <= hit_frame < stop``;
    - ``source``: ``"auto"`` (segmentation) or ``"annotation"`` (a user's sidecar);
    - ``score``: detector confidence in [0, 1] (1 for annotations).
    """

    take: str
    kind: str
    start: int
    hit_frame: int
    stop: int
    source: str = "auto"
    score: float = 1.0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown strike kind {self.kind!r}; expected one of {', '.join(KINDS)}")
        if not 0 <= self.start <= self.hit_frame < self.stop:
            raise ValueError(f"strike frames must satisfy 0 <= start <= hit_frame < stop, got "
                             f"{self.start}, {self.hit_frame}, {self.stop}")

    @property
    def side(self) -> str:
        """``"left"`` or ``"right"``."""
        return side_of(self.kind)

    @property
    def limb(self) -> str:
        """``"punch"`` or ``"kick"``."""
        return limb_of(self.kind)

    @property
    def hit_point(self) -> str:
        """The canonical body point that strikes (wrist for punches, ankle for kicks)."""
        return HIT_POINT[self.kind]
