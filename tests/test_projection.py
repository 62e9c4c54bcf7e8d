"""Off-axis projection: corners to NDC corners, zero disparity on the screen plane, uncrossed
disparity behind it, for random screen orientations and eye positions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vrfighter.rig.projection import (OffAxis, ProjectionError, eye_distance, for_screen, frustum, ndc_to_pixels,
                            off_axis, project, screen_frame, stereo_pair)

NDC_CORNERS = np.array([[-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]])


def kooima_reference(pa, pb, pc, pe, n, f):
    """Kooima's P' = P M^T T written out as rendering.md gives it (rectangular screens)."""
    pa, pb, pc, pe = (np.asarray(v, float) for v in (pa, pb, pc, pe))
    vr = (pb - pa) / np.linalg.norm(pb - pa)
    vu = (pc - pa) / np.linalg.norm(pc - pa)
    vn = np.cross(vr, vu)
    vn /= np.linalg.norm(vn)
    va, vb, vc = pa - pe, pb - pe, pc - pe
    d = -vn @ va
    l, r = (vr @ va) * n / d, (vr @ vb) * n / d
    b, t = (vu @ va) * n / d, (vu @ vc) * n / d
    p = frustum(l, r, b, t, n, f)
    mt = np.eye(4)
    mt[:3, :3] = np.stack([vr, vu, vn])
    tr = np.eye(4)
    tr[:3, 3] = -pe
    return p @ mt @ tr


def random_screen(seed: int, shear_deg: float = 0.0):
    """A screen of random size, orientation and position, and an eye in front of it."""
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=seed).as_matrix()
    width, height = rng.uniform(0.2, 4.0), rng.uniform(0.15, 3.0)
    origin = rng.uniform(-3.0, 3.0, 3)
    right, up, normal = rot[:, 0], rot[:, 1], rot[:, 2]
    shear = math.radians(shear_deg)
    pa = origin
    pb = origin + width * right
    pc = origin + height * (math.cos(shear) * up + math.sin(shear) * right)
    # eye anywhere in front: offset along the plane up to twice the screen size, 0.1..4 m away
    eye = (origin + rng.uniform(-1.0, 2.0) * width * right + rng.uniform(-1.0, 2.0) * height * up
           + rng.uniform(0.1, 4.0) * normal)
    return pa, pb, pc, eye, rot


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_corners_go_to_ndc_corners_any_orientation(seed):
    pa, pb, pc, eye, _ = random_screen(seed)
    pd = pb + pc - pa
    o = off_axis(pa, pb, pc, eye, near=0.01, far=50.0)
    ndc = project(o.view_projection, np.stack([pa, pb, pc, pd]))
    assert np.abs(ndc[:, :2] - NDC_CORNERS).max() < 1e-9


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(-3.0, 3.0))
def test_sheared_screen_corners_still_exact(seed, shear_deg):
    """Measured corners a little off square still fill NDC exactly (affine screen coordinates)."""
    pa, pb, pc, eye, _ = random_screen(seed, shear_deg)
    pd = pb + pc - pa
    o = off_axis(pa, pb, pc, eye, near=0.01, far=50.0)
    ndc = project(o.view_projection, np.stack([pa, pb, pc, pd]))
    assert np.abs(ndc[:, :2] - NDC_CORNERS).max() < 1e-9
    centre = project(o.view_projection, (pb + pc) / 2.0)
    assert np.abs(centre[:2]).max() < 1e-9


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_matches_kooima_reference_for_rectangles(seed):
    pa, pb, pc, eye, _ = random_screen(seed)
    o = off_axis(pa, pb, pc, eye, near=0.05, far=20.0)
    ref = kooima_reference(pa, pb, pc, eye, 0.05, 20.0)
    assert np.allclose(o.view_projection, ref, rtol=1e-9, atol=1e-9)
    l, r, b, t = o.extents
    assert np.allclose(o.projection, frustum(l, r, b, t, 0.05, 20.0), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(-1.0, 2.0), st.floats(-1.0, 2.0))
def test_point_on_screen_plane_has_zero_disparity(seed, u, v):
    pa, pb, pc, eye, rot = random_screen(seed)
    rng = np.random.default_rng(seed + 1)
    ipd = rng.uniform(0.05, 0.075)
    head_right = Rotation.from_rotvec(rng.normal(0, 0.4, 3)).as_matrix() @ rot[:, 0]
    left, right = eye - ipd / 2 * head_right, eye + ipd / 2 * head_right
    if min(eye_distance(pa, pb, pc, left), eye_distance(pa, pb, pc, right)) <= 0.01:
        return
    point = pa + u * (pb - pa) + v * (pc - pa)    # on the plane, inside or outside the screen
    lo, ro = stereo_pair(pa, pb, pc, left, right, near=0.005, far=50.0)
    nl, nr = project(lo.view_projection, point), project(ro.view_projection, point)
    assert np.abs(nl[:2] - nr[:2]).max() < 1e-9
    assert np.allclose(nl[:2], [2 * u - 1, 2 * v - 1], atol=1e-9)


def _screen_disparity_m(lo: OffAxis, ro: OffAxis, point, width, height):
    """Right-eye image minus left-eye image of ``point``, metres along the screen's x and y."""
    nl, nr = project(lo.view_projection, point), project(ro.view_projection, point)
    return (nr[0] - nl[0]) * width / 2.0, (nr[1] - nl[1]) * height / 2.0


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.01, 20.0), st.floats(-80.0, 80.0))
def test_point_behind_screen_has_uncrossed_disparity(seed, depth, eye_axis_deg):
    """Eyes at the same distance from the screen, the right eye to the right: a point behind the
    screen is seen further right by the right eye (uncrossed), by IPD * depth / (depth + distance)."""
    pa, pb, pc, eye, rot = random_screen(seed)
    right_axis, up_axis, normal = rot[:, 0], rot[:, 1], rot[:, 2]
    a = math.radians(eye_axis_deg)
    head_right = math.cos(a) * right_axis + math.sin(a) * up_axis   # in the screen's plane
    ipd = 0.063
    left, right = eye - ipd / 2 * head_right, eye + ipd / 2 * head_right
    rng = np.random.default_rng(seed + 2)
    on_plane = pa + rng.uniform(0, 1) * (pb - pa) + rng.uniform(0, 1) * (pc - pa)
    point = on_plane - depth * normal
    lo, ro = stereo_pair(pa, pb, pc, left, right, near=0.01, far=100.0)
    dx, dy = _screen_disparity_m(lo, ro, point, np.linalg.norm(pb - pa), np.linalg.norm(pc - pa))
    d = eye_distance(pa, pb, pc, eye)
    expected = ipd * depth / (depth + d)
    assert dx * math.cos(a) + dy * math.sin(a) > 0.0          # uncrossed
    assert math.hypot(dx, dy) == pytest.approx(expected, rel=1e-7)
    # and a point between the eyes and the screen has crossed disparity
    front = on_plane + 0.5 * d * normal
    dx, dy = _screen_disparity_m(lo, ro, front, np.linalg.norm(pb - pa), np.linalg.norm(pc - pa))
    assert dx * math.cos(a) + dy * math.sin(a) < 0.0


