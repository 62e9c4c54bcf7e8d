"""Retrieval (issue 5): the search's time beside the paper's, how it grows, what the fast path gives up.

On the real database (every take of the data directory), one fixed random request set
(:func:`request_set`: a character of the library, a limb, a guard or in-clip current pose, a
head-height target in front of the fighter):

- the paper's two tables: median search time against the number of clips (15, 30, 45, 60, all;
  stratified by kind, re-clustered with the default k) and against the number of clusters (10,
  50, 100, 200, 1000; every clip), beside the paper's seconds (75 clips: 0.54 s; 15: 0.34 s;
  clusters 10 -> 5.68 s, 50 -> 1.24, 100 -> 0.54, 200 -> 1.56, 1000 -> 4.87);
- fast against exhaustive: median times, their ratio and the agreement (same clip, or a score
  within 5 % of the exhaustive one); how often the fallback was taken;
- the score balance: over the candidates of the searches, the mean weighted pose term over the
  mean weighted constraint term (the paper: pose distances about 30 times the constraint ones);
- **synthetic** databases 10x and 100x larger (:func:`synthetic_database`: every clip replicated
  with perturbed poses and hit trajectories, clustered hierarchically): search time, agreement
  on a smaller request set, and the time to prepare them. Labelled ``synthetic`` in every name.

Goals (issue 5, medians on the 2-core machine): real database <= 2 ms per search, 100x
synthetic <= 8 ms, agreement >= 95 %.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vrfighter.motion.clustering import Clustering, kmeans, members_index, similar_poses
from vrfighter.motion.database import Database
from vrfighter.motion.retrieval import LIMBS, Request, Retriever, Selection

from .harness import Figure

PAPER_CLIPS_S = {15: 0.34, 75: 0.54}
"""The paper's search time (seconds) for 15 clips and for its whole database (75 clips)."""
PAPER_CLUSTERS_S = {10: 5.68, 50: 1.24, 100: 0.54, 200: 1.56, 1000: 4.87}
"""The paper's search time (seconds, 75 clips) against the number of clusters."""
CLIP_COUNTS = (15, 30, 45, 60)
CLUSTER_COUNTS = (10, 50, 100, 200, 1000)
AGREEMENT_TOLERANCE = 0.05


# ----------------------------------------------------------------------------- requests

@dataclass(frozen=True)
class Query:
    """One request of the fixed set: who strikes, from which pose, at what."""

    character: str
    clip: int          # the current pose is frame ``frame`` of this database clip
    frame: int
    request: Request


def request_set(db: Database, characters, n: int, seed: int = 0) -> list[Query]:
    """``n`` requests drawn with ``seed``: a character of ``characters`` and a limb, uniformly;
    the current pose is a clip's first frame (a guard, 70 %) or a random frame of it; the
    target a head in front of the fighter: x in [-0.5, 0.5], y in [1.0, 1.8], z in [0.3, 1.2] m."""
    rng = np.random.default_rng(seed)
    names = list(characters)
    limbs = list(LIMBS)
    out = []
    for _ in range(n):
        clip = db.clips[int(rng.integers(len(db.clips)))]
        frame = 0 if rng.random() < 0.7 else int(rng.integers(clip.n_frames))
        target = (float(rng.uniform(-0.5, 0.5)), float(rng.uniform(1.0, 1.8)), float(rng.uniform(0.3, 1.2)))
        out.append(Query(names[int(rng.integers(len(names)))], clip.index, frame,
                         Request.make(limbs[int(rng.integers(len(limbs)))], target)))
    return out


def run_query(retriever: Retriever, q: Query, *, exhaustive: bool = False, source: Database | None = None
              ) -> Selection:
    """Search one query (the current pose taken from ``source``, default the retriever's database)."""
    clip = (source or retriever.db).clips[q.clip]
    fn = retriever.exhaustive if exhaustive else retriever.search
    return fn(clip.mi, q.character, q.request, frame=q.frame)


