"""The Search (issue 5): alignment, semantics, morphology, determinism, fallback, bad requests,
agreement with the exhaustive reference, on the database of the real takes."""

from __future__ import annotations

import json
import math
import statistics

import numpy as np
import pytest

from vrfighter.bench.bench_retrieval import agrees, regret, request_set, run_query, stratified_clips, synthetic_database
from vrfighter.calibration.library import CHARACTERS_FILE
from vrfighter.motion.alignment import apply_alignment, kovar_align
from vrfighter.motion.characters import build_skeleton, load_characters
from vrfighter.motion.clustering import POSE_POINTS, pose_features, root_frames, to_root
from vrfighter.motion.dbcache import open_database
from vrfighter.motion.io import load_motion
from vrfighter.motion.mirep import MIClip, canonical_targets, layout_of
from vrfighter.motion.retrieval import (LIMBS, STAGES, CloudIndex, Fit, Request, RequestError, Retriever, SearchParams,
                              Selection, Weights, fit_pair, guard_pose, kind_of_limb, pose_of_clip, pose_of_motion)
from vrfighter.motion.strikes import HIT_POINT, KINDS

HEAD_TARGETS = [(x, y, z) for x in (-0.2, 0.0, 0.2) for y in (1.3, 1.6) for z in (0.5, 0.8)]
"""The fixed set of head targets of the morphology test (fighter root frame, m)."""


@pytest.fixture(scope="session")
def db(mocap_dir, tmp_path_factory):
    """The database of every real take, built once per session (its cache shared with the CLI tests)."""
    return open_database(mocap_dir, tmp_path_factory.getbasetemp() / "retrieval-db" / "database.npz")


@pytest.fixture(scope="session")
def characters():
    return load_characters(CHARACTERS_FILE)


@pytest.fixture(scope="session")
def retriever(db, characters):
    return Retriever(db, characters)


@pytest.fixture(scope="session")
def guard(db):
    return guard_pose(db)


@pytest.fixture(scope="session")
def queries(db, characters):
    return request_set(db, characters, 80, seed=3)


@pytest.fixture(scope="session")
def pairs(retriever, queries):
    """Each query's fast and exhaustive selections."""
    return [(run_query(retriever, q), run_query(retriever, q, exhaustive=True)) for q in queries]


# ----------------------------------------------------------------------------- alignment

def _brute_force(target, cloud):
    """The minimum over the angle (translation exact for each), fine grid then refined."""
    def at(thetas):
        c, s = np.cos(thetas)[:, None], np.sin(thetas)[:, None]
        x = c * cloud[:, 0] + s * cloud[:, 2]
        z = -s * cloud[:, 0] + c * cloud[:, 2]
        x0 = (target[:, 0] - x).mean(1, keepdims=True)
        z0 = (target[:, 2] - z).mean(1, keepdims=True)
        return ((target[:, 0] - x - x0) ** 2 + (target[:, 1] - cloud[:, 1]) ** 2
                + (target[:, 2] - z - z0) ** 2).sum(1)

    grid = np.linspace(-np.pi, np.pi, 100001)
    best = int(np.argmin(at(grid)))
    local = np.linspace(grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)], 20001)
    d = at(local)
    return local[np.argmin(d)], d.min()


