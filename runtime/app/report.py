"""The session report: a summary (JSON), a strike table (CSV) and pictures (PNG) from a session log.

Pure part: :func:`strikes_of` pairs each ``strike_start`` with its ``selection`` and its
``hit``/``miss`` (by the ``strike`` id the runtime puts on all three; without ids, in order),
:func:`summarize` computes the figures. Pictures (matplotlib, Agg backend, no display needed):

- ``trajectories.png``: per strike, the head target and the hit point (the fighter's effector)
  from the strike start to just after its result, with the aimed target and the hit point at the
  hit frame marked (3-D, room frame);
- ``hit_error.png``: histograms of ``error_m`` and ``head_distance_m``;
- ``timings.png``: histograms of search time (``selection.search_ms``), adaptation time
  (``frame.adapt_ms``) and frame time (``frame.frame_ms``, else the frame-to-frame interval);
- ``timeline.png``: every event against time, tracking-lost spans shaded.

``summary.json``: ``strikes``, ``hits``, ``misses``, ``unresolved`` (strikes without a result),
``hit_error_m`` / ``head_distance_m`` / ``frame_time_ms`` / ``search_ms`` / ``adapt_ms``
(``median``, ``p99``, ``max``, ``count``), ``by_limb``, ``events`` (count per name),
``duration_s``, ``frames``, ``log``, ``stop`` (the end record's reason, or ``"unknown (no end
record: the session was cut short)"``), ``problems`` (dropped lines, values read as null, pictures
that could not be drawn, a tracker that never delivered), ``tracker`` (the last ``tracker_status``
row: ``ever_received``, ``datagrams``, ``port``..., and ``silent_alarms``; None for a log without
one).

``summary.json`` is always written (first, then again with the pictures' names), whatever the log
holds; every file is written atomically (:func:`vrfighter.geom.atomic.write_atomic`).
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from vrfighter.geom.atomic import write_atomic

from .sessionlog import LogContents, read_log

NO_END_RECORD = "unknown (no end record: the session was cut short)"

TRAJECTORY_TAIL_S = 0.25   # seconds of trajectory shown after a strike's result
MAX_STRIKE_PANELS = 24     # trajectory panels drawn (the rest are counted in the title)


@dataclass
class StrikeRecord:
    """One strike of the session as the log tells it."""

    strike: Any
    start: dict
    selection: dict | None = None
    result: dict | None = None

    @property
    def limb(self) -> str | None:
        return (self.result or {}).get("limb") or self.start.get("limb")

    @property
    def outcome(self) -> str:
        return self.result["event"] if self.result else "unresolved"

    @property
    def t_start(self) -> float:
        return float(self.start["t"])

    @property
    def t_end(self) -> float | None:
        return None if self.result is None else float(self.result["t"])


def strikes_of(contents: LogContents) -> list[StrikeRecord]:
    """Strikes in start order, each with its selection and result. Rows carrying a ``strike`` id
    are paired by id; rows without one go to the oldest strike still waiting for that row."""
    records: list[StrikeRecord] = []
    by_id: dict[Any, StrikeRecord] = {}
    for row in contents.rows:
        name = row.get("event")
        if name == "strike_start":
            rec = StrikeRecord(row.get("strike", len(records) + 1), row)
            records.append(rec)
            if "strike" in row:
                by_id[row["strike"]] = rec
        elif name in ("selection", "hit", "miss"):
            slot = "selection" if name == "selection" else "result"
            rec = by_id.get(row["strike"]) if "strike" in row else None
            if rec is None and "strike" not in row:
                rec = next((r for r in records if getattr(r, slot) is None), None)
            if rec is not None and getattr(rec, slot) is None:
                setattr(rec, slot, row)
    return records


def stats(values: Sequence[float]) -> dict:
    """``{"median", "p99", "max", "mean", "count"}`` of the finite values (None when empty)."""
    a = np.asarray([v for v in values if isinstance(v, (int, float)) and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"median": None, "p99": None, "max": None, "mean": None, "count": 0}
    r = lambda v: round(float(v), 6)  # noqa: E731
    return {"median": r(np.median(a)), "p99": r(np.percentile(a, 99)), "max": r(a.max()),
            "mean": r(a.mean()), "count": int(a.size)}


def frame_times_ms(frames: Sequence[dict]) -> list[float]:
    """Frame times: the rows' ``frame_ms`` where logged, else the interval to the previous frame."""
    logged = [f["frame_ms"] for f in frames if isinstance(f.get("frame_ms"), (int, float))]
    if logged:
        return logged
    t = np.asarray([f["t"] for f in frames if isinstance(f.get("t"), (int, float))], dtype=float)
    return list(np.diff(t) * 1000.0) if t.size > 1 else []