def test_on_axis_eye_gives_symmetric_frustum():
    o = off_axis((-1.5, 0, 0), (1.5, 0, 0), (-1.5, 2.25, 0), (0.0, 1.125, 1.5), near=0.1, far=10.0)
    l, r, b, t = o.extents
    assert l == pytest.approx(-r) and b == pytest.approx(-t)
    assert o.projection[0, 2] == pytest.approx(0.0, abs=1e-15)
    assert o.projection[1, 2] == pytest.approx(0.0, abs=1e-15)
    assert o.projection[0, 0] == pytest.approx(2 * 1.5 / 3.0)     # 2d / width
    assert o.distance_m == pytest.approx(1.5)


def test_depth_maps_near_and_far_planes_to_minus_one_and_one():
    eye = np.array([0.2, 1.5, 1.2])
    o = off_axis((-1.5, 0, 0), (1.5, 0, 0), (-1.5, 2.25, 0), eye, near=0.1, far=10.0)
    ndc = project(o.view_projection, [eye + [0.01, 0.02, -0.1], eye + [0.3, -0.4, -10.0]])
    assert ndc[0, 2] == pytest.approx(-1.0, abs=1e-12)
    assert ndc[1, 2] == pytest.approx(1.0, abs=1e-12)


def test_view_is_rigid_and_looks_into_the_screen():
    pa, pb, pc, eye, rot = random_screen(7)
    o = off_axis(pa, pb, pc, eye)
    r = o.view[:3, :3]
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert np.allclose(o.view @ np.append(eye, 1.0), [0, 0, 0, 1], atol=1e-12)
    # the screen centre is straight ahead-ish: negative view z
    centre = (pb + pc) / 2.0
    assert (o.view @ np.append(centre, 1.0))[2] < 0.0
    assert np.allclose(o.view[2, :3], rot[:, 2])


