"""Strike segmentation: find punches and kicks in a long take, automatically.

Public API (stable; the database builds on it):

- :func:`detect_strikes` ``(motion, take, *, positions=None, rotations=None, body_map=None,
  params=None, kinds=KINDS) -> list[Strike]``: every strike of one take, sorted by hit frame,
  as :class:`vrfighter.motion.strikes.Strike` with ``source="auto"`` and ``score`` in [0, 1]. ``take`` is
  copied into each Strike (the take's path relative to the data directory). ``positions`` and
  ``rotations`` (``(F, J, 3)`` metres and ``(F, J, 3, 3)``, from
  :func:`vrfighter.motion.fk.forward_kinematics`) may be passed when the caller has them already.
- :func:`take_signals` ``(motion, *, positions=None, rotations=None, body_map=None,
  floor_percentile=2.0) -> TakeSignals``: the per-frame signals the detector reads (limb
  extensions, directions, speeds, heights, facing, support), for reports and tests.
- :class:`DetectorParams`: the detector's thresholds (frozen dataclass; the defaults are the ones
  tested on ``../shared/mocap``).
- :data:`SEGMENTATION_VERSION`: an int bumped whenever the detector's output may change, for
  cache keys.

The detector
------------
A strike is a **thrust of one limb to full extension**. For each limb (arm: shoulder -> wrist;
leg: hip -> ankle) the *extension* is ``e(t) = |end - root| / limb length`` (1 = straight limb,
from the skeleton's bone lengths, so the same thresholds serve every body size):

1. **Candidates**: the local maxima of ``e`` at or above ``punch_extension`` /
   ``kick_extension`` (a maximum on the first or last frame counts too).
2. **Full extension**: a limb that locks out and holds (a lunge punch held for a second) creeps
   up by millimetres over the hold, so full extension is reached at the *onset* of the plateau:
   the first frame of the contiguous run before the maximum where ``e >= e_max - plateau``.
3. **Thrust**: from the onset, the extension must have risen by at least ``punch_rise`` /
   ``kick_rise`` within ``rise_window`` seconds before (from a guard or chamber), with a peak
   speed of the end point relative to the root of at least ``punch_speed`` / ``kick_speed``
   limb lengths per second. Slow reaches, held poses and straight arms swung or hanging are
   not strikes.
4. **Hit frame** = maximum extension with the speed near zero: the first frame from the onset
   to the maximum where the end point's world speed is at most ``hit_speed`` times the thrust's
   peak world speed (else the slowest frame of that span). At 120 fps this is a few frames
   after the onset; a lunge punch's fist still travels with the body when the arm locks.
5. **Gates per kind**, which must hold on every frame from the onset to the hit:

   - *punch*: the arm direction ``u`` (shoulder -> wrist, unit) is roughly horizontal:
     ``punch_min_up <= u_y <= punch_max_up`` (the fist at chest to head height, no lower than
     about 24 degrees below the shoulder: a downward block such as gedan-barai ends with the
     fist by the thigh, ``u_y`` about -0.7, a knife-hand block ends low and bent, a hammer-fist
     or a sweep reaches full extension on its way down or up), and **in front**: ``u`` along
     the facing direction is at least ``punch_front``. The facing direction is where the
     *head* looks (horizontal), so a performer standing side-on who jabs along the shoulder
     line (Bandai's left punches) still punches "to the front", while arms swung backwards or
     out to the side do not. A punch whose hit falls inside a detected kick (from ``start`` to
     ``stop``) is an arm swing of that kick and is dropped.
   - *kick*: the ankle is raised, ``(ankle_y - floor) / leg >= kick_height``, and the other foot
     supports: its ankle at most ``support_height`` leg lengths above the floor.
   - *both*: the performer stands: pelvis height above the floor at least ``standing_pelvis``
     times its standing height, the torso (pelvis -> neck base) within 60 degrees of vertical
     (``upright``: side kicks lean the torso away), and the pelvis not falling faster than
     ``max_drop_speed`` leg lengths per second (a strike may drop into a deep stance).
   - *a punch* must be recovered inside the take (the extension falls back by half of the rise
     before the last frame): a thrust held to the end of the take is no complete clip.
6. **Bounds**: the thrust starts from the *guard* (or chamber): the least extension within
   ``rise_window`` before full extension, not reaching back past an earlier extension of the
   same limb. ``start`` walks back from the guard to the last frame where the end point rested
   relative to the root (speed at most ``rest_speed`` times the thrust's peak; for a kick also
   the foot down): the guard or neutral pose before the strike; at most ``max_before`` seconds
   before the hit and never back into the previous thrust of that limb; then ``lead_in``
   seconds more are kept. ``stop`` walks forward from the hit through the retraction
   (extension back down by half of the rise) to the first frame at rest again (for a kick with
   the foot down), at most ``max_after`` seconds after the hit, and for a punch no later than
   the start of the same arm's next thrust (a double jab); plus ``lead_out``; ``stop`` is
   exclusive. Clips of different strikes may share frames, and a strike held to the end of the
   take stops there.
7. **No duplicates**: two candidates of the same limb whose hits are closer than
   ``min_separation`` seconds are one strike (the better scored one is kept).

``score`` is the mean over the tests of how far each measured value clears its threshold,
normalised and clipped to [0, 1] (0.5 = every test passed by a narrow margin), a ranking hint
for a person checking the result, not a probability.

Floor: a low percentile of the lowest foot point of the take (the take's floor). Everything is
vectorised over frames; only the few candidate peaks are looped over.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vrfighter.geom.vec3 import normalize

from .bodymap import BodyMap, find_body_map
from .fk import forward_kinematics
from .mirep import anatomical_frame, rest_reference
from .model import Motion
from .morphology import Morphology, measure
from .strikes import KINDS, Strike

SEGMENTATION_VERSION = 1

UP = np.array([0.0, 1.0, 0.0])

# kind -> limb index in the TakeSignals arrays (left arm, right arm, left leg, right leg)
_LIMBS = {"left_punch": 0, "right_punch": 1, "left_kick": 2, "right_kick": 3}


@dataclass(frozen=True)
class DetectorParams:
    """Thresholds of the strike detector (see the module docstring). Lengths are in limb (arm or
    leg) lengths, times in seconds, speeds in limb lengths per second."""

    punch_extension: float = 0.85
    punch_rise: float = 0.25
    punch_speed: float = 4.0
    punch_min_up: float = -0.4
    punch_max_up: float = 0.8
    punch_front: float = 0.3
    kick_extension: float = 0.8
    kick_rise: float = 0.25
    kick_speed: float = 3.0
    kick_height: float = 0.45
    support_height: float = 0.3
    standing_pelvis: float = 0.6
    upright: float = 0.5
    max_drop_speed: float = 2.0
    plateau: float = 0.015
    hit_speed: float = 0.25
    rise_window: float = 0.6
    rest_speed: float = 0.1
    max_before: float = 1.0
    max_after: float = 1.2
    lead_in: float = 0.1
    lead_out: float = 0.1
    min_separation: float = 0.3
    floor_percentile: float = 2.0


@dataclass
class TakeSignals:
    """Per-frame signals of one take (``F`` frames; limbs in the order left arm, right arm, left
    leg, right leg):

    - ``extension`` (F, 4): ``|end - root| / limb length``;
    - ``direction`` (F, 4, 3): unit vector root -> end, world;
    - ``end_speed`` (F, 4): speed of the end point relative to the root, limb lengths per second;
    - ``end_world_speed`` (F, 4): speed of the end point in the world, limb lengths per second;
    - ``end_height`` (F, 4): end point above the floor, in limb lengths;
    - ``facing`` (F, 3): horizontal unit vector where the head looks;
    - ``pelvis_height`` (F,): pelvis above the floor / standing pelvis height;
    - ``pelvis_vspeed`` (F,): vertical pelvis speed, leg lengths per second;
    - ``upright`` (F,): vertical component of the unit pelvis -> neck-base vector;
    - ``floor`` (m), ``fps``, ``limb_length`` (4,) metres, ``morphology``.
    """

    extension: np.ndarray
    direction: np.ndarray
    end_speed: np.ndarray
    end_world_speed: np.ndarray
    end_height: np.ndarray
    facing: np.ndarray
    pelvis_height: np.ndarray
    pelvis_vspeed: np.ndarray
    upright: np.ndarray
    floor: float
    fps: float
    limb_length: np.ndarray
    morphology: Morphology = field(repr=False)

    @property
    def n_frames(self) -> int:
        return int(self.extension.shape[0])


# ----------------------------------------------------------------------------- signals

def _speed(x: np.ndarray, fps: float) -> np.ndarray:
    """Speed ``|dx/dt|`` of a trajectory ``(F, ..., 3)`` (central differences)."""
    if x.shape[0] < 2:
        return np.zeros(x.shape[:-1])
    return np.linalg.norm(np.gradient(x, axis=0), axis=-1) * fps


def _head_alignment(motion: Motion, bm: BodyMap, positions: np.ndarray,
                    rotations: np.ndarray) -> np.ndarray:
    """``A`` such that ``R_head @ A`` is the head's anatomical frame (X left, Y up, Z forward):
    at a standing reference pose (the rest pose when upright, else the most upright frame) the
    head looks where the chest faces."""
    rest_p, rest_r = rest_reference(motion.skeleton)

    def uprightness(p):
        torso = normalize(p[..., bm["neck_base"], :] - p[..., bm["pelvis"], :], 1e-9)
        legs = normalize(p[..., bm["left_hip"], :] - p[..., bm["left_ankle"], :]
                     + p[..., bm["right_hip"], :] - p[..., bm["right_ankle"], :], 1e-9)
        return torso[..., 1] + legs[..., 1]

    if uprightness(rest_p) > 1.8 or positions.shape[0] == 0:
        ref_p, ref_r = rest_p, rest_r
    else:
        best = int(np.argmax(uprightness(positions)))
        ref_p, ref_r = positions[best], rotations[best]
    chest = anatomical_frame(ref_p[bm["left_shoulder"]] - ref_p[bm["right_shoulder"]])
    return ref_r[bm["head"]].T @ chest


def take_signals(motion: Motion, *, positions: np.ndarray | None = None,
                 rotations: np.ndarray | None = None, body_map: BodyMap | None = None,
                 floor_percentile: float = 2.0) -> TakeSignals:
    """The per-frame signals of :class:`TakeSignals` for ``motion`` (forward kinematics is run
    when ``positions`` or ``rotations`` is not given)."""
    bm = body_map or find_body_map(motion.skeleton)
    if positions is None or rotations is None:
        positions, rotations = forward_kinematics(motion)
    fps = float(motion.fps)
    morph = measure(motion.skeleton, bm)
    p = positions
    roots = np.stack([p[:, bm[f"{s}_{j}"]] for j, s in
                      (("shoulder", "left"), ("shoulder", "right"), ("hip", "left"), ("hip", "right"))], axis=1)
    ends = np.stack([p[:, bm[f"{s}_{j}"]] for j, s in
                     (("wrist", "left"), ("wrist", "right"), ("ankle", "left"), ("ankle", "right"))], axis=1)
    length = np.array([morph.left_arm, morph.right_arm, morph.left_leg, morph.right_leg])
    vec = ends - roots
    extension = np.linalg.norm(vec, axis=-1) / length
    direction = normalize(vec, 1e-9)
    end_speed = _speed(vec, fps) / length
    end_world_speed = _speed(ends, fps) / length

    feet = [bm[f"{s}_{j}"] for s in ("left", "right") for j in ("ankle", "toe")]
    lowest = p[:, feet, 1].min(axis=1) if p.shape[0] else np.zeros(0)
    floor = float(np.percentile(lowest, floor_percentile)) if p.shape[0] else 0.0
    end_height = (ends[..., 1] - floor) / length

    a_head = _head_alignment(motion, bm, p, rotations)
    look = (rotations[:, bm["head"]] @ a_head)[:, :, 2]
    look = look - look[:, 1:2] * UP
    facing = normalize(look, 1e-9)

    standing = morph.hip_drop + morph.leg + morph.ankle_height
    pelvis_y = p[:, bm["pelvis"], 1] - floor
    pelvis_height = pelvis_y / standing
    pelvis_vspeed = (np.gradient(pelvis_y) * fps / morph.leg) if p.shape[0] > 1 else np.zeros(p.shape[0])
    upright = normalize(p[:, bm["neck_base"]] - p[:, bm["pelvis"]], 1e-9)[:, 1]
    return TakeSignals(extension, direction, end_speed, end_world_speed, end_height, facing, pelvis_height,
                       pelvis_vspeed, upright, floor, fps, length, morph)


# ----------------------------------------------------------------------------- detection

def _margin(value: float, threshold: float, span: float) -> float:
    """How far ``value`` clears ``threshold`` (upwards), as 0.5 at the threshold .. 1 at
    ``threshold + span``."""
    return float(np.clip(0.5 + 0.5 * (value - threshold) / span, 0.0, 1.0))


@dataclass
class _Candidate:
    kind: str
    hit: int
    start: int
    stop: int
    score: float


def _plateau_onset(e: np.ndarray, peak: int, tol: float) -> int:
    """First frame of the contiguous run ending at ``peak`` where ``e >= e[peak] - tol`` (however
    long the hold: a straight limb that never bent fails the rise test at that onset)."""
    below = np.flatnonzero(e[:peak + 1] < e[peak] - tol)
    return int(below[-1] + 1) if below.size else 0


def _walk_back(moving: np.ndarray, hit: int, limit: int) -> int:
    """The last frame at or before ``hit`` (not before ``limit``) where ``moving`` is False, searching
    backwards from the hit; ``limit`` when the limb never rests."""
    still = np.flatnonzero(~moving[limit:hit + 1])
    return int(limit + still[-1]) if still.size else limit


def _walk_forward(moving: np.ndarray, frm: int, limit: int) -> int:
    """The first frame at or after ``frm`` (before ``limit``) where ``moving`` is False; ``limit - 1``
    when none."""
    if frm >= limit:
        return limit - 1
    still = np.flatnonzero(~moving[frm:limit])
    return int(frm + still[0]) if still.size else limit - 1


def _guard(e: np.ndarray, onset: int, window: int, bump: float) -> int:
    """The frame of least extension before ``onset`` (the guard or chamber the thrust starts
    from), at most ``window`` frames back and not beyond an earlier extension more than ``bump``
    above the running minimum (the previous strike of a combination)."""
    back = e[max(0, onset - window):onset + 1][::-1]
    again = np.flatnonzero(back > np.minimum.accumulate(back) + bump)
    if again.size:
        back = back[:int(again[0])]
    return onset - int(np.argmin(back))


def _clip_bounds(e: np.ndarray, moving: np.ndarray, base: int, hit: int, rise: float,
                 before: int, after: int, cut_at_next: bool) -> tuple[int, int]:
    """``(start, stop)`` of a strike whose thrust rose from ``base`` to ``hit`` (see the module
    docstring, "Bounds"); ``moving`` marks the frames where the limb is not at rest."""
    n = len(e)
    back = max(0, hit - before)
    # not back into the previous thrust of this limb: after the last frame before the guard
    # where the extension was half a rise above it
    previous = np.flatnonzero(e[back:base + 1] > e[base] + 0.5 * rise)
    if previous.size:
        back += int(previous[-1]) + 1
    start = _walk_back(moving, base, back)
    limit = min(n, hit + after)
    retracted = np.flatnonzero(e[hit:limit] < e[hit] - 0.5 * rise)
    frm = hit + int(retracted[0]) if retracted.size else limit - 1
    if cut_at_next and frm < limit - 1:
        # a combination: the recovery ends where the limb starts its next thrust
        seg = e[frm:limit]
        again = np.flatnonzero(seg > np.minimum.accumulate(seg) + 0.5 * rise)
        if again.size:
            limit = frm + int(np.argmin(seg[:int(again[0])])) + 1
    stop = _walk_forward(moving, frm, limit) + 1
    return start, stop


def _limb_candidates(sig: TakeSignals, kind: str, prm: DetectorParams) -> list[_Candidate]:
    limb = _LIMBS[kind]
    fps = sig.fps
    n = sig.n_frames
    punch = kind.endswith("punch")
    e = sig.extension[:, limb]
    speed = sig.end_speed[:, limb]
    world = sig.end_world_speed[:, limb]
    onsets: set[int] = set()
    e_min = prm.punch_extension if punch else prm.kick_extension
    rise_min = prm.punch_rise if punch else prm.kick_rise
    speed_min = prm.punch_speed if punch else prm.kick_speed
    window = max(1, int(round(prm.rise_window * fps)))
    before = max(1, int(round(prm.max_before * fps)))
    after = max(1, int(round(prm.max_after * fps)))
    lead_in = int(round(prm.lead_in * fps))
    lead_out = int(round(prm.lead_out * fps))

    # per-frame gates, vectorised
    stands = ((sig.pelvis_height >= prm.standing_pelvis) & (sig.upright >= prm.upright)
              & (sig.pelvis_vspeed >= -prm.max_drop_speed))
    if punch:
        u = sig.direction[:, limb]
        front = np.einsum("fi,fi->f", u, sig.facing)
        gate = stands & (u[:, 1] >= prm.punch_min_up) & (u[:, 1] <= prm.punch_max_up) & (front >= prm.punch_front)
    else:
        other = 3 if limb == 2 else 2
        height = sig.end_height[:, limb]
        support = sig.end_height[:, other]
        gate = stands & (height >= prm.kick_height) & (support <= prm.support_height)

    from scipy.signal import find_peaks  # here: loading a cached database needs no scipy.signal (~0.5 s)

    peaks, _ = find_peaks(np.concatenate([[-np.inf], e, [-np.inf]]), height=e_min)
    peaks = peaks - 1
    out: list[_Candidate] = []
    for peak in peaks:
        onset = _plateau_onset(e, int(peak), prm.plateau)
        if onset in onsets:
            continue  # one more creeping maximum of a hold already looked at
        onsets.add(onset)
        base = _guard(e, onset, window, 0.5 * rise_min)
        rise = float(e[onset] - e[base])
        peak_speed = float(speed[base:onset + 1].max())
        if rise < rise_min or peak_speed < speed_min:
            continue
        # the end point comes to (near) rest: first frame of the hold slower than hit_speed x the
        # thrust's peak world speed, else the slowest frame of the hold
        hold = world[onset:int(peak) + 1]
        slow = np.flatnonzero(hold <= prm.hit_speed * float(world[base:onset + 1].max()))
        hit = onset + int(slow[0] if slow.size else np.argmin(hold))
        if e[onset] < e_min or not gate[onset:hit + 1].all():
            continue
        if punch and not (e[hit:] < e[hit] - 0.5 * rise).any():
            continue  # never retracted before the take ends: no recovery, so no complete clip
        moving = speed > prm.rest_speed * peak_speed
        if not punch:
            lifted = sig.end_height[:, limb] > prm.support_height
            moving = moving | lifted
        start, stop = _clip_bounds(e, moving, base, hit, rise, before, after, cut_at_next=punch)
        start = max(0, start - lead_in)
        stop = min(n, stop + lead_out)
        if punch:
            u = sig.direction[hit, limb]
            checks = [_margin(e[hit], e_min, 1.0 - e_min), _margin(rise, rise_min, rise_min),
                      _margin(peak_speed, speed_min, speed_min),
                      _margin(float(u @ sig.facing[hit]), prm.punch_front, 1.0 - prm.punch_front),
                      _margin(min(u[1] - prm.punch_min_up, prm.punch_max_up - u[1]), 0.0, 0.5)]
        else:
            checks = [_margin(e[hit], e_min, 1.0 - e_min), _margin(rise, rise_min, rise_min),
                      _margin(peak_speed, speed_min, speed_min),
                      _margin(float(sig.end_height[hit, limb]), prm.kick_height, prm.kick_height),
                      _margin(prm.support_height - float(sig.end_height[hit, 3 if limb == 2 else 2]), 0.0,
                              prm.support_height)]
        out.append(_Candidate(kind, hit, start, max(stop, hit + 1), float(np.mean(checks))))
    return _dedupe(out, int(round(prm.min_separation * fps)))


def _dedupe(cands: list[_Candidate], separation: int) -> list[_Candidate]:
    """Keep the best scored of candidates of one limb whose hits are closer than ``separation``."""
    kept: list[_Candidate] = []
    for c in sorted(cands, key=lambda c: -c.score):
        if all(abs(c.hit - k.hit) >= separation for k in kept):
            kept.append(c)
    return sorted(kept, key=lambda c: c.hit)


def detect_strikes(motion: Motion, take: str, *, positions: np.ndarray | None = None,
                   rotations: np.ndarray | None = None, body_map: BodyMap | None = None,
                   params: DetectorParams | None = None,
                   kinds: tuple[str, ...] = KINDS) -> list[Strike]:
    """Every strike of ``motion``, sorted by hit frame (see the module docstring).

    ``kinds`` restricts the search (kicks are still detected to drop the arm swings of kicks).
    Raises :class:`vrfighter.motion.errors.BodyMapError` when the skeleton lacks canonical points.
    """
    prm = params or DetectorParams()
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        raise ValueError(f"unknown strike kind(s) {', '.join(map(repr, unknown))}; expected {', '.join(KINDS)}")
    if motion.n_frames < 3:
        return []
    sig = take_signals(motion, positions=positions, rotations=rotations, body_map=body_map,
                       floor_percentile=prm.floor_percentile)
    kicks = _limb_candidates(sig, "left_kick", prm) + _limb_candidates(sig, "right_kick", prm)
    punches = _limb_candidates(sig, "left_punch", prm) + _limb_candidates(sig, "right_punch", prm)
    # an arm thrust while a leg kicks is part of the kick (balance, counter-swing)
    lifted = [(k.start, k.stop) for k in kicks]
    punches = [p for p in punches if not any(a <= p.hit < b for a, b in lifted)]
    found = [c for c in kicks + punches if c.kind in kinds]
    return [Strike(take, c.kind, c.start, c.hit, c.stop, source="auto", score=round(c.score, 3))
            for c in sorted(found, key=lambda c: (c.hit, c.kind))]
