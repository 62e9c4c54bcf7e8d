"""The fighter's behaviour: a pure state machine fed with times, head states and commands.

Per frame, :meth:`Fighter.update` takes the time ``t`` (seconds), the head (anything with
``status`` -- ``tracked`` / ``coasting`` / ``lost``, :class:`vrfighter.rig.head.HeadStatus` or text -- and
``target``, room frame, metres; ``None`` counts as lost), the supervisor's commands
(:class:`vrfighter.runtime.app.commands.BusCommand`) and whether the current strike's clip has played out; it
returns a :class:`FighterOutput`: the state, the fighter's root pose (floor position and yaw),
the strike requests started this frame and the events for the session log. No clock, no
threads, no I/O: the same inputs give the same outputs.

States (:class:`FighterState`)::

    guard ──(head out of the distance band)──► step_forward / step_back ──(back in band)──► guard
    guard ──(facing off by > turn_start_rad)──► turn ──(within turn_stop_rad)──► guard
    guard/step/turn ──(strike command)──► strike ──(clip done or strike_timeout_s)──► recover
    recover ──(recover_s)──► guard, or straight into the queued strike
    any but strike/recover ──(head lost)──► hold ──(head tracked again)──► guard
    any but strike/recover ──(toggle_pause)──► paused ──(toggle_pause)──► guard

- **Reach.** A character's strike reach for a kind is the bone path length from the pelvis to
  the kind's hit point (:data:`vrfighter.motion.strikes.HIT_POINT`: wrist for punches, ankle for kicks;
  :attr:`vrfighter.motion.morphology.Morphology.chain_lengths` of the character's skeleton). The head at
  height ``h`` is within reach of kind ``k`` at horizontal distances ``d`` with
  ``sqrt(d^2 + (h - pelvis_height)^2) <= reach_fraction * chain_k``, and not closer than
  ``near_fraction`` of that farthest distance (nor ``min_distance_m``). The fighter steps to keep
  the head in the band all four kinds share; when the head is too high for the kicks, the band
  the two punches share; when even the punches cannot reach, as close as ``min_distance_m``. The
  rig file's ``fighter.distance_band_m`` narrows that band when the two overlap (else reach wins).
- **Strikes.** A strike command starts a strike in the same frame (a :class:`StrikeRequest`:
  limb, kind and the head target in the fighter's root frame: origin on the floor under the
  pelvis, Y up, Z the facing direction, X the fighter's left). One strike at a time: a strike
  command during a strike or its recovery waits in a single slot (a newer one replaces it, and the
  replaced command is reported); it is refused while paused or while tracking is lost. In
  *follow* mode (the default) the fighter turns and steps towards the user and the active
  strike's target follows the head each frame; in *fixed* mode (``toggle_follow``) the fighter
  stays where it is and the target stays where the head was at the command (a dodge misses).
  The root does not move during a strike or its recovery (the clip's own motion is adaptation's).
  In follow mode a strike commanded while the head is out of the kind's reach waits (at most
  ``approach_s``) for the step in, then starts; the command's ack says ``approach``.
- **Characters** switch at once on ``next_character`` / ``previous_character`` (wrapping),
  ``select_character N`` (1-based, library order) or ``character NAME``, also mid-strike (the
  strike goes on with the new body; the event says ``mid_strike``).
- **Tracking.** Lost (status ``lost``) -> ``hold``: the fighter stands guard where it is; an
  active strike plays out with its last target. Tracked or coasting again -> resume.
  ``tracking_lost`` / ``tracking_reacquired`` events mark the changes (the first acquisition is
  a ``tracking_reacquired`` with ``first: true``).
- ``reset_position`` puts the root back at its start (after the current strike, if any);
  ``mark`` and ``quit`` are acknowledged (logged) and left to the runtime.
"""

from __future__ import annotations

import enum
import math
import os
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

from vrfighter.motion.strikes import HIT_POINT, KIND_LIMB, KINDS, PUNCHES

from .commands import STRIKES, BusCommand

Vec3 = tuple[float, float, float]


class FighterState(str, enum.Enum):
    GUARD = "guard"
    STEP_FORWARD = "step_forward"
    STEP_BACK = "step_back"
    TURN = "turn"
    STRIKE = "strike"
    RECOVER = "recover"
    HOLD = "hold"
    PAUSED = "paused"


