"""`render-still` end to end (its command parser, as `vrfighter` registers it), the still's
building blocks (poses placed in the room, rig files), the views, and the README pictures."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import REPO
from vrfighter.runtime import cli
from vrfighter.runtime.render.still import (StillError, default_rig, load_still_rig, mannequin, parse_pose_spec,
                                  place_in_room, render_still, still_state)
from vrfighter.runtime.render.views import OperatorCamera, Screen, eye_positions, wall_views


def render_still_cli(*argv, data=None):
    args = cli.build_parser().parse_args((["--data", str(data)] if data else []) + ["render-still", *map(str, argv)])
    return args.func(args)


def read_png(path):
    from PIL import Image

    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"))


def test_render_still_writes_the_wall_view_png(ctx, tmp_path, capsys):
    out = tmp_path / "wall.png"
    assert render_still_cli("--rig", "wall", "--size", "160x120", "--supersample", "1", "--json",
                            "--out", out) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["view"] == "wall" and info["screen"] == "wall" and info["pose"] == "built-in mannequin"
    image = read_png(out)
    assert image.shape == (120, 160, 3)
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 20  # a fighter, a grid: not a blank frame


def test_render_still_of_a_mocap_frame_in_a_characters_colour_and_side_by_side(ctx, tmp_path, capsys, mocap_dir):
    out = tmp_path / "sbs.png"
    code = render_still_cli("--pose", "cmu-mocap/bvh/135_09.bvh:504", "--character", "man", "--stereo",
                            "side-by-side", "--size", "160x120", "--json", "--out", out, data=mocap_dir)
    assert code == 0
    info = json.loads(capsys.readouterr().out)
    assert info["pose"].endswith("135_09.bvh:504") and info["colour_source"].startswith("character library")
    image = read_png(out)
    assert image.shape == (120, 320, 3)
    colour = np.asarray(info["colour"])
    fighter = image.reshape(-1, 3).astype(float)
    cos = fighter @ colour / (np.linalg.norm(fighter, axis=1) * np.linalg.norm(colour) + 1e-9)
    assert ((cos > 0.995) & (fighter.sum(axis=1) > 120)).sum() > 100  # the man's blue is there


def test_render_still_operator_view(ctx, tmp_path):
    out = tmp_path / "operator.png"
    assert render_still_cli("--view", "operator", "--size", "200x120", "--out", out) == 0
    assert read_png(out).shape == (120, 200, 3)


@pytest.mark.parametrize("argv, message", [
    (["--stereo", "quad"], "needs a display"),
    (["--stereo", "frame-sequential"], "needs a display"),
    (["--character", "nobody"], "not in the character library"),
    (["--pose", "no_such.bvh:3"], "no_such.bvh"),
    (["--pose", "file.bvh"], "FILE:FRAME"),
    (["--size", "big"], "WIDTHxHEIGHT"),
    (["--rig", "no-such-rig"], "no such rig file"),
    (["--rig", "cave", "--screen", "ceiling"], "no screen 'ceiling'"),
])
def test_render_still_errors_name_the_problem(tmp_path, capsys, argv, message):
    assert render_still_cli(*argv, "--out", tmp_path / "x.png") == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err
    assert not (tmp_path / "x.png").exists()


def test_a_frame_out_of_range_is_refused(tmp_path, capsys, mocap_dir):
    code = render_still_cli("--pose", "cmu-mocap/bvh/135_09.bvh:99999", "--out", tmp_path / "x.png",
                            data=mocap_dir)
    assert code == 2 and "frames" in capsys.readouterr().err


def test_every_screen_of_the_cave_renders(ctx):
    rig = load_still_rig("cave")
    positions, parents = mannequin(rig.fighter_position)
    state = still_state(positions, parents, rig)
    for screen in rig.screens:
        image = render_still(rig, state, screen=screen.name, size=(64, 48), supersample=1, ctx=ctx)
        assert image.shape == (48, 64, 3)


def test_shipped_rigs_give_eyes_in_front_of_their_screens():
    for name in ("wall", "laptop", "cave"):
        rig = load_still_rig(name)
        assert rig.ipd == pytest.approx(0.063, abs=0.002)
        for screen in rig.screens:
            views = wall_views(screen, rig.left_eye, rig.right_eye)
            corners = np.array([screen.lower_left, screen.lower_right, screen.upper_left])
            assert np.allclose(views.left.ndc(corners)[:, :2], [[-1, -1], [1, -1], [-1, 1]], atol=1e-6)


def test_a_captured_pose_is_turned_to_face_the_user_and_stands_on_the_floor():
    positions, parents = mannequin((0.0, 0.0, 0.0))
    turn = math.radians(130.0)
    c, s = math.cos(turn), math.sin(turn)
    rotated = positions @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]).T + [2.0, 0.3, 5.0]
    placed = place_in_room(rotated, left_hip=14, right_hip=18, at=(0.0, 0.0, -1.0))
    assert np.allclose(placed[0, [0, 2]], [0.0, -1.0])
    assert placed[:, 1].min() == pytest.approx(0.0)
    lateral = placed[14] - placed[18]
    assert lateral[0] > 0 and abs(lateral[2]) < 1e-9  # the left hip on the user's right: facing +Z
    assert np.allclose(placed - placed[0], positions - positions[0], atol=1e-9)  # a rigid move


def test_pose_spec_parsing():
    assert parse_pose_spec("cmu-mocap/bvh/135_09.bvh:504") == ("cmu-mocap/bvh/135_09.bvh", 504)
    assert parse_pose_spec("C:/take.bvh:-1") == ("C:/take.bvh", -1)
    with pytest.raises(StillError):
        parse_pose_spec("take.bvh:first")


def test_operator_camera_looks_at_its_target_and_its_pair_converges_there():
    camera = OperatorCamera()
    views = camera.views(16 / 9)
    centre = views.mono.ndc(camera.target)
    assert np.allclose(centre[:2], 0.0, atol=1e-9)
    # zero parallax at the target, parallel axes: same NDC in both eyes there
    assert np.allclose(views.left.ndc(camera.target)[:2], views.right.ndc(camera.target)[:2], atol=1e-9)
    far = camera.target + 2.0 * (camera.target - camera.position) / camera.distance
    assert views.right.ndc(far)[0] > views.left.ndc(far)[0]  # uncrossed behind the focus
    before = camera.position.copy()
    camera.orbit(0.3, 10.0)
    assert camera.pitch == pytest.approx(math.radians(85.0))
    camera.dolly(0.5)
    assert camera.distance == pytest.approx(2.7)
    assert not np.allclose(camera.position, before)


def test_wall_view_eyes_project_the_screen_corners_to_the_image_corners():
    screen = Screen("tilted", (-1.0, 0.2, 0.3), (1.2, 0.1, -0.4), (-1.0, 2.2, 0.3))
    left, right = eye_positions((0.2, 1.5, 2.0), (0.9, 0.0, 0.3), 0.064)
    for view in wall_views(screen, left, right):
        px = view.pixels([screen.lower_left, screen.upper_left, screen.upper_right], (400, 300))
        assert np.allclose(px, [[0, 300], [0, 0], [400, 0]], atol=1e-6)


def test_readme_pictures_are_there_and_are_pngs():
    for name in ("render-wall.png", "render-operator.png"):
        path = REPO / "docs" / "images" / name
        assert path.is_file(), f"{path} missing: make it with vrfighter render-still"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_default_rig_matches_the_shipped_wall():
    built_in, shipped = default_rig(), load_still_rig("wall")
    corners = lambda s: np.array([s.lower_left, s.lower_right, s.upper_left])  # noqa: E731
    assert np.allclose(corners(built_in.screens[0]), corners(shipped.screens[0]))
    assert np.allclose(built_in.target, shipped.target)
    assert built_in.fighter_position == shipped.fighter_position
