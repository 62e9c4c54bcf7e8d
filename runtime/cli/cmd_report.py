"""`vrfighter report LOG --out DIR [--json]`: summary, strike table and pictures of a session log."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def register(sub) -> None:
    """Add ``report`` to the subcommand parser ``sub``."""
    parser = sub.add_parser("report", help="summarize a session log: summary.json, strikes.csv and PNG pictures")
    parser.add_argument("log", metavar="LOG", help="a session log (.jsonl) written by `vrfighter run`")
    parser.add_argument("--out", metavar="DIR",
                        help="output directory (default: LOG without its suffix + '-report', beside it)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.set_defaults(func=run)


def default_out_dir(log: Path) -> Path:
    return log.with_name(log.stem + "-report")


def run(args) -> int:
    """Exit 0 with the report written; 2 when the log cannot be read."""
    from vrfighter.runtime.app.report import format_summary, write_report
    from vrfighter.runtime.app.sessionlog import SessionLogError
    log = Path(args.log)
    out = Path(args.out) if args.out else default_out_dir(log)
    try:
        report = write_report(log, out)
    except SessionLogError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"error: cannot write the report to {out}: {err.strerror or err}", file=sys.stderr)
        return 2
    if args.json:
        json.dump({**report.summary, "out": str(out)}, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(format_summary(report.summary))
    print(f"report: {out / 'summary.json'} (+ {', '.join(p.name for p in report.files if p.suffix != '.json')})")
    return 0
