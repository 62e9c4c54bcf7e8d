"""Retrieval (issues 5, 20): the search's time beside the paper's, and its regret at 1x, 10x, 100x.

On the real database (every take of the data directory, every clip also mirrored), one fixed
random request set (:func:`request_set`: a character of the library, a limb, a guard or in-clip
current pose, a head-height target in front of the fighter):

- the paper's table: median search time against the number of clips (15, 30, 45, 60, all),
  beside the paper's seconds (75 clips: 0.54 s; 15: 0.34 s). (The paper's second table, time
  against the number of clusters, no longer applies: the fast search scores groups of poses
  best-first by a bound, :mod:`vrfighter.motion.bounds`, not clusters);
- fast against exhaustive, in the same run: times and the **regret** (:func:`regret`: the fast
  selection's score minus the exhaustive best, relative to the best): the share of requests
  within 1 % (goal >= 99 %) and the worst; the **fallback** rate (no hit box holds the
  target) within the character's reach and out of it (goal within reach <= 5 %);
- **synthetic** databases 10x and 100x larger built from distinct variations of every clip
  (:func:`synthetic_database`: time warps, amplitude changes, copies retargeted to actors of
  other sizes, plus capture noise): p50/p90 search time (goal p90 <= 8 ms at 100x), regret,
  fallback, the time to make them (cold) and prepare the search, memory. Labelled ``synthetic``.

The machine is shared: times are wall-clock medians and include waiting for a core.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vrfighter.motion.database import Database
from vrfighter.motion.retrieval import LIMBS, Request, Retriever, Selection

from .harness import Figure

PAPER_CLIPS_S = {15: 0.34, 75: 0.54}
"""The paper's search time (seconds) for 15 clips and for its whole database (75 clips)."""
PAPER_CLUSTERS_S = {10: 5.68, 50: 1.24, 100: 0.54, 200: 1.56, 1000: 4.87}
"""The paper's search time (seconds, 75 clips) against the number of clusters."""
CLIP_COUNTS = (15, 30, 45, 60)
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
        if repeats <= 0:  # one run, no warm-up (the slow exhaustive reference on big databases)
            runs = [run_query(retriever, q, exhaustive=exhaustive, source=source)]
            times.append(runs[0].search_ms)
            selections.append(runs[0])
            continue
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


VARIATIONS = ("time_warp", "amplitude", "retargeted")
"""The kinds of synthetic copy, in turn: copy r is ``VARIATIONS[(r - 1) % 3]``."""


def _scaled_actors(db: Database, scales) -> list:
    """Per scale, every actor of ``db`` retargeted to a body ``scale`` times its size (its
    skeleton's metres per unit scaled: every bone, so the normalized clips replay on it as the
    original scaled)."""
    from dataclasses import replace

    from vrfighter.motion.database import make_actor

    out = []
    for s in scales:
        for a in db.actors:
            skeleton = replace(a.skeleton, scale_to_m=a.skeleton.scale_to_m * float(s))
            out.append(make_actor(f"{a.name}*{s:.3f}", skeleton, a.takes, a.reference))
    return out


