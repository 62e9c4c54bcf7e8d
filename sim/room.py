"""The tracker-to-room transform: how the simulated controller's coordinates relate to the room.

A real DTrack system reports positions in the coordinate system set by its room calibration:
*Powerwall* mode is Y up (long arm of the calibration angle = X, short arm = -Z), *Normal* mode is
Z up (long arm = X, short arm = Y). The rig file gives the transform from that tracker frame to the
room frame of ``architecture.md`` (Y up, Z out of the wall):

    p_room = rotation @ p_tracker + translation_m

The simulator knows the truth in the room frame and sends tracker coordinates, so it applies the
inverse (:meth:`TrackerToRoom.point_to_tracker`, :meth:`TrackerToRoom.rotation_to_tracker`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vrfighter.rig.model import MODE_ROTATION

#: Normal calibration (Z up) with the angle's long arm along the wall: tracker X = room X,
#: tracker Y = into the wall (room -Z), tracker Z = room Y. Columns are the tracker axes in the room
#: (the rig file's default for that mode, :data:`vrfighter.rig.model.MODE_ROTATION`).
NORMAL_ROTATION = MODE_ROTATION["normal"]


@dataclass(frozen=True, eq=False)
class TrackerToRoom:
    """``p_room = rotation @ p_tracker + translation_m``; rotation (3, 3) proper, translation metres."""

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation_m: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        r = np.asarray(self.rotation, dtype=np.float64).reshape(3, 3)
        t = np.asarray(self.translation_m, dtype=np.float64).reshape(3)
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0.0:
            raise ValueError("tracker-to-room rotation: not a proper rotation matrix")
        if not np.all(np.isfinite(t)):
            raise ValueError("tracker-to-room translation: values must be finite")
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation_m", t)

    @classmethod
    def powerwall(cls, translation_m=(0.0, 0.0, 0.0)) -> "TrackerToRoom":
        """Powerwall calibration (Y up): axes as the room's, origin offset by ``translation_m``."""
        return cls(np.eye(3), np.asarray(translation_m, dtype=np.float64))

    @classmethod
    def normal(cls, translation_m=(0.0, 0.0, 0.0)) -> "TrackerToRoom":
        """Normal calibration (Z up) with X along the wall; origin offset by ``translation_m``."""
        return cls(np.array(NORMAL_ROTATION), np.asarray(translation_m, dtype=np.float64))

    @classmethod
    def from_mode(cls, mode: str, translation_m=(0.0, 0.0, 0.0)) -> "TrackerToRoom":
        """``"powerwall"`` or ``"normal"`` (the rig file's calibration mode names)."""
        modes = {"powerwall": cls.powerwall, "normal": cls.normal}
        if mode not in modes:
            raise ValueError(f"calibration mode {mode!r}: expected powerwall or normal")
        return modes[mode](translation_m)

    def point_to_room(self, p_tracker: np.ndarray) -> np.ndarray:
        """Points (..., 3) from the tracker frame to the room frame (same length unit: metres)."""
        return np.asarray(p_tracker) @ self.rotation.T + self.translation_m

    def point_to_tracker(self, p_room: np.ndarray) -> np.ndarray:
        """Points (..., 3) in metres from the room frame to the tracker frame."""
        return (np.asarray(p_room) - self.translation_m) @ self.rotation

    def rotation_to_tracker(self, r_room: np.ndarray) -> np.ndarray:
        """A body-to-room orientation (3, 3) as the tracker reports it (body-to-tracker)."""
        return self.rotation.T @ np.asarray(r_room)