def summarize(contents: LogContents) -> dict:
    """The figures of ``summary.json`` (module docstring)."""
    strikes = strikes_of(contents)
    frames = contents.frames
    results = [s.result for s in strikes if s.result is not None]
    # results logged without a strike_start still count (a runtime that logs only results)
    orphans = [r for r in contents.events("hit", "miss") if all(r is not s.result for s in strikes)]
    results += orphans
    by_limb: dict[str, dict[str, int]] = {}
    for s in strikes:
        entry = by_limb.setdefault(str(s.limb), {"strikes": 0, "hits": 0, "misses": 0})
        entry["strikes"] += 1
        if s.outcome == "hit":
            entry["hits"] += 1
        elif s.outcome == "miss":
            entry["misses"] += 1
    events: dict[str, int] = {}
    for row in contents.events():
        events[row["event"]] = events.get(row["event"], 0) + 1
    end = contents.events("end")
    stop = str(end[-1].get("reason")) if end else NO_END_RECORD
    hits = sum(1 for r in results if r["event"] == "hit")
    misses = sum(1 for r in results if r["event"] == "miss")
    return {
        "log": contents.path,
        "header": {k: contents.header.get(k) for k in ("version", "started_at", "rig_file", "character_library",
                                                       "database_sha256")},
        "stop": stop,
        "duration_s": round(contents.duration_s, 3),
        "frames": len(frames),
        "strikes": len(strikes) + len(orphans),
        "hits": hits,
        "misses": misses,
        "unresolved": sum(1 for s in strikes if s.result is None),
        "hit_rate": round(hits / (hits + misses), 4) if hits + misses else None,
        "hit_error_m": stats([r.get("error_m") for r in results]),
        "head_distance_m": stats([r.get("head_distance_m") for r in results]),
        "frame_time_ms": stats(frame_times_ms(frames)),
        "search_ms": stats([r.get("search_ms") for r in contents.events("selection")]),
        "adapt_ms": stats([f.get("adapt_ms") for f in frames]),
        "by_limb": by_limb,
        "events": events,
        "tracking_lost": events.get("tracking_lost", 0),
        "characters": [r.get("character") or r.get("to") for r in contents.events("character")],
        "problems": list(contents.problems) + tracker_problems(contents),
        "tracker": tracker_summary(contents),
    }


def tracker_summary(contents: LogContents) -> dict | None:
    """The tracker's stream as the log's last ``tracker_status`` row (``final``) has it, plus
    the count of ``tracker_silent`` alarms; None for a log without tracker rows."""
    final = [r for r in contents.events("tracker_status") if r.get("final")]
    silent = len(contents.events("tracker_silent"))
    if not final and not silent:
        return None
    last = final[-1] if final else {}
    return {"ever_received": last.get("ever_received"), "datagrams": last.get("datagrams"),
            "port": last.get("port"), "interface": last.get("interface"),
            "rejected_sources": last.get("rejected_sources"), "silent_alarms": silent}


