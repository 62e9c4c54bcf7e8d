"""The motion database (issue 4 figures): cold build, warm load, incremental update, clustering.

- ``db_cold_build_s``: every take of the data directory -> database -> cache file, no cache
  before (load, forward kinematics, segmentation, encoding, hit trajectories, pose clouds,
  k-means, similar-pose links, writing); goal < 20 s;
- ``db_warm_load_s``: the same call with the cache up to date (hash the inputs, read and verify
  the cache, make the actors' layouts), median; goal < 1 s;
- ``db_add_take_s``: the cache lacks one take (as after adding a file): that take is built, the
  rest reused, then re-clustered;
- ``db_cluster_s``: k-means (default k) plus the similar-pose links on the database's poses;
- counts: clips, skeletons, poses, clusters, cache size.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from vrfighter.motion.clustering import cluster_poses
from vrfighter.motion.database import discover_takes
from vrfighter.motion.dbcache import open_database

from .harness import Figure


def _timed(fn):
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


def run(data_dir: Path, quick: bool = False) -> list[Figure]:
    """Measure and return the figures (seconds; counts)."""
    takes, _ = discover_takes(data_dir) if Path(data_dir).is_dir() else ([], [])
    if not takes:
        return [Figure("db_cold_build_s", None, "s", f"no takes under {data_dir}")]
    with tempfile.TemporaryDirectory(prefix="vrfighter-bench-db-") as tmp:
        cache = Path(tmp) / "db.npz"
        cold = []
        for _ in range(1 if quick else 2):
            db, seconds = _timed(lambda: open_database(data_dir, cache, rebuild=True))
            cold.append(seconds)
        warm = [_timed(lambda: open_database(data_dir, cache))[1] for _ in range(3 if quick else 7)]
        size_mb = cache.stat().st_size / 1e6

        partial = Path(tmp) / "partial.npz"
        rels = [t.rel for t in takes]
        open_database(data_dir, partial, takes=rels[:-1])
        _, add_seconds = _timed(lambda: open_database(data_dir, partial))

        _, cluster_seconds = _timed(lambda: cluster_poses(db.pose_features, n_links=db.config.n_links,
                                                          groups=db.pose_clip))
    info = db.info()
    skeletons = len({a.signature for a in db.actors})
    detail = f"{len(db.take_data)} takes, {info['clips']} clips, {info['poses']} poses"
    return [
        Figure("db_cold_build_s", statistics.median(cold), "s", f"no cache -> database + cache file, {detail} "
               "(goal < 20 s)"),
        Figure("db_warm_load_s", statistics.median(warm), "s", "cache up to date: hash inputs, read + verify, "
               "actors (goal < 1 s), median"),
        Figure("db_add_take_s", add_seconds, "s", f"cache lacks one take ({Path(rels[-1]).name}): build it, "
               "reuse the rest, re-cluster"),
        Figure("db_cluster_s", cluster_seconds, "s", f"k-means k={db.clustering.k} + {db.config.n_links} "
               f"similar-pose links on {info['poses']} poses"),
        Figure("db_clips", info["clips"], "clips", ", ".join(f"{v} {k}" for k, v in info["kinds"].items())),
        Figure("db_skeletons", skeletons, "actors", ", ".join(a.name for a in db.actors)),
        Figure("db_poses", info["poses"], "poses", f"{info['clusters']} clusters"),
        Figure("db_cache_mb", size_mb, "MB", "the .npz cache file"),
    ]
