"""Session log: rows, header, JSON safety, the truncated-line reader, and survival of kill -9."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from vrfighter.calibration.library import CHARACTERS_FILE
from vrfighter.runtime.app.sessionlog import (EVENTS, SessionLog, SessionLogError, file_sha256, make_header,
                                read_log)

REPO = Path(__file__).resolve().parents[1]


def test_header_names_files_and_hashes(tmp_path):
    rig = REPO / "calibration" / "rigs" / "laptop.toml"
    h = make_header(rig, CHARACTERS_FILE, "abc123", character="man")
    assert h["event"] == "header" and h["t"] == 0.0
    assert h["rig_file"] == str(rig) and h["rig_sha256"] == file_sha256(rig)
    assert len(h["character_library_sha256"]) == 64
    assert h["database_sha256"] == "abc123" and h["character"] == "man"
    assert make_header(tmp_path / "missing.toml")["rig_sha256"] is None


def test_rows_round_trip_with_numpy_and_nan(tmp_path):
    clock = iter(np.arange(0.0, 100.0, 0.25)).__next__
    path = tmp_path / "s" / "session.jsonl"
    with SessionLog(path, make_header(), clock=clock, sync_interval_s=None) as slog:
        slog.frame(head_target=np.array([0.1, 1.6, 1.5]), head_status="tracked", root=(0, 0, -1.0),
                   yaw=np.float64(0.1), effector=None, state="guard", frame_ms=np.float32(3.5))
        slog.event("command", command="right_punch", source="script", line=3)
        slog.strike_result(True, limb="right_hand", error_m=np.float64(0.012), head_distance_m=0.05, strike=1)
        slog.strike_result(False, limb="left_foot", error_m=float("nan"), head_distance_m=0.3, strike=2)
        slog.event("selection", t=7.5, scores={"pose": np.float64(1.0), "bad": float("inf")})
    contents = read_log(path)
    assert contents.problems == []
    assert contents.header["format"] == "vrfighter-session"
    rows = contents.rows
    assert [r["event"] for r in rows] == ["frame", "command", "hit", "miss", "selection"]
    assert all(isinstance(r["t"], float) for r in rows)
    assert [r["t"] for r in rows[:4]] == sorted(r["t"] for r in rows[:4])
    f = rows[0]
    assert f["head_target"] == [0.1, 1.6, 1.5] and f["root"] == [0.0, 0.0, -1.0] and f["effector"] is None
    assert f["yaw"] == 0.1 and f["frame_ms"] == 3.5 and f["state"] == "guard"
    assert rows[2]["limb"] == "right_hand" and rows[2]["error_m"] == 0.012 and rows[2]["head_distance_m"] == 0.05
    assert rows[3]["error_m"] is None
    assert rows[4]["t"] == 7.5 and rows[4]["scores"] == {"pose": 1.0, "bad": None}
    # every line is strict JSON (no NaN tokens)
    for line in path.read_text().splitlines():
        json.loads(line, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert len(contents.frames) == 1 and len(contents.events("hit", "miss")) == 2


def test_event_names_are_the_issues():
    assert EVENTS[:8] == ("command", "selection", "strike_start", "hit", "miss", "tracking_lost",
                          "tracking_reacquired", "character")
    assert {"tracker_silent", "tracker_back", "tracker_status"} <= set(EVENTS)     # issue 18
    # run --cluster (issue 22): the render nodes' membership
    assert {"node_joined", "node_ready", "node_lost"} <= set(EVENTS)
    assert "end" in EVENTS   # issue 17: the stop record


def test_reader_drops_truncated_last_line_and_names_it(tmp_path):
    path = tmp_path / "cut.jsonl"
    with SessionLog(path, make_header(), sync_interval_s=None) as slog:
        for i in range(3):
            slog.frame(t=i / 60, state="guard")
    with open(path, "a") as fh:
        fh.write('{"event":"frame","t":0.05,"head_tar')
    contents = read_log(path)
    assert len(contents.frames) == 3
    assert len(contents.problems) == 1
    assert "cut.jsonl:5" in contents.problems[0] and "truncated last line" in contents.problems[0]


def test_reader_bad_middle_line(tmp_path):
    path = tmp_path / "bad.jsonl"
    lines = [json.dumps(make_header()), "garbage", json.dumps({"event": "frame"}),
             json.dumps({"event": "frame", "t": 1.0}), ""]
    path.write_text("\n".join(lines))
    contents = read_log(path)
    assert len(contents.rows) == 1
    assert any("bad.jsonl:2" in p and "not JSON" in p for p in contents.problems)
    assert any("bad.jsonl:3" in p and '"t"' in p for p in contents.problems)
    with pytest.raises(SessionLogError, match=r"bad\.jsonl:2"):
        read_log(path, strict=True)


def test_reader_errors_name_the_file(tmp_path):
    with pytest.raises(SessionLogError, match="cannot read"):
        read_log(tmp_path / "nope.jsonl")
    p = tmp_path / "nohead.jsonl"
    p.write_text('{"event": "frame", "t": 0}\n')
    with pytest.raises(SessionLogError, match="nohead.jsonl:1.*header"):
        read_log(p)
    e = tmp_path / "empty.jsonl"
    e.write_text("")
    with pytest.raises(SessionLogError, match="empty"):
        read_log(e)


def test_sync_thread_fsyncs_and_close_is_idempotent(tmp_path):
    slog = SessionLog(tmp_path / "x.jsonl", make_header(), sync_interval_s=0.05)
    before = slog.syncs
    slog.frame(state="guard")
    deadline = time.monotonic() + 2.0
    while slog.syncs == before and time.monotonic() < deadline:
        time.sleep(0.01)
    assert slog.syncs > before
    slog.close()
    slog.close()
    slog.frame(state="ignored after close")
    assert len(read_log(tmp_path / "x.jsonl").frames) == 1


def test_threads_write_whole_lines(tmp_path):
    import threading
    path = tmp_path / "threads.jsonl"
    with SessionLog(path, make_header(), sync_interval_s=0.01) as slog:
        def writer(k):
            for i in range(300):
                slog.event("selection", worker=k, i=i, pad="x" * 200)
        threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    contents = read_log(path, strict=True)
    assert len(contents.rows) == 1200


CHILD = textwrap.dedent("""
    import sys, time
    from vrfighter.runtime.app.sessionlog import SessionLog, make_header
    slog = SessionLog(sys.argv[1], make_header(), sync_interval_s=0.5)
    i = 0
    while True:
        t = slog.now()
        slog.frame(t=t, head_target=(0.0, 1.6, 1.5), head_status="tracked", root=(0, 0, -1),
                   yaw=0.0, effector=None, state="guard", i=i)
        if i % 20 == 0:
            slog.event("command", t=t, command="mark", i=i)
        print(f"{i} {t:.6f}", flush=True)
        i += 1
        time.sleep(1 / 240)
