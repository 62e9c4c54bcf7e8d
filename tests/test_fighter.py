"""Fighter behaviour: reach bands, stepping, turning, strikes, queueing, tracking loss, modes,
character switches, with fake head states and times."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from vrfighter.calibration.library import CHARACTERS_FILE
from vrfighter.motion.characters import load_characters
from vrfighter.rig.head import HeadStatus
from vrfighter.rig.rigfile import load_rig
from vrfighter.runtime.app.commands import BusCommand
from vrfighter.runtime.app.fighter import (Fighter, FighterParams, FighterState, Reach, RootPose, guard_band,
                             limb_band, reach_of, wrap_angle)

DT = 1 / 60
HEAD = (0.0, 1.6, 1.0)


@dataclass
class Head:
    target: tuple
    status: object = HeadStatus.TRACKED


@pytest.fixture(scope="module")
def characters():
    return load_characters(CHARACTERS_FILE)


@pytest.fixture(scope="module")
def reaches(characters):
    return [reach_of(c) for c in characters.values()]


def cmd(name, argument=None, t=0.0):
    return BusCommand(name, argument, "api", t, "test")


def run(f, t0, t1, head=HEAD, status=HeadStatus.TRACKED, **kw):
    out = None
    for t in np.arange(t0, t1, DT):
        out = f.update(float(t), Head(head, status), **kw)
    return out


def settled(reaches, character="man", start=(0.0, 0.0, -1.0), **kw):
    f = Fighter(reaches, character, start_position=start, **kw)
    run(f, 0.0, 5.0)
    return f


def names(out):
    return [e.name for e in out.events]


# ---- reach -----------------------------------------------------------------------------------

def test_reach_is_the_pelvis_to_hit_point_chain(characters):
    man = reach_of(characters["man"])
    from vrfighter.motion.bodymap import find_body_map
    from vrfighter.motion.characters import build_skeleton
    from vrfighter.motion.morphology import measure
    sk = build_skeleton(characters["man"])
    chains = measure(sk, find_body_map(sk)).chain_lengths
    assert man.chains["right_punch"] == pytest.approx(chains["right_wrist"])
    assert man.chains["left_kick"] == pytest.approx(chains["left_ankle"])
    assert man.pelvis_height == pytest.approx(characters["man"].pelvis_height)


def test_bands_follow_the_body(reaches):
    by = {r.character: r for r in reaches}
    p = FighterParams()
    near, far = limb_band(by["man"], "right_punch", 1.6, p)
    r = 0.9 * by["man"].chains["right_punch"]
    assert far == pytest.approx(math.sqrt(r * r - (1.6 - by["man"].pelvis_height) ** 2))
    assert near == pytest.approx(max(0.45, 0.5 * far))
    assert limb_band(by["child"], "right_kick", 1.6, p) is None      # a child cannot kick that high
    assert guard_band(by["tall"], 1.6, p)[1] > guard_band(by["child"], 1.6, p)[1]
    assert guard_band(by["long-arms"], 1.6, p)[1] > guard_band(by["man"], 1.6, p)[1] - 1e-9
    # out of reach even for the punches: as close as allowed
    assert guard_band(by["child"], 2.5, p)[0] == pytest.approx(p.min_distance_m)
    # the rig's band narrows the reach band when they overlap
    wide = guard_band(by["tall"], 1.1, FighterParams())
    narrowed = guard_band(by["tall"], 1.1, FighterParams(distance_band_m=(0.8, 1.6)))
    assert wide[0] < 0.8 < wide[1] - 0.1
    assert narrowed[0] == pytest.approx(0.8) and narrowed[1] == pytest.approx(wide[1])
    # ... and not when they do not (reach wins)
    assert guard_band(by["child"], 1.6, FighterParams(distance_band_m=(0.8, 1.6))) == guard_band(by["child"], 1.6, p)


def test_root_frame_axes():
    pose = RootPose((1.0, 0.0, 2.0), math.pi / 2)          # facing room +X
    assert pose.to_root((2.0, 1.5, 2.0)) == pytest.approx((0.0, 1.5, 1.0))     # in front: +Z
    assert pose.to_root((1.0, 0.0, 3.0)) == pytest.approx((-1.0, 0.0, 0.0))    # room +Z is its right
    assert pose.to_root((1.0, 0.0, 1.0)) == pytest.approx((1.0, 0.0, 0.0))     # X is the fighter's left
    p = (0.3, 1.2, -0.7)
    assert pose.to_room(pose.to_root(p)) == pytest.approx(p)
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi) and wrap_angle(-math.pi / 2) == pytest.approx(-math.pi / 2)


# ---- stepping and turning --------------------------------------------------------------------

def test_starts_holding_then_steps_into_the_band(reaches):
    f = Fighter(reaches, "man", start_position=(0.0, 0.0, -2.0))
    out = f.update(0.0, None)
    assert out.state is FighterState.HOLD and out.events == ()
    out = f.update(DT, Head(HEAD))
    assert names(out) == ["tracking_reacquired"] and out.events[0].fields["first"] is True
    assert out.state is FighterState.STEP_FORWARD
    states = set()
    for t in np.arange(2 * DT, 6.0, DT):
        out = f.update(float(t), Head(HEAD))
        states.add(out.state)
    near, far = out.band
    assert out.state is FighterState.GUARD and near <= out.distance_m <= far
    assert out.root.position[1] == 0.0 and out.root.position[0] == pytest.approx(0.0)
    # the user walks away -> steps forward; comes close -> steps back
    away = (0.0, 1.6, 3.0)
    out = f.update(6.0, Head(away))
    assert out.state is FighterState.STEP_FORWARD
    out = run(f, 6.0 + DT, 12.0, head=away)
    assert out.state is FighterState.GUARD and out.band[0] <= out.distance_m <= out.band[1]
    close = (0.0, 1.6, out.root.position[2] + 0.2)
    out = f.update(12.0, Head(close))
    assert out.state is FighterState.STEP_BACK
    out = run(f, 12.0 + DT, 16.0, head=close)
    assert out.band[0] <= out.distance_m <= out.band[1]


def test_speed_is_limited(reaches):
    f = Fighter(reaches, "man", start_position=(0.0, 0.0, -3.0))
    f.update(0.0, Head(HEAD))
    z0 = f.root.position[2]
    f.update(0.5, Head(HEAD))     # a 0.5 s gap counts as max_dt_s
    assert f.root.position[2] - z0 == pytest.approx(FighterParams().step_speed_mps * FighterParams().max_dt_s)


def test_turns_to_face_the_user(reaches):
    f = settled(reaches)
    side = (1.5, 1.6, f.root.position[2])      # the user steps round to the fighter's left (room +X)
    out = f.update(5.0, Head(side))
    assert out.state in (FighterState.TURN, FighterState.STEP_FORWARD)
    seen = set()
    for t in np.arange(5.0 + DT, 9.0, DT):
        out = f.update(float(t), Head(side))
        seen.add(out.state)
    assert FighterState.TURN in seen or FighterState.STEP_FORWARD in seen
    assert out.state is FighterState.GUARD
    facing = math.atan2(side[0] - out.root.position[0], side[2] - out.root.position[2])
    assert abs(wrap_angle(out.root.yaw - facing)) <= FighterParams().turn_start_rad
    # the head is straight ahead in the root frame
    local = out.root.to_root(side)
    assert abs(local[0]) < 0.25 and local[2] > 0


def test_stage_limit(reaches):
    f = Fighter(reaches, "man", start_position=(0.0, 0.0, -1.5), params=FighterParams(max_root_z_m=-0.9))
    out = run(f, 0.0, 5.0, head=(0.0, 1.1, 0.6))
    assert out.root.position[2] == pytest.approx(-0.9) and out.state is FighterState.GUARD


# ---- strikes ---------------------------------------------------------------------------------

def test_strike_starts_in_the_same_frame_with_a_root_frame_target(reaches):
    f = settled(reaches)
    root = f.root
    out = f.update(5.0, Head(HEAD), [cmd("right_kick", t=5.0)])
    assert out.state is FighterState.STRIKE
    assert len(out.requests) == 1
    req = out.requests[0]
    assert (req.limb, req.kind, req.character, req.strike) == ("right_foot", "right_kick", "man", 1)
    assert req.target == pytest.approx(root.to_root(HEAD)) and req.target_room == HEAD
    assert req.target[1] == pytest.approx(1.6) and req.target[2] > 0
    assert names(out) == ["command", "strike_start"]
    assert out.events[0].fields["accepted"] is True and out.events[1].fields["limb"] == "right_foot"
    assert out.events[1].fields["in_reach"] == req.in_reach


def test_every_limb_is_the_commanded_one(reaches):
    f = settled(reaches)
    t = 5.0
    for kind, limb in (("left_punch", "left_hand"), ("right_punch", "right_hand"),
                       ("left_kick", "left_foot"), ("right_kick", "right_foot")):
        out = f.update(t, Head(HEAD), [cmd(kind, t=t)])
        assert [r.limb for r in out.requests] == [limb]
        out = f.update(t + 1.0, Head(HEAD), strike_done=True)
        assert out.state is FighterState.RECOVER
        out = run(f, t + 1.0 + DT, t + 2.0)
        assert out.state is FighterState.GUARD and out.strike is None
        t += 2.0


def test_strike_times_out_without_clip_feedback(reaches):
    p = FighterParams()
    f = settled(reaches)
    f.update(5.0, Head(HEAD), [cmd("left_punch")])
    assert f.update(5.0 + p.strike_timeout_s - 0.01, Head(HEAD)).state is FighterState.STRIKE
    assert f.update(5.0 + p.strike_timeout_s, Head(HEAD)).state is FighterState.RECOVER
    assert f.update(5.0 + p.strike_timeout_s + p.recover_s, Head(HEAD)).state is FighterState.GUARD


def test_one_strike_at_a_time_with_one_queued(reaches):
    f = settled(reaches)
    f.update(5.0, Head(HEAD), [cmd("left_punch")])
    out = f.update(5.1, Head(HEAD), [cmd("right_punch"), cmd("left_kick")])
    assert out.requests == () and out.queued == "left_kick"
    acks = [e.fields for e in out.events if e.name == "command"]
    assert [(a["command"], a["accepted"]) for a in acks] == [("right_punch", True), ("right_punch", False),
                                                            ("left_kick", True)]
    assert "replaced" in acks[1]["reason"] and acks[2]["queued"] is True
    assert f.update(5.5, Head(HEAD), strike_done=True).state is FighterState.RECOVER
    out = f.update(5.5 + FighterParams().recover_s, Head(HEAD))
    assert out.state is FighterState.STRIKE and [r.limb for r in out.requests] == ["left_foot"]
    assert out.requests[0].strike == 2 and out.queued is None


def test_follow_and_fixed_targets(reaches):
    # follow mode (default): the active target follows the head
    f = settled(reaches)
    f.update(5.0, Head(HEAD), [cmd("right_punch")])
    dodge = (HEAD[0] + 0.4, HEAD[1], HEAD[2])
    out = f.update(5.05, Head(dodge))
    assert out.target_room == dodge and out.requests == ()
    assert out.root == f.root and out.state is FighterState.STRIKE      # the root holds still
    # fixed mode: the target stays where the head was at the command; the fighter stands still
    f = settled(reaches)
    out = f.update(5.0, Head(HEAD), [cmd("toggle_follow")])
    assert out.follow is False and out.events[0].fields["mode"] == "fixed"
    root = f.root
    out = f.update(5.1, Head(HEAD), [cmd("right_punch")])
    out = f.update(5.15, Head(dodge))
    assert out.target_room == HEAD and out.target_root == pytest.approx(root.to_root(HEAD))
    far = (0.0, 1.6, 4.0)
    run(f, 5.2, 6.0, head=far, strike_done=True)
    out = run(f, 6.0, 8.0, head=far)
    assert out.root == root and out.state is FighterState.GUARD


# ---- tracking --------------------------------------------------------------------------------

def test_tracking_lost_holds_guard_and_reacquired_resumes(reaches):
    f = settled(reaches)
    root = f.root
    out = f.update(5.0, Head(HEAD, HeadStatus.COASTING))
    assert out.tracking and names(out) == []                 # coasting is still tracking
    out = f.update(5.1, Head(HEAD, HeadStatus.LOST))
    assert names(out) == ["tracking_lost"] and out.state is FighterState.HOLD and not out.tracking
    out = f.update(5.2, Head((0.0, 1.6, 4.0), "lost"), [cmd("left_punch")])
    assert out.requests == () and out.events[0].fields["accepted"] is False
    assert out.events[0].fields["reason"] == "tracking lost"
    assert run(f, 5.3, 6.1, status="lost").root == root       # holds its ground
    far = (0.0, 1.6, 3.0)
    out = f.update(6.1, Head(far))
    assert names(out) == ["tracking_reacquired"] and out.events[0].fields["lost_s"] == pytest.approx(1.0)
    assert out.events[0].fields["first"] is False and out.state is FighterState.STEP_FORWARD
    out = f.update(6.2, Head(far), [cmd("left_punch")])
    assert len(out.requests) == 1 or out.events[-1].fields.get("approach") is True


def test_a_strike_out_of_reach_waits_for_the_step_in(reaches):
    """Follow mode: a strike commanded while the fighter is still stepping in starts once the
    head is in the kind's reach (or after approach_s); fixed mode strikes at once."""
    f = Fighter(reaches, "man", start_position=(0.0, 0.0, -1.5))
    out = f.update(0.0, Head(HEAD), [cmd("right_punch")])
    (ack,) = [e for e in out.events if e.name == "command"]
    assert ack.fields["accepted"] and ack.fields["approach"] is True and out.requests == ()
    started = None
    for t in np.arange(DT, 3.0, DT):
        out = f.update(float(t), Head(HEAD))
        if out.requests:
            started = (float(t), out.requests[0])
            break
    assert started is not None and started[0] <= FighterParams().approach_s + DT
    t, req = started
    assert req.limb == "right_hand" and (req.in_reach or t >= FighterParams().approach_s)
    # fixed mode does not step: the strike goes at once, in reach or not
    g = Fighter(reaches, "man", start_position=(0.0, 0.0, -1.5))
    g.update(0.0, Head(HEAD), [cmd("toggle_follow")])
    out = g.update(0.1, Head(HEAD), [cmd("right_punch")])
    assert len(out.requests) == 1 and out.requests[0].in_reach is False