def test_closed_forms_equal_brute_force_including_the_flipped_cases():
    """kovar_align, the search's matrix form (CloudIndex) and its plain-float pair (fit_pair)
    reach the brute-force minimum over the angle to 1e-6, also where arctan of the ratio would
    land on theta + pi."""
    rng = np.random.default_rng(11)
    flipped = 0
    clouds, targets = [], []
    for _ in range(30):
        cloud = rng.normal(size=(21, 3))
        theta = rng.uniform(-np.pi, np.pi)
        target = apply_alignment(cloud, theta, *rng.normal(size=2)) + rng.normal(scale=0.05, size=(21, 3))
        clouds.append(cloud)
        targets.append(target)
        bf_theta, bf_distance = _brute_force(target, cloud)
        fit = kovar_align(target, cloud)
        d, th, x0, z0 = CloudIndex(cloud[None]).align(target)
        pair = fit_pair(target.tolist(), cloud.tolist())
        for distance, angle in ((fit.distance, fit.theta), (d[0], th[0])):
            assert abs(distance - bf_distance) < 1e-6
            assert abs(np.angle(np.exp(1j * (angle - bf_theta)))) < 1e-3
        assert abs(np.angle(np.exp(1j * (pair.theta - bf_theta)))) < 1e-3
        moved = pair.apply(cloud)
        assert abs(((target - moved) ** 2).sum() - bf_distance) < 1e-6
        flipped += abs(np.angle(np.exp(1j * (np.arctan(np.tan(fit.theta)) - fit.theta)))) > 1
    assert flipped >= 5  # the set holds the cases a ratio arctan gets wrong


def test_cloud_index_equals_kovar_align_batched(db):
    """One query against many stored clouds, and per-row queries, as kovar_align (1e-9)."""
    rng = np.random.default_rng(5)
    index = CloudIndex(db.pose_points)
    rows = np.sort(rng.choice(db.n_poses, 300, replace=False))
    queries = db.pose_points[rng.choice(db.n_poses, 4)].astype(np.float64) + rng.normal(0, 0.05, (4, 21, 3))
    which = rng.integers(0, 4, len(rows))
    d, theta, x0, z0 = index.align(queries, rows, which)
    ref = kovar_align(queries[which], db.pose_points[rows])
    for got, want in ((d, ref.distance), (theta, ref.theta), (x0, ref.x0), (z0, ref.z0)):
        assert np.abs(got - want).max() < 1e-9
    one = index.distances(queries[0])
    assert np.abs(one - kovar_align(queries[0], db.pose_points).distance).max() < 1e-9


def test_current_pose_retargeted_as_the_database_computes_its_poses(db, retriever):
    """The search's plain-float decode of a pose (root frame, facing) gives the database's own
    pose clouds on each actor and its clustering features on the reference body (captured
    clips: a mirrored clip's clouds are the mirror of the actor's, whose left and right differ)."""
    for clip in [c for c in db.clips if not c.mirrored][::17]:
        current = retriever._current(clip.mi, 0)
        row = clip.poses.start
        assert np.abs(np.array(current.local(retriever.actor_bodies[clip.actor])) - db.pose_points[row]).max() < 1e-5
        feature = np.array(current.local(retriever.reference)).reshape(-1)
        assert np.abs(feature - pose_features(clip.mi.frames(slice(0, 1)))[0]).max() < 1e-5


# ----------------------------------------------------------------------------- requests

def test_requests_are_validated_with_clear_errors(retriever, guard, characters):
    assert kind_of_limb("right_foot") == "right_kick" and kind_of_limb("Left-Hand") == "left_punch"
    assert kind_of_limb("left_kick") == "left_kick"
    assert Request.make("right_foot", [0, 1.5, 0.8]) == Request("right_foot", (0.0, 1.5, 0.8))
    bad = [(("left_elbow", (0, 1.5, 0.8)), "unknown limb 'left_elbow'"),
           (("right_hand", (math.nan, 1.5, 0.8)), "finite"),
           (("right_hand", (0, math.inf, 0.8)), "finite"),
           (("right_hand", (50.0, 1.5, 0.8)), "50.0 m from the fighter"),
           (("right_hand", (0, -2.0, 0.8)), "below the floor"),
           (("right_hand", (0, 1.5)), "three numbers"),
           (("right_hand", "0 1.5 0.8"), "three numbers"),
           (("right_hand", ("a", 1.5, 0.8)), "three numbers"),
           ((None, (0, 1.5, 0.8)), "limb must be a string")]
    for (limb, target), words in bad:
        with pytest.raises(RequestError, match=words):
            Request.make(limb, target)
        with pytest.raises(RequestError, match=words):  # and the search refuses it the same way
            retriever.search(guard, "man", (limb, target))
    with pytest.raises(RequestError, match="unknown character 'dwarf'; known: child"):
        retriever.search(guard, "dwarf", ("right_hand", (0, 1.5, 0.8)))
    with pytest.raises(RequestError, match="not a frame"):
        retriever.search(guard, "man", ("right_hand", (0, 1.5, 0.8)), frame=3)
    with pytest.raises(RequestError, match="MIClip"):
        retriever.search(np.zeros((1, 21, 3)), "man", ("right_hand", (0, 1.5, 0.8)))
    broken = guard.frames(slice(0, 1))
    broken.root = broken.root * np.nan
    with pytest.raises(RequestError, match="non-finite"):
        retriever.search(broken, "man", ("right_hand", (0, 1.5, 0.8)))
    assert issubclass(RequestError, ValueError)


