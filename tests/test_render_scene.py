"""Pixel tests of the scene on llvmpipe (headless EGL): joints land where the matrices say, in
the fighter's colour; background where nothing is; operator markers; GPU resources made once."""

from __future__ import annotations

import numpy as np
import pytest

from vrfighter.runtime.render.presenters import MonoPresenter, OffscreenTarget
from vrfighter.runtime.render.scene import (BACKGROUND, CHARACTER_COLOURS, HEAD_COLOUR, TARGET_COLOUR, FighterPose,
                                  Scene, SceneState, character_colour)
from vrfighter.runtime.render.body import FACE_COLOUR
from vrfighter.runtime.render.still import default_rig, mannequin
from vrfighter.runtime.render.views import OperatorCamera, StereoViews, wall_views

SIZE = (320, 240)
BG = np.round(np.asarray(BACKGROUND) * 255).astype(int)


def render(ctx, scene, view, size=SIZE, operator=False):
    target = OffscreenTarget(ctx, size)
    MonoPresenter(ctx).present(scene, StereoViews(view, view, view), target, operator=operator)
    image = target.read()
    target.release()
    return image


def is_colour(pixel, colour, min_cos=0.999):
    """The shading scales a colour by one factor: same direction in RGB, brighter than the background."""
    p = np.asarray(pixel, float)
    c = np.asarray(colour, float)
    return p.sum() > BG.sum() + 30 and float(p @ c / (np.linalg.norm(p) * np.linalg.norm(c))) > min_cos


def wall_mono(rig):
    return wall_views(rig.screens[0], rig.left_eye, rig.right_eye).mono


def test_every_joint_projects_onto_a_pixel_of_the_fighters_colour(ctx):
    # the body's parts are the fighter's colour (fists and shoes a darker shade of it, the same
    # hue); the head's joints may show the face, which looks at the viewer
    rig = default_rig()
    positions, parents = mannequin(rig.fighter_position)
    colour = CHARACTER_COLOURS["default"]
    scene = Scene(ctx, rig.screens, grid=False)
    scene.update(SceneState([FighterPose(positions, parents, colour)]))
    view = wall_mono(rig)
    image = render(ctx, scene, view)
    pixels = view.pixels(positions, SIZE)
    for joint, (x, y) in enumerate(pixels):
        assert 0 <= x < SIZE[0] and 0 <= y < SIZE[1]
        if joint == 5:  # the head's top: the skull's crown ends there (its silhouette edge)
            continue
        pixel = image[int(y), int(x)].astype(float)
        hue = float(pixel @ colour / (np.linalg.norm(pixel) * np.linalg.norm(colour) + 1e-9))
        face = is_colour(pixel, FACE_COLOUR, 0.995)
        assert (hue > 0.998 and pixel.sum() > 30) or (joint in (3, 4, 5) and face), (joint, pixel)
    scene.release()


def test_background_where_nothing_is(ctx):
    rig = default_rig()
    positions, parents = mannequin(rig.fighter_position)
    scene = Scene(ctx, rig.screens, grid=False)
    scene.update(SceneState([FighterPose(positions, parents)]))
    view = wall_mono(rig)
    image = render(ctx, scene, view)
    # everything further than 12 px from every projected joint is background, exactly
    pixels = view.pixels(positions, SIZE)
    yy, xx = np.mgrid[0:SIZE[1], 0:SIZE[0]]
    far = np.ones(SIZE[::-1], dtype=bool)
    for x, y in pixels:
        far &= (xx + 0.5 - x) ** 2 + (yy + 0.5 - y) ** 2 > 12 ** 2
    # bones between joints: also stay away from the segments' bounding boxes
    for child, parent in enumerate(parents):
        if parent >= 0:
            (x0, y0), (x1, y1) = pixels[parent], pixels[child]
            far &= ~((xx >= min(x0, x1) - 12) & (xx <= max(x0, x1) + 12)
                     & (yy >= min(y0, y1) - 12) & (yy <= max(y0, y1) + 12))
    assert far.sum() > 0.6 * far.size
    assert (image[far] == BG).all()
    assert not (image[~far] == BG).all(axis=-1).all()  # and the fighter is there
    scene.release()


