"""One frame on every screen, laid out unfolded (a CAVE's walls opened flat around the front
wall), to see that the edges meet: a straight rod behind the front/left corner is one unbroken
polyline across the seam, bent there (the walls meet at 90 degrees), never torn.

:func:`unfold_layout` is pure geometry: the main screen (the first) at the centre, each screen
sharing an edge with it placed against that edge, all at one scale (pixels per metre).
:func:`render_unfolded` draws the frame state on every screen through
:class:`~.screens.ScreenSet` (the render nodes' code, mono from the eyes' midpoint) and pastes
the images into the layout.

Image coordinates: x to the right, y down, top row first; a screen's image has its bottom edge
(``lower_left`` -> ``lower_right``) at the bottom and its ``upper_left`` corner top left.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from .state import FrameState

#: Corners that match within this distance are shared, metres.
CORNER_TOLERANCE_M = 0.01
# an edge: (first corner, second corner) in image order (left->right or top->bottom)
_EDGES = {"left": ("ul", "ll"), "right": ("ur", "lr"), "top": ("ul", "ur"), "bottom": ("ll", "lr")}
_OPPOSITE = {"left": "right", "right": "left", "top": "bottom", "bottom": "top"}


class UnfoldError(ValueError):
    """The rig's screens cannot be unfolded this simply (a neighbour would need rotating)."""


@dataclass(frozen=True)
class Placement:
    """Where a screen's image goes in the unfolded picture: top-left pixel ``(x, y)`` and size
    ``(width, height)`` in pixels."""

    name: str
    x: int
    y: int
    width: int
    height: int


def _corners(screen) -> dict[str, np.ndarray]:
    ll = np.asarray(screen.lower_left, float)
    lr = np.asarray(screen.lower_right, float)
    ul = np.asarray(screen.upper_left, float)
    return {"ll": ll, "lr": lr, "ul": ul, "ur": lr + ul - ll}


def _size_px(screen, ppm: float) -> tuple[int, int]:
    c = _corners(screen)
    return (max(1, int(round(np.linalg.norm(c["lr"] - c["ll"]) * ppm))),
            max(1, int(round(np.linalg.norm(c["ul"] - c["ll"]) * ppm))))


def unfold_layout(screens: Sequence, ppm: float) -> list[Placement]:
    """Placements (pixels, shifted so the picture starts at 0, 0) of the main screen and its
    edge neighbours; screens touching the main one at no edge are left out. Raises
    :class:`UnfoldError` if a neighbour shares an edge but would have to be turned."""
    main = screens[0]
    mc = _corners(main)
    mw, mh = _size_px(main, ppm)
    placed = [Placement(getattr(main, "name", "0"), 0, 0, mw, mh)]
    def near(p, q) -> bool:
        return bool(np.linalg.norm(p - q) < CORNER_TOLERANCE_M)

    for screen in screens[1:]:
        sc = _corners(screen)
        w, h = _size_px(screen, ppm)
        for edge, (a, b) in _EDGES.items():
            if not (any(near(c, mc[a]) for c in sc.values()) and any(near(c, mc[b]) for c in sc.values())):
                continue                                   # no common edge here
            oa, ob = _EDGES[_OPPOSITE[edge]]
            if not (near(sc[oa], mc[a]) and near(sc[ob], mc[b])):
                raise UnfoldError(f"screen {getattr(screen, 'name', '?')!r} meets {placed[0].name!r}'s {edge} edge "
                                  "turned; only unturned neighbours are laid out")
            x, y = {"left": (-w, 0), "right": (mw, 0), "top": (0, -h), "bottom": (0, mh)}[edge]
            placed.append(Placement(getattr(screen, "name", "?"), x, y, w, h))
            break
    x0 = min(p.x for p in placed)
    y0 = min(p.y for p in placed)
    return [replace(p, x=p.x - x0, y=p.y - y0) for p in placed]


def render_unfolded(screens: Sequence, state: FrameState, *, ppm: float = 100.0, ctx=None,
                    grid: bool = True) -> tuple[np.ndarray, list[Placement]]:
    """Draw ``state`` on the main screen and its neighbours (mono, from the midpoint of the
    state's eyes) at ``ppm`` pixels per metre; returns ``(image (H, W, 3) uint8, placements)``
    with black where no screen is."""
    from vrfighter.runtime.render.context import create_headless_context

    from .screens import ScreenSet, pick_screens

    placements = unfold_layout(screens, ppm)
    chosen = pick_screens(screens, [p.name for p in placements])
    centre = tuple(0.5 * (np.asarray(state.left_eye) + np.asarray(state.right_eye)))
    mono = replace(state, left_eye=centre, right_eye=centre)
    own = ctx is None
    ctx = ctx or create_headless_context()
    try:
        drawn = ScreenSet(ctx, chosen, all_screens=screens, eye_sizes=[(p.width, p.height) for p in placements],
                          grid=grid)
        try:
            drawn.draw(mono)
            images = [drawn.read(i) for i in range(len(placements))]
        finally:
            drawn.release()
    finally:
        if own:
            ctx.release()
    width = max(p.x + p.width for p in placements)
    height = max(p.y + p.height for p in placements)
    out = np.zeros((height, width, 3), dtype=np.uint8)
    for p, image in zip(placements, images):
        out[p.y:p.y + p.height, p.x:p.x + p.width] = image
    return out, placements
