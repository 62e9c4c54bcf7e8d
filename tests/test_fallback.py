"""Fallback selections (issue 20): when no hit box holds a reachable target, the strike chosen
(nearest approach, best score) still hits within 1 cm after adaptation."""

from __future__ import annotations

import numpy as np
import pytest

from vrfighter.calibration.library import CHARACTERS_FILE
from vrfighter.motion.adaptation import Adapter
from vrfighter.motion.characters import load_characters
from vrfighter.motion.dbcache import open_database
from vrfighter.motion.retrieval import Request, Retriever, SearchParams, guard_pose

DT = 1 / 120


@pytest.fixture(scope="module")
def world(mocap_dir, tmp_path_factory):
    db = open_database(mocap_dir, tmp_path_factory.mktemp("fallback") / "db.npz")
    chars = load_characters(CHARACTERS_FILE)
    # boxes shrunk by 1 m: no box holds any target, every search is a fallback
    return db, chars, Retriever(db, chars, SearchParams(margin=-1.0)), Retriever(db, chars), guard_pose(db)


@pytest.mark.parametrize("name,limb,target", [
    ("man", "right_hand", (-0.15, 1.55, 0.50)),
    ("man", "left_hand", (0.15, 1.45, 0.45)),
    ("child", "right_hand", (-0.10, 1.05, 0.35)),
    ("tall", "right_foot", (-0.10, 1.10, 0.70)),
])
def test_a_fallback_selection_hits_a_reachable_target_within_1cm(world, name, limb, target):
    db, chars, no_box, _, guard = world
    ad = Adapter(chars[name], guard)
    for _ in range(3):
        ad.step(DT)
    request = Request.make(limb, target)
    pose = ad.current_pose()
    distance, length = no_box.reach(pose, chars[name], request)
    assert distance <= length and no_box.within_reach(pose, chars[name], request)  # reachable
    sel = no_box.search(pose, chars[name], request)
    assert sel.fallback and "no hit box" in sel.reason and sel.kind == request.kind
    reference = no_box.exhaustive(pose, chars[name], request)
    assert reference.fallback and sel.score <= reference.score * 1.01
    ad.strike_selection(sel, db)
    frames = 0
    while (ad.strike_state is not None or ad._prev is not None) and frames < 1500:
        pose_out = ad.step(DT)
        assert np.isfinite(pose_out.array()).all()
        frames += 1
    assert len(ad.hits) == 1
    assert ad.hits[0].error < 0.01, (name, limb, target, ad.hits[0].error)


def test_reach_is_the_limb_length_from_its_proximal_joint(world):
    _, chars, _, retriever, guard = world
    near = Request.make("right_hand", (-0.15, 1.45, 0.35))
    far = Request.make("right_hand", (-0.15, 1.45, 1.60))
    d_near, length = retriever.reach(guard, chars["man"], near)
    d_far, same = retriever.reach(guard, chars["man"], far)
    assert length == same and 0.4 < length < 0.9 and d_near < d_far
    assert retriever.within_reach(guard, chars["man"], near)
    assert not retriever.within_reach(guard, chars["man"], far)
