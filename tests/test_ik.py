"""motion.ik: analytic limb reach, body-group CCD, balance (plain floats, synthetic geometry)."""

from __future__ import annotations

import math

from vrfighter.geom.mat3 import IDENTITY, mv
from vrfighter.geom.rotation import axis_angle
from vrfighter.motion import ik

FRAME = IDENTITY


def test_limb_reach_lands_on_a_reachable_target():
    n, reached, miss = ik.limb_reach((0.0, 1.4, 0.0), FRAME, (0.1, 1.5, 0.4), 0.3, 0.25)
    assert reached and miss == 0.0
    d = tuple(v * 0.55 for v in n)
    assert math.dist(d, (0.1, 0.1, 0.4)) < 1e-12


def test_limb_reach_points_at_an_unreachable_target_at_full_reach():
    n, reached, miss = ik.limb_reach((0.0, 0.0, 0.0), FRAME, (0.0, 0.0, 2.0), 0.3, 0.25)
    assert not reached and abs(miss - (2.0 - ik.REACH * 0.55)) < 1e-12
    assert abs(math.hypot(*n) - ik.REACH) < 1e-12 and n[2] > 0 and abs(n[0]) < 1e-12


def test_limb_reach_in_a_rotated_parent_frame():
    r = axis_angle((0.0, 1.0, 0.0), 0.7)
    n, reached, _ = ik.limb_reach((0.0, 0.0, 0.0), r, (0.2, 0.1, 0.3), 0.3, 0.25)
    assert reached
    world = mv(r, tuple(v * 0.55 for v in n))
    assert math.dist(world, (0.2, 0.1, 0.3)) < 1e-12


def test_groups_bring_the_limb_root_within_reach_with_the_smallest_rotation():
    shoulder = (0.2, 1.4, 0.0)
    target = (0.2, 1.4, 0.75)          # 0.75 m ahead, arm reaches 0.55
    groups = [ik.Group("clavicle", (0.05, 1.38, 0.0), math.radians(25)),
              ik.Group("spine", (0.0, 1.0, 0.0), math.radians(30)),
              ik.Group("pelvis", (0.0, 0.9, 0.0), math.radians(25))]
    carried = {"root": (0.0, 0.9, 0.0)}
    s, reached, passes = ik.reach_with_groups(shoulder, target, ik.REACH * 0.55, groups, carried)
    assert reached and passes <= 4
    assert math.dist(s, target) <= ik.REACH * 0.55 + 1e-9
    assert abs(math.dist(s, target) - ik.REACH * 0.55) < 1e-6      # no more than needed
    assert groups[0].used > 0 and all(g.used <= g.limit + 1e-12 for g in groups)


def test_groups_stop_without_progress_on_an_unreachable_target():
    groups = [ik.Group("spine", (0.0, 1.0, 0.0), math.radians(30))]
    s, reached, _ = ik.reach_with_groups((0.2, 1.4, 0.0), (0.0, 1.4, 5.0), 0.55, groups, {})
    assert not reached and all(math.isfinite(v) for v in s)
    assert groups[0].used <= groups[0].limit + 1e-12


def test_balance_shift_brings_the_centre_of_mass_over_the_support():
    assert ik.balance_shift((0.0, 1.0, 0.05), [(0.0, 0.1, 0.0)], 0.1) == (0.0, 0.0)
    dx, dz = ik.balance_shift((0.0, 1.0, 0.5), [(-0.1, 0.1, 0.0), (0.1, 0.1, 0.0)], 0.1)
    assert abs(dx) < 1e-12 and abs(dz + 0.4) < 1e-12
    com = ik.center_of_mass({0: (0.0, 0.0, 0.0), 1: (1.0, 0.0, 0.0)}, [(0, 1.0), (1, 3.0)])
    assert abs(com[0] - 0.75) < 1e-12
