"""motion.adaptation: strikes on every library character hit their target, continuously."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vrfighter.calibration.library import CHARACTERS_FILE
from vrfighter.motion.adaptation import Adapter, Body, guard_loop
from vrfighter.motion.characters import load_characters
from vrfighter.motion.dbcache import open_database
from vrfighter.motion.retrieval import Request, Retriever, guard_pose
from vrfighter.motion.strikes import KINDS

DT = 1 / 120
LIMB = {"left_punch": "left_hand", "right_punch": "right_hand", "left_kick": "left_foot",
        "right_kick": "right_foot"}


@pytest.fixture(scope="session")
def world(mocap_dir, tmp_path_factory):
    db = open_database(mocap_dir, tmp_path_factory.mktemp("adapt") / "db.npz")
    chars = load_characters(CHARACTERS_FILE)
    return db, chars, Retriever(db, chars), guard_pose(db)


def run_strike(world, name, kind, target, *, mode="fixed", on_frame=None, max_frames=1500):
    db, chars, retriever, guard = world
    ad = Adapter(chars[name], guard)
    for _ in range(3):
        ad.step(DT)
    sel = retriever.search(ad.current_pose(), chars[name], Request.make(LIMB[kind], target))
    ad.strike_selection(sel, db, mode=mode)
    poses = []
    while ad.playing and len(poses) < max_frames:
        if on_frame:
            on_frame(ad, len(poses))
        poses.append(ad.step(DT))
    return ad, sel, poses


KICK_ZONE_LEGS = 1.45
"""A kick target is in the zone when it lies within this many leg lengths (hip to ankle) of
the kicking hip in the guard pose."""


def guard_hip(world, name, side):
    """The ``side`` hip of character ``name`` in its guard pose, in the fighter's root frame, and
    that leg's length."""
    _, chars, _, guard = world
    ad = Adapter(chars[name], guard)
    pose = ad.step(DT)
    (ox, oz), (fx, fz) = ad.root_frame()
    x, y, z = pose.positions[ad.body.points[f"{side}_hip"]]
    k = 2 if side == "left" else 3
    return (fz * (x - ox) - fx * (z - oz), y, fx * (x - ox) + fz * (z - oz)), ad.body.limb_a[k] + ad.body.limb_b[k]


def grid(character, kind, hip=None):
    """Targets around head height, in the fighter's root frame, within limb reach plus a lean.

    Punches: two heights (0.88 and 0.95 of the height) by two sides (+-0.08 h), 0.30 h ahead.
    Kicks: the same at 0.38 h ahead, but a kick target must also be in the zone "leg plus a
    lean" (``hip``: the kicking hip and leg length, see :func:`guard_hip`): within
    :data:`KICK_ZONE_LEGS` leg lengths of the kicking hip. On every library character but one
    the head-height targets are within 1.33 leg lengths. ``short-legs`` (legs of 0.42 of its
    height instead of 0.49) would need its ankle 1.37-1.54 leg lengths from the hip at head
    height: with the support leg straight, the pelvis at its 40 degree lean and the body shifted
    over the support foot, the top row stays 1-3 cm short. Its targets beyond the zone are
    lowered (x and z kept) onto the zone's boundary, i.e. to the highest the leg reaches with a
    lean; its lower row (1.37-1.41 leg lengths) is kept as is.
    """
    h = character.height_m
    out = []
    for y in (0.88 * h, 0.95 * h):
        for x in (-0.08 * h, 0.08 * h):
            z = 0.30 * h if kind.endswith("punch") else 0.38 * h
            if hip is not None:
                (hx, hy, hz), leg = hip
                r = KICK_ZONE_LEGS * leg
                if math.dist((x, y, z), (hx, hy, hz)) > r:
                    y = hy + math.sqrt(max(0.0, r * r - (x - hx) ** 2 - (z - hz) ** 2))
            out.append((x, y, z))
    return out


def grid_of(world, name, kind):
    character = world[1][name]
    hip = guard_hip(world, name, kind.split("_")[0]) if kind.endswith("kick") else None
    return grid(character, kind, hip)