def test_a_kind_missing_from_the_database_is_a_clear_error(db, characters, guard):
    no_right_kicks = db.select([c.index for c in db.clips if c.kind != "right_kick"][:30])
    r = Retriever(no_right_kicks, characters)
    with pytest.raises(RequestError, match="no right_kick clip"):
        r.search(guard, "man", ("right_foot", (0, 1.2, 0.8)))
    assert r.search(guard, "man", ("left_hand", (0, 1.4, 0.6))).kind == "left_punch"


# ----------------------------------------------------------------------------- the Selection

def test_semantics_never_another_limb(retriever, pairs, queries, guard):
    """Every selection (fast, exhaustive, fallback or not) is a clip of the requested kind."""
    for q, (fast, exh) in zip(queries, pairs):
        assert fast.kind == exh.kind == q.request.kind
        assert retriever.db.clips[fast.clip_index].kind == q.request.kind
        assert fast.actor == retriever.db.actors[retriever.db.clips[fast.clip_index].actor].name
    for limb in LIMBS:  # far out of reach: the fallback, still the right limb
        for target in ((0.0, 3.5, 0.6), (2.5, 1.0, 2.5), (0.0, 0.0, 0.2)):
            for search in (retriever.search, retriever.exhaustive):
                s = search(guard, "child", (limb, target))
                assert s.kind == LIMBS[limb]


def test_fallback_when_no_box_holds_the_target(retriever, guard):
    s = retriever.search(guard, "child", ("right_hand", (0.0, 3.5, 0.6)))
    assert s.fallback and "no hit box" in s.reason and s.passed_filter == 0
    assert s.kind == "right_punch" and math.isfinite(s.score) and s.constraint_distance > 0.5
    e = retriever.exhaustive(guard, "child", ("right_hand", (0.0, 3.5, 0.6)))
    assert e.fallback and agrees(s, e)
    ok = retriever.search(guard, "man", ("right_hand", (0.3, 1.4, 0.5)))
    assert not ok.fallback and ok.reason == "" and ok.passed_filter > 0


def test_selection_fields_and_json(retriever, guard):
    s = retriever.search(guard, "woman", ("left_foot", (0.0, 1.0, 0.8)))
    assert isinstance(s, Selection) and s.method == "fast" and s.character == "woman"
    assert set(s.stages_ms) == set(STAGES) and all(v >= 0 for v in s.stages_ms.values())
    assert sum(s.stages_ms.values()) <= s.search_ms + 1e-6
    assert s.score == pytest.approx(s.pose_term + s.constraint_term)
    w = retriever.params.weights
    assert s.pose_term == pytest.approx(w.pose * s.pose_distance)
    assert s.constraint_term == pytest.approx(w.constraint * s.constraint_distance)
    clip = retriever.db.clips[s.clip_index]
    assert 0 <= s.start_frame <= s.hit_frame <= clip.hit_index == s.clip_hit_frame
    assert s.per_actor[0].score == pytest.approx(s.score) and s.per_actor[0].clip == s.clip
    assert [a.score for a in s.per_actor] == sorted(a.score for a in s.per_actor)
    out = json.loads(json.dumps(s.to_json()))
    for key, kind in (("clip", str), ("actor", str), ("kind", str), ("start_frame", int), ("hit_frame", int),
                      ("score", float), ("predicted_hit", list), ("fallback", bool), ("search_ms", float)):
        assert isinstance(out[key], kind), key
    assert out["kind"] in KINDS and len(out["predicted_hit"]) == 3


