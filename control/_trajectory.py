r"""Reference trajectories sampled at a fixed period, with the feedforward.

.. math::

    v_{ref} = \sqrt{\dot x_r^2 + \dot y_r^2}, \qquad
    \omega_{ref} = \frac{\dot x_r \ddot y_r - \dot y_r \ddot x_r}{\dot x_r^2 + \dot y_r^2},
    \qquad \phi_r = \operatorname{atan2}(\dot y_r, \dot x_r) \ (\text{unwrapped}).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vservo.vision import Mat, Vec

from ._io import read_csv_columns
from ._spline import CubicSpline  # scipy.interpolate costs 0.3-0.9 s of start-up: see _spline

__all__ = [
    "Trajectory",
    "figure8",
    "circle",
    "builtin_trajectory",
    "trajectory_from_samples",
    "load_trajectory_csv",
    "BUILTIN_TRAJECTORIES",
]


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A reference trajectory sampled every ``Ts``.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Times ``k * Ts`` [s].
    x, y : ndarray, shape (N,)
        Reference position in the world frame [m].
    phi : ndarray, shape (N,)
        Reference heading [rad], continuous (not wrapped).
    v, omega : ndarray, shape (N,)
        Feedforward :math:`v_{ref}` [m/s], :math:`\\omega_{ref}` [rad/s].
    a, alpha : ndarray, shape (N,)
        :math:`\\dot v_{ref}` [m/s²], :math:`\\dot\\omega_{ref}` [rad/s²].
    Ts : float
        Sampling period [s].
    name : str
        Label for logs.
    """

    t: Vec
    x: Vec
    y: Vec
    phi: Vec
    v: Vec
    omega: Vec
    a: Vec
    alpha: Vec
    Ts: float
    name: str = ""
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        n = np.shape(self.t)[0]
        for name in ("x", "y", "phi", "v", "omega", "a", "alpha"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"Trajectory.{name}: expected shape ({n},), got {np.shape(getattr(self, name))}")
        if not self.Ts > 0:
            raise ValueError(f"Trajectory.Ts: expected > 0 s, got {self.Ts!r}")

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def q(self) -> Mat:
        """Reference poses (x, y, phi), shape (N, 3)."""
        return np.column_stack([self.x, self.y, self.phi])

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` [s]."""
        return float(self.t[-1] - self.t[0])

    @classmethod
    def from_derivatives(cls, t, p, dp, ddp, dddp=None, Ts=None, name="", meta=None) -> Trajectory:
        """Build from position derivatives w.r.t. time.

        Parameters
        ----------
        t : array_like, shape (N,)
        p, dp, ddp, dddp : array_like, shape (N, 2)
            Position [m] and its 1st..3rd time derivatives (``dddp`` optional: alpha = 0).
        """
        t = np.asarray(t, float)
        p, dp, ddp = (np.asarray(a, float) for a in (p, dp, ddp))
        v2 = dp[:, 0] ** 2 + dp[:, 1] ** 2
        v = np.sqrt(v2)
        cross = dp[:, 0] * ddp[:, 1] - dp[:, 1] * ddp[:, 0]
        dot = dp[:, 0] * ddp[:, 0] + dp[:, 1] * ddp[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            omega = np.where(v2 > 1e-18, cross / v2, 0.0)
            a = np.where(v > 1e-12, dot / v, 0.0)
            if dddp is not None:
                dddp = np.asarray(dddp, float)
                c3 = dp[:, 0] * dddp[:, 1] - dp[:, 1] * dddp[:, 0]
                alpha = np.where(v2 > 1e-18, c3 / v2 - 2.0 * cross * dot / v2**2, 0.0)
            else:
                alpha = np.zeros_like(t)
        phi = np.unwrap(np.arctan2(dp[:, 1], dp[:, 0]))
        Ts = float(t[1] - t[0]) if Ts is None else float(Ts)
        return cls(t, p[:, 0].copy(), p[:, 1].copy(), phi, v, omega, a, alpha, Ts, name, dict(meta or {}))


def figure8(Ts: float = 0.033, T: float = 30.0, center=(1.1, 0.9), amplitude=0.7, period=30.0) -> Trajectory:
    """Built-in figure eight: x = 1.1 + 0.7 sin(2πt/30), y = 0.9 + 0.7 sin(4πt/30), t in [0, T].

    Samples ``t = k Ts`` for ``k = 0 .. floor(T / Ts)``. Suggested start pose (1.1, 0.8, 0).
    """
    t = np.arange(int(np.floor(T / Ts + 1e-9)) + 1) * Ts
    w = 2 * np.pi / period
    A = amplitude
    s1, c1, s2, c2 = np.sin(w * t), np.cos(w * t), np.sin(2 * w * t), np.cos(2 * w * t)
    p = np.column_stack([center[0] + A * s1, center[1] + A * s2])
    dp = np.column_stack([A * w * c1, 2 * A * w * c2])
    ddp = np.column_stack([-A * w**2 * s1, -4 * A * w**2 * s2])
    dddp = np.column_stack([-A * w**3 * c1, -8 * A * w**3 * c2])
    return Trajectory.from_derivatives(t, p, dp, ddp, dddp, Ts=Ts, name="figure8", meta={"q0": (1.1, 0.8, 0.0)})


def circle(Ts: float = 0.033, T: float = 20.0, center=(1.1, 0.9), radius=0.5, period=20.0) -> Trajectory:
    """Built-in circle, counter-clockwise, starting at ``center + (radius, 0)`` heading +y.

    Suggested start pose ``(center_x + radius - 0.05, center_y - 0.05, pi/2 - 0.2)``.
    """
    t = np.arange(int(np.floor(T / Ts + 1e-9)) + 1) * Ts
    w = 2 * np.pi / period
    R = radius
    c, s = np.cos(w * t), np.sin(w * t)
    p = np.column_stack([center[0] + R * c, center[1] + R * s])
    dp = np.column_stack([-R * w * s, R * w * c])
    ddp = np.column_stack([-R * w**2 * c, -R * w**2 * s])
    dddp = np.column_stack([R * w**3 * s, -R * w**3 * c])
    q0 = (center[0] + R - 0.05, center[1] - 0.05, np.pi / 2 - 0.2)
    return Trajectory.from_derivatives(t, p, dp, ddp, dddp, Ts=Ts, name="circle", meta={"q0": q0})


BUILTIN_TRAJECTORIES = {"figure8": figure8, "circle": circle}


def builtin_trajectory(name: str, Ts: float = 0.033) -> tuple[Trajectory, tuple[float, float, float]]:
    """``(trajectory, suggested start pose q0)`` of a built-in (``figure8`` or ``circle``)."""
    try:
        traj = BUILTIN_TRAJECTORIES[name](Ts=Ts)
    except KeyError:
        raise ValueError(f"trajectory: expected one of {sorted(BUILTIN_TRAJECTORIES)}, got {name!r}") from None
    x0, y0, phi0 = (float(a) for a in traj.meta["q0"])
    return traj, (x0, y0, phi0)


def trajectory_from_samples(t, x, y, Ts: float | None = None, name: str = "samples") -> Trajectory:
    """Fit C² splines x(t), y(t) through samples and resample at ``Ts``.

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing times [s] (N >= 4).
    x, y : array_like, shape (N,)
        Positions [m].
    Ts : float, optional
        Output period [s]; default the median sample spacing.
    """
    t = np.asarray(t, float)
    if t.ndim != 1 or t.size < 4:
        raise ValueError(f"t: expected at least 4 samples, got shape {t.shape}")
    bad = np.flatnonzero(~(np.diff(t) > 0))
    if bad.size:
        raise ValueError(
            f"t: expected strictly increasing times, got t[{bad[0] + 1}]={t[bad[0] + 1]!r} after {t[bad[0]]!r}"
        )
    P = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
    cs = CubicSpline(t, P, axis=0, bc_type="not-a-knot")
    Ts = float(np.median(np.diff(t))) if Ts is None else float(Ts)
    if not Ts > 0:
        raise ValueError(f"Ts: expected > 0 s, got {Ts!r}")
    tk = t[0] + np.arange(int(np.floor((t[-1] - t[0]) / Ts + 1e-9)) + 1) * Ts
    dp = cs(tk, 1)
    traj = Trajectory.from_derivatives(tk - tk[0], cs(tk), dp, cs(tk, 2), cs(tk, 3), Ts=Ts, name=name)
    # near standstill (e.g. a profile starting or ending at rest) the spline's direction is
    # noise: hold the heading of the nearest sample that moves, with no rotation
    slow = traj.v < 1e-3 * max(float(traj.v.max()), 1e-12)
    phi, omega, alpha = traj.phi.copy(), traj.omega.copy(), traj.alpha.copy()
    if slow.any() and not slow.all():
        good = np.flatnonzero(~slow)
        near = good[np.clip(np.searchsorted(good, np.flatnonzero(slow)), 0, good.size - 1)]
        prev = good[np.clip(np.searchsorted(good, np.flatnonzero(slow)) - 1, 0, good.size - 1)]
        idx = np.flatnonzero(slow)
        pick = np.where(np.abs(near - idx) <= np.abs(prev - idx), near, prev)
        phi[slow] = traj.phi[pick]
        omega[slow] = 0.0
        alpha[slow] = 0.0
    meta = {"q0": (float(P[0, 0]), float(P[0, 1]), float(phi[0]))}
    return Trajectory(traj.t, traj.x, traj.y, phi, traj.v, omega, traj.a, alpha, Ts, name, meta)


def load_trajectory_csv(file, Ts: float | None = None) -> Trajectory:
    """Reference trajectory from a CSV with columns ``t,x,y`` (e.g. ``vservo profile --out``)."""
    cols = read_csv_columns(file, ("t", "x", "y"), min_rows=4)
    try:
        return trajectory_from_samples(cols["t"], cols["x"], cols["y"], Ts=Ts, name=str(file))
    except ValueError as exc:
        raise ValueError(f"{file}: {exc}") from None