@pytest.mark.parametrize("kind", KINDS)
def test_hit_within_1cm_over_the_grid_for_every_character(world, kind):
    _, chars, _, _ = world
    worst = 0.0
    for name, character in chars.items():
        for target in grid_of(world, name, kind):
            ad, _, poses = run_strike(world, name, kind, target)
            assert len(ad.hits) == 1, (name, target)
            hit = ad.hits[0]
            assert hit.error < 0.01, (name, kind, target, hit.error, hit.groups)
            assert all(np.isfinite(p.array()).all() for p in poses)
            worst = max(worst, hit.error)
    assert worst < 0.01


def test_unreachable_target_points_at_it_without_nan(world):
    ad, _, poses = run_strike(world, "child", "right_punch", (0.0, 1.1, 2.5))
    hit = ad.hits[0]
    assert not hit.reached and hit.error > 0.5
    pose = next(p for p in poses if p.hit)
    pts = pose.positions
    pnt = ad.body.points
    shoulder, elbow, wrist = (np.array(pts[pnt[f"right_{j}"]]) for j in ("shoulder", "elbow", "wrist"))
    to_target = np.array(hit.target) - shoulder
    arm = wrist - shoulder
    assert np.dot(arm, to_target) / np.linalg.norm(arm) / np.linalg.norm(to_target) > 0.999
    assert all(np.isfinite(p.array()).all() for p in poses)
    assert pose.groups  # the body groups were tried


def _max_step(poses):
    a = np.stack([p.array() for p in poses])
    return float(np.linalg.norm(np.diff(a, axis=0), axis=-1).max())


# Bound: retargeted to "man", the source clips' fastest joint moves 0.109 m per 1/120 s frame
# (a toe tip in a kick, 13 m/s; 90% of the clips stay under 0.091 m); we allow 0.12 m/frame
# (14.4 m/s) for every strike kind including blend-in, blend-out and a character switch.
PUNCH_STEP_BOUND_M = 0.12
STEP_BOUND_M = 0.12
CONTINUITY_TARGETS = {"left_punch": (0.0, 1.62, 0.5), "right_punch": (0.0, 1.62, 0.55),
                      "left_kick": (0.0, 1.4, 0.65), "right_kick": (0.0, 1.4, 0.65)}
# This left punch once popped its left knee 0.22 m on the first frame of the blend-out: the
# balance shift was applied after the foot pins were taken (a pin landed off the drawn foot) and
# rode twice on the faded-out clip. Now the shift is carried from frame to frame before pins.


def test_punch_is_continuous_through_blend_in_and_out(world):
    _, _, poses = run_strike(world, "man", "right_punch", (0.0, 1.62, 0.55))
    assert _max_step(poses) < PUNCH_STEP_BOUND_M


@pytest.mark.parametrize("switch", [False, True], ids=["plain", "switch"])
@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_is_continuous_through_blend_in_out_and_switch(world, kind, switch):
    _, chars, _, _ = world

    def on(ad, k):
        if switch and k == 20:
            ad.switch_character(chars["tall"])

    ad, _, poses = run_strike(world, "man", kind, CONTINUITY_TARGETS[kind], on_frame=on)
    assert ad.hits[0].error < 0.01
    assert _max_step(poses) < STEP_BOUND_M


@pytest.mark.parametrize("kind", KINDS)
def test_planted_feet_slide_less_than_1cm_during_the_strike(world, kind):
    held = []

    def watch(ad, k):      # planted: held, not releasing, not stepping (after the strike, see below)
        held.append({side: (pin, pin.point) for side, pin in ad._pins.items() if not pin.free and pin.step is None})

    ad, _, poses = run_strike(world, "man", kind, CONTINUITY_TARGETS[kind], on_frame=watch)
    p = ad.body.points
    worst = 0.0
    watch(ad, len(poses))
    for k in range(len(poses)):      # held[k]: before frame k, held[k + 1]: after it
        for side, (pin, point) in held[k + 1].items():
            if held[k].get(side, (None,))[0] is pin:     # planted through the whole frame
                name = ("left", "right")[side]
                a = poses[k].positions[p[f"{name}_ankle"]]
                worst = max(worst, math.dist(a, point))
    assert worst < 0.01


