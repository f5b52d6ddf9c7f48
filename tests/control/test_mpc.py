import numpy as np
import pytest

from vservo.control import (
    B_C,
    DiffDrive,
    MPCTracker,
    PSOTracker,
    QPTracker,
    Trajectory,
    builtin_trajectory,
    error_dynamics,
    error_jacobians,
    pso_minimize,
    track,
    tracking_error,
    unicycle_step,
)


@pytest.fixture(scope="module")
def fig8():
    return builtin_trajectory("figure8")


def test_jacobians_match_finite_differences_of_the_nonlinear_error_dynamics():
    rng = np.random.default_rng(0)
    for _ in range(5):
        vr, wr = rng.uniform(-1, 1), rng.uniform(-3, 3)
        A, B = error_jacobians(vr, wr)
        h = 1e-6
        Afd = np.column_stack(
            [
                (error_dynamics(h * np.eye(3)[i], [0, 0], vr, wr) - error_dynamics(-h * np.eye(3)[i], [0, 0], vr, wr))
                / (2 * h)
                for i in range(3)
            ]
        )
        Bfd = np.column_stack(
            [
                (
                    error_dynamics(np.zeros(3), h * np.eye(2)[i], vr, wr)
                    - error_dynamics(np.zeros(3), -h * np.eye(2)[i], vr, wr)
                )
                / (2 * h)
                for i in range(2)
            ]
        )
        np.testing.assert_allclose(A, Afd, atol=1e-8)
        np.testing.assert_allclose(B, Bfd, atol=1e-8)
    np.testing.assert_array_equal(B_C, [[-1, 0], [0, 0], [0, -1]])


def test_error_dynamics_match_the_kinematics():
    """d/dt of e = R(phi)^T (q_ref - q) with both unicycles moving equals error_dynamics."""
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = rng.uniform(-1, 1, 3)
        qr = q + rng.normal(0, 0.2, 3)
        vr, wr = rng.uniform(0.1, 1), rng.uniform(-2, 2)
        e = tracking_error(q, qr)
        ufb = rng.normal(0, 0.3, 2)
        v, w = vr * np.cos(e[2]) + ufb[0], wr + ufb[1]
        dt = 1e-6
        e_p = tracking_error(unicycle_step(q, v, w, dt), unicycle_step(qr, vr, wr, dt))
        e_m = tracking_error(unicycle_step(q, v, w, -dt), unicycle_step(qr, vr, wr, -dt))
        np.testing.assert_allclose((e_p - e_m) / (2 * dt), error_dynamics(e, ufb, vr, wr), atol=1e-6)


def test_tracking_error_reference_values():
    e = tracking_error([1.0, 2.0, np.pi / 2], [1.0, 3.0, np.pi / 2 + 0.1])
    np.testing.assert_allclose(e, [1.0, 0.0, 0.1], atol=1e-12)  # 1 m straight ahead
    e = tracking_error([0, 0, 3.1], [0, 0, -3.1])
    np.testing.assert_allclose(e[2], 2 * np.pi - 6.2, atol=1e-12)  # wrapped


@pytest.mark.parametrize("h", [1, 5, 10])
def test_closed_form_equals_unconstrained_qp(fig8, h):
    traj, _ = fig8
    mpc = MPCTracker(traj, horizon=h)
    online = MPCTracker(traj, horizon=h, precompute=False)
    qp = QPTracker(traj, horizon=h, v_max=np.inf, omega_max=np.inf, eps=1e-11, max_iter=50000)
    rng = np.random.default_rng(2)
    for k in rng.integers(0, len(traj), 10):
        q = traj.q[k] + rng.normal(0, [0.05, 0.05, 0.3])
        a = np.array(mpc.command(k, q))
        np.testing.assert_allclose(online.command(k, q), a, atol=1e-12)
        np.testing.assert_allclose(qp.command(k, q), a, atol=1e-6)


def test_mpc_figure8_converges_below_1mm(fig8):
    traj, q0 = fig8
    assert q0 == (1.1, 0.8, 0.0)
    res = track(traj, MPCTracker(traj), q0)  # defaults h=4, Q=diag(1,40,0.1), R=1e-3 I, Ar=0.65 I
    assert res.position_error[0] == pytest.approx(0.1, abs=1e-12)
    assert res.max_position_error_after(10.0) < 1e-3
    assert res.max_position_error_after(20.0) <= 1.05 * res.max_position_error_after(10.0)  # steady, not drifting
    assert np.abs(res.u[:, 0]).max() <= 1 and np.abs(res.u[:, 1]).max() <= 15


