"""The stereo presenters' names (no GL here: the command line lists them without importing moderngl)."""

from __future__ import annotations

MODES = ("quad", "frame-sequential", "side-by-side", "side-by-side-half", "top-bottom",
         "top-bottom-half", "anaglyph", "mono")
"""Every stereo mode a rig file's ``display.stereo`` or ``--stereo`` may name."""

DISPLAY_ONLY_MODES = ("quad", "frame-sequential")
"""Modes that need a display (a window, vsync, the GPU's stereo buffers); a still cannot show them."""
