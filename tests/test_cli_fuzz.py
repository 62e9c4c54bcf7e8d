"""Fuzz of the command line (issue 17): every subcommand, bad values for each of its options and
broken files wherever an option takes a file.

The commands and their options come from the parser itself (:func:`vrfighter.runtime.cli.build_parser`):
a new subcommand or option is covered without editing this file. Each option is classified by
its argparse action: typed numbers (ints, floats, ports...), choices, input files, output paths,
folders, other text; each class has its bad values. A command runs from a short valid baseline
(:data:`BASELINE`) with one option changed. Asserted for every case:

- exit code 2 for a value the parser must refuse (a port of 70000, ``nan``, an unknown choice),
  else 2 or 0 (or a code the command documents, e.g. 1 "nothing arrived" for ``tracker``);
- no ``Traceback`` in stdout or stderr (and never the "internal error" exit 1);
- no file changed that the command was not asked to write: the input folder (data directory,
  the broken files themselves, a user's file given as ``--db``/``--cache``) is hashed before and
  after each case.

Commands run in-process through :func:`vrfighter.runtime.cli.main` (milliseconds a case); a few
run as a subprocess. Commands that start long sessions get tiny durations (``run``,
``sim-tracker``) or, like any subcommand without a baseline here (``node``, a new one), only the
cases the parser refuses. The whole campaign is bounded (:data:`BUDGET_S`); its figures are
printed (``pytest -s``) and the last run's are in the test's ``FIGURES``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vrfighter.runtime import cli

BUDGET_S = 55.0
"""Wall-clock bound of the in-process campaign; cases past it are counted as not run (the
parse-time ones always run: they take microseconds)."""

SMALL_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0083333
0 90 0 0 0 0 0 0 0
0 90 0 0 0 0 0 0 0
"""

# the baseline of each command: short, valid where it can be (placeholders: {bvh} a real take,
# {data} the one-take data directory, {out} the output folder, {in} the input folder)
BASELINE: dict[str, list[str]] = {
    "run": ["--sim", "--no-render", "--duration", "0.2", "--no-report", "--no-devices", "--no-fetch",
            "--json", "--log", "{out}/run.jsonl"],   # --json: no console (pytest's stdin has no fileno)
    "motion info": ["{bvh}"],
    "motion export": ["{bvh}", "--csv", "{out}/e.csv"],
    "motion retarget": ["{bvh}", "--character", "man", "--out", "{out}/r.bvh", "--no-feet"],
    "motion strike": ["--character", "man", "--limb", "right_foot", "--target", "0", "1.0", "0.8",
                      "--out", "{out}/s.bvh"],
    "characters": [],
    "strikes": ["{bvh}"],
    "db build": ["--out", "{out}/db.npz", "--no-progress"],
    "db info": [],
    "db report": ["--out", "{out}/dbrep"],
    "db query": ["--character", "man", "--limb", "right_foot", "--target", "0", "1.0", "0.8"],
    "tracker listen": ["--port", "0", "--timeout", "0.05"],
    "tracker record": ["--port", "0", "--timeout", "0.05", "--out", "{out}/rec.jsonl"],
    "sim-tracker": ["--duration", "0.05", "--quiet", "--command-port", "off", "--port", "{sink}"],
    "rig check": ["wall"],
    "rig list": [],
    "rig show": ["wall"],
    "calibrate room": ["--rig", "wall", "--points", "{in}/points.toml", "--recording", "{in}/rec.jsonl",
                       "--markers", "--dry-run"],
    "calibrate glasses": ["--rig", "wall", "--recording", "{in}/rec.jsonl", "--dry-run"],
    "calibrate screens": ["--rig", "wall", "--corners", "{in}/corners.toml", "--dry-run"],
    "devices": [],
    "render-still": ["--size", "32x24", "--supersample", "1", "--out", "{out}/x.png"],
    "report": ["{in}/session.jsonl", "--out", "{out}/rep"],
    "data where": [],
    "data fetch": ["--dest", "{out}/fetch", "--mirror", "http://127.0.0.1:9/", "--timeout", "1",
                   "--only", "cmu-mocap"],
    "data survey": [],
}
EXTRA_CODES = {"tracker listen": {1}, "tracker record": {1}, "data fetch": {1}, "run": {3}}
"""Exit codes a command documents besides 0 and 2 (1: nothing arrived / a download failed; 3:
``run``'s tracker never delivered, which a 0.2 s session on a busy machine may see before the
simulator's first datagram)."""
SLOW = {"run": ("binary", "truncated"), "render-still": ("binary", "truncated")}
"""Commands whose start-up costs a second: only these broken-file kinds."""
NO_BASELINE_RUN = {"bench", "node"}
"""Never run past the parser (long, or a session that waits for a master)."""

