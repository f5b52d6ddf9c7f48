"""The new features' interaction matrices against central finite differences of the projection.

Free camera: the camera moves by ``wTc @ exp_twist(±eps e_i)`` and each feature is recomputed
from the projected 3D scene. Unicycle (with and without a pan joint): the robot moves by
``robot.step(q, ±eps u_i)`` and the column is compared with ``L @ cJq``. Tolerance as in
test_interaction_fd.py: ``max|L - L_fd| / max(1, max|L_fd|) <= 1e-6``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tests.servo._fd import EPS, assert_rel, fd_jacobian, to_cam
from vservo.control import CameraMount, DiffDrive
from vservo.servo import (
    DepthFeature,
    EllipseFeature,
    LuminanceFeature,
    Point3DFeature,
    PolarPointFeature,
    SegmentFeature,
    VanishingPointFeature,
    camera_jacobian,
    circle_conic,
    ellipse_from_conic,
    plane_inverse_depth,
    polygon_moments,
    vanishing_point_of_lines,
)
from vservo.vision import inv_T, make_T, thetau_to_R, wrap_angle

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])


small = st.floats(-0.3, 0.3)


@st.composite
def camera_over_plane(draw):
    """wTc looking at the world plane z = 0 from 0.5..3 m, moderately tilted, any roll."""
    t = [draw(small), draw(small), draw(st.floats(0.5, 3.0))]
    tu = [draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5)), draw(st.floats(-3.0, 3.0))]
    return inv_T(make_T(thetau_to_R(tu), t))


# --------------------------------------------------------------------------- builders
# each: (name, feature_of(wTc) -> Feature, angle rows); the scene is fixed per example
def ellipse_builder(C_w, R):
    n_w = np.array([0.0, 0.0, 1.0])

    def f(T):
        return EllipseFeature.from_circle(to_cam(T, C_w)[0], inv_T(T)[:3, :3] @ n_w, R)

    return f, ()


def segment_builder(P_w, normalized):
    def f(T):
        P = to_cam(T, P_w)
        return SegmentFeature.from_camera_points(P[0], P[1], normalized)

    return f, (3,)


def polar_builder(P_w):
    return (lambda T: PolarPointFeature.from_camera_point(to_cam(T, P_w)[0])), (1,)


def vanishing_builder(u_w):
    return (lambda T: VanishingPointFeature.from_direction(inv_T(T)[:3, :3] @ u_w)), ()


def point3d_builder(P_w):
    return (lambda T: Point3DFeature.from_camera_point(to_cam(T, P_w)[0])), ()


def depth_builder(P_w, Z_star):
    return (lambda T: DepthFeature.from_camera_point(to_cam(T, P_w)[0], Z_star)), ()


KINDS = ["ellipse", "segment", "segment_normalized", "polar", "vanishing", "point3d", "depth"]


def make(kind, draw_pts):
    """A builder for ``kind`` from two world points on z = 0 and a radius (drawn)."""
    P1, P2, R = draw_pts
    if kind == "ellipse":
        return ellipse_builder(P1, R)
    if kind in ("segment", "segment_normalized"):
        return segment_builder(np.array([P1, P2]), kind == "segment_normalized")
    if kind == "polar":
        return polar_builder(P1)
    if kind == "vanishing":
        return vanishing_builder((P2 - P1) + np.array([0.0, 0.0, 0.4]))  # any direction, not in the plane
    if kind == "point3d":
        return point3d_builder(P1)
    return depth_builder(P1, 0.8)


pts = st.tuples(
    st.tuples(small, small, st.just(0.0)).map(np.array),
    st.tuples(small, small, st.floats(-0.2, 0.2)).map(np.array),
    st.floats(0.02, 0.2),
)


def valid(kind, fun, T):
    try:
        f = fun(T)
    except ValueError:
        return None
    if kind == "polar" and f.rho < 0.02:
        return None
    if kind == "segment_normalized" and f.value()[2] > 50:  # a segment of < 1/50 in the image
        return None
    return f


@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(wTc=camera_over_plane(), P=pts)
def test_free_camera_interaction_matches_finite_differences(kind, wTc, P):
    P1, P2, R = P
    assume(np.all(to_cam(wTc, np.array([P1, P2]))[:, 2] > 0.3))
    if kind in ("segment", "segment_normalized"):
        assume(np.linalg.norm(P2[:2] - P1[:2]) > 0.05)
    fun, rows = make(kind, P)
    f = valid(kind, fun, wTc)
    assume(f is not None)
    if kind == "ellipse":  # the whole circle in front, well away from the optical centre's plane
        n_c = inv_T(wTc)[:3, :3] @ np.array([0.0, 0.0, 1.0])
        C_c = to_cam(wTc, P1)[0]
        assume(abs(n_c @ C_c) > 0.3 and C_c[2] > R + 0.3)
    L_fd = fd_jacobian(lambda T: fun(T).value(), wTc, rows)
    assert_rel(f.interaction(), L_fd)


@st.composite
def robot_and_state(draw):
    pan = draw(st.one_of(st.none(), st.floats(-1.0, 1.0)))
    mount = CameraMount((draw(st.floats(-0.2, 0.3)), draw(st.floats(-0.1, 0.1)), 0.3), draw(st.floats(-0.3, 0.3)))
    robot = DiffDrive(r=0.05, b=0.3, omega_wheel_max=np.inf, mount=mount, pan_joint=pan is not None)
    q = np.array([draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.4, 0.4))])
    return robot, np.append(q, [pan]) if pan is not None else q


@pytest.mark.parametrize("kind", KINDS)
@SETTINGS
@given(rq=robot_and_state(), P=pts)
def test_unicycle_interaction_matches_finite_differences(kind, rq, P):
    """``L cJq`` against the features' change under the robot's own motion (wheels, pan)."""
    robot, q = rq
    # the target sits on a wall 2 m ahead (world x = 2.5), its plane facing the robot
    wTt = make_T(np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]), [2.5, 0.0, 0.3])

    def in_world(p):
        return wTt[:3, :3] @ p + wTt[:3, 3]

    P_w = (in_world(P[0]), in_world(P[1]), P[2])
    fun_t, rows = make(kind, P)  # the builders use the target plane z = 0 ...

    def fun(T):  # ... so express the camera in the target frame
        return fun_t(inv_T(wTt) @ T)

    wTc = robot.camera_pose(q)
    assume(np.all(to_cam(wTc, np.array(P_w[:2]))[:, 2] > 0.3))
    if kind in ("segment", "segment_normalized"):
        assume(np.linalg.norm(P[1][:2] - P[0][:2]) > 0.05)
    f = valid(kind, fun, wTc)
    assume(f is not None)
    J = camera_jacobian(robot, q)
    cols = []
    for i in range(robot.dof):
        u = np.zeros(robot.dof)
        u[i] = 1.0
        d = (
            fun(robot.camera_pose(robot.step(q, u, EPS))).value()
            - fun(robot.camera_pose(robot.step(q, -u, EPS))).value()
        )
        for r in rows:
            d[r] = wrap_angle(d[r])
        cols.append(d / (2 * EPS))
    assert_rel(f.interaction() @ J, np.array(cols).T)


# --------------------------------------------------------------------------- luminance
def _texture(X, Y):
    """A smooth analytic texture on the plane z = 0 (grey levels)."""
    return 128 + 60 * np.sin(9 * X + 2 * Y) * np.cos(7 * Y - 3 * X) + 30 * np.cos(13 * X * Y + 4 * X)


def _image_at(T, xy):
    """Exact intensity seen at normalized image points ``xy`` (K, 2) from camera pose ``T``."""
    d_c = np.column_stack([xy, np.ones(len(xy))])
    d_w = d_c @ T[:3, :3].T
    t = -T[2, 3] / d_w[:, 2]
    P = T[:3, 3] + t[:, None] * d_w
    return _texture(P[:, 0], P[:, 1])


@settings(max_examples=20, deadline=None)
@given(wTc=camera_over_plane())
def test_luminance_interaction_matches_finite_differences(wTc):
    """L_I = -(I_x L_x + I_y L_y) against the change of I at fixed pixels under camera motion."""
    g = np.linspace(-0.2, 0.2, 5)
    xy = np.array([(a, b) for a in g for b in g])
    T = wTc
    d_w = np.column_stack([xy, np.ones(len(xy))]) @ T[:3, :3].T
    assume(np.all(-T[2, 3] / d_w[:, 2] > 0.3))
    h = 1e-6
    Ix = (_image_at(T, xy + [h, 0]) - _image_at(T, xy - [h, 0])) / (2 * h)
    Iy = (_image_at(T, xy + [0, h]) - _image_at(T, xy - [0, h])) / (2 * h)
    Z = (-T[2, 3] / d_w[:, 2]) * 1.0  # depth along the optical axis = t (ray direction has z = 1)
    f = LuminanceFeature(_image_at(T, xy), Ix, Iy, xy[:, 0], xy[:, 1], Z)
    L_fd = fd_jacobian(lambda M: _image_at(M, xy), T)
    err = np.max(np.abs(f.interaction() - L_fd)) / max(1.0, np.max(np.abs(L_fd)))
    assert err <= 1e-5, err  # nested differences: the gradient itself is a difference (1e-6 step)


# --------------------------------------------------------------------------- helpers
def test_ellipse_from_conic_matches_polygon_moments_of_the_projected_circle():
    """The exact conic moments against the Green's-theorem moments of a fine projected polygon."""
    wTc = inv_T(make_T(thetau_to_R([0.3, -0.2, 0.8]), [0.05, -0.03, 1.1]))
    C_w, R = np.array([0.04, -0.02, 0.0]), 0.12
    a = np.linspace(0, 2 * math.pi, 20000, endpoint=False)
    Pc = to_cam(wTc, C_w + R * np.column_stack([np.cos(a), np.sin(a), 0 * a]))
    m = polygon_moments(Pc[:, :2] / Pc[:, 2:])
    f = EllipseFeature.from_circle(to_cam(wTc, C_w)[0], inv_T(wTc)[:3, :3] @ [0, 0, 1.0], R)
    g = EllipseFeature.from_moments(m, (0.0, 0.0, 1.0))
    np.testing.assert_allclose(g.value(), f.value(), rtol=1e-6, atol=1e-9)
    Q = circle_conic(to_cam(wTc, C_w)[0], inv_T(wTc)[:3, :3] @ [0, 0, 1.0], R)
    xy = Pc[::500, :2] / Pc[::500, 2:]
    res = np.einsum("ij,jk,ik->i", np.column_stack([xy, np.ones(len(xy))]), Q, np.column_stack([xy, np.ones(len(xy))]))
    assert np.max(np.abs(res)) < 1e-9 * np.max(np.abs(Q))
    assert ellipse_from_conic(Q) == pytest.approx(tuple(f.value()), abs=1e-12)
    n = inv_T(wTc)[:3, :3] @ [0, 0, 1.0]
    assert pytest.approx(plane_inverse_depth(np.append(n, -float(n @ to_cam(wTc, C_w)[0]))), abs=1e-12) == (
        f.A,
        f.B,
        f.C,
    )


