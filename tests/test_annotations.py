"""Strike annotation sidecars: where they live, round trip, validation, merging, the command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vrfighter.motion.annotations import (MATCH_SECONDS, AnnotationError, annotated_strikes, find_sidecar,
                                format_sidecar, load_sidecar, merge_strikes, read_sidecar,
                                sidecar_path, write_sidecar)
from vrfighter.motion.io import load_motion
from vrfighter.motion.segmentation import detect_strikes
from vrfighter.motion.strikes import Strike

TAKE = "cmu-mocap/bvh/135_04.bvh"
FPS = 120.0
BANDAI_PUNCH = "bandai-namco-research-motiondataset/dataset-1_punch_normal_001.bvh"


def strikes_a():
    return [Strike(TAKE, "right_kick", 316, 374, 426, score=0.93),
            Strike(TAKE, "left_kick", 522, 581, 651, score=0.96),
            Strike(TAKE, "right_kick", 749, 811, 875, score=0.97)]


def sidecar(tmp_path: Path, body: str, header: str = 'format = 1\nfps = 120.0\nmode = "amend"\n') -> Path:
    path = tmp_path / "135_04.bvh.strikes.toml"
    path.write_text(header + body, encoding="utf-8")
    return path


def error_of(path: Path, **kw) -> AnnotationError:
    with pytest.raises(AnnotationError) as info:
        read_sidecar(path, TAKE, kw.pop("fps", FPS), n_frames=kw.pop("n_frames", 1316))
    err = info.value
    assert str(path) in str(err) and err.file == str(path)
    return err


# ----------------------------------------------------------------------------- where

def test_sidecar_path_mirrors_the_take_in_an_annotation_dir_or_sits_beside_it(tmp_path):
    assert sidecar_path(TAKE, annotation_dir=tmp_path) == tmp_path / "cmu-mocap/bvh/135_04.bvh.strikes.toml"
    assert sidecar_path(TAKE, take_path="/data/x/135_04.bvh") == Path("/data/x/135_04.bvh.strikes.toml")
    assert sidecar_path("../../etc/x.bvh", annotation_dir=tmp_path) == tmp_path / "etc/x.bvh.strikes.toml"
    with pytest.raises(ValueError):
        sidecar_path(TAKE)


def test_find_sidecar_prefers_the_annotation_dir(tmp_path):
    data = tmp_path / "data"
    notes = tmp_path / "notes"
    take_file = data / TAKE
    take_file.parent.mkdir(parents=True)
    take_file.write_text("")
    assert find_sidecar(TAKE, take_path=take_file, annotation_dir=notes) is None
    beside = write_sidecar(sidecar_path(TAKE, take_path=take_file), strikes_a(), FPS)
    assert find_sidecar(TAKE, take_path=take_file, annotation_dir=notes) == beside
    mine = write_sidecar(sidecar_path(TAKE, annotation_dir=notes), strikes_a()[:1], FPS)
    assert find_sidecar(TAKE, take_path=take_file, annotation_dir=notes) == mine


# ----------------------------------------------------------------------------- round trip

@pytest.mark.parametrize("fps", [120.0, 30.0, 100.0, 29.97])
def test_write_then_load_gives_the_same_frames(tmp_path, fps):
    auto = strikes_a()
    path = write_sidecar(tmp_path / "a" / "b.strikes.toml", auto, fps)
    loaded = load_sidecar(path, TAKE, fps, n_frames=2000)
    assert [(s.kind, s.start, s.hit_frame, s.stop) for s in loaded] == \
           [(s.kind, s.start, s.hit_frame, s.stop) for s in auto]
    assert all(s.source == "annotation" and s.score == 1.0 and s.take == TAKE for s in loaded)
    side = read_sidecar(path, TAKE, fps)
    assert side.mode == "replace" and side.removals == ()
    assert merge_strikes(detect_like(), side) == loaded


def detect_like():
    return [Strike(TAKE, "left_punch", 10, 20, 30)]


def test_the_written_file_is_commented_toml_a_person_can_edit(tmp_path):
    text = format_sidecar(strikes_a(), FPS, take=TAKE)
    assert text.startswith("# Strike annotations")
    assert 'take = "cmu-mocap/bvh/135_04.bvh"' in text and 'mode = "replace"' in text
    assert "hit_time = 3.116667" in text and "# frames 316..374..426; auto, score 0.93" in text
    assert format_sidecar([], FPS, take='we"ird\\name').count('take = "we\\"ird\\\\name"') == 1
    with pytest.raises(ValueError):
        write_sidecar(tmp_path / "x.toml", strikes_a(), 0)


def test_an_empty_replace_sidecar_removes_every_strike(tmp_path):
    path = write_sidecar(tmp_path / "e.strikes.toml", [], FPS, take=TAKE)
    assert merge_strikes(strikes_a(), read_sidecar(path, TAKE, FPS)) == []


# ----------------------------------------------------------------------------- editing by hand

def test_replace_mode_with_times_frames_and_default_bounds(tmp_path):
    path = sidecar(tmp_path, """
