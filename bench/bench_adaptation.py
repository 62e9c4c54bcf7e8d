"""Adaptation per frame (issue 6): median and p99 frame time for a one-limb strike, a strike that
needs three body groups (arm, clavicle, spine), an unreachable target; fighters per 8 ms frame.

The machine is shared and noisy: a same-process baseline (one plain-float decode of a pose,
:meth:`vrfighter.motion.mirep.PoseDecoder.positions_from_row`, timed interleaved with the strikes) is
printed with the figures, and each strike figure also as a multiple of it."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from .harness import Figure

DT = 1 / 120
THREE_GROUPS = ("clavicle", "spine")
"""Groups (besides the arm) the hit frame of the "three groups" case must use."""
THREE_GROUP_CANDIDATES = (("man", "right_hand", (0.0, 1.6, 0.9)), ("man", "left_hand", (0.0, 1.6, 0.9)),
                          ("man", "left_hand", (0.0, 1.6, 0.8)), ("man", "right_hand", (0.0, 1.62, 1.0)),
                          ("man", "left_hand", (0.0, 1.62, 1.0)))
"""Targets tried in turn for the "three groups" case (the retrieval may pick a clip that steps
in, which needs fewer groups): the first whose hit uses :data:`THREE_GROUPS` is taken."""


def _adapter(db, chars, retriever, guard, name, limb, target):
    from vrfighter.motion.adaptation import Adapter
    from vrfighter.motion.retrieval import Request

    ad = Adapter(chars[name], guard)
    ad.step(DT)
    sel = retriever.search(ad.current_pose(), chars[name], Request.make(limb, target))
    ad.strike_selection(sel, db)
    return ad


def _frames(db, chars, retriever, guard, name, limb, target):
    ad = _adapter(db, chars, retriever, guard, name, limb, target)
    times, groups = [], set()
    while ad.playing:
        t = time.perf_counter()
        pose = ad.step(DT)
        times.append(time.perf_counter() - t)
        groups.update(pose.groups)
    hit_groups = ad.hits[0].groups if ad.hits else ()
    return times, groups, hit_groups


def _three_groups_case(db, chars, retriever, guard):
    for name, limb, target in THREE_GROUP_CANDIDATES:
        ad = _adapter(db, chars, retriever, guard, name, limb, target)
        while ad.playing:
            ad.step(DT)
        if ad.hits and all(g in ad.hits[0].groups for g in THREE_GROUPS):
            return name, limb, target
    raise RuntimeError(f"no candidate target needs the groups {THREE_GROUPS}")


def _baseline(chars, guard, n: int = 200) -> list[float]:
    """Per-call times (s) of one plain-float decode of the guard pose onto "man"."""
    from vrfighter.motion.adaptation import CHAIN_VERTICES, Adapter

    ad = Adapter(chars["man"], guard)
    row = ad.step(DT).row
    dec = ad.body.decoder
    out = []
    for _ in range(n):
        t = time.perf_counter()
        dec.positions_from_row(row, CHAIN_VERTICES, CHAIN_VERTICES)
        out.append(time.perf_counter() - t)
    return out


def _p99(values):
    s = sorted(values)
    return s[min(len(s) - 1, int(0.99 * len(s)))]


def run(data_dir: Path, quick: bool = False) -> list[Figure]:
    from vrfighter.calibration.library import CHARACTERS_FILE
    from vrfighter.motion.characters import load_characters
    from vrfighter.motion.dbcache import open_database
    from vrfighter.motion.retrieval import Retriever, guard_pose

    with tempfile.TemporaryDirectory(prefix="vrfighter-bench-adapt-") as tmp:
        db = open_database(data_dir, Path(tmp) / "db.npz")
    chars = load_characters(CHARACTERS_FILE)
    retriever = Retriever(db, chars)
    guard = guard_pose(db)
    repeats = 2 if quick else 5
    cases = {"one_limb": ("man", "right_hand", (0.0, 1.62, 0.45)),
             "three_groups": _three_groups_case(db, chars, retriever, guard),
             "unreachable": ("child", "right_hand", (0.0, 1.1, 2.5))}
    figures = []
    medians = {}
    base = []
    results = {label: ([], set(), ()) for label in cases}
    for _ in range(repeats):              # interleaved, so a burst of load hits every case alike
        base += _baseline(chars, guard)
        for label, (name, limb, target) in cases.items():
            t, g, hg = _frames(db, chars, retriever, guard, name, limb, target)
            results[label][0].extend(t)
            results[label][1].update(g)
            results[label] = (results[label][0], results[label][1], hg)
    base_med = statistics.median(base)
    figures.append(Figure("adapt_baseline_decode_us", base_med * 1e6, "us",
                          "median, same process: one PoseDecoder.positions_from_row of a pose (man)"))
    figures.append(Figure("adapt_baseline_decode_p99_us", _p99(base) * 1e6, "us", "99th percentile"))
    for label, (name, limb, target) in cases.items():
        times, groups, hit_groups = results[label]
        medians[label] = statistics.median(times)
        detail = (f"{name} {limb} -> {target}, groups used: {', '.join(sorted(groups)) or 'none'}"
                  f" (at the hit: {', '.join(hit_groups) or 'none'})")
        figures.append(Figure(f"adapt_{label}_us", medians[label] * 1e6, "us",
                              f"median per frame ({medians[label] / base_med:.1f}x baseline), " + detail))
        figures.append(Figure(f"adapt_{label}_p99_us", _p99(times) * 1e6, "us",
                              f"99th percentile, max {max(times) * 1e6:.0f} us over {len(times)} frames"))
    figures.append(Figure("adapt_fighters_8ms", 0.008 / medians["one_limb"], "fighters",
                          "one-limb strikes adapted within one 8 ms frame (median frame time)"))
    return figures


def main() -> None:
    """``python -m bench.bench_adaptation [--quick]``: print this suite's figures alone."""
    import sys

    from vrfighter.runtime.data.datadir import resolve_data_dir

    data = resolve_data_dir(None)
    for f in run(data.path, quick="--quick" in sys.argv[1:]):
        print(f"{f.name:<28} {f.value:>10.1f} {f.unit:<9} {f.detail}")


if __name__ == "__main__":
    main()
