r"""Estimating what the law needs but cannot measure: L̂ and the depths Z.

L̂ choices (``L_from``): ``"current"`` ``L(s, Z)``, ``"desired"`` ``L* = L(s*, Z*)``,
``"mean"`` ½(L + L*), ``"mean_pinv"`` (the pseudo-inverse is ½(L⁺ + L*⁺)), ``"given"``
(an external estimate, e.g. the Broyden update below).

Depth sources: ground truth (simulation: build features from ``P_c``), a pose estimate
(:func:`depth_from_pose`), a constant Z* (build the features with ``Z = Z*``), and an online
estimate from the known camera motion and the measured image motion
(:func:`depth_from_motion`, :class:`DepthFromMotion`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vservo.vision import SE3, Mat, Vec

__all__ = [
    "L_CHOICES",
    "broyden_update",
    "depth_from_pose",
    "depth_from_motion",
    "DepthFromMotion",
]

L_CHOICES = ("current", "desired", "mean", "mean_pinv", "given")


def broyden_update(L_hat, ds, dq, alpha: float = 1.0, eps: float = 1e-12) -> Mat:
    r"""One Broyden rank-1 update of an interaction (or robot Jacobian) estimate.

    .. math:: \hat L \leftarrow \hat L + \alpha \frac{(\Delta s - \hat L \Delta q)\,\Delta q^T}{\Delta q^T \Delta q}

    Parameters
    ----------
    L_hat : ndarray, (K, M)
        Current estimate.
    ds : ndarray, (K,)
        Measured feature change over the step.
    dq : ndarray, (M,)
        Applied motion over the step (``v_c dt`` for a free camera).
    alpha : float
        Step in (0, 1].

    Returns
    -------
    L_hat : ndarray, (K, M)
        New estimate (unchanged when ``|dq|`` is negligible).
    """
    L_hat = np.asarray(L_hat, dtype=float)
    ds = np.asarray(ds, dtype=float).reshape(-1)
    dq = np.asarray(dq, dtype=float).reshape(-1)
    n2 = float(dq @ dq)
    if n2 < eps:
        return L_hat.copy()
    return L_hat + alpha * np.outer(ds - L_hat @ dq, dq) / n2


def depth_from_pose(cTt: SE3, P_t) -> Vec:
    """Depths Z (N,) [m] of target points ``P_t`` (N, 3) given an estimated pose ``cTt``."""
    cTt = np.asarray(cTt, dtype=float)
    P = np.asarray(P_t, dtype=float).reshape(-1, 3)
    return P @ cTt[2, :3] + cTt[2, 3]


def _motion_terms(xy0, xy1, v_c, dt):
    xy0 = np.asarray(xy0, dtype=float).reshape(-1, 2)
    xy1 = np.asarray(xy1, dtype=float).reshape(-1, 2)
    v = np.asarray(v_c, dtype=float).reshape(6)
    xm, ym = 0.5 * (xy0[:, 0] + xy1[:, 0]), 0.5 * (xy0[:, 1] + xy1[:, 1])
    # translational part times 1/Z: a = [[-1, 0, x], [0, -1, y]] v
    a = np.column_stack([-v[0] + xm * v[2], -v[1] + ym * v[2]])
    # rotational part
    wx, wy, wz = v[3:]
    b = np.column_stack([xm * ym * wx - (1 + xm * xm) * wy + ym * wz, (1 + ym * ym) * wx - xm * ym * wy - xm * wz])
    xdot = (xy1 - xy0) / dt
    return np.sum(a * (xdot - b), axis=1), np.sum(a * a, axis=1)


def depth_from_motion(xy0, xy1, v_c, dt: float, min_excitation: float = 1e-12) -> Vec:
    r"""Least-squares depths from one known camera motion and the measured image motion.

    With the point kinematics :math:`\dot x = \frac{1}{Z} L_v(x) v + L_\omega(x)\omega`
    evaluated at the midpoint, :math:`1/Z = a^T(\dot x - b) / a^T a`,
    ``a = L_v v``, ``b = L_omega omega``.

    Parameters
    ----------
    xy0, xy1 : array_like, (N, 2)
        Normalized points before / after the motion.
    v_c : array_like, (6,)
        Camera twist applied during ``dt`` [m/s, rad/s] (camera frame).
    dt : float
        [s].

    Returns
    -------
    Z : ndarray, (N,)
        [m]; NaN where the translation gives no depth information (``a ≈ 0``) or Z <= 0.
    """
    num, den = _motion_terms(xy0, xy1, v_c, dt)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = np.where(den > min_excitation, num / np.where(den > 0, den, 1.0), np.nan)
        return np.where(inv_z > 0, 1.0 / inv_z, np.nan)


@dataclass(frozen=True)
class DepthFromMotion:
    """Recursive least squares of 1/Z per point over successive motions (state passed in).

    ``state = (num, den)`` arrays (N,); ``forget`` in (0, 1] discounts old steps (depths change
    as the camera moves). Use ``state = est.init(N)`` then ``state, Z = est.update(state, ...)``.
    ``Z`` falls back to ``Z_default`` [m] until the excitation ``den`` exceeds ``min_excitation``.
    """

    forget: float = 0.9
    Z_default: float = 1.0
    min_excitation: float = 1e-10

    def init(self, n: int) -> tuple[Vec, Vec]:
        return np.zeros(n), np.zeros(n)

    def update(self, state, xy0, xy1, v_c, dt: float) -> tuple[tuple[Vec, Vec], Vec]:
        num, den = _motion_terms(xy0, xy1, v_c, dt)
        num = self.forget * state[0] + num
        den = self.forget * state[1] + den
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_z = num / den
        ok = (den > self.min_excitation) & (inv_z > 0)
        Z = np.where(ok, 1.0 / np.where(ok, inv_z, 1.0), self.Z_default)
        return (num, den), Z
