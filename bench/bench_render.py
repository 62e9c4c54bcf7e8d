"""Renderer frame rate per presenter at 1280 x 720, headless (EGL; llvmpipe on a machine without GPU).

One frame = the scene's instance update for this frame's pose, the presenter's clears and draws,
and ``ctx.finish()`` (the GPU work done, as a swap would need). Figure: the median frame time of
the best of several rounds (the machine is shared; the detail gives the median round and the
load average too).
The wall view of the default 3 m x 2.25 m wall from a standing viewer 1.5 m away, the fighter
being CMU 135_09 frame 0 (or the built-in mannequin without data), drawn as the mannequin body in
the training hall with its floor shadow. Goals (issue 9): mono
>= 120 frames/s, a stereo pair >= 60 pairs/s. Frame-sequential shows one eye per frame, so its
pair is two frames. Quad-buffer needs a GPU with stereo visuals and is not measured here. The
figures are without multisampling (the goals' setting); ``render_mono_msaa_fps`` gives mono with
the 4x multisampling that stills and windows ask for, for reference (costly on llvmpipe).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from .harness import Figure

SIZE = (1280, 720)
TAKE = "cmu-mocap/bvh/135_09.bvh"
STEREO_MODES = ("side-by-side", "side-by-side-half", "top-bottom", "top-bottom-half", "anaglyph",
                "frame-sequential")


def _frame_seconds(ctx, scene, state, presenter, views, target, rounds: int, frames: int,
                   operator=False) -> tuple[float, float]:
    """``(best, typical)`` seconds per frame of update + present + finish: the median frame time
    of each of ``rounds`` rounds of ``frames`` frames; ``best`` is the lowest round, ``typical``
    the median round. The best round is the figure: this machine is shared (other processes
    take llvmpipe's cores), and a round they did not disturb shows what the renderer costs."""
    import statistics

    def frame():
        scene.update(state)
        presenter.present(scene, views, target, operator=operator)
        ctx.finish()

    for _ in range(3):
        frame()
    medians = []
    for _ in range(rounds):
        times = []
        for _ in range(frames):
            start = time.perf_counter()
            frame()
            times.append(time.perf_counter() - start)
        medians.append(statistics.median(times))
    return min(medians), statistics.median(medians)


def run(data_dir: Path, quick: bool = False) -> list[Figure]:
    """Measure and return the figures (frames/s for mono, pairs/s for stereo)."""
    try:
        from vrfighter.runtime.render.context import RenderContextError, create_headless_context, msaa_samples
        from vrfighter.runtime.render.presenters import OffscreenTarget, make_presenter, output_size
        from vrfighter.runtime.render.scene import Scene
        from vrfighter.runtime.render.still import default_rig, mannequin, pose_from_file, still_state
        from vrfighter.runtime.render.views import OperatorCamera, wall_views
    except ImportError as err:
        return [Figure("render_mono_fps", None, "frames/s", f"renderer not importable: {err}")]
    try:
        ctx = create_headless_context()
    except RenderContextError as err:
        return [Figure("render_mono_fps", None, "frames/s", str(err))]
    rounds, frames = (3, 10) if quick else (7, 20)
    rig = default_rig()
    take = Path(data_dir) / TAKE if data_dir else None
    if take is not None and take.is_file():
        positions, parents = pose_from_file(take, 0, at=rig.fighter_position)
        pose = f"{TAKE} frame 0"
    else:
        positions, parents = mannequin(rig.fighter_position)
        pose = "built-in mannequin"
    state = still_state(positions, parents, rig)
    views = wall_views(rig.screens[0], rig.left_eye, rig.right_eye)
    scene = Scene(ctx, rig.screens)
    gpu = ctx.info.get("GL_RENDERER", "?").split(" (")[0]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    where = f"{SIZE[0]}x{SIZE[1]} per eye, {gpu}, wall view, {pose}, load {load:.1f}/{os.cpu_count()} cores"
    figures = []

    def measure(mode, operator=False, camera_views=None, samples=0):
        presenter = make_presenter(mode, ctx)
        target = OffscreenTarget(ctx, output_size(mode, SIZE), samples=samples)
        v = camera_views(presenter.display_aspect(target.size)) if camera_views else views
        best, typical = _frame_seconds(ctx, scene, state, presenter, v, target, rounds, frames, operator)
        presenter.release()
        target.release()
        return best, typical, target.size

    mono, typical, _ = measure("mono")
    figures.append(Figure("render_mono_fps", 1.0 / mono, "frames/s",
                          f"{where}; {mono * 1000:.1f} ms/frame (median round {typical * 1000:.1f}); "
                          f"goal >= 120"))
    camera = OperatorCamera()
    op, typical, _ = measure("mono", operator=True, camera_views=lambda aspect: camera.views(aspect))
    figures.append(Figure("render_operator_fps", 1.0 / op, "frames/s",
                          f"operator view with head, target, outlines and HUD; {op * 1000:.1f} ms/frame "
                          f"(median round {typical * 1000:.1f})"))
    samples = msaa_samples(ctx)
    if samples:
        ms, typical, _ = measure("mono", samples=samples)
        figures.append(Figure("render_mono_msaa_fps", 1.0 / ms, "frames/s",
                              f"mono with {samples}x multisampling (what stills, headless live targets and "
                              f"windows ask for); {ms * 1000:.1f} ms/frame (median round {typical * 1000:.1f})"))
    for mode in STEREO_MODES:
        seconds, typical, out = measure(mode)
        per = 2.0 if mode == "frame-sequential" else 1.0
        name = "render_" + mode.replace("-", "_") + "_pairs"
        detail = (f"output {out[0]}x{out[1]}; {per * seconds * 1000:.1f} ms/pair "
                  f"(median round {per * typical * 1000:.1f})"
                  + ("; two frames, one eye each" if mode == "frame-sequential" else "")
                  + "; goal >= 60")
        figures.append(Figure(name, 1.0 / (per * seconds), "pairs/s", detail))
    figures.append(Figure("render_quad_pairs", None, "pairs/s",
                          "needs a quad-buffer (stereo visual) GPU; Mesa refuses, see the fallback chain"))
    scene.release()
    ctx.release()
    return figures
