"""The morphology-independent representation of poses (after Kulpa, Multon & Arnaldi 2005).

A pose is stored as normalized Cartesian data that any skeleton with the canonical body points
can replay (``../shared/docs/method.md``):

- **frames**: the pelvis frame ``F_pelvis`` (world) and the chest frame relative to it. Both are
  *anatomical* frames -- X to the body's left, Y up, Z the facing direction -- rigid with the
  pelvis and chest joints: ``F = R_joint_world @ A`` with a constant alignment ``A`` per skeleton,
  found from a standing reference pose (the rest pose when it is upright, else the most upright
  frame of a take), so that any two skeletons agree on what "up" and "forward" mean;
- **root**: the pelvis position divided by the standing pelvis height (``leg_scale``), so steps
  scale with the character;
- **spine** (spine base -> chest, in the pelvis frame) and **neck** (neck base -> head, in the chest
  frame): the polyline of the chain's joints relative to its first joint, divided by the chain's
  length; a skeleton with another vertebra count re-samples it by walking along the curve with
  its own bone lengths;
- **limbs** (shoulder -> elbow -> wrist in the chest frame, hip -> knee -> ankle in the pelvis
  frame): ``n = (p2 - p0) / (a + b)`` and the **swivel** angle of the middle joint about the limb
  axis, measured from a reference direction fixed in the parent frame ("down" for arms, "forward"
  for legs, with a fallback when the limb points along it);
- **segments** (clavicles, hands, feet, toe tips, head top): the distal point relative to the
  proximal one, in the parent body frame, divided by the segment length (a unit vector).

Decoding computes the canonical points of the target skeleton analytically (the middle joint of
a limb on the circle where the two bone spheres meet, picked by the swivel; no iteration), then
one pass down the hierarchy gives each joint the world rotation that aims its bone at the next
point (minimal swing from its parent, or the stored frame for pelvis and chest) and its position
by forward kinematics -- so every bone keeps exactly the target's length.

Everything here is vectorised over frames (``F`` along axis 0). Units: metres, radians; the
world frame is the capture's, Y up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from vrfighter.geom.mat3 import mm
from vrfighter.geom.vec3 import normalize

from .bodymap import BodyMap, find_body_map
from .fk import forward_kinematics
from .model import Motion, Skeleton
from .morphology import measure

UP = np.array([0.0, 1.0, 0.0])
SIDES = ("left", "right")
LIMBS = ("left_arm", "right_arm", "left_leg", "right_leg")

# swivel reference directions in the parent body frame (X left, Y up, Z forward) and the
# fallback used when the limb axis is within ~11 degrees of the primary one
_SWIVEL_PRIMARY = np.array([[0, -1, 0], [0, -1, 0], [0, 0, 1], [0, 0, 1]], dtype=float)
_SWIVEL_FALLBACK = np.array([[0, 0, -1], [0, 0, -1], [0, 1, 0], [0, 1, 0]], dtype=float)
_SWIVEL_MIN_PERP = 0.2


# ----------------------------------------------------------------------------- small kernels

def _apply(frames: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``frames @ v`` for stacks: frames ``(..., 3, 3)``, v ``(..., 3)``."""
    return np.einsum("...ab,...b->...a", frames, v)


def _apply_t(frames: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``frames.T @ v`` for stacks (world -> frame coordinates)."""
    return np.einsum("...ba,...b->...a", frames, v)


def swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The minimal rotations taking unit vectors ``a`` to unit vectors ``b``, ``(..., 3, 3)``; for
    opposite vectors a half turn about an axis perpendicular to ``a`` (matrices of :func:`_quat_swing`)."""
    return _quat_to_matrix(_quat_swing(a, b))


def _quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` to unit quaternions ``(..., 4)`` (x, y, z, w)."""
    flat = Rotation.from_matrix(np.reshape(m, (-1, 3, 3))).as_quat()
    return flat.reshape(np.shape(m)[:-2] + (4,))


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products ``a b`` of quaternion stacks (x, y, z, w), broadcast."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors ``v (..., 3)`` rotated by unit quaternions ``q (..., 4)``: ``v + 2w (u x v) + 2 u x (u x v)``."""
    u = q[..., :3]
    t = 2.0 * np.cross(u, np.broadcast_to(v, u.shape))
    return v + q[..., 3:] * t + np.cross(u, t)


def _quat_swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimal rotations taking unit vectors ``a`` to ``b`` as quaternions: ``(a x b, 1 + a.b)``
    normalized; a half turn about a perpendicular axis for opposite vectors."""
    q = np.concatenate([np.cross(a, b), 1.0 + np.einsum("...i,...i->...", a, b)[..., None]], axis=-1)
    opposite = q[..., 3] < 1e-9
    if np.any(opposite):
        aa = a[opposite]
        helper = np.where(np.abs(aa[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        q[opposite] = np.concatenate([normalize(np.cross(aa, helper)), np.zeros((len(aa), 1))], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` (x, y, z, w) to rotation matrices ``(..., 3, 3)`` (scipy's C loop
    is several times faster here than NumPy's strided writes)."""
    return Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))


def anatomical_frame(lateral: np.ndarray, up: np.ndarray = UP) -> np.ndarray:
    """Frame ``(..., 3, 3)`` with columns X = lateral (to the left, made perpendicular to ``up``),
    Y = up, Z = X x Y (forward)."""
    up = np.broadcast_to(up, lateral.shape)
    x = normalize(lateral - np.einsum("...i,...i->...", lateral, up)[..., None] * up)
    y = np.broadcast_to(normalize(up), x.shape)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def _swivel_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference ``r_hat`` and ``u x r_hat`` for limb axes ``u (..., 4, 3)`` in parent-frame coordinates."""
    primary = np.broadcast_to(_SWIVEL_PRIMARY, u.shape)
    fallback = np.broadcast_to(_SWIVEL_FALLBACK, u.shape)
    perp = primary - np.einsum("...i,...i->...", primary, u)[..., None] * u
    weak = np.linalg.norm(perp, axis=-1) < _SWIVEL_MIN_PERP
    alt = fallback - np.einsum("...i,...i->...", fallback, u)[..., None] * u
    r_hat = normalize(np.where(weak[..., None], alt, perp))
    return r_hat, np.cross(u, r_hat)


def limb_encode(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, length: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Limb points (parent-frame coordinates, ``(..., 3)``) -> (normalized vector n, swivel angle).

    ``length`` is the limb's total length a + b (broadcast against the leading shape).
    """
    d = p2 - p0
    n = d / length[..., None]
    u = normalize(d)
    r_hat, ur = _swivel_basis(u)
    m = p1 - p0
    m = m - np.einsum("...i,...i->...", m, u)[..., None] * u
    swivel = np.arctan2(np.einsum("...i,...i->...", m, ur), np.einsum("...i,...i->...", m, r_hat))
    return n, swivel