OUTPUT_OPTIONS = {"--out", "--csv", "--log", "--report", "--truth", "--write-sidecar", "--write-sidecar-to",
                  "--dest"}
DIR_WORDS = ("DIR",)
FILE_WORDS = ("FILE", "TOML", "REC", "LOG", "CSV", "NPZ", "PATH", "asf", "bvh", "RECORDING", "POINTS", "CORNERS",
              "RIG")
SUFFIX = {"--asf": ".asf", "file": ".bvh", "--actor": ".bvh", "--pose": ".bvh", "--replay": ".jsonl",
          "--recording": ".jsonl", "log": ".jsonl", "--db": ".npz", "--cache": ".npz", "--commands": ".txt",
          "--motion": ".csv"}

MUST_REFUSE = {
    "int": ["x", "1e400", "1.5"],
    "float": ["nan", "x", "1e400", "-inf"],
    "port": ["70000", "-1", "x"],
    "choice": ["no-such-choice"],
}
MAY_REFUSE = {"int": ["-5", "0", "99999999999999999999999999"], "float": ["-1", "0"], "port": [], "choice": [],
              "text": ["", "é\x7f\u202e", "a" * 5000, "../../../etc/passwd"]}
BROKEN_KINDS = ("empty", "binary", "non-utf8", "truncated", "huge-header")

FIGURES: dict = {}


def _leaves(parser: argparse.ArgumentParser, path=()):
    """``(command words, parser)`` of every runnable subcommand, from the parser's own table."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield " ".join(path), parser
        return
    for name, sub in subs[0].choices.items():
        yield from _leaves(sub, path + (name,))


def _kind(action: argparse.Action) -> str | None:
    """The option's class: int, float, port, choice, output, dir, file, text (None: a flag)."""
    if action.nargs == 0 or isinstance(action, argparse._HelpAction):
        return None
    if action.choices:
        return "choice"
    t = action.type
    name = getattr(t, "__name__", "") if t is not None else ""
    if t is int or name in ("whole number", "_positive_int", "positive_int"):
        return "int"
    if name == "port":
        return "port"
    if t is float or name in ("finite", "positive", "non_negative", "probability", "number", "_positive_float"):
        return "float"
    option = action.option_strings[0] if action.option_strings else action.dest
    meta = " ".join(action.metavar) if isinstance(action.metavar, tuple) else (action.metavar or "")
    if option in OUTPUT_OPTIONS and not (option == "--out" and meta == "FILE" and "db" in option):
        return "output"
    if any(w in meta for w in DIR_WORDS) or option in ("--data", "--annotations"):
        return "dir"
    if any(w in meta for w in FILE_WORDS) or action.dest in ("file", "log") or option in ("--pose", "--motion"):
        return "file"
    return "text"


def _option_name(action) -> str:
    return action.option_strings[-1] if action.option_strings else action.dest


def _replace(argv: list[str], action, value: list[str]) -> list[str]:
    """``argv`` with the option of ``action`` set to ``value`` (added when absent)."""
    if not action.option_strings:                       # positional: its slot is the first argument
        return value + argv[1:] if argv else value
    out, i, names = [], 0, set(action.option_strings)
    while i < len(argv):
        if argv[i] in names:
            i += 1 + (action.nargs if isinstance(action.nargs, int) else 1)
            continue
        out.append(argv[i])
        i += 1
    return out + [action.option_strings[-1], *value]


