"""Strike segmentation on the real takes of ../shared/mocap (issue 4, first "Judged by" bullet).

Every take is loaded and segmented once per module (``takes`` fixture). Seed times are the
auto-detected peaks listed in the per-folder READMEs.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vrfighter.motion.bodymap import find_body_map
from vrfighter.motion.fk import forward_kinematics
from vrfighter.motion.io import load_motion
from vrfighter.motion.morphology import measure
from vrfighter.motion.segmentation import (SEGMENTATION_VERSION, DetectorParams, detect_strikes,
                                 take_signals)
from vrfighter.motion.strikes import HIT_POINT, KINDS, Strike

HDM05 = sorted(f"hdm05/asf_amc/HDM_{a}_kickLFront1Reps_{i:03d}_120.amc"
               for a, ids in (("bd", range(1, 7)), ("bk", range(7, 13)), ("dg", range(13, 19)),
                              ("mm", range(19, 25)), ("tr", range(25, 30))) for i in ids)
BANDAI = "bandai-namco-research-motiondataset/dataset-1_{}.bvh"
BOXING = "assimp-boxing-toes/Boxing_Toes.bvh"
CMU = "cmu-mocap/bvh/{}.bvh"
ROOT_POINT = {"punch": "shoulder", "kick": "hip"}


class Take:
    """One take: the motion, its world positions, and the detected strikes."""

    def __init__(self, root: Path, rel: str):
        self.rel = rel
        self.motion = load_motion(root / rel)
        self.fps = float(self.motion.fps)
        self.positions, self.rotations = forward_kinematics(self.motion)
        self.body_map = find_body_map(self.motion.skeleton)
        self.morphology = measure(self.motion.skeleton, self.body_map)
        self.strikes = detect_strikes(self.motion, rel, positions=self.positions, rotations=self.rotations,
                                      body_map=self.body_map)

    def of(self, *kinds: str) -> list[Strike]:
        return [s for s in self.strikes if s.kind in kinds]

    def punches(self) -> list[Strike]:
        return self.of("left_punch", "right_punch")

    def kicks(self) -> list[Strike]:
        return self.of("left_kick", "right_kick")

    def times(self, strikes) -> list[float]:
        return [s.hit_frame / self.fps for s in strikes]


@pytest.fixture(scope="module")
def takes(mocap_dir):
    cache: dict[str, Take] = {}

    def get(rel: str) -> Take:
        if rel not in cache:
            cache[rel] = Take(mocap_dir, rel)
        return cache[rel]

    return get


def assert_seeds(take: Take, strikes: list[Strike], seeds: list[float], tol: float = 0.1) -> None:
    """Every seed time has a strike of the list within ``tol`` seconds, in order."""
    times = take.times(strikes)
    assert len(times) == len(seeds), f"{take.rel}: {times} vs seeds {seeds}"
    for t, seed in zip(times, seeds):
        assert abs(t - seed) <= tol, f"{take.rel}: hit at {t:.3f} s, seed {seed} s ({times})"


# ----------------------------------------------------------------------------- the list

def test_135_04_front_kicks_right_left_right(takes):
    take = takes(CMU.format("135_04"))
    assert [s.kind for s in take.strikes] == ["right_kick", "left_kick", "right_kick"]
    assert_seeds(take, take.strikes, [3.12, 4.86, 6.77])


def test_135_07_roundhouse_kicks_right_left_right_left(takes):
    take = takes(CMU.format("135_07"))
    assert [s.kind for s in take.strikes] == ["right_kick", "left_kick"] * 2
    assert_seeds(take, take.strikes, [0.99, 3.68, 6.43, 9.37])


def test_135_11_side_kicks_right_x3_then_left_x4(takes):
    take = takes(CMU.format("135_11"))
    assert [s.kind for s in take.strikes] == ["right_kick"] * 3 + ["left_kick"] * 4
    assert_seeds(take, take.strikes, [2.89, 5.07, 7.36, 10.92, 13.15, 15.42, 17.75])


def test_135_09_alternating_lunge_punches_starting_with_the_right(takes):
    take = takes(CMU.format("135_09"))
    punches = take.punches()
    assert not take.kicks()
    kinds = [s.kind for s in punches]
    assert kinds[0] == "right_punch"
    assert all(a != b for a, b in zip(kinds, kinds[1:])), kinds
    # The README's seven seeds (its 11.43 s is the middle of a one-second hold; the hit is where
    # the arm locks out, at 10.93 s). An eighth thrust, left, at 15.8 s is held to the end of
    # the take: without its recovery it is no complete clip, so it is not a strike.
    seeds = [2.52, 4.41, 6.34, 8.33, 10.93, 12.80, 14.27]
    assert len(punches) == 7
    assert_seeds(take, punches, seeds, tol=0.12)


def test_bandai_punch_001_five_left_punches(takes):
    take = takes(BANDAI.format("punch_normal_001"))
    assert [s.kind for s in take.strikes] == ["left_punch"] * 5
    assert_seeds(take, take.strikes, [0.97, 2.33, 3.77, 5.17, 6.60])


def test_bandai_punch_002_five_right_punches(takes):
    take = takes(BANDAI.format("punch_normal_002"))
    assert [s.kind for s in take.strikes] == ["right_punch"] * 5
    assert_seeds(take, take.strikes, [1.77, 3.57, 5.10, 6.83, 8.40])


def test_bandai_kick_001_three_right_kicks_and_no_punches(takes):
    take = takes(BANDAI.format("kick_normal_001"))
    assert [s.kind for s in take.strikes] == ["right_kick"] * 3
    assert_seeds(take, take.strikes, [2.00, 6.47, 10.87])


@pytest.mark.parametrize("rel", HDM05, ids=[Path(r).stem for r in HDM05])
def test_every_hdm05_file_is_exactly_one_left_kick(takes, rel):
    take = takes(rel)
    assert [s.kind for s in take.strikes] == ["left_kick"]


def test_boxing_toes_punches_only_between_1_and_15_s(takes):
    take = takes(BOXING)
    assert take.strikes and not take.kicks()
    times = take.times(take.strikes)
    assert all(1.0 <= t <= 15.0 for t in times), times
    assert not [t for t in times if 23.6 <= t <= 29.2]
    # the README's punches after the warm-up (1.00-1.38 s there are straight-arm swings)
    seeds = [("right", 3.49), ("right", 5.17), ("right", 5.47), ("left", 5.78), ("right", 6.51),
             ("right", 8.98), ("left", 9.26), ("right", 9.97), ("right", 12.51), ("right", 14.21)]
    for side, seed in seeds:
        near = [s for s in take.strikes if abs(s.hit_frame / take.fps - seed) <= 0.1]
        assert [s.kind for s in near] == [f"{side}_punch"], (seed, times)


def test_boxing_toes_nothing_during_knock_down_and_getting_up(takes):
    take = takes(BOXING)
    knocked = (int(22.0 * take.fps), int(30.7 * take.fps))
    assert not [s for s in take.strikes if knocked[0] <= s.hit_frame < knocked[1]]


@pytest.mark.parametrize("name", ["135_05", "135_10"])
def test_blocks_are_not_punches(takes, name):
    # 135_05 gedan-barai (downward blocks), 135_10 shuto-uke (knife-hand blocks)
    take = takes(CMU.format(name))
    assert take.punches() == []
    assert take.strikes == []


def test_heian_shodan_gives_its_seven_lunge_punches_not_its_blocks(takes):
    # kata Heian Shodan: oi-zuki R, L, then (after rising blocks) R, L, then R, L, R with kiai;
    # its gedan-barai, tettsui and age-uke are not punches
    take = takes(CMU.format("135_06"))
    assert [s.kind for s in take.strikes] == ["right_punch", "left_punch"] * 3 + ["right_punch"]


# ----------------------------------------------------------------------------- every take

ALL = ([CMU.format(n) for n in ("135_04", "135_07", "135_09", "135_11", "135_06", "13_17")]
       + [BANDAI.format(n) for n in ("punch_normal_001", "punch_normal_002", "kick_normal_001")]
       + [BOXING] + HDM05[::5])


def _extension(take: Take, strike: Strike) -> np.ndarray:
    side = strike.side
    end = take.positions[:, take.body_map[HIT_POINT[strike.kind]]]
    root = take.positions[:, take.body_map[f"{side}_{ROOT_POINT[strike.limb]}"]]
    length = getattr(take.morphology, f"{side}_{'arm' if strike.limb == 'punch' else 'leg'}")
    return np.linalg.norm(end - root, axis=1) / length


@pytest.mark.parametrize("rel", ALL, ids=[Path(r).stem for r in ALL])
def test_hit_within_0p1_s_of_the_peak_extension(takes, rel):
    """The hit is within 0.1 s of the frames where the hitting limb is at its maximum extension
    towards the front in the clip (within 2 % of the limb length of the maximum: a held punch is
    a plateau). Towards the front: for a kick the foot raised, for a punch the fist no lower than
    the punch gate (an arm hanging straight down after a punch is not the punch's extension)."""
    take = takes(rel)
    assert take.strikes
    feet = [take.body_map[f"{s}_{j}"] for s in ("left", "right") for j in ("ankle", "toe")]
    floor = np.percentile(take.positions[:, feet, 1].min(axis=1), 2)
    for s in take.strikes:
        e = _extension(take, s)
        frames = np.arange(s.start, s.stop)
        if s.limb == "kick":  # the standing leg is straight too: only the raised foot counts
            ankle_y = take.positions[frames, take.body_map[HIT_POINT[s.kind]], 1]
            frames = frames[ankle_y - floor > 0.25 * getattr(take.morphology, f"{s.side}_leg")]
        else:
            d = take.positions[frames, take.body_map[HIT_POINT[s.kind]]] - \
                take.positions[frames, take.body_map[f"{s.side}_shoulder"]]
            frames = frames[d[:, 1] / np.linalg.norm(d, axis=1) >= DetectorParams().punch_min_up]
        peak = frames[np.argmax(e[frames])]
        near_max = e >= e[peak] - 0.02
        lo = hi = peak
        while lo - 1 >= s.start and near_max[lo - 1]:
            lo -= 1
        while hi + 1 < s.stop and near_max[hi + 1]:
            hi += 1
        gap = max(lo - s.hit_frame, s.hit_frame - hi, 0) / take.fps
        assert gap <= 0.1, f"{rel}: {s.kind} hit {s.hit_frame / take.fps:.3f} s, peak extension " \
                           f"{lo / take.fps:.3f}-{hi / take.fps:.3f} s"
        assert e[s.hit_frame] >= e[peak] - 0.05


@pytest.mark.parametrize("rel", ALL, ids=[Path(r).stem for r in ALL])
def test_strikes_are_well_formed_and_not_duplicated(takes, rel):
    take = takes(rel)
    n = take.motion.n_frames
    hits = [s.hit_frame for s in take.strikes]
    assert hits == sorted(hits)
    for s in take.strikes:
        assert s.take == rel and s.source == "auto" and 0.0 <= s.score <= 1.0 and s.kind in KINDS
        assert 0 <= s.start <= s.hit_frame < s.stop <= n
        # a guard before the hit and a recovery after it, bounded
        assert 0.1 <= (s.hit_frame - s.start) / take.fps <= 1.15 or s.start == 0
        assert 0.1 <= (s.stop - s.hit_frame) / take.fps <= 1.35 or s.stop == n
    for kind in KINDS:
        same = [s.hit_frame for s in take.strikes if s.kind == kind]
        assert all(b - a >= 0.3 * take.fps for a, b in zip(same, same[1:])), (kind, same)


def test_kick_clips_start_and_stop_with_the_foot_down(takes):
    take = takes(CMU.format("135_04"))
    sig = take_signals(take.motion, positions=take.positions, rotations=take.rotations)
    for s in take.kicks():
        limb = 2 if s.side == "left" else 3
        assert sig.end_height[s.start, limb] < 0.3 and sig.end_height[s.stop - 1, limb] < 0.3
        assert sig.end_height[s.hit_frame, limb] > 1.0


def test_arm_swings_during_a_kick_are_not_punches(takes):
    take = takes(BANDAI.format("kick_normal_001"))
    sig = take_signals(take.motion, positions=take.positions, rotations=take.rotations)
    # the right arm is thrown out straight at shoulder height while the right leg kicks
    during = [(s.start, s.stop) for s in take.kicks()]
    e = sig.extension[:, 1]
    assert any(e[a:b].max() > 0.95 for a, b in during)
    assert take.punches() == []


# ----------------------------------------------------------------------------- properties

def test_the_detector_does_not_depend_on_the_unit_of_length(takes):
    """All thresholds are in limb lengths: the same take at twice the size (exact in floating point) gives the same strikes."""
    take = takes(CMU.format("135_11"))
    bigger = replace(take.motion, skeleton=take.motion.skeleton.with_scale(
        take.motion.skeleton.scale_to_m * 2.0, "scaled"))
    assert detect_strikes(bigger, take.rel) == take.strikes


def test_amc_and_bvh_of_one_take_agree(takes, mocap_dir):
    bvh = takes(CMU.format("135_07"))
    amc = load_motion(mocap_dir / "cmu-mocap/asf_amc/135_07.amc")
    found = detect_strikes(amc, "cmu-mocap/asf_amc/135_07.amc")
    assert [s.kind for s in found] == [s.kind for s in bvh.strikes]
    assert all(abs(a.hit_frame - b.hit_frame) <= 2 for a, b in zip(found, bvh.strikes))


def test_kinds_restricts_the_result_and_positions_are_optional(takes):
    take = takes(BANDAI.format("kick_normal_001"))
    assert detect_strikes(take.motion, take.rel) == take.strikes
    assert detect_strikes(take.motion, take.rel, kinds=("left_punch", "right_punch")) == []
    assert detect_strikes(take.motion, take.rel, kinds=("right_kick",)) == take.strikes
    with pytest.raises(ValueError, match="unknown strike kind"):
        detect_strikes(take.motion, take.rel, kinds=("uppercut",))


def test_a_too_short_motion_has_no_strikes(takes):
    take = takes(BANDAI.format("punch_normal_001"))
    m = take.motion
    two = replace(m, rotations=m.rotations[:2], translations=m.translations[:2])
    assert detect_strikes(two, take.rel) == []


def test_thresholds_are_parameters(takes):
    take = takes(CMU.format("135_09"))
    strict = detect_strikes(take.motion, take.rel, positions=take.positions, rotations=take.rotations,
                            params=DetectorParams(punch_extension=1.01))
    assert strict == []
    assert isinstance(SEGMENTATION_VERSION, int)