def limb_decode(p0: np.ndarray, n: np.ndarray, swivel: np.ndarray, a: np.ndarray, b: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Normalized limb -> (middle point p1, end point p2), parent-frame coordinates.

    ``d = n (a + b)``; ``L = |d|`` clamped to ``[|a - b|, a + b]``;
    ``cos alpha = (a^2 + L^2 - b^2) / (2 a L)``;
    ``p1 = p0 + a cos(alpha) u + a sin(alpha) (cos(swivel) r_hat + sin(swivel) u x r_hat)``.
    """
    d = n * (a + b)[..., None]
    u = normalize(d)
    length = np.clip(np.linalg.norm(d, axis=-1), np.maximum(np.abs(a - b), 1e-9), a + b)
    cos_a = np.clip((a * a + length * length - b * b) / (2 * a * length), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a * cos_a)
    r_hat, ur = _swivel_basis(u)
    around = np.cos(swivel)[..., None] * r_hat + np.sin(swivel)[..., None] * ur
    p1 = p0 + (a * cos_a)[..., None] * u + (a * sin_a)[..., None] * around
    p2 = p0 + length[..., None] * u
    return p1, p2


def chain_walk(curve: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Joints placed along a polyline with given bone lengths (the "re-sample any vertebra count").

    Takes ``curve (F, V, 3)`` (V >= 1 vertices, the walk starts at vertex 0) and ``lengths (B,)``;
    returns ``(F, B + 1, 3)``: each next joint is the first point ahead on the polyline at
    distance ``lengths[k]`` from the previous joint (beyond the curve's end the last segment is
    extended). With the curve's own bone lengths the vertices come back exactly.
    """
    f, v, _ = curve.shape
    out = np.empty((f, len(lengths) + 1, 3))
    out[:, 0] = current = curve[:, 0]
    seg = np.zeros(f, dtype=np.int64)
    t_at = np.zeros(f)
    starts, ends = curve[:, :-1], curve[:, 1:]
    d = ends - starts
    aa = np.einsum("fsi,fsi->fs", d, d)
    s_index = np.arange(v - 1)
    tail = normalize(d[:, -1]) if v > 1 else np.zeros((f, 3))
    for k, length in enumerate(lengths):
        if length <= 0 or v < 2:
            nxt = current if length <= 0 else current + tail * length
        else:
            fvec = starts - current[:, None]
            bb = 2 * np.einsum("fsi,fsi->fs", fvec, d)
            cc = np.einsum("fsi,fsi->fs", fvec, fvec) - length * length
            disc = bb * bb - 4 * aa * cc
            with np.errstate(invalid="ignore", divide="ignore"):
                t = (-bb + np.sqrt(np.maximum(disc, 0.0))) / (2 * aa)
            lo = np.where(s_index[None] == seg[:, None], t_at[:, None] - 1e-12, 0.0)
            ok = (disc >= 0) & (aa > 0) & (s_index[None] >= seg[:, None]) & (t >= lo) & (t <= 1 + 1e-9)
            found = ok.any(axis=1)
            first = np.argmax(ok, axis=1)
            t_first = np.clip(t[np.arange(f), first], 0.0, 1.0)
            on_curve = starts[np.arange(f), first] + t_first[:, None] * d[np.arange(f), first]
            beyond = current + tail * length
            nxt = np.where(found[:, None], on_curve, beyond)
            seg = np.where(found, first, v - 2)
            t_at = np.where(found, t_first, 1.0)
        out[:, k + 1] = current = nxt
    return out


# ----------------------------------------------------------------------------- layout

@dataclass(frozen=True)
class BodyLayout:
    """What encoding and decoding need to know about one skeleton, computed once.

    Joint indices are the skeleton's; vectors are in metres; ``*_anat`` vectors are in the
    anatomical frame of the body part they are rigid with (pelvis or chest).
    """

    skeleton: Skeleton
    body_map: BodyMap
    a_pelvis: np.ndarray        # (3, 3): F_pelvis = R_world[pelvis] @ a_pelvis
    a_chest: np.ndarray         # (3, 3)
    hips_anat: np.ndarray       # (2, 3) left, right hip relative to the pelvis joint
    spine_base_anat: np.ndarray  # (3,)
    neck_base_anat: np.ndarray  # (3,) relative to the chest joint
    clavicles_anat: np.ndarray  # (2, 3) clavicle joints relative to the chest joint
    spine_chain: tuple[int, ...]  # joints spine_base .. chest
    neck_chain: tuple[int, ...]   # joints neck_base .. head
    spine_lengths: np.ndarray   # (len(spine_chain) - 1,) straight rest distances
    neck_lengths: np.ndarray
    clavicle: np.ndarray        # (2,) clavicle joint -> shoulder
    limb_a: np.ndarray          # (4,) upper segment of left/right arm, left/right leg
    limb_b: np.ndarray          # (4,) lower segment
    hand: np.ndarray            # (2,) wrist -> hand point (0 when the hand point is the wrist)
    foot: np.ndarray            # (2,) ankle -> toe
    toe: np.ndarray             # (2,) toe -> toe tip (0 without tip)
    head_top: float             # head -> head top (0 without)
    leg_scale: float            # standing pelvis height: hip drop + thigh + shank + ankle height
    points: dict = field(default_factory=dict)  # canonical point -> joint index (with extras)
    # the joints whose bone is aimed at a decoded point: joint, target joint, rest direction in
    # the joint's frame, the body frame its twist follows (0 pelvis, 1 chest) and the joint's
    # rotation in that body frame at the reference pose
    aimed: np.ndarray = None
    aim_target: np.ndarray = None
    aim_rest: np.ndarray = None
    aim_body: np.ndarray = None
    aim_align: np.ndarray = None

    @property
    def spine_length(self) -> float:
        return float(self.spine_lengths.sum())

    @property
    def neck_length(self) -> float:
        return float(self.neck_lengths.sum())


def _chain(skeleton: Skeleton, top: int, bottom: int) -> tuple[int, ...]:
    """Joints from ``top`` down to its descendant ``bottom``, both included."""
    path = [bottom]
    while path[-1] != top:
        parent = int(skeleton.parents[path[-1]])
        if parent < 0:
            raise ValueError(f"{skeleton.names[bottom]} is not below {skeleton.names[top]}")
        path.append(parent)
    return tuple(reversed(path))


def _rest_vector(skeleton: Skeleton, a: int, b: int) -> np.ndarray:
    """Vector from joint ``a`` to its descendant ``b`` in ``a``'s frame with the joints in between
    at identity, native units."""
    return skeleton.offsets[list(_chain(skeleton, a, b)[1:])].sum(axis=0)


def rest_reference(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """The rest pose as a reference: world positions (J, 3) in metres and identity rotations."""
    n = skeleton.n_joints
    return skeleton.rest_positions() * skeleton.scale_to_m, np.broadcast_to(np.eye(3), (n, 3, 3))


def _uprightness(positions: np.ndarray, bm: BodyMap) -> np.ndarray:
    """How upright each pose is, in [-2, 2]: torso and mean thigh direction against world Y."""
    torso = normalize(positions[..., bm["neck_base"], :] - positions[..., bm["pelvis"], :])
    legs = normalize(positions[..., bm["left_hip"], :] - positions[..., bm["left_ankle"], :]
                      + positions[..., bm["right_hip"], :] - positions[..., bm["right_ankle"], :])
    return torso[..., 1] + legs[..., 1]


def reference_from_motion(motion: Motion, bm: BodyMap | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The most upright frame of a take as a reference pose: (positions (J, 3) m, rotations (J, 3, 3))."""
    bm = bm or find_body_map(motion.skeleton)
    positions, rotations = forward_kinematics(motion)
    best = int(np.argmax(_uprightness(positions, bm)))
    return positions[best], rotations[best]


def layout_of(skeleton: Skeleton, body_map: BodyMap | None = None,
              reference: tuple[np.ndarray, np.ndarray] | None = None,
              reference_motion: Motion | None = None) -> BodyLayout:
    """Measure a skeleton for encoding/decoding.

    The anatomical frames are aligned on a standing reference pose: ``reference`` (positions,
    rotations) if given; else the rest pose if it stands upright; else the most upright frame of
    ``reference_motion``. Raises ValueError if none of these is usable.
    """
    bm = body_map or find_body_map(skeleton)
    if reference is None:
        rest = rest_reference(skeleton)
        if _uprightness(rest[0], bm) > 1.8:
            reference = rest
        elif reference_motion is not None:
            reference = reference_from_motion(reference_motion, bm)
        else:
            raise ValueError(f"the rest pose of {skeleton.name or 'this skeleton'} is not upright; "
                             "give a reference pose or a motion of it")
    ref_p, ref_r = reference
    s = skeleton.scale_to_m
    j = bm.__getitem__

    f_pelvis = anatomical_frame(ref_p[j("left_hip")] - ref_p[j("right_hip")])
    f_chest = anatomical_frame(ref_p[j("left_shoulder")] - ref_p[j("right_shoulder")])
    a_pelvis = ref_r[j("pelvis")].T @ f_pelvis
    a_chest = ref_r[j("chest")].T @ f_chest

    def anat(align, origin, point):
        # a rest vector in the origin joint's frame, seen in the anatomical frame F = R @ align
        return align.T @ _rest_vector(skeleton, j(origin), j(point)) * s

    def dist(a: str, b: str) -> float:
        return float(np.linalg.norm(_rest_vector(skeleton, j(a), j(b)))) * s

    def chain_lengths(chain):
        return np.array([np.linalg.norm(skeleton.offsets[c]) * s for c in chain[1:]])

    spine_chain = _chain(skeleton, j("spine_base"), j("chest"))
    neck_chain = _chain(skeleton, j("neck_base"), j("head"))
    morph = measure(skeleton, bm)
    has = bm.__contains__
    layout = BodyLayout(
        skeleton=skeleton, body_map=bm, a_pelvis=a_pelvis, a_chest=a_chest,
        hips_anat=np.stack([anat(a_pelvis, "pelvis", f"{side}_hip") for side in SIDES]),
        spine_base_anat=anat(a_pelvis, "pelvis", "spine_base"),
        neck_base_anat=anat(a_chest, "chest", "neck_base"),
        clavicles_anat=np.stack([anat(a_chest, "chest", f"{side}_clavicle") for side in SIDES]),
        spine_chain=spine_chain, neck_chain=neck_chain,
        spine_lengths=chain_lengths(spine_chain), neck_lengths=chain_lengths(neck_chain),
        clavicle=np.array([dist(f"{side}_clavicle", f"{side}_shoulder") for side in SIDES]),
        limb_a=np.array([dist(f"{side}_shoulder", f"{side}_elbow") for side in SIDES]
                        + [dist(f"{side}_hip", f"{side}_knee") for side in SIDES]),
        limb_b=np.array([dist(f"{side}_elbow", f"{side}_wrist") for side in SIDES]
                        + [dist(f"{side}_knee", f"{side}_ankle") for side in SIDES]),
        hand=np.array([dist(f"{side}_wrist", f"{side}_hand") for side in SIDES]),
        foot=np.array([dist(f"{side}_ankle", f"{side}_toe") for side in SIDES]),
        toe=np.array([dist(f"{side}_toe", f"{side}_toe_tip") if has(f"{side}_toe_tip") else 0.0
                      for side in SIDES]),
        head_top=dist("head", "head_top") if has("head_top") else 0.0,
        leg_scale=float(morph.hip_drop + morph.thigh + morph.shank + morph.ankle_height),
        points={p: bm[p] for p in bm},
    )
    aimed, aim_target, aim_rest, aim_body = _aims(skeleton, layout)
    body_joint = np.array([j("pelvis"), j("chest")])[aim_body]
    body_align = np.stack([a_pelvis, a_chest])[aim_body]
    # C = F_body_ref^T R_ref = A^T R_ref[body]^T R_ref[joint]
    aim_align = np.swapaxes(body_align, -1, -2) @ np.swapaxes(ref_r[body_joint], -1, -2) @ ref_r[aimed]
    for name, value in (("aimed", aimed), ("aim_target", aim_target), ("aim_rest", aim_rest),
                        ("aim_body", aim_body), ("aim_align", aim_align)):
        object.__setattr__(layout, name, value)
    return layout


def _aims(skeleton: Skeleton, layout: BodyLayout):
    """The joints that drive a canonical segment, with the joint whose decoded position their bone
    must point at, the unit rest direction to it (joint frame) and the body whose frame their twist
    follows (0 pelvis: spine and legs; 1 chest: neck, clavicles, arms)."""
    bm = layout.body_map
    pelvis_side = list(zip(layout.spine_chain[:-1], layout.spine_chain[1:]))
    chest_side = list(zip(layout.neck_chain[:-1], layout.neck_chain[1:]))
    for side in SIDES:
        chest_side += [(bm[f"{side}_clavicle"], bm[f"{side}_shoulder"]),
                       (bm[f"{side}_shoulder"], bm[f"{side}_elbow"]),
                       (bm[f"{side}_elbow"], bm[f"{side}_wrist"]),
                       (bm[f"{side}_wrist"], bm[f"{side}_hand"])]
        pelvis_side += [(bm[f"{side}_hip"], bm[f"{side}_knee"]),
                        (bm[f"{side}_knee"], bm[f"{side}_ankle"]),
                        (bm[f"{side}_ankle"], bm[f"{side}_toe"])]
        if f"{side}_toe_tip" in bm:
            pelvis_side.append((bm[f"{side}_toe"], bm[f"{side}_toe_tip"]))
    if "head_top" in bm:
        chest_side.append((bm["head"], bm["head_top"]))
    aimed, targets, rests, bodies = [], [], [], []
    for body, pairs in ((0, pelvis_side), (1, chest_side)):
        for a, b in pairs:
            if a == b or a in (bm["pelvis"], bm["chest"]) or a in aimed:
                continue
            vec = _rest_vector(skeleton, a, b)
            norm = np.linalg.norm(vec)
            if norm > 1e-12:
                aimed.append(a), targets.append(b), rests.append(vec / norm), bodies.append(body)
    return (np.array(aimed, dtype=np.int64), np.array(targets, dtype=np.int64),
            np.array(rests).reshape(-1, 3), np.array(bodies, dtype=np.int64))


# ----------------------------------------------------------------------------- representation

@dataclass
class MIClip:
    """Morphology-independent frames of a clip (leading axis F). Arrays:

    ``root`` (F, 3) pelvis position / leg_scale; ``pelvis`` (F, 3, 3) pelvis frame in the world;
    ``chest`` (F, 3, 3) chest frame in the pelvis frame; ``spine`` (F, Vs, 3) and ``neck``
    (F, Vn, 3) normalized chain polylines; ``clavicle``, ``hand``, ``foot``, ``toe`` (F, 2, 3)
    unit directions (left, right); ``head_top`` (F, 3); ``limb_n`` (F, 4, 3) and ``swivel`` (F, 4)
    for left arm, right arm, left leg, right leg.
    """

    root: np.ndarray
    pelvis: np.ndarray
    chest: np.ndarray
    spine: np.ndarray
    neck: np.ndarray
    clavicle: np.ndarray
    limb_n: np.ndarray
    swivel: np.ndarray
    hand: np.ndarray
    foot: np.ndarray
    toe: np.ndarray
    head_top: np.ndarray
    fps: float = 120.0

    @property
    def n_frames(self) -> int:
        return int(self.root.shape[0])

    def frames(self, index) -> "MIClip":
        """A sub-clip (slice or index array), arrays shared where NumPy allows."""
        fields = {k: getattr(self, k)[index] for k in _ARRAY_FIELDS}
        return MIClip(**fields, fps=self.fps)


_ARRAY_FIELDS = ("root", "pelvis", "chest", "spine", "neck", "clavicle", "limb_n", "swivel",
                 "hand", "foot", "toe", "head_top")


def _unit_or_zero(v: np.ndarray, length: np.ndarray) -> np.ndarray:
    safe = np.where(length > 0, length, 1.0)
    return np.where((length > 0)[..., None], v / safe[..., None], 0.0)


def encode_positions(layout: BodyLayout, positions: np.ndarray, rotations: np.ndarray,
                     fps: float = 120.0) -> MIClip:
    """Encode world positions ``(F, J, 3)`` (m) and world rotations ``(F, J, 3, 3)`` of ``layout``'s
    skeleton (e.g. from :func:`vrfighter.motion.fk.forward_kinematics`)."""
    p = positions
    j = layout.points
    f_pelvis = rotations[:, j["pelvis"]] @ layout.a_pelvis
    f_chest = rotations[:, j["chest"]] @ layout.a_chest
    chest_rel = np.swapaxes(f_pelvis, -1, -2) @ f_chest

    def in_frame(frame, v):
        return _apply_t(frame[:, None], v)

    spine_pts = in_frame(f_pelvis, p[:, list(layout.spine_chain)] - p[:, [layout.spine_chain[0]]])
    neck_pts = in_frame(f_chest, p[:, list(layout.neck_chain)] - p[:, [layout.neck_chain[0]]])
    spine = spine_pts / max(layout.spine_length, 1e-9)
    neck = neck_pts / max(layout.neck_length, 1e-9)

    def side_points(name):
        return p[:, [j[f"left_{name}"], j[f"right_{name}"]]]

    clavicle = in_frame(f_chest, side_points("shoulder") - side_points("clavicle")) / \
        np.maximum(layout.clavicle, 1e-9)[:, None]
    hand = _unit_or_zero(in_frame(f_chest, side_points("hand") - side_points("wrist")), layout.hand)
    foot = _unit_or_zero(in_frame(f_pelvis, side_points("toe") - side_points("ankle")), layout.foot)
    if layout.toe.any():
        tips = np.stack([p[:, j.get(f"{s}_toe_tip", j[f"{s}_toe"])] for s in SIDES], axis=1)
        toe = _unit_or_zero(in_frame(f_pelvis, tips - side_points("toe")), layout.toe)
    else:
        toe = np.zeros_like(foot)
    if layout.head_top > 0:
        head_top = _apply_t(f_chest, p[:, j["head_top"]] - p[:, j["head"]]) / layout.head_top
    else:
        head_top = np.zeros((p.shape[0], 3))

    frames = np.stack([f_chest, f_chest, f_pelvis, f_pelvis], axis=1)
    p0 = np.concatenate([side_points("shoulder"), side_points("hip")], axis=1)
    p1 = np.concatenate([side_points("elbow"), side_points("knee")], axis=1)
    p2 = np.concatenate([side_points("wrist"), side_points("ankle")], axis=1)
    origin = p0
    limb_n, swivel = limb_encode(np.zeros_like(p0), _apply_t(frames, p1 - origin),
                                 _apply_t(frames, p2 - origin), layout.limb_a + layout.limb_b)
    return MIClip(root=p[:, j["pelvis"]] / layout.leg_scale, pelvis=f_pelvis, chest=chest_rel,
                  spine=spine, neck=neck, clavicle=clavicle, limb_n=limb_n, swivel=swivel,
                  hand=hand, foot=foot, toe=toe, head_top=head_top, fps=fps)


def encode(motion: Motion, layout: BodyLayout | None = None) -> MIClip:
    """Encode a whole motion (forward kinematics of the actor, then :func:`encode_positions`)."""
    layout = layout or layout_of(motion.skeleton, reference_motion=motion)
    positions, rotations = forward_kinematics(motion)
    return encode_positions(layout, positions, rotations, fps=motion.fps)


# ----------------------------------------------------------------------------- decoding

@dataclass
class Decoded:
    """A clip decoded onto a skeleton: world positions ``(F, J, 3)`` (m), world and local
    rotations ``(F, J, 3, 3)``, local translations ``(F, J, 3)`` in the skeleton's native units
    (rotations and translations are None for a positions-only decode)."""

    layout: BodyLayout
    positions: np.ndarray
    world_rotations: np.ndarray | None
    rotations: np.ndarray | None
    translations: np.ndarray | None

    def to_motion(self, fps: float, source: str = "") -> Motion:
        """The decoded frames as a :class:`Motion` of the target skeleton (e.g. to write BVH)."""
        if self.rotations is None:
            raise ValueError("decoded without rotations; decode(..., rotations=True) to make a Motion")
        return Motion(self.layout.skeleton, fps, self.rotations, self.translations, source=source)


def canonical_targets(layout: BodyLayout, clip: MIClip) -> dict[int, np.ndarray]:
    """World positions ``(F, 3)`` of the points each aimed joint must reach, keyed by joint index,
    plus the pelvis and chest frames under keys ``"pelvis_frame"``/``"chest_frame"``."""
    j = layout.points
    f_pelvis = clip.pelvis
    f_chest = f_pelvis @ clip.chest
    root = clip.root * layout.leg_scale
    out: dict = {j["pelvis"]: root, "pelvis_frame": f_pelvis, "chest_frame": f_chest}

    spine_start = root + _apply(f_pelvis, layout.spine_base_anat)
    curve = spine_start[:, None] + _apply(f_pelvis[:, None], clip.spine * layout.spine_length)
    spine = chain_walk(curve, layout.spine_lengths)
    for k, joint in enumerate(layout.spine_chain):
        out[joint] = spine[:, k]
    chest = spine[:, -1]

    neck_start = chest + _apply(f_chest, layout.neck_base_anat)
    curve = neck_start[:, None] + _apply(f_chest[:, None], clip.neck * layout.neck_length)
    neck = chain_walk(curve, layout.neck_lengths)
    for k, joint in enumerate(layout.neck_chain):
        out[joint] = neck[:, k]
    if layout.head_top > 0:
        out[j["head_top"]] = neck[:, -1] + _apply(f_chest, clip.head_top) * layout.head_top

    clav_start = chest[:, None] + _apply(f_chest[:, None], layout.clavicles_anat)
    shoulders = clav_start + _apply(f_chest[:, None], clip.clavicle) * layout.clavicle[:, None]
    hips = root[:, None] + _apply(f_pelvis[:, None], layout.hips_anat)
    frames = np.stack([f_chest, f_chest, f_pelvis, f_pelvis], axis=1)
    p0 = np.concatenate([shoulders, hips], axis=1)
    p1, p2 = limb_decode(np.zeros_like(p0), clip.limb_n, clip.swivel, layout.limb_a, layout.limb_b)
    p1 = p0 + _apply(frames, p1)
    p2 = p0 + _apply(frames, p2)
    for s, side in enumerate(SIDES):
        out[j[f"{side}_clavicle"]] = clav_start[:, s]
        for point, array, limb in (("shoulder", p0, s), ("elbow", p1, s), ("wrist", p2, s),
                                   ("hip", p0, 2 + s), ("knee", p1, 2 + s), ("ankle", p2, 2 + s)):
            out[j[f"{side}_{point}"]] = array[:, limb]
        wrist, ankle = p2[:, s], p2[:, 2 + s]
        out[j[f"{side}_hand"]] = wrist + _apply(f_chest, clip.hand[:, s]) * layout.hand[s]
        toe = ankle + _apply(f_pelvis, clip.foot[:, s]) * layout.foot[s]
        out[j[f"{side}_toe"]] = toe
        if layout.toe[s] > 0:
            out[j[f"{side}_toe_tip"]] = toe + _apply(f_pelvis, clip.toe[:, s]) * layout.toe[s]
    return out


def decode(layout: BodyLayout, clip: MIClip, *, rotations: bool = True) -> Decoded:
    """Decode a clip onto ``layout``'s skeleton: positions, world and local rotations, translations.

    Canonical points land on the analytic targets of :func:`canonical_targets` (which keep every
    bone at the skeleton's length); the other joints follow their parents rigidly. With
    ``rotations=False`` only positions are computed when the skeleton has no other joints (a
    library character), which is what drawing and retrieval need; rotations are then None.
    """
    skeleton = layout.skeleton
    targets = canonical_targets(layout, clip)
    f, n = clip.n_frames, skeleton.n_joints
    s = skeleton.scale_to_m
    parents = skeleton.parents
    pelvis, chest = layout.points["pelvis"], layout.points["chest"]
    bodies = np.stack([targets["pelvis_frame"], targets["chest_frame"]], axis=1)  # (F, 2, 3, 3)

    # positions: the decoded points, then forward kinematics for the joints that have none
    world_p = np.empty((f, n, 3))
    known = np.zeros(n, dtype=bool)
    for joint, value in targets.items():
        if not isinstance(joint, str):
            world_p[:, joint] = value
            known[joint] = True
    if not rotations and known.all():
        return Decoded(layout, world_p, None, None, None)

    # world rotations, as quaternions (x, y, z, w: cheaper to compose than 3x3 stacks): pelvis and
    # chest from their frames; each aimed joint by the minimal swing that takes its bone, carried
    # rigidly by its body, onto the decoded direction; the rest follow their parents
    world_q = np.empty((f, n, 4))
    rotated = np.zeros(n, dtype=bool)
    body_q = _quat_from_matrix(bodies)  # (F, 2, 4)
    world_q[:, pelvis] = _quat_mul(body_q[:, 0], _quat_from_matrix(layout.a_pelvis.T))
    world_q[:, chest] = _quat_mul(body_q[:, 1], _quat_from_matrix(layout.a_chest.T))
    rotated[[pelvis, chest]] = True
    if len(layout.aimed):
        carried = _quat_mul(body_q[:, layout.aim_body], _quat_from_matrix(layout.aim_align))  # (F, Na, 4)
        have = _quat_rotate(carried, layout.aim_rest)
        want = normalize(world_p[:, layout.aim_target] - world_p[:, layout.aimed])
        world_q[:, layout.aimed] = _quat_mul(_quat_swing(have, want), carried)
        rotated[layout.aimed] = True
    for joint in range(n):
        parent = parents[joint]
        if not rotated[joint]:
            world_q[:, joint] = world_q[:, parent] if parent >= 0 else (0.0, 0.0, 0.0, 1.0)
        if not known[joint]:
            world_p[:, joint] = (world_p[:, parent] + _quat_rotate(world_q[:, parent], skeleton.offsets[joint] * s)
                                 if parent >= 0 else skeleton.offsets[joint] * s)

    parent_q = np.empty_like(world_q)
    parent_q[:, 1:] = world_q[:, parents[1:]]
    parent_q[:, 0] = (0.0, 0.0, 0.0, 1.0)
    conj = parent_q * (-1.0, -1.0, -1.0, 1.0)
    local_r = _quat_to_matrix(_quat_mul(conj, world_q))
    world_r = _quat_to_matrix(world_q)
    local_t = np.repeat(skeleton.offsets[None], f, axis=0)
    parent_p = np.zeros((f, 3)) if parents[pelvis] < 0 else world_p[:, parents[pelvis]]
    local_t[:, pelvis] = _quat_rotate(conj[:, pelvis], world_p[:, pelvis] - parent_p) / s
    return Decoded(layout, world_p, world_r, local_r, local_t)


# ----------------------------------------------------------------------------- one pose, plain floats

_sqrt, _cos, _sin = math.sqrt, math.cos, math.sin  # bound once: this code runs every frame

def pack(clip: MIClip) -> np.ndarray:
    """All fields of every frame in one row, ``(F, D)``, in :data:`_ARRAY_FIELDS` order (matrices
    row-major), for the plain-float per-frame decoder."""
    return np.concatenate([getattr(clip, k).reshape(clip.n_frames, -1) for k in _ARRAY_FIELDS], axis=1)


def _add(o, m, x, y, z, scale=1.0):
    """``o + scale * m @ (x, y, z)``."""
    return (o[0] + scale * (m[0] * x + m[1] * y + m[2] * z), o[1] + scale * (m[3] * x + m[4] * y + m[5] * z),
            o[2] + scale * (m[6] * x + m[7] * y + m[8] * z))


def _walk(start, m, row, first, count, scale, lengths):
    """:func:`chain_walk` for one pose: curve vertices ``start + scale * m @ row[first:first+3k]``."""
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = m
    sx, sy, sz = start
    segments = []  # (start point, direction, squared length) of each curve segment
    ax, ay, az = sx, sy, sz
    for i in range(first + 3, first + 3 * count, 3):
        x, y, z = row[i] * scale, row[i + 1] * scale, row[i + 2] * scale
        bx = sx + m0 * x + m1 * y + m2 * z
        by = sy + m3 * x + m4 * y + m5 * z
        bz = sz + m6 * x + m7 * y + m8 * z
        dx, dy, dz = bx - ax, by - ay, bz - az
        segments.append((ax, ay, az, dx, dy, dz, dx * dx + dy * dy + dz * dz))
        ax, ay, az = bx, by, bz
    out = [start]
    cx, cy, cz = start
    seg, t_at = 0, 0.0
    nseg = len(segments)
    for length in lengths:
        if length <= 0.0 or nseg == 0:
            out.append((cx, cy, cz))
            continue
        ll = length * length
        for k in range(seg, nseg):
            ax, ay, az, dx, dy, dz, aa = segments[k]
            if aa <= 0.0:
                continue
            fx, fy, fz = ax - cx, ay - cy, az - cz
            bb = 2.0 * (fx * dx + fy * dy + fz * dz)
            disc = bb * bb - 4.0 * aa * (fx * fx + fy * fy + fz * fz - ll)
            if disc < 0.0:
                continue
            t = (-bb + _sqrt(disc)) / (2.0 * aa)
            if (t_at - 1e-12 if k == seg else 0.0) <= t <= 1.0 + 1e-9:
                if t > 1.0:
                    t = 1.0
                elif t < 0.0:
                    t = 0.0
                cx, cy, cz = ax + t * dx, ay + t * dy, az + t * dz
                seg, t_at = k, t
                break
        else:
            ax, ay, az, dx, dy, dz, aa = segments[-1]
            norm = _sqrt(aa) if aa > 1e-24 else 1e-12
            cx, cy, cz = cx + dx / norm * length, cy + dy / norm * length, cz + dz / norm * length
            seg, t_at = nseg - 1, 1.0
        out.append((cx, cy, cz))
    return out


def _walk3(start, m, row, first, scale, lengths):
    """:func:`_walk` for a 3-vertex curve (two segments), unrolled: the same arithmetic in the
    same order, so the same floats (the adapter re-samples every chain to 3 vertices), except
    that a segment ending well inside the sphere is passed over without the quadratic, whose
    crossing could only fall past its end."""
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = m
    sx, sy, sz = start
    x, y, z = row[first + 3] * scale, row[first + 4] * scale, row[first + 5] * scale
    bx = sx + m0 * x + m1 * y + m2 * z
    by = sy + m3 * x + m4 * y + m5 * z
    bz = sz + m6 * x + m7 * y + m8 * z
    ax0, ay0, az0 = sx, sy, sz
    dx0, dy0, dz0 = bx - ax0, by - ay0, bz - az0
    aa0 = dx0 * dx0 + dy0 * dy0 + dz0 * dz0
    x, y, z = row[first + 6] * scale, row[first + 7] * scale, row[first + 8] * scale
    ax1, ay1, az1 = bx, by, bz
    bx = sx + m0 * x + m1 * y + m2 * z
    by = sy + m3 * x + m4 * y + m5 * z
    bz = sz + m6 * x + m7 * y + m8 * z
    dx1, dy1, dz1 = bx - ax1, by - ay1, bz - az1
    aa1 = dx1 * dx1 + dy1 * dy1 + dz1 * dz1
    out = [start]
    cx, cy, cz = start
    seg, t_at = 0, 0.0
    for length in lengths:
        if length <= 0.0:
            out.append((cx, cy, cz))
            continue
        ll = length * length
        # a segment whose end lies inside the sphere (well inside: by 1e-6 of the squares, far
        # more than the 1e-9 the test on t allows) is crossed beyond its end: its quadratic,
        # whose t would fail that test, is skipped
        found = False
        if seg == 0 and aa0 > 0.0:
            ex, ey, ez = ax1 - cx, ay1 - cy, az1 - cz
            if ex * ex + ey * ey + ez * ez >= ll - 1e-6 * (aa0 + ll):
                fx, fy, fz = ax0 - cx, ay0 - cy, az0 - cz
                bb = 2.0 * (fx * dx0 + fy * dy0 + fz * dz0)
                disc = bb * bb - 4.0 * aa0 * (fx * fx + fy * fy + fz * fz - ll)
                if disc >= 0.0:
                    t = (-bb + _sqrt(disc)) / (2.0 * aa0)
                    if t_at - 1e-12 <= t <= 1.0 + 1e-9:
                        if t > 1.0:
                            t = 1.0
                        elif t < 0.0:
                            t = 0.0
                        cx, cy, cz = ax0 + t * dx0, ay0 + t * dy0, az0 + t * dz0
                        t_at = t
                        found = True
        if not found and aa1 > 0.0:
            ex, ey, ez = bx - cx, by - cy, bz - cz
            if ex * ex + ey * ey + ez * ez >= ll - 1e-6 * (aa1 + ll):
                fx, fy, fz = ax1 - cx, ay1 - cy, az1 - cz
                bb = 2.0 * (fx * dx1 + fy * dy1 + fz * dz1)
                disc = bb * bb - 4.0 * aa1 * (fx * fx + fy * fy + fz * fz - ll)
                if disc >= 0.0:
                    t = (-bb + _sqrt(disc)) / (2.0 * aa1)
                    if (t_at - 1e-12 if seg == 1 else 0.0) <= t <= 1.0 + 1e-9:
                        if t > 1.0:
                            t = 1.0
                        elif t < 0.0:
                            t = 0.0
                        cx, cy, cz = ax1 + t * dx1, ay1 + t * dy1, az1 + t * dz1
                        seg, t_at = 1, t
                        found = True
        if not found:
            norm = _sqrt(aa1) if aa1 > 1e-24 else 1e-12
            cx, cy, cz = cx + dx1 / norm * length, cy + dy1 / norm * length, cz + dz1 / norm * length
            seg, t_at = 1, 1.0
        out.append((cx, cy, cz))
    return out


def _limb_joints(lengths, p0, m, nx, ny, nz, md):
    """Middle and end joints (world) of a limb with normalized vector ``n`` in parent frame
    ``m`` rooted at ``p0``, its middle joint off the axis in unit direction ``md`` (parent frame):
    :meth:`PoseDecoder._limb` with the swivel already turned into that direction.
    ``lengths``: an entry of :attr:`PoseDecoder.limbs`."""
    a, b, ab, lo, _, _ = lengths
    dx, dy, dz = nx * ab, ny * ab, nz * ab
    norm = _sqrt(dx * dx + dy * dy + dz * dz)
    if norm > 1e-12:
        ux, uy, uz = dx / norm, dy / norm, dz / norm
    else:
        ux = uy = uz = 0.0
    length = lo if norm < lo else (ab if norm > ab else norm)
    cos_a = (a * a + length * length - b * b) / (2.0 * a * length)
    cos_a = -1.0 if cos_a < -1.0 else (1.0 if cos_a > 1.0 else cos_a)
    ac, asn = a * cos_a, a * _sqrt(1.0 - cos_a * cos_a)
    mx, my, mz = md
    ex, ey, ez = ac * ux + asn * mx, ac * uy + asn * my, ac * uz + asn * mz
    ox, oy, oz = p0
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = m
    ux, uy, uz = ux * length, uy * length, uz * length
    return ((ox + m0 * ex + m1 * ey + m2 * ez, oy + m3 * ex + m4 * ey + m5 * ez, oz + m6 * ex + m7 * ey + m8 * ez),
            (ox + m0 * ux + m1 * uy + m2 * uz, oy + m3 * ux + m4 * uy + m5 * uz, oz + m6 * ux + m7 * uy + m8 * uz))


class PoseDecoder:
    """Decode single poses onto one skeleton in plain floats, for the per-frame path.

    :meth:`positions` returns the world positions (metres) of the canonical points -- on a
    character built of canonical joints, every joint -- with no NumPy call per frame except one
    ``tolist``. Same maths as :func:`canonical_targets` (tests check they agree).
    """

    def __init__(self, layout: BodyLayout, n_spine: int | None = None, n_neck: int | None = None):
        self.layout = layout
        self.leg_scale = layout.leg_scale
        self.spine_base = tuple(layout.spine_base_anat.tolist())
        self.neck_base = tuple(layout.neck_base_anat.tolist())
        self.clav = [tuple(v) for v in layout.clavicles_anat.tolist()]
        self.hips = [tuple(v) for v in layout.hips_anat.tolist()]
        self.spine_lengths = layout.spine_lengths.tolist()
        self.neck_lengths = layout.neck_lengths.tolist()
        self.spine_length, self.neck_length = layout.spine_length, layout.neck_length
        self.clavicle = layout.clavicle.tolist()
        self.a, self.b = layout.limb_a.tolist(), layout.limb_b.tolist()
        self.hand, self.foot, self.toe = layout.hand.tolist(), layout.foot.tolist(), layout.toe.tolist()
        self.head_top = layout.head_top
        p = layout.points
        self.spine_joints, self.neck_joints = layout.spine_chain, layout.neck_chain
        self.side_joints = [tuple(p[f"{side}_{name}"] for name in
                                  ("clavicle", "shoulder", "elbow", "wrist", "hand", "hip", "knee", "ankle", "toe"))
                            for side in SIDES]
        self.toe_tips = [p.get(f"{side}_toe_tip", -1) for side in SIDES]
        self.head_top_joint = p.get("head_top", -1)
        self.pelvis = p["pelvis"]
        self.primary = [tuple(v) for v in _SWIVEL_PRIMARY.tolist()]
        self.fallback = [tuple(v) for v in _SWIVEL_FALLBACK.tolist()]
        self.sides = [(self.side_joints[s], self.clav[s], self.clavicle[s], self.hips[s], self.hand[s],
                       self.foot[s], self.toe[s], self.toe_tips[s]) for s in (0, 1)]
        self.limbs = [(a, b, a + b, max(abs(a - b), 1e-9), self.primary[k], self.fallback[k])
                      for k, (a, b) in enumerate(zip(self.a, self.b))]
        self._packed: tuple[int, np.ndarray] | None = None

    def _limb(self, k, p0, m, nx, ny, nz, swivel):
        """One limb in plain floats: (middle joint, end joint) world positions; see :func:`limb_decode`.
        The swivel is turned into the middle joint's direction off the axis, ``cos r + sin (u x r)``
        (``r`` the swivel reference, ``u`` the axis), and the joints placed by :func:`_limb_joints`."""
        lengths = self.limbs[k]
        ab, (rx, ry, rz), fallback = lengths[2], lengths[4], lengths[5]
        dx, dy, dz = nx * ab, ny * ab, nz * ab
        norm = _sqrt(dx * dx + dy * dy + dz * dz)
        if norm > 1e-12:
            ux, uy, uz = dx / norm, dy / norm, dz / norm
        else:
            ux = uy = uz = 0.0
        dot = rx * ux + ry * uy + rz * uz
        px, py, pz = rx - dot * ux, ry - dot * uy, rz - dot * uz
        pn = _sqrt(px * px + py * py + pz * pz)
        if pn < _SWIVEL_MIN_PERP:
            rx, ry, rz = fallback
            dot = rx * ux + ry * uy + rz * uz
            px, py, pz = rx - dot * ux, ry - dot * uy, rz - dot * uz
            pn = _sqrt(px * px + py * py + pz * pz)
        pn = 1.0 / (pn if pn > 1e-12 else 1e-12)
        px, py, pz = px * pn, py * pn, pz * pn
        cs, sn = _cos(swivel), _sin(swivel)
        md = (cs * px + sn * (uy * pz - uz * py), cs * py + sn * (uz * px - ux * pz), cs * pz + sn * (ux * py - uy * px))
        return _limb_joints(lengths, p0, m, nx, ny, nz, md)

    def row(self, clip: MIClip, frame: int) -> list[float]:
        """The packed floats of one frame (the clip is packed once and cached)."""
        if self._packed is None or self._packed[0] != id(clip):
            self._packed = (id(clip), pack(clip))
        return self._packed[1][frame].tolist()

    def positions(self, clip: MIClip, frame: int) -> dict[int, tuple[float, float, float]]:
        """Canonical joint index -> world position (m) for one frame of ``clip``."""
        return self.positions_from_row(self.row(clip, frame), clip.spine.shape[1], clip.neck.shape[1])

    def positions_from_row(self, r: list[float], n_spine: int, n_neck: int, mids=None) -> dict[int, tuple]:
        """Canonical joint index -> world position (m) from one packed frame ``r`` (see :func:`pack`).

        ``mids``: optionally, per limb (left arm, right arm, left leg, right leg), the unit
        direction (parent frame) of the middle joint off the limb's axis that the row's swivel
        gives, when the caller has it (a 3-tuple; anything else: computed from the swivel)."""
        ls = self.leg_scale
        root = (r[0] * ls, r[1] * ls, r[2] * ls)
        fp = r[3:12]
        fc = mm(fp, r[12:21])
        p0, p1, p2, p3, p4, p5, p6, p7, p8 = fp
        c0, c1, c2, c3, c4, c5, c6, c7, c8 = fc
        i = 21
        out = {self.pelvis: root}
        if n_spine == 3:
            spine = _walk3(_add(root, fp, *self.spine_base), fp, r, i, self.spine_length, self.spine_lengths)
        else:
            spine = _walk(_add(root, fp, *self.spine_base), fp, r, i, n_spine, self.spine_length, self.spine_lengths)
        i += 3 * n_spine
        out.update(zip(self.spine_joints, spine))
        chest = spine[-1]
        if n_neck == 3:
            neck = _walk3(_add(chest, fc, *self.neck_base), fc, r, i, self.neck_length, self.neck_lengths)
        else:
            neck = _walk(_add(chest, fc, *self.neck_base), fc, r, i, n_neck, self.neck_length, self.neck_lengths)
        i += 3 * n_neck
        out.update(zip(self.neck_joints, neck))
        if self.head_top_joint >= 0:
            h = i + 40
            out[self.head_top_joint] = _add(neck[-1], fc, r[h], r[h + 1], r[h + 2], self.head_top)
        kx, ky, kz = chest
        rx, ry, rz = root
        limb = self._limb
        for s, (joints, (ax, ay, az), clav_len, (hx, hy, hz), hand_len, foot_len, toe_len, tip) in enumerate(self.sides):
            j_clav, j_sh, j_el, j_wr, j_hand, j_hip, j_kn, j_an, j_toe = joints
            start = (kx + c0 * ax + c1 * ay + c2 * az, ky + c3 * ax + c4 * ay + c5 * az, kz + c6 * ax + c7 * ay + c8 * az)
            c = i + 3 * s
            x, y, z = r[c] * clav_len, r[c + 1] * clav_len, r[c + 2] * clav_len
            shoulder = (start[0] + c0 * x + c1 * y + c2 * z, start[1] + c3 * x + c4 * y + c5 * z,
                        start[2] + c6 * x + c7 * y + c8 * z)
            arm, leg = i + 6 + 3 * s, i + 12 + 3 * s
            hip = (rx + p0 * hx + p1 * hy + p2 * hz, ry + p3 * hx + p4 * hy + p5 * hz, rz + p6 * hx + p7 * hy + p8 * hz)
            if mids is None:
                elbow, wrist = limb(s, shoulder, fc, r[arm], r[arm + 1], r[arm + 2], r[i + 18 + s])
                knee, ankle = limb(2 + s, hip, fp, r[leg], r[leg + 1], r[leg + 2], r[i + 20 + s])
            else:
                md = mids[s]
                if type(md) is tuple:
                    elbow, wrist = _limb_joints(self.limbs[s], shoulder, fc, r[arm], r[arm + 1], r[arm + 2], md)
                else:
                    elbow, wrist = limb(s, shoulder, fc, r[arm], r[arm + 1], r[arm + 2], r[i + 18 + s])
                md = mids[2 + s]
                if type(md) is tuple:
                    knee, ankle = _limb_joints(self.limbs[2 + s], hip, fp, r[leg], r[leg + 1], r[leg + 2], md)
                else:
                    knee, ankle = limb(2 + s, hip, fp, r[leg], r[leg + 1], r[leg + 2], r[i + 20 + s])
            h = i + 22 + 3 * s
            x, y, z = r[h] * hand_len, r[h + 1] * hand_len, r[h + 2] * hand_len
            out[j_hand] = (wrist[0] + c0 * x + c1 * y + c2 * z, wrist[1] + c3 * x + c4 * y + c5 * z,
                           wrist[2] + c6 * x + c7 * y + c8 * z)
            f_ = i + 28 + 3 * s
            x, y, z = r[f_] * foot_len, r[f_ + 1] * foot_len, r[f_ + 2] * foot_len
            toe_p = (ankle[0] + p0 * x + p1 * y + p2 * z, ankle[1] + p3 * x + p4 * y + p5 * z,
                     ankle[2] + p6 * x + p7 * y + p8 * z)
            out[j_clav] = start
            out[j_sh] = shoulder
            out[j_el] = elbow
            out[j_wr] = wrist
            out[j_hip] = hip
            out[j_kn] = knee
            out[j_an] = ankle
            out[j_toe] = toe_p
            if tip >= 0:
                t = i + 34 + 3 * s
                x, y, z = r[t] * toe_len, r[t + 1] * toe_len, r[t + 2] * toe_len
                out[tip] = (toe_p[0] + p0 * x + p1 * y + p2 * z, toe_p[1] + p3 * x + p4 * y + p5 * z,
                            toe_p[2] + p6 * x + p7 * y + p8 * z)
        return out