def test_alignment_and_predicted_hit_match_an_independent_retarget(db, retriever, characters, guard):
    """Decoding the chosen clip onto the character with mirep.canonical_targets, aligning it with
    kovar_align onto the current pose on the character: the Selection's alignment and predicted
    hit, to 1e-6; the constraint is eq. 1 and the actor-scale hit point lies at d_cr from it."""
    for name, limb, target in (("child", "right_hand", (0.2, 1.2, 0.5)), ("tall", "left_foot", (0.0, 1.3, 0.9)),
                               ("long-arms", "left_hand", (-0.2, 1.5, 0.6))):
        s = retriever.search(guard, name, (limb, target))
        layout = layout_of(build_skeleton(characters[name]))
        clip = db.clips[s.clip_index]
        start, start_axes, _ = _local_clouds(layout, clip.mi)
        current, _, _ = _local_clouds(layout, guard)
        fit = kovar_align(current[0], start[s.start_frame])
        assert (s.alignment.theta, s.alignment.x0, s.alignment.z0) == pytest.approx((fit.theta, fit.x0, fit.z0), abs=1e-6)
        world = _world(layout, clip.mi)
        hit = (world[s.hit_frame, POSE_POINTS.index(HIT_POINT[clip.kind])] - start_axes[0][s.start_frame]) \
            @ start_axes[1][s.start_frame]
        assert np.allclose(apply_alignment(hit, fit.theta, fit.x0, fit.z0), s.predicted_hit, atol=1e-6)
        actor = db.actors[s.actor_index]
        ratio = actor.chain_lengths[HIT_POINT[s.kind]] / _chain(characters[name], HIT_POINT[s.kind])
        assert np.allclose(s.constraint, np.array(target) * ratio)
        assert np.linalg.norm(np.subtract(s.actor_hit, s.constraint)) == pytest.approx(s.constraint_distance, abs=1e-5)


def _chain(character, point):
    from vrfighter.motion.bodymap import find_body_map
    from vrfighter.motion.morphology import measure

    skeleton = build_skeleton(character)
    return measure(skeleton, find_body_map(skeleton)).chain_lengths[point]


def _world(layout, mi: MIClip) -> np.ndarray:
    targets = canonical_targets(layout, mi)
    return np.stack([targets[layout.points[p]] for p in POSE_POINTS], axis=1)


def _local_clouds(layout, mi: MIClip):
    """Every frame's pose cloud in its own root frame, and the root frames (origins, axes)."""
    world = _world(layout, mi)
    origins, axes = root_frames(world[:, 0], mi.pelvis)
    return to_root(world, origins, axes), (origins, axes), world


def test_deterministic(db, characters, retriever, queries):
    """The same request on the same database: the same Selection, from this retriever or a new one."""
    fresh = Retriever(db, characters)
    for q in queries[:20]:
        a, b, c = run_query(retriever, q), run_query(retriever, q), run_query(fresh, q)
        for s in (b, c):
            assert (s.clip, s.actor, s.start_frame, s.hit_frame, s.fallback, s.per_actor) == \
                (a.clip, a.actor, a.start_frame, a.hit_frame, a.fallback, a.per_actor)
            assert s.score == a.score and s.predicted_hit == a.predicted_hit and s.alignment == a.alignment


