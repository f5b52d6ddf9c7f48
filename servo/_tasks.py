r"""Task composition: a secondary task in the null space of the main one.

Joint (command) space of dimension M: ``q_dot = (v, omega[, pan rate])`` for the unicycle, the
camera twist for a free camera. The main task has error ``e`` (K,) and Jacobian
``J = L̂ cJq`` (K, M).

**Classical projector** (redundancy, Liégeois 1977; Siciliano & Slotine 1991):

.. math:: \dot q = -\lambda J^+ e + P_e\, g,\qquad P_e = I - J^+ J

``J P_e = 0``: the secondary motion ``g`` (M,) does not change ``ė = J q̇`` at all, but
``P_e = 0`` when J has full column rank (e.g. 4 points and 3 joints): there is nothing left.

**Large projection operator** (Marey & Chaumette 2010): the main task is the *norm* of the error,
:math:`J_{\|e\|} = e^T J / \|e\|` (1, M), so

.. math:: \dot q = -\lambda \|e\|\, J_{\|e\|}^+ + P_{\|e\|}\, g,\qquad
          P_{\|e\|} = I - \frac{J^T e\, e^T J}{e^T J J^T e}

which leaves M - 1 directions free whatever the rank of J; ``e^T J P = 0``, so
:math:`\tfrac{d}{dt}\|e\| = -\lambda\|e\|` is untouched by ``g``. It is singular at ``e = 0``
and drives the norm only, so close to convergence the law switches back to the classical one:
``P_λ = w P_‖e‖ + (1 - w) P_e`` and the same blend of the main terms, with the weight ``w``
going smoothly from 1 (``|e| >= e1``) to 0 (``|e| <= e0``).

Secondary tasks (each returns ``g`` (M,), to be projected): joint-limit avoidance (the pan
joint), wheel-speed limit avoidance, visibility (the pan keeps the target centred).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from vservo.vision import Mat, Vec

__all__ = [
    "null_space_projector",
    "large_projection_operator",
    "switching_weight",
    "TaskStep",
    "RedundantLaw",
    "prioritized",
    "joint_limit_task",
    "wheel_speed_task",
    "visibility_task",
    "pan_command",
]


def null_space_projector(J, rcond: float = 1e-8) -> Mat:
    r"""Classical projector ``P_e = I - J^+ J`` (M, M) onto the null space of ``J`` (K, M).

    Rank-tolerant (singular values below ``rcond * s_max`` count as zero), so it is 0 when J has
    full column rank and the identity when J = 0.
    """
    J = np.asarray(J, dtype=float)
    M = J.shape[1]
    if J.size == 0:
        return np.eye(M)
    return np.eye(M) - np.linalg.pinv(J, rcond=rcond) @ J


def large_projection_operator(J, e) -> Mat:
    r"""``P_‖e‖ = I - J^T e e^T J / (e^T J J^T e)`` (M, M) (Marey & Chaumette 2010).

    An orthogonal projector of rank M - 1 (symmetric, idempotent), with ``e^T J P = 0``.
    Raises ``ValueError`` when ``J^T e = 0`` (at convergence, or e in the left null space of J).
    """
    J = np.asarray(J, dtype=float)
    a = J.T @ np.asarray(e, dtype=float)
    den = float(a @ a)
    if not den > 1e-300:
        raise ValueError("large_projection_operator: J^T e = 0 (the error norm's Jacobian vanishes)")
    return np.eye(J.shape[1]) - np.outer(a, a) / den


def switching_weight(norm_e: float, e0: float, e1: float) -> float:
    r"""Weight of the large projection: 0 for ``|e| <= e0``, 1 for ``|e| >= e1``, C¹ in between
    (:math:`w = \tfrac12 (1 - \cos(\pi t))`, ``t = (|e| - e0)/(e1 - e0)``)."""
    if not e1 > e0 >= 0:
        raise ValueError(f"switching_weight: expected e1 > e0 >= 0, got e0={e0!r}, e1={e1!r}")
    t = min(max((norm_e - e0) / (e1 - e0), 0.0), 1.0)
    return 0.5 * (1.0 - math.cos(math.pi * t))


@dataclass(frozen=True, eq=False)
class TaskStep:
    """What :class:`RedundantLaw` computed.

    Attributes
    ----------
    q_dot : ndarray, (M,)
        Command: main term + projected secondary term.
    q_dot_main : ndarray, (M,)
        The main term alone.
    q_dot_secondary : ndarray, (M,)
        ``P g`` (what the secondary task adds).
    P : ndarray, (M, M)
        The projector used.
    weight : float
        Share of the large projection operator (0: classical law).
    error_norm : float
        ``|e|``.
    """

    q_dot: Vec
    q_dot_main: Vec
    q_dot_secondary: Vec
    P: Mat
    weight: float
    error_norm: float


@dataclass(frozen=True)
class RedundantLaw:
    r"""Main task + a secondary task ``g`` in its null space (see the module doc).

    Parameters
    ----------
    gain : float
        λ [1/s].
    projector : {"classical", "large"}
        ``"classical"``: :math:`-\lambda J^+ e + P_e g`. ``"large"``: the norm task with
        ``P_‖e‖``, blended back to the classical law for ``|e|`` between ``e0`` and ``e1``.
    e0, e1 : float
        Switching band of the error norm (units of e).
    rcond : float
        Rank threshold of the main task's pseudo-inverse.

    Call: ``law(J, e, g=None) -> TaskStep`` with ``J`` (K, M), ``e`` (K,), ``g`` (M,) or a callable
    ``g(P, q_dot_main) -> (M,)`` (for secondary tasks that need the projector, such as
    :func:`wheel_speed_task`).
    """

    gain: float = 0.5
    projector: Literal["classical", "large"] = "classical"
    e0: float = 1e-3
    e1: float = 1e-2
    rcond: float = 1e-8

    def __post_init__(self) -> None:
        if self.projector not in ("classical", "large"):
            raise ValueError(f"projector: expected 'classical' or 'large', got {self.projector!r}")
        if not self.gain > 0:
            raise ValueError(f"gain: expected > 0, got {self.gain!r}")
        switching_weight(0.0, self.e0, self.e1)  # checks the band

    def __call__(self, J, e, g=None) -> TaskStep:
        J = np.asarray(J, dtype=float)
        e = np.asarray(e, dtype=float).reshape(-1)
        M = J.shape[1]
        norm = float(np.linalg.norm(e))
        Pe = null_space_projector(J, self.rcond)
        q_cl = -self.gain * (np.linalg.pinv(J, rcond=self.rcond) @ e)
        w = switching_weight(norm, self.e0, self.e1) if self.projector == "large" else 0.0
        if w > 0.0:
            a = J.T @ e
            den = float(a @ a)
            if den > 1e-300:
                q_norm = -self.gain * norm * norm * a / den  # -λ |e| J_|e|^+ with J_|e| = e^T J / |e|
                P = w * large_projection_operator(J, e) + (1.0 - w) * Pe
                q_main = w * q_norm + (1.0 - w) * q_cl
            else:
                w, P, q_main = 0.0, Pe, q_cl
        else:
            P, q_main = Pe, q_cl
        if g is None:
            g_v = np.zeros(M)
        elif callable(g):
            g_v = np.asarray(g(P, q_main), dtype=float).reshape(M)
        else:
            g_v = np.asarray(g, dtype=float).reshape(M)
        q2 = P @ g_v
        return TaskStep(q_main + q2, q_main, q2, P, w, norm)


def prioritized(J1, x1_dot, J2, x2_dot, rcond: float = 1e-8) -> tuple[Vec, Mat]:
    r"""Two tasks with strict priority (Nakamura; Siciliano & Slotine 1991):

    .. math:: \dot q = J_1^+ \dot x_1 + (J_2 P_1)^+ (\dot x_2 - J_2 J_1^+ \dot x_1),\quad P_1 = I - J_1^+ J_1

    Returns ``(q_dot (M,), P_1 (M, M))``; task 1 is met exactly (when feasible), task 2 as well
    as the remaining freedom allows.
    """
    J1 = np.atleast_2d(np.asarray(J1, dtype=float))
    J2 = np.atleast_2d(np.asarray(J2, dtype=float))
    q1 = _task_pinv(J1, rcond) @ np.asarray(x1_dot, dtype=float).reshape(-1)
    P1 = null_space_projector(J1, rcond)
    q2 = _task_pinv(J2 @ P1, rcond) @ (np.asarray(x2_dot, dtype=float).reshape(-1) - J2 @ q1)
    return q1 + P1 @ q2, P1


#: a task Jacobian with no entry above this has no direction to move along: its pseudo-inverse is
#: taken as 0. numpy's pinv cuts singular values relative to the largest only, so a Jacobian of
#: subnormal entries (found by the property test: 2.2e-311) inverts to inf, and 0 x inf is NaN
TINY_TASK_JACOBIAN = 1e-12


def _task_pinv(A: Mat, rcond: float) -> Mat:
    """``pinv(A)``, or 0 for a Jacobian below :data:`TINY_TASK_JACOBIAN` everywhere."""
    if not np.abs(A).max(initial=0.0) > TINY_TASK_JACOBIAN:
        return np.zeros(A.T.shape)
    return np.asarray(np.linalg.pinv(A, rcond=rcond), dtype=float)


def joint_limit_task(q, lower, upper, index, M: int, activation: float = 0.1, gain: float = 1.0) -> Vec:
    r"""Joint-limit avoidance (ViSP's ``secondaryTaskJointLimitAvoidance``), ``g`` (M,).

    For each joint value ``q[i]`` with range ``[lower, upper]`` (Δ = upper - lower), the task
    is active outside ``[lower + ρΔ, upper - ρΔ]`` (ρ = ``activation``) and pushes back
    proportionally: ``g = -gain (q - q_l0) / Δ`` there, 0 inside. ``index[i]`` is the command
    entry that moves joint i (the pan rate is entry 2 of the unicycle's command).
    """
    q = np.atleast_1d(np.asarray(q, dtype=float))
    lo = np.broadcast_to(np.asarray(lower, dtype=float), q.shape)
    hi = np.broadcast_to(np.asarray(upper, dtype=float), q.shape)
    if np.any(~(hi > lo)) or not 0.0 <= activation < 0.5:
        raise ValueError(f"joint_limit_task: expected upper > lower and 0 <= activation < 0.5, got {lower}, {upper}")
    d = hi - lo
    lo0, hi0 = lo + activation * d, hi - activation * d
    g = np.zeros(M)
    for k, i in enumerate(np.atleast_1d(index)):
        if q[k] < lo0[k]:
            g[int(i)] = -gain * (q[k] - lo0[k]) / d[k]
        elif q[k] > hi0[k]:
            g[int(i)] = -gain * (q[k] - hi0[k]) / d[k]
    return g


def wheel_speed_task(q_dot_main, W, limits, P, activation: float = 0.8, rcond: float = 1e-8) -> Vec:
    r"""Wheel-speed limit avoidance, ``g`` (M,) for the projector ``P``.

    The wheels (rows of ``W @ q_dot``, e.g. :meth:`vservo.control.DiffDrive.wheel_matrix`) faster than
    ``activation x limit`` are brought back to that speed as far as the free directions allow:
    ``g = (D W P)^+ (r - D W q̇_main)`` with ``D`` selecting the active wheels and ``r`` their
    target speeds (sign kept). ``P g = g`` for an orthogonal projector, so the main task is not
    disturbed. Zero when no wheel is active.
    """
    W = np.asarray(W, dtype=float)
    w = W @ np.asarray(q_dot_main, dtype=float)
    lim = np.broadcast_to(np.asarray(limits, dtype=float), w.shape)
    act = np.abs(w) > activation * lim
    if not act.any():
        return np.zeros(W.shape[1])
    target = np.sign(w[act]) * activation * lim[act]
    A = W[act] @ np.asarray(P, dtype=float)
    return np.asarray(P, dtype=float) @ (np.linalg.pinv(A, rcond=rcond) @ (target - w[act]))


def visibility_task(J_centre, centre, centre_star, index: int, M: int, gain: float = 1.0) -> Vec:
    r"""Visibility through one joint: keep the features' centroid at ``centre_star``.

    ``J_centre`` (M,) is the centroid's x (normalized) row ``L_xg cJq``; the joint ``index``
    (the pan rate) alone moves it back: ``g_index = -gain (x_g - x_g*) / J_centre[index]``.
    """
    J_c = np.asarray(J_centre, dtype=float).reshape(M)
    if abs(J_c[index]) < 1e-9:
        raise ValueError("visibility_task: the joint does not move the centroid (J_centre[index] = 0)")
    g = np.zeros(M)
    g[index] = -gain * (float(centre) - float(centre_star)) / J_c[index]
    return g


def pan_command(base, J2, x2_dot, pan: float, pan_limit: float, dt: float, joint_limit_gain: float = 2.0) -> Vec:
    r"""The command ``(v, omega, pan rate)`` (3,) of a robot with a pan joint: the base's command is
    the main task, a pan task runs in its null space, and the pan stays within its range.

    Main task ``J_1 = [I_2, 0]``, ``ẋ_1 = base``; the secondary task ``J_2`` (3,), ``ẋ_2`` (a
    scalar: the centroid's rate, or the pan's own rate) through :func:`prioritized`, so the pan
    rate compensates what the base does to ``x_2``. Then the pan's joint-limit avoidance
    (:func:`joint_limit_task`, outer 10 % of ``[-pan_limit, pan_limit]``) and a hard clamp: the
    pan rate never takes the joint past its limit within ``dt`` [s]. The base's entries are
    ``base`` exactly (the secondary tasks act on the pan only).
    """
    J1 = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    u, _ = prioritized(J1, base, np.asarray(J2, dtype=float).reshape(1, 3), [float(x2_dot)])
    u = u + joint_limit_task([pan], -pan_limit, pan_limit, [2], 3, 0.1, joint_limit_gain)
    u[2] = min(max(u[2], (-pan_limit - pan) / dt), (pan_limit - pan) / dt)
    u[:2] = np.asarray(base, dtype=float).reshape(2)  # exactly the main task's (no round-off from the pinv)
    return u