def _broken(folder: Path, kind: str, suffix: str, valid: bytes) -> Path:
    path = folder / f"broken-{kind}{suffix}"
    if path.exists():
        return path
    if kind == "empty":
        data = b""
    elif kind == "binary":
        data = bytes(range(256)) * 8
    elif kind == "non-utf8":
        data = valid[: len(valid) // 3] + b"\xff\xfe\xc3\x28" + valid[len(valid) // 3:]
    elif kind == "truncated":
        data = valid[: max(1, len(valid) * 3 // 5)]
    else:   # huge header values
        data = {".bvh": SMALL_BVH.replace("Frames: 2", "Frames: 999999999999").replace(
                    "CHANNELS 3", "CHANNELS 99999999").encode(),
                ".asf": b":version 1.10\n:units\n  length 1e-320\n  angle deg\n:root\n  order TX TY TZ RX RY RZ\n",
                ".jsonl": b'{"format": "vrfighter-session", "event": "header", "t": 1e308, "version": 99999999999}\n'
                          b'{"event": "frame", "t": Infinity}\n',
                ".npz": b"PK\x03\x04" + b"\xff" * 26 + b"take." * 1000}.get(
            suffix, b"a = 1e400\nn = 99999999999999999999999999999\n[" + b"[" * 5000 + b"\n")
    path.write_bytes(data)
    return path


def _hash_tree(root: Path) -> dict[str, str]:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            st = p.stat()
            out[str(p)] = f"{st.st_mode:o}:" + hashlib.sha256(p.read_bytes()).hexdigest()
    return out


CASE_TIMEOUT_S = 10
"""A case still running after this is a failure ("hung"), not a stuck CI job."""


class _Hung(BaseException):
    """Raised by the alarm in the case that hangs (a BaseException: main() does not catch it)."""


def _alarm(*_):
    raise _Hung()


def _run(argv: list[str]) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(CASE_TIMEOUT_S)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(argv)
            except SystemExit as stop:
                code = stop.code if isinstance(stop.code, int) else 2
            except _Hung:
                code = -1
                print(f"hung: still running after {CASE_TIMEOUT_S} s", file=sys.stderr)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    return code, out.getvalue() + err.getvalue()


@pytest.fixture
def workspace(tmp_path, mocap_dir, monkeypatch):
    inputs = tmp_path / "in"
    data = inputs / "data" / "cmu"
    data.mkdir(parents=True)
    take = data / "135_04.bvh"     # three kicks: the database has clips, `run` a session
    shutil.copy(mocap_dir / "cmu-mocap" / "bvh" / "135_04.bvh", take)
    shutil.copy(mocap_dir / "cmu-mocap" / "asf_amc" / "135.asf", inputs / "skeleton.asf")
    (inputs / "small.bvh").write_text(SMALL_BVH)
    (inputs / "points.toml").write_text('[[points]]\nname = "a"\nroom_m = [0, 0, 0]\n')
    (inputs / "corners.toml").write_text('[[screens]]\nname = "front"\n')
    (inputs / "rec.jsonl").write_text('{"format": "vrfighter-dtrack-recording", "version": 1}\n')
    (inputs / "session.jsonl").write_text('{"event": "header", "t": 0, "format": "vrfighter-session"}\n'
                                          '{"event": "frame", "t": 0.1, "head_target": [0, 1.6, 1]}\n'
                                          '{"event": "end", "t": 0.2, "reason": "duration"}\n')
    shutil.copy(mocap_dir / "cmu-mocap" / "bvh" / "135_08.bvh", inputs / "users-file.npz")   # a victim
    broken = tmp_path / "broken"    # hashed with the inputs: nobody may write them
    broken.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / "a-folder").mkdir()
    (out / "a-file").write_text("x")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setenv("VRFIGHTER_DATA", str(inputs / "data"))
    monkeypatch.delenv("VRFIGHTER_DEBUG", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    yield {"in": inputs, "data": inputs / "data", "bvh": take, "out": out, "broken": broken, "tmp": tmp_path,
           "sink": str(sink.getsockname()[1])}
    sink.close()


def _cases(ws):
    """Every (command, option, kind, argv, must_refuse) of the campaign."""
    valid_bytes = {".bvh": SMALL_BVH.encode(), ".asf": (ws["in"] / "skeleton.asf").read_bytes(),
                   ".jsonl": (ws["in"] / "session.jsonl").read_bytes(), ".npz": b"",
                   ".toml": (Path(cli.__file__).parents[2] / "calibration" / "rigs" / "wall.toml").read_bytes()}
    fill = {k: str(v) for k, v in ws.items()}
    for command, parser in _leaves(cli.build_parser()):
        words = command.split()
        known = command in BASELINE and words[0] not in NO_BASELINE_RUN
        base = [a.format(**fill) for a in BASELINE.get(command, [])]
        if not known:   # a new subcommand: its required options get a placeholder
            for action in parser._actions:
                if action.required and action.option_strings:
                    base += [action.option_strings[-1]] + ["1"] * (action.nargs if isinstance(action.nargs, int) else 1)
                elif action.required:
                    base = ["1"] + base
        yield command, "(baseline)", "valid", words + base, False, known
        for action in parser._actions:
            kind = _kind(action)
            if kind is None:
                continue
            name = _option_name(action)
            n = action.nargs if isinstance(action.nargs, int) else 1
            if kind in MUST_REFUSE:
                for value in MUST_REFUSE[kind]:
                    yield command, name, kind, words + _replace(base, action, [value] * n), True, True
                for value in MAY_REFUSE[kind]:
                    yield command, name, kind, words + _replace(base, action, [value] * n), False, known
            elif kind == "text":
                for value in MAY_REFUSE["text"]:
                    yield command, name, kind, words + _replace(base, action, [value] * n), False, known
            elif kind == "output":
                for target in (ws["out"] / "a-folder", ws["out"] / "a-file" / "child"):
                    yield command, name, kind, words + _replace(base, action, [str(target)] * n), False, known
            elif kind == "dir":
                for target in (ws["in"] / "small.bvh", ws["tmp"] / "no-such-folder"):
                    yield command, name, kind, words + _replace(base, action, [str(target)] * n), False, known
            else:   # an input file: broken ones, a folder, a missing one; caches also get a user's file
                suffix = SUFFIX.get(name, SUFFIX.get(action.dest, ".toml"))
                kinds = SLOW.get(command, BROKEN_KINDS)
                paths = [_broken(ws["broken"], k, suffix, valid_bytes.get(suffix, b"x = 1\n")) for k in kinds]
                paths += [ws["out"] / "a-folder", ws["tmp"] / "missing" / f"file{suffix}"]
                if name in ("--db", "--cache"):
                    paths.append(ws["in"] / "users-file.npz")
                for path in paths:
                    value = f"{path}:0" if name == "--pose" else str(path)
                    yield command, name, f"file:{path.name}", words + _replace(base, action, [value] * n), False, known


def test_every_subcommand_survives_bad_options_and_broken_files(workspace):
    ws = workspace
    protected = [ws["in"], ws["broken"]]
    cases = list(_cases(ws))
    # materialise every broken file first, then fingerprint what nobody may change
    before = {}
    for root in protected:
        before.update(_hash_tree(root))
    shared = {str(p): p.stat().st_mtime_ns for p in (ws["bvh"],)}
    started = time.monotonic()
    failures, codes, run_count, skipped, slow = [], {}, 0, 0, []
    commands, options = set(), set()
    for command, option, kind, argv, must_refuse, may_run in cases:
        commands.add(command)
        options.add((command, option))
        if not may_run or (not must_refuse and time.monotonic() - started > BUDGET_S):
            skipped += 1
            continue
        t0 = time.monotonic()
        code, text = _run(argv)
        run_count += 1
        slow.append((time.monotonic() - t0, command, option, kind))
        codes[code] = codes.get(code, 0) + 1
        allowed = {2} if must_refuse else {0, 2} | EXTRA_CODES.get(command, set())
        problem = None
        if code not in allowed:
            problem = f"exit {code} (expected {sorted(allowed)})"
        elif "Traceback" in text:
            problem = "a traceback"
        elif code == 1 and "internal error" in text:
            problem = "an internal error"
        else:
            now = {}
            for root in protected:
                now.update(_hash_tree(root))
            changed = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
            if changed:
                problem = f"changed {changed}"
                before = now
        if problem:
            last = [line for line in text.strip().splitlines() if line.strip()][-3:]
            failures.append(f"{command} {option} [{kind}]: {problem}\n    argv: {argv}\n    " + "\n    ".join(last))
    elapsed = time.monotonic() - started
    FIGURES.update(commands=len(commands), options=len(options), cases=len(cases), run=run_count,
                   not_run=skipped, seconds=round(elapsed, 1), codes=codes)
    print(f"\nCLI fuzz: {len(commands)} commands, {len(options)} options (incl. baselines), {len(cases)} cases, "
          f"{run_count} run, {skipped} not run (no baseline or over budget), {elapsed:.1f} s, exit codes {codes}")
    for took, command, option, kind in sorted(slow, reverse=True)[:8]:
        print(f"  slowest: {took:.2f} s {command} {option} [{kind}]")
    assert {p: t for p, t in shared.items()} == {str(p): p.stat().st_mtime_ns for p in (ws["bvh"],)}
    assert not failures, f"{len(failures)} failing cases:\n" + "\n".join(failures[:40])
    assert run_count > 0.7 * len(cases), f"only {run_count} of {len(cases)} cases ran within {BUDGET_S} s"


@pytest.mark.parametrize("argv", [
    ["motion", "info", "{broken}/b.bvh"],
    ["report", "{broken}/b.bvh", "--out", "{out}/r"],
    ["db", "info", "--db", "{broken}/b.bvh"],
])
def test_broken_files_as_a_user_runs_them(tmp_path, argv):
    """A few cases through the installed entry point (``python -m vrfighter``), a subprocess."""
    (tmp_path / "b.bvh").write_bytes(bytes(range(256)) * 4)
    digest = hashlib.sha256((tmp_path / "b.bvh").read_bytes()).hexdigest()
    argv = [a.format(broken=tmp_path, out=tmp_path) for a in argv]
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-m", "vrfighter", *argv], capture_output=True, text=True,
                          timeout=120, env=env)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    assert len([line for line in proc.stderr.splitlines() if line.startswith("error:")]) == 1
    assert hashlib.sha256((tmp_path / "b.bvh").read_bytes()).hexdigest() == digest