def test_lost_mid_strike_lets_it_play_out(reaches):
    f = settled(reaches)
    f.update(5.0, Head(HEAD), [cmd("right_kick")])
    out = f.update(5.1, None)
    assert names(out) == ["tracking_lost"] and out.state is FighterState.STRIKE and out.target_room == HEAD
    f.update(5.3, None, [cmd("left_kick")])   # refused: lost
    f.update(5.5, None, strike_done=True)
    out = f.update(6.0, None)
    assert out.state is FighterState.HOLD and out.strike is None and out.queued is None


def test_nan_target_counts_as_lost(reaches):
    f = settled(reaches)
    out = f.update(5.0, Head((math.nan, 1.6, 1.0)))
    assert names(out) == ["tracking_lost"]


# ---- characters, pause, reset ----------------------------------------------------------------

def test_character_switches_at_once_even_mid_strike(reaches):
    f = settled(reaches)
    assert f.character == "man"
    out = f.update(5.0, Head(HEAD), [cmd("left_punch"), cmd("character", "child")])
    assert out.character == "child" and out.state is FighterState.STRIKE
    ev = [e for e in out.events if e.name == "character"][0].fields
    assert ev["character"] == "child" and ev["previous"] == "man" and ev["mid_strike"] is True
    assert out.requests[0].character == "man"            # the request was made before the switch
    out = f.update(5.1, Head(HEAD), [cmd("next_character")])
    assert out.character == "woman" and out.strike is not None
    out = f.update(5.2, Head(HEAD), [cmd("previous_character"), cmd("previous_character")])
    assert out.character == "short-legs"                 # wraps round
    out = f.update(5.3, Head(HEAD), [cmd("select_character", 4)])
    assert out.character == "tall"
    out = f.update(5.4, Head(HEAD), [cmd("select_character", 9), cmd("character", "elf")])
    assert out.character == "tall" and [e.fields["accepted"] for e in out.events] == [False, False]
    assert "the library has 6" in out.events[0].fields["reason"] and "elf" in out.events[1].fields["reason"]
    # the band follows the new body
    f.update(5.5, Head(HEAD), [cmd("character", "child")], strike_done=True)
    out = run(f, 5.6, 7.0)
    child = guard_band(reaches[0], HEAD[1], f.params)
    assert out.band == pytest.approx(child)


