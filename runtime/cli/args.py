"""Argument types checked at the edge: argparse ``type=`` helpers shared by the ``cmd_*`` modules.

Each helper takes the option's text and returns the value, or raises
:class:`argparse.ArgumentTypeError` whose message says what was expected; argparse then prints
``vrfighter CMD: error: argument --OPT: MESSAGE`` and exits 2. Standard library only (the parser,
and ``--help``, must not import numpy or our library).
"""

from __future__ import annotations

import argparse
import math

MAX_PIXELS = 8192
"""Largest width or height of an image the renderer is asked for (the GL texture limit of most
drivers; :func:`size` says so)."""


def port(text: str) -> int:
    """A UDP/TCP port number, 0-65535 (0: any free port)."""
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number 0-65535, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 0-65535, got {text}")
    return value


def finite(text: str) -> float:
    """A finite number (no nan, inf)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text}")
    return value


def positive(text: str) -> float:
    """A finite number > 0."""
    value = finite(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def non_negative(text: str) -> float:
    """A finite number >= 0."""
    value = finite(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def number_range(low: float, high: float):
    """A ``type=`` for finite numbers in ``[low, high]``."""

    def check(text: str) -> float:
        value = finite(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in {low:g}..{high:g}, got {text}")
        return value

    check.__name__ = "number"
    return check


def probability(text: str) -> float:
    """A number in [0, 1]."""
    value = finite(text)
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"must be a probability 0..1, got {text}")
    return value


def int_range(low: int | None = None, high: int | None = None):
    """A ``type=`` for whole numbers in ``[low, high]`` (either bound may be None)."""

    def check(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if (low is not None and value < low) or (high is not None and value > high):
            span = f"{'' if low is None else low}..{'' if high is None else high}"
            raise argparse.ArgumentTypeError(f"must be in {span}, got {text}")
        return value

    check.__name__ = "whole number"
    return check


positive_int = int_range(1)
non_negative_int = int_range(0)


def host(text: str) -> str:
    """A host name or IP address as text (ASCII, no spaces, at most 253 characters); whether it
    resolves is for the socket to say (an OSError, exit 2)."""
    if not text or len(text) > 253 or not text.isascii() or not text.isprintable() or " " in text:
        raise argparse.ArgumentTypeError(f"expected a host name or IP address, got {text[:60]!r}")
    return text


def size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` in pixels, each 1..:data:`MAX_PIXELS`."""
    w, sep, h = text.lower().partition("x")
    try:
        value = (int(w), int(h))
    except ValueError:
        value = None
    if not sep or value is None:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, e.g. 1280x720, got {text!r}")
    if min(value) < 1 or max(value) > MAX_PIXELS:
        raise argparse.ArgumentTypeError(f"{text}: width and height must be 1..{MAX_PIXELS} pixels")
    return value


def stereo_mode(text: str) -> str:
    """A presenter name of :data:`vrfighter.runtime.render.modes.MODES`."""
    from vrfighter.runtime.render.modes import MODES  # names only, no GL

    if text not in MODES:
        raise argparse.ArgumentTypeError(f"unknown stereo mode {text!r} (choose from {', '.join(MODES)})")
    return text
