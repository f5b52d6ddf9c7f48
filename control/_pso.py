r"""Particle swarm optimization and the PSO-MPC tracker.

.. math::

    v_i \leftarrow w v_i + c_1 r_1 \circ (p_i - x_i) + c_2 r_2 \circ (g - x_i), \qquad
    x_i \leftarrow \operatorname{clip}(x_i + v_i, lo, hi),

with :math:`r_1, r_2 \sim U(0, 1)` per component, :math:`p_i` the particle's best and
:math:`g` the swarm's best position.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from vservo.vision import Vec

from ._mpc import PredictionModel, _TrackerBase, tracking_error
from ._robot import unicycle_step
from ._trajectory import Trajectory

__all__ = ["PSOResult", "pso_minimize", "PSOTracker"]


@dataclass(frozen=True, eq=False)
class PSOResult:
    """Result of :func:`pso_minimize`: best point ``x`` (d,), cost ``f``, ``iterations``, ``evaluations``."""

    x: Vec
    f: float
    iterations: int
    evaluations: int


def pso_minimize(
    cost,
    lo,
    hi,
    rng: np.random.Generator,
    n_particles: int = 30,
    iterations: int = 30,
    w: float = 0.6,
    c1: float = 1.5,
    c2: float = 1.5,
    x0=None,
    spread: float = 0.05,
    deadline: float | None = None,
) -> PSOResult:
    """Minimize ``cost`` over the box ``[lo, hi]`` by particle swarm optimization.

    Parameters
    ----------
    cost : callable
        Vectorized: ``cost(X (P, d)) -> (P,)``.
    lo, hi : array_like, shape (d,)
        Bounds (finite).
    rng : numpy.random.Generator
        Source of randomness (seeded by the caller).
    n_particles, iterations : int
    w, c1, c2 : float
        Inertia, cognitive and social weights.
    x0 : array_like, shape (d,), optional
        Warm start: particle 0 is ``x0`` and the others are drawn around it with standard
        deviation ``spread * (hi - lo)``; otherwise all are uniform in the box.
    deadline : float, optional
        ``time.perf_counter()`` value after which iterations stop (real-time budget).
    """
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    d = lo.size
    span = hi - lo
    if x0 is None:
        X = lo + rng.random((n_particles, d)) * span
    else:
        x0 = np.clip(np.asarray(x0, float), lo, hi)
        X = np.clip(x0 + spread * span * rng.standard_normal((n_particles, d)), lo, hi)
        X[0] = x0
    V = 0.1 * span * (rng.random((n_particles, d)) - 0.5)
    f = cost(X)
    P = X.copy()
    fP = f.copy()
    g = int(np.argmin(fP))
    evals = n_particles
    it = 0
    for it in range(1, iterations + 1):  # noqa: B007 (`it` is reported after the loop)
        r1 = rng.random((n_particles, d))
        r2 = rng.random((n_particles, d))
        V = w * V + c1 * r1 * (P - X) + c2 * r2 * (P[g] - X)
        X = X + V
        out = (lo > X) | (hi < X)
        if out.any():
            X = np.clip(X, lo, hi)
            V[out] = 0.0
        f = cost(X)
        evals += n_particles
        better = f < fP
        P[better] = X[better]
        fP[better] = f[better]
        g = int(np.argmin(fP))
        if deadline is not None and time.perf_counter() > deadline:
            break
    return PSOResult(P[g].copy(), float(fP[g]), it, evals)


class PSOTracker(_TrackerBase):
    r"""PSO-MPC: the MPC cost minimized by particle swarm optimization.

    The decision variables are the feedback inputs over the horizon (2h values), or one
    constant feedback input held over the horizon (2 values, ``constant_control=True``).
    The cost is the closed-form MPC's cost on the linear error model, or
    (``nonlinear=True``) the same cost with the predicted errors from simulating the unicycle
    (exact arcs) under :math:`u = u_{ff} + u_{fb}`. Bounds are the input limits minus the
    feedforward at step k. Particles start around the previous optimum (shifted by one step).

    Parameters
    ----------
    trajectory, horizon, Q, R, Ar
        As :class:`MPCTracker`.
    v_max, omega_max : float
        Input limits [m/s, rad/s] defining the search box.
    n_particles, iterations, w, c1, c2
        PSO settings (defaults 30, 30, 0.6, 1.5, 1.5).
    constant_control : bool
        Hold one feedback input over the horizon.
    nonlinear : bool
        Cost on the nonlinear model.
    spread : float
        Warm-start spread as a fraction of the box.
    seed : int
        Seed of the generator (re-seeded by :meth:`reset`).
    time_budget_s : float, optional
        Stop iterating when this much time has passed in a call (real-time use; makes the
        result timing-dependent).
    """

    name = "pso"

    def __init__(
        self,
        trajectory: Trajectory,
        horizon: int = 4,
        Q=(1.0, 40.0, 0.1),
        R=1e-3,
        Ar=0.65,
        v_max: float = 1.0,
        omega_max: float = 15.0,
        n_particles: int = 30,
        iterations: int = 30,
        w: float = 0.6,
        c1: float = 1.5,
        c2: float = 1.5,
        constant_control: bool = False,
        nonlinear: bool = False,
        spread: float = 0.05,
        seed: int = 0,
        time_budget_s: float | None = None,
    ):
        super().__init__(trajectory)
        self.model = PredictionModel(trajectory, horizon, Q, R, Ar)
        self.h = self.model.h
        self.umax = np.array([v_max, omega_max], float)
        self.pso: dict[str, Any] = dict(
            n_particles=int(n_particles),
            iterations=int(iterations),
            w=float(w),
            c1=float(c1),
            c2=float(c2),
            spread=float(spread),
        )
        self.constant_control = bool(constant_control)
        self.nonlinear = bool(nonlinear)
        self.seed = seed
        self.time_budget_s = time_budget_s
        h = self.h
        # expansion of the decision vector to the full horizon U (2h)
        self._T = np.tile(np.eye(2), (1, h)) if self.constant_control else np.eye(2 * h)
        self._qbar = np.diag(self.model.Qbar)
        self._rbar = np.diag(self.model.Rbar)
        self._qfull = np.allclose(self.model.Qbar, np.diag(self._qbar))
        Q = self.model.Q
        self._qdiag = np.diag(Q).copy() if np.array_equal(Q, np.diag(np.diag(Q))) else None
        # The reference continued past its end along the last (v, omega) (an arc), so that a
        # horizon running past the trajectory predicts the motion the feedforward keeps
        # commanding; holding the last pose instead made the robot brake (28 mm at the end).
        ext = [self._qr[-1]]
        for _ in range(h):
            ext.append(unicycle_step(ext[-1], self._v[-1], self._w[-1], trajectory.Ts))
        self._qr_ext = np.vstack([self._qr, np.asarray(ext[1:])])
        self.reset()

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self._prev: np.ndarray | None = None
        self.last: PSOResult | None = None

    def _cost_linear(self, k: int, e):
        F, G = self.model.build([k])
        GT = (G[0] @ self._T.T).T  # (dim, 3h): residual = d - X @ GT
        d = (self.model.Fr - F[0]) @ e
        qb, rb, T = self._qbar, self._rbar, self._T

        def cost(X):
            res = d[None, :] - X @ GT
            U = X @ T
            return (res * res) @ qb + (U * U) @ rb

        return cost

    def _cost_nonlinear(self, k: int, q, e):
        h, n, Ts = self.h, self.n, self.trajectory.Ts
        qr = self._qr_ext[k + 1 : k + h + 1]  # reference poses after each step (continued past the end)
        idx = np.minimum(k + np.arange(h), n - 1)
        vr, wr = self._v[idx].tolist(), self._w[idx].tolist()
        er = np.empty((h, 3))
        x = e
        for i in range(h):
            x = self.model.Ar @ x
            er[i] = x
        Q, T, rb = self.model.Q, self._T, self._rbar
        x0, y0, p0 = (float(c) for c in np.asarray(q, float))
        z0 = complex(x0, y0)
        e30 = float(e[2])
        zr = (qr[:, 0] + 1j * qr[:, 1])[:, None]  # reference positions as complex numbers (h, 1)
        pr = qr[:, 2][:, None]
        half_ts = 0.5 * Ts
        vr_ts = [v * Ts for v in vr]

        def cost(X):
            U = X @ T  # (P, 2h)
            P = len(U)
            E12 = np.empty((h, P), complex)  # e1 + i e2 after each step
            PH = np.empty((h, P))  # predicted headings
            z = np.full(P, z0)
            p = np.full(P, p0)
            e3 = np.full(P, e30)
            for i in range(h):
                # one exact unicycle arc under u = u_ff + u_fb (the feedforward on the predicted e3):
                # the chord is v Ts sin(half)/half along the mean heading p + half, half = om Ts / 2
                half = (wr[i] + U[:, 2 * i + 1]) * half_ts
                sinc = np.sin(half)
                nz = np.abs(half) > 1e-12
                if nz.all():
                    sinc /= half
                else:
                    sinc = np.divide(sinc, half, out=np.ones(P), where=nz)
                d = (vr_ts[i] * np.cos(e3) + Ts * U[:, 2 * i]) * sinc
                z = z + d * np.exp(1j * (p + half))
                p = p + 2.0 * half
                PH[i] = p
                # tracking error in the predicted robot frame: rotate the offset by -p
                E12[i] = (zr[i] - z) * np.exp(-1j * p)
                e3 = pr[i] - p  # cos(e3) needs no wrapping; the cost wraps below
            E3 = np.mod(pr - PH + math.pi, 2.0 * math.pi) - math.pi
            D = np.stack([er[:, 0, None] - E12.real, er[:, 1, None] - E12.imag, er[:, 2, None] - E3])  # (3, h, P)
            J = (U * U) @ rb
            if self._qdiag is not None:
                J += np.tensordot(self._qdiag, (D * D).sum(axis=1), axes=1)
            else:
                J += np.einsum("ihp,ij,jhp->p", D, Q, D)
            return J

        return cost

    def command(self, k: int, q) -> tuple[float, float]:
        k, qr, vr, wr = self._ref(k)
        t0 = time.perf_counter()
        e = tracking_error(q, qr)
        cost = self._cost_nonlinear(k, q, e) if self.nonlinear else self._cost_linear(k, e)
        uff = np.array([vr * math.cos(e[2]), wr])
        lo1, hi1 = -self.umax - uff, self.umax - uff
        dim = self._T.shape[0]
        lo = np.tile(lo1, dim // 2)
        hi = np.tile(hi1, dim // 2)
        x0 = None
        if self._prev is not None:
            x0 = self._prev if self.constant_control else np.concatenate([self._prev[2:], self._prev[-2:]])
        deadline = None if self.time_budget_s is None else t0 + self.time_budget_s
        res = pso_minimize(cost, lo, hi, self.rng, x0=x0, deadline=deadline, **self.pso)
        self._prev = res.x
        self.last = res
        return float(uff[0] + res.x[0]), float(uff[1] + res.x[1])