def tracker_problems(contents: LogContents) -> list[str]:
    """``tracker: no datagram ...`` when the session never received one (issue 18: such a
    session used to report no problem)."""
    t = tracker_summary(contents)
    if t is None or t["ever_received"] is not False:
        return []
    return [f"tracker: no datagram arrived on UDP port {t['port']} ({t['interface']}) in the whole session"
            + (f"; {t['rejected_sources']} from other hosts were dropped" if t.get("rejected_sources") else "")]


# ---------------------------------------------------------------------------------------------
# the files

@dataclass
class Report:
    summary: dict
    out_dir: Path
    files: list[Path] = field(default_factory=list)


def write_report(log_path: str | os.PathLike, out_dir: str | os.PathLike) -> Report:
    """Read the log, write ``summary.json``, ``strikes.csv`` and the PNGs into ``out_dir``.
    Raises :class:`~vrfighter.runtime.app.sessionlog.SessionLogError` for an unreadable log."""
    contents = read_log(log_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(contents)
    report = Report(summary, out)
    strikes = strikes_of(contents)
    path = out / "summary.json"
    _write_summary(summary, path)      # first: whatever fails below, the figures are on disk
    report.files.append(_write_strike_table(strikes, out / "strikes.csv"))
    try:
        import matplotlib
        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError as err:
        summary["problems"].append(f"no pictures: matplotlib is not installed ({err})")
        plt = None
    if plt is not None:
        pictures = [(plot_trajectories, (plt, contents, strikes, out / "trajectories.png")),
                    (plot_hit_errors, (plt, strikes, out / "hit_error.png")),
                    (plot_timings, (plt, contents, out / "timings.png")),
                    (plot_timeline, (plt, contents, out / "timeline.png"))]
        try:
            for plot, plot_args in pictures:
                try:
                    report.files.append(plot(*plot_args))
                except (ValueError, OverflowError, TypeError, KeyError, RuntimeError) as err:
                    # a log the pictures cannot show still gets its summary; say which picture
                    summary["problems"].append(f"{plot_args[-1].name} not drawn: {type(err).__name__}: {err}")
                finally:
                    plt.close("all")
        finally:
            plt.close("all")
    summary["files"] = [p.name for p in report.files] + ["summary.json"]
    _write_summary(summary, path)
    report.files.append(path)
    return report


def _write_summary(summary: dict, path: Path) -> None:
    write_atomic(path, lambda fh: fh.write(json.dumps(summary, indent=2, default=str) + "\n"))


def _savefig(fig, path: Path) -> Path:
    return write_atomic(path, lambda fh: fig.savefig(fh, dpi=90, format="png"), binary=True)


def _write_strike_table(strikes: list[StrikeRecord], path: Path) -> Path:
    columns = ["strike", "t_start", "limb", "kind", "character", "outcome", "t_result", "error_m",
               "head_distance_m", "clip", "actor", "search_ms", "fallback"]
    def write(fh) -> None:
        w = csv.writer(fh)
        w.writerow(columns)
        for s in strikes:
            sel, res = s.selection or {}, s.result or {}
            w.writerow([s.strike, s.start.get("t"), s.limb, s.start.get("kind"), s.start.get("character"),
                        s.outcome, res.get("t"), res.get("error_m"), res.get("head_distance_m"),
                        sel.get("clip"), sel.get("actor"), sel.get("search_ms"), sel.get("fallback")])

    write_atomic(path, write)
    return path


def _points(frames: Sequence[dict], key: str, t0: float, t1: float) -> np.ndarray:
    rows = [f[key] for f in frames if t0 <= f["t"] <= t1 and isinstance(f.get(key), list)
            and len(f[key]) == 3 and all(isinstance(v, (int, float)) for v in f[key])]
    return np.asarray(rows, dtype=float).reshape(-1, 3)


def _vec3(v) -> np.ndarray | None:
    if isinstance(v, (list, tuple)) and len(v) == 3 and all(isinstance(x, (int, float)) for x in v):
        return np.asarray(v, dtype=float)
    return None


def _empty(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")


def plot_trajectories(plt, contents: LogContents, strikes: list[StrikeRecord], path: Path) -> Path:
    frames = contents.frames
    shown = strikes[:MAX_STRIKE_PANELS]
    n = max(1, len(shown))
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig = plt.figure(figsize=(4.2 * cols, 4.0 * rows))
    if not shown:
        _empty(fig.add_subplot(1, 1, 1), "no strikes in this session")
    for i, s in enumerate(shown):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        t1 = (s.t_end if s.t_end is not None else s.t_start + 2.0) + TRAJECTORY_TAIL_S
        head = _points(frames, "head_target", s.t_start, t1)
        eff = _points(frames, "effector", s.t_start, t1)
        # room frame is Y up: plot (x, z, y) so that matplotlib's vertical axis is the room's
        if len(head):
            ax.plot(head[:, 0], head[:, 2], head[:, 1], color="tab:blue", label="head target")
        if len(eff):
            ax.plot(eff[:, 0], eff[:, 2], eff[:, 1], color="tab:orange", label="hit point")
        res = s.result or {}
        target = _vec3(res.get("target")) if _vec3(res.get("target")) is not None else _vec3(s.start.get("target"))
        if target is not None:
            ax.scatter([target[0]], [target[2]], [target[1]], color="tab:blue", marker="x", s=40, label="aimed target")
        hp = _vec3(res.get("hit_point"))
        if hp is not None:
            ax.scatter([hp[0]], [hp[2]], [hp[1]], color="tab:red" if s.outcome == "miss" else "tab:green",
                       marker="o", s=30, label="hit point at hit")
        err = res.get("error_m")
        err_text = f", {err * 100:.1f} cm" if isinstance(err, (int, float)) else ""
        ax.set_title(f"#{s.strike} {s.limb} t={s.t_start:.1f}s\n{s.outcome}{err_text}", fontsize=9)
        ax.set_xlabel("x (m)", fontsize=7)
        ax.set_ylabel("z (m)", fontsize=7)
        ax.set_zlabel("y (m)", fontsize=7)
        ax.tick_params(labelsize=6)
        try:
            ax.set_aspect("equal", adjustable="datalim")   # metres the same along every axis
        except (NotImplementedError, ValueError):
            pass
        if i == 0:
            ax.legend(fontsize=6, loc="upper left")
    extra = len(strikes) - len(shown)
    fig.suptitle("head target and hit point per strike (room frame)" + (f"; {extra} more not shown" if extra > 0 else ""))
    fig.tight_layout()
    return _savefig(fig, path)


def plot_hit_errors(plt, strikes: list[StrikeRecord], path: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, title in ((axes[0], "error_m", "hit error (hit point to aimed target)"),
                           (axes[1], "head_distance_m", "hit point to head target")):
        for outcome, colour in (("hit", "tab:green"), ("miss", "tab:red")):
            v = [s.result[key] * 100 for s in strikes if s.outcome == outcome
                 and isinstance(s.result.get(key), (int, float))]
            if v:
                ax.hist(v, bins=min(30, max(5, len(v))), color=colour, alpha=0.7, label=f"{outcome} ({len(v)})")
        if not ax.patches:
            _empty(ax, "no strike results")
        else:
            ax.legend()
        ax.set_xlabel("cm")
        ax.set_ylabel("strikes")
        ax.set_title(title)
    fig.tight_layout()
    return _savefig(fig, path)


def plot_timings(plt, contents: LogContents, path: Path) -> Path:
    frames = contents.frames
    series = (("search time (retrieval)", [r.get("search_ms") for r in contents.events("selection")]),
              ("adaptation time per frame", [f.get("adapt_ms") for f in frames]),
              ("frame time", frame_times_ms(frames)))
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for ax, (title, values) in zip(axes, series):
        v = [x for x in values if isinstance(x, (int, float)) and math.isfinite(x)]
        if v:
            ax.hist(v, bins=50, color="tab:purple")
            ax.axvline(float(np.median(v)), color="k", linestyle="--", linewidth=1,
                       label=f"median {np.median(v):.2f} ms")
            ax.axvline(float(np.percentile(v, 99)), color="tab:red", linestyle=":", linewidth=1,
                       label=f"p99 {np.percentile(v, 99):.2f} ms")
            ax.legend(fontsize=8)
            ax.set_yscale("log")
        else:
            _empty(ax, "not in this log")
        ax.set_title(title)
        ax.set_xlabel("ms")
    fig.tight_layout()
    return _savefig(fig, path)


TIMELINE_ROWS = ("command", "character", "strike_start", "selection", "hit", "miss",
                 "tracking_lost", "tracking_reacquired")
TIMELINE_COLOURS = {"hit": "tab:green", "miss": "tab:red", "tracking_lost": "tab:gray",
                    "tracking_reacquired": "tab:gray", "character": "tab:purple"}


def _label(row: dict) -> str:
    name = row["event"]
    if name == "command":
        return str(row.get("command", ""))
    if name == "character":
        return str(row.get("character") or row.get("to") or "")
    if name in ("strike_start", "hit", "miss"):
        return str(row.get("limb", ""))
    if name == "selection":
        return str(row.get("clip", ""))[:18]
    return ""


def plot_timeline(plt, contents: LogContents, path: Path) -> Path:
    events = contents.events()
    others = sorted({r["event"] for r in events} - set(TIMELINE_ROWS))
    names = list(TIMELINE_ROWS) + others
    fig, ax = plt.subplots(figsize=(14, 0.45 * len(names) + 1.5))
    # tracking-lost spans
    lost_at = None
    end = contents.duration_s
    for row in events:
        if row["event"] == "tracking_lost" and lost_at is None:
            lost_at = row["t"]
        elif row["event"] == "tracking_reacquired" and lost_at is not None:
            ax.axvspan(lost_at, row["t"], color="0.85", zorder=0)
            lost_at = None
    if lost_at is not None:
        ax.axvspan(lost_at, end, color="0.85", zorder=0)
    for row in events:
        y = names.index(row["event"])
        ax.plot([row["t"]], [y], "|", markersize=14, markeredgewidth=2,
                color=TIMELINE_COLOURS.get(row["event"], "tab:blue"))
        label = _label(row)
        if label:
            ax.annotate(label, (row["t"], y), xytext=(2, 5), textcoords="offset points", fontsize=6,
                        rotation=30)
    ax.set_yticks(range(len(names)), names)
    ax.set_ylim(-0.7, len(names) - 0.3)
    ax.set_xlim(0.0, max(end, 1.0))
    ax.set_xlabel("t (s since session start)")
    ax.set_title("events (grey: tracking lost)" if events else "no events in this log")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    return _savefig(fig, path)


def format_summary(summary: dict) -> str:
    """A few lines for the terminal."""
    def ms(s):
        return "n/a" if s["median"] is None else f"median {s['median']:.2f}, p99 {s['p99']:.2f}, max {s['max']:.2f} ms"
    err = summary["hit_error_m"]
    err_text = "n/a" if err["median"] is None else f"median {err['median'] * 100:.1f} cm, max {err['max'] * 100:.1f} cm"
    lines = [f"{summary['log']}: {summary['duration_s']:.1f} s, {summary['frames']} frames",
             f"strikes {summary['strikes']}: {summary['hits']} hits, {summary['misses']} misses, "
             f"{summary['unresolved']} unresolved; hit error {err_text}",
             f"frame time {ms(summary['frame_time_ms'])}",
             f"search time {ms(summary['search_ms'])}; adaptation {ms(summary['adapt_ms'])}",
             f"tracking lost {summary['tracking_lost']} times"]
    if summary.get("tracker") and summary["tracker"].get("silent_alarms"):
        lines.append(f"tracker silent {summary['tracker']['silent_alarms']} times")
    lines += [f"warning: {p}" for p in summary["problems"]]
    return "\n".join(lines)
