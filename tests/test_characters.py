"""Characters: the shipped library (names, heights, proportions), the canonical skeleton built
from a character (measured back exactly, recognised by the body map), validation errors naming
file / character / field, actors as characters, morphing, and `vrfighter characters`."""

from __future__ import annotations

import glob
import json
import math

import numpy as np
import pytest

from vrfighter.calibration.library import CHARACTERS_FILE
from vrfighter.geom.smooth import smoothstep
from vrfighter.motion.bodymap import CANONICAL_POINTS, EXTRA_POINTS, find_body_map
from vrfighter.motion.bvh import format_bvh, parse_bvh
from vrfighter.motion.characters import (CANONICAL_JOINTS, DEFAULT_RATIOS, SEGMENTS, VERTICAL_SEGMENTS,
                               Character, CharacterError, Morph, build_skeleton,
                               character_from_skeleton, character_from_spec, find_character,
                               load_characters, morph, parse_characters)
from vrfighter.motion.model import Motion
from vrfighter.motion.morphology import measure
from vrfighter.runtime import cli

LIBRARY = load_characters(CHARACTERS_FILE)
REQUIRED = {"child": 1.20, "woman": 1.56, "man": 1.75, "tall": 2.00}


def measured(character: Character):
    skeleton = build_skeleton(character)
    return skeleton, measure(skeleton, find_body_map(skeleton))


def make(**segments) -> Character:
    """A character from the default ratios of a 1.75 m man, some segments replaced (metres)."""
    base = {k: v * 1.75 for k, v in DEFAULT_RATIOS.items()}
    base.update(segments)
    return Character("test", base)


# ---------------------------------------------------------------------------------------------
# The shipped library


def test_default_ratios_stack_to_one_stature():
    assert sum(DEFAULT_RATIOS[k] for k in VERTICAL_SEGMENTS) == pytest.approx(1.0, abs=1e-12)
    assert set(DEFAULT_RATIOS) == set(SEGMENTS)


def test_library_has_the_required_characters():
    assert {"child", "woman", "man", "tall", "long-arms", "short-legs"} <= set(LIBRARY)
    assert list(LIBRARY)[:6] == ["child", "woman", "man", "tall", "long-arms", "short-legs"]
    for c in LIBRARY.values():
        assert c.description and len(c.colour) == 3 and c.source == str(CHARACTERS_FILE)


@pytest.mark.parametrize("name,height", sorted(REQUIRED.items()))
def test_library_heights_measured_on_the_built_skeleton(name, height):
    # height = sole to top of the head along the upright joint chain (Morphology.height_m); the
    # built rest pose is upright with the vertex at the head's End Site, so it is the stature
    _, m = measured(LIBRARY[name])
    assert abs(m.height_m - height) <= 0.02
    assert m.height_m == pytest.approx(height, abs=1e-9)  # in fact exact: heights are kept
    assert m.left_height_m == pytest.approx(m.right_height_m, abs=1e-12)


def test_long_arms_and_short_legs_against_the_man():
    man, long_arms, short_legs = LIBRARY["man"], LIBRARY["long-arms"], LIBRARY["short-legs"]
    _, m_man = measured(man)
    _, m_long = measured(long_arms)
    _, m_short = measured(short_legs)
    assert m_long.arm / m_man.arm == pytest.approx(1.25, abs=1e-9)
    assert m_long.hand / m_man.hand == pytest.approx(1.25, abs=1e-9)
    assert m_long.height_m == pytest.approx(m_man.height_m, abs=1e-9)
    assert m_long.leg == pytest.approx(m_man.leg, abs=1e-12)
    assert m_short.leg / m_man.leg == pytest.approx(0.75, abs=1e-9)
    assert m_short.arm == pytest.approx(m_man.arm, abs=1e-12)
    assert m_short.height_m == pytest.approx(m_man.height_m - 0.25 * m_man.leg, abs=1e-9)
    assert 1.50 < short_legs.height_m < 1.56


