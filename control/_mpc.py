r"""Tracking-error model and model predictive control (Klančar & Škrjanc 2007).

Tracking error in robot coordinates, heading wrapped:

.. math::

    e = \begin{pmatrix} \cos\phi & \sin\phi & 0 \\ -\sin\phi & \cos\phi & 0 \\ 0 & 0 & 1 \end{pmatrix}
        (q_{ref} - q), \qquad e_3 = \operatorname{wrap}(\phi_r - \phi).

Control :math:`u = u_{ff} + u_{fb}`, :math:`u_{ff} = (v_r \cos e_3, \omega_r)`. With
:math:`v = v_r\cos e_3 + u_1`, :math:`\omega = \omega_r + u_2` the nonlinear error dynamics are

.. math::

    \dot e_1 = (\omega_r + u_2) e_2 - u_1, \quad
    \dot e_2 = -(\omega_r + u_2) e_1 + v_r \sin e_3, \quad
    \dot e_3 = -u_2,

so around :math:`e = 0, u_{fb} = 0`:
:math:`A_c = [[0, \omega_r, 0], [-\omega_r, 0, v_r], [0, 0, 0]]` and the constant
:math:`B_c = [[-1, 0], [0, 0], [0, -1]]` (the sign follows from :math:`u = u_{ff} + u_{fb}`).

Discrete model :math:`A(k) = I + A_c(kT_s) T_s`, :math:`B = B_c T_s`. Over a horizon ``h``,
predictions :math:`E = F(k) e(k) + G(k) U_{fb}`, reference error
:math:`E_r = F_r e(k)` with :math:`F_r = [A_r; A_r^2; \dots; A_r^h]`; the cost
:math:`J = \sum_i \varepsilon^T Q \varepsilon + u^T R u`, :math:`\varepsilon = e_r - e`,
is minimal at

.. math::

    U_{fb} = (G^T \bar Q G + \bar R)^{-1} G^T \bar Q (F_r - F)\, e(k).

Because the reference is known in advance, :class:`MPCTracker` precomputes the 2x3 gain
:math:`K(k)` (first two rows of the above times :math:`F_r - F(k)`) for every step; one
command is then an error evaluation and a 2x3 product.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vservo.vision import Mat, Vec, wrap_angle

from ._trajectory import Trajectory

__all__ = [
    "B_C",
    "tracking_error",
    "error_dynamics",
    "error_jacobians",
    "PredictionModel",
    "MPCTracker",
    "QPTracker",
]

B_C = np.array([[-1.0, 0.0], [0.0, 0.0], [0.0, -1.0]])


def tracking_error(q, q_ref) -> Vec:
    """Tracking error :math:`e = R(\\phi)^T (q_{ref} - q)` with the heading wrapped.

    Parameters
    ----------
    q, q_ref : array_like, shape (3,) or (N, 3)
        Robot and reference poses (x, y, phi) [m, m, rad], world frame.

    Returns
    -------
    ndarray, shape like ``q``
        (e1 along the robot's x [m], e2 along its y [m], e3 [rad] in [-pi, pi)).
    """
    q = np.asarray(q, float)
    qr = np.asarray(q_ref, float)
    dx = qr[..., 0] - q[..., 0]
    dy = qr[..., 1] - q[..., 1]
    c, s = np.cos(q[..., 2]), np.sin(q[..., 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy, np.asarray(wrap_angle(qr[..., 2] - q[..., 2]))], axis=-1)


def error_dynamics(e, u_fb, v_ref: float, omega_ref: float) -> Vec:
    """Nonlinear error dynamics :math:`\\dot e = f(e, u_{fb})` (module docstring).

    Parameters
    ----------
    e : array_like, shape (3,)
    u_fb : array_like, shape (2,)
        Feedback part (v_fb [m/s], omega_fb [rad/s]).
    v_ref, omega_ref : float
        Reference feedforward [m/s, rad/s].
    """
    e1, e2, e3 = e
    u1, u2 = u_fb
    w = omega_ref + u2
    return np.array([w * e2 - u1, -w * e1 + v_ref * math.sin(e3), -u2])


def error_jacobians(v_ref: float, omega_ref: float) -> tuple[Mat, Mat]:
    """Continuous-time linearization ``(A_c (3, 3), B_c (3, 2))`` at e = 0, u_fb = 0."""
    A = np.array([[0.0, omega_ref, 0.0], [-omega_ref, 0.0, v_ref], [0.0, 0.0, 0.0]])
    return A, B_C.copy()


def _diag3(M, name: str, n: int) -> Mat:
    M = np.asarray(M, float)
    if M.ndim == 1:
        M = np.diag(M)
    elif M.ndim == 0:
        M = float(M) * np.eye(n)
    if M.shape != (n, n):
        raise ValueError(f"{name}: expected a ({n}, {n}) matrix or {n} diagonal entries, got shape {M.shape}")
    return M


class PredictionModel:
    r"""Stacked linear error predictions for every step of a trajectory.

    Parameters
    ----------
    trajectory : Trajectory
    horizon : int
        ``h`` >= 1.
    Q : array_like, (3, 3) or (3,)
        Error weight (default diag(1, 40, 0.1)).
    R : array_like, (2, 2), (2,) or scalar
        Input weight (default 1e-3 I).
    Ar : array_like, (3, 3), (3,) or scalar
        Reference-error decay per step (default 0.65 I).

    Attributes
    ----------
    F : ndarray (N, 3h, 3), G : ndarray (N, 3h, 2h)
        Computed by :meth:`build` for all steps (indices past the end use the last sample).
    Fr : ndarray (3h, 3)
    Qbar : ndarray (3h,) diagonal (if Q diagonal) -- used as a full matrix ``Qbar_full``.
    """

    def __init__(self, trajectory: Trajectory, horizon: int = 4, Q=(1.0, 40.0, 0.1), R=1e-3, Ar=0.65):
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon: expected an integer >= 1, got {horizon!r}")
        self.traj = trajectory
        self.h = int(horizon)
        self.Q = _diag3(Q, "Q", 3)
        self.R = _diag3(R, "R", 2)
        self.Ar = _diag3(Ar, "Ar", 3)
        h = self.h
        self.Qbar = np.kron(np.eye(h), self.Q)
        self.Rbar = np.kron(np.eye(h), self.R)
        Fr = []
        M = np.eye(3)
        for _ in range(h):
            M = self.Ar @ M
            Fr.append(M)
        self.Fr = np.vstack(Fr)
        self.B = B_C * trajectory.Ts
        Ts = trajectory.Ts
        n = len(trajectory)
        A = np.zeros((n, 3, 3))
        A[:, 0, 0] = A[:, 1, 1] = A[:, 2, 2] = 1.0
        A[:, 0, 1] = trajectory.omega * Ts
        A[:, 1, 0] = -trajectory.omega * Ts
        A[:, 1, 2] = trajectory.v * Ts
        self.A = A

    def build(self, ks) -> tuple[Mat, Mat]:
        """``F`` (K, 3h, 3) and ``G`` (K, 3h, 2h) for the steps ``ks`` (K,)."""
        ks = np.atleast_1d(np.asarray(ks, int))
        h, n = self.h, len(self.traj)
        K = ks.size
        F = np.zeros((K, 3 * h, 3))
        G = np.zeros((K, 3 * h, 2 * h))
        Fi = np.broadcast_to(np.eye(3), (K, 3, 3))
        Gi = np.zeros((K, 3, 2 * h))
        for i in range(h):
            Ai = self.A[np.minimum(ks + i, n - 1)]
            Fi = Ai @ Fi
            Gi = Ai @ Gi
            Gi[:, :, 2 * i : 2 * i + 2] = self.B
            F[:, 3 * i : 3 * i + 3] = Fi
            G[:, 3 * i : 3 * i + 3] = Gi
        return F, G

    def hessian(self, G) -> Mat:
        """:math:`G^T \\bar Q G + \\bar R`, shape (K, 2h, 2h)."""
        return np.swapaxes(G, -1, -2) @ self.Qbar @ G + self.Rbar

    def closed_form(self, F, G) -> Mat:
        """Full-horizon gains :math:`(G^T\\bar QG + \\bar R)^{-1} G^T \\bar Q (F_r - F)`, (K, 2h, 3)."""
        GtQ = np.swapaxes(G, -1, -2) @ self.Qbar
        return np.linalg.solve(self.hessian(G), GtQ @ (self.Fr - F))


class _TrackerBase:
    """Common parts: the trajectory, the error, the feedforward."""

    name = "tracker"

    def __init__(self, trajectory: Trajectory):
        self.trajectory = trajectory
        self._qr = trajectory.q
        self._v = trajectory.v
        self._w = trajectory.omega
        self.n = len(trajectory)

    def _ref(self, k: int):
        k = min(max(int(k), 0), self.n - 1)
        return k, self._qr[k], self._v[k], self._w[k]

    def error(self, k: int, q) -> Vec:
        """Tracking error :math:`e(k)` for pose ``q`` (3,)."""
        k, qr, _, _ = self._ref(k)
        return tracking_error(q, qr)

    def reset(self) -> None:
        """Forget any internal state (warm starts, previous command)."""

    def command(self, k: int, q) -> tuple[float, float]:  # pragma: no cover - interface
        """Command ``(v [m/s], omega [rad/s])`` at step ``k`` for the measured pose ``q`` (3,)."""
        raise NotImplementedError


class MPCTracker(_TrackerBase):
    r"""Closed-form (unconstrained) tracking-error MPC.

    Parameters
    ----------
    trajectory : Trajectory
        Reference with feedforward; defines ``T_s``.
    horizon : int
        ``h`` (default 4).
    Q, R, Ar
        Weights and reference decay (defaults diag(1, 40, 0.1), 1e-3 I, 0.65 I).
    precompute : bool
        True (default): compute the 2x3 gain of every step at construction (batched);
        False: build the prediction matrices and solve at every call (same result).

    Notes
    -----
    ``command(k, q)`` returns :math:`u_{ff}(k) + K(k) e(k)`; saturation is the plant's job
    (see :func:`track`).
    """

    name = "mpc"

    def __init__(
        self, trajectory: Trajectory, horizon: int = 4, Q=(1.0, 40.0, 0.1), R=1e-3, Ar=0.65, precompute: bool = True
    ):
        super().__init__(trajectory)
        self.model = PredictionModel(trajectory, horizon, Q, R, Ar)
        self.precompute = bool(precompute)
        self.K = None
        if self.precompute:
            ks = np.arange(self.n)
            K = np.empty((self.n, 2, 3))
            for j in range(0, self.n, 512):  # chunks bound the memory at long horizons
                F, G = self.model.build(ks[j : j + 512])
                K[j : j + 512] = self.model.closed_form(F, G)[:, :2, :]
            self.K = K

    def feedback(self, k: int, e) -> Vec:
        """:math:`u_{fb}(k)` (2,) for the error ``e`` (3,)."""
        if self.K is not None:
            return self.K[min(max(int(k), 0), self.n - 1)] @ e
        F, G = self.model.build([min(max(int(k), 0), self.n - 1)])
        return self.model.closed_form(F, G)[0, :2, :] @ e

    def command(self, k: int, q) -> tuple[float, float]:
        k, qr, vr, wr = self._ref(k)
        # inline tracking_error for speed
        c, s = math.cos(q[2]), math.sin(q[2])
        dx, dy = qr[0] - q[0], qr[1] - q[1]
        e3 = (qr[2] - q[2] + math.pi) % (2.0 * math.pi) - math.pi
        e = np.array([c * dx + s * dy, -s * dx + c * dy, e3])
        u = self.feedback(k, e)
        return vr * math.cos(e3) + float(u[0]), wr + float(u[1])


#: OSQP's absolute and relative tolerance for :class:`QPTracker`: the commands it changes are
#: ~eps * |q| (< 1e-6 m/s, rad/s at the default weights), far below what the robot resolves;
#: 1e-8 (the former default) cost ~2x the iterations for no change in the tracking errors.
QP_EPS = 1e-6


class QPTracker(_TrackerBase):
    r"""Constrained tracking-error MPC: the same cost as a QP solved by OSQP, warm-started.

    .. math::

        \min_U \tfrac12 U^T P U + q^T U, \quad P = 2(G^T\bar QG + \bar R), \quad
        q = -2 G^T \bar Q (F_r - F) e(k),

    subject to, for i = 0..h-1 and the feedforward :math:`u_{ff}(k+i) = (v_r(k+i)\cos e_3(k), \omega_r(k+i))`,

    .. math::

        |u_{ff}(k+i) + U_i| \le (v_{max}, \omega_{max}), \qquad
        |u(k+i) - u(k+i-1)| \le (a_{max}, \alpha_{max})\, T_s,

    with :math:`u(k-1)` the previous command (no rate limit on the first call after
    :meth:`reset`). Infinite limits give the unconstrained problem (then the solution equals
    :class:`MPCTracker`'s).

    Parameters
    ----------
    trajectory, horizon, Q, R, Ar
        As :class:`MPCTracker`.
    v_max, omega_max : float
        Input limits [m/s, rad/s] (default 1, 15).
    a_max, alpha_max : float
        Rate limits [m/s², rad/s²] (default inf: none).
    eps : float
        OSQP absolute and relative tolerance (default ``QP_EPS``; no polishing: OSQP prints
        from C when polishing is not needed, which would corrupt --json output).

    Notes
    -----
    The Hessian data and the map ``e -> q`` of every step are computed at construction
    (batched, as :class:`MPCTracker`'s gains); a step updates ``q`` and the bounds, and the
    Hessian only when it differs from the previous step's (a refactorization in OSQP).
    """

    name = "qp"

    def __init__(
        self,
        trajectory: Trajectory,
        horizon: int = 4,
        Q=(1.0, 40.0, 0.1),
        R=1e-3,
        Ar=0.65,
        v_max: float = 1.0,
        omega_max: float = 15.0,
        a_max: float = np.inf,
        alpha_max: float = np.inf,
        eps: float = QP_EPS,
        max_iter: int = 4000,
    ):
        import osqp
        import scipy.sparse as sp

        super().__init__(trajectory)
        self.model = PredictionModel(trajectory, horizon, Q, R, Ar)
        h = self.model.h
        self.h = h
        self.umax = np.array([v_max, omega_max], float)
        self.dumax = np.array([a_max, alpha_max], float) * trajectory.Ts
        nU = 2 * h
        # constraint matrix [I; D] (D: first differences per input); fixed sparsity
        D = np.eye(nU) - np.eye(nU, k=-2)
        self._A = sp.csc_matrix(np.vstack([np.eye(nU), D]))
        # upper-triangular pattern of P in CSC order (column-major, rows ascending)
        r_, c_ = np.nonzero(np.tril(np.ones((nU, nU))))
        self._prow, self._pcol = c_, r_  # P[prow, pcol] with prow <= pcol, column-major order
        # per step: the upper triangle of P = 2 H(k) and the map e -> q(k) = -2 G^T Qbar (Fr - F) e
        m = self.model
        self._Px = np.empty((self.n, r_.size))
        self._Mq = np.empty((self.n, nU, 3))
        ks = np.arange(self.n)
        for j in range(0, self.n, 256):  # chunks bound the memory at long horizons
            F, G = m.build(ks[j : j + 256])
            self._Px[j : j + 256] = (2.0 * m.hessian(G))[:, self._prow, self._pcol]
            self._Mq[j : j + 256] = -2.0 * (np.swapaxes(G, -1, -2) @ m.Qbar) @ (m.Fr - F)
        self._idx = np.arange(h)
        self._k_P = -1  # step whose Hessian the solver holds
        self._sp = sp
        self._osqp = osqp
        self._settings = dict(
            verbose=False,
            eps_abs=eps,
            eps_rel=eps,
            polishing=False,
            warm_starting=True,
            max_iter=max_iter,
            check_termination=10,
        )
        self._solver: Any = None
        self._prev_u = None
        self._prev_U: np.ndarray | None = None
        self.status = ""
        self.iterations = 0

    def reset(self) -> None:
        self._solver = None
        self._prev_u = None
        self._prev_U = None
        self._k_P = -1

    def _setup(self, Px, q, l, u):
        nU = 2 * self.h
        P = self._sp.csc_matrix((Px, (self._prow, self._pcol)), shape=(nU, nU))
        # scipy may reorder; make sure the CSC data order is the one we update with
        P.sort_indices()
        s = self._osqp.OSQP()
        s.setup(P=P, q=q, A=self._A, l=l, u=u, **self._settings)
        self._solver = s

    def solve(self, k: int, q):
        """Solve the QP at step ``k``; returns (U_fb (2h,), u_ff (h, 2), e (3,))."""
        k, qr, vr, wr = self._ref(k)
        e = tracking_error(q, qr)
        qv = self._Mq[k] @ e
        idx = np.minimum(k + self._idx, self.n - 1)
        uff = np.column_stack([self._v[idx] * math.cos(e[2]), self._w[idx]])
        lo_in = (-self.umax[None, :] - uff).ravel()
        hi_in = (self.umax[None, :] - uff).ravel()
        # rate: U_i - U_{i-1} within dumax - (uff_i - uff_{i-1}); row 0 relative to the previous command
        prev = uff[0] if self._prev_u is None else self._prev_u
        duff = np.diff(np.vstack([prev, uff]), axis=0)
        dlim = np.where(np.isfinite(self.dumax), self.dumax, np.inf)
        lo_r = (-dlim[None, :] - duff).ravel()
        hi_r = (dlim[None, :] - duff).ravel()
        if self._prev_u is None:
            lo_r[:2], hi_r[:2] = -np.inf, np.inf
        lo = np.concatenate([lo_in, lo_r])
        hi = np.concatenate([hi_in, hi_r])
        lo = np.where(np.isfinite(lo), lo, -1e30)
        hi = np.where(np.isfinite(hi), hi, 1e30)
        Px = self._Px[k]
        if self._solver is None:
            self._setup(Px, qv, lo, hi)
        else:
            if self._k_P != k and not np.array_equal(Px, self._Px[self._k_P]):
                self._solver.update(Px=Px, q=qv, l=lo, u=hi)  # a new Hessian: OSQP refactors
            else:
                self._solver.update(q=qv, l=lo, u=hi)
            if self._prev_U is not None:
                x0 = np.concatenate([self._prev_U[2:], self._prev_U[-2:]])
                self._solver.warm_start(x=x0)
        self._k_P = k
        assert self._solver is not None
        res = self._solver.solve(raise_error=False)
        self.status = str(res.info.status)
        self.iterations = int(res.info.iter)
        U = np.asarray(res.x, float)
        if not np.all(np.isfinite(U)):
            U = np.zeros(2 * self.h) if self._prev_U is None else np.concatenate([self._prev_U[2:], self._prev_U[-2:]])
        self._prev_U = U
        return U, uff, e

    def command(self, k: int, q) -> tuple[float, float]:
        U, uff, _ = self.solve(k, q)
        u = uff[0] + U[:2]
        u = np.clip(u, -self.umax, self.umax)
        self._prev_u = u
        return float(u[0]), float(u[1])