# ----------------------------------------------------------------------------- morphology (Fig. 8)

_DECODED: dict = {}


def _hit_distance(layout, clip, start: int, current_cloud, target) -> float:
    """The clip retargeted to ``layout`` from ``start``, aligned onto the current pose: the
    nearest its hit point comes to ``target`` before the clip's hit."""
    key = (id(layout), clip.index)
    if key not in _DECODED:
        _DECODED[key] = _local_clouds(layout, clip.mi)
    local, (origins, axes), world = _DECODED[key]
    fit = kovar_align(current_cloud, local[start])
    h = POSE_POINTS.index(HIT_POINT[clip.kind])
    track = (world[start:clip.hit_index + 1, h] - origins[start]) @ axes[start]
    return float(np.linalg.norm(apply_alignment(track, fit.theta, fit.x0, fit.z0) - target, axis=1).min())


def test_morphology_matters(db, retriever, characters, guard):
    """The paper's Fig. 8: for the same head targets the 1.20 m child and the 2.00 m tall
    character choose different clips for some requests, and every selection, retargeted to its
    character and aligned, brings the hit point nearer the target than the median clip of its
    kind does (each clip from its first frame, retargeted and aligned the same way)."""
    assert characters["child"].height_m == pytest.approx(1.20) and characters["tall"].height_m == pytest.approx(2.00)
    different, worse = 0, []
    for limb in LIMBS:
        kind = LIMBS[limb]
        for target in HEAD_TARGETS:
            chosen = {}
            for name in ("child", "tall"):
                layout = retriever.character(name).body.layout
                current = _local_clouds(layout, guard)[0][0]
                s = retriever.search(guard, name, (limb, target))
                chosen[name] = s.clip
                mine = _hit_distance(layout, db.clips[s.clip_index], s.start_frame, current, np.array(target))
                median = statistics.median(_hit_distance(layout, c, 0, current, np.array(target))
                                           for c in db.clips_of(kind=kind))
                if not mine < median:
                    worse.append((name, limb, target, s.clip, round(mine, 3), round(median, 3)))
            different += chosen["child"] != chosen["tall"]
    assert different >= 5, different
    assert worse == []


# ----------------------------------------------------------------------------- fast against exhaustive

def test_fast_agrees_with_exhaustive(pairs, retriever):
    """Issue 20: the regret (fast score minus the exhaustive best, relative to it) is never
    negative, within 1 % for at least 99 % of the requests, and within the search's tolerance
    wherever the search was not capped."""
    values = np.array([regret(f, e) for f, e in pairs])
    assert values.min() >= -1e-9
    assert np.mean(values <= 0.01) >= 0.99, values.max()
    uncapped = np.array([not f.capped for f, _ in pairs])
    assert (values[uncapped] <= retriever.params.tolerance + 1e-9).all()
    assert np.mean([agrees(f, e) for f, e in pairs]) >= 0.95
    for f, e in pairs:
        assert f.kind == e.kind and f.fallback == e.fallback


def test_regret_on_a_small_synthetic_database_with_a_known_best(db):
    """A few clips and their synthetic variations; the current pose is a captured clip's first
    frame and the target 3 cm beside its hit point (performed by the clip's own actor as a
    character): that pose fits with d_qr = 0 and its approach passes within 3 cm, so the best
    score is at most 4.5 x 0.03, and both searches find a score that low; the regret of a
    search starved of candidates is what its definition says."""
    clip = db.clips_of("right_punch")[2]
    others = [c.index for c in db.clips[::29] if c.index != clip.index]
    small = synthetic_database(db.select([clip.index] + others), 4)
    original = small.clip(clip.name)
    actor = small.actors[original.actor]
    chars = {"self": actor.character}
    r = Retriever(small, chars)
    hit = HIT_POINT[original.kind]
    ratio = actor.chain_lengths[hit] / r.character("self").chain[hit]
    target = (original.trajectory[original.hit_index] + np.array([0.03, 0.0, 0.0])) / ratio
    request = Request.make("right_hand", target)
    best = r.exhaustive(original.mi, "self", request)
    fast = r.search(original.mi, "self", request)
    assert not best.fallback and best.score <= 4.5 * 0.03 + 1e-6
    assert regret(fast, best) <= r.params.tolerance + 1e-9 and fast.score >= best.score - 1e-12
    starved = Retriever(small, chars, SearchParams(max_rows=1, first_groups=1)).search(original.mi, "self", request)
    assert starved.capped
    assert regret(starved, best) == pytest.approx((starved.score - best.score) / best.score)
    assert regret(starved, best) >= -1e-12