# ---------------------------------------------------------------------------------------------
# reach

@dataclass(frozen=True)
class Reach:
    """What the behaviour needs of a character's body: ``chains`` maps each strike kind to the
    pelvis-to-hit-point bone path length (m); ``pelvis_height`` the standing pelvis height (m)."""

    character: str
    pelvis_height: float
    height_m: float
    chains: Mapping[str, float]


def reach_of(character) -> Reach:
    """The :class:`Reach` of a :class:`vrfighter.motion.characters.Character` (builds and measures its
    skeleton: a few milliseconds, do it once per character)."""
    from vrfighter.motion.bodymap import find_body_map
    from vrfighter.motion.characters import build_skeleton
    from vrfighter.motion.morphology import measure
    skeleton = build_skeleton(character)
    morphology = measure(skeleton, find_body_map(skeleton))
    chains = {kind: float(morphology.chain_lengths[HIT_POINT[kind]]) for kind in KINDS}
    return Reach(character.name, float(character.pelvis_height), float(character.height_m), chains)


@dataclass(frozen=True)
class FighterParams:
    """Tunables (metres, seconds, radians). ``distance_band_m``: the rig file's band, or None."""

    reach_fraction: float = 0.9
    near_fraction: float = 0.5
    min_distance_m: float = 0.45
    distance_band_m: tuple[float, float] | None = None
    step_speed_mps: float = 0.8
    hysteresis_m: float = 0.05
    turn_rate_rps: float = 3.0
    turn_start_rad: float = 0.15
    turn_stop_rad: float = 0.03
    strike_timeout_s: float = 2.5
    recover_s: float = 0.4
    approach_s: float = 1.5           # follow mode: a strike out of reach waits this long for the step in
    max_dt_s: float = 0.1
    max_root_z_m: float | None = None   # keep the root at room z <= this (e.g. behind a screen)

    @classmethod
    def from_rig(cls, rig, **overrides) -> "FighterParams":
        """Params with the rig file's ``fighter.distance_band_m``."""
        return cls(distance_band_m=tuple(rig.fighter.distance_band_m), **overrides)


def limb_band(reach: Reach, kind: str, head_height: float, params: FighterParams = FighterParams()
              ) -> tuple[float, float] | None:
    """Horizontal distances ``(near, far)`` from which kind ``kind`` reaches a head target at
    ``head_height``; ``None`` when it cannot at any distance."""
    r = params.reach_fraction * reach.chains[kind]
    dy = head_height - reach.pelvis_height
    if abs(dy) >= r:
        return None
    far = math.sqrt(r * r - dy * dy)
    near = max(params.min_distance_m, params.near_fraction * far)
    return (near, far) if near < far else None


def _intersect(bands: Iterable[tuple[float, float] | None]) -> tuple[float, float] | None:
    bands = list(bands)
    if not bands or any(b is None for b in bands):
        return None
    near = max(b[0] for b in bands)
    far = min(b[1] for b in bands)
    return (near, far) if near < far else None


def guard_band(reach: Reach, head_height: float, params: FighterParams = FighterParams()) -> tuple[float, float]:
    """The horizontal distance band the fighter keeps to the head (module docstring)."""
    band = (_intersect(limb_band(reach, k, head_height, params) for k in KINDS)
            or _intersect(limb_band(reach, k, head_height, params) for k in PUNCHES))
    if band is None:
        d = params.min_distance_m
        return (d, d + 2.0 * params.hysteresis_m)
    if params.distance_band_m is not None:
        narrowed = _intersect([band, tuple(params.distance_band_m)])
        if narrowed is not None and narrowed[1] - narrowed[0] >= 2.0 * params.hysteresis_m:
            band = narrowed
    return band


# ---------------------------------------------------------------------------------------------
# poses, requests, outputs

