"""The coverage grid (issue 20): per kind and actor, which targets some clip's box holds."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vrfighter.motion.coverage import coverage
from vrfighter.motion.database import build_database
from vrfighter.motion.strikes import KINDS


@pytest.fixture(scope="module")
def db(mocap_dir):
    return build_database(mocap_dir, takes=["hdm05/asf_amc/HDM_bk_kickLFront1Reps_010_120.amc",
                                            "cmu-mocap/bvh/135_04.bvh"])


def test_the_grid_counts_the_boxes_that_hold_each_target(db):
    cov = coverage(db, margin=0.05)
    assert cov.clips.shape == (len(KINDS), len(db.actors), len(cov.heights), len(cov.distances))
    # recount a few cells by hand
    for k, a, i, j in [(2, 0, 8, 4), (3, 1, 10, 6), (0, 1, 14, 3), (1, 0, 5, 5)]:
        target = np.array([0.0, cov.heights[i], cov.distances[j]])
        held = [c for c in db.clips if c.kind == KINDS[k] and c.actor == a
                and np.all(target >= c.box[0] - 0.05) and np.all(target <= c.box[1] + 0.05)]
        assert cov.clips[k, a, i, j] == len(held)
        assert cov.mirrored[k, a, i, j] == sum(c.mirrored for c in held)
    assert (cov.mirrored <= cov.clips).all() and cov.covered.any()
    json.dumps(cov.to_json())


def test_mirrors_add_the_other_side(db):
    """HDM05's actor only kicks with the left leg: its right kicks are all mirrored clips,
    covering exactly the targets its left kicks cover at the mirrored lateral offset."""
    hdm = db.actor_index(next(a.name for a in db.actors if a.name.startswith("hdm05:")))
    left, right = KINDS.index("left_kick"), KINDS.index("right_kick")
    a = coverage(db, lateral=0.15)
    b = coverage(db, lateral=-0.15)
    assert a.covered[right, hdm].any()
    assert not a.covered_by_captured[right, hdm].any()
    np.testing.assert_array_equal(a.clips[right, hdm], b.clips[left, hdm])
    assert 0.0 < a.share("right_kick") <= 1.0