def test_euler_plant_and_diff_drive_plant(fig8):
    traj, q0 = fig8
    r1 = track(traj, MPCTracker(traj), q0, plant="euler")
    assert r1.max_position_error_after(15.0) < 5e-3
    dd = DiffDrive(r=0.03, b=0.2, omega_wheel_max=40.0)
    r2 = track(traj, MPCTracker(traj), q0, plant=dd)
    wR, wL = dd.wheel_speeds(r2.u[:, 0], r2.u[:, 1])
    assert np.maximum(np.abs(wR), np.abs(wL)).max() <= 40.0 + 1e-9
    assert r2.max_position_error_after(15.0) < 1e-3


def test_pso_minimize_finds_a_quadratic_minimum():
    rng = np.random.default_rng(5)
    c = np.array([0.3, -0.7, 0.1])
    res = pso_minimize(
        lambda X: ((X - c) ** 2 * [1, 10, 3]).sum(1), -np.ones(3), np.ones(3), rng, n_particles=30, iterations=80
    )
    np.testing.assert_allclose(res.x, c, atol=1e-3)
    assert res.evaluations == 30 * 81


def test_pso_mpc_tracks_figure8_within_a_few_mm_and_is_seeded(fig8):
    traj, q0 = fig8
    res = track(traj, PSOTracker(traj, seed=3), q0)
    assert res.max_position_error_after(10.0) < 3e-3
    res2 = track(traj, PSOTracker(traj, seed=3), q0)
    np.testing.assert_array_equal(res.u, res2.u)


def test_pso_mpc_constant_control_and_nonlinear_cost(fig8):
    traj, q0 = fig8
    short = type(traj)(
        *(getattr(traj, f)[:300] for f in ("t", "x", "y", "phi", "v", "omega", "a", "alpha")),
        traj.Ts,
        traj.name,
        traj.meta,
    )
    r = track(short, PSOTracker(short, constant_control=True, seed=1), q0)
    assert r.max_position_error_after(6.0) < 5e-3
    r = track(short, PSOTracker(short, nonlinear=True, iterations=20, seed=1), q0)
    assert r.max_position_error_after(6.0) < 1e-2


def test_qp_respects_input_and_rate_limits(fig8):
    traj, q0 = fig8
    qp = QPTracker(traj, horizon=6, v_max=0.5, omega_max=2.0, a_max=1.0, alpha_max=10.0)
    res = track(traj, qp, q0)
    assert np.abs(res.u[:, 0]).max() <= 0.5 + 1e-6
    assert np.abs(res.u[:, 1]).max() <= 2.0 + 1e-6
    du = np.abs(np.diff(res.u, axis=0)) / traj.Ts
    assert du[:, 0].max() <= 1.0 * (1 + 1e-3) and du[:, 1].max() <= 10.0 * (1 + 1e-3)
    assert res.max_position_error_after(15.0) < 2e-3


def _tail(traj, n):
    """The last n samples of a trajectory (it ends moving: figure8 stops at v = 0.33 m/s)."""
    k0 = len(traj) - n
    return Trajectory(
        t=traj.t[k0:] - traj.t[k0],
        x=traj.x[k0:],
        y=traj.y[k0:],
        phi=traj.phi[k0:],
        v=traj.v[k0:],
        omega=traj.omega[k0:],
        a=traj.a[k0:],
        alpha=traj.alpha[k0:],
        Ts=traj.Ts,
        name="tail",
    )


def test_nonlinear_pso_does_not_brake_where_the_horizon_runs_past_the_end(fig8):
    """Clamping the reference to its last pose made the robot brake: 28 mm on the last sample."""
    traj, _ = fig8
    sub = _tail(traj, 120)
    ctl = PSOTracker(sub, horizon=10, constant_control=True, nonlinear=True, n_particles=20, iterations=10, seed=0)
    res = track(sub, ctl, sub.q[0])
    assert np.hypot(*res.e[-1, :2]) < 1e-3
    assert np.hypot(res.e[-20:, 0], res.e[-20:, 1]).max() < 1e-3