def wrap_angle(a: float) -> float:
    """``a`` in (-pi, pi]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


@dataclass(frozen=True)
class RootPose:
    """The fighter's root in the room: ``position`` on the floor (y = 0), ``yaw`` about +Y,
    0 facing +Z (towards the user in the room frame). ``p_room = R_y(yaw) p_root + position``."""

    position: Vec3
    yaw: float

    @property
    def facing(self) -> Vec3:
        return (math.sin(self.yaw), 0.0, math.cos(self.yaw))

    def to_root(self, p_room: Sequence[float]) -> Vec3:
        """A room point in the fighter's root frame (X left, Y up, Z facing)."""
        dx, dy, dz = (float(p_room[0]) - self.position[0], float(p_room[1]) - self.position[1],
                      float(p_room[2]) - self.position[2])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (c * dx - s * dz, dy, s * dx + c * dz)

    def to_room(self, p_root: Sequence[float]) -> Vec3:
        x, y, z = (float(v) for v in p_root)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (c * x + s * z + self.position[0], y + self.position[1], -s * x + c * z + self.position[2])


@dataclass(frozen=True)
class StrikeRequest:
    """A strike for retrieval: ``limb`` (``left_hand`` ...), ``kind`` (``left_punch`` ...), ``target``
    in the root frame at the command (m) and in the room (``target_room``), the root pose it is
    relative to, the character, the command that asked for it; ``in_reach``: the horizontal
    distance was in the limb's band (else retrieval will have to stretch or fall back)."""

    strike: int
    t: float
    limb: str
    kind: str
    target: Vec3
    target_room: Vec3
    root: RootPose
    character: str
    follow: bool
    in_reach: bool
    distance_m: float
    command: BusCommand | None = None

    def as_log(self) -> dict:
        r = lambda v: [round(float(x), 6) for x in v]  # noqa: E731
        out = {"strike": self.strike, "limb": self.limb, "kind": self.kind, "target": r(self.target_room),
               "target_root": r(self.target), "root": r(self.root.position), "yaw": round(self.root.yaw, 6),
               "character": self.character, "follow": self.follow, "in_reach": self.in_reach,
               "distance_m": round(self.distance_m, 6)}
        if self.command is not None:
            out.update(source=self.command.source, where=self.command.where, command_t=round(self.command.t, 6))
        return out


@dataclass(frozen=True)
class FighterEvent:
    """An event for the session log: ``name`` (``command``, ``strike_start``, ``character``,
    ``tracking_lost``, ``tracking_reacquired``) and its fields."""

    name: str
    fields: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class FighterOutput:
    """One frame's result. ``strike``: the active strike (also during recovery) or None;
    ``target_root``/``target_room``: where it aims now (follows the head in follow mode);
    ``requests``: strikes started this frame; ``band``: the distance band kept; ``distance_m``:
    horizontal root-to-head distance (None without a head); ``queued``: the waiting strike kind."""

    t: float
    state: FighterState
    root: RootPose
    character: str
    requests: tuple[StrikeRequest, ...]
    events: tuple[FighterEvent, ...]
    strike: StrikeRequest | None
    target_root: Vec3 | None
    target_room: Vec3 | None
    band: tuple[float, float] | None
    distance_m: float | None
    follow: bool
    paused: bool
    tracking: bool
    queued: str | None


# ---------------------------------------------------------------------------------------------
# the machine

def _status_of(head) -> str:
    if head is None:
        return "lost"
    status = getattr(head, "status", "lost")
    return str(getattr(status, "value", status))


def _target_of(head) -> Vec3 | None:
    target = getattr(head, "target", None)
    if target is None:
        return None
    v = tuple(float(x) for x in target)
    return v if len(v) == 3 and all(math.isfinite(x) for x in v) else None


