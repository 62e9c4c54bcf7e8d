"""The operator's text overlay: frame time, tracker status, fighter state, character, strike error.

The glyph atlas is rasterised once (Pillow's built-in font, so no system font is needed) into one
texture; a frame lays out its lines as instanced quads (one per glyph plus a backing panel) into a
buffer made once, and draws them with one call.
"""

from __future__ import annotations

from dataclasses import dataclass

import moderngl
import numpy as np

from . import shaders

FIRST_CHAR, LAST_CHAR = 32, 126
_COLUMNS = 16
_PANEL = LAST_CHAR + 1  # atlas cell filled solid, for the backing panel
#: Glyphs (and panels) one HUD can show; longer text is cut.
MAX_QUADS = 1024


@dataclass(frozen=True)
class HudState:
    """What the HUD shows. ``None`` fields read as "n/a"."""

    frame_time_ms: float | None = None
    tracker: str = "n/a"
    fighter: str = "n/a"
    character: str = "n/a"
    strike_error_m: float | None = None
    alarm: tuple[str, ...] = ()   # e.g. the tracker's alarm, already wrapped; shown below the rest

    def lines(self) -> list[str]:
        """The text lines, top to bottom (ASCII)."""
        if self.frame_time_ms is None:
            frame = "frame    n/a"
        else:
            fps = 1000.0 / self.frame_time_ms if self.frame_time_ms > 0 else float("inf")
            frame = f"frame    {self.frame_time_ms:.1f} ms ({fps:.0f}/s)"
        error = "n/a" if self.strike_error_m is None else f"{self.strike_error_m * 1000.0:.0f} mm"
        return [frame, f"tracker  {self.tracker}", f"fighter  {self.fighter}",
                f"character {self.character}", f"strike error {error}", *self.alarm]


def _glyph_atlas(size: int):
    """Rasterise ASCII 32..126 (plus a solid cell) into one greyscale image.

    Returns ``(image (H, W) uint8, cell (w, h), advances {code: px}, line_height)``."""
    from PIL import Image, ImageDraw, ImageFont

    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: only the fixed bitmap font
        font = ImageFont.load_default()
    codes = list(range(FIRST_CHAR, LAST_CHAR + 1))
    boxes = [font.getbbox(chr(c)) for c in codes]
    ascent, descent = font.getmetrics() if hasattr(font, "getmetrics") else (size, size // 4)
    cell_w = max(max(b[2] for b in boxes), 1) + 2
    cell_h = ascent + descent + 2
    rows = (len(codes) + 1 + _COLUMNS - 1) // _COLUMNS
    image = Image.new("L", (cell_w * _COLUMNS, cell_h * rows), 0)
    draw = ImageDraw.Draw(image)
    advances = {}
    for i, c in enumerate(codes + [_PANEL]):
        x, y = (i % _COLUMNS) * cell_w, (i // _COLUMNS) * cell_h
        if c == _PANEL:
            draw.rectangle((x, y, x + cell_w - 1, y + cell_h - 1), fill=255)
            continue
        draw.text((x + 1, y + 1), chr(c), fill=255, font=font)
        advances[c] = int(round(font.getlength(chr(c)))) if hasattr(font, "getlength") else cell_w - 2
    return np.asarray(image, dtype=np.uint8), (cell_w, cell_h), advances, cell_h


class Hud:
    """Text lines in the top-left corner of the current viewport, on a dark translucent panel."""

    def __init__(self, ctx: moderngl.Context, font_px: int = 14, margin: int = 8,
                 colour=(0.92, 0.94, 0.96, 1.0), panel=(0.0, 0.0, 0.0, 0.55)):
        self.ctx = ctx
        self.margin = margin
        self.colour = tuple(colour)
        self.panel = tuple(panel)
        image, self.cell, self.advances, self.line_height = _glyph_atlas(font_px)
        h, w = image.shape
        self._atlas_size = (w, h)
        self.atlas = ctx.texture((w, h), 1, np.ascontiguousarray(image).tobytes())
        self.atlas.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.program = ctx.program(vertex_shader=shaders.TEXT_VERTEX,
                                   fragment_shader=shaders.TEXT_FRAGMENT)
        corners = np.array([0, 0, 1, 0, 0, 1, 0, 1, 1, 0, 1, 1], dtype=np.float32)
        self._corners = ctx.buffer(corners.tobytes())
        self._instances = ctx.buffer(reserve=MAX_QUADS * 12 * 4, dynamic=True)
        self.vao = ctx.vertex_array(self.program, [
            (self._corners, "2f", "in_corner"),
            (self._instances, "4f 4f 4f/i", "in_rect", "in_uv", "in_colour"),
        ])
        self._count = 0
        self._text: tuple[str, ...] | None = None

    def _uv(self, code: int) -> tuple[float, float, float, float]:
        i = code - FIRST_CHAR if code != _PANEL else LAST_CHAR + 1 - FIRST_CHAR
        cw, ch = self.cell
        w, h = self._atlas_size
        x, y = (i % _COLUMNS) * cw, (i // _COLUMNS) * ch
        return (x / w, y / h, (x + cw) / w, (y + ch) / h)

    def layout(self, lines: list[str], margin: int | None = None) -> np.ndarray:
        """Quads ``(n, 12)`` float32 (rect x, y, w, h in pixels from the top-left; atlas uv;
        colour) for ``lines``: one panel behind them, then one quad per visible glyph."""
        margin = self.margin if margin is None else margin
        pad = max(1, self.line_height // 5)
        cw, ch = self.cell
        quads = []
        width = 0
        for row, line in enumerate(lines):
            x = margin + pad
            y = margin + pad // 2 + row * self.line_height
            for char in line:
                code = ord(char) if FIRST_CHAR <= ord(char) <= LAST_CHAR else ord("?")
                if char != " ":
                    quads.append((x, y, cw, ch, *self._uv(code), *self.colour))
                x += self.advances[code]
            width = max(width, x - margin + pad)
        panel = (margin, margin, width, len(lines) * self.line_height + pad, *self._uv(_PANEL), *self.panel)
        return np.asarray([panel] + quads[:MAX_QUADS - 1], dtype=np.float32).reshape(-1, 12)

    def set_lines(self, lines: list[str]) -> None:
        """Lay out and upload ``lines`` (skipped when they have not changed)."""
        key = tuple(lines)
        if key == self._text:
            return
        quads = self.layout(list(lines))
        self._instances.write(quads.tobytes())
        self._count = len(quads)
        self._text = key

    def draw(self) -> None:
        """Draw the last lines over the current viewport (blended, no depth test)."""
        if not self._count:
            return
        _, _, w, h = self.ctx.viewport
        self.program["u_viewport"].value = (float(w), float(h))
        self.atlas.use(0)
        self.program["u_atlas"].value = 0
        self.ctx.disable(moderngl.DEPTH_TEST)
        self.ctx.enable(moderngl.BLEND)
        self.ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        self.vao.render(moderngl.TRIANGLES, vertices=6, instances=self._count)
        self.ctx.disable(moderngl.BLEND)
        self.ctx.enable(moderngl.DEPTH_TEST)

    def release(self) -> None:
        for resource in (self.vao, self.program, self._instances, self._corners, self.atlas):
            resource.release()
