"""A node's picture is a function of the state it received: the same state, sent through the
codec, drawn on two separate headless contexts, gives the same pixels; the wall view is the
off-axis projection of the rig's screen from the state's eyes."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("msgpack")

from vrfighter.rig.rigfile import load_rig  # noqa: E402
from vrfighter.runtime.cluster.demo import demo_state  # noqa: E402
from vrfighter.runtime.cluster.screens import ScreenSet, ScreenSetError, pick_screens  # noqa: E402
from vrfighter.runtime.cluster.state import decode_state, encode_state  # noqa: E402
from vrfighter.runtime.render.context import create_headless_context  # noqa: E402
from vrfighter.runtime.render.views import wall_views  # noqa: E402


def _draw(rig, state, names):
    ctx = create_headless_context()
    try:
        screens = ScreenSet(ctx, pick_screens(rig.screens, names), all_screens=rig.screens,
                            eye_sizes=[(160, 128)] * len(names))
        screens.draw(state)
        screens.swap()
        images = [screens.read(i) for i in range(len(names))]
        screens.release()
        return images
    finally:
        ctx.release()


def test_same_state_in_same_picture_out():
    rig = load_rig("cave")
    state = demo_state(42, 0.7)
    a = _draw(rig, state, ["front", "left"])
    b = _draw(rig, decode_state(encode_state(state)), ["front", "left"])
    for x, y in zip(a, b):
        assert x.shape == (128, 160, 3) and np.array_equal(x, y)
    assert not np.array_equal(a[0], a[1])


def test_the_fighter_is_where_the_off_axis_projection_puts_it():
    rig = load_rig("cave")
    state = demo_state(0, 0.0)
    (image,) = _draw(rig, state, ["front"])
    centre = 0.5 * (np.asarray(state.left_eye) + np.asarray(state.right_eye))
    view = wall_views(rig.screens[0], centre, centre).mono
    x, y = view.pixels(state.joints[1], (160, 128))          # the spine joint
    r, g, b = image[int(y), int(x)].astype(int)
    assert r > 120 and r > g > b                              # orange, not the background


def test_unknown_screens_are_named():
    with pytest.raises(ScreenSetError, match="frnt"):
        pick_screens(load_rig("cave").screens, ["frnt"])
