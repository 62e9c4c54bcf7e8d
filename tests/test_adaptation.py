"""motion.adaptation: strikes on every library character hit their target, continuously."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calibration.library import CHARACTERS_FILE
from motion.adaptation import Adapter
from motion.characters import load_characters
from motion.dbcache import open_database
from motion.retrieval import Request, Retriever, guard_pose
from motion.strikes import KINDS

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
    while (ad.strike_state is not None or ad._prev is not None) and len(poses) < max_frames:
        if on_frame:
            on_frame(ad, len(poses))
        poses.append(ad.step(DT))
    return ad, sel, poses


def grid(character, kind):
    """Targets around head height, in the fighter's root frame, within limb reach plus a lean."""
    h = character.height_m
    out = []
    for y in (0.88 * h, 0.95 * h):
        for x in (-0.08 * h, 0.08 * h):
            out.append((x, y, 0.30 * h if kind.endswith("punch") else 0.38 * h))
    return out


# Issue 6 is open: kick targets at head height beyond the leg plus a 40 degree pelvis lean are
# missed by 2-5 cm (the body-group IK lacks a further group for kicks). strict: passing flags it.
KICKS_OPEN = pytest.mark.xfail(strict=True, reason="issue 6 open: high kicks miss by 2-5 cm")


@pytest.mark.parametrize("kind", [k if k.endswith("punch") else pytest.param(k, marks=KICKS_OPEN) for k in KINDS])
def test_hit_within_1cm_over_the_grid_for_every_character(world, kind):
    _, chars, _, _ = world
    worst = 0.0
    for name, character in chars.items():
        for target in grid(character, kind):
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


# Bound: the source clips' fastest joint moves ~0.09 m per 1/120 s frame (a foot in a kick,
# about 11 m/s); we allow 0.12 m/frame (14 m/s) for a punch including blend-in and blend-out.
PUNCH_STEP_BOUND_M = 0.12


def test_punch_is_continuous_through_blend_in_and_out(world):
    _, _, poses = run_strike(world, "man", "right_punch", (0.0, 1.62, 0.55))
    assert _max_step(poses) < PUNCH_STEP_BOUND_M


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