def agrees(fast: Selection, reference: Selection, tolerance: float = AGREEMENT_TOLERANCE) -> bool:
    """The issue's agreement: the same clip, or a score within ``tolerance`` of the reference."""
    return fast.clip == reference.clip or abs(fast.score - reference.score) <= tolerance * abs(reference.score)


def timed_searches(retriever: Retriever, queries, repeats: int, source: Database | None = None,
                   exhaustive: bool = False) -> tuple[list[float], list[Selection]]:
    """Per query the median ``search_ms`` over ``repeats`` runs (after one warm-up run), and the
    selections."""
    times, selections = [], []
    for q in queries:
        run_query(retriever, q, exhaustive=exhaustive, source=source)
        runs = [run_query(retriever, q, exhaustive=exhaustive, source=source) for _ in range(repeats)]
        times.append(statistics.median(s.search_ms for s in runs))
        selections.append(runs[0])
    return times, selections


# ----------------------------------------------------------------------------- databases

def stratified_clips(db: Database, count: int, seed: int = 0) -> list[int]:
    """``count`` clip indices drawn with ``seed``, each kind in proportion (at least one each)."""
    rng = np.random.default_rng(seed)
    by_kind: dict[str, list[int]] = {}
    for c in db.clips:
        by_kind.setdefault(c.kind, []).append(c.index)
    total = len(db.clips)
    share = {k: count * len(v) / total for k, v in by_kind.items()}
    quota = {k: min(len(by_kind[k]), max(1, int(v))) for k, v in share.items()}
    while sum(quota.values()) < min(count, total):  # largest remainders first
        k = max((k for k in quota if quota[k] < len(by_kind[k])), key=lambda k: (share[k] - quota[k], k))
        quota[k] += 1
    while sum(quota.values()) > count:
        quota[max(quota, key=lambda k: (quota[k], k))] -= 1
    chosen = []
    for kind in sorted(by_kind):
        chosen += sorted(rng.choice(by_kind[kind], size=min(quota[kind], len(by_kind[kind])), replace=False).tolist())
    return sorted(chosen)


def synthetic_database(db: Database, factor: int, *, seed: int = 0, pose_noise: float = 0.005,
                       trajectory_noise: float = 0.005) -> Database:
    """A **synthetic** database ``factor`` times larger: every clip replicated (copy 0 is the
    original, copy r is named ``<clip>~r``), each copy's pose clouds, features and hit
    trajectory perturbed (Gaussian, ``pose_noise`` and ``trajectory_noise`` m per coordinate,
    about a capture's noise), the box recomputed. The representation clips are shared. Clustered hierarchically: each cluster of ``db`` split by k-means into clusters
    of about the real database's size, similar-pose links searched within the original cluster
    (a full k-means and all-pairs links on 450k poses would take hours)."""
    from vrfighter.motion.database import Clip

    rng = np.random.default_rng(seed)
    n = db.n_poses
    clips, offsets = [], 0
    for r in range(factor):
        for c in db.clips:
            traj = c.trajectory
            if r:
                traj = traj + rng.normal(0.0, trajectory_noise, traj.shape)
            box = np.stack([traj.min(axis=0), traj.max(axis=0)])
            size = c.poses.stop - c.poses.start
            clips.append(Clip(**{**c.__dict__, "index": len(clips), "name": f"{c.name}~{r}" if r else c.name,
                                 "trajectory": traj, "box": box,
                                 "poses": slice(offsets + c.poses.start, offsets + c.poses.start + size)}))
        offsets += n

    def tile(a):
        return np.concatenate([a] * factor)

    points = tile(db.pose_points).astype(np.float32)
    features = tile(db.pose_features).astype(np.float32)
    points[n:] += rng.normal(0.0, pose_noise, points[n:].shape).astype(np.float32)
    features[n:] += rng.normal(0.0, pose_noise, features[n:].shape).astype(np.float32)
    pose_clip = np.concatenate([db.pose_clip + r * len(db.clips) for r in range(factor)]).astype(np.int32)
    clustering = _hierarchical_clustering(db.clustering, features, pose_clip, factor, n, db.config.n_links)
    return Database(**{**db.__dict__, "clips": clips, "pose_clip": pose_clip, "pose_frame": tile(db.pose_frame),
                       "pose_actor": tile(db.pose_actor), "pose_before_hit": tile(db.pose_before_hit),
                       "pose_points": points, "pose_features": features, "clustering": clustering,
                       "subset": True, "data_dir": f"synthetic {factor}x of {db.data_dir}"})