def test_idle_is_true_only_between_strikes(world):
    db, chars, retriever, guard = world
    ad = Adapter(chars["man"], guard)
    ad.step(DT)
    assert ad.idle
    sel = retriever.search(ad.current_pose(), chars["man"], Request.make("right_hand", (0.0, 1.62, 0.55)))
    ad.strike_selection(sel, db)
    assert not ad.idle
    seen_fade = False
    for _ in range(1500):
        ad.step(DT)
        if ad.strike_state is None and not ad.idle:
            seen_fade = True            # the blend-out to the guard
        if ad.idle:
            break
    assert ad.idle and seen_fade
    ad.switch_character(chars["tall"])
    assert not ad.idle
    for _ in range(200):
        ad.step(DT)
    assert ad.idle and ad.body.character.name == "tall"


def test_character_switch_mid_strike_is_continuous_and_still_hits(world):
    _, chars, _, _ = world

    def switch(ad, k):
        if k == 20:
            ad.switch_character(chars["tall"])

    ad, _, poses = run_strike(world, "man", "right_punch", (0.0, 1.62, 0.55), on_frame=switch)
    assert ad.body.character.name == "tall"
    assert _max_step(poses) < PUNCH_STEP_BOUND_M
    assert ad.hits[0].error < 0.01


def test_follow_mode_hits_a_target_moving_at_1_m_per_s(world):
    start = np.array([0.0, 1.62, 0.55])
    velocity = np.array([1.0, 0.0, 0.0])

    def move(ad, k):
        ad.set_target(ad.to_world(tuple(start + velocity * DT * (k + 1)), ad.root_frame0))

    db, chars, retriever, guard = world
    ad = Adapter(chars["man"], guard)
    ad.step(DT)
    ad.root_frame0 = ad.root_frame()
    sel = retriever.search(ad.current_pose(), chars["man"], Request.make("right_hand", tuple(start)))
    ad.strike_selection(sel, db, mode="follow")
    k = 0
    while ad.strike_state is not None and not ad.hits:
        move(ad, k)
        ad.step(DT)
        k += 1
    hit = ad.hits[0]
    moved = ad.to_world(tuple(start + velocity * DT * k), ad.root_frame0)
    assert math.dist(hit.target, moved) < 0.02        # the target did move...
    assert math.dist(hit.effector, moved) < 0.02      # ... and the fist followed it
    assert math.dist(moved, ad.to_world(tuple(start), ad.root_frame0)) > 0.1


def test_fixed_mode_ignores_target_updates(world):
    db, chars, retriever, guard = world
    ad = Adapter(chars["man"], guard)
    ad.step(DT)
    sel = retriever.search(ad.current_pose(), chars["man"], Request.make("right_hand", (0.0, 1.62, 0.55)))
    ad.strike_selection(sel, db)
    fixed = ad.strike_state.target
    ad.set_target((5.0, 5.0, 5.0))
    while not ad.hits:
        ad.step(DT)
    assert ad.hits[0].target == fixed and ad.hits[0].error < 0.01


def test_planted_feet_do_not_slide(world):
    slides = []
    pins = {}

    def watch(ad, k):
        for side, pin in ad._pins.items():
            if not pin.free:
                pins.setdefault(side, [])

    ad, _, poses = run_strike(world, "man", "left_punch", (0.0, 1.62, 0.5), on_frame=watch)
    # a foot that is pinned on two consecutive frames stays where it was
    p = ad.body.points
    a = np.stack([q.array() for q in poses])
    for side, name in ((0, "left"), (1, "right")):
        ankle = a[:, p[f"{name}_ankle"]]
        speed = np.linalg.norm(np.diff(ankle, axis=0), axis=-1)
        still = speed < 1e-4
        slides.append(float(speed[still].sum()) if still.any() else 0.0)
    assert max(slides) < 0.01


# The guard loop sways the pelvis about 1 cm and breathes over 2 s: its joints move well under
# 1 mm per frame; the balance settling of the first frames moves them at most BALANCE_SPEED
# (0.4 m/s: 3.3 mm per frame). Bound: 5 mm per frame, wraps included.
IDLE_STEP_BOUND_M = 0.005


@pytest.fixture(scope="module")
def loop(world):
    return guard_loop(world[0], seconds=2.0)


