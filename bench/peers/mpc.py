"""Peer benchmark: tracking MPC against plain formulations (numpy closed form, sparse OSQP).

Cases on the built-in figure8 (Ts = 33 ms, 910 steps), same input, alternating rounds:

- ``closed form, one command (h=10)``: ``MPCTracker`` (gains precomputed for every step)
  against a careful numpy closed form that builds the prediction matrices F, G of the step
  and solves ``(G^T Q G + R) U = G^T Q (F_r - F) e`` (``np.linalg.solve``), the textbook way.
- ``QP, whole run (h=10)``: ``QPTracker`` against the standard sparse OSQP formulation of
  linear MPC (the OSQP documentation's example): states and inputs as variables, the
  dynamics ``e_{i+1} = A(k+i) e_i + B u_i`` as equality constraints updated every step (their
  matrix data and the initial state), the same cost, input bounds and warm start, and the
  same tolerance (``QP_EPS``) and iteration limit. Both run ``track()`` over the whole
  trajectory; the RMS tracking errors must agree (printed).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _peers  # noqa: E402


class SparseOSQPTracker:
    """Linear tracking-error MPC as the sparse OSQP formulation (states and inputs as variables)."""

    name = "osqp-sparse"

    def __init__(self, traj, horizon, Q, R, Ar, v_max, omega_max, eps, max_iter):
        import numpy as np
        import osqp
        import scipy.sparse as sp

        from vservo.control import B_C

        self.np, self.sp, self.osqp = np, sp, osqp
        self.traj, self.h = traj, int(horizon)
        self.Q, self.R, self.Ar = np.diag(Q), R * np.eye(2), Ar * np.eye(3)
        self.B = B_C * traj.Ts
        self.umax = np.array([v_max, omega_max])
        self.eps, self.max_iter = eps, max_iter
        h = self.h
        self.nx, self.nu = 3 * (h + 1), 2 * h
        # cost: sum_i (e_i - er_i)^T Q (e_i - er_i) + u_i^T R u_i (i = 1..h for e, 0..h-1 for u)
        P = sp.block_diag([sp.csc_matrix((3, 3))] + [sp.csc_matrix(self.Q)] * h + [sp.csc_matrix(self.R)] * h)
        self.P = sp.csc_matrix(2.0 * P)
        # constraint pattern: rows 0..3h+2 dynamics (row block 0: e_0 = e(k)), then input bounds
        rows, cols, self._kind = [], [], []
        for i in range(h + 1):
            for r in range(3):
                rows.append(3 * i + r)
                cols.append(3 * i + r)
                self._kind.append(("minus_I", i, r, r))
        for i in range(h):
            for r in range(3):
                for c in range(3):
                    rows.append(3 * (i + 1) + r)
                    cols.append(3 * i + c)
                    self._kind.append(("A", i, r, c))
                for c in range(2):
                    rows.append(3 * (i + 1) + r)
                    cols.append(self.nx + 2 * i + c)
                    self._kind.append(("B", i, r, c))
        for j in range(self.nu):
            rows.append(self.nx + j)
            cols.append(self.nx + j)
            self._kind.append(("I", 0, 0, 0))
        self._rows, self._cols = np.array(rows), np.array(cols)
        shape = (self.nx + self.nu, self.nx + self.nu)
        perm = sp.csc_matrix((np.arange(len(rows), dtype=float) + 1.0, (self._rows, self._cols)), shape=shape)
        perm.sort_indices()
        self._order = perm.data.astype(int) - 1  # csc data position -> pattern entry
        self._shape = shape
        self.reset()

    def reset(self):
        self.solver = None
        self.prev = None

    def _A_data(self, k):
        """Constraint-matrix data of step k in CSC order (vectorised: A(k+i) entries filled in place)."""
        np, traj = self.np, self.traj
        if not hasattr(self, "_base"):
            kinds = self._kind
            self._base = np.array([-1.0 if t == "minus_I" else 1.0 if t == "I" else 0.0 for t, *_ in kinds])
            for j, (t, _i, r, c) in enumerate(kinds):
                if t == "B":
                    self._base[j] = self.B[r, c]
            aj = [j for j, (t, *_) in enumerate(kinds) if t == "A"]
            self._aj = np.array(aj)
            self._ai = np.array([kinds[j][1] for j in aj])
            self._arc = np.array([3 * kinds[j][2] + kinds[j][3] for j in aj])
        n = len(traj)
        kk = np.minimum(k + np.arange(self.h), n - 1)
        Ts = traj.Ts
        A = np.zeros((self.h, 9))
        A[:, 0] = A[:, 4] = A[:, 8] = 1.0
        A[:, 1] = traj.omega[kk] * Ts
        A[:, 3] = -traj.omega[kk] * Ts
        A[:, 5] = traj.v[kk] * Ts
        vals = self._base.copy()
        vals[self._aj] = A[self._ai, self._arc]
        return vals[self._order]

    def command(self, k, q):
        np, traj, h = self.np, self.traj, self.h
        from vservo.control import tracking_error

        n = len(traj)
        k = min(max(int(k), 0), n - 1)
        e = tracking_error(q, traj.q[k])
        er = []
        x = e
        for _ in range(h):
            x = self.Ar @ x
            er.append(x)
        qv = np.concatenate([np.zeros(3), *[-2.0 * (self.Q @ r) for r in er], np.zeros(self.nu)])
        idx = np.minimum(k + np.arange(h), n - 1)
        uff = np.column_stack([traj.v[idx] * math.cos(e[2]), traj.omega[idx]])
        lo = np.concatenate([-e, np.zeros(3 * h), (-self.umax[None] - uff).ravel()])
        hi = np.concatenate([-e, np.zeros(3 * h), (self.umax[None] - uff).ravel()])
        Ax = self._A_data(k)
        if self.solver is None:
            A = self.sp.csc_matrix(
                (
                    Ax,
                    self.sp.csc_matrix((np.ones(len(self._rows)), (self._rows, self._cols)), shape=self._shape).indices,
                    self.sp.csc_matrix((np.ones(len(self._rows)), (self._rows, self._cols)), shape=self._shape).indptr,
                ),
                shape=self._shape,
            )
            self.solver = self.osqp.OSQP()
            self.solver.setup(
                P=self.P,
                q=qv,
                A=A,
                l=lo,
                u=hi,
                verbose=False,
                eps_abs=self.eps,
                eps_rel=self.eps,
                polishing=False,
                warm_starting=True,
                max_iter=self.max_iter,
                check_termination=10,
            )
        else:
            self.solver.update(Ax=Ax, q=qv, l=lo, u=hi)
        res = self.solver.solve(raise_error=False)
        x = np.asarray(res.x, float)
        U = x[self.nx : self.nx + 2] if np.all(np.isfinite(x)) else np.zeros(2)
        u = np.clip(uff[0] + U, -self.umax, self.umax)
        return float(u[0]), float(u[1])


def main(argv=None) -> int:
    args = _peers.parser(__doc__).parse_args(argv)
    tree = _peers.use_tree(args.tree)
    import numpy as np

    import vservo.control._mpc as mpc_module
    from vservo.control import MPCTracker, QPTracker, builtin_trajectory, track, tracking_error

    traj, q0 = builtin_trajectory("figure8")
    h = 10
    Q, R, Ar = (1.0, 40.0, 0.1), 1e-3, 0.65
    eps = getattr(mpc_module, "QP_EPS", 1e-6)  # the baseline tree has no QP_EPS: time both at 1e-6

    # closed form, one command at step k
    mpc = MPCTracker(traj, horizon=h)
    model = mpc.model
    k = 400
    q = traj.q[k] + np.array([0.02, -0.01, 0.03])

    def ours_cf():
        return mpc.command(k, q)

    def peer_cf():  # build F, G of the step and solve, as a textbook implementation would
        e = tracking_error(q, traj.q[k])
        n = len(traj)
        F = np.zeros((3 * h, 3))
        G = np.zeros((3 * h, 2 * h))
        Fi, Gi = np.eye(3), np.zeros((3, 2 * h))
        for i in range(h):
            kk = min(k + i, n - 1)
            w, v, Ts = traj.omega[kk], traj.v[kk], traj.Ts
            A = np.array([[1.0, w * Ts, 0.0], [-w * Ts, 1.0, v * Ts], [0.0, 0.0, 1.0]])
            Fi, Gi = A @ Fi, A @ Gi
            Gi[:, 2 * i : 2 * i + 2] = model.B
            F[3 * i : 3 * i + 3], G[3 * i : 3 * i + 3] = Fi, Gi
        H = G.T @ model.Qbar @ G + model.Rbar
        U = np.linalg.solve(H, G.T @ model.Qbar @ (model.Fr - F) @ e)
        return traj.v[k] * math.cos(e[2]) + U[0], traj.omega[k] + U[1]

    np.testing.assert_allclose(ours_cf(), peer_cf(), rtol=1e-9, atol=1e-12)
    t = _peers.alternate({"ours": ours_cf, "peer": peer_cf}, args.rounds, inner=200)
    rows = [_peers.row("mpc", "closed form, one command (h=10)", t["ours"], t["peer"], "numpy closed form")]

    # QP over the whole run
    res = {}

    def ours_qp():
        ctl = QPTracker(traj, horizon=h, Q=Q, R=R, Ar=Ar, eps=eps)
        res["ours"] = track(traj, ctl, q0)

    def peer_qp():
        ctl = SparseOSQPTracker(traj, h, Q, R, Ar, 1.0, 15.0, eps, 4000)
        res["peer"] = track(traj, ctl, q0)

    t = _peers.alternate({"ours": ours_qp, "peer": peer_qp}, max(3, args.rounds // 3), warmup=0)
    n = len(traj) - 1
    r_o, r_p = res["ours"], res["peer"]
    rows.append(
        _peers.row(
            "mpc",
            f"QP, figure8 run (h=10, eps={eps:g}), per step",
            t["ours"] / n,
            t["peer"] / n,
            "sparse OSQP formulation",
            f"RMS error {r_o.rms_position_error_m * 1e3:.3f} vs {r_p.rms_position_error_m * 1e3:.3f} mm, "
            f"max {r_o.max_position_error_m * 1e3:.2f} vs {r_p.max_position_error_m * 1e3:.2f} mm",
        )
    )
    _peers.emit(rows, args.json, tree)
    return 0


if __name__ == "__main__":
    sys.exit(main())