def test_pause(reaches):
    f = settled(reaches)
    out = f.update(5.0, Head(HEAD), [cmd("toggle_pause")])
    assert out.paused and out.state is FighterState.PAUSED
    out = f.update(5.1, Head(HEAD), [cmd("right_punch")])
    assert out.requests == () and out.events[0].fields["reason"] == "paused"
    out = f.update(5.2, Head(HEAD), [cmd("toggle_pause"), cmd("right_punch")])
    assert not out.paused and len(out.requests) == 1


def test_reset_position_waits_for_the_strike(reaches):
    f = settled(reaches, start=(0.0, 0.0, -2.0))
    assert f.root.position[2] > -2.0
    f.update(5.0, Head(HEAD), [cmd("toggle_follow")])
    out = f.update(5.1, Head(HEAD), [cmd("right_punch"), cmd("reset_position")])
    assert out.events[-1].fields["deferred"] is True and out.root.position[2] > -2.0
    f.update(5.5, Head(HEAD), strike_done=True)
    out = f.update(6.0, Head(HEAD))
    assert out.root == f.start
    out = f.update(6.1, Head(HEAD), [cmd("reset_position"), cmd("mark", "x"), cmd("quit")])
    assert [e.fields["accepted"] for e in out.events] == [True, True, True]