def test_guard_loop_is_continuous_with_planted_feet_over_5_s_of_idle(world, loop):
    _, chars, _, _ = world
    assert loop.n_frames > int(2.0 / DT)         # the period and the overlap faded at the wrap
    ad = Adapter(chars["man"], loop)
    poses, held = [], []
    for _ in range(int(round(5.0 / DT))):        # 2.5 loops: two wraps
        poses.append(ad.step(DT))
        held.append({side: pin.point for side, pin in ad._pins.items() if not pin.free})
        assert ad.idle
    assert _max_step(poses) < IDLE_STEP_BOUND_M
    p = ad.body.points
    a = np.stack([q.array() for q in poses])
    for side, name in ((0, "left"), (1, "right")):
        assert all(side in h for h in held)       # planted throughout
        ankle = a[:, p[f"{name}_ankle"]]
        assert float(np.linalg.norm(ankle - ankle[0], axis=-1).max()) < 0.01
        assert max(math.dist(q.positions[p[f"{name}_ankle"]], h[side]) for q, h in zip(poses, held)) < 0.01
    head = a[:, p["head"]]
    assert float(np.linalg.norm(head - head[0], axis=-1).max()) > 0.005     # it does move
    assert all(np.isfinite(q.array()).all() for q in poses)


def test_one_frame_guard_is_still_held(world):
    _, chars, _, guard = world
    ad = Adapter(chars["man"], guard)
    poses = [ad.step(DT) for _ in range(240)]
    late = np.stack([q.array() for q in poses[120:]])
    assert float(np.abs(late - late[0]).max()) < 1e-9        # settled and still


@pytest.mark.parametrize("kind,idle_s", [("right_punch", 0.7), ("left_kick", 1.9), ("left_punch", 3.1)])
def test_strike_started_mid_loop_hits_within_1cm(world, loop, kind, idle_s):
    db, chars, retriever, _ = world
    ad = Adapter(chars["man"], loop)
    for _ in range(int(round(idle_s / DT))):
        ad.step(DT)
    sel = retriever.search(ad.current_pose(), chars["man"], Request.make(LIMB[kind], CONTINUITY_TARGETS[kind]))
    ad.strike_selection(sel, db)
    poses = []
    while ad.playing and len(poses) < 1500:
        poses.append(ad.step(DT))
    assert len(ad.hits) == 1 and ad.hits[0].error < 0.01
    assert _max_step(poses) < STEP_BOUND_M
    for _ in range(240):                         # back in the loop afterwards
        poses.append(ad.step(DT))
    assert ad.idle and ad.layer.overlap > 0


def test_a_prepared_clip_plays_exactly_as_one_prepared_at_the_command(world):
    """Adapter.prepare (what the runtime's search thread does) gives the same frames; one made
    for another character is not used."""
    db, chars, retriever, guard = world
    target = (0.05, 1.45, 0.55)
    runs = []
    for how in ("command", "prepared", "other"):
        ad = Adapter(chars["woman"], guard)
        for _ in range(3):
            ad.step(DT)
        sel = retriever.search(ad.current_pose(), chars["woman"], Request.make("right_hand", target))
        prepared = None
        if how == "prepared":
            prepared = ad.prepare(db.clips[sel.clip_index])
            assert prepared.character == "woman" and len(prepared.rows) == db.clips[sel.clip_index].n_frames
        elif how == "other":
            prepared = ad.prepare(db.clips[sel.clip_index], Body(chars["tall"]))
        ad.strike_selection(sel, db, prepared=prepared)
        runs.append(np.array([ad.step(DT).array() for _ in range(60)]))
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])


# ----------------------------------------------------------------------------- every character
# Continuity over every library character: every grid target (head height, see :func:`grid`; it
# includes short-legs' top-row kicks, lowered onto the kick zone, and left punches that the
# retrieval answers with 30 fps clips of the bandai dataset-1), plain and with a switch to "tall"
# mid-strike (frame 20, in the approach), blend-in and blend-out included. Bound: STEP_BOUND_M
# (0.12 m per 1/120 s frame, 14.4 m/s) for every character. The source clips retargeted to each
# character move their fastest joint 0.071 (child), 0.097 (woman), 0.109 (man), 0.124 (tall),
# 0.112 (long-arms) and 0.107 (short-legs) m per frame: 0.12 is that plus a margin for all but
# "tall" (whose strikes, as measured, stay under 0.105 m).
_EVERY = ("child", "woman", "man", "tall", "long-arms", "short-legs")
_GRID_CASES = [(name, kind, i) for name in _EVERY for kind in KINDS for i in range(4)]


