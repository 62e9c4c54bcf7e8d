"""Adaptation per frame (issue 6): median and p99 frame time for a one-limb strike, a strike that
needs three body groups (arm, clavicle, spine), an unreachable target; fighters per 8 ms frame."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from .harness import Figure

DT = 1 / 120


def _frames(db, chars, retriever, guard, name, limb, target):
    from motion.adaptation import Adapter
    from motion.retrieval import Request

    ad = Adapter(chars[name], guard)
    ad.step(DT)
    sel = retriever.search(ad.current_pose(), chars[name], Request.make(limb, target))
    ad.strike_selection(sel, db)
    times, groups = [], set()
    while ad.strike_state is not None or ad._prev is not None:
        t = time.perf_counter()
        pose = ad.step(DT)
        times.append(time.perf_counter() - t)
        groups.update(pose.groups)
    return times, groups


def _p99(values):
    s = sorted(values)
    return s[min(len(s) - 1, int(0.99 * len(s)))]


def run(data_dir: Path, quick: bool = False) -> list[Figure]:
    from calibration.library import CHARACTERS_FILE
    from motion.characters import load_characters
    from motion.dbcache import open_database
    from motion.retrieval import Retriever, guard_pose

    with tempfile.TemporaryDirectory(prefix="vrfighter-bench-adapt-") as tmp:
        db = open_database(data_dir, Path(tmp) / "db.npz")
    chars = load_characters(CHARACTERS_FILE)
    retriever = Retriever(db, chars)
    guard = guard_pose(db)
    repeats = 2 if quick else 5
    cases = {"one_limb": ("man", "right_hand", (0.0, 1.62, 0.45)),
             "three_groups": ("man", "right_hand", (0.0, 1.55, 0.95)),
             "unreachable": ("child", "right_hand", (0.0, 1.1, 2.5))}
    figures = []
    medians = {}
    for label, (name, limb, target) in cases.items():
        times, groups = [], set()
        for _ in range(repeats):
            t, g = _frames(db, chars, retriever, guard, name, limb, target)
            times += t
            groups |= g
        medians[label] = statistics.median(times)
        detail = f"{name} {limb} -> {target}, groups used: {', '.join(sorted(groups)) or 'none'}"
        figures.append(Figure(f"adapt_{label}_us", medians[label] * 1e6, "us", "median per frame, " + detail))
        figures.append(Figure(f"adapt_{label}_p99_us", _p99(times) * 1e6, "us", "99th percentile"))
    figures.append(Figure("adapt_fighters_8ms", 0.008 / medians["one_limb"], "fighters",
                          "one-limb strikes adapted within one 8 ms frame (median frame time)"))
    return figures


def main() -> None:
    """``python -m bench.bench_adaptation [--quick]``: print this suite's figures alone."""
    import sys

    from runtime.datadir import resolve_data_dir

    data = resolve_data_dir(None)
    for f in run(data.path, quick="--quick" in sys.argv[1:]):
        print(f"{f.name:<26} {f.value:>10.1f} {f.unit:<9} {f.detail}")


if __name__ == "__main__":
    main()