def test_child_has_a_larger_head_and_shorter_legs_for_its_height():
    child, man = LIBRARY["child"], LIBRARY["man"]
    assert child.segments["head"] / child.height_m > 1.2 * man.segments["head"] / man.height_m
    assert child.leg / child.height_m < man.leg / man.height_m
    assert child.segments["head"] == pytest.approx(0.125 * 1.20, abs=1e-12)  # ratios kept


def test_the_heights_are_ordered_and_differ():
    heights = [LIBRARY[n].height_m for n in ("child", "woman", "man", "tall")]
    assert heights == sorted(heights) and min(np.diff(heights)) > 0.1


# ---------------------------------------------------------------------------------------------
# The canonical skeleton


@pytest.mark.parametrize("name", list(LIBRARY))
def test_built_skeleton_measures_back_to_the_segments(name):
    character = LIBRARY[name]
    _, m = measured(character)
    for key in SEGMENTS:
        assert getattr(m, key) == pytest.approx(character.segments[key], abs=1e-9), key
        if key not in ("spine", "neck", "head", "shoulder_width", "hip_width"):
            assert getattr(m, f"left_{key}") == pytest.approx(getattr(m, f"right_{key}"), abs=1e-12)
    assert m.height_m == pytest.approx(character.height_m, abs=1e-9)
    assert m.estimated == ()


@pytest.mark.parametrize("name", list(LIBRARY))
def test_body_map_finds_every_point_on_the_intended_joint(name):
    skeleton = build_skeleton(LIBRARY[name])
    body_map = find_body_map(skeleton)
    assert set(CANONICAL_JOINTS) == set(CANONICAL_POINTS) | set(EXTRA_POINTS)
    for point, joint in CANONICAL_JOINTS.items():
        assert body_map.name(point) == joint, point


@pytest.mark.parametrize("spine_joints", range(1, 7))
def test_every_vertebra_count(spine_joints):
    c = Character("spiny", LIBRARY["man"].segments, spine_joints)
    skeleton, m = measured(c)
    body_map = find_body_map(skeleton)
    assert [n for n in skeleton.names if n.startswith("Spine")] == \
        ["Spine"] + [f"Spine{i}" for i in range(1, spine_joints)]
    chain = []
    j = body_map["chest"]
    while skeleton.parents[j] != body_map["pelvis"]:
        j = skeleton.parents[j]
        chain.append(skeleton.names[j])
    assert len(chain) == spine_joints
    for point, joint in CANONICAL_JOINTS.items():
        assert body_map.name(point) == joint
    assert m.spine == pytest.approx(c.segments["spine"], abs=1e-12)
    assert m.height_m == pytest.approx(c.height_m, abs=1e-12)


def test_rest_pose_is_a_clean_t_pose():
    c = LIBRARY["man"]
    s = build_skeleton(c)
    rest = s.rest_positions() + s.offsets[0]  # the root offset places the pelvis
    p = {n: rest[i] for i, n in enumerate(s.names)}
    assert s.units == "m" and s.scale_to_m == 1.0 and s.name == "man"
    assert s.names[0] == "Hips" and s.parents[0] == -1
    assert p["Hips"][1] == pytest.approx(c.pelvis_height, abs=1e-12)
    assert c.pelvis_height == pytest.approx(sum(c.segments[k] for k in
                                                ("hip_drop", "thigh", "shank", "ankle_height")))
    for side, sign in (("Left", 1), ("Right", -1)):
        assert p[f"{side}ToeBase"][1] == pytest.approx(0.0, abs=1e-12)       # ball on the floor
        assert p[f"{side}ToeBase_end"][1] == pytest.approx(0.0, abs=1e-12)
        assert p[f"{side}Foot"][1] == pytest.approx(c.segments["ankle_height"], abs=1e-12)
        assert p[f"{side}ToeBase"][2] > p[f"{side}Foot"][2] > -1e-12       # feet point +Z
        for joint in ("UpLeg", "Leg", "Foot", "Arm", "ForeArm", "Hand", "Hand_end"):
            assert sign * p[f"{side}{joint}"][0] > 0, joint                 # the left is +X
        for joint in ("ForeArm", "Hand", "Hand_end"):                       # arms horizontal
            assert p[f"{side}{joint}"][1] == pytest.approx(p[f"{side}Arm"][1], abs=1e-12)
            assert p[f"{side}{joint}"][2] == 0.0
    assert p["Head_end"][1] == pytest.approx(c.height_m, abs=1e-12)
    assert p["Head_end"][0] == p["Neck"][0] == p["Chest"][0] == 0.0
    assert (rest[:, 1] >= -1e-12).all()
    assert p["LeftArm"][0] - p["RightArm"][0] == pytest.approx(c.segments["shoulder_width"])