def _hierarchical_clustering(base: Clustering, features: np.ndarray, pose_clip: np.ndarray, factor: int,
                             n: int, n_links: int) -> Clustering:
    """Each cluster of ``base`` (over the first ``n`` rows) with all its copies, split by k-means
    into clusters of about the base's mean size; links within the base cluster."""
    per_cluster = max(1.0, n / base.k)
    labels = np.empty(len(features), dtype=np.int32)
    links = np.full((len(features), n_links), -1, dtype=np.int32)
    link_d = np.full((len(features), n_links), np.inf, dtype=np.float32)
    centroids = []
    for c in range(base.k):
        rows = np.concatenate([base.members(c) + r * n for r in range(factor)])
        if len(rows) == 0:
            continue
        k = max(1, int(round(len(rows) / per_cluster)))
        result = kmeans(features[rows], k, seed=c, max_iter=25)
        labels[rows] = result.labels + len(centroids)
        centroids.extend(result.centroids)
        index, dist = similar_poses(features[rows], n_links, pose_clip[rows])
        links[rows] = np.where(index >= 0, rows[np.maximum(index, 0)], -1)
        link_d[rows] = dist
    centroids = np.array(centroids, dtype=np.float32)
    order, offsets = members_index(labels, len(centroids))
    return Clustering(centroids, labels, order, offsets, links, link_d, 0, True, 0.0, base.seed)


# ----------------------------------------------------------------------------- the figures

def _median(values) -> float:
    return float(statistics.median(values)) if values else float("nan")


