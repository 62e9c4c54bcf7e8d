"""Screen calibration: four touched corners -> the screen rectangle, with planarity and right-angle
residuals.

Touch the corners of the displayed image with a tracked pointer in the order lower-left,
lower-right, upper-right, upper-left (counter-clockwise as the user sees the screen). The four
points, in the room frame, are fitted with the least-squares rectangle: the plane through them,
then in that plane the rectangle (centre, rotation, width, height) nearest to the four points in
order, which has a closed form (below). The rig file gets its lower-left, lower-right and
upper-left corners (and the measured upper-right, for checking). Reported: the distances of the
corners from their plane (planarity), the angle at each corner minus 90°, and each corner's
distance from the fitted rectangle.

Rectangle fit in the plane: with the corners ``q_i`` relative to their mean and signs
``s_i = (-1,-1), (1,-1), (1,1), (-1,1)``, the vectors ``A = sum s_ix q_i`` and ``B = sum s_iy q_i``
point along the width and the height. For the unit width direction ``u`` (height ``v = u`` turned
+90°) the best half-sizes are ``u.A/4`` and ``v.B/4``, and the best ``u`` maximises
``(u.A)^2 + (v.B)^2 = u^T (A A^T + B' B'^T) u`` with ``B'`` = ``B`` turned -90°: the top
eigenvector of a 2x2 matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vrfighter.geom.fit import fit_plane

from .errors import CalibrationError

MAX_PLANARITY_MM = 5.0
MAX_ANGLE_DEG = 1.0
MAX_CORNER_MM = 10.0
CORNER_NAMES = ("lower_left", "lower_right", "upper_right", "upper_left")


@dataclass(frozen=True)
class ScreenCalibration:
    """The fitted rectangle (room frame, metres) and the residuals of the measured corners."""

    lower_left: tuple[float, float, float]
    lower_right: tuple[float, float, float]
    upper_left: tuple[float, float, float]
    upper_right_measured: tuple[float, float, float]
    width_m: float
    height_m: float
    planarity_mm: np.ndarray        # (4,) signed distance of each corner from the plane
    angle_error_deg: np.ndarray     # (4,) angle at each measured corner minus 90
    corner_residuals_mm: np.ndarray  # (4,) measured corner to fitted corner

    def problems(self, max_planarity_mm: float = MAX_PLANARITY_MM, max_angle_deg: float = MAX_ANGLE_DEG,
                 max_corner_mm: float = MAX_CORNER_MM) -> list[str]:
        out = []
        p = float(np.abs(self.planarity_mm).max())
        if p > max_planarity_mm:
            out.append(f"corners {p:.1f} mm out of their common plane > {max_planarity_mm:g} mm")
        for name, a in zip(CORNER_NAMES, self.angle_error_deg):
            if abs(a) > max_angle_deg:
                out.append(f"angle at {name} is {90 + a:.2f}°, {abs(a):.2f}° from square > {max_angle_deg:g}°")
        for name, r in zip(CORNER_NAMES, self.corner_residuals_mm):
            if r > max_corner_mm:
                out.append(f"{name} is {r:.1f} mm from the fitted rectangle > {max_corner_mm:g} mm")
        return out

    def to_json(self) -> dict:
        return {"lower_left": list(self.lower_left), "lower_right": list(self.lower_right),
                "upper_left": list(self.upper_left), "upper_right_measured": list(self.upper_right_measured),
                "width_m": self.width_m, "height_m": self.height_m,
                "planarity_mm": self.planarity_mm.tolist(), "angle_error_deg": self.angle_error_deg.tolist(),
                "corner_residuals_mm": self.corner_residuals_mm.tolist()}


def corner_angles_deg(corners) -> np.ndarray:
    """Angles (degrees) at each of four corners given in order around the quadrilateral."""
    c = np.asarray(corners, dtype=np.float64)
    out = []
    for i in range(4):
        a, b = c[i - 1] - c[i], c[(i + 1) % 4] - c[i]
        cos = float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
        out.append(math.degrees(math.acos(max(-1.0, min(1.0, cos)))))
    return np.array(out)


def fit_rectangle(corners_m) -> ScreenCalibration:
    """Fit a rectangle to four corners ``(4, 3)`` (room frame, metres) in the order lower-left,
    lower-right, upper-right, upper-left; see the module docstring."""
    c = np.asarray(corners_m, dtype=np.float64).reshape(-1, 3)
    if c.shape != (4, 3) or not np.all(np.isfinite(c)):
        raise CalibrationError(f"need four finite corners (lower-left, lower-right, upper-right, upper-left), "
                               f"got {c.shape[0]}")
    centre, normal, dist = fit_plane(c)
    # orient the normal out of the screen: the corners run counter-clockwise seen from the front
    if float(np.cross(c[1] - c[0], c[3] - c[0]) @ normal) < 0.0:
        normal, dist = -normal, -dist
    e1 = c[1] - c[0]
    if np.linalg.norm(e1) < 1e-3:
        raise CalibrationError("lower-left and lower-right are the same point")
    x = e1 - (e1 @ normal) * normal
    x /= np.linalg.norm(x)
    y = np.cross(normal, x)
    q = np.stack([(c - centre) @ x, (c - centre) @ y], axis=1)      # (4, 2) in the plane
    signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)
    a_vec = signs[:, 0] @ q
    b_vec = signs[:, 1] @ q
    b_rot = np.array([b_vec[1], -b_vec[0]])
    m = np.outer(a_vec, a_vec) + np.outer(b_rot, b_rot)
    w, v = np.linalg.eigh(m)
    u = v[:, np.argmax(w)]
    if u @ a_vec < 0.0:
        u = -u
    up = np.array([-u[1], u[0]])
    half_w, half_h = float(u @ a_vec) / 4.0, float(up @ b_vec) / 4.0
    order_msg = "the corners are not in the order lower-left, lower-right, upper-right, upper-left"
    if half_w <= 0.0 or half_h <= 0.0:
        raise CalibrationError(order_msg)
    ux = u[0] * x + u[1] * y
    uy = up[0] * x + up[1] * y
    fitted = np.array([centre + sx * half_w * ux + sy * half_h * uy for sx, sy in signs])
    residuals = np.linalg.norm(fitted - c, axis=1) * 1000.0
    if residuals.max() > 300.0 * min(half_w, half_h):       # a corner off by more than 30 % of the size
        raise CalibrationError(order_msg)
    angles = corner_angles_deg(c) - 90.0
    return ScreenCalibration(tuple(fitted[0]), tuple(fitted[1]), tuple(fitted[3]), tuple(map(float, c[2])),
                             2.0 * half_w, 2.0 * half_h, dist * 1000.0, angles, residuals)
