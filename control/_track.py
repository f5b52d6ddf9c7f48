"""Closed-loop tracking of a reference trajectory by a controller on a unicycle plant."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vservo.vision import Mat, Vec

from ._mpc import MPCTracker, QPTracker, tracking_error
from ._pso import PSOTracker
from ._robot import DiffDrive
from ._trajectory import Trajectory

__all__ = ["Tracker", "TrackResult", "track", "make_tracker", "TRACKERS"]


class Tracker(Protocol):
    """What :func:`track` needs from a controller."""

    trajectory: Trajectory

    def command(self, k: int, q) -> tuple[float, float]:
        """Command (v [m/s], omega [rad/s]) at step ``k`` for the measured pose ``q`` (3,)."""

    def reset(self) -> None:
        """Forget internal state."""


TRACKERS = {"mpc": MPCTracker, "pso": PSOTracker, "qp": QPTracker}


def make_tracker(name: str, trajectory: Trajectory, **kw):
    """Controller by name: ``"mpc"`` (closed form), ``"pso"`` (PSO-MPC) or ``"qp"`` (OSQP)."""
    try:
        cls = TRACKERS[name]
    except KeyError:
        raise ValueError(f"controller: expected one of {sorted(TRACKERS)}, got {name!r}") from None
    if cls is MPCTracker:
        kw = {k: v for k, v in kw.items() if k not in ("v_max", "omega_max")}
    return cls(trajectory, **kw)


@dataclass(frozen=True, eq=False)
class TrackResult:
    """Log of a closed-loop run (N = trajectory length).

    Attributes
    ----------
    t : ndarray (N,)
        Times [s].
    q : ndarray (N, 3)
        Robot poses (x, y, phi) [m, m, rad]; ``q[k]`` is the pose when command ``k`` is computed.
    q_ref : ndarray (N, 3)
        Reference poses.
    e : ndarray (N, 3)
        Tracking errors (robot frame; heading wrapped).
    u_cmd : ndarray (N-1, 2)
        Controller output (v, omega).
    u : ndarray (N-1, 2)
        Applied command after the plant's saturation.
    step_time_s : ndarray (N-1,)
        Wall time of each ``command`` call [s].
    controller : str
    """

    t: Vec
    q: Mat
    q_ref: Mat
    e: Mat
    u_cmd: Mat
    u: Mat
    step_time_s: Vec
    controller: str = ""
    meta: dict = field(default_factory=dict, compare=False)

    @property
    def position_error(self) -> Vec:
        """|p - p_ref| per step [m], (N,)."""
        return np.hypot(*(self.q[:, :2] - self.q_ref[:, :2]).T)

    @property
    def rms_position_error_m(self) -> float:
        return float(np.sqrt(np.mean(self.position_error**2)))

    @property
    def max_position_error_m(self) -> float:
        return float(self.position_error.max())

    @property
    def rms_heading_error_rad(self) -> float:
        return float(np.sqrt(np.mean(self.e[:, 2] ** 2)))

    @property
    def step_time_us_median(self) -> float:
        return float(np.median(self.step_time_s) * 1e6)

    def max_position_error_after(self, t0: float) -> float:
        """Max position error over ``t >= t0`` [m] (steady state)."""
        return float(self.position_error[self.t >= t0].max())

    def summary(self) -> dict:
        """The ``vservo track`` JSON keys."""
        return {
            "rms_position_error_m": self.rms_position_error_m,
            "max_position_error_m": self.max_position_error_m,
            "rms_heading_error_rad": self.rms_heading_error_rad,
            "step_time_us_median": self.step_time_us_median,
            "step_time_us_max": float(np.max(self.step_time_s) * 1e6),
        }


def track(
    trajectory: Trajectory, controller: Tracker, q0=None, plant="exact", v_max: float = 1.0, omega_max: float = 15.0
) -> TrackResult:
    """Run ``controller`` in closed loop on a unicycle plant along ``trajectory``.

    Parameters
    ----------
    trajectory : Trajectory
        Reference, sampled at ``Ts``.
    controller : Tracker
        Reset before the run.
    q0 : array_like, shape (3,), optional
        Start pose; default ``trajectory.meta["q0"]`` or the first reference pose.
    plant : {"exact", "euler"} or DiffDrive
        ``"exact"``/``"euler"``: a :class:`DiffDrive` without wheel limits, with limits
        ``v_max``, ``omega_max`` and that integration; a plant object is used as given.
    v_max, omega_max : float
        Limits of the default plant [m/s, rad/s].
    """
    if isinstance(plant, str):
        if plant not in ("exact", "euler"):
            raise ValueError(f"plant: expected 'exact', 'euler' or a DiffDrive, got {plant!r}")
        plant = DiffDrive(omega_wheel_max=np.inf, v_max=v_max, omega_max=omega_max, method=plant)
    elif not isinstance(plant, DiffDrive):
        raise TypeError(f"plant: expected 'exact', 'euler' or DiffDrive, got {type(plant).__name__}")
    if q0 is None:
        q0 = trajectory.meta.get("q0", trajectory.q[0])
    q0 = np.asarray(q0, float)
    if q0.shape != (3,):
        raise ValueError(f"q0: expected shape (3,), got {q0.shape}")
    n = len(trajectory)
    Ts = trajectory.Ts
    Q = np.empty((n, 3))
    U = np.empty((n - 1, 2))
    Uc = np.empty((n - 1, 2))
    dt = np.empty(n - 1)
    controller.reset()
    q = q0.copy()
    clock = time.perf_counter
    for k in range(n - 1):
        Q[k] = q
        t0 = clock()
        v, w = controller.command(k, q)
        dt[k] = clock() - t0
        Uc[k] = v, w
        u, _ = plant.saturate((v, w))
        U[k] = u
        q = plant.step(q, u, Ts)
    Q[n - 1] = q
    qr = trajectory.q
    E = tracking_error(Q, qr)
    return TrackResult(trajectory.t.copy(), Q, qr, E, Uc, U, dt, getattr(controller, "name", type(controller).__name__))