def test_the_fast_search_scores_fewer_poses_than_the_exhaustive(pairs):
    """Speed is measured by the benchmark (issue 20: not in timed tests); here the work: the
    fast search scores a fraction of the poses the exhaustive one scores."""
    fast = sum(f.candidates for f, _ in pairs)
    every = sum(e.candidates for _, e in pairs)
    assert fast < 0.8 * every, (fast, every)
    assert all(f.candidates <= e.candidates for f, e in pairs)


# ----------------------------------------------------------------------------- variants

def test_subsets_reclustered_and_synthetic_databases(db, characters, guard):
    """The benchmark's databases: 15 clips (all kinds), 10 clusters, and a synthetic copy."""
    small = db.select(stratified_clips(db, 15))
    assert len(small.clips) == 15 and {c.kind for c in small.clips} == set(KINDS)
    few = db.recluster(10)
    double = synthetic_database(db, 2)
    assert double.n_poses == 2 * db.n_poses and len(double.clips) == 2 * len(db.clips)
    assert double.clips[len(db.clips)].name.endswith("~1")
    for variant in (small, few, double):
        r = Retriever(variant, characters)
        for limb in LIMBS:
            s = r.search(guard, "man", (limb, (0.0, 1.3, 0.7)))
            assert s.kind == LIMBS[limb]
            assert variant.clips[s.clip_index].name == s.clip


def test_current_pose_from_a_take_and_a_clip(mocap_dir, retriever, db):
    motion = load_motion(mocap_dir / "cmu-mocap/bvh/135_02.bvh")
    pose = pose_of_motion(motion, 100)
    assert pose.n_frames == 1
    s = retriever.search(pose, "man", ("left_hand", (-0.2, 1.5, 0.6)))
    assert s.kind == "left_punch"
    with pytest.raises(RequestError, match="not a frame"):
        pose_of_motion(motion, motion.n_frames)
    assert pose_of_clip(db.clips[0], 2).n_frames == 1
    # a frame of a database clip searched in place equals the same frame cut out
    a = retriever.search(db.clips[4].mi, "tall", ("right_foot", (0, 1.1, 0.8)), frame=3)
    b = retriever.search(pose_of_clip(db.clips[4], 3), "tall", ("right_foot", (0, 1.1, 0.8)))
    assert (a.clip, a.start_frame, a.score) == (b.clip, b.start_frame, b.score)


def test_weights_and_params(db, characters, guard):
    """Other weights and margins are taken as given; the pose-dominant preset keeps the weighted
    pose term about 30 times the constraint term."""
    assert Weights.pose_dominant().constraint == pytest.approx(Weights().constraint / 30, rel=0.05)
    r = Retriever(db, characters, SearchParams(weights=Weights(1.0, 0.0), margin=0.3))
    s = r.search(guard, "man", ("right_hand", (0.3, 1.4, 0.5)))
    assert s.constraint_term == 0.0 and s.score == pytest.approx(s.pose_distance)
    assert Fit(0.5, 1.0, 2.0).apply([0.0, 1.0, 0.0]) == pytest.approx([1.0, 1.0, 2.0])