def _grid_case(world, name, kind, i, switch=None):
    _, chars, _, _ = world
    target = grid_of(world, name, kind)[i]

    def on(ad, k):
        if switch and k == 20:
            ad.switch_character(chars[switch])

    ad, sel, poses = run_strike(world, name, kind, target, on_frame=on)
    return ad, sel, poses


def _settle(ad, poses, frames=120):
    """Step ``ad`` on until it is idle (its feet walked back onto the guard's stance)."""
    for _ in range(frames):
        if ad.idle:
            break
        poses.append(ad.step(DT))
    return poses


def _guard_pelvis_height(world, name):
    _, chars, _, guard = world
    ad = Adapter(chars[name], guard)
    pose = ad.step(DT)
    return pose.positions[ad.body.points["pelvis"]][1]


@pytest.mark.parametrize("name,kind,i", _GRID_CASES, ids=[f"{n}-{k}-{i}" for n, k, i in _GRID_CASES])
def test_every_character_is_continuous_over_its_grid(world, name, kind, i):
    """... and settles back into its guard afterwards: the feet step onto the guard's stance
    (a kick that lands forward leaves them a lunge apart), the pelvis at the guard's height
    (it used to sink by up to 0.38 leg lengths between feet the guard could not reach)."""
    ad, _, poses = _grid_case(world, name, kind, i)
    assert len(ad.hits) == 1 and ad.hits[0].error < 0.01
    _settle(ad, poses)
    assert ad.idle
    assert _max_step(poses) < STEP_BOUND_M
    pelvis = poses[-1].positions[ad.body.points["pelvis"]][1]
    assert abs(pelvis - _guard_pelvis_height(world, name)) < 0.02


_TO_TALL = [(n, k, i) for n, k, i in _GRID_CASES if n != "tall"]


@pytest.mark.parametrize("name,kind,i", _TO_TALL, ids=[f"{n}-{k}-{i}" for n, k, i in _TO_TALL])
def test_every_character_is_continuous_through_a_switch_to_tall_mid_strike(world, name, kind, i):
    ad, _, poses = _grid_case(world, name, kind, i, switch="tall")
    _settle(ad, poses)
    assert ad.body.character.name == "tall" and ad.idle
    assert all(np.isfinite(p.array()).all() for p in poses)
    assert _max_step(poses) < STEP_BOUND_M


# A switch down mid-strike (frame 20) to a smaller character: the target (the bigger
# character's head height) may become unreachable, the body groups and the kick's rise then
# lean in at GROUP_RATE and RISE_SPEED at most, and the cross-fade to the guard turns the limb
# on its arc, the strike limb's elbow or knee moves at MIDDLE_JOINT_SPEED at most (a limb
# stretched onto a target beyond its reach would snap straight in a frame: 0.137 m for the tall
# right punch switched to the child), and after the strike the feet step onto the guard's stance
# (the guard, placed on the clip's last root, once stood 0.64 m ahead of the planted foot of the
# woman's right kick switched to the child: the pelvis sank to the floor, 0.306 m in a frame).
# The hit may then miss (the body cannot reach), but no joint jumps.
_SWITCH_DOWN_CASES = [(to, n, k, i) for to in ("child", "short-legs") for n, k, i in _GRID_CASES if n != to]


@pytest.mark.parametrize("to,name,kind,i", _SWITCH_DOWN_CASES, ids=[f"{to}-{n}-{k}-{i}" for to, n, k, i in _SWITCH_DOWN_CASES])
def test_every_character_is_continuous_through_a_switch_down_mid_strike(world, to, name, kind, i):
    ad, _, poses = _grid_case(world, name, kind, i, switch=to)
    _settle(ad, poses)
    assert ad.body.character.name == to and ad.idle
    assert len(ad.hits) == 1
    assert all(np.isfinite(p.array()).all() for p in poses)
    assert _max_step(poses) < STEP_BOUND_M


def test_the_grid_covers_a_30_fps_clip(world):
    """The left punches of the grid are answered (among others) by 30 fps clips, so the tests
    above cover the interpolated playback of a 30 fps clip at 120 Hz."""
    db = world[0]
    fps = {db.clips[_grid_case(world, "man", "left_punch", i)[1].clip_index].fps for i in range(4)}
    assert 30.0 in fps