[[strike]]
kind = "left_punch"
hit_time = 2.0
start = 200
stop_time = 2.5
note = "added by hand"

[[strike]]
kind = "right_kick"
hit_frame = 10
""", header='format = 1\ntake = "135_04.bvh"\n')
    got = load_sidecar(path, TAKE, FPS, n_frames=1316)
    assert got[0] == Strike(TAKE, "right_kick", 0, 10, 71, source="annotation")  # clamped window
    assert got[1] == Strike(TAKE, "left_punch", 200, 240, 300, source="annotation")
    assert merge_strikes(strikes_a(), read_sidecar(path, TAKE, FPS)) == got


def test_amend_corrects_removes_and_adds(tmp_path):
    path = sidecar(tmp_path, """
[[strike]]            # corrects the first right kick's hit, keeps its bounds
kind = "right_kick"
hit_frame = 380

[[strike]]            # removes the left kick
kind = "left_kick"
hit_time = 4.85
remove = true

[[strike]]            # adds a punch
kind = "right_punch"
hit_time = 9.0
start_time = 8.5
stop_time = 9.6

[[strike]]            # a removal that matches nothing is harmless (the strike is already gone)
kind = "left_punch"
hit_time = 1.0
remove = true
""")
    side = read_sidecar(path, TAKE, FPS, n_frames=1316)
    assert len(side.removals) == 2
    merged = merge_strikes(strikes_a(), side)
    assert [(s.kind, s.start, s.hit_frame, s.stop, s.source) for s in merged] == [
        ("right_kick", 316, 380, 426, "annotation"),
        ("right_kick", 749, 811, 875, "auto"),
        ("right_punch", 1020, 1080, 1152, "annotation")]


def test_amend_matches_only_within_the_window_and_same_kind(tmp_path):
    far = int(374 + MATCH_SECONDS * FPS + 5)
    path = sidecar(tmp_path, f"""
[[strike]]
kind = "right_kick"
hit_frame = {far}
start = {far - 10}
stop = {far + 10}

