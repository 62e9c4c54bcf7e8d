"""`vrfighter bench`: run the benchmarks in `bench/` and print their figures."""

from __future__ import annotations

import importlib
import json
import sys

SUITES = ("bench_startup", "bench_io", "bench_mirep", "bench_db", "bench_retrieval", "bench_adaptation", "bench_dtrack",
          "bench_rig", "bench_render", "bench_devices", "bench_runtime", "bench_cluster")
"""The modules of :mod:`vrfighter.bench`, in the order they run (imported when ``bench`` runs)."""


def register(sub) -> None:
    """Add ``bench`` to the subcommand parser ``sub``."""
    parser = sub.add_parser("bench", help="print benchmark figures (ours beside a baseline)")
    parser.add_argument("--json", action="store_true",
                        help="one JSON object: figure name -> number, plus 'units'")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (noisier)")
    parser.add_argument("--only", action="append", metavar="SUITE", choices=[n[len("bench_"):] for n in SUITES],
                        help="run only this suite (repeatable): " + ", ".join(n[len("bench_"):] for n in SUITES))
    parser.add_argument("--fuzz", action="store_true",
                        help="the readers' fuzz campaign (BVH, ASF/AMC, TOML: 60 s, 10 s with --quick): "
                             "cases, cases/s, failures; alone, or beside the --only suites")
    parser.set_defaults(func=run)


def run(args) -> int:
    """Run every suite (or the ``--only`` ones) on the resolved data directory; exit 0, or 2 without data."""
    from vrfighter.runtime.data.datadir import DataDirError, resolve_data_dir

    try:
        data = resolve_data_dir(getattr(args, "data", None))
    except DataDirError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    fuzz = getattr(args, "fuzz", False)
    names = [n for n in SUITES if (args.only and n[len("bench_"):] in args.only) or not (args.only or fuzz)]
    names += ["bench_fuzz"] if fuzz else []
    suites = [importlib.import_module(f"vrfighter.bench.{n}") for n in names]
    figures = [fig for suite in suites for fig in suite.run(data.path, quick=args.quick)]
    if args.json:
        out = {f.name: (round(f.value, 3) if f.value is not None else None) for f in figures}
        out["units"] = {f.name: f.unit for f in figures}
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(data.describe())
    for f in figures:
        value = "n/a" if f.value is None else f"{f.value:,.0f}" if abs(f.value) >= 100 else f"{f.value:,.2f}"
        print(f"{f.name:<18} {value:>12} {f.unit:<9} {f.detail}")
    return 0