def test_channels_and_end_sites():
    s = build_skeleton(LIBRARY["woman"])
    assert s.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation",
                             "Xrotation")
    for name, chans, end in zip(s.names[1:], s.channels[1:], s.end_site[1:]):
        assert end == name.endswith("_end")
        assert chans == (() if end else ("Zrotation", "Yrotation", "Xrotation")), name
    assert sorted(n for n, e in zip(s.names, s.end_site) if e) == sorted(
        ["Head_end", "LeftHand_end", "RightHand_end", "LeftToeBase_end", "RightToeBase_end"])


def test_every_character_shares_one_topology():
    shapes = {(build_skeleton(c).names, tuple(build_skeleton(c).parents)) for c in LIBRARY.values()}
    assert len(shapes) == 1


def test_bvh_of_a_built_skeleton_reads_back():
    s = build_skeleton(LIBRARY["tall"])
    f = 3
    rotations = np.broadcast_to(np.eye(3), (f, s.n_joints, 3, 3)).copy()
    translations = np.broadcast_to(s.offsets, (f, s.n_joints, 3)).copy()
    text = format_bvh(Motion(s, 30.0, rotations, translations))
    back = parse_bvh(text, "tall.bvh", scale_to_m=1.0).skeleton
    assert back.names == s.names and back.channels == s.channels
    np.testing.assert_allclose(back.offsets, s.offsets, atol=1e-9)
    np.testing.assert_array_equal(back.parents, s.parents)


@pytest.mark.parametrize("seed", range(40))
def test_random_proportions_rebuild_exactly(seed):
    rng = np.random.default_rng(seed)
    base = {k: v * rng.uniform(0.9, 2.1) for k, v in DEFAULT_RATIOS.items()}
    segments = {k: v * rng.uniform(0.6, 1.5) for k, v in base.items()}
    if seed % 4 == 0:
        segments["clavicle"] = 0.8 * segments["shoulder_width"]  # steep clavicle branch
    # the validated range: ankle below 0.8 x foot (tested with the errors)
    segments["ankle_height"] = min(segments["ankle_height"], 0.75 * segments["foot"])
    if seed % 5 == 0:
        segments["hip_drop"] = 0.0                                 # Boxing_Toes-like pelvis
    c = Character(f"r{seed}", segments, spine_joints=int(rng.integers(1, 7)))
    skeleton, m = measured(c)
    for key in SEGMENTS:
        assert getattr(m, key) == pytest.approx(c.segments[key], abs=1e-9), key
    assert m.height_m == pytest.approx(c.height_m, abs=1e-9)
    body_map = find_body_map(skeleton)
    assert all(body_map.name(p) == j for p, j in CANONICAL_JOINTS.items())


# ---------------------------------------------------------------------------------------------
# Specs: heights, ratios, explicit segments, base


def test_height_with_overrides_keeps_the_height():
    c = character_from_spec("x", {"height_m": 1.80, "ratios": {"head": 0.12},
                                  "segments": {"thigh": 0.50, "hand": 0.09}})
    assert c.height_m == pytest.approx(1.80, abs=1e-12)
    assert c.segments["head"] == pytest.approx(0.12 * 1.80)
    assert c.segments["thigh"] == 0.50 and c.segments["hand"] == 0.09
    free = [k for k in VERTICAL_SEGMENTS if k not in ("head", "thigh")]
    stretch = {k: c.segments[k] / (DEFAULT_RATIOS[k] * 1.80) for k in free}
    assert max(stretch.values()) - min(stretch.values()) < 1e-12   # stretched together
    assert c.segments["upper_arm"] == pytest.approx(DEFAULT_RATIOS["upper_arm"] * 1.80)


