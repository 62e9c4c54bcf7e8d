"""Retargeting: replay an actor's clip on another skeleton, then correct the feet.

``retarget`` = :func:`vrfighter.motion.mirep.decode` with the character's lengths, then **feet correction**
done in the representation itself (so the result is still a clip any skeleton can play):

1. the source floor is found (low percentile of the lowest foot point) and mapped to y = 0;
2. foot contacts are detected in the source: the foot low (within ``height_tol`` of the floor)
   and slow (ankle speed below ``speed_max``), runs shorter than ``min_frames`` dropped;
3. during each contact the target's ankle is pinned to one place (the mean of its decoded
   positions over the contact, never below its standing height); ``blend`` frames before and
   after ease in and out of the pin;
4. no foot point may go below the floor: the ankle is lifted by the penetration;
5. the pelvis is lowered, just enough and smoothly, where a leg cannot reach its pinned ankle;
6. each corrected leg is re-solved analytically: new normalized hip->ankle vector, same swivel.

Units: metres, seconds; world frame Y up with the floor at y = 0 after retargeting.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .fk import forward_kinematics
from .mirep import SIDES, BodyLayout, Decoded, MIClip, canonical_targets, decode, encode_positions, layout_of
from .model import Motion


@dataclass
class Contacts:
    """Foot contacts of a clip: ``mask (F, 2)`` for left/right and the runs ``(side, start, stop)``
    (``stop`` exclusive)."""

    mask: np.ndarray
    runs: list[tuple[int, int, int]]


@dataclass
class FeetReport:
    """What the feet correction achieved, in metres (figures for tests and benchmarks)."""

    max_slide: float            # largest ankle displacement within any contact
    min_height: float           # lowest foot point over the clip (floor = 0)
    contacts: int
    pelvis_drop_max: float      # how far the pelvis had to go down so a leg could reach
    per_contact_slide: list[float] = field(default_factory=list)


@dataclass
class Retargeted:
    """A retargeted clip: the decoded frames on the target, its representation, contacts, report."""

    decoded: Decoded
    clip: MIClip
    contacts: Contacts
    report: FeetReport

    def to_motion(self, fps: float | None = None, source: str = "") -> Motion:
        return self.decoded.to_motion(fps or self.clip.fps, source=source)


def _foot_points(layout: BodyLayout) -> list[list[int]]:
    """Per side, the joints whose height counts as the foot's: ankle, toe, toe tip if any."""
    points = layout.points
    out = []
    for side in SIDES:
        joints = [points[f"{side}_ankle"], points[f"{side}_toe"]]
        if f"{side}_toe_tip" in points:
            joints.append(points[f"{side}_toe_tip"])
        out.append(joints)
    return out


def floor_height(positions: np.ndarray, layout: BodyLayout, percentile: float = 2.0) -> float:
    """Height of the floor under a take (m): a low percentile of the per-frame lowest foot point,
    less the ankle's height above the sole when only the ankle is known."""
    feet = [j for side in _foot_points(layout) for j in side]
    lowest = positions[:, feet, 1].min(axis=1)
    return float(np.percentile(lowest, percentile))


