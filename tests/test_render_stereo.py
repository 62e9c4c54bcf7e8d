"""Stereo presenters on llvmpipe (headless EGL): side-by-side and top-bottom halves are the mono
eye images, the anaglyph keeps the eyes in their channels, and the wall view's disparity is zero
on the screen plane and what the geometry says 1 m behind it."""

from __future__ import annotations

import numpy as np
import pytest

from vrfighter.runtime.render.presenters import (DUBOIS_LEFT, DUBOIS_RIGHT, AnaglyphPresenter, MonoPresenter,
                                       OffscreenTarget, make_presenter, output_size)
from vrfighter.runtime.render.scene import BACKGROUND, FighterPose, Scene, SceneState
from vrfighter.runtime.render.still import default_rig, mannequin
from vrfighter.runtime.render.views import OperatorCamera, Screen, StereoViews, eye_positions, wall_views

EYE = (160, 120)


@pytest.fixture(scope="module")
def wall():
    rig = default_rig()
    positions, parents = mannequin(rig.fighter_position)
    views = wall_views(rig.screens[0], rig.left_eye, rig.right_eye)
    return rig, SceneState([FighterPose(positions, parents)]), views


def present(ctx, presenter, scene, views, size, operator=False):
    target = OffscreenTarget(ctx, size)
    presenter.present(scene, views, target, operator=operator)
    image = target.read()
    target.release()
    return image


def assert_same_image(a, b):
    """Equal but for rounding: the ray-cast surfaces interpolate at window coordinates that differ
    by the viewport's offset, which can move a shade by one level on a few pixels."""
    assert a.shape == b.shape
    diff = np.abs(a.astype(int) - b.astype(int)).max(axis=-1)
    assert diff.max() <= 3 and (diff > 0).mean() < 0.005, (diff.max(), int((diff > 0).sum()))


def mono_eye(ctx, scene, views, eye, size, operator=False):
    view = views.eye(eye)
    return present(ctx, MonoPresenter(ctx), scene, StereoViews(view, view, view), size, operator)


