"""`vrfighter db query`: one search through the command line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from vrfighter.motion.dbcache import open_database
from vrfighter.motion.strikes import KINDS
from vrfighter.runtime import cli

JSON_FIELDS = {"clip": str, "actor": str, "kind": str, "start_frame": int, "hit_frame": int, "score": float,
               "predicted_hit": list, "fallback": bool, "search_ms": float}


@pytest.fixture(scope="session")
def cache(mocap_dir, tmp_path_factory):
    """The database cache file of the real takes (the one tests/test_retrieval.py builds, if it ran)."""
    path = tmp_path_factory.getbasetemp() / "retrieval-db" / "database.npz"
    open_database(mocap_dir, path)
    return path


def query(capsys, mocap_dir, cache, *args):
    """Run ``vrfighter --data DIR db query --db CACHE ARGS`` through the real parser in this
    process: (exit code, stdout, stderr)."""
    words = ["--data", str(mocap_dir), "db", "query", "--db", str(cache), *map(str, args)]
    ns = cli.build_parser().parse_args(words)
    code = ns.func(ns)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_json_has_the_issue_fields(capsys, mocap_dir, cache):
    code, out, err = query(capsys, mocap_dir, cache, "--character", "child", "--limb", "right_foot",
                           "--target", 0, 1.2, 0.8, "--json")
    assert code == 0, err
    data = json.loads(out)
    for key, kind in JSON_FIELDS.items():
        assert isinstance(data[key], kind), key
    assert data["kind"] == "right_kick" and data["kind"] in KINDS
    assert len(data["predicted_hit"]) == 3 and all(isinstance(v, float) for v in data["predicted_hit"])
    assert data["search_ms"] > 0 and data["from_pose"] == "guard (database)"
    assert data["character"] == "child" and data["limb"] == "right_foot"


def test_text_output_and_poses_from_a_take_or_a_clip(capsys, mocap_dir, cache):
    code, out, err = query(capsys, mocap_dir, cache, "--character", "man", "--limb", "right_hand",
                           "--target", 0.2, 1.4, 0.5)
    assert code == 0, err
    assert "clip:" in out and "right_punch" in out and "search:" in out and "retarget" in out
    code, out, err = query(capsys, mocap_dir, cache, "--character", "man", "--limb", "left_hand", "--target",
                           -0.2, 1.5, 0.6, "--from-pose", "cmu-mocap/bvh/135_02.bvh:100", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["kind"] == "left_punch" and "135_02.bvh frame 100" in data["from_pose"]
    code, out, err = query(capsys, mocap_dir, cache, "--character", "woman", "--limb", "left_foot", "--target",
                           0, 1.0, 0.8, "--from-pose", f"{data['clip']}:0", "--exhaustive", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["method"] == "exhaustive" and data["kind"] == "left_kick"


@pytest.mark.parametrize("args, words", [
    (("--character", "dwarf", "--limb", "left_hand", "--target", 0, 1.5, 0.6), "unknown character"),
    (("--character", "man", "--limb", "left_elbow", "--target", 0, 1.5, 0.6), "unknown limb 'left_elbow'"),
    (("--character", "man", "--limb", "left_hand", "--target", "nan", 1.5, 0.6), "finite"),
    (("--character", "man", "--limb", "left_hand", "--target", 50, 1.5, 0.6), "absurd"),
    (("--character", "man", "--limb", "left_hand", "--target", "x", 1.5, 0.6), "three numbers"),
    (("--character", "man", "--limb", "left_hand", "--target", 0, 1.5, 0.6, "--from-pose", "nofile.bvh:3"),
     "no take file"),
    (("--character", "man", "--limb", "left_hand", "--target", 0, 1.5, 0.6, "--from-pose", "guard:x"),
     "not a whole number"),
    (("--character", "man", "--limb", "left_hand", "--target", 0, 1.5, 0.6, "--from-pose",
      "cmu-mocap/bvh/135_02.bvh:99999"), "not a frame"),
])
def test_bad_requests_exit_2_with_a_message(capsys, mocap_dir, cache, args, words):
    code, out, err = query(capsys, mocap_dir, cache, *args)
    assert code == 2 and out == ""
    assert "vrfighter db query: error:" in err and words in err


def test_the_real_command_line(mocap_dir, cache):
    """End to end: a child process, the JSON on stdout; a bad character: exit 2, no traceback."""
    base = [sys.executable, "-m", "vrfighter", "--data", str(mocap_dir), "db", "query", "--db", str(cache)]
    proc = subprocess.run(base + ["--character", "long-arms", "--limb", "left_foot", "--target", "0.1", "1.1",
                                  "0.9", "--json"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["kind"] == "left_kick" and set(JSON_FIELDS) <= set(data)
    proc = subprocess.run(base + ["--character", "nobody", "--limb", "left_foot", "--target", "0", "1", "1"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "unknown character" in proc.stderr and "Traceback" not in proc.stderr
