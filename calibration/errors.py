"""Typed errors of the calibration procedures."""

from __future__ import annotations


class CalibrationError(ValueError):
    """Measurements a procedure cannot use (too few points, collinear, ambiguous, no frames...);
    the message says what was wrong and what to do."""
