"""Reference values, invariances, bad input, laws' building blocks, estimation, fast path."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vservo.control import CameraMount, DiffDrive, saturate
from vservo.servo import (
    IBVS,
    AdaptiveGain,
    DepthFromMotion,
    FastPointIBVS,
    FeatureSet,
    LineFeature,
    MomentFeature,
    PointFeature,
    PoseFeature,
    SingularInteraction,
    StabilityWarning,
    broyden_update,
    continuous_start,
    depth_from_motion,
    depth_from_pose,
    pinv_checked,
    polygon_moments,
    stability_margin,
)
from vservo.vision import Camera, exp_twist, make_T, rot_z, thetau_to_R


def test_point_reference_matrix():
    x, y, Z = 0.1, -0.2, 2.0
    L_ref = np.array(
        [
            [-0.5, 0.0, 0.05, -0.02, -1.01, -0.2],
            [0.0, -0.5, -0.1, 1.04, 0.02, -0.1],
        ]
    )
    np.testing.assert_allclose(PointFeature(x, y, Z).interaction(), L_ref, atol=1e-12)


def test_point_from_pixels():
    cam = Camera(800, 800, 320, 240, 640, 480)
    f = PointFeature.from_pixels([400.0, 200.0], cam, 1.5)
    assert (f.x, f.y, f.Z) == pytest.approx((0.1, -0.05, 1.5), abs=1e-12)


@pytest.mark.parametrize("Z", [0.0, -1.0, float("nan")])
def test_point_bad_depth(Z):
    with pytest.raises(ValueError, match="depth Z must be > 0"):
        PointFeature(0.0, 0.0, Z)


def test_line_bad_plane_and_wrap():
    with pytest.raises(ValueError, match="optical centre"):
        LineFeature(0.1, 0.2, 0.0, 0.0, 1.0, 0.0)
    a = LineFeature(0.1, math.pi - 0.05, 0, 0, 1, -1)
    b = LineFeature(0.1, -math.pi + 0.05, 0, 0, 1, -1)
    assert a.error(b)[1] == pytest.approx(-0.1, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(t1=st.floats(-10, 10), t2=st.floats(-10, 10), r=st.floats(-1, 1))
def test_line_error_in_range_and_zero_on_self(t1, t2, r):
    a, b = LineFeature(r, t1, 0, 0, 1, -2), LineFeature(r, t2, 0, 0, 1, -2)
    e = a.error(b)[1]
    assert -math.pi <= e < math.pi
    np.testing.assert_allclose(a.error(a), 0.0, atol=0)


def test_polygon_moments_against_grid():
    """Polygon moments (Green) vs a fine grid integration of an irregular quadrilateral."""
    poly = np.array([[-0.2, -0.1], [0.25, -0.15], [0.3, 0.2], [-0.1, 0.3]])
    m = polygon_moments(poly)
    n = 1200
    g = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(-0.2 + 0.5 * g, -0.15 + 0.45 * g)
    from matplotlib.path import Path

    inside = Path(poly).contains_points(np.column_stack([X.ravel(), Y.ravel()])).reshape(X.shape)
    dA = (0.5 / n) * (0.45 / n)
    for i, j in [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2), (3, 0), (2, 1)]:
        ref = np.sum(X[inside] ** i * Y[inside] ** j) * dA
        assert m[i, j] == pytest.approx(ref, rel=5e-3, abs=1e-6), (i, j)
    # vertex order does not matter
    np.testing.assert_allclose(polygon_moments(poly[::-1]), m, atol=1e-15)


@settings(max_examples=30, deadline=None)
@given(dx=st.floats(-0.3, 0.3), dy=st.floats(-0.3, 0.3), rot=st.floats(-1.0, 1.0))
def test_moments_follow_shift_and_rotation(dx, dy, rot):
    poly = np.array([[-0.2, -0.1], [0.25, -0.15], [0.3, 0.2], [-0.1, 0.3]])
    comps = ("a", "xg", "yg", "alpha")
    f0 = MomentFeature.from_polygon(poly, (0, 0, 1), comps).value()
    f1 = MomentFeature.from_polygon(poly + [dx, dy], (0, 0, 1), comps).value()
    np.testing.assert_allclose(f1, f0 + [0, dx, dy, 0], atol=1e-12)
    R = rot_z(rot)[:2, :2]
    f2 = MomentFeature.from_polygon(poly @ R.T, (0, 0, 1), comps)
    f0m = MomentFeature.from_polygon(poly, (0, 0, 1), comps)
    assert f2.value()[0] == pytest.approx(f0[0], abs=1e-12)
    assert f2.error(f0m)[3] == pytest.approx(rot, abs=1e-9)  # orientation follows (mod pi)


def test_feature_set_stack_mask_weights():
    s = FeatureSet.from_points([[0.1, 0.2], [0.0, -0.1], [0.3, 0.3]], [1.0, 2.0, 3.0])
    d = FeatureSet.from_points([[0.0, 0.0]] * 3, 1.0)
    assert s.error(d).shape == (6,) and s.interaction().shape == (6, 6)
    np.testing.assert_allclose(s.error(s), 0.0, atol=0)
    sm = s.with_valid([True, False, True])
    np.testing.assert_allclose(sm.error(d), [0.1, 0.2, 0.3, 0.3], atol=1e-15)
    assert sm.interaction().shape == (4, 6)
    sw = s.with_weights([[800.0, 700.0]] * 3)
    np.testing.assert_allclose(sw.error(d)[:2], [80.0, 140.0], atol=1e-12)
    np.testing.assert_allclose(sw.interaction()[1], 700.0 * s.interaction()[1], atol=1e-12)
    both = s + FeatureSet.from_lines([[0.1, 0.2]], [[0, 0, 1, -1]])
    assert len(both) == 4 and both.dim == 8
    with pytest.raises(ValueError, match="desired: expected 3 features"):
        s.error(FeatureSet.from_points([[0, 0]], 1.0))


def test_pinv_rank_check_raises_with_values():
    L = FeatureSet.from_points([[0.1, 0.1], [0.2, 0.2]], 1.0).interaction()  # 4 x 6: rank 4 fine
    np.testing.assert_allclose(L @ pinv_checked(L), np.eye(4), atol=1e-10)
    L3 = FeatureSet.from_points([[0.1, 0.1]] * 4, 1.0).interaction()  # 4 identical points: rank 2
    with pytest.raises(SingularInteraction) as info:
        pinv_checked(L3)
    assert info.value.rank == 2 and info.value.expected_rank == 6 and len(info.value.singular_values) == 6


def test_adaptive_gain_formula():
    g = AdaptiveGain(4.0, 0.4, 30.0)
    assert g(0.0) == pytest.approx(4.0, abs=1e-12)
    assert g(1e6) == pytest.approx(0.4, abs=1e-12)
    x = 0.05
    assert g(x) == pytest.approx(3.6 * math.exp(-30 * x / 3.6) + 0.4, abs=1e-12)
    h = 1e-7
    assert (g(h) - g(0)) / h == pytest.approx(-30.0, rel=1e-5)
    with pytest.raises(ValueError, match="l0 > linf"):
        AdaptiveGain(0.1, 0.4, 1.0)


def test_continuous_start_zero_at_t0_and_vanishes():
    q0 = np.array([0.3, -0.2])
    np.testing.assert_allclose(continuous_start(q0, q0, 0.0, 2.0), 0.0, atol=0)
    np.testing.assert_allclose(continuous_start(q0, q0, 50.0, 2.0), q0, atol=1e-12)
    s = FeatureSet.from_points([[0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1], [0.1, -0.12]], 1.0)
    d = FeatureSet.from_points([[0.12, 0.1], [-0.1, 0.12], [-0.1, -0.1], [0.1, -0.1]], 1.0)
    step = IBVS(gain=0.5, mu=4.0)(s, d, t=0.0)
    np.testing.assert_allclose(step.q_dot, 0.0, atol=1e-15)
    assert np.linalg.norm(step.q_dot_law) > 1e-3


def test_saturation_scales_whole_vector():
    q, k = saturate([2.0, -1.0, 0.5], [1.0, 10.0, 10.0])
    np.testing.assert_allclose(q, [1.0, -0.5, 0.25], atol=1e-15)
    assert k == pytest.approx(0.5)
    rob = DiffDrive(r=0.05, b=0.3, omega_wheel_max=4.0, mount=CameraMount((0.1, 0, 0.3)))
    u, k = rob.saturate([1.0, 2.0])
    wr, wl = rob.wheel_speeds(*u)
    assert max(abs(wr), abs(wl)) == pytest.approx(4.0, abs=1e-12)
    assert u[1] / u[0] == pytest.approx(2.0, abs=1e-12)  # ratio kept
    u2, k2 = rob.saturate([0.01, 0.01])
    np.testing.assert_allclose(u2, [0.01, 0.01], atol=0)
    assert k2 == 1.0


def test_margin_and_warning():
    s = FeatureSet.from_points([[0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1], [0.1, -0.12]], 1.0)
    d = FeatureSet.from_points([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]], 1.0)  # 180 deg
    step = IBVS(L_from="current")(s, d)
    assert step.margin == pytest.approx(1.0, abs=1e-9)  # L+ L = I (K > M)
    with pytest.warns(StabilityWarning, match="stability margin"):
        step = IBVS(L_from="desired")(s, d)
    assert step.margin <= 0
    J = np.eye(2)
    assert stability_margin(J, -np.eye(2)) == pytest.approx(-1.0)


def test_broyden_secant():
    rng = np.random.default_rng(1)
    L = rng.normal(size=(8, 6))
    dq = rng.normal(size=6)
    ds = rng.normal(size=8)
    L2 = broyden_update(L, ds, dq)
    np.testing.assert_allclose(L2 @ dq, ds, atol=1e-12)  # secant condition
    np.testing.assert_allclose(broyden_update(L, ds, np.zeros(6)), L, atol=0)


def test_depth_from_motion_and_pose():
    rng = np.random.default_rng(2)
    P = rng.uniform([-0.3, -0.3, 0.8], [0.3, 0.3, 2.0], size=(5, 3))  # camera frame
    v = np.array([0.05, -0.02, 0.03, 0.02, -0.01, 0.03])
    dt = 1e-3
    cTc1 = exp_twist(v * dt)
    P1 = (P - cTc1[:3, 3]) @ cTc1[:3, :3]
    Z = depth_from_motion(P[:, :2] / P[:, 2:], P1[:, :2] / P1[:, 2:], v, dt)
    np.testing.assert_allclose(Z, 0.5 * (P[:, 2] + P1[:, 2]), rtol=1e-4)
    est = DepthFromMotion(forget=1.0)
    state, Zr = est.update(est.init(5), P[:, :2] / P[:, 2:], P1[:, :2] / P1[:, 2:], v, dt)
    np.testing.assert_allclose(Zr, Z, rtol=1e-12)
    assert np.isnan(depth_from_motion(P[:, :2] / P[:, 2:], P[:, :2] / P[:, 2:], np.zeros(6), dt)).all()
    cTt = make_T(thetau_to_R([0.1, -0.2, 0.3]), [0.1, 0.0, 1.0])
    P_t = rng.normal(size=(4, 3)) * 0.1
    np.testing.assert_allclose(depth_from_pose(cTt, P_t), (P_t @ cTt[:3, :3].T + cTt[:3, 3])[:, 2], atol=1e-14)


@pytest.mark.parametrize("L_from", ["current", "desired", "mean"])
def test_fast_path_equals_ibvs(L_from):
    rng = np.random.default_rng(3)
    xy = rng.uniform(-0.3, 0.3, (4, 2))
    xs = rng.uniform(-0.3, 0.3, (4, 2))
    Z, Zs = rng.uniform(0.5, 2, 4), rng.uniform(0.5, 2, 4)
    fast = FastPointIBVS(4, gain=0.7, L_from=L_from)
    fast.set_desired(xs, Zs)
    v = fast(xy, Z, xs)
    step = IBVS(gain=0.7, L_from=L_from, warn_margin=False)(
        FeatureSet.from_points(xy, Z), FeatureSet.from_points(xs, Zs)
    )
    np.testing.assert_allclose(v, step.q_dot, rtol=1e-9, atol=1e-12)
    with pytest.raises(SingularInteraction):
        FastPointIBVS(4)(np.zeros((4, 2)), np.ones(4), xs)


def test_pose_feature_pbvs_law_is_straight():
    cdTc = make_T(thetau_to_R([0.3, -0.2, 1.0]), [0.2, -0.1, 0.3])
    s, d = FeatureSet((PoseFeature.from_cdTc(cdTc),)), FeatureSet((PoseFeature.desired(),))
    from vservo.servo import PBVS

    step = PBVS(gain=0.5)(s, d)
    # v = -lambda R^T t, w = -lambda theta u  => d(cd t c)/dt = R v = -lambda t (straight)
    np.testing.assert_allclose(cdTc[:3, :3] @ step.q_dot[:3], -0.5 * cdTc[:3, 3], atol=1e-12)
    np.testing.assert_allclose(step.q_dot[3:], -0.5 * np.array([0.3, -0.2, 1.0]), atol=1e-12)
