"""Simulated head motion: determinism, plausible ranges, dodges, bounded walk, CSV replay."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vrfighter.sim.head_motion import (STANDING_HEAD_M, Dodge, HeadTrack, HeadTrackError, RandomWalk,
                             ScriptedDodge, StandingSway, Volume, format_head_csv, head_rotation,
                             motion_from_name, parse_head_csv, read_head_csv, sample, write_head_csv)

TIMES = np.arange(0.0, 20.0, 1.0 / 60.0)


def assert_rotations(rotations):
    eye = np.broadcast_to(np.eye(3), rotations.shape)
    assert np.allclose(rotations @ np.swapaxes(rotations, -1, -2), eye, atol=1e-12)
    assert np.allclose(np.linalg.det(rotations), 1.0, atol=1e-12)


@pytest.mark.parametrize("make", [lambda s: StandingSway(seed=s), lambda s: ScriptedDodge(base=StandingSway(seed=s)),
                                  lambda s: RandomWalk(seed=s)], ids=["sway", "dodge", "walk"])
def test_models_are_deterministic_pure_functions_of_time(make):
    a_pos, a_rot = sample(make(7), TIMES)
    b = make(7)
    b_pos, b_rot = sample(b, TIMES[::-1])      # a fresh model asked in reverse order
    assert np.array_equal(a_pos, b_pos[::-1]) and np.array_equal(a_rot, b_rot[::-1])
    c_pos, _ = sample(make(8), TIMES)
    assert not np.allclose(a_pos, c_pos)
    assert_rotations(a_rot)


def test_sway_is_small_and_around_the_standing_head():
    pos, rot = sample(StandingSway(seed=3), TIMES)
    dev = pos - np.array(STANDING_HEAD_M)
    rms = np.sqrt(np.mean(dev ** 2, axis=0))
    assert np.all(rms < [0.02, 0.006, 0.02]) and np.all(rms > [0.002, 0.0005, 0.002])
    assert np.abs(dev).max() < 0.05
    angles = np.degrees(np.arccos(np.clip(rot[:, 2, 2], -1, 1)))   # tilt of the body Z axis
    assert angles.max() < 10.0
    # continuity at 60 Hz: no step above 5 mm
    assert np.abs(np.diff(pos, axis=0)).max() < 0.005


def test_dodges_move_the_head_the_scripted_way():
    script = (Dodge("left", 1.0, distance_m=0.25), Dodge("right", 3.0, distance_m=0.25),
              Dodge("duck", 4.2, distance_m=0.30))
    quiet = StandingSway(sway_rms_m=(0, 0, 0), angle_rms_deg=(0, 0, 0))
    motion = ScriptedDodge(script, cycle_s=6.0, base=quiet)
    rest = motion.pose(0.5)
    assert np.allclose(rest.position, STANDING_HEAD_M) and np.allclose(rest.rotation, np.eye(3))
    left = motion.pose(1.0 + 0.25 + 0.2)                           # holding the left dodge
    assert left.position[0] == pytest.approx(-0.25, abs=1e-9)
    assert left.rotation[0, 1] < -0.2                              # top of the head tilts to -X
    right = motion.pose(3.45)
    assert right.position[0] == pytest.approx(0.25, abs=1e-9)
    duck = motion.pose(4.65)
    assert duck.position[1] == pytest.approx(STANDING_HEAD_M[1] - 0.30, abs=1e-9)
    assert duck.position[0] == pytest.approx(0.0, abs=1e-12)
    nose = duck.rotation @ np.array([0.0, 0.0, -1.0])
    assert nose[1] < -0.1                                          # looking down
    # the cycle repeats, and the movement is smooth (velocity bounded, no jumps)
    assert np.allclose(motion.pose(7.45).position, left.position)
    pos, _ = sample(motion, np.arange(0, 12, 1 / 300))           # across the wrap at 6 s
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=1) * 300
    assert speed.max() < 3.0 and speed.max() > 1.0


def test_dodge_rejects_unknown_kind_and_scripts_overrunning_the_cycle():
    with pytest.raises(ValueError, match="left, right, duck"):
        Dodge("jump", 0.0)
    with pytest.raises(ValueError, match="does not fit"):
        ScriptedDodge((Dodge("duck", 5.0),), cycle_s=6.0)


def test_random_walk_stays_inside_its_volume_and_wanders():
    volume = Volume((-0.4, 1.5, 1.6), (0.4, 1.8, 2.4))
    walk = RandomWalk(volume, seed=11)
    pos, rot = sample(walk, np.arange(0, 120, 0.05))
    assert all(volume.contains(p, tol=1e-12) for p in pos)
    span = pos.max(axis=0) - pos.min(axis=0)
    assert np.all(span > [0.3, 0.1, 0.3])
    yaw = np.degrees(np.arctan2(rot[:, 0, 2], rot[:, 2, 2]))
    assert np.abs(yaw).max() <= 30.0 + 1e-9


def test_head_rotation_conventions():
    # positive yaw turns the wearer (looking along -Z) to the left (-X)
    nose = head_rotation(math.radians(30), 0, 0) @ [0, 0, -1]
    assert nose[0] < 0
    nose = head_rotation(0, math.radians(20), 0) @ [0, 0, -1]
    assert nose[1] > 0


def test_head_csv_round_trip_and_interpolation(tmp_path):
    times = np.array([0.0, 0.5, 1.0])
    positions = np.array([[0, 1.6, 2.0], [0.1, 1.7, 2.1], [0.2, 1.6, 2.0]])
    rotations = Rotation.from_euler("y", [[0], [40], [80]], degrees=True).as_matrix()
    path = tmp_path / "head.csv"
    write_head_csv(path, times + 10.0, positions, rotations)        # time origin is arbitrary
    track = read_head_csv(path)
    assert track.duration == pytest.approx(1.0)
    p = track.pose(0.25)
    assert np.allclose(p.position, [0.05, 1.65, 2.05], atol=1e-6)
    yaw = Rotation.from_matrix(p.rotation).as_euler("YXZ", degrees=True)[0]
    assert yaw == pytest.approx(20.0, abs=1e-4)
    assert np.allclose(track.pose(5.0).position, positions[-1], atol=1e-6)     # holds the end
    looped = read_head_csv(path, loop=True)
    assert np.allclose(looped.pose(1.25).position, track.pose(0.25).position)
    # extra columns are ignored, order is free
    text = "fr,qw,qx,qy,qz,time_s,z_m,y_m,x_m\n1,1,0,0,0,0,2,1.6,0\n2,1,0,0,0,1,2,1.6,0.5\n"
    assert parse_head_csv(text).pose(0.5).position == pytest.approx([0.25, 1.6, 2.0])


@pytest.mark.parametrize("text, match", [
    ("", "no header"),
    ("time_s,x_m\n", "lacks column"),
    ("time_s,x_m,y_m,z_m,qw,qx,qy,qz\n", "no samples"),
    ("time_s,x_m,y_m,z_m,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n0,0,0,0,1,0,0,0\n", ":3: time"),
    ("time_s,x_m,y_m,z_m,qw,qx,qy,qz\n0,a,0,0,1,0,0,0\n", ":2: not a number"),
    ("time_s,x_m,y_m,z_m,qw,qx,qy,qz\n0,0,0,0,0,0,0,0\n", "zero quaternion"),
    ("time_s,x_m,y_m,z_m,qw,qx,qy,qz\n0,0,0\n", "3 values"),
    ("time_s,x_m,y_m,z_m,qw,qx,qy,qz\n0,nan,0,0,1,0,0,0\n", "finite"),
])
def test_head_csv_errors_name_the_line(text, match):
    with pytest.raises(HeadTrackError, match=match):
        parse_head_csv(text, source="f.csv")


def test_motion_from_name(tmp_path):
    assert isinstance(motion_from_name("sway"), StandingSway)
    assert isinstance(motion_from_name("dodge"), ScriptedDodge)
    assert isinstance(motion_from_name("walk"), RandomWalk)
    path = tmp_path / "h.csv"
    path.write_text(format_head_csv([0, 1], [[0, 1.6, 2], [0, 1.7, 2]], [np.eye(3)] * 2))
    assert isinstance(motion_from_name(str(path)), HeadTrack)
    with pytest.raises(FileNotFoundError, match="sway, dodge, walk"):
        motion_from_name(str(tmp_path / "missing.csv"))
