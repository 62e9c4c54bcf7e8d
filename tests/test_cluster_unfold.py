"""Every screen of the CAVE on one unfolded picture (headless): the walls opened flat around the
front wall, and a straight rod behind the front/left corner is continuous across that seam."""

from __future__ import annotations

import numpy as np
import pytest

from vrfighter.rig.rigfile import load_rig
from vrfighter.runtime.cluster.state import FrameState
from vrfighter.runtime.cluster.unfold import Placement, render_unfolded, unfold_layout


def rod_rows(image: np.ndarray) -> dict[int, float]:
    """Column -> mean row of the rod's (red) pixels, for the columns where it shows."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    red = (r > 120) & (g < 80) & (b < 80) & (r > 2 * g)
    return {int(x): float(np.nonzero(red[:, x])[0].mean()) for x in np.nonzero(red.any(axis=0))[0]}


@pytest.fixture(scope="module")
def cave():
    return load_rig("cave")


def test_the_cave_unfolds_around_the_front_wall(cave):
    assert unfold_layout(cave.screens, 100.0) == [
        Placement("front", 300, 0, 300, 240), Placement("left", 0, 0, 300, 240),
        Placement("right", 600, 0, 300, 240), Placement("floor", 300, 240, 300, 300)]


def _rod_state(a, b) -> FrameState:
    eyes = ((-0.0315, 1.65, 1.5), (0.0315, 1.65, 1.5))
    return FrameState(0, 0.0, *eyes, np.array([a, b], dtype=float), np.array([-1, 0]), "rod", colour=(0.95, 0.05, 0.05))


def test_a_rod_crossing_the_front_left_edge_is_continuous(cave):
    # from behind the left wall to behind the front wall, passing behind their common corner
    state = _rod_state((-3.0, 1.0, 1.0), (-0.5, 1.8, -1.5))
    image, placements = render_unfolded(cave.screens, state, ppm=100.0, grid=False)
    where = {p.name: p for p in placements}
    seam = where["front"].x
    assert where["left"].x + where["left"].width == seam
    rows = rod_rows(image)
    left_row, front_row = rows.get(seam - 1), rows.get(seam)
    assert left_row is not None and front_row is not None, "the rod must show on both sides of the seam"
    assert abs(left_row - front_row) <= 2.0
    # and it is a rod on each wall, several columns long on both sides
    assert sum(seam - 40 <= x < seam for x in rows) >= 30 and sum(seam <= x < seam + 40 for x in rows) >= 30


def test_a_wrong_unfold_would_show_a_tear(cave):
    # the same rod with the left wall's image flipped upside down: the check sees the tear
    state = _rod_state((-3.0, 1.0, 1.0), (-0.5, 1.8, -1.5))
    image, placements = render_unfolded(cave.screens, state, ppm=100.0, grid=False)
    left = next(p for p in placements if p.name == "left")
    image[left.y:left.y + left.height, left.x:left.x + left.width] = \
        image[left.y:left.y + left.height, left.x:left.x + left.width][::-1].copy()
    rows = rod_rows(image)
    assert abs(rows[left.x + left.width - 1] - rows[left.x + left.width]) > 10


def test_a_turned_neighbour_is_refused():
    from vrfighter.runtime.cluster.unfold import UnfoldError
    from vrfighter.runtime.render.views import Screen

    front = Screen("front", (-1.5, 0.0, 0.0), (1.5, 0.0, 0.0), (-1.5, 2.4, 0.0))
    # the left wall with its corners named upside down: its image would have to be turned
    turned = Screen("left", (-1.5, 2.4, 0.0), (-1.5, 2.4, 3.0), (-1.5, 0.0, 0.0))
    with pytest.raises(UnfoldError, match="turned"):
        unfold_layout([front, turned], 100.0)
    lonely = Screen("far", (5.0, 0.0, 0.0), (6.0, 0.0, 0.0), (5.0, 1.0, 0.0))
    assert [p.name for p in unfold_layout([front, lonely], 100.0)] == ["front"]