def test_cave_floor_and_side_walls():
    """A 3 m cube: front (z=-1.5), left (x=-1.5), right (x=+1.5), floor (y=0), all seen from inside."""
    eye = np.array([0.3, 1.6, 0.2])
    screens = {
        "front": ((-1.5, 0, -1.5), (1.5, 0, -1.5), (-1.5, 3, -1.5)),
        "left": ((-1.5, 0, 1.5), (-1.5, 0, -1.5), (-1.5, 3, 1.5)),
        "right": ((1.5, 0, -1.5), (1.5, 0, 1.5), (1.5, 3, -1.5)),
        "floor": ((-1.5, 0, 1.5), (1.5, 0, 1.5), (-1.5, 0, -1.5)),
    }
    for name, (pa, pb, pc) in screens.items():
        pa, pb, pc = map(np.array, (pa, pb, pc))
        o = off_axis(pa, pb, pc, eye)
        ndc = project(o.view_projection, np.stack([pa, pb, pc, pb + pc - pa]))
        assert np.abs(ndc[:, :2] - NDC_CORNERS).max() < 1e-9, name
        assert o.distance_m > 0
    floor = screen_frame(*screens["floor"])
    assert np.allclose(floor.normal, [0, 1, 0])


def test_eye_behind_or_on_the_screen_is_an_error():
    corners = ((-1.5, 0, 0), (1.5, 0, 0), (-1.5, 2.25, 0))
    with pytest.raises(ProjectionError, match="behind"):
        off_axis(*corners, (0, 1, -0.5))
    with pytest.raises(ProjectionError, match="on"):
        off_axis(*corners, (0, 1, 0.0))
    assert eye_distance(*corners, (0, 1, -0.5)) == pytest.approx(-0.5)


def test_degenerate_inputs_are_errors():
    with pytest.raises(ProjectionError, match="zero length"):
        off_axis((0, 0, 0), (0, 0, 0), (0, 1, 0), (0, 0, 1))
    with pytest.raises(ProjectionError, match="collinear"):
        off_axis((0, 0, 0), (1, 0, 0), (2, 0, 0), (0, 0, 1))
    with pytest.raises(ProjectionError, match="finite"):
        off_axis((0, 0, 0), (1, 0, 0), (0, 1, 0), (0, float("nan"), 1))
    with pytest.raises(ProjectionError, match="near"):
        off_axis((0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), near=1.0, far=0.5)


def test_for_screen_takes_corner_attributes_and_pixels():
    class S:
        lower_left, lower_right, upper_left = (-0.17, 0.0, 0.0), (0.17, 0.0, 0.0), (-0.17, 0.19, 0.0)

    o = for_screen(S, (0.0, 0.095, 0.6))
    px = ndc_to_pixels(project(o.view_projection, [S.lower_left, (0.17, 0.19, 0.0)]), 1920, 1080)
    assert np.allclose(px, [[0, 0], [1920, 1080]])


def test_points_behind_the_eye_are_nan():
    o = off_axis((-1, 0, 0), (1, 0, 0), (-1, 1, 0), (0, 0.5, 1.0))
    ndc = project(o.view_projection, [[0, 0.5, 2.0], [0, 0.5, 0.5]])
    assert np.isnan(ndc[0]).all() and np.isfinite(ndc[1]).all()