def _runs(mask: np.ndarray, min_frames: int) -> list[tuple[int, int]]:
    """Runs of True ``[start, stop)`` of at least ``min_frames``."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2]) if b - a >= min_frames]


def detect_contacts(positions: np.ndarray, layout: BodyLayout, fps: float, *, floor: float | None = None,
                    height_tol: float = 0.05, speed_max: float = 0.35, min_frames: int = 4) -> Contacts:
    """Foot contacts from world positions ``(F, J, 3)`` (m) of ``layout``'s skeleton.

    A foot is in contact when its lowest point is within ``height_tol`` of the floor and its
    ankle moves slower than ``speed_max`` (m/s, central differences); runs shorter than
    ``min_frames`` are dropped, gaps of one or two frames inside a contact are closed.
    """
    floor = floor_height(positions, layout) if floor is None else floor
    mask = np.zeros((positions.shape[0], 2), dtype=bool)
    runs = []
    for s, joints in enumerate(_foot_points(layout)):
        ankle = positions[:, joints[0]]
        speed = np.linalg.norm(np.gradient(ankle, axis=0), axis=-1) * fps if len(ankle) > 1 else np.zeros(len(ankle))
        low = positions[:, joints, 1].min(axis=1) - floor < height_tol
        m = low & (speed < speed_max)
        for a, b in _runs(~m, 1):  # close short gaps between contacts
            if b - a <= 2 and a > 0 and b < len(m):
                m[a:b] = True
        for a, b in _runs(m, min_frames):
            mask[a:b, s] = True
            runs.append((s, a, b))
    return Contacts(mask, sorted(runs, key=lambda r: (r[1], r[0])))


def _ease(n: int) -> np.ndarray:
    """``n`` weights rising smoothly from 0 (excluded) to 1 (excluded)."""
    t = np.arange(1, n + 1) / (n + 1)
    return t * t * (3 - 2 * t)


def correct_feet(clip: MIClip, layout: BodyLayout, contacts: Contacts, *, blend: int = 6,
                 smooth: int = 5) -> tuple[MIClip, FeetReport]:
    """Feet correction on a clip already placed for ``layout`` (floor at y = 0); see the module doc.

    Returns the corrected clip (root and leg vectors changed) and a :class:`FeetReport`.
    """
    f = clip.n_frames
    targets = canonical_targets(layout, clip)
    points = layout.points
    f_pelvis = clip.pelvis
    feet = _foot_points(layout)
    ankles = np.stack([targets[points[f"{side}_ankle"]] for side in SIDES], axis=1)  # (F, 2, 3)
    lowest = np.stack([np.min([targets[j][:, 1] for j in joints], axis=0) for joints in feet], axis=1)

    desired = ankles.copy()
    weight = np.zeros((f, 2))
    for side, start, stop in contacts.runs:
        plant = ankles[start:stop, side].mean(axis=0)
        # the pinned ankle keeps the foot on, not in, the floor
        sole = (lowest[start:stop, side] - ankles[start:stop, side, 1]).min()
        plant[1] = max(plant[1], -sole)
        desired[start:stop, side] = plant
        weight[start:stop, side] = 1.0
        ramp = _ease(blend)
        for k, w in enumerate(ramp):  # ease in before, out after
            a, b = start - blend + k, stop + blend - 1 - k
            for frame in (a, b):
                if 0 <= frame < f and weight[frame, side] < w:
                    desired[frame, side] = ankles[frame, side] * (1 - w) + plant * w
                    weight[frame, side] = w
    # no foot point below the floor: lift the ankle by the penetration
    below = np.minimum(lowest + (desired[..., 1] - ankles[..., 1]), 0.0)
    desired[..., 1] -= below

    # lower the pelvis where a pinned leg cannot reach
    hips = targets[points["pelvis"]][:, None] + np.einsum("fab,sb->fsa", f_pelvis, layout.hips_anat)
    reach = 0.999 * (layout.limb_a[2:] + layout.limb_b[2:])
    v = hips - desired
    vy = v[..., 1]
    disc = vy * vy - np.einsum("fsi,fsi->fs", v, v) + reach * reach
    drop = np.where(disc >= 0, vy - np.sqrt(np.maximum(disc, 0)), vy)
    drop = np.where(np.linalg.norm(v, axis=-1) > reach, np.maximum(drop, 0.0), 0.0)
    drop = np.where(weight > 0, drop, 0.0).max(axis=1)
    if drop.any() and smooth > 1:
        # widen then average, so the pelvis goes down early enough and without jerks
        padded = np.pad(drop, smooth, mode="edge")
        windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * smooth + 1)
        drop = windows.max(axis=1)
        padded = np.pad(drop, smooth, mode="edge")
        drop = np.lib.stride_tricks.sliding_window_view(padded, 2 * smooth + 1).mean(axis=1)
    root = clip.root.copy()
    root[:, 1] -= drop / layout.leg_scale
    hips[..., 1] -= drop[:, None]

    limb_n = clip.limb_n.copy()
    legs = np.einsum("fba,fsb->fsa", f_pelvis, desired - hips) / (layout.limb_a[2:] + layout.limb_b[2:])[:, None]
    norm = np.linalg.norm(legs, axis=-1, keepdims=True)
    legs = np.where(norm > 1.0, legs / norm, legs)
    changed = (weight > 0) | (below < 0)
    limb_n[:, 2:] = np.where(changed[..., None], legs, clip.limb_n[:, 2:])
    fixed = MIClip(**{k: getattr(clip, k) for k in ("pelvis", "chest", "spine", "neck", "clavicle", "swivel",
                                                      "hand", "foot", "toe", "head_top")},
                   root=root, limb_n=limb_n, fps=clip.fps)
    return fixed, _report(fixed, layout, contacts, float(drop.max()) if f else 0.0)


def _report(clip: MIClip, layout: BodyLayout, contacts: Contacts, drop: float) -> FeetReport:
    targets = canonical_targets(layout, clip)
    points = layout.points
    slides = []
    for side, start, stop in contacts.runs:
        ankle = targets[points[f"{SIDES[side]}_ankle"]][start:stop]
        slides.append(float(np.linalg.norm(ankle - ankle[0], axis=-1).max()))
    lowest = min(float(targets[j][:, 1].min()) for joints in _foot_points(layout) for j in joints) \
        if clip.n_frames else 0.0
    return FeetReport(max(slides, default=0.0), lowest, len(contacts.runs), drop, slides)


def retarget(motion: Motion, target: BodyLayout, *, source: BodyLayout | None = None,
             feet: bool = True, **contact_options) -> Retargeted:
    """Retarget a whole take onto ``target``: encode the actor's motion, put its floor at y = 0,
    decode onto the target, and (``feet=True``) correct the feet.

    ``contact_options`` go to :func:`detect_contacts`.
    """
    source = source or layout_of(motion.skeleton, reference_motion=motion)
    positions, rotations = forward_kinematics(motion)
    floor = floor_height(positions, source)
    clip = encode_positions(source, positions, rotations, fps=motion.fps)
    clip.root = clip.root - np.array([0.0, floor / source.leg_scale, 0.0])
    contacts = detect_contacts(positions, source, motion.fps, floor=floor, **contact_options)
    if feet:
        clip, report = correct_feet(clip, target, contacts)
    else:
        report = _report(clip, target, contacts, 0.0)
    return Retargeted(decode(target, clip), clip, contacts, report)
