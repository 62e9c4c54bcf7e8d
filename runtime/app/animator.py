"""The fighter's body in the room: the behaviour's root pose joined to the per-frame adaptation.

No threads, no clock, no I/O: :class:`Animator` owns one :class:`vrfighter.motion.adaptation.Adapter` and
the placement of the adapter's world in the room, and turns what the behaviour
(:class:`vrfighter.runtime.app.fighter.Fighter`) decides into joint positions in the room frame.

Frames (metres, radians, Y up, floor y = 0):

- **room**: the rig's frame (architecture.md).
- **stage** (W): the adapter's world. ``base`` (a :class:`~vrfighter.runtime.app.fighter.RootPose`) maps it
  into the room, ``p_room = R_y(base.yaw) p_W + base.position``.
- the adapter's **root frame** A (floor origin under the pelvis and facing, in W), which the
  strike clips move (a punch steps in). The fighter's actual root in the room is
  ``base ∘ A`` (:meth:`Animator.root`).

Who moves whom: while the behaviour stands, steps or turns, the body follows the behaviour's
root (``base = root ∘ A⁻¹``: the whole stage moves rigidly, :meth:`Animator.place`); while it
strikes or recovers, the behaviour follows the body (the runtime puts :meth:`Animator.root`
back into the fighter), so a clip that steps forward leaves the fighter where it ended.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from vrfighter.motion.adaptation import Adapter, Body, HitEvent
from vrfighter.motion.characters import Character

from .fighter import RootPose, wrap_angle


def compose(base: RootPose, origin: tuple[float, float], facing: tuple[float, float]) -> RootPose:
    """The room pose of a root frame given in the stage (``origin`` (x, z), ``facing`` (x, z) unit)."""
    p = base.to_room((origin[0], 0.0, origin[1]))
    return RootPose((p[0], 0.0, p[2]), wrap_angle(base.yaw + math.atan2(facing[0], facing[1])))


def base_for(root: RootPose, origin: tuple[float, float], facing: tuple[float, float]) -> RootPose:
    """The stage placement that puts the stage root frame (``origin``, ``facing``) at ``root``."""
    yaw = wrap_angle(root.yaw - math.atan2(facing[0], facing[1]))
    c, s = math.cos(yaw), math.sin(yaw)
    x, z = origin
    return RootPose((root.position[0] - (c * x + s * z), 0.0, root.position[2] - (-s * x + c * z)), yaw)


def to_room_array(base: RootPose, points: np.ndarray) -> np.ndarray:
    """``(N, 3)`` stage points -> room (vectorised)."""
    c, s = math.cos(base.yaw), math.sin(base.yaw)
    r = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return points @ r.T + np.asarray(base.position)


@dataclass(frozen=True)
class Snapshot:
    """What a search starts from, taken in the frame a strike is asked for: the current pose (a
    one-frame :class:`~vrfighter.motion.mirep.MIClip` in the stage), the adapter's root frame and the
    stage placement then."""

    pose: object
    root_frame: tuple
    base: RootPose

    @property
    def root(self) -> RootPose:
        return compose(self.base, *self.root_frame)

    def target_local(self, p_room) -> tuple[float, float, float]:
        """A room point in the snapshot's root frame (what :class:`vrfighter.motion.retrieval.Request` takes)."""
        return self.root.to_root(p_room)


@dataclass(frozen=True)
class Hit:
    """The hit frame of a strike, in the room: ``target`` (where it aimed), ``effector`` (the hit
    point), ``error_m`` between them, ``reached``, the IK body ``groups`` used."""

    t: float
    target: tuple
    effector: tuple
    error_m: float
    reached: bool
    groups: tuple


@dataclass(frozen=True)
class AnimFrame:
    """One frame of the body: ``positions`` ``(J, 3)`` room, ``parents`` ``(J,)``, the hit
    point now (room, or None when no strike aims), the root pose, ``hit`` on the hit frame."""

    positions: np.ndarray
    parents: np.ndarray
    effector: tuple | None
    target: tuple | None
    root: RootPose
    hit: Hit | None
    striking: bool


