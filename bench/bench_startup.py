"""Start-up (issue 16 figures): how long the command line takes to answer, against Python itself.

In the same run, each a median of 10 (``quick``: 3) child processes, taken in turns so that the
machine's load falls on all alike:

- ``startup_python_ms``: ``python -c pass``, the baseline (the interpreter alone);
- ``startup_help_ms``: ``vrfighter --help`` (goal: within 250 ms of the baseline);
- ``startup_sub_help_ms``: the slowest ``vrfighter SUBCOMMAND --help`` (named in the detail; same goal);
- ``startup_first_frame_s``: ``vrfighter run --sim --headless`` from the process start to its first
  rendered frame (the ``first_frame_s`` of its ``--json`` summary), the database cache warm (one
  unmeasured run first), median of 3 (``quick``: 1); goal <= 2 s. The detail gives the steps.

The command is the ``vrfighter`` script beside this interpreter when there is one (an installed
copy), else ``python -m vrfighter``: the same program.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .harness import Figure

HELP_GOAL_MS = 250.0
FIRST_FRAME_GOAL_S = 2.0


def vrfighter_command() -> list[str]:
    """The argv prefix that starts ``vrfighter``: its script beside this interpreter, else ``-m``."""
    script = Path(sys.executable).with_name("vrfighter")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-m", "vrfighter"]


def _seconds(argv: list[str], env: dict | None = None, timeout: float = 120.0) -> float:
    """Wall time of one child process running ``argv`` to its end (output discarded)."""
    start = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, timeout=timeout,
                   check=False)
    return time.perf_counter() - start


def help_times(repeats: int) -> dict[str, float]:
    """Median seconds of ``python -c pass`` (key ``"python"``), ``vrfighter --help`` (``""``) and
    ``vrfighter NAME --help`` (``NAME``) for every subcommand, ``repeats`` rounds in turns."""
    from vrfighter.runtime.cli import subcommands

    command = vrfighter_command()
    runs = {"python": [sys.executable, "-c", "pass"], "": [*command, "--help"]}
    runs.update({name: [*command, name, "--help"] for name in subcommands()})
    for argv in runs.values():  # warm the file cache and the bytecode
        _seconds(argv)
    times: dict[str, list[float]] = {key: [] for key in runs}
    for _ in range(repeats):
        for key, argv in runs.items():
            times[key].append(_seconds(argv))
    return {key: statistics.median(v) for key, v in times.items()}


def first_frame(data_dir: Path | None, repeats: int) -> tuple[float | None, dict, str]:
    """``(median first_frame_s, the startup_s steps of the median run, problem)`` of headless
    simulated sessions of 2 s (one unmeasured run first warms the database cache)."""
    command = vrfighter_command()
    data = ["--data", str(data_dir)] if data_dir else []
    results = []
    with tempfile.TemporaryDirectory(prefix="vrfighter-bench-startup-") as tmp:
        for n in range(repeats + 1):
            argv = [*command, *data, "run", "--sim", "--headless", "--duration", "4", "--no-report",
                    "--no-devices", "--json", "--log", str(Path(tmp) / f"s{n}.jsonl")]
            proc = subprocess.run(argv, capture_output=True, text=True, timeout=900, check=False)
            if proc.returncode != 0:
                lines = proc.stderr.strip().splitlines()
                return None, {}, (lines[-1] if lines else f"exit {proc.returncode}")
            if n:
                results.append(json.loads(proc.stdout))
    results = [r for r in results if r.get("first_frame_s") is not None]
    if not results:
        return None, {}, "no frame was rendered"
    results.sort(key=lambda r: r["first_frame_s"])
    middle = results[len(results) // 2]
    return middle["first_frame_s"], middle.get("startup_s") or {}, ""


def run(data_dir: Path | None = None, quick: bool = False) -> list[Figure]:
    """Measure and return the figures (milliseconds for the help, seconds for the first frame)."""
    helps = help_times(3 if quick else 10)
    base = helps.pop("python")
    top = helps.pop("")
    worst = max(helps, key=helps.get) if helps else None
    load = f"load average {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else ""
    figures = [
        Figure("startup_python_ms", base * 1e3, "ms", f"python -c pass, median (the baseline); {load}"),
        Figure("startup_help_ms", top * 1e3, "ms", f"vrfighter --help, median: {(top - base) * 1e3:+.0f} ms over "
               f"the baseline (goal <= {HELP_GOAL_MS:g})"),
    ]
    if worst is not None:
        figures.append(Figure("startup_sub_help_ms", helps[worst] * 1e3, "ms",
                              f"slowest SUBCOMMAND --help of {len(helps)} ({worst}), median: "
                              f"{(helps[worst] - base) * 1e3:+.0f} ms over the baseline (goal <= {HELP_GOAL_MS:g})"))
    seconds, steps, problem = first_frame(data_dir, 1 if quick else 3)
    detail = (f"vrfighter run --sim --headless, process start to first rendered frame, warm cache "
              f"(goal <= {FIRST_FRAME_GOAL_S:g} s); steps: "
              + ", ".join(f"{k} {v:.2f}" for k, v in steps.items())) if seconds is not None else f"no run: {problem}"
    figures.append(Figure("startup_first_frame_s", seconds, "s", detail))
    return figures