[[strike]]
kind = "left_punch"
hit_frame = 581
remove = true
""")
    merged = merge_strikes(strikes_a(), read_sidecar(path, TAKE, FPS))
    assert len(merged) == 4  # nothing replaced, nothing removed, one added
    assert [s.hit_frame for s in merged] == [374, far, 581, 811]


# ----------------------------------------------------------------------------- validation

@pytest.mark.parametrize("body, field, words", [
    ('[[strike]]\nkind = "right_kik"\nhit_frame = 3\n', "strike[0].kind", "did you mean right_kick"),
    ('[[strike]]\nhit_frame = 3\n', "strike[0].kind", "missing"),
    ('[[strike]]\nkind = "left_kick"\n', "strike[0].hit_time", "missing"),
    ('[[strike]]\nkind = "left_kick"\nhit_frame = 3\nhit_time = 0.1\n', "strike[0].hit_time", "not both"),
    ('[[strike]]\nkind = "left_kick"\nhit_frame = 3.5\n', "strike[0].hit_frame", "integer"),
    ('[[strike]]\nkind = "left_kick"\nhit_time = "soon"\n', "strike[0].hit_time", "number"),
    ('[[strike]]\nkind = "left_kick"\nhit_time = true\n', "strike[0].hit_time", "number"),
    ('[[strike]]\nkind = "left_kick"\nhit_time = nan\n', "strike[0].hit_time", "finite"),
    ('[[strike]]\nkind = "left_kick"\nhit_frame = -1\n', "strike[0].hit_frame", "negative"),
    ('[[strike]]\nkind = "left_kick"\nhit_frame = 1316\n', "strike[0].hit_frame", "beyond"),
    ('[[strike]]\nkind = "left_kick"\nhit_frame = 30\nstart = 40\n', "strike[0].start", "after its hit"),
    ('[[strike]]\nkind = "left_kick"\nhit_frame = 30\nstop_time = 0.25\n', "strike[0].stop_time", "before its hit"),
    ('[[strike]]\nkind = "left_kick"\nhit_frame = 30\nstop = 2000\n', "strike[0].stop", "beyond"),
    ('[[strike]]\nkind = "left_kick"\nhit_frame = 30\nhit = 3\n', "strike[0].hit", "unknown key"),
    ('[[strike]]\nkind = "left_kick"\nhit_frame = 30\nremove = "yes"\n', "strike[0].remove", "true or false"),
    ('[[strike]]\nkind = "left_kick"\nhit_frame = 30\nremove = true\nstart = 3\n', "strike[0].start", "no bounds"),
    ('[[strike]]\nkind = "left_kick"\nhit_frame = 30\nnote = 3\n', "strike[0].note", "string"),
    ('[[strike]]\nkind = "left_kick"\nhit_frame = 30\n[[strike]]\nkind = "left_kick"\nhit_time = 0.25\n',
     "strike[1]", "duplicate of strike[0]"),
    ('strike = 3\n', "strike", "array of tables"),
    ('mood = "happy"\n', "mood", "unknown key"),
])
def test_bad_entries_name_the_file_and_field(tmp_path, body, field, words):
    err = error_of(sidecar(tmp_path, body))
    assert err.field == field and f": {field}: " in str(err)
    assert words in str(err)


@pytest.mark.parametrize("header, field, words", [
    ("format = 2\n", "format", "unsupported format"),
    ('fps = 30.0\n', "fps", "30 fps"),
    ('take = "cmu-mocap/bvh/135_07.bvh"\n', "take", "135_07"),
    ('take = 7\n', "take", "string"),
    ('mode = "merge"\n', "mode", "'replace', 'amend'"),
    ('mode = "replace"\n[[strike]]\nkind = "left_kick"\nhit_frame = 3\nremove = true\n', "strike[0].remove",
     "only meaningful"),
])
def test_bad_headers_name_the_file_and_field(tmp_path, header, field, words):
    err = error_of(sidecar(tmp_path, "", header=header))
    assert err.field == field and words in str(err)


def test_unreadable_sidecars(tmp_path):
    err = error_of(sidecar(tmp_path, "", header="fps = [1,\n"))
    assert err.field is None and "not valid TOML" in str(err)
    bad = tmp_path / "latin1.strikes.toml"
    bad.write_bytes(b'mode = "r\xe9place"\n')
    assert "TOML" in str(error_of(bad)) or "UTF-8" in str(error_of(bad))
    assert "cannot read" in str(error_of(tmp_path / "missing.strikes.toml"))


# ----------------------------------------------------------------------------- on a real take

@pytest.fixture(scope="module")
def take_135_04(mocap_dir):
    path = mocap_dir / TAKE
    motion = load_motion(path)
    return path, motion, detect_strikes(motion, TAKE)


def test_annotated_strikes_without_sidecar_is_the_detection(take_135_04, tmp_path):
    path, motion, auto = take_135_04
    assert annotated_strikes(motion, TAKE, take_path=path, annotation_dir=tmp_path) == auto


def test_annotated_strikes_applies_an_amend_sidecar(take_135_04, tmp_path):
    path, motion, auto = take_135_04
    left = next(s for s in auto if s.kind == "left_kick")
    target = sidecar_path(TAKE, annotation_dir=tmp_path)
    target.parent.mkdir(parents=True)
    target.write_text(f'mode = "amend"\n[[strike]]\nkind = "left_kick"\nhit_frame = {left.hit_frame + 3}\n'
                      f'remove = true\n')
    got = annotated_strikes(motion, TAKE, take_path=path, annotation_dir=tmp_path)
    assert got == [s for s in auto if s.kind != "left_kick"]
    target.write_text('mode = "amend"\n[[strike]]\nkind = "left_kick"\nhit_frame = 99999\n')
    with pytest.raises(AnnotationError, match="beyond the take"):
        annotated_strikes(motion, TAKE, take_path=path, annotation_dir=tmp_path)


# ----------------------------------------------------------------------------- the command

def run_cli(*argv, capsys):
    from vrfighter.runtime import cli

    args = cli.build_parser().parse_args([str(a) for a in argv])
    code = args.func(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_command_prints_writes_and_rereads_a_sidecar(mocap_dir, tmp_path, capsys):
    take_file = mocap_dir / TAKE
    code, out, _ = run_cli("--data", mocap_dir, "strikes", take_file, "--write-sidecar-to", tmp_path,
                           capsys=capsys)
    assert code == 0
    assert "take:    cmu-mocap/bvh/135_04.bvh" in out and "right_kick" in out
    assert "1 left kick, 2 right kick" in out
    written = tmp_path / "cmu-mocap/bvh/135_04.bvh.strikes.toml"
    assert written.is_file()
    code, out, _ = run_cli("--data", mocap_dir, "strikes", take_file, "--annotations", tmp_path, "--json",
                           capsys=capsys)
    result = json.loads(out)
    assert code == 0 and result["sidecar"] == str(written) and result["take"] == TAKE
    assert [s["kind"] for s in result["strikes"]] == ["right_kick", "left_kick", "right_kick"]
    assert {s["source"] for s in result["strikes"]} == {"annotation"}
    assert abs(result["strikes"][0]["hit_time"] - 3.12) < 0.1


def test_command_reports_a_bad_sidecar_and_can_ignore_it(mocap_dir, tmp_path, capsys):
    take_file = mocap_dir / TAKE
    bad = sidecar_path(TAKE, annotation_dir=tmp_path)
    bad.parent.mkdir(parents=True)
    bad.write_text('[[strike]]\nkind = "left_kick"\nhit_tim = 3\n')
    code, _, err = run_cli("--data", mocap_dir, "strikes", take_file, "--annotations", tmp_path, capsys=capsys)
    assert code == 2 and str(bad) in err and "strike[0].hit_tim" in err and "did you mean hit_time" in err
    code, out, _ = run_cli("--data", mocap_dir, "strikes", take_file, "--annotations", tmp_path, "--no-sidecar",
                           "--json", capsys=capsys)
    assert code == 0 and json.loads(out)["sidecar"] is None


def test_command_errors(mocap_dir, tmp_path, capsys):
    code, _, err = run_cli("strikes", tmp_path / "nope.bvh", capsys=capsys)
    assert code == 2 and "nope.bvh" in err
    code, _, err = run_cli("--data", tmp_path / "missing", "strikes", mocap_dir / TAKE, capsys=capsys)
    assert code == 2 and "does not exist" in err
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = run_cli("--data", mocap_dir, "strikes", mocap_dir / TAKE, "--write-sidecar",
                           blocker / "x.toml", capsys=capsys)
    assert code == 2 and "cannot write sidecar" in err
    # outside the data directory the take is named by its file name
    code, out, _ = run_cli("--data", tmp_path, "strikes", mocap_dir / TAKE, "--json", capsys=capsys)
    assert code == 0 and json.loads(out)["take"] == "135_04.bvh"


def test_strikes_through_cli_main(mocap_dir, capsys):
    from vrfighter.runtime import cli
    assert cli.main(["--data", str(mocap_dir), "strikes", str(mocap_dir / TAKE), "--json"]) == 0
    assert [s["kind"] for s in json.loads(capsys.readouterr().out)["strikes"]] == \
           ["right_kick", "left_kick", "right_kick"]


def test_strikes_is_wired_into_the_command_line(mocap_dir):
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-m", "vrfighter", "--data", str(mocap_dir), "strikes",
                           str(mocap_dir / BANDAI_PUNCH), "--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert [s["kind"] for s in json.loads(proc.stdout)["strikes"]] == ["left_punch"] * 5


# ----------------------------------------------------------------------------- misnamed sidecars (issue 17)

@pytest.mark.parametrize("name", ["13_17.strikes.toml", "13_17.bvh.strike.toml", "13_17.BVH.strikes.toml",
                                  "13_17.bvh.Strikes.TOML"])
def test_misnamed_sidecar_is_not_ignored_without_a_word(tmp_path, name):
    from vrfighter.motion.annotations import AnnotationWarning

    take_file = tmp_path / "13_17.bvh"
    take_file.write_text("")
    (tmp_path / name).write_text("format = 1\n")
    with pytest.warns(AnnotationWarning) as record:
        assert find_sidecar("cmu-mocap/bvh/13_17.bvh", take_path=take_file) is None
    message = str(record[0].message)
    assert str(tmp_path / name) in message and "'13_17.bvh.strikes.toml'" in message


def test_misnamed_sidecar_in_the_annotation_dir_is_named_too(tmp_path):
    from vrfighter.motion.annotations import AnnotationWarning

    notes = tmp_path / "notes"
    (notes / "cmu-mocap" / "bvh").mkdir(parents=True)
    (notes / "cmu-mocap" / "bvh" / "13_17.strikes.toml").write_text("format = 1\n")
    with pytest.warns(AnnotationWarning, match="13_17.bvh.strikes.toml"):
        find_sidecar("cmu-mocap/bvh/13_17.bvh", annotation_dir=notes)


def test_right_names_and_other_takes_sidecars_give_no_warning(tmp_path):
    import warnings as _warnings

    take_file = tmp_path / "13_17.bvh"
    take_file.write_text("")
    for name in ("13_17.bvh.strikes.toml", "13_17.amc.strikes.toml", "13_18.bvh.strikes.toml",
                 "13_170.bvh.strikes.toml", "13_17.bvh.notes.toml"):
        (tmp_path / name).write_text("format = 1\n")
    with _warnings.catch_warnings():
        _warnings.simplefilter("error")
        assert find_sidecar("13_17.bvh", take_path=take_file) == tmp_path / "13_17.bvh.strikes.toml"
