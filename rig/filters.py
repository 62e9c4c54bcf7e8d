"""One Euro filters (Casiez, Roussel, Vogel, CHI 2012) for the head: a point and an orientation.

The One Euro filter is a first-order low-pass whose cutoff rises with speed: slow movements are
smoothed hard (no jitter while the user stands still), fast ones pass with little lag::

    a(fc, dt)  = 1 / (1 + 1 / (2 pi fc dt))
    dx         = (x - x_prev) / dt                           raw speed (consecutive samples)
    dx_hat     = a(d_cutoff) dx + (1 - a(d_cutoff)) dx_hat_prev
    fc         = min_cutoff + beta |dx_hat|
    x_hat      = a(fc) x + (1 - a(fc)) x_hat_prev

The speed is taken from consecutive raw samples, as in the authors' reference code, so that
``dx_hat`` is an unbiased velocity (some re-implementations difference against ``x_hat_prev``,
which overstates the speed by the filter's lag). For a 3-D point we use one cutoff from the speed ``|dx_hat|`` so the path is not bent; the
orientation filter does the same with the angular velocity and slerp. The filtered velocity
``dx_hat`` is what constant-velocity prediction uses.

Units: ``min_cutoff_hz`` and ``d_cutoff_hz`` in Hz; ``beta`` in Hz per (m/s) for points and Hz per
(rad/s) for orientations. Time stamps in seconds; a sample whose time does not advance is ignored.
Everything runs on plain floats (a step is a few microseconds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vrfighter.geom.quat import Quat, quat_conj, quat_from_rotvec, quat_mul, quat_slerp, quat_to_rotvec

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class OneEuroConfig:
    """The three One Euro parameters; ``enabled=False`` passes samples through (velocity kept)."""

    min_cutoff_hz: float = 1.0
    beta: float = 0.5
    d_cutoff_hz: float = 1.0
    enabled: bool = True

    def __post_init__(self):
        for name in ("min_cutoff_hz", "beta", "d_cutoff_hz"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"{name}: must be a finite number, got {v!r}")
        if self.min_cutoff_hz <= 0.0 or self.d_cutoff_hz <= 0.0:
            raise ValueError("min_cutoff_hz and d_cutoff_hz must be > 0")
        if self.beta < 0.0:
            raise ValueError("beta must be >= 0")


def smoothing_factor(cutoff_hz: float, dt: float) -> float:
    """The exponential-smoothing weight of a new sample for a first-order low-pass."""
    r = 2.0 * math.pi * cutoff_hz * dt
    return r / (r + 1.0)


class OneEuro:
    """One Euro filter on a scalar."""

    __slots__ = ("config", "t", "x", "dx", "raw")

    def __init__(self, config: OneEuroConfig | None = None):
        self.config = config or OneEuroConfig()
        self.reset()

    def reset(self) -> None:
        self.t: float | None = None
        self.x = 0.0
        self.dx = 0.0
        self.raw = 0.0

    def __call__(self, x: float, t: float) -> float:
        """Filter sample ``x`` taken at time ``t`` (s); returns the filtered value."""
        if self.t is None:
            self.t, self.x, self.dx, self.raw = t, float(x), 0.0, float(x)
            return self.x
        dt = t - self.t
        if not dt > 0.0:
            return self.x
        c = self.config
        dx = (x - self.raw) / dt
        self.raw = float(x)
        self.dx += smoothing_factor(c.d_cutoff_hz, dt) * (dx - self.dx)
        if c.enabled:
            a = smoothing_factor(c.min_cutoff_hz + c.beta * abs(self.dx), dt)
            self.x += a * (x - self.x)
        else:
            self.x = float(x)
        self.t = t
        return self.x


class OneEuroPoint:
    """One Euro filter on a 3-D point, one cutoff for all axes (from the speed)."""

    __slots__ = ("config", "t", "x", "v", "raw", "cutoff_hz")

    def __init__(self, config: OneEuroConfig | None = None):
        self.config = config or OneEuroConfig()
        self.reset()

    def reset(self) -> None:
        self.t: float | None = None
        self.x: Vec3 = (0.0, 0.0, 0.0)
        self.v: Vec3 = (0.0, 0.0, 0.0)
        self.raw: Vec3 = (0.0, 0.0, 0.0)
        self.cutoff_hz = math.inf

    @property
    def lag_s(self) -> float:
        """How far the output trails a constant-velocity input at the last cutoff: ``1/(2 pi fc)``
        (exact for the discrete filter); ``v * lag_s`` added to the output undoes that lag."""
        return 1.0 / (2.0 * math.pi * self.cutoff_hz)

    @property
    def ready(self) -> bool:
        return self.t is not None

    def __call__(self, p: Vec3, t: float) -> Vec3:
        """Filter point ``p`` (three floats) taken at ``t``; returns the filtered point."""
        px, py, pz = p
        if self.t is None:
            self.t, self.x, self.v = t, (float(px), float(py), float(pz)), (0.0, 0.0, 0.0)
            self.raw = self.x
            return self.x
        dt = t - self.t
        if not dt > 0.0:
            return self.x
        c = self.config
        x0, y0, z0 = self.x
        rx, ry, rz = self.raw
        self.raw = (float(px), float(py), float(pz))
        ad = smoothing_factor(c.d_cutoff_hz, dt)
        vx, vy, vz = self.v
        vx += ad * ((px - rx) / dt - vx)
        vy += ad * ((py - ry) / dt - vy)
        vz += ad * ((pz - rz) / dt - vz)
        self.v = (vx, vy, vz)
        if c.enabled:
            self.cutoff_hz = fc = c.min_cutoff_hz + c.beta * math.sqrt(vx * vx + vy * vy + vz * vz)
            a = smoothing_factor(fc, dt)
            self.x = (x0 + a * (px - x0), y0 + a * (py - y0), z0 + a * (pz - z0))
        else:
            self.x = (float(px), float(py), float(pz))
        self.t = t
        return self.x


class OneEuroOrientation:
    """One Euro filter on a unit quaternion ``(w, x, y, z)``: slerp towards each sample with a
    cutoff from the filtered angular speed; keeps the angular velocity ``w`` (rad/s, room frame)."""

    __slots__ = ("config", "t", "q", "w", "raw")

    def __init__(self, config: OneEuroConfig | None = None):
        self.config = config or OneEuroConfig()
        self.reset()

    def reset(self) -> None:
        self.t: float | None = None
        self.q: Quat = (1.0, 0.0, 0.0, 0.0)
        self.w: Vec3 = (0.0, 0.0, 0.0)
        self.raw: Quat = (1.0, 0.0, 0.0, 0.0)

    def __call__(self, q: Quat, t: float) -> Quat:
        """Filter orientation ``q`` taken at ``t``; returns the filtered orientation."""
        if self.t is None:
            self.t, self.q, self.w = t, tuple(q), (0.0, 0.0, 0.0)
            self.raw = self.q
            return self.q
        dt = t - self.t
        if not dt > 0.0:
            return self.q
        c = self.config
        # rotation from the previous sample to this one, in the room frame
        rx, ry, rz = quat_to_rotvec(quat_mul(q, quat_conj(self.raw)))
        self.raw = tuple(q)
        ad = smoothing_factor(c.d_cutoff_hz, dt)
        wx, wy, wz = self.w
        wx += ad * (rx / dt - wx)
        wy += ad * (ry / dt - wy)
        wz += ad * (rz / dt - wz)
        self.w = (wx, wy, wz)
        if c.enabled:
            a = smoothing_factor(c.min_cutoff_hz + c.beta * math.sqrt(wx * wx + wy * wy + wz * wz), dt)
            self.q = quat_slerp(self.q, q, a)
        else:
            self.q = tuple(q)
        self.t = t
        return self.q


def predict_point(p: Vec3, v: Vec3, dt: float) -> Vec3:
    """Constant-velocity prediction ``p + v dt``."""
    return (p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt)


def predict_orientation(q: Quat, w: Vec3, dt: float) -> Quat:
    """Constant-angular-velocity prediction: rotate ``q`` by ``w dt`` (room-frame rotation vector)."""
    if dt == 0.0 or (w[0] == 0.0 and w[1] == 0.0 and w[2] == 0.0):
        return q
    return quat_mul(quat_from_rotvec((w[0] * dt, w[1] * dt, w[2] * dt)), q)