def run(data_dir: Path, quick: bool = False) -> list[Figure]:
    """Measure and return the figures (milliseconds per search, medians; ratios; counts)."""
    from vrfighter.calibration.library import CHARACTERS_FILE
    from vrfighter.motion.characters import load_characters
    from vrfighter.motion.database import discover_takes
    from vrfighter.motion.dbcache import open_database
    from vrfighter.runtime.data.cache import default_cache_path

    takes, _ = discover_takes(data_dir) if Path(data_dir).is_dir() else ([], [])
    if not takes:
        return [Figure("retrieval_search_ms", None, "ms", f"no takes under {data_dir}")]
    characters = load_characters(CHARACTERS_FILE)
    db = open_database(data_dir, default_cache_path(Path(data_dir)), write_errors="warn")
    n_requests = 40 if quick else 200
    repeats = 1 if quick else 3
    queries = request_set(db, characters, n_requests)
    figures: list[Figure] = []

    # the real database: fast against exhaustive
    retriever = Retriever(db, characters)
    fast_ms, fast = timed_searches(retriever, queries, repeats)
    exh_ms, exh = timed_searches(retriever, queries, repeats, exhaustive=True)
    agreement = np.mean([agrees(f, e) for f, e in zip(fast, exh)])
    stages = {k: _median([s.stages_ms[k] for s in fast]) for k in fast[0].stages_ms}
    info = f"{len(db.clips)} clips, {db.n_poses} poses, {db.clustering.k} clusters, {len(db.actors)} actors"
    figures += [
        Figure("retrieval_search_ms", _median(fast_ms), "ms", f"fast search, real database ({info}), median of "
               f"{n_requests} requests (goal <= 2 ms; paper 540 ms for 75 clips)"),
        Figure("retrieval_search_p90_ms", float(np.percentile(fast_ms, 90)), "ms", "90th percentile"),
        Figure("retrieval_exhaustive_ms", _median(exh_ms), "ms", "exhaustive reference, same requests"),
        Figure("retrieval_exhaustive_ratio", _median(exh_ms) / _median(fast_ms), "x", "exhaustive / fast time"),
        Figure("retrieval_agreement", 100.0 * agreement, "%", "fast = exhaustive clip, or score within 5 % "
               "(goal >= 95 %)"),
        Figure("retrieval_score_excess", 100.0 * _median([(f.score - e.score) / e.score for f, e in zip(fast, exh)]),
               "%", "median (fast - exhaustive) / exhaustive score"),
        Figure("retrieval_fallback", 100.0 * np.mean([s.fallback for s in fast]), "%",
               "requests no hit box could serve (fallback)"),
        Figure("retrieval_stages_ms", sum(stages.values()), "ms",
               "median per stage: " + ", ".join(f"{k} {v:.3f}" for k, v in stages.items())),
    ]
    figures += _balance(retriever, exh)

    # the paper's table 1: against the number of clips
    for count in CLIP_COUNTS + (len(db.clips),):
        if count > len(db.clips):
            continue
        sub = db if count == len(db.clips) else db.select(stratified_clips(db, count))
        r = retriever if sub is db else Retriever(sub, characters)
        ms, _ = timed_searches(r, request_set(sub, characters, n_requests, seed=1), repeats)
        whole = count == len(db.clips)
        paper = PAPER_CLIPS_S[75] if whole else PAPER_CLIPS_S.get(count)
        paper_text = (f"paper {paper:.2f} s" + (" (its 75 clips)" if whole else "")) if paper else "paper: -"
        figures.append(Figure(f"retrieval_clips_{'all' if whole else count}_ms", _median(ms), "ms",
                              f"{count} clips, {sub.n_poses} poses, {sub.clustering.k} clusters; {paper_text}"))

    # the paper's table 2: against the number of clusters (every clip)
    for k in CLUSTER_COUNTS:
        ms, sel = timed_searches(Retriever(db.recluster(k), characters), queries, repeats)
        agree_k = np.mean([agrees(f, e) for f, e in zip(sel, exh)])
        figures.append(Figure(f"retrieval_clusters_{k}_ms", _median(ms), "ms",
                              f"{k} clusters, {len(db.clips)} clips; agreement {100 * agree_k:.0f} %; "
                              f"paper {PAPER_CLUSTERS_S[k]:.2f} s"))

    # synthetic databases
    for factor in (10, 100):
        started = time.perf_counter()
        big = synthetic_database(db, factor)
        built = time.perf_counter() - started
        started = time.perf_counter()
        r = Retriever(big, characters)
        prepared = time.perf_counter() - started
        few = queries[: (10 if quick else 40)]
        ms, sel = timed_searches(r, few, repeats, source=db)
        ref_ms, ref = timed_searches(r, few, 1, source=db, exhaustive=True)
        strict = np.mean([agrees(f, e) for f, e in zip(sel, ref)])
        source = np.mean([same_source(f, e) or agrees(f, e) for f, e in zip(sel, ref)])
        excess = _median([(f.score - e.score) / e.score for f, e in zip(sel, ref)])
        goal = " (goal <= 8 ms)" if factor == 100 else ""
        figures += [
            Figure(f"retrieval_synthetic_{factor}x_ms", _median(ms), "ms",
                   f"SYNTHETIC {factor}x: {len(big.clips)} clips, {big.n_poses} poses, {big.clustering.k} "
                   f"clusters, median of {len(few)} requests{goal}"),
            Figure(f"retrieval_synthetic_{factor}x_p90_ms", float(np.percentile(ms, 90)), "ms",
                   f"SYNTHETIC {factor}x: 90th percentile"),
            Figure(f"retrieval_synthetic_{factor}x_exhaustive_ms", _median(ref_ms), "ms",
                   f"SYNTHETIC {factor}x exhaustive ({_median(ref_ms) / _median(ms):.0f}x the fast time)"),
            Figure(f"retrieval_synthetic_{factor}x_agreement", 100.0 * strict, "%",
                   f"SYNTHETIC {factor}x: same clip or score within 5 %; {100 * source:.0f} % counting any "
                   f"copy of the same clip; median score excess {100 * excess:.1f} %"),
            Figure(f"retrieval_synthetic_{factor}x_prepare_s", built + prepared, "s",
                   f"SYNTHETIC {factor}x: make + cluster {built:.1f} s, Retriever {prepared:.2f} s"),
        ]
        del big, r
    return figures