def test_explicit_segments_only():
    segments = {k: round(v * 1.62, 3) for k, v in DEFAULT_RATIOS.items()}
    c = character_from_spec("actor", {"segments": segments, "spine_joints": 2,
                                      "colour": [0, 0.5, 1], "description": "d"})
    assert dict(c.segments) == segments and c.spine_joints == 2 and c.colour == (0.0, 0.5, 1.0)
    assert c.height_m == pytest.approx(sum(segments[k] for k in VERTICAL_SEGMENTS))


def test_base_merges_key_by_key():
    tables = {"a": {"height_m": 1.70, "ratios": {"head": 0.11}, "colour": [1, 0, 0],
                    "spine_joints": 2},
              "b": {"base": "a", "ratios": {"neck": 0.07}, "scale": {"leg": 1.1}},
              "c": {"base": "b", "height_m": 1.90, "scale": {"arm": 0.9}}}
    lib = parse_characters({"characters": tables}, "mem.toml")
    a, b, c = lib["a"], lib["b"], lib["c"]
    assert b.segments["head"] == pytest.approx(0.11 * 1.70) and b.spine_joints == 2
    assert b.segments["neck"] == pytest.approx(0.07 * 1.70) and b.colour == (1.0, 0.0, 0.0)
    assert b.segments["thigh"] == pytest.approx(1.1 * character_from_spec(
        "t", {"height_m": 1.70, "ratios": {"head": 0.11, "neck": 0.07}}).segments["thigh"])
    assert c.segments["head"] == pytest.approx(0.11 * 1.90)
    assert c.leg == pytest.approx(1.1 * character_from_spec(          # leg scale still there
        "t", {"height_m": 1.90, "ratios": {"head": 0.11, "neck": 0.07}}).leg)
    assert c.arm == pytest.approx(0.9 * DEFAULT_RATIOS["upper_arm"] * 1.90
                                  + 0.9 * DEFAULT_RATIOS["forearm"] * 1.90)
    assert a.segments["head"] == pytest.approx(0.11 * 1.70)


def test_find_character():
    assert find_character(LIBRARY, "man") is LIBRARY["man"]
    with pytest.raises(CharacterError, match="did you mean.*long-arms") as err:
        find_character(LIBRARY, "long_arms")
    assert err.value.character == "long_arms"


def test_characters_are_values():
    a = LIBRARY["man"]
    b = Character("man", dict(a.segments), a.spine_joints, a.colour, a.description, a.source)
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != a.with_name("other")
    json.dumps(a.as_dict())
    with pytest.raises(TypeError):
        a.segments["thigh"] = 1.0  # read-only


# ---------------------------------------------------------------------------------------------
# Validation: every error names the file, the character and the field

GOOD = {"height_m": 1.75}
FULL = {k: v * 1.75 for k, v in DEFAULT_RATIOS.items()}

