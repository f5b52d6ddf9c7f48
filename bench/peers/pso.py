"""Peer benchmark: PSO-MPC against a reference nonlinear cost and the pyswarms optimizer.

Cases, same input for both, alternating rounds in one process:

- ``nonlinear cost``: the PSO-MPC cost on the unicycle model (exact arcs, errors in the
  predicted robot frame, diagonal Q) for 30 particles at h = 10 on the built-in figure8,
  step 400: ours (``PSOTracker(nonlinear=True)._cost_nonlinear``) against a reference
  implementation written here from the module docstring (numpy, vectorised over the
  particles, ``np.sinc`` arcs, stacked error vectors). Both must give the same costs.
- ``optimizer loop``: ``pso_minimize`` against ``pyswarms.single.GlobalBestPSO`` (same
  inertia / cognitive / social weights, 30 particles, 30 iterations, box bounds) on the
  linear MPC cost of the same step (d = 2h = 20), where the loop, not the cost, dominates;
  the pyswarms optimizer is built once and ``reset()`` before each run.
"""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _peers  # noqa: E402


def reference_cost(traj, model, T, rb, k, q, e):
    """The nonlinear PSO-MPC cost, written plainly (the reference for ours)."""
    import numpy as np

    h, n, Ts = model.h, len(traj), traj.Ts
    idx = np.minimum(k + np.arange(h + 1), n - 1)
    qr, vr, wr = traj.q[idx], traj.v[idx], traj.omega[idx]
    er = []
    x = e
    for _ in range(h):
        x = model.Ar @ x
        er.append(x)
    qd = np.diag(model.Q)

    def cost(X):
        U = X @ T
        J = (U**2) @ rb
        Z = np.tile(np.asarray(q, float), (len(U), 1))
        e3 = np.full(len(U), e[2])
        for i in range(h):
            v = vr[i] * np.cos(e3) + U[:, 2 * i]
            om = wr[i] + U[:, 2 * i + 1]
            th = Z[:, 2] + 0.5 * om * Ts
            d = v * Ts * np.sinc(0.5 * om * Ts / np.pi)
            Z = Z + np.column_stack([d * np.cos(th), d * np.sin(th), om * Ts])
            dx, dy = qr[i + 1, 0] - Z[:, 0], qr[i + 1, 1] - Z[:, 1]
            c, s = np.cos(Z[:, 2]), np.sin(Z[:, 2])
            E = np.column_stack(
                [c * dx + s * dy, -s * dx + c * dy, (qr[i + 1, 2] - Z[:, 2] + np.pi) % (2 * np.pi) - np.pi]
            )
            e3 = E[:, 2]
            J = J + ((er[i] - E) ** 2) @ qd
        return J

    return cost


def main(argv=None) -> int:
    args = _peers.parser(__doc__).parse_args(argv)
    tree = _peers.use_tree(args.tree)
    import numpy as np
    import pyswarms

    from vservo.control import PSOTracker, builtin_trajectory, pso_minimize, tracking_error

    logging.getLogger("pyswarms").setLevel(logging.ERROR)
    traj, q0 = builtin_trajectory("figure8")
    h, k = 10, 400
    ctl = PSOTracker(traj, horizon=h, nonlinear=True, seed=0)
    rng = np.random.default_rng(1)
    q = traj.q[k] + np.array([0.02, -0.015, 0.05])
    e = tracking_error(q, traj.q[k])
    uff = np.array([traj.v[k] * math.cos(e[2]), traj.omega[k]])
    lo = np.tile(-ctl.umax - uff, h)
    hi = np.tile(ctl.umax - uff, h)
    X = lo + rng.random((30, 2 * h)) * (hi - lo)
    ours_cost = ctl._cost_nonlinear(k, q, e)
    ref = reference_cost(traj, ctl.model, ctl._T, ctl._rbar, k, q, e)
    np.testing.assert_allclose(ours_cost(X), ref(X), rtol=1e-10)
    t = _peers.alternate({"ours": lambda: ours_cost(X), "peer": lambda: ref(X)}, args.rounds, inner=50)
    rows = [_peers.row("pso", "nonlinear cost (30 particles, h=10)", t["ours"], t["peer"], "reference numpy cost")]

    lin = ctl._cost_linear(k, e)
    opts = {"c1": 1.5, "c2": 1.5, "w": 0.6}

    def ours():
        return pso_minimize(lin, lo, hi, np.random.default_rng(0), n_particles=30, iterations=30, w=0.6, c1=1.5, c2=1.5)

    opt = pyswarms.single.GlobalBestPSO(n_particles=30, dimensions=2 * h, options=opts, bounds=(lo, hi))

    def peer():  # the optimizer built once; each run restarts its swarm (as ours starts anew)
        np.random.seed(0)
        opt.reset()
        return opt.optimize(lin, iters=30, verbose=False)

    f_ours, f_peer = ours().f, peer()[0]
    t = _peers.alternate({"ours": ours, "peer": peer}, args.rounds, inner=5)
    rows.append(
        _peers.row(
            "pso",
            "optimizer loop (30 particles x 30 it., d=20)",
            t["ours"],
            t["peer"],
            "pyswarms GlobalBestPSO",
            f"best cost {f_ours:.4g} vs {f_peer:.4g}",
        )
    )
    _peers.emit(rows, args.json, tree)
    return 0


if __name__ == "__main__":
    sys.exit(main())
