"""The per-frame rig code: head solve from raw markers (goal <= 100 µs median), the 6d path, the
filter step, and the off-axis projection; ours beside NumPy/SciPy baselines in the same process.

Frames come from the simulated tracker (five-marker glasses, 0.5 mm noise, shuffled ids), so no
motion-capture data is needed. Times are medians of single calls (``time.perf_counter`` around
each); ``python_loop_us`` (1000 float additions in a Python loop) says how fast this machine is
right now, so figures from a loaded machine can be scaled.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np

from vrfighter.geom.fit import kabsch
from vrfighter.geom.fit_unrolled import kabsch_small
from vrfighter.rig.head import HeadSolver, HeadTracker
from vrfighter.rig.projection import off_axis
from vrfighter.rig.rigfile import load_rig

from .harness import Figure


def _per_call_median_us(fn, items, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        for item in items:
            start = time.perf_counter()
            fn(item)
            times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e6


def _python_loop() -> float:
    s = 0.0
    for i in range(1000):
        s += i * 0.5
    return s


def _sim_frames(n: int, **markers):
    from vrfighter.sim.constellation import MarkerModel
    from vrfighter.sim.head_motion import ScriptedDodge
    from vrfighter.sim.tracker import SimConfig, SimTracker
    st = SimTracker(ScriptedDodge(), SimConfig(markers=MarkerModel(**markers), seed=1), ts_origin=0.0)
    return [st.frame(k) for k in range(n)]


def run(data_dir: Path | None = None, quick: bool = False) -> list[Figure]:
    """Measure and return the figures (``data_dir`` is not used: the frames are simulated)."""
    n = 300 if quick else 1500
    repeats = 1 if quick else 3
    rig = load_rig("wall")
    solver3 = HeadSolver(rig.glasses, dataclasses.replace(rig.head, source="3d"), rig.tracker)
    solver6 = HeadSolver(rig.glasses, dataclasses.replace(rig.head, source="6d"), rig.tracker)
    try:
        clean = _sim_frames(n, noise_mm=0.5, shuffle=True)
        hard = _sim_frames(n, noise_mm=0.5, shuffle=True, occluded=frozenset({1, 3}), stray=2)
    except ImportError as err:
        return [Figure("head_solve_3d_us", None, "µs", f"simulator not available ({err})")]
    clean_frames = [f.frame for f in clean]
    hard_frames = [f.frame for f in hard]
    loop = _per_call_median_us(lambda _: _python_loop(), range(200), 1)
    figures = [Figure("python_loop_us", loop, "µs", "machine speed reference: 1000 float additions in a "
                      "Python loop (scale the other figures by it across machines or loads)")]
    figures.append(Figure("head_solve_3d_us", _per_call_median_us(solver3.measure, clean_frames, repeats), "µs",
                          "Frame -> target from 5 raw 3d markers (identify by distances + Kabsch), "
                          "shuffled ids; goal <= 100"))
    figures.append(Figure("head_solve_3d_hard_us", _per_call_median_us(solver3.measure, hard_frames, repeats), "µs",
                          "same with 2 of 5 markers occluded and 2 stray reflections"))
    figures.append(Figure("head_solve_6d_us", _per_call_median_us(solver6.measure, clean_frames, repeats), "µs",
                          "Frame -> target from the glasses' 6d body"))

    # the Kabsch kernel beside NumPy's SVD and SciPy's align_vectors
    layout = [tuple(p) for p in rig.glasses.markers_m]
    seen = [tuple(np.asarray(m.pos_mm) / 1000.0) for m in clean_frames[0].markers]
    labels = solver3.matcher.match(seen)
    model = [layout[a] for a in labels]
    ours = _per_call_median_us(lambda _: kabsch_small(model, seen), range(500), repeats)
    numpy_k = _per_call_median_us(lambda _: kabsch(model, seen), range(500), repeats)
    figures += [Figure("kabsch_floats_us", ours, "µs", "ours: Horn/QCP in plain floats, 5 points"),
                Figure("kabsch_numpy_svd_us", numpy_k, "µs", "baseline: NumPy SVD Kabsch (rig.geometry.kabsch)")]
    try:
        from scipy.spatial.transform import Rotation
        a, b = np.array(model), np.array(seen)

        def scipy_fit(_):
            ca, cb = a.mean(axis=0), b.mean(axis=0)
            return Rotation.align_vectors(b - cb, a - ca)
        sp = _per_call_median_us(scipy_fit, range(500), repeats)
        figures.append(Figure("kabsch_scipy_us", sp, "µs", "baseline: scipy Rotation.align_vectors + centroids"))
        figures.append(Figure("kabsch_vs_scipy", sp / ours, "x", "scipy time / ours, same process"))
    except ImportError:
        pass
    figures.append(Figure("kabsch_vs_numpy", numpy_k / ours, "x", "NumPy SVD time / ours, same process"))

    # the filter step: measurement -> filtered, predicted HeadState (One Euro on target and orientation)
    tracker = HeadTracker(rig.glasses, dataclasses.replace(rig.head, prediction_s=0.02), rig.tracker)
    measurements = [solver3.measure(f) for f in clean_frames]
    clock = iter(k / 60.0 for k in range(10 ** 9))
    figures.append(Figure("filter_step_us", _per_call_median_us(
        lambda m: tracker.update_measurement(m, next(clock)), measurements, repeats), "µs",
        "One Euro (target + orientation), prediction, eyes -> HeadState"))
    from vrfighter.rig.filters import OneEuroPoint
    f = OneEuroPoint()
    points = [m.target for m in measurements]
    clock2 = iter(k / 60.0 for k in range(10 ** 9))
    figures.append(Figure("one_euro_point_step_us", _per_call_median_us(lambda p: f(p, next(clock2)), points, repeats),
                          "µs", "One Euro filter on a 3-D point alone"))
    tracker2 = HeadTracker(rig.glasses, rig.head, rig.tracker)
    clock3 = iter(k / 60.0 for k in range(10 ** 9))
    figures.append(Figure("head_update_us", _per_call_median_us(
        lambda fr: tracker2.update(fr, next(clock3)), clean_frames, repeats), "µs",
        "HeadTracker.update: Frame -> HeadState (6d body, filter, eyes), the per-frame total"))

    # off-axis projection, per eye and screen
    s = rig.screens[0]
    eyes = [np.array([0.03 * np.sin(k), 1.6, 1.5]) for k in range(200)]
    figures.append(Figure("off_axis_us", _per_call_median_us(
        lambda e: off_axis(s.lower_left, s.lower_right, s.upper_left, e), eyes, repeats), "µs",
        "view + projection matrices for one eye and one screen"))
    return figures
