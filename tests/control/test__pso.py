"""control/_pso.py: the vectorised nonlinear PSO-MPC cost against a plain rollout."""

import numpy as np
import pytest

from vservo.control import PSOTracker, builtin_trajectory, tracking_error, unicycle_step


@pytest.fixture(scope="module")
def fig8():
    return builtin_trajectory("figure8")


def test_nonlinear_cost_equals_the_plain_rollout(fig8):
    """The vectorised cost against the direct rollout (unicycle_step, tracking_error), also past the end."""
    traj, _ = fig8
    h = 6
    ctl = PSOTracker(traj, horizon=h, nonlinear=True, seed=0)
    rng = np.random.default_rng(0)
    n = len(traj)
    for k in (100, n - 3, n - 1):
        q = traj.q[k] + rng.normal(0, [0.02, 0.02, 0.05])
        e = tracking_error(q, traj.q[k])
        X = rng.uniform(-0.2, 0.2, (7, 2 * h))
        # the reference continued past its end along the last (v, omega)
        ext = [traj.q[-1]]
        for _ in range(h):
            ext.append(unicycle_step(ext[-1], traj.v[-1], traj.omega[-1], traj.Ts))
        qr = np.vstack([traj.q, ext[1:]])
        want = []
        for x in X:
            Z, ei, J, er = q.copy(), e.copy(), float(x @ x * 1e-3), e.copy()
            for i in range(h):
                j = min(k + i, n - 1)
                v = traj.v[j] * np.cos(ei[2]) + x[2 * i]
                om = traj.omega[j] + x[2 * i + 1]
                Z = unicycle_step(Z, v, om, traj.Ts)
                ei = tracking_error(Z, qr[k + i + 1])
                er = 0.65 * er
                J += (er - ei) @ np.diag([1.0, 40.0, 0.1]) @ (er - ei)
            want.append(J)
        np.testing.assert_allclose(ctl._cost_nonlinear(k, q, e)(X), want, rtol=1e-9)