BAD_CASES = {
    "unknown field": ({"height_m": 1.75, "hieght": 2}, "hieght", "did you mean"),
    "unknown segment": ({"height_m": 1.75, "segments": {"thighs": 0.4}}, "segments.thighs",
                        "did you mean thigh"),
    "unknown ratio": ({"height_m": 1.75, "ratios": {"arm": 0.3}}, "ratios.arm", "unknown segment"),
    "unknown scale key": ({"height_m": 1.75, "scale": {"legs": 0.8}}, "scale.legs", "did you mean"),
    "height is a string": ({"height_m": "1.75"}, "height_m", "number"),
    "height is a bool": ({"height_m": True}, "height_m", "number"),
    "height in cm": ({"height_m": 175}, "height_m", "plausible"),
    "height NaN": ({"height_m": math.nan}, "height_m", "finite"),
    "segment is a string": ({"height_m": 1.75, "segments": {"thigh": "long"}}, "segments.thigh",
                            "number"),
    "segment negative": ({"height_m": 1.75, "segments": {"forearm": -0.25}}, "segments.forearm",
                         "positive"),
    "segment zero": ({"height_m": 1.75, "segments": {"hand": 0.0}}, "segments.hand", "positive"),
    "segment NaN": ({"segments": {**FULL, "shank": math.nan}}, "segments.shank", "finite"),
    "segment infinite": ({"segments": {**FULL, "neck": math.inf}}, "segments.neck", "finite"),
    "ratio negative": ({"height_m": 1.75, "ratios": {"spine": -0.2}}, "ratios.spine", "positive"),
    "scale zero": ({"height_m": 1.75, "scale": {"arm": 0}}, "scale.arm", "positive"),
    "segments not a table": ({"height_m": 1.75, "segments": 3}, "segments", "table"),
    "missing segment": ({"segments": {k: v for k, v in FULL.items() if k != "foot"}},
                        "segments.foot", "missing"),
    "ratios without height": ({"segments": FULL, "ratios": {"head": 0.1}}, "ratios", "height_m"),
    "arm longer than the height": ({"height_m": 1.75, "segments": {"upper_arm": 1.0,
                                                                     "forearm": 0.8}},
                                   "upper_arm + forearm + hand", "longer than"),
    "shoulders wider than the height": ({"height_m": 1.75, "segments": {"shoulder_width": 1.9}},
                                        "shoulder_width", "more than the character's height"),
    "hips wider than the height": ({"segments": {**FULL, "hip_width": 2.0}}, "hip_width",
                                   "more than"),
    "ankle too high for the foot": ({"height_m": 1.75, "segments": {"ankle_height": 0.2}},
                                    "ankle_height", "too high"),
    "vertical segments over the height": ({"height_m": 1.2, "segments": {"thigh": 0.7,
                                                                         "shank": 0.6}},
                                          "height_m", "leaving nothing"),
    "all vertical given, wrong sum": ({"height_m": 1.75, "ratios": {k: 0.1 for k in
                                                                    VERTICAL_SEGMENTS}},
                                      "height_m", "add up to"),
    "standing height implausible": ({"segments": {k: v * 10 for k, v in FULL.items()}},
                                    "height_m", "plausible"),
    "spine_joints zero": ({"height_m": 1.75, "spine_joints": 0}, "spine_joints", "1..6"),
    "spine_joints seven": ({"height_m": 1.75, "spine_joints": 7}, "spine_joints", "1..6"),
    "spine_joints float": ({"height_m": 1.75, "spine_joints": 3.0}, "spine_joints", "integer"),
    "colour out of range": ({"height_m": 1.75, "colour": [0.2, 1.5, 0.0]}, "colour", "0..1"),
    "colour two numbers": ({"height_m": 1.75, "colour": [0.2, 0.5]}, "colour", "three"),
    "colour NaN": ({"height_m": 1.75, "colour": [0.2, math.nan, 0.1]}, "colour", "0..1"),
    "description not text": ({"height_m": 1.75, "description": 5}, "description", "string"),
    "unknown base": ({"base": "giant"}, "base", "no character 'giant'"),
    "base not a name": ({"base": 3}, "base", "name of another character"),
    "character not a table": (3, None, "must be a table"),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_character_names_the_field(case):
    spec, field, words = BAD_CASES[case]
    with pytest.raises(CharacterError) as err:
        parse_characters({"characters": {"man": GOOD, "broken": spec}}, "lib.toml")
    e = err.value
    assert e.file == "lib.toml" and e.character == "broken" and e.field == field, str(e)
    msg = str(e)
    assert msg.startswith("lib.toml: character 'broken': ")
    if field is not None:
        assert f": {field}: " in msg
    assert words in msg, msg


def test_circular_base():
    with pytest.raises(CharacterError, match="circular base: a -> b -> a") as err:
        parse_characters({"characters": {"a": {"base": "b"}, "b": {"base": "a", "height_m": 1.7}}},
                         "lib.toml")
    assert err.value.field == "base"


def test_bad_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[characters.man\nheight_m = 1.75\n")
    with pytest.raises(CharacterError, match=r"bad\.toml: not valid TOML"):
        load_characters(bad)
    with pytest.raises(CharacterError, match="cannot read file"):
        load_characters(tmp_path / "missing.toml")
    top = tmp_path / "top.toml"
    top.write_text("[character.man]\nheight_m = 1.75\n")
    with pytest.raises(CharacterError, match="unknown top-level key 'character'") as err:
        load_characters(top)
    assert err.value.field == "character" and err.value.file == str(top)
    empty = tmp_path / "empty.toml"
    empty.write_text("# nothing\n")
    with pytest.raises(CharacterError, match="no characters"):
        load_characters(empty)
    nan = tmp_path / "nan.toml"
    nan.write_text("[characters.ghost]\nheight_m = 1.7\nsegments = { thigh = nan }\n")
    with pytest.raises(CharacterError, match=r"nan\.toml: character 'ghost': segments\.thigh: "):
        load_characters(nan)


def test_characters_built_in_code_are_validated_too():
    with pytest.raises(CharacterError, match="character 'test': forearm: must be a positive"):
        make(forearm=-0.1)
    with pytest.raises(CharacterError, match="thigh: must be a finite"):
        make(thigh=float("nan"))
    with pytest.raises(CharacterError, match="missing segment"):
        Character("partial", {"thigh": 0.4})
    with pytest.raises(CharacterError, match="unknown segment"):
        make(femur=0.4)
    with pytest.raises(CharacterError, match="non-empty name"):
        Character(" ", FULL)
    assert make(hip_drop=0.0).segments["hip_drop"] == 0.0


# ---------------------------------------------------------------------------------------------
# Actors as characters


def test_character_from_a_built_skeleton_round_trips():
    c = LIBRARY["short-legs"]
    again = character_from_skeleton(build_skeleton(c))
    assert again.name == "short-legs" and again.spine_joints == c.spine_joints
    for k in SEGMENTS:
        assert again.segments[k] == pytest.approx(c.segments[k], abs=1e-12)


def _actor_skeletons(mocap_dir):
    from vrfighter.motion.asf_amc import read_asf
    from vrfighter.motion.io import load_motion
    files = [mocap_dir / "cmu-mocap/bvh/13_17.bvh", mocap_dir / "cmu-mocap/bvh/135_02.bvh",
             mocap_dir / "assimp-boxing-toes/Boxing_Toes.bvh",
             mocap_dir / "bandai-namco-research-motiondataset/dataset-1_kick_normal_001.bvh"]
    out = [load_motion(f).skeleton for f in files if f.exists()]
    out += [read_asf(f) for f in sorted(glob.glob(str(mocap_dir / "hdm05/asf_amc/*.asf")))]
    out += [read_asf(f) for f in sorted(glob.glob(str(mocap_dir / "cmu-mocap/asf_amc/*.asf")))]
    return out


def test_every_actor_of_the_database_as_a_character(mocap_dir):
    actors = _actor_skeletons(mocap_dir)
    assert len(actors) >= 8
    for skeleton in actors:
        body_map = find_body_map(skeleton)
        actor = measure(skeleton, body_map)
        c = character_from_skeleton(skeleton, body_map, actor)
        for k in SEGMENTS:
            assert c.segments[k] == pytest.approx(getattr(actor, k), abs=1e-12), (skeleton.name, k)
        built, m = measured(c)
        for k in SEGMENTS:
            assert getattr(m, k) == pytest.approx(getattr(actor, k), abs=1e-9), (skeleton.name, k)
        assert m.height_m == pytest.approx(actor.height_m, abs=1e-9)
        assert m.leg == pytest.approx(actor.leg, abs=1e-9)
        assert 1 <= c.spine_joints <= 6
        assert all(find_body_map(built).name(p) == j for p, j in CANONICAL_JOINTS.items())


def test_actor_vertebra_count(mocap_dir):
    from vrfighter.motion.io import load_motion
    cmu = load_motion(mocap_dir / "cmu-mocap/bvh/13_17.bvh").skeleton  # LowerBack, Spine
    assert character_from_skeleton(cmu).spine_joints == 2
    boxing = load_motion(mocap_dir / "assimp-boxing-toes/Boxing_Toes.bvh").skeleton  # Ab
    c = character_from_skeleton(boxing, name="boxer", spine_joints=4)
    assert c.name == "boxer" and c.spine_joints == 4 and c.segments["hip_drop"] == 0.0


# ---------------------------------------------------------------------------------------------
# Morphing


def test_smoothstep():
    assert smoothstep(-1) == 0.0 and smoothstep(0) == 0.0 and smoothstep(1) == 1.0
    assert smoothstep(2) == 1.0 and smoothstep(0.5) == 0.5
    u = np.linspace(0, 1, 1001)
    s = np.array([smoothstep(x) for x in u])
    assert (np.diff(s) >= 0).all()


def test_morph_ends_are_exact():
    a, b = LIBRARY["child"], LIBRARY["tall"]
    assert morph(a, b, 0.0) is a and morph(a, b, -0.5) is a
    assert morph(a, b, 1.0) is b and morph(a, b, 3.0) is b
    half = morph(a, b, 0.5)
    for k in SEGMENTS:
        assert half.segments[k] == pytest.approx(0.5 * (a.segments[k] + b.segments[k]), abs=1e-15)
    assert half.height_m == pytest.approx(0.5 * (a.height_m + b.height_m))
    with pytest.raises(ValueError, match="NaN"):
        morph(a, b, float("nan"))


def test_morph_over_time_is_monotonic_continuous_and_eased():
    a, b = LIBRARY["child"], LIBRARY["long-arms"]
    m = Morph(a, b, start_time=10.0, duration=0.5)
    dt = 1e-3
    times = np.arange(9.9, 10.6 + dt / 2, dt)
    chars = [m.at(t) for t in times]
    assert chars[0] is a and chars[-1] is b and m.at(10.5) is b and m.finished(10.5)
    assert not m.finished(10.4999)
    table = np.array([[c.segments[k] for k in SEGMENTS] for c in chars])
    steps = np.diff(table, axis=0)
    direction = np.sign(np.array([b.segments[k] - a.segments[k] for k in SEGMENTS]))
    assert (steps * direction >= -1e-15).all()                         # monotonic per segment
    span = np.abs(table[-1] - table[0])
    # continuous: the largest step is the smoothstep's peak slope (1.5 / duration) x dt
    assert (np.abs(steps).max(axis=0) <= span * 1.5 / 0.5 * dt * 1.01 + 1e-15).all()
    # eased: near both ends the steps are much smaller than the peak
    first = np.abs(table[np.searchsorted(times, 10.0) + 1] - table[0])
    assert (first <= span * 1e-4).all()
    for c in chars[::50]:                                              # each one is usable
        skeleton, measured_m = measured(c)
        assert measured_m.height_m == pytest.approx(c.height_m, abs=1e-9)


def test_morph_to_another_vertebra_count_keeps_the_topology():
    a = LIBRARY["man"]
    b = Character("other", LIBRARY["tall"].segments, spine_joints=5)
    mid = morph(a, b, 0.7)
    assert mid.spine_joints == a.spine_joints
    end = morph(a, b, 1.0)
    assert end.spine_joints == 3 and dict(end.segments) == dict(b.segments)
    assert build_skeleton(end).names == build_skeleton(a).names
    assert Morph(a, b, 0.0, 1.0).at(1.0) is b          # the topology switches once it is over


def test_morph_restarted_mid_way_is_continuous_and_zero_duration_switches():
    a, b, c = LIBRARY["man"], LIBRARY["tall"], LIBRARY["child"]
    first = Morph(a, b, 0.0, 1.0)
    now = first.at(0.4)
    second = Morph(now, c, 0.4, 0.6)
    assert second.at(0.4) is now
    assert second.at(0.4 + 1e-6).height_m == pytest.approx(now.height_m, abs=1e-6)
    instant = Morph(a, b, 5.0, 0.0)
    assert instant.at(4.999) is a and instant.at(5.0) is b and instant.alpha(5.0) == 1.0
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="duration"):
            Morph(a, b, 0.0, bad)
    with pytest.raises(ValueError, match="start_time"):
        Morph(a, b, float("nan"), 1.0)


# ---------------------------------------------------------------------------------------------
# The command


def run_registered(argv, capsys):
    args = cli.build_parser().parse_args(argv)
    code = args.func(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_characters_json(capsys):
    code, out, _ = run_registered(["characters", "--json"], capsys)
    assert code == 0
    listing = json.loads(out)
    names = [c["name"] for c in listing]
    assert names[:6] == ["child", "woman", "man", "tall", "long-arms", "short-legs"]
    for entry in listing:
        assert set(entry) >= {"name", "height_m", "segments", "colour", "spine_joints"}
        assert list(entry["segments"]) == list(SEGMENTS)
        c = LIBRARY[entry["name"]]
        assert entry["height_m"] == pytest.approx(c.height_m, abs=1e-12)
        assert entry["segments"] == pytest.approx(dict(c.segments), abs=1e-12)
        assert entry["spine_joints"] == c.spine_joints and len(entry["colour"]) == 3
    by_name = {e["name"]: e for e in listing}
    for name, height in REQUIRED.items():
        assert by_name[name]["height_m"] == pytest.approx(height, abs=0.02)


def test_characters_text(capsys):
    code, out, _ = run_registered(["characters"], capsys)
    assert code == 0
    lines = out.splitlines()
    assert "child" in lines[1] and "short-legs" in lines[1]
    height_row = next(line for line in lines if line.startswith("height_m"))
    assert "1.200" in height_row and "2.000" in height_row
    assert any(line.startswith("shoulder_width") for line in lines)


def test_characters_other_file_and_errors(tmp_path, capsys):
    good = tmp_path / "mine.toml"
    good.write_text('[characters.giant]\nheight_m = 2.4\ncolour = [1, 1, 1]\n')
    code, out, _ = run_registered(["characters", "--json", "--file", str(good)], capsys)
    assert code == 0 and [c["name"] for c in json.loads(out)] == ["giant"]
    bad = tmp_path / "bad.toml"
    bad.write_text('[characters.giant]\nheight_m = 2.4\nsegments = { forearm = -1 }\n')
    code, out, err = run_registered(["characters", "--file", str(bad)], capsys)
    assert code == 2 and out == ""
    assert f"{bad}: character 'giant': segments.forearm" in err


def test_characters_with_an_actor(mocap_dir, capsys):
    bvh = mocap_dir / "cmu-mocap/bvh/13_17.bvh"
    code, out, _ = run_registered(["characters", "--json", "--actor", str(bvh)], capsys)
    assert code == 0
    actor = json.loads(out)[-1]
    assert actor["name"] == "13_17" and actor["height_m"] == pytest.approx(1.680, abs=0.005)


def test_characters_through_cli_main(capsys):
    assert cli.main(["characters", "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    assert [c["name"] for c in listing][:6] == ["child", "woman", "man", "tall", "long-arms",
                                                "short-legs"]


def test_characters_is_wired_into_the_command_line():
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-m", "vrfighter", "characters", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    listing = {c["name"]: c for c in json.loads(proc.stdout)}
    for name, height in REQUIRED.items():
        assert listing[name]["height_m"] == pytest.approx(height, abs=0.02)


def test_morphed_characters_pass_the_checks_they_skip():
    # morph() skips validation (a convex combination of valid characters is valid): check it
    names = list(LIBRARY)
    for a in names:
        for b in names:
            for alpha in (0.1, 0.5, 0.93):
                m = morph(LIBRARY[a], LIBRARY[b], alpha)
                again = Character(m.name, dict(m.segments), m.spine_joints, m.colour,
                                  m.description, "")
                assert again.segments == m.segments and again.colour == m.colour
                assert hash(m) == hash(m)
