"""Secondary tasks: projectors, the main task left untouched, joint limits, visibility on the pan robot."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vservo.control import CameraMount, DiffDrive
from vservo.servo import (
    PAN_DEMO_TARGET,
    RedundantLaw,
    camera_jacobian,
    joint_limit_task,
    large_projection_operator,
    null_space_projector,
    pan_command,
    point_interaction,
    prioritized,
    simulate_pan_visibility,
    switching_weight,
    visibility_task,
    wheel_speed_task,
)
from vservo.vision import exp_twist, inv_T, make_T, thetau_to_R

finite = st.floats(-3, 3, allow_nan=False)


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(J=arrays(float, (3, 5), elements=finite), e=arrays(float, 3, elements=finite))
def test_projector_properties(J, e):
    sv = np.linalg.svd(J, compute_uv=False)
    # a clear numerical rank (the projector of a matrix at its rank threshold is ill-defined)
    assume(sv[0] > 1e-6 and np.all((sv > 1e-4 * sv[0]) | (sv < 1e-12 * sv[0])))
    P = null_space_projector(J)
    np.testing.assert_allclose(J @ P, 0.0, atol=1e-9 * max(1.0, np.abs(J).max()))
    np.testing.assert_allclose(P @ P, P, atol=1e-9)
    a = J.T @ e
    if a @ a < 1e-6:
        return
    Pn = large_projection_operator(J, e)
    np.testing.assert_allclose(Pn, Pn.T, atol=1e-12)
    np.testing.assert_allclose(Pn @ Pn, Pn, atol=1e-9)
    assert np.linalg.matrix_rank(Pn, tol=1e-9) == 4
    np.testing.assert_allclose(e @ J @ Pn, 0.0, atol=1e-9 * max(1.0, np.abs(a).max()))


def test_classical_projector_is_zero_for_a_full_rank_task_and_the_large_one_is_not():
    J = np.random.default_rng(0).normal(size=(8, 3))
    e = np.random.default_rng(1).normal(size=8)
    assert np.abs(null_space_projector(J)).max() < 1e-12
    assert np.linalg.matrix_rank(large_projection_operator(J, e)) == 2


def test_switching_weight():
    assert switching_weight(0.0, 1e-3, 1e-2) == 0.0 and switching_weight(1.0, 1e-3, 1e-2) == 1.0
    assert 0.0 < switching_weight(5e-3, 1e-3, 1e-2) < 1.0
    with pytest.raises(ValueError, match="e1 > e0"):
        switching_weight(0.1, 0.2, 0.1)


# --------------------------------------------------------------------------- free camera, classical
P_W = np.array([[-0.1, -0.1, 0.0], [0.1, 0.1, 0.0]])  # two points: a 4 x 6 task, null space of dimension 2


def _two_points(wTc):
    cTw = inv_T(wTc)
    P = P_W @ cTw[:3, :3].T + cTw[:3, 3]
    xy = P[:, :2] / P[:, 2:]
    return xy.reshape(-1), point_interaction(xy[:, 0], xy[:, 1], P[:, 2])


def _run_free(g, projector="classical", dt=0.01, steps=400):
    wTc = inv_T(make_T(thetau_to_R([0.1, -0.1, 0.3]), [0.05, -0.04, 1.0]))
    goal = inv_T(make_T(np.eye(3), [0.0, 0.0, 0.8]))
    s_star, _ = _two_points(goal)
    law = RedundantLaw(gain=1.0, projector=projector, e0=1e-4, e1=1e-3)
    es, rates = [], []
    for _ in range(steps):
        s, L = _two_points(wTc)
        e = s - s_star
        step = law(L, e, g)
        rates.append(L @ step.q_dot)
        es.append(e)
        wTc = wTc @ exp_twist(step.q_dot * dt)
    return np.array(es), np.array(rates)


def test_classical_secondary_task_leaves_the_main_task_rate_unchanged():
    """Per step ė = J q̇ is the same to 1e-12 with and without a large secondary motion; in
    closed loop the error trajectories differ only by the integration's higher-order terms,
    which shrink with dt (measured max difference 1.7e-4 at dt = 0.01 s, 6.6e-6 at 0.001 s, for a
    start error of 0.126)."""
    g = np.array([0.3, -0.2, 0.1, 0.5, 0.4, -0.6])
    e0, r0 = _run_free(None, steps=800)
    e1, r1 = _run_free(g, steps=800)
    np.testing.assert_allclose(r1[0], r0[0], atol=1e-12)  # same state: the same rate, to rounding
    assert np.linalg.norm(e1[-1]) < 5e-4 and np.linalg.norm(e0[-1]) < 1e-4
    assert np.max(np.abs(e1 - e0)) < 5e-4
    f0, _ = _run_free(None, dt=0.001, steps=800)
    f1, _ = _run_free(g, dt=0.001, steps=800)
    assert np.max(np.abs(f1 - f0)) < 2e-5


# --------------------------------------------------------------------------- pan robot, large projection
def _pan_task(q, robot):
    wTc = robot.camera_pose(q)
    P = (PAN_DEMO_TARGET - wTc[:3, 3]) @ wTc[:3, :3]
    xy = P[:, :2] / P[:, 2:]
    return xy.reshape(-1), point_interaction(xy[:, 0], xy[:, 1], P[:, 2]) @ camera_jacobian(robot, q)


def test_large_projection_gives_freedom_where_the_classical_has_none_and_keeps_the_norm_rate():
    """IBVS on 4 points with (v, ω, pan): J is 8 x 3, full rank, so P_e = 0; P_‖e‖ leaves the
    pan free for joint-limit avoidance, and e^T J q̇ (the rate of |e|²/2) is unchanged."""
    robot = DiffDrive(r=0.05, b=0.3, mount=CameraMount((0.1, 0.0, 0.3)), pan_joint=True)
    goal = np.array([2.3, 0.0, 0.0, 0.0])
    s_star, _ = _pan_task(goal, robot)
    q = np.array([2.0, 0.02, 0.05, 0.35])  # pan near its +0.4 rad limit
    s, J = _pan_task(q, robot)
    e = s - s_star
    g = joint_limit_task([q[3]], -0.4, 0.4, [2], 3, activation=0.2, gain=5.0)
    assert g[2] < 0
    cl = RedundantLaw(gain=0.5, projector="classical")(J, e, g)
    lg = RedundantLaw(gain=0.5, projector="large", e0=1e-4, e1=1e-3)(J, e, g)
    assert np.abs(cl.q_dot_secondary).max() < 1e-12  # nothing left for the classical projector
    assert lg.weight == 1.0 and lg.q_dot_secondary[2] < -1e-3  # the pan is pulled back
    assert abs(e @ J @ lg.q_dot_secondary) < 1e-12 * max(1.0, float(np.abs(e @ J).max()))
    assert e @ J @ lg.q_dot == pytest.approx(e @ J @ lg.q_dot_main, abs=1e-13)
    # the norm task decreases |e| at rate -λ|e|
    assert e @ J @ lg.q_dot_main == pytest.approx(-0.5 * (e @ e), rel=1e-10)


def test_wheel_speed_task_lowers_the_fast_wheel_without_touching_the_norm_rate():
    robot = DiffDrive(r=0.05, b=0.3, omega_wheel_max=1.4, mount=CameraMount((0.1, 0.0, 0.3)), pan_joint=True)
    goal = np.array([2.3, 0.0, 0.0, 0.0])
    s_star, _ = _pan_task(goal, robot)
    q = np.array([1.6, 0.1, 0.15, -0.1])
    s, J = _pan_task(q, robot)
    e = s - s_star
    W = robot.wheel_matrix()
    law = RedundantLaw(gain=2.0, projector="large", e0=1e-4, e1=1e-3)
    plain = law(J, e)
    fast = np.abs(W @ plain.q_dot).max()
    assert fast > 0.8 * 1.4  # the wheel is in the activation band (measured 1.26 rad/s)
    step = law(J, e, lambda P, q_main: wheel_speed_task(q_main, W, 1.4, P, activation=0.8))
    assert np.abs(W @ step.q_dot).max() < fast - 1e-3
    assert abs(e @ J @ step.q_dot_secondary) < 1e-12 * max(1.0, float(np.abs(e @ J).max()))


def test_joint_limit_and_visibility_tasks_values():
    g = joint_limit_task([0.95], -1.0, 1.0, [2], 3, activation=0.1, gain=1.0)
    assert g[2] == pytest.approx(-(0.95 - 0.8) / 2.0) and g[0] == g[1] == 0.0
    assert not joint_limit_task([0.0], -1.0, 1.0, [2], 3).any()
    v = visibility_task([0.1, 0.2, -0.5], 0.3, 0.1, 2, 3, gain=2.0)
    assert v[2] == pytest.approx(-2.0 * 0.2 / -0.5) and v[0] == v[1] == 0.0
    q, P1 = prioritized(np.eye(3)[:2], [0.1, 0.2], np.array([[0.5, 0.1, 1.0]]), [0.3])
    assert q[:2] == pytest.approx([0.1, 0.2]) and 0.5 * 0.1 + 0.1 * 0.2 + q[2] == pytest.approx(0.3)
    with pytest.raises(ValueError, match="upper > lower"):
        joint_limit_task([0.0], 1.0, -1.0, [2], 3)


def test_visibility_row_matches_finite_differences():
    """The centroid row ``J_2 = mean(L_x) cJq`` of the pan demo against the centroid's change
    under the robot's motion (wheels and pan)."""
    robot = DiffDrive(r=0.05, b=0.3, omega_wheel_max=np.inf, mount=CameraMount((0.1, 0.0, 0.3)), pan_joint=True)
    q = np.array([1.6, 0.2, 0.1, -0.3])

    def xg(q_):
        wTc = robot.camera_pose(q_)
        P = (PAN_DEMO_TARGET - wTc[:3, 3]) @ wTc[:3, :3]
        return float(np.mean(P[:, 0] / P[:, 2]))

    s, J = _pan_task(q, robot)
    J2 = J[0::2].mean(axis=0)
    eps = 1e-6
    fd = []
    for i in range(3):
        u = np.zeros(3)
        u[i] = 1.0
        fd.append((xg(robot.step(q, u, eps)) - xg(robot.step(q, -u, eps))) / (2 * eps))
    np.testing.assert_allclose(J2, fd, rtol=1e-6, atol=1e-9)