def test_vanishing_point_is_the_image_lines_intersection_and_ignores_translation():
    u_c = np.array([0.3, -0.1, 1.0])
    P0, P1 = np.array([0.2, 0.1, 1.0]), np.array([-0.3, 0.05, 2.0])

    def image_line(P):
        a, b = P / P[2], (P + u_c) / (P + u_c)[2]
        n = np.cross(np.append(a[:2], 1), np.append(b[:2], 1))
        h = math.hypot(n[0], n[1])
        return -n[2] / h, math.atan2(n[1], n[0])

    x, y = vanishing_point_of_lines(image_line(P0), image_line(P1))
    assert (x, y) == pytest.approx((0.3, -0.1), abs=1e-12)
    L = VanishingPointFeature(x, y).interaction()
    assert np.all(L[:, :3] == 0.0)
    with pytest.raises(ValueError, match="parallel"):
        vanishing_point_of_lines((0.1, 0.2), (0.5, 0.2))


def test_bad_values_are_refused():
    with pytest.raises(ValueError, match="rho"):
        PolarPointFeature(0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="zero length"):
        SegmentFeature(0.1, 0.1, 1.0, 0.1, 0.1, 2.0)
    with pytest.raises(ValueError, match="positive definite"):
        EllipseFeature(0.0, 0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="Z_star"):
        DepthFeature(0.0, 0.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="depths"):
        LuminanceFeature([1.0], [0.0], [0.0], [0.0], [0.0], [-1.0])


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(rq=robot_and_state())
def test_luminance_through_the_unicycle_matches_finite_differences(rq):
    """``L_I cJq`` against the change of I at fixed pixels under the robot's own motion."""
    robot, q = rq
    # the textured plane z_t = 0 on a wall 2 m ahead, facing the robot
    wTt = make_T(np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]), [2.5, 0.0, 0.3])
    g = np.linspace(-0.2, 0.2, 4)
    xy = np.array([(a, b) for a in g for b in g])

    def image(wTc):
        return _image_at(inv_T(wTt) @ wTc, xy)

    T = inv_T(wTt) @ robot.camera_pose(q)
    d_w = np.column_stack([xy, np.ones(len(xy))]) @ T[:3, :3].T
    Z = -T[2, 3] / d_w[:, 2]
    assume(np.all(Z > 0.3))
    h = 1e-6
    Ix = (_image_at(T, xy + [h, 0]) - _image_at(T, xy - [h, 0])) / (2 * h)
    Iy = (_image_at(T, xy + [0, h]) - _image_at(T, xy - [0, h])) / (2 * h)
    f = LuminanceFeature(_image_at(T, xy), Ix, Iy, xy[:, 0], xy[:, 1], Z)
    cols = []
    for i in range(robot.dof):
        u = np.zeros(robot.dof)
        u[i] = 1.0
        d = image(robot.camera_pose(robot.step(q, u, EPS))) - image(robot.camera_pose(robot.step(q, -u, EPS)))
        cols.append(d / (2 * EPS))
    L_fd = np.array(cols).T
    L = f.interaction() @ camera_jacobian(robot, q)
    assert np.max(np.abs(L - L_fd)) / max(1.0, np.max(np.abs(L_fd))) <= 1e-5
