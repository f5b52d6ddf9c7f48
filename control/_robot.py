r"""Unicycle kinematics and the differential drive.

State ``q = (x, y, phi)`` [m, m, rad] in the world frame, command ``(v, omega)`` [m/s, rad/s]:

.. math::

    \dot x = v \cos\phi, \quad \dot y = v \sin\phi, \quad \dot\phi = \omega .

Under a constant command over :math:`T_s` the robot moves on an arc (exact integration):

.. math::

    \Delta p = v T_s \,\mathrm{sinc}(\omega T_s / 2)
    \begin{pmatrix}\cos(\phi + \omega T_s/2)\\ \sin(\phi + \omega T_s/2)\end{pmatrix},
    \quad \Delta\phi = \omega T_s,

with :math:`\mathrm{sinc}(x) = \sin x / x` (no division by zero for straight motion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vservo.vision import Mat, Vec

__all__ = ["unicycle_step", "Unicycle", "DiffDrive", "unicycle_jacobian"]


def unicycle_step(q, v, omega, Ts: float, method: str = "exact"):
    """Integrate the unicycle over ``Ts`` under constant ``(v, omega)``.

    Parameters
    ----------
    q : array_like, shape (3,) or (N, 3)
        Pose(s) (x, y, phi) [m, m, rad].
    v, omega : float or array_like, shape (N,)
        Linear [m/s] and angular [rad/s] velocity.
    Ts : float
        Step [s].
    method : {"exact", "euler"}
        ``"exact"``: arc integration; ``"euler"``: one explicit Euler step.

    Returns
    -------
    ndarray, same shape as ``q``
        Pose after ``Ts``; the heading is not wrapped (continuous).
    """
    q = np.asarray(q, dtype=float)
    x, y, phi = q[..., 0], q[..., 1], q[..., 2]
    if method == "exact":
        half = 0.5 * omega * Ts
        d = v * Ts * np.sinc(half / np.pi)
        ang = phi + half
    elif method == "euler":
        d = v * Ts
        ang = phi
    else:
        raise ValueError(f"method: expected 'exact' or 'euler', got {method!r}")
    return np.stack([x + d * np.cos(ang), y + d * np.sin(ang), phi + omega * Ts], axis=-1)


@dataclass(frozen=True)
class Unicycle:
    """Unicycle plant with symmetric command limits.

    Attributes
    ----------
    v_max : float
        :math:`|v| \\le v_{max}` [m/s].
    omega_max : float
        :math:`|\\omega| \\le \\omega_{max}` [rad/s].
    method : {"exact", "euler"}
        Integration of :meth:`step`.
    """

    v_max: float = np.inf
    omega_max: float = np.inf
    method: str = "exact"

    def saturate(self, v: float, omega: float) -> tuple[float, float]:
        """Clip each command to its limit (independently) [m/s, rad/s]."""
        return float(np.clip(v, -self.v_max, self.v_max)), float(np.clip(omega, -self.omega_max, self.omega_max))

    def step(self, q, v: float, omega: float, Ts: float) -> Vec:
        """Saturate the command, then integrate over ``Ts`` [s]; returns the new pose (3,)."""
        v, omega = self.saturate(v, omega)
        return unicycle_step(q, v, omega, Ts, self.method)


@dataclass(frozen=True)
class DiffDrive:
    r"""Differential-drive robot: two wheels of radius ``r`` at distance ``b``.

    .. math::

        \omega_{R,L} = \frac{v \pm \omega b/2}{r}, \qquad
        |v| + |\omega| \tfrac{b}{2} \le r\, \omega_{w,max} .

    Attributes
    ----------
    r : float
        Wheel radius [m].
    b : float
        Track width, distance between the wheel contact points [m] (full base; b/2 each side).
    omega_wheel_max : float
        Wheel speed limit [rad/s].
    method : {"exact", "euler"}
        Integration of :meth:`step`.
    """

    r: float = 0.033
    b: float = 0.16
    omega_wheel_max: float = 30.0
    method: str = "exact"

    def __post_init__(self):
        for name in ("r", "b", "omega_wheel_max"):
            val = getattr(self, name)
            if not (np.isfinite(val) and val > 0) and not (name == "omega_wheel_max" and val == np.inf):
                raise ValueError(f"DiffDrive.{name}: expected a positive number, got {val!r}")

    @property
    def v_wheel_max(self) -> float:
        """Top straight-line speed :math:`r\\,\\omega_{w,max}` [m/s]."""
        return self.r * self.omega_wheel_max

    def wheel_speeds(self, v, omega):
        """Wheel angular speeds ``(omega_R, omega_L)`` [rad/s] for ``(v, omega)``."""
        return (v + 0.5 * self.b * omega) / self.r, (v - 0.5 * self.b * omega) / self.r

    def from_wheels(self, omega_R, omega_L):
        """``(v, omega)`` [m/s, rad/s] from wheel speeds [rad/s]."""
        return 0.5 * self.r * (omega_R + omega_L), self.r * (omega_R - omega_L) / self.b

    def v_limit(self, kappa):
        """Largest speed [m/s] on curvature ``kappa`` [1/m]: :math:`r\\omega_{w,max}/(1 + |\\kappa| b/2)`."""
        return self.v_wheel_max / (1.0 + 0.5 * self.b * np.abs(kappa))

    def saturate(self, v: float, omega: float) -> tuple[float, float]:
        """Scale both wheel speeds by one factor so neither exceeds the limit.

        The ratio ``omega / v`` (the curvature) is kept.
        """
        wR, wL = self.wheel_speeds(v, omega)
        m = max(abs(wR), abs(wL))
        if m > self.omega_wheel_max:
            s = self.omega_wheel_max / m
            return float(v * s), float(omega * s)
        return float(v), float(omega)

    def step(self, q, v: float, omega: float, Ts: float) -> Vec:
        """Saturate at the wheels, then integrate over ``Ts`` [s]; returns the new pose (3,)."""
        v, omega = self.saturate(v, omega)
        return unicycle_step(q, v, omega, Ts, self.method)


def unicycle_jacobian() -> Mat:
    """``rJq`` (6, 2): maps ``(v, omega)`` to the robot body twist (vx, vy, vz, wx, wy, wz).

    ``v`` along ``x_r``, ``omega`` about ``z_r``. The camera Jacobian is ``cJq = cVr @ rJq``.
    """
    J = np.zeros((6, 2))
    J[0, 0] = 1.0
    J[5, 1] = 1.0
    return J