class Fighter:
    """The behaviour state machine (module docstring).

    ``reaches``: the characters in library order (:class:`Reach`, or
    :class:`vrfighter.motion.characters.Character`, measured here); ``character``: the starting one's name
    (default the first); ``start_position``: the root's room position (y is put on the floor);
    ``start_yaw``: radians (0 faces +Z, the user in the room frame).
    """

    def __init__(self, reaches: Sequence, character: str | None = None,
                 params: FighterParams | None = None, start_position: Sequence[float] = (0.0, 0.0, -1.0),
                 start_yaw: float = 0.0):
        self.reaches = [r if isinstance(r, Reach) else reach_of(r) for r in reaches]
        if not self.reaches:
            raise ValueError("the fighter needs at least one character")
        self.names = [r.character for r in self.reaches]
        if character is not None and character not in self.names:
            raise ValueError(f"unknown character {character!r}; known: {', '.join(self.names)}")
        self.index = self.names.index(character) if character is not None else 0
        self.params = params or FighterParams()
        self.start = RootPose((float(start_position[0]), 0.0, float(start_position[2])), float(start_yaw))
        self.root = self.start
        self.state = FighterState.HOLD
        self.follow = True
        self.paused = False
        self.tracking = False
        self._ever_tracked = False
        self._lost_at: float | None = None
        self._t: float | None = None
        self._stepping = 0          # +1 forward, -1 back, 0 standing
        self._turning = False
        self._strike: StrikeRequest | None = None
        self._strike_started = 0.0
        self._target_room: Vec3 | None = None
        self._recover_until = 0.0
        self._queued: BusCommand | None = None
        self._approach: tuple[BusCommand, float] | None = None   # a strike waiting for the step in
        self._reset_pending = False
        self._count = 0
        self._head: Vec3 | None = None

    @classmethod
    def from_library(cls, path: str | os.PathLike | None = None, character: str | None = None,
                     rig=None, **kwargs) -> "Fighter":
        """A fighter over a character library file (default the shipped one), with the rig file's
        start position, distance band and starting character when ``rig`` is given."""
        from vrfighter.calibration.library import CHARACTERS_FILE
        from vrfighter.motion.characters import load_characters
        characters = load_characters(path or CHARACTERS_FILE)
        if rig is not None:
            kwargs.setdefault("params", FighterParams.from_rig(rig))
            kwargs.setdefault("start_position", rig.fighter.start_position_m)
            character = character or rig.fighter.character
        return cls(list(characters.values()), character, **kwargs)

    # -- properties ------------------------------------------------------------------------
    @property
    def character(self) -> str:
        return self.names[self.index]

    @property
    def reach(self) -> Reach:
        return self.reaches[self.index]

    @property
    def striking(self) -> bool:
        return self.state in (FighterState.STRIKE, FighterState.RECOVER)

    def place(self, root: RootPose) -> None:
        """The body moved the root (a strike clip that stepped in): take ``root`` as the fighter's
        root pose (put on the floor). Standing, stepping and turning go on from there."""
        self.root = RootPose((float(root.position[0]), 0.0, float(root.position[2])), float(root.yaw))

    # -- the frame -------------------------------------------------------------------------
    def update(self, t: float, head=None, commands: Iterable[BusCommand] = (), strike_done: bool = False
               ) -> FighterOutput:
        """Advance to time ``t`` (module docstring). ``strike_done``: the active strike's clip
        has played out (adaptation says so); without it a strike ends after ``strike_timeout_s``."""
        p = self.params
        dt = 0.0 if self._t is None else min(max(t - self._t, 0.0), p.max_dt_s)
        self._t = t
        events: list[FighterEvent] = []
        requests: list[StrikeRequest] = []

        self._update_tracking(t, head, events)
        self._update_strike(t, strike_done, events, requests)
        for cmd in commands:
            self._command(t, cmd, events, requests)
        if self._strike is not None and self.follow and self.tracking and self._head is not None:
            self._target_room = self._head
        band = guard_band(self.reach, self._head[1], p) if self._head is not None else None
        if not self.striking:
            self._move(dt, band)
            self._release_approach(t, events, requests)
        distance = self._distance()
        target_root = None if self._target_room is None else self._strike.root.to_root(self._target_room)
        return FighterOutput(t, self.state, self.root, self.character, tuple(requests), tuple(events),
                             self._strike, target_root, self._target_room, band, distance, self.follow,
                             self.paused, self.tracking,
                             None if self._queued is None else self._queued.name)

    # -- pieces ----------------------------------------------------------------------------
    def _update_tracking(self, t: float, head, events: list[FighterEvent]) -> None:
        target = _target_of(head)
        tracking = _status_of(head) in ("tracked", "coasting") and target is not None
        if tracking:
            self._head = target
        if tracking and not self.tracking:
            first = not self._ever_tracked
            fields = {"first": first, "head_target": list(target)}
            if self._lost_at is not None:
                fields["lost_s"] = round(t - self._lost_at, 6)
            events.append(FighterEvent("tracking_reacquired", fields))
            self._ever_tracked = True
            self._lost_at = None
        elif not tracking and self.tracking:
            events.append(FighterEvent("tracking_lost", {"last_target": list(self._head) if self._head else None,
                                                         "state": self.state.value}))
            self._lost_at = t
        self.tracking = tracking

    def _update_strike(self, t: float, strike_done: bool, events, requests) -> None:
        p = self.params
        if self.state is FighterState.STRIKE:
            if strike_done or t - self._strike_started >= p.strike_timeout_s:
                self.state = FighterState.RECOVER
                self._recover_until = t + p.recover_s
        if self.state is FighterState.RECOVER and t >= self._recover_until:
            self._strike = None
            self._target_room = None
            self.state = FighterState.GUARD
            if self._reset_pending:
                self._reset()
            queued, self._queued = self._queued, None
            if queued is not None:
                reason = self._refusal()
                if reason is None:
                    self._start_strike(t, queued, events, requests)
                else:
                    events.append(self._ack(queued, False, f"queued strike dropped: {reason}"))

    def _refusal(self) -> str | None:
        if self.paused:
            return "paused"
        if not self.tracking or self._head is None:
            return "tracking lost"
        return None

    @staticmethod
    def _ack(cmd: BusCommand, accepted: bool, reason: str = "", **extra) -> FighterEvent:
        fields = {**cmd.as_log(), "accepted": accepted}
        if reason:
            fields["reason"] = reason
        fields.update(extra)
        return FighterEvent("command", fields)

    def _command(self, t: float, cmd: BusCommand, events, requests) -> None:
        name = cmd.name
        if name in STRIKES:
            reason = self._refusal()
            if reason is not None:
                events.append(self._ack(cmd, False, reason))
            elif not self.striking and self.follow and self.params.approach_s > 0 and not self._in_reach(name):
                # out of reach: step in first (the strike starts when in reach, or at the deadline)
                if self._approach is not None:
                    events.append(self._ack(self._approach[0], False, "waiting strike replaced by a newer one"))
                self._approach = (cmd, t + self.params.approach_s)
                events.append(self._ack(cmd, True, approach=True, distance_m=round(self._distance() or 0.0, 6)))
            elif self.striking:
                if self._queued is not None:
                    events.append(self._ack(self._queued, False, "queued strike replaced by a newer one"))
                self._queued = cmd
                events.append(self._ack(cmd, True, queued=True))
            else:
                events.append(self._ack(cmd, True))
                self._start_strike(t, cmd, events, requests)
            return
        if name in ("next_character", "previous_character", "select_character", "character"):
            index = self._character_index(cmd)
            if isinstance(index, str):
                events.append(self._ack(cmd, False, index))
                return
            events.append(self._ack(cmd, True))
            if index != self.index:
                previous = self.character
                self.index = index
                events.append(FighterEvent("character", {
                    "character": self.character, "previous": previous, "index": index + 1,
                    "mid_strike": self.striking, "source": cmd.source, "where": cmd.where}))
            return
        if name == "toggle_follow":
            self.follow = not self.follow
            events.append(self._ack(cmd, True, mode="follow" if self.follow else "fixed"))
        elif name == "toggle_pause":
            self.paused = not self.paused
            events.append(self._ack(cmd, True, paused=self.paused))
        elif name == "reset_position":
            if self.striking:
                self._reset_pending = True
                events.append(self._ack(cmd, True, deferred=True))
            else:
                self._reset()
                events.append(self._ack(cmd, True))
        else:   # mark, quit: the runtime's
            events.append(self._ack(cmd, True))

    def _character_index(self, cmd: BusCommand) -> int | str:
        n = len(self.names)
        if cmd.name == "next_character":
            return (self.index + 1) % n
        if cmd.name == "previous_character":
            return (self.index - 1) % n
        if cmd.name == "select_character":
            k = int(cmd.argument) if isinstance(cmd.argument, int) else -1
            return k - 1 if 1 <= k <= n else f"no character {cmd.argument} (the library has {n})"
        if cmd.argument in self.names:
            return self.names.index(cmd.argument)
        return f"unknown character {cmd.argument!r}; known: {', '.join(self.names)}"

    def _in_reach(self, kind: str) -> bool:
        """The head is within the distance band of strike ``kind`` (see :func:`limb_band`)."""
        if self._head is None:
            return False
        band = limb_band(self.reach, kind, self._head[1], self.params)
        distance = self._distance() or 0.0
        return band is not None and band[0] - 1e-9 <= distance <= band[1] + 1e-9

    def _release_approach(self, t: float, events, requests) -> None:
        """Start the strike waiting for the step in once in reach (or at its deadline)."""
        if self._approach is None or self.striking:
            return
        cmd, deadline = self._approach
        reason = self._refusal()
        if reason is not None:
            self._approach = None
            events.append(self._ack(cmd, False, f"waiting strike dropped: {reason}"))
        elif self._in_reach(cmd.name) or t >= deadline or self.state is not FighterState.STEP_FORWARD:
            self._approach = None
            self._start_strike(t, cmd, events, requests)

    def _start_strike(self, t: float, cmd: BusCommand, events, requests) -> None:
        kind = cmd.name
        head = self._head
        distance = self._distance() or 0.0
        band = limb_band(self.reach, kind, head[1], self.params)
        in_reach = band is not None and band[0] - 1e-9 <= distance <= band[1] + 1e-9
        self._count += 1
        request = StrikeRequest(self._count, t, KIND_LIMB[kind], kind, self.root.to_root(head), head, self.root,
                                self.character, self.follow, in_reach, distance, cmd)
        self._strike = request
        self._strike_started = t
        self._target_room = head
        self.state = FighterState.STRIKE
        self._stepping = 0
        self._turning = False
        requests.append(request)
        events.append(FighterEvent("strike_start", request.as_log()))

    def _reset(self) -> None:
        self.root = self.start
        self._reset_pending = False
        self._stepping = 0

    def _distance(self) -> float | None:
        if self._head is None:
            return None
        return math.hypot(self._head[0] - self.root.position[0], self._head[2] - self.root.position[2])

    def _move(self, dt: float, band: tuple[float, float] | None) -> None:
        p = self.params
        if self.paused:
            self.state = FighterState.PAUSED
            return
        if not self.tracking or self._head is None or band is None:
            self.state = FighterState.HOLD
            self._stepping = 0
            return
        if not self.follow:
            self.state = FighterState.GUARD
            self._stepping = 0
            self._turning = False
            return
        x, _, z = self.root.position
        dx, dz = self._head[0] - x, self._head[2] - z
        d = math.hypot(dx, dz)
        yaw = self.root.yaw
        # turn to face the head (rate-limited, with hysteresis)
        if d > 1e-6:
            error = wrap_angle(math.atan2(dx, dz) - yaw)
            if not self._turning and abs(error) > p.turn_start_rad:
                self._turning = True
            if self._turning:
                turn = max(-p.turn_rate_rps * dt, min(p.turn_rate_rps * dt, error))
                yaw = wrap_angle(yaw + turn)
                if abs(error - turn) <= p.turn_stop_rad:
                    self._turning = False
        # step to keep the head in the band (with hysteresis)
        near, far = band
        h = min(p.hysteresis_m, (far - near) / 4.0)
        if self._stepping == 0:
            if d > far:
                self._stepping = 1
            elif d < near:
                self._stepping = -1
        if self._stepping and d > 1e-6:
            goal = far - h if self._stepping > 0 else near + h
            move = min(p.step_speed_mps * dt, abs(d - goal))
            sign = 1.0 if d > goal else -1.0
            x += sign * move * dx / d
            z += sign * move * dz / d
            if abs(d - goal) - move <= 1e-9:
                self._stepping = 0
            if p.max_root_z_m is not None and z > p.max_root_z_m:
                z = p.max_root_z_m      # the stage ends here: stand at its edge
                self._stepping = 0
        self.root = RootPose((x, 0.0, z), yaw)
        if self._stepping > 0:
            self.state = FighterState.STEP_FORWARD
        elif self._stepping < 0:
            self.state = FighterState.STEP_BACK
        elif self._turning:
            self.state = FighterState.TURN
        else:
            self.state = FighterState.GUARD


__all__ = ["KIND_LIMB", "FighterState", "Reach", "reach_of", "FighterParams", "limb_band", "guard_band",
           "wrap_angle", "RootPose", "StrikeRequest", "FighterEvent", "FighterOutput", "Fighter"]