def test_a_character_colour_is_drawn_in_that_colour(ctx):
    rig = default_rig()
    positions, parents = mannequin(rig.fighter_position)
    scene = Scene(ctx, rig.screens, grid=False)
    view = wall_mono(rig)
    pelvis = view.pixels(positions[0], SIZE)
    for name in ("red", "green", "purple"):
        scene.update(SceneState([FighterPose(positions, parents, character_colour(name))]))
        image = render(ctx, scene, view)
        assert is_colour(image[int(pelvis[1]), int(pelvis[0])], CHARACTER_COLOURS[name])
    assert character_colour("some actor") == character_colour("Some Actor ")  # stable pick
    scene.release()


def test_operator_view_shows_head_target_and_hud_but_the_wall_view_does_not(ctx):
    rig = default_rig()
    positions, parents = mannequin(rig.fighter_position)
    from vrfighter.runtime.render.hud import HudState

    state = SceneState([FighterPose(positions, parents)], head=rig.head_centre, target=rig.target,
                       hud=HudState(8.3, "tracked", "guard", "man", 0.012))
    scene = Scene(ctx, rig.screens, grid=False)
    scene.update(state)
    camera = OperatorCamera(yaw=np.radians(90.0), pitch=0.1)  # from the side: the target in front of the face
    view = camera.view(SIZE[0] / SIZE[1])
    image = render(ctx, scene, view, operator=True)
    head_top = view.pixels(rig.head_centre + np.array([0.0, 0.06, 0.0]), SIZE)
    assert is_colour(image[int(head_top[1]), int(head_top[0])], HEAD_COLOUR, 0.99)
    tx, ty = view.pixels(rig.target, SIZE)
    assert is_colour(image[int(ty), int(tx)], TARGET_COLOUR, 0.99)
    # the HUD panel darkens the top-left corner and carries light text
    corner = image[10:60, 10:150].reshape(-1, 3)
    assert corner.max() > 150 and (corner.sum(axis=1) < BG.sum()).mean() > 0.3
    # through the wall the user sees neither their own head, the target nor the HUD
    wall = render(ctx, scene, wall_mono(rig))
    assert not any(is_colour(p, HEAD_COLOUR, 0.99) for p in wall.reshape(-1, 3)[::7])
    assert (wall[0:40, 0:100] == BG).all()
    scene.release()


def test_a_frame_writes_instance_data_into_buffers_made_once(ctx):
    rig = default_rig()
    positions, parents = mannequin(rig.fighter_position)
    scene = Scene(ctx, rig.screens, capacity=64)
    buffers = (scene.body.buffer, scene.shadows.buffer, scene.markers.buffer)
    view = wall_mono(rig)
    target = OffscreenTarget(ctx, SIZE)
    presenter = MonoPresenter(ctx)
    for k in range(5):
        moved = positions + [0.05 * k, 0.0, 0.0]
        scene.update(SceneState([FighterPose(moved, parents)], head=rig.head_centre))
        presenter.present(scene, StereoViews(view, view, view), target)
    assert (scene.body.buffer, scene.shadows.buffer, scene.markers.buffer) == buffers
    one = scene.body.count
    assert one > len(parents) and 0 < scene.shadows.count < one  # the mannequin's parts
    # more instances than the capacity: the same buffer object, grown in place
    many = [FighterPose(positions + [dx, 0.0, 0.0], parents) for dx in np.linspace(-1, 1, 4)]
    scene.update(SceneState(many))
    assert 4 * one > 64 and scene.body.buffer is buffers[0] and scene.body.count == 4 * one
    assert target.swaps == 5
    target.release()
    scene.release()


def test_zero_length_bones_and_their_duplicate_spheres_are_dropped():
    positions = np.array([[0.0, 1.0, -0.5], [0.0, 1.0, -0.5], [0.2, 1.2, -0.5]])
    parents = np.array([-1, 0, 1])
    from vrfighter.runtime.render.scene import stick_instances

    bones, joints = stick_instances(FighterPose(positions, parents))
    assert len(bones) == 1 and len(joints) == 2  # joint 1 sits on joint 0: one sphere for both
    assert np.allclose(joints[:, 0:3], joints[:, 3:6])  # a sphere is a capsule with a == b
    assert np.allclose(joints[:, 0:3], positions[[0, 2]])