def _warp(values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``values (F, ...)`` linearly interpolated at fractional frames ``at (M,)``."""
    lo = np.clip(np.floor(at).astype(np.int64), 0, len(values) - 1)
    hi = np.minimum(lo + 1, len(values) - 1)
    t = (at - lo).reshape((-1,) + (1,) * (values.ndim - 1))
    return values[lo] * (1.0 - t) + values[hi] * t


def synthetic_database(db: Database, factor: int, *, seed: int = 0, noise: float = 0.003) -> Database:
    """A **synthetic** database ``factor`` times larger, built from *distinct* variations of
    every clip (copy 0 is the original; copy r, named ``<clip>~r``, is, in turn):

    - ``time_warp``: the clip replayed on a non-uniform clock ``t' = T (t / T)^gamma``, gamma in
      [0.75, 1.33] (the approach slower or faster, the hit at another frame): hit trajectory,
      root path and pose clouds interpolated at the warped frames;
    - ``amplitude``: the strike's excursion from its first pose scaled by a in [0.8, 1.2] (a
      shorter or longer strike: pose clouds and hit trajectory about their first frame);
    - ``retargeted``: the clip performed by the actor scaled by s in [0.85, 1.18] (a new actor of
      that size, :func:`_scaled_actors`; clouds, trajectory and root path scaled);

    each with Gaussian noise of ``noise`` m on clouds and trajectory, the box recomputed. The
    representation clips (time-warped ones re-sampled) are shared otherwise. The clustering is
    the original's labels repeated (the search does not use it). Marked ``subset``."""
    from vrfighter.motion.clustering import Clustering
    from vrfighter.motion.database import Clip

    rng = np.random.default_rng(seed)
    n_scales = max(1, min(8, (factor - 1 + 2) // 3))
    scales = np.linspace(0.85, 1.18, n_scales)
    scaled = _scaled_actors(db, scales) if factor > 1 else []
    actors = list(db.actors) + scaled
    n_actors = len(db.actors)
    clips: list = list(db.clips)
    parts = {k: [getattr(db, k)] for k in ("pose_clip", "pose_frame", "pose_actor", "pose_before_hit",
                                          "pose_points", "pose_features")}
    offset = db.n_poses
    for r in range(1, factor):
        variation = VARIATIONS[(r - 1) % 3]
        for c in db.clips:
            rows = np.arange(c.poses.start, c.poses.stop)
            frames = db.pose_frame[rows].astype(np.float64)
            points = db.pose_points[rows].astype(np.float64)
            feats = db.pose_features[rows].astype(np.float64)
            traj, root, yaw, mi, hit, actor = c.trajectory, c.root_position, c.root_yaw, c.mi, c.hit_index, c.actor
            if variation == "time_warp":
                gamma = float(np.exp(rng.uniform(np.log(0.75), np.log(1.33))))
                span = max(c.n_frames - 1, 1)
                at = span * (np.arange(c.n_frames) / span) ** gamma          # new frame -> old frame
                traj, root, yaw = _warp(traj, at), _warp(root, at), _warp(yaw, at)
                mi = mi.frames(np.round(at).astype(np.int64))
                hit = int(np.clip(np.round(span * (hit / span) ** (1.0 / gamma)), 0, c.n_frames - 1))
                old = at[frames.astype(np.int64)]                          # each row's old frame
                stride = frames[1] - frames[0] if len(frames) > 1 else 1.0
                points, feats = _warp(points, old / stride), _warp(feats, old / stride)
            elif variation == "amplitude":
                a = float(rng.uniform(0.8, 1.2))
                points = points[:1] + a * (points - points[:1])
                feats = feats[:1] + a * (feats - feats[:1])
                traj = traj[:1] + a * (traj - traj[:1])
            else:
                k = int(rng.integers(len(scales)))
                s = float(scales[k])
                points, traj, root = points * s, traj * s, root * s
                actor = n_actors + k * n_actors + c.actor
            points = points + rng.normal(0.0, noise, points.shape)
            traj = traj + rng.normal(0.0, noise, traj.shape)
            before = frames <= hit
            clips.append(Clip(**{**c.__dict__, "index": len(clips), "name": f"{c.name}~{r}", "actor": actor,
                                 "hit_frame": c.start + hit, "mi": mi, "trajectory": traj,
                                 "box": np.stack([traj.min(axis=0), traj.max(axis=0)]),
                                 "root_position": root, "root_yaw": yaw,
                                 "poses": slice(offset, offset + len(rows))}))
            parts["pose_clip"].append(np.full(len(rows), len(clips) - 1, np.int32))
            parts["pose_frame"].append(db.pose_frame[rows])
            parts["pose_actor"].append(np.full(len(rows), actor, np.int32))
            parts["pose_before_hit"].append(before)
            parts["pose_points"].append(points.astype(np.float32))
            parts["pose_features"].append(feats.astype(np.float32))
            offset += len(rows)
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    base = db.clustering
    labels = np.tile(base.labels, factor)
    order = np.argsort(labels, kind="stable").astype(np.int32)
    offsets = np.zeros(base.k + 1, dtype=np.int64)
    np.cumsum(np.bincount(labels, minlength=base.k), out=offsets[1:])
    links = np.full((len(labels), base.links.shape[1]), -1, dtype=np.int32)
    clustering = Clustering(base.centroids, labels, order, offsets, links,
                            np.full(links.shape, np.inf, np.float32), 0, True, 0.0, base.seed)
    return Database(**{**db.__dict__, "actors": actors, "clips": clips, **arrays, "clustering": clustering,
                       "base_clustering": None, "subset": True,
                       "data_dir": f"synthetic {factor}x of {db.data_dir}"})


# ----------------------------------------------------------------------------- the figures

def _median(values) -> float:
    return float(statistics.median(values)) if values else float("nan")


def regret(selected: Selection, reference: Selection) -> float:
    """The issue's regret: ``(selected score - best score) / best score``, the best being the
    exhaustive search's (same request, same run)."""
    return (selected.score - reference.score) / abs(reference.score) if reference.score else 0.0


def regret_figures(name: str, label: str, fast, reference, reach) -> list[Figure]:
    """Share of requests with regret <= 1 % (goal >= 99 %), the worst regret, and the
    fallback rates (no hit box holds the target) within and out of the character's reach
    (:meth:`~vrfighter.motion.retrieval.Retriever.within_reach`; goal within reach <= 5 %)."""
    values = np.array([regret(f, e) for f, e in zip(fast, reference)])
    reach = np.asarray(reach, dtype=bool)
    fb = np.array([f.fallback for f in fast])
    inside = f"{100 * fb[reach].mean():.1f} %" if reach.any() else "n/a"
    outside = f"{100 * fb[~reach].mean():.1f} %" if (~reach).any() else "n/a"
    return [
        Figure(f"{name}_regret_within_1pct", 100.0 * float(np.mean(values <= 0.01)), "%",
               f"{label}: requests whose selection scores within 1 % of the exhaustive best (goal >= 99 %)"),
        Figure(f"{name}_regret_worst", 100.0 * float(values.max()), "%", f"{label}: worst regret"),
        Figure(f"{name}_fallback_within_reach", 100.0 * float(fb[reach].mean()) if reach.any() else None, "%",
               f"{label}: fallback within reach ({int(reach.sum())} requests; goal <= 5 %); "
               f"out of reach {outside} ({int((~reach).sum())} requests)"),
    ]


def _rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def search_memory_mb(retriever: Retriever) -> float:
    """The arrays the search keeps beside the database's own (MB): the retriever's NumPy
    arrays and those of its groups and cloud indexes."""
    seen, total = set(), 0

    def add(obj):
        nonlocal total
        for v in vars(obj).values():
            if isinstance(v, np.ndarray) and id(v) not in seen and v.base is None:
                seen.add(id(v))
                total += v.nbytes

    for obj in (retriever, retriever.groups, retriever.points, retriever.centres):
        add(obj)
    return total / 1e6


def run(data_dir: Path, quick: bool = False) -> list[Figure]:
    """Measure and return the figures (milliseconds per search; regrets; rates; seconds; MB)."""
    from vrfighter.calibration.library import CHARACTERS_FILE
    from vrfighter.motion.characters import load_characters
    from vrfighter.motion.database import discover_takes
    from vrfighter.motion.dbcache import open_database
    from vrfighter.runtime.cmd_db import default_cache_path

    takes, _ = discover_takes(data_dir) if Path(data_dir).is_dir() else ([], [])
    if not takes:
        return [Figure("retrieval_search_ms", None, "ms", f"no takes under {data_dir}")]
    characters = load_characters(CHARACTERS_FILE)
    started = time.perf_counter()
    db = open_database(data_dir, default_cache_path(Path(data_dir)), write_errors="warn")
    load_s = time.perf_counter() - started
    n_requests = 40 if quick else 200
    repeats = 1 if quick else 3
    queries = request_set(db, characters, n_requests)
    figures: list[Figure] = []

    # the real database: fast against exhaustive
    started = time.perf_counter()
    retriever = Retriever(db, characters)
    prepare_s = time.perf_counter() - started
    fast_ms, fast = timed_searches(retriever, queries, repeats)
    exh_ms, exh = timed_searches(retriever, queries, repeats, exhaustive=True)
    reach = [within(retriever, q) for q in queries]
    stages = {k: _median([s.stages_ms[k] for s in fast]) for k in fast[0].stages_ms}
    info = (f"{len(db.clips)} clips ({db.n_mirrored} mirrored), {db.n_poses} poses, {len(db.actors)} actors, "
            f"{retriever.groups.n} groups")
    figures += [
        Figure("retrieval_search_ms", _median(fast_ms), "ms", f"fast search, real database ({info}), median of "
               f"{n_requests} requests (goal <= 2 ms; paper 540 ms for 75 clips)"),
        Figure("retrieval_search_p90_ms", float(np.percentile(fast_ms, 90)), "ms", "90th percentile"),
        Figure("retrieval_exhaustive_ms", _median(exh_ms), "ms", "exhaustive reference, same requests"),
        Figure("retrieval_exhaustive_ratio", _median(exh_ms) / _median(fast_ms), "x", "exhaustive / fast time"),
        Figure("retrieval_agreement", 100.0 * np.mean([agrees(f, e) for f, e in zip(fast, exh)]), "%",
               "fast = exhaustive clip, or score within 5 % (the old measure)"),
        *regret_figures("retrieval", "real", fast, exh, reach),
        Figure("retrieval_fallback", 100.0 * np.mean([s.fallback for s in fast]), "%",
               "all requests no hit box could serve (fallback)"),
        Figure("retrieval_mirrored_selected", 100.0 * np.mean([s.mirrored for s in fast]), "%",
               "selections of a mirrored clip"),
        Figure("retrieval_stages_ms", sum(stages.values()), "ms",
               "median per stage: " + ", ".join(f"{k} {v:.3f}" for k, v in stages.items())),
        Figure("retrieval_load_s", load_s, "s", f"real database opened ({db.cache_status or 'built'}); "
               f"Retriever {prepare_s:.2f} s"),
        Figure("retrieval_search_memory_mb", search_memory_mb(retriever), "MB",
               f"search arrays beside the database's (pose rows {db.pose_points.nbytes / 1e6:.1f} MB)"),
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

    # synthetic databases
    for factor in (10, 100):
        rss0 = _rss_mb()
        started = time.perf_counter()
        big = synthetic_database(db, factor)
        built = time.perf_counter() - started
        started = time.perf_counter()
        r = Retriever(big, characters)
        prepared = time.perf_counter() - started
        few = queries[: (10 if quick else 100)]
        ms, sel = timed_searches(r, few, repeats, source=db)
        ref_ms, ref = timed_searches(r, few, 0, source=db, exhaustive=True)
        goal = " (goal <= 8 ms)" if factor == 100 else ""
        label = f"SYNTHETIC {factor}x"
        figures += [
            Figure(f"retrieval_synthetic_{factor}x_ms", _median(ms), "ms",
                   f"{label}: {len(big.clips)} clips, {big.n_poses} poses, {len(big.actors)} actors, "
                   f"{r.groups.n} groups, median of {len(few)} requests"),
            Figure(f"retrieval_synthetic_{factor}x_p90_ms", float(np.percentile(ms, 90)), "ms",
                   f"{label}: 90th percentile{goal}; capped {100 * np.mean([s.capped for s in sel]):.0f} %"),
            Figure(f"retrieval_synthetic_{factor}x_exhaustive_ms", _median(ref_ms), "ms",
                   f"{label} exhaustive ({_median(ref_ms) / _median(ms):.0f}x the fast time)"),
            *regret_figures(f"retrieval_synthetic_{factor}x", label, sel, ref, [within(r, q, db) for q in few]),
            Figure(f"retrieval_synthetic_{factor}x_prepare_s", built + prepared, "s",
                   f"{label}: made {built:.1f} s (cold, not cached), Retriever {prepared:.2f} s"),
            Figure(f"retrieval_synthetic_{factor}x_memory_mb", _rss_mb() - rss0, "MB",
                   f"{label}: peak resident growth; search arrays {search_memory_mb(r):.0f} MB, pose rows "
                   f"{(big.pose_points.nbytes + big.pose_features.nbytes) / 1e6:.0f} MB"),
        ]
        del big, r
    return figures


def within(retriever: Retriever, q: Query, source: Database | None = None) -> bool:
    """The query's target is within the character's reach (:meth:`Retriever.within_reach`)."""
    clip = (source or retriever.db).clips[q.clip]
    return retriever.within_reach(clip.mi, q.character, q.request, frame=q.frame)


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
    """The paper's table (time against clips) and the other figures, ours beside the paper's."""
    by = {f.name: f for f in figures}
    lines = ["search time against the number of clips (paper: Pentium M 2.4 GHz, 75 clips)",
             f"  {'clips':>6}  {'ours (ms)':>10}  {'paper (s)':>9}"]
    for name, f in by.items():
        if name.startswith("retrieval_clips_"):
            count = name[len("retrieval_clips_"):-3]
            paper = PAPER_CLIPS_S.get(int(count)) if count.isdigit() else PAPER_CLIPS_S[75]
            lines.append(f"  {count:>6}  {f.value:>10.3f}  {('%.2f' % paper) if paper else '-':>9}")
    lines.append("other figures")
    for name, f in by.items():
        if not name.startswith("retrieval_clips_"):
            value = "n/a" if f.value is None else f"{f.value:.3f}"
            lines.append(f"  {name:<40} {value:>10} {f.unit:<3} {f.detail}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m bench.bench_retrieval [--quick] [--data DIR]``: print the tables."""
    import argparse

    from vrfighter.runtime.datadir import resolve_data_dir

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", metavar="DIR")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    data = resolve_data_dir(args.data)
    print(format_tables(run(data.path, quick=args.quick)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