# --------------------------------------------------------------------------- the pan robot demo
STARTS = [(1.3, 0.6, 0.0), (1.5, -0.5, 0.2), (1.4, 0.7, -0.2)]


@pytest.mark.parametrize("start", STARTS)
def test_base_only_loses_the_features_and_the_pan_keeps_them(start):
    base = simulate_pan_visibility(start, pan=False)
    assert base.reason == "lost" and base.steps < 60
    lim = math.radians(30.0)
    pan = simulate_pan_visibility(start, pan=True, pan_limit=lim)
    assert pan.converged, pan.reason
    assert pan.min_border_px > 50.0  # every feature at least 50 px inside the image, every step
    assert pan.max_abs_pan_rad <= lim + 1e-12  # measured: the clamp holds it at 30.0 deg
    # stop rule: 2 mm and 0.2 deg (heading and pan); measured 0.16-0.19 mm
    assert pan.final_position_error_m < 1e-3
    # not checked by the rule: the visibility task has the target where the reference has it (measured 4e-6 px)
    assert abs(pan.history["centroid_px"][-1] - pan.centroid_star_px) < 0.01


# --------------------------------------------------------------------------- pan_command
@given(
    arrays(float, 2, elements=finite),
    arrays(float, 3, elements=finite),
    st.floats(-5, 5, allow_nan=False),
    st.floats(-1.0, 1.0, allow_nan=False),
)
@settings(max_examples=200, deadline=None)
# found by a random run: a Jacobian of subnormal entries made the pan rate NaN (servo._tasks.TINY_TASK_JACOBIAN)
@example(np.zeros(2), np.full(3, 2.225073858507e-311), 0.0, 0.0)
def test_pan_command_keeps_the_base_and_the_pan_in_range(base, J2, x2_dot, pan):
    """The base's command is the main task's exactly, the secondary's rate is met through the pan
    (when the pan moves x_2 and nothing clamps), and the pan never passes its limit in one step."""
    lim, dt = 1.0, 0.05
    u = pan_command(base, J2, x2_dot, pan, lim, dt)
    np.testing.assert_array_equal(u[:2], base)
    assert -lim - 1e-12 <= pan + u[2] * dt <= lim + 1e-12
    if abs(J2[2]) > 0.1 and abs(pan) < 0.8 * lim:  # inside the activation band, the rate is the task's
        rate = float(J2 @ u)
        if abs(pan + u[2] * dt) < lim - 1e-9:
            assert rate == pytest.approx(x2_dot, rel=1e-9, abs=1e-9)


def test_pan_command_joint_limit_pushes_back_and_clamps():
    lim, dt = 1.0, 0.05
    u = pan_command([0.1, 0.0], [0.0, 0.0, 1.0], 0.0, 0.95, lim, dt)  # in the outer 10 %: pulled back
    assert u[2] < 0
    u = pan_command([0.1, 0.0], [0.0, 0.0, 1.0], 10.0, 0.99, lim, dt)  # asked to go past: clamped at the stop
    assert 0.99 + u[2] * dt == pytest.approx(lim, abs=1e-12)


def test_diff_drive_pan_stops_at_its_limit():
    robot = DiffDrive(pan_joint=True, pan_rate_max=10.0, pan_limit=0.5)
    q = robot.step([0.0, 0.0, 0.0, 0.45], [0.0, 0.0, 5.0], 0.05)
    assert q[3] == 0.5
    with pytest.raises(ValueError, match="pan_limit"):
        DiffDrive(pan_joint=True, pan_limit=0.0)