def test_deterministic(reaches):
    def session():
        f = Fighter(reaches, "woman", start_position=(0.0, 0.0, -2.0))
        outs = []
        rng = np.random.default_rng(1)
        for k, t in enumerate(np.arange(0.0, 8.0, DT)):
            head = (0.3 * math.sin(t), 1.5 + 0.05 * math.cos(3 * t), 0.8)
            cmds = [cmd(["left_punch", "right_kick", "next_character"][k % 3])] if rng.random() < 0.02 else []
            status = "lost" if 3.0 < t < 3.5 else "tracked"
            outs.append(f.update(float(t), Head(head, status), cmds, strike_done=rng.random() < 0.05))
        return outs
    assert session() == session()


def test_from_library_uses_the_rig_file():
    rig = load_rig("laptop")
    f = Fighter.from_library(rig=rig, character="man")
    assert f.character == "man" and f.start.position == (0.0, 0.0, -1.5)
    assert f.params.distance_band_m == (0.8, 1.6)
    with pytest.raises(ValueError, match="unknown character 'elf'"):
        Fighter.from_library(character="elf")
    with pytest.raises(ValueError):
        Fighter([])
    r = Reach("x", 1.0, 1.8, {"left_punch": 1.0, "right_punch": 1.0, "left_kick": 1.0, "right_kick": 1.0})
    assert Fighter([r]).character == "x"