def same_source(fast: Selection, reference: Selection) -> bool:
    """Both chose copies of the same real clip (synthetic copies are named ``<clip>~<copy>``)."""
    return fast.clip.split("~")[0] == reference.clip.split("~")[0]


def _balance(retriever: Retriever, selections) -> list[Figure]:
    """The balance of the score over the candidates that passed the filter: the raw ratio of
    the mean pose distance to the mean constraint distance, and the weighted one (the paper: its
    pose distances about 30 times its constraint distances)."""
    w = retriever.params.weights
    terms = np.array([s.mean_terms for s in selections if not s.fallback and np.isfinite(s.mean_terms[0])])
    if not len(terms):
        return [Figure("retrieval_raw_ratio", None, "x", "no request passed the filter")]
    pose, cons = terms[:, 0].mean(), terms[:, 1].mean()
    return [
        Figure("retrieval_raw_ratio", float((pose / w.pose) / (cons / w.constraint)), "x",
               "mean d_qr (m^2) / mean d_cr (m) of the candidates passing the filter (paper: about 30, its units)"),
        Figure("retrieval_balance", float(pose / cons), "x",
               f"the same, weighted (weights {w.pose:g}, {w.constraint:g}: the terms weigh alike on average)"),
    ]


def format_tables(figures: list[Figure]) -> str:
    """The paper's two tables and the synthetic rows, ours beside the paper's, as text."""
    by = {f.name: f for f in figures}
    lines = ["search time against the number of clips (paper: Pentium M 2.4 GHz, 75 clips)",
             f"  {'clips':>6}  {'ours (ms)':>10}  {'paper (s)':>9}"]
    for name, f in by.items():
        if name.startswith("retrieval_clips_"):
            count = name[len("retrieval_clips_"):-3]
            paper = PAPER_CLIPS_S.get(int(count)) if count.isdigit() else PAPER_CLIPS_S[75]
            lines.append(f"  {count:>6}  {f.value:>10.3f}  {('%.2f' % paper) if paper else '-':>9}")
    lines += ["search time against the number of clusters (all clips)",
              f"  {'k':>6}  {'ours (ms)':>10}  {'paper (s)':>9}"]
    for k in CLUSTER_COUNTS:
        f = by.get(f"retrieval_clusters_{k}_ms")
        if f is not None:
            lines.append(f"  {k:>6}  {f.value:>10.3f}  {PAPER_CLUSTERS_S[k]:>9.2f}")
    lines.append("other figures")
    for name, f in by.items():
        if not (name.startswith("retrieval_clips_") or name.startswith("retrieval_clusters_")):
            value = "n/a" if f.value is None else f"{f.value:.3f}"
            lines.append(f"  {name:<40} {value:>10} {f.unit:<3} {f.detail}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m bench.bench_retrieval [--quick] [--data DIR]``: print the tables."""
    import argparse

    from vrfighter.runtime.data.datadir import resolve_data_dir

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", metavar="DIR")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    data = resolve_data_dir(args.data)
    print(format_tables(run(data.path, quick=args.quick)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
