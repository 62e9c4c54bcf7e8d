"""Easing: the smoothstep polynomial."""

from __future__ import annotations


def smoothstep(u: float) -> float:
    """``3u^2 - 2u^3`` for a fraction ``u`` in [0, 1], clamped to 0 and 1 outside: eases in and
    out, monotonic, zero slope at both ends. Takes and returns a plain float (no unit)."""
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return u * u * (3.0 - 2.0 * u)