class Animator:
    """One fighter's adaptation placed in the room (module docstring).

    ``characters``: name -> :class:`~vrfighter.motion.characters.Character` (bodies are built on first
    use and kept); ``character``: the starting one; ``guard``: the guard pose clip
    (:func:`vrfighter.motion.retrieval.guard_pose`); ``root``: the starting root pose in the room.
    """

    def __init__(self, characters: Mapping[str, Character], character: str, guard, root: RootPose):
        self.characters = dict(characters)
        self._bodies: dict[str, Body] = {}
        self.character = character
        self.adapter = Adapter(self.characters[character], guard, body=self.body(character))
        self.base = base_for(root, *self.adapter.root_frame())
        self.strike_id: int | None = None    # the behaviour's strike number being played
        self._rows: dict = {}                # clip index -> a PreparedClip (its rows, any character)
        self._prepared: dict = {}            # (clip index, character) -> PreparedClip
        self._hits_seen = 0

    def body(self, name: str) -> Body:
        """The adaptation body of character ``name`` (built once: a few ms)."""
        if name not in self._bodies:
            self._bodies[name] = Body(self.characters[name])
        return self._bodies[name]

    # ---------------------------------------------------------------- state
    def root(self) -> RootPose:
        """The fighter's actual root in the room (``base ∘ A``)."""
        return compose(self.base, *self.adapter.root_frame())

    def played_out(self, strike_id: int) -> bool:
        """Strike ``strike_id`` is the one playing and it has played out (its blend to guard began)."""
        return self.strike_id == strike_id and self.adapter.strike_state is None

    def snapshot(self) -> Snapshot:
        """The current pose, root frame and placement, for a search (cheap: one row)."""
        return Snapshot(self.adapter.current_pose(), self.adapter.root_frame(), self.base)

    # ---------------------------------------------------------------- commands
    def place(self, root: RootPose) -> None:
        """Move the stage so that the fighter's root is ``root`` (while standing or stepping)."""
        self.base = base_for(root, *self.adapter.root_frame())

    def prepare(self, selection, db, character: str):
        """The clip of ``selection`` made ready for ``character`` (:meth:`Adapter.prepare`, kept:
        a clip's rows once, its contacts once per character). Safe from the search and warm-up
        threads: it only adds to the cache."""
        return self.prepared(db, selection.clip_index, character)

    def prepared(self, db, index: int, character: str):
        key = (index, character)
        hit = self._prepared.get(key)
        if hit is None:
            any_char = self._rows.get(index)
            hit = self.adapter.prepare(db.clips[index], self.body(character), any_char)
            self._rows.setdefault(index, hit)
            self._prepared[key] = hit
        return hit

    def warm(self, db, characters, stop=None, pause=None) -> int:
        """Prepare every clip of ``db`` for each of ``characters`` (names, in that order) ahead of
        the strikes; ``stop`` (an Event) ends it early; while ``pause()`` is true (a search is
        running) it waits. Returns how many were made."""
        import time
        made = 0
        for name in characters:
            for index in range(len(db.clips)):
                while pause is not None and pause() and not (stop is not None and stop.is_set()):
                    time.sleep(0.002)
                if stop is not None and stop.is_set():
                    return made
                if (index, name) not in self._prepared:
                    self.prepared(db, index, name)
                    made += 1
                time.sleep(0)       # let the frame loop in between two clips
        return made

    def begin(self, strike_id: int, selection, db, snapshot: Snapshot, mode: str, prepared=None) -> None:
        """Start the strike ``selection`` chose from ``snapshot`` (``mode``: fixed or follow;
        ``prepared``: :meth:`prepare`'s result, if the search thread made it)."""
        # the stage may have been moved since the snapshot: express its root frame in today's stage
        root_frame = snapshot.root_frame
        if snapshot.base != self.base:
            r = compose(snapshot.base, *root_frame)
            o = self.base.to_root(r.position)
            yaw = wrap_angle(r.yaw - self.base.yaw)
            root_frame = ((o[0], o[2]), (math.sin(yaw), math.cos(yaw)))
        self.adapter.strike_selection(selection, db, mode=mode, root_frame=root_frame, prepared=prepared)
        self.strike_id = strike_id

    def aim(self, target_room) -> None:
        """Follow mode: the target moved to ``target_room`` (ignored in fixed mode or after the hit)."""
        self.adapter.set_target(self.base.to_root(target_room))

    def switch(self, name: str, duration: float | None = None) -> None:
        """Morph to character ``name`` (at once visible, lengths over ``duration`` s)."""
        if name != self.character:
            self.character = name
            self.adapter.switch_character(self.characters[name], duration, body=self.body(name))

    # ---------------------------------------------------------------- the frame
    def step(self, dt: float) -> AnimFrame:
        """Advance ``dt`` seconds; the body in the room."""
        pose = self.adapter.step(dt)
        base = self.base
        positions = to_room_array(base, pose.array())
        hit = None
        hits = self.adapter.hits
        if len(hits) > self._hits_seen:
            h: HitEvent = hits[-1]
            self._hits_seen = len(hits)
            hit = Hit(h.time, base.to_room(h.target), base.to_room(h.effector), float(h.error), bool(h.reached),
                      tuple(h.groups))
        effector = None if pose.effector is None else base.to_room(pose.effector)
        target = None if pose.target is None else base.to_room(pose.target)
        return AnimFrame(positions, np.asarray(pose.body.layout.skeleton.parents), effector, target,
                         self.root(), hit, self.adapter.strike_state is not None)


__all__ = ["compose", "base_for", "to_room_array", "Snapshot", "Hit", "AnimFrame", "Animator"]
