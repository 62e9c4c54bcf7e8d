"""Report: summary figures from a generated session log, the PNGs, the CSV and the command."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from PIL import Image

from vrfighter.runtime import cli
from vrfighter.runtime.app.report import strikes_of, summarize, write_report
from vrfighter.runtime.app.sessionlog import SessionLog, make_header, read_log

STRIKES = [  # (t command, limb, result, error_m, head distance)
    (1.0, "right_hand", "hit", 0.010, 0.02),
    (3.0, "left_hand", "hit", 0.030, 0.05),
    (5.0, "right_foot", "miss", 0.020, 0.40),
    (7.0, "left_foot", "hit", 0.005, 0.01),
]


def make_session(path, truncated=False, with_frame_ms=True):
    """A 9 s, 60 Hz session: swaying head, four strikes, a 1 s tracking loss, a character switch."""
    rng = np.random.default_rng(0)
    slog = SessionLog(path, make_header(None, None, "dbhash", character="man"), sync_interval_s=None)
    events = []
    for k, (tc, limb, outcome, err, hd) in enumerate(STRIKES, start=1):
        target = [0.0, 1.6, 1.5]
        events += [(tc, "command", dict(command={"right_hand": "right_punch", "left_hand": "left_punch",
                                                  "right_foot": "right_kick", "left_foot": "left_kick"}[limb],
                                         source="script", accepted=True)),
                   (tc, "strike_start", dict(strike=k, limb=limb, kind="x", target=target, character="man")),
                   (tc + 0.004, "selection", dict(strike=k, clip=f"clip{k}", actor="13", search_ms=1.0 + k,
                                                  score=0.1, fallback=False)),
                   (tc + 0.6, outcome, dict(strike=k, limb=limb, error_m=err, head_distance_m=hd,
                                            target=target, hit_point=[0.0, 1.6 - err, 1.5]))]
    events += [(4.0, "tracking_lost", {}), (5.0, "tracking_reacquired", {}),
               (6.0, "character", dict(character="child", previous="man", source="script"))]
    events.sort(key=lambda e: e[0])
    frame_ms = []
    i = 0
    for n in range(540):
        t = n / 60
        while i < len(events) and events[i][0] <= t:
            et, name, fields = events[i]
            slog.event(name, t=et, **fields)
            i += 1
        head = [0.05 * np.sin(t), 1.6, 1.5]
        eff = [0.0, 1.0 + 0.6 * ((t % 2.0) / 2.0), 0.5 + ((t % 2.0) / 2.0)]
        ms = 4.0 + rng.random()
        frame_ms.append(ms)
        extra = {"frame_ms": ms, "adapt_ms": 0.5} if with_frame_ms else {}
        slog.frame(t=t, head_target=head, head_status="tracked", root=(0, 0, 0.5), yaw=0.0,
                   effector=eff, state="guard", **extra)
    slog.close()
    if truncated:
        with open(path, "a") as fh:
            fh.write('{"event": "frame", "t": 9.0, "hea')
    return frame_ms


def test_pairing_and_summary(tmp_path):
    path = tmp_path / "s.jsonl"
    frame_ms = make_session(path)
    contents = read_log(path)
    strikes = strikes_of(contents)
    assert [s.limb for s in strikes] == [s[1] for s in STRIKES]
    assert [s.outcome for s in strikes] == [s[2] for s in STRIKES]
    assert all(s.selection["clip"] == f"clip{s.strike}" for s in strikes)
    summary = summarize(contents)
    assert (summary["strikes"], summary["hits"], summary["misses"], summary["unresolved"]) == (4, 3, 1, 0)
    assert summary["hit_error_m"]["median"] == pytest.approx(np.median([s[3] for s in STRIKES]))
    assert summary["hit_error_m"]["max"] == pytest.approx(0.03)
    assert summary["frame_time_ms"]["median"] == pytest.approx(np.median(frame_ms), abs=1e-5)
    assert summary["frame_time_ms"]["p99"] == pytest.approx(np.percentile(frame_ms, 99), abs=1e-5)
    assert summary["frame_time_ms"]["max"] == pytest.approx(max(frame_ms), abs=1e-5)
    assert summary["search_ms"]["count"] == 4 and summary["search_ms"]["max"] == pytest.approx(5.0)
    assert summary["tracking_lost"] == 1 and summary["characters"] == ["child"]
    assert summary["by_limb"]["right_foot"] == {"strikes": 1, "hits": 0, "misses": 1}
    assert summary["frames"] == 540


def test_frame_time_from_intervals_without_frame_ms(tmp_path):
    path = tmp_path / "s.jsonl"
    make_session(path, with_frame_ms=False)
    s = summarize(read_log(path))
    assert s["frame_time_ms"]["median"] == pytest.approx(1000 / 60, abs=0.01)
    assert s["adapt_ms"]["count"] == 0


def test_results_without_ids_pair_in_order(tmp_path):
    path = tmp_path / "noid.jsonl"
    with SessionLog(path, make_header(), sync_interval_s=None) as slog:
        slog.event("strike_start", t=1.0, limb="left_hand")
        slog.event("strike_start", t=2.0, limb="right_hand")
        slog.strike_result(True, t=1.5, limb="left_hand", error_m=0.01, head_distance_m=0.02)
    strikes = strikes_of(read_log(path))
    assert [s.outcome for s in strikes] == ["hit", "unresolved"]


def test_write_report_files(tmp_path):
    path = tmp_path / "s.jsonl"
    make_session(path, truncated=True)
    out = tmp_path / "rep"
    report = write_report(path, out)
    names = {p.name for p in report.files}
    assert names == {"summary.json", "strikes.csv", "trajectories.png", "hit_error.png", "timings.png",
                     "timeline.png"}
    for p in report.files:
        if p.suffix == ".png":
            with Image.open(p) as im:
                assert im.format == "PNG" and im.size[0] > 300 and im.size[1] > 200
    summary = json.loads((out / "summary.json").read_text())
    for key in ("strikes", "hits", "misses"):
        assert isinstance(summary[key], int)
    for key in ("median", "max"):
        assert summary["hit_error_m"][key] is not None
    for key in ("median", "p99", "max"):
        assert summary["frame_time_ms"][key] is not None
    assert len(summary["problems"]) == 1 and "truncated" in summary["problems"][0]
    rows = list(csv.DictReader(open(out / "strikes.csv")))
    assert [r["outcome"] for r in rows] == ["hit", "hit", "miss", "hit"]
    assert rows[0]["clip"] == "clip1"


def test_report_of_an_empty_session(tmp_path):
    path = tmp_path / "empty.jsonl"
    SessionLog(path, make_header(), sync_interval_s=None).close()
    report = write_report(path, tmp_path / "rep")
    s = report.summary
    assert (s["strikes"], s["hits"], s["misses"], s["frames"]) == (0, 0, 0, 0)
    assert s["hit_error_m"]["median"] is None
    assert (tmp_path / "rep" / "trajectories.png").stat().st_size > 0


def _parse(argv):
    return cli.build_parser().parse_args(argv)


def test_command_json_and_text(tmp_path, capsys):
    path = tmp_path / "s.jsonl"
    make_session(path)
    out = tmp_path / "out"
    args = _parse(["report", str(path), "--out", str(out), "--json"])
    assert args.func(args) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["strikes"] == 4 and printed["out"] == str(out)
    args = _parse(["report", str(path)])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "strikes 4: 3 hits, 1 misses" in text
    assert (tmp_path / "s-report" / "summary.json").exists()


def test_command_bad_log(tmp_path, capsys):
    bad = tmp_path / "bad.jsonl"
    bad.write_text("not a log\n")
    args = _parse(["report", str(bad), "--out", str(tmp_path / "o")])
    assert args.func(args) == 2
    assert "bad.jsonl" in capsys.readouterr().err


def test_report_of_a_session_driven_by_the_real_pieces(tmp_path):
    """Script -> bus -> fighter -> session log -> report, with a stand-in for retrieval and
    adaptation (the effector moves straight to the target in 0.5 s): the wiring the runtime does."""
    import math as _math

    from vrfighter.runtime.app.commands import CommandBus, ScriptScheduler, parse_script
    from vrfighter.runtime.app.fighter import Fighter

    script = parse_script("1.0 right_punch\n2.5 left_kick\n3.0 character child\n4.0 toggle_follow\n"
                          "4.5 left_punch\n", "exp.txt")
    now = [0.0]
    bus = CommandBus(clock=lambda: now[0], script=ScriptScheduler(script))
    fighter = Fighter.from_library(character="man", start_position=(0.0, 0.0, 0.0))
    path = tmp_path / "run.jsonl"
    slog = SessionLog(path, make_header(None, None, None, character="man"), clock=lambda: now[0], start=0.0)

    class Head:
        def __init__(self, target, status):
            self.target, self.status = target, status

    active = None
    for n in range(int(6.0 * 60)):
        t = now[0] = n / 60
        head = (0.03 * _math.sin(2 * t), 1.6, 1.2)
        if 4.52 <= t < 5.5:
            head = (0.4, 1.6, 1.2)          # the user dodges right after the command, fixed mode
        status = "lost" if 2.0 <= t < 2.3 else "tracked"
        done = active is not None and t - active[0] >= 0.5
        out = fighter.update(t, Head(head, status), bus.drain(t), strike_done=done)
        for e in out.events:
            slog.event(e.name, t=t, **e.fields)
        for r in out.requests:
            active = (t, r)
            slog.event("selection", t=t, strike=r.strike, clip="stand-in", actor="none", search_ms=0.1)
        effector = None
        if active is not None:
            t0, r = active
            u = min(1.0, (t - t0) / 0.5)
            aim = out.target_room or r.target_room
            effector = [r.root.position[k] * (1 - u) + aim[k] * u for k in range(3)]
            if done:
                err = _math.dist(effector, aim)
                hd = _math.dist(effector, head)
                slog.strike_result(hd <= 0.12, t=t, strike=r.strike, limb=r.limb, error_m=err, head_distance_m=hd,
                                   target=list(aim), hit_point=effector)
                active = None
        slog.frame(t=t, head_target=head, head_status=status, root=out.root.position, yaw=out.root.yaw,
                   effector=effector, state=out.state.value, character=out.character, frame_ms=1.0)
    slog.close()
    report = write_report(path, tmp_path / "rep")
    s = report.summary
    assert s["strikes"] == 3 and s["hits"] == 2 and s["misses"] == 1
    assert s["by_limb"]["left_hand"] == {"strikes": 1, "hits": 0, "misses": 1}     # the dodge
    assert s["hit_error_m"]["max"] < 1e-6
    assert s["events"]["tracking_lost"] == 1 and s["events"]["tracking_reacquired"] == 2   # first + after loss
    assert s["characters"] == ["child"]


def test_report_of_a_log_with_infinite_times_writes_its_summary(tmp_path, capsys):
    """Issue 17: `report` on a log row with "t": Infinity (matplotlib ValueError before) exits 0,
    writes summary.json with the dropped rows noted, and carries the end record's stop reason."""
    path = tmp_path / "s.jsonl"
    make_session(path)
    with open(path, "a", encoding="utf-8") as fh:
        fh.write('{"event": "frame", "t": Infinity, "head_target": [0, 1.6, 1]}\n')
        fh.write('{"event": "frame", "t": 9.5, "head_target": [1e300, NaN, -Infinity], "frame_ms": 1e308}\n')
        fh.write('{"event": "end", "t": 9.6, "reason": "quit"}\n')
    out = tmp_path / "out"
    assert cli.main(["report", str(path), "--out", str(out), "--json"]) == 0
    assert "Traceback" not in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop"] == "quit" and summary["strikes"] == 4
    assert any("not numeric" in p or "no numeric" in p for p in summary["problems"])
    assert any("read as null" in p for p in summary["problems"])


def test_report_of_a_log_without_end_record_says_so(tmp_path):
    path = tmp_path / "s.jsonl"
    make_session(path)
    summary = write_report(path, tmp_path / "o").summary
    assert summary["stop"].startswith("unknown")