@pytest.mark.parametrize("mode", ["side-by-side", "side-by-side-half", "top-bottom", "top-bottom-half"])
def test_split_halves_equal_the_mono_eye_images(ctx, wall, mode):
    rig, state, views = wall
    scene = Scene(ctx, rig.screens)
    scene.update(state)
    out = output_size(mode, EYE)
    image = present(ctx, make_presenter(mode, ctx), scene, views, out)
    w, h = out
    if mode.startswith("side-by-side"):
        halves, eye_size = (image[:, : w // 2], image[:, w // 2:]), (w // 2, h)
    else:
        halves, eye_size = (image[: h // 2], image[h // 2:]), (w, h // 2)
    left, right = (mono_eye(ctx, scene, views, e, eye_size) for e in ("left", "right"))
    assert_same_image(halves[0], left)
    assert_same_image(halves[1], right)
    assert (np.abs(left.astype(int) - right).max(axis=-1) > 20).sum() > 50  # the eyes differ: stereo
    scene.release()


def test_half_width_presenters_show_each_eye_at_the_full_displays_aspect(ctx):
    camera = OperatorCamera()
    assert make_presenter("side-by-side", ctx).display_aspect((2 * 160, 120)) == pytest.approx(160 / 120)
    assert make_presenter("side-by-side-half", ctx).display_aspect((160, 120)) == pytest.approx(160 / 120)
    assert make_presenter("top-bottom", ctx).display_aspect((160, 240)) == pytest.approx(160 / 120)
    assert make_presenter("top-bottom-half", ctx).display_aspect((160, 120)) == pytest.approx(160 / 120)
    # an operator view through the squeezed half keeps the display's aspect
    views = camera.views(make_presenter("side-by-side-half", ctx).display_aspect((160, 120)))
    assert views.mono.projection[1, 1] / views.mono.projection[0, 0] == pytest.approx(160 / 120)


def test_anaglyph_puts_the_left_eye_in_red_and_the_right_eye_in_green_and_blue(ctx, wall):
    rig, state, views = wall
    # without the hall: its stacked, blended floor shadows round differently in the two paths
    # (8-bit blending per layer before or after the matrix), which is not what is tested here
    scene = Scene(ctx, rig.screens, grid=False)
    scene.update(state)
    image = present(ctx, make_presenter("anaglyph", ctx), scene, views, EYE).astype(float)
    left = mono_eye(ctx, scene, views, "left", EYE).astype(float) / 255.0
    right = mono_eye(ctx, scene, views, "right", EYE).astype(float) / 255.0
    red = np.clip(left @ np.asarray(DUBOIS_LEFT)[0], 0, 1) * 255
    green_blue = np.clip(right @ np.asarray(DUBOIS_RIGHT)[1:].T, 0, 1) * 255
    # red is the left eye alone, green and blue the right eye alone (to rounding)
    assert np.abs(image[..., 0] - red).max() <= 1.5
    assert np.abs(image[..., 1:] - green_blue).max() <= 1.5
    # where only the left eye sees the fighter, the right eye's background shows in green/blue
    only_left = (np.abs(left - right).sum(axis=-1) > 0.2) & (np.abs(right - np.asarray(BACKGROUND)).sum(-1) < 0.01)
    assert only_left.sum() > 10
    bg_gb = np.clip(np.asarray(DUBOIS_RIGHT)[1:] @ np.asarray(BACKGROUND), 0, 1) * 255
    assert np.abs(image[only_left][:, 1:] - bg_gb).max() <= 1.5
    scene.release()


def test_exact_anaglyph_is_dubois_and_separates_the_channels(ctx):
    presenter = AnaglyphPresenter(ctx, exact=True)
    rng = np.random.default_rng(1)
    picture = rng.integers(0, 256, (EYE[1], EYE[0], 4), dtype=np.uint8)
    black = np.zeros_like(picture)

    def compose(left, right):
        textures = [ctx.texture(EYE, 4, np.ascontiguousarray(a[::-1]).tobytes()) for a in (left, right)]
        target = OffscreenTarget(ctx, EYE)
        presenter.compose(textures[0], textures[1], target)
        image = target.read().astype(float)
        target.release()
        for t in textures:
            t.release()
        return image

    only_left = compose(picture, black)
    assert (only_left[..., 1:] == 0).all() and only_left[..., 0].max() > 200
    expect = np.clip(picture[..., :3] / 255.0 @ np.asarray(DUBOIS_LEFT).T, 0, 1) * 255
    assert np.abs(only_left - expect).max() <= 1.5
    only_right = compose(black, picture)
    assert (only_right[..., 0] == 0).all() and only_right[..., 1:].max() > 200
    both = compose(picture, picture)
    expect = np.clip(picture[..., :3] / 255.0 @ (np.asarray(DUBOIS_LEFT) + np.asarray(DUBOIS_RIGHT)).T, 0, 1) * 255
    assert np.abs(both - expect).max() <= 1.5
    presenter.release()


def blob_centre(image):
    """Centroid (x, y) of the non-background pixels (x from the left, y from the top, pixel centres)."""
    bg = np.round(np.asarray(BACKGROUND) * 255)
    mask = np.abs(image.astype(float) - bg).sum(axis=-1) > 6
    ys, xs = np.nonzero(mask)
    assert len(xs) > 10, "the marker is not in the image"
    return np.array([xs.mean() + 0.5, ys.mean() + 0.5])


@pytest.mark.parametrize("ipd", [0.064, 0.070])
def test_disparity_is_zero_on_the_screen_plane_and_as_expected_one_metre_behind(ctx, ipd):
    wall_w, wall_h, distance = 3.0, 2.25, 1.5
    screen = Screen("wall", (-1.5, 0.0, 0.0), (1.5, 0.0, 0.0), (-1.5, 2.25, 0.0))
    size = (480, 360)
    left, right = eye_positions((0.1, 1.5, distance), (1.0, 0.0, 0.0), ipd)
    views = wall_views(screen, left, right)
    scene = Scene(ctx, [screen], grid=False)
    px_per_m = size[0] / wall_w
    results = {}
    for depth in (0.0, 1.0):
        point = np.array([0.3, 1.2, -depth])
        scene.update(SceneState([FighterPose(point[None], np.array([-1]), (0.9, 0.9, 0.9),
                                             joint_radius=0.03)]))
        centres = [blob_centre(mono_eye(ctx, scene, views, eye, size)) for eye in ("left", "right")]
        results[depth] = centres[1] - centres[0]
        # and each eye's marker is where its matrices put the point
        for eye, centre in zip(("left", "right"), centres):
            assert np.allclose(centre, views.eye(eye).pixels(point, size), atol=0.5)
    # on the screen plane both eyes see the point on the same pixel
    assert np.abs(results[0.0]).max() <= 0.5
    # 1 m behind: uncrossed disparity ipd * d / (D + d) on the screen, horizontal only
    expected = ipd * 1.0 / (distance + 1.0) * px_per_m
    assert results[1.0][0] == pytest.approx(expected, abs=1.0)
    assert results[1.0][0] > 0 and abs(results[1.0][1]) <= 0.5
    assert wall_h / size[1] == pytest.approx(wall_w / size[0])  # square pixels
    scene.release()
