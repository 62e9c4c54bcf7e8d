"""The fighter's body on llvmpipe (headless EGL): a mannequin built per character from its
skeleton, its face showing the way the head looks, its shadow on the floor, and multisampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vrfighter.motion.characters import build_skeleton, load_characters
from vrfighter.runtime.render import body
from vrfighter.runtime.render.context import msaa_samples
from vrfighter.runtime.render.presenters import MonoPresenter, OffscreenTarget
from vrfighter.runtime.render.scene import BACKGROUND, FighterPose, Scene, SceneState, fighter_instances
from vrfighter.runtime.render.still import default_rig, mannequin, place_in_room, pose_from_file
from vrfighter.runtime.render.views import OperatorCamera, StereoViews

SIZE = (320, 480)
BG = np.round(np.asarray(BACKGROUND) * 255).astype(int)
AT = (0.0, 0.0, -1.0)


@pytest.fixture(scope="module")
def characters():
    from pathlib import Path

    import vrfighter.calibration as calibration

    return load_characters(Path(calibration.__file__).parent / "characters.toml")


def standing(character):
    skeleton = build_skeleton(character)
    return place_in_room(skeleton.rest_positions(), at=AT), skeleton.parents


def render(ctx, scene, view, size=SIZE):
    target = OffscreenTarget(ctx, size)
    MonoPresenter(ctx).present(scene, StereoViews(view, view, view), target)
    image = target.read()
    target.release()
    return image


def far_camera(yaw_deg: float, height: float = 1.0) -> OperatorCamera:
    # far away and narrow: nearly orthographic, so pixel sizes are metric
    return OperatorCamera(target=np.array([AT[0], height, AT[2]]), yaw=math.radians(yaw_deg), pitch=0.0,
                          distance=40.0, fov_y=math.radians(4.0))


def silhouette(image):
    mask = (image.astype(int) != BG).any(axis=-1)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return mask, rows, cols


def metres_per_pixel(view, size=SIZE):
    a, b = view.pixels(np.array([[AT[0], 0.0, AT[2]], [AT[0], 2.0, AT[2]]]), size)
    return 2.0 / abs(a[1] - b[1])


@pytest.mark.parametrize("name", ["child", "man", "tall"])
def test_the_silhouette_is_as_tall_as_the_character(ctx, characters, name):
    positions, parents = standing(characters[name])
    scene = Scene(ctx, grid=False)
    scene.update(SceneState([FighterPose(positions, parents)]))
    view = far_camera(0.0).view(SIZE[0] / SIZE[1])
    _, rows, _ = silhouette(render(ctx, scene, view))
    height = (rows[-1] - rows[0] + 1) * metres_per_pixel(view)
    assert height == pytest.approx(characters[name].height_m, rel=0.03)
    scene.release()


def test_child_and_tall_differ_in_build_not_only_in_size(ctx, characters):
    scene = Scene(ctx, grid=False)
    view = far_camera(0.0).view(SIZE[0] / SIZE[1])
    found = {}
    for name in ("child", "tall"):
        positions, parents = standing(characters[name])
        scene.update(SceneState([FighterPose(positions, parents)]))
        mask, rows, cols = silhouette(render(ctx, scene, view))
        m = metres_per_pixel(view)
        # the trunk's width at 70 % of the height (chest), in metres
        chest_row = int(rows[-1] - 0.70 * (rows[-1] - rows[0]))
        line = np.flatnonzero(mask[chest_row])
        # the widest run around the centre (the arms of a rest pose may stand apart)
        centre = int(view.pixels(np.array([AT[0], 1.0, AT[2]]), SIZE)[0])
        run = line[np.abs(line - centre) < 0.5 * len(line) + 1]
        found[name] = ((rows[-1] - rows[0] + 1) * m, (run.max() - run.min() + 1) * m, mask.sum() * m * m)
    (h_c, w_c, a_c), (h_t, w_t, a_t) = found["child"], found["tall"]
    assert h_t / h_c == pytest.approx(2.0 / 1.2, rel=0.05)
    assert w_t > 1.3 * w_c
    assert a_t > 2.2 * a_c  # girths scale with height too: area grows faster than height
    scene.release()


def face_pixels(image):
    p = image.reshape(-1, 3).astype(float)
    c = np.asarray(body.FACE_COLOUR)
    cos = p @ c / (np.linalg.norm(p, axis=1) * np.linalg.norm(c) + 1e-9)
    return (cos > 0.995) & (p.sum(axis=1) > 120)


def test_the_face_shows_on_the_side_the_head_faces(ctx):
    positions, parents = mannequin(AT)   # faces +Z (the user)
    scene = Scene(ctx, grid=False)
    head = positions[4]
    front = far_camera(0.0, height=head[1]).view(SIZE[0] / SIZE[1])
    back = far_camera(180.0, height=head[1]).view(SIZE[0] / SIZE[1])
    scene.update(SceneState([FighterPose(positions, parents)]))
    assert face_pixels(render(ctx, scene, front)).sum() > 10
    assert face_pixels(render(ctx, scene, back)).sum() == 0
    # the head turned to look along +X: seen from the front, the face is on the image's right
    scene.update(SceneState([FighterPose(positions, parents, head_forward=np.array([1.0, 0.0, 0.3]))]))
    image = render(ctx, scene, front)
    ys, xs = np.unravel_index(np.flatnonzero(face_pixels(image)), SIZE[::-1])
    head_x = front.pixels(head, SIZE)[0]
    assert len(xs) > 5 and xs.mean() > head_x + 1.0
    scene.release()


def test_the_shadow_darkens_the_floor_under_the_fighter(ctx):
    positions, parents = mannequin(AT)
    scene = Scene(ctx)
    view = OperatorCamera(target=np.array([0.0, 0.5, -1.0]), yaw=math.radians(30.0),
                          pitch=math.radians(35.0), distance=4.0).view(SIZE[0] / SIZE[1])
    scene.update(SceneState([]))
    empty = render(ctx, scene, view).astype(int)
    scene.update(SceneState([FighterPose(positions, parents)]))
    image = render(ctx, scene, view).astype(int)
    # around the feet, floor pixels (not the body's: its hue is the fighter's orange, and the
    # floor is a dark red, so count pixels that kept the floor's hue) are darker than without it
    feet = view.pixels(positions[[16, 17, 20, 21]] * [1.0, 0.0, 1.0], SIZE)
    x0, y0 = np.floor(feet.min(axis=0)).astype(int) - 30
    x1, y1 = np.ceil(feet.max(axis=0)).astype(int) + 30
    a, b = empty[y0:y1, x0:x1].reshape(-1, 3), image[y0:y1, x0:x1].reshape(-1, 3)
    cos = (a * b).sum(axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1) + 1e-9)
    shaded = (cos > 0.995) & (b.sum(axis=1) < 0.88 * a.sum(axis=1))
    assert shaded.sum() > 150
    # far from the fighter the floor is untouched
    x, y = view.pixels(np.array([0.0, 0.0, -2.6]), SIZE)
    assert 0 <= x < SIZE[0] and 0 <= y < SIZE[1]
    assert (empty[int(y), int(x)] == image[int(y), int(x)]).all()
    scene.release()


def test_elbows_and_knees_share_the_joint_sphere(characters):
    positions, parents = standing(characters["man"])
    layout = body.body_layout(parents, positions)
    assert layout is not None
    rows = fighter_instances(FighterPose(positions, parents), layout)
    for limb in (*layout.arms, *layout.legs):
        a, b, c = (positions[j] for j in limb[-4:-1])
        upper = rows[np.all(np.isclose(rows[:, 0:3], a, atol=1e-5) & np.isclose(rows[:, 3:6], b, atol=1e-5), axis=1)]
        lower = rows[np.all(np.isclose(rows[:, 0:3], b, atol=1e-5) & np.isclose(rows[:, 3:6], c, atol=1e-5), axis=1)]
        assert len(upper) == 1 and len(lower) == 1
        assert upper[0, 7] == pytest.approx(lower[0, 6])  # same radius at the shared joint


def test_the_body_plan_is_read_from_cmu_the_library_and_the_mannequin(characters, data_dir=None):
    from pathlib import Path

    layouts = [body.body_layout(*reversed(mannequin(AT)))]
    layouts.append(body.body_layout(*reversed(standing(characters["long-arms"]))))
    take = Path("/work/shared/mocap/cmu-mocap/bvh/135_09.bvh")
    if take.is_file():
        positions, parents = pose_from_file(take, 0, at=AT)
        layout = body.body_layout(parents, positions)
        layouts.append(layout)
        assert body.stature(layout, positions) == pytest.approx(1.75, abs=0.12)
    assert all(layout is not None for layout in layouts)
    # a chain is no humanoid: drawn as sticks
    assert body.body_layout(np.array([-1, 0, 1]), np.zeros((3, 3))) is None


def test_multisampling_is_asked_where_the_context_offers_it(ctx):
    offered = int(ctx.max_samples)
    assert msaa_samples(ctx) == (min(4, offered) if offered >= 2 else 0)

    class NoSamples:
        max_samples = 1

    assert msaa_samples(NoSamples()) == 0
    from vrfighter.runtime.render.live import LiveRenderer
    from vrfighter.runtime.render.views import Screen

    screen = Screen("wall", (-1.5, 0.0, 0.0), (1.5, 0.0, 0.0), (-1.5, 2.25, 0.0))
    live = LiveRenderer(ctx, [screen], eye_size=(64, 48))
    assert live.target.samples == msaa_samples(ctx)
    positions, parents = mannequin(AT)
    live.draw(positions, parents, "man", ((-0.03, 1.65, 1.5), (0.03, 1.65, 1.5)), None)
    assert live.read().shape == (48, 64, 3)
    live.release()
