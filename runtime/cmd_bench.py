"""`vrfighter bench`: run the benchmarks in `bench/` and print their figures."""

from __future__ import annotations

import json
import sys

from vrfighter.bench import (bench_adaptation, bench_db, bench_devices, bench_dtrack, bench_io, bench_mirep, bench_render,
                   bench_retrieval, bench_rig, bench_runtime)

from .datadir import DataDirError, resolve_data_dir

SUITES = (bench_io, bench_mirep, bench_db, bench_retrieval, bench_adaptation, bench_dtrack, bench_rig, bench_render,
          bench_devices, bench_runtime)


def register(sub) -> None:
    """Add ``bench`` to the subcommand parser ``sub``."""
    parser = sub.add_parser("bench", help="print benchmark figures (ours beside a baseline)")
    parser.add_argument("--json", action="store_true",
                        help="one JSON object: figure name -> number, plus 'units'")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (noisier)")
    parser.set_defaults(func=run)


def run(args) -> int:
    """Run every suite on the resolved data directory; exit 0, or 2 without data."""
    try:
        data = resolve_data_dir(getattr(args, "data", None))
    except DataDirError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    figures = [fig for suite in SUITES for fig in suite.run(data.path, quick=args.quick)]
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