""")


def test_kill_9_leaves_everything_up_to_the_last_second(tmp_path):
    path = tmp_path / "killed.jsonl"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE,
                            text=True, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)})
    last_i, last_t = -1, 0.0
    try:
        deadline = time.monotonic() + 20.0
        while last_t < 2.0 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            last_i, last_t = int(line.split()[0]), float(line.split()[1])
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    assert last_t >= 2.0, "the child did not get going"
    contents = read_log(path)
    assert contents.header["format"] == "vrfighter-session"
    frames = contents.frames
    indices = [f["i"] for f in frames]
    assert indices == list(range(len(indices))), "rows lost or reordered"
    # every row the child had reported writing, up to the last second, is readable
    assert frames[-1]["t"] >= last_t - 1.0
    assert frames[-1]["i"] >= last_i   # in fact nothing is lost: rows reach the kernel per line
    assert all("truncated" in p for p in contents.problems) and len(contents.problems) <= 1


def test_end_record_and_absurd_values_are_read_with_a_note(tmp_path):
    """Issue 17: the log ends with the stop reason; a row with "t": Infinity or absurd values is
    dropped or nulled with a note, never an exception."""
    path = tmp_path / "s.jsonl"
    with SessionLog(path, make_header(), sync_interval_s=None) as slog:
        slog.frame(t=0.1, head_target=[0, 1.6, 1])
        slog.end("SIGTERM")
    with open(path, "a", encoding="utf-8") as fh:
        fh.write('{"event": "frame", "t": Infinity}\n{"event": "frame", "t": 1e300}\n')
        fh.write('{"event": "hit", "t": 0.5, "error_m": NaN, "head_distance_m": 1e200}\n')
    contents = read_log(path)
    assert contents.events("end")[0]["reason"] == "SIGTERM"
    assert len(contents.frames) == 1
    assert contents.events("hit")[0]["error_m"] is None and contents.events("hit")[0]["head_distance_m"] is None
    assert len(contents.problems) == 3 and any("absurd time" in p for p in contents.problems)
