"""Every interaction matrix against central finite differences of the real projection.

The camera moves by ``wTc @ exp_twist(±eps e_i)`` (a body twist, as in the laws); the features
are recomputed from the projected 3D scene; ``(s+ - s-) / (2 eps)`` is column i of L.
Relative error: ``max|L - L_fd| / max(1, max|L_fd|) <= 1e-6`` over random valid configurations.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tests.servo._fd import EPS, assert_rel, fd_jacobian, to_cam
from vservo.control import CameraMount, DiffDrive, mount_pose
from vservo.servo import (
    MOMENT_COMPONENTS,
    Hybrid25DFeature,
    LineFeature,
    MomentFeature,
    PointFeature,
    PoseFeature,
    camera_jacobian,
    plane_inverse_depth,
)
from vservo.vision import inv_T, line_from_points, log_T, make_T, thetau_to_R

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])


small = st.floats(-0.4, 0.4)
angle = st.floats(-0.5, 0.5)


@st.composite
def camera_over_plane(draw):
    """A camera (wTc) looking at the world plane z = 0 from 0.5..3 m, moderately tilted."""
    t = [draw(small), draw(small), draw(st.floats(0.5, 3.0))]
    tu = [draw(angle), draw(angle), draw(st.floats(-3.0, 3.0))]
    cTw = make_T(thetau_to_R(tu), t)
    return inv_T(cTw)


@st.composite
def polygon(draw, n=4):
    """A convex polygon (n, 3) in the world plane z = 0, irregular (orientation defined)."""
    angs = sorted(draw(st.lists(st.floats(0, 2 * math.pi), min_size=n, max_size=n, unique=True)))
    assume(min(np.diff(angs + [angs[0] + 2 * math.pi])) > 0.3)
    radii = draw(st.lists(st.floats(0.05, 0.3), min_size=n, max_size=n))
    c = [draw(st.floats(-0.2, 0.2)), draw(st.floats(-0.2, 0.2))]
    return np.array([[c[0] + r * math.cos(a), c[1] + r * math.sin(a), 0.0] for a, r in zip(angs, radii)])


def in_front(P_c, zmin=0.2):
    return bool(np.all(P_c[:, 2] > zmin))


# ---------------------------------------------------------------------------- point
@SETTINGS
@given(wTc=camera_over_plane(), P=st.lists(st.tuples(small, small, st.floats(-0.5, 0.5)), min_size=1, max_size=4))
def test_point_interaction_matches_finite_differences(wTc, P):
    P_w = np.array(P)
    P_c = to_cam(wTc, P_w)
    assume(in_front(P_c))
    for k in range(len(P_w)):
        f = PointFeature.from_camera_point(P_c[k])
        L_fd = fd_jacobian(lambda T, k=k: PointFeature.from_camera_point(to_cam(T, P_w[k : k + 1])[0]).value(), wTc)
        assert_rel(f.interaction(), L_fd)


# ---------------------------------------------------------------------------- line
@SETTINGS
@given(wTc=camera_over_plane(), poly=polygon())
def test_line_interaction_matches_finite_differences(wTc, poly):
    P_c = to_cam(wTc, poly)
    assume(in_front(P_c))
    cTw = inv_T(wTc)

    def feature(T):
        Pc = to_cam(T, poly[:2])
        cT = inv_T(T)
        n = cT[:3, :3] @ np.array([0.0, 0.0, 1.0])
        d = float(n @ cT[:3, 3])  # plane z_w = 0: n . P_c = d
        return LineFeature.from_points_on_plane(Pc[0], Pc[1], [*n, -d])

    f = feature(wTc)
    assume(abs(f.D) > 0.1)
    assume(abs(cTw[2, 3]) > 0.1)
    L_fd = fd_jacobian(lambda T: feature(T).value(), wTc, angle_rows=(1,))
    assert_rel(f.interaction(), L_fd)


# ---------------------------------------------------------------------------- moments
def _polygon_feature(T, poly, comps, a_star, Z_star):
    P = to_cam(T, poly)
    xy = P[:, :2] / P[:, 2:]
    cT = inv_T(T)
    n = cT[:3, :3] @ np.array([0.0, 0.0, 1.0])
    d = float(n @ cT[:3, 3])
    return MomentFeature.from_polygon(xy, plane_inverse_depth(np.append(n, -d)), comps, a_star, Z_star)


def _point_set_feature(T, poly, comps, a_star, Z_star):
    P = to_cam(T, poly)
    return MomentFeature.from_points(P[:, :2] / P[:, 2:], P[:, 2], comps, a_star, Z_star)


def _alpha_defined(f):
    m = f.m
    a = m[0, 0]
    xg, yg = m[1, 0] / a, m[0, 1] / a
    u = (m[2, 0] - a * xg * xg) - (m[0, 2] - a * yg * yg)
    w = 2 * (m[1, 1] - a * xg * yg)
    return math.hypot(u, w) > 1e-3 * (m[2, 0] + m[0, 2])


@pytest.mark.parametrize("builder", [_polygon_feature, _point_set_feature], ids=["polygon", "point_set"])
@pytest.mark.parametrize("component", MOMENT_COMPONENTS)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(wTc=camera_over_plane(), poly=polygon(), a_star=st.floats(0.01, 0.5), Z_star=st.floats(0.3, 2.0))
def test_moment_interaction_matches_finite_differences(builder, component, wTc, poly, a_star, Z_star):
    assume(in_front(to_cam(wTc, poly)))
    comps = (component,)
    f = builder(wTc, poly, comps, a_star, Z_star)
    if component == "alpha":
        assume(_alpha_defined(f))
    rows = (0,) if component == "alpha" else ()
    L_fd = fd_jacobian(lambda T: builder(T, poly, comps, a_star, Z_star).value(), wTc, angle_rows=rows)
    assert_rel(f.interaction(), L_fd)


# ---------------------------------------------------------------------------- PBVS
@SETTINGS
@given(wTc=camera_over_plane(), wTcd=camera_over_plane())
def test_pose_feature_cdTc_interaction(wTc, wTcd):
    cdTw = inv_T(wTcd)
    f = PoseFeature.from_cdTc(cdTw @ wTc)
    assume(np.linalg.norm(f.tu) < 3.0)  # theta u is singular at pi
    L_fd = fd_jacobian(lambda T: PoseFeature.from_cdTc(cdTw @ T).value(), wTc)
    assert_rel(f.interaction(), L_fd)


@SETTINGS
@given(wTc=camera_over_plane(), wTcd=camera_over_plane())
def test_pose_feature_cTt_interaction(wTc, wTcd):
    cdTt = inv_T(wTcd)  # target = world
    f = PoseFeature.from_cTt(inv_T(wTc), cdTt)
    assume(np.linalg.norm(f.tu) < 3.0)
    L_fd = fd_jacobian(lambda T: PoseFeature.from_cTt(inv_T(T), cdTt).value(), wTc)
    assert_rel(f.interaction(), L_fd)


# ---------------------------------------------------------------------------- 2.5D
@SETTINGS
@given(wTc=camera_over_plane(), wTcd=camera_over_plane(), P=st.tuples(small, small, st.just(0.0)))
def test_hybrid25d_interaction(wTc, wTcd, P):
    P_w = np.array([P])
    cdTw = inv_T(wTcd)
    Zs = float(to_cam(wTcd, P_w)[0, 2])
    assume(Zs > 0.2 and to_cam(wTc, P_w)[0, 2] > 0.2)

    def feature(T):
        Pc = to_cam(T, P_w)[0]
        cdRc = cdTw[:3, :3] @ T[:3, :3]
        return Hybrid25DFeature.from_homography(Pc[0] / Pc[2], Pc[1] / Pc[2], cdRc, Pc[2] / Zs, Pc[2])

    f = feature(wTc)
    assume(np.linalg.norm(f.tu) < 3.0)
    L_fd = fd_jacobian(lambda T: feature(T).value(), wTc)
    assert_rel(f.interaction(), L_fd)


# ---------------------------------------------------------------------------- robot Jacobian
@SETTINGS
@given(
    offset=st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(0.0, 1.0)),
    tilt=st.floats(-0.8, 0.8),
    yaw=st.floats(-1.0, 1.0),
    q=st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-3, 3)),
    pan=st.one_of(st.none(), st.floats(-1.5, 1.5)),
)
def test_unicycle_jacobian_matches_mounted_camera_kinematics(offset, tilt, yaw, q, pan):
    robot = DiffDrive(
        r=0.05, b=0.3, omega_wheel_max=np.inf, mount=CameraMount(offset, tilt, yaw), pan_joint=pan is not None
    )
    q = np.array(list(q) + ([pan] if pan is not None else []))
    J = camera_jacobian(robot, q)
    assert J.shape == (6, robot.dof)
    T0 = robot.camera_pose(q)
    cols = []
    for i in range(robot.dof):
        u = np.zeros(robot.dof)
        u[i] = 1.0
        Tp = robot.camera_pose(robot.step(q, u, EPS))
        Tm = robot.camera_pose(robot.step(q, -u, EPS))
        cols.append((log_T(inv_T(T0) @ Tp) - log_T(inv_T(T0) @ Tm)) / (2 * EPS))
    assert_rel(J, np.array(cols).T)


def test_forward_camera_axes():
    """No tilt: camera z = robot x, camera x = -robot y, camera y = -robot z."""
    R = mount_pose()[:3, :3]
    np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-15)
    # tilted down by 0.3 rad: the optical axis points below the horizon
    assert mount_pose(tilt=0.3)[2, 2] == pytest.approx(-math.sin(0.3), abs=1e-12)
    # panned left by pi/2: the optical axis is robot y
    np.testing.assert_allclose(mount_pose(pan=math.pi / 2)[:3, 2], [0, 1, 0], atol=1e-15)


def test_camera_jacobian_is_cVr_rJq():
    """Without a pan joint, cJq is the mount's twist transform applied to rJq (the one rule)."""
    from vservo.vision import twist_transform

    robot = DiffDrive(mount=CameraMount((0.1, 0.05, 0.3), 0.2, 0.1))
    np.testing.assert_allclose(
        camera_jacobian(robot), twist_transform(inv_T(robot.mount.rTc)) @ robot.rJq(), atol=1e-15
    )


def test_fd_check_can_fail():
    """A matrix with one flipped sign is caught by the same check (guards the harness)."""
    P_w = np.array([[0.1, -0.05, 0.0]])
    wTc = inv_T(make_T(thetau_to_R([0.1, 0.2, 0.3]), [0.05, 0.02, 1.2]))
    P_c = to_cam(wTc, P_w)[0]
    L = PointFeature.from_camera_point(P_c).interaction()
    L_bad = L.copy()
    L_bad[0, 4] *= -1
    L_fd = fd_jacobian(lambda T: PointFeature.from_camera_point(to_cam(T, P_w)[0]).value(), wTc)
    assert_rel(L, L_fd)
    with pytest.raises(AssertionError):
        assert_rel(L_bad, L_fd)
    rho, theta = line_from_points([0.1, 0.2], [0.3 / 1.5, -0.1 / 1.5])
    assert math.isfinite(rho[0]) and -math.pi <= theta[0] < math.pi
