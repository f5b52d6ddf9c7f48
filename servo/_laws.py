r"""Control laws: frozen callable configs; any state is passed in explicitly.

Error convention ``e = s - s*``; imposing :math:`\dot e = -\lambda e` gives

.. math:: \dot q = -\lambda\,(\hat L\,{}^cJ_q)^+ e

with ``cJq`` the robot Jacobian (identity for a free camera). Every call returns a
:class:`ServoStep` carrying the error, L, L̂, the command and the stability margin
(smallest eigenvalue of the symmetric part of :math:`J \hat J^+` (K <= M) or
:math:`\hat J^+ J` (K > M), ``J = L cJq``); a :class:`StabilityWarning` is issued when the
margin is <= 0.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.linalg import lapack

from vservo.vision import SE3, Mat, Vec, inv_T, wrap_angle

from ._errors import SingularInteraction, StabilityWarning
from ._estimation import L_CHOICES
from ._features import FeatureSet, Hybrid25DFeature, PoseFeature

__all__ = [
    "ServoStep",
    "AdaptiveGain",
    "pinv_checked",
    "stability_margin",
    "continuous_start",
    "IBVS",
    "PBVS",
    "Hybrid25D",
    "PosturePBVS",
    "SwitchingIBVSPBVS",
    "robot_pose_error",
    "posture_command",
]


@dataclass(frozen=True, eq=False)
class ServoStep:
    """What a law computed at one step.

    Attributes
    ----------
    e : ndarray, (K,)
        Error ``s - s*`` (weighted, valid features only).
    L : ndarray, (K, 6)
        Interaction matrix at the current features (current depths).
    L_hat : ndarray, (K, 6)
        The estimate used by the law (for ``mean_pinv``: ½(L + L*), the pinv is averaged).
    q_dot : ndarray, (M,)
        Command (after the continuous-start term, before saturation) [robot units].
    q_dot_law : ndarray, (M,)
        The plain law's command (store the first one as ``q_dot0`` for the continuous start).
    margin : float
        Stability margin (see module doc); NaN where not defined.
    gain : float
        λ used at this step.
    error_norm : float
        ``|e|``.
    converged : bool
        ``error_norm < stop_error`` of the law.
    mode : str
        Which law produced the command (``"ibvs"``, ``"pbvs"``, ...).
    """

    e: Vec
    L: Mat
    L_hat: Mat
    q_dot: Vec
    q_dot_law: Vec
    margin: float
    gain: float
    error_norm: float
    converged: bool
    mode: str = "ibvs"


@dataclass(frozen=True)
class AdaptiveGain:
    r"""Gain decreasing with the error norm x = |e|:

    .. math:: \lambda(x) = (\lambda_0 - \lambda_\infty)\,e^{-\lambda'_0 x/(\lambda_0 - \lambda_\infty)} + \lambda_\infty

    ``l0`` = λ(0) (high, near convergence), ``linf`` = λ(∞), ``slope`` = λ'₀ = -dλ/dx at 0.
    """

    l0: float
    linf: float
    slope: float

    def __post_init__(self) -> None:
        if not (self.l0 > self.linf > 0 and self.slope > 0):
            raise ValueError(
                f"AdaptiveGain: expected l0 > linf > 0 and slope > 0, got {self.l0}, {self.linf}, {self.slope}"
            )

    def __call__(self, x: float) -> float:
        d = self.l0 - self.linf
        return d * math.exp(-self.slope * x / d) + self.linf


def _gain(gain, x: float) -> float:
    return float(gain(x)) if callable(gain) else float(gain)


def pinv_checked(J, rcond: float = 1e-8) -> Mat:
    r"""Moore-Penrose pseudo-inverse (M, K) of ``J`` (K, M) with a rank check.

    Raises
    ------
    SingularInteraction
        When a singular value is below ``rcond * s_max`` (or ``J`` is empty / not finite); the
        exception carries the singular values, the rank and the matrix.
    """
    J = np.asarray(J, dtype=float)
    if J.size == 0 or not np.all(np.isfinite(J)):
        raise SingularInteraction("interaction matrix is empty or not finite", np.zeros(0), 0, min(J.shape), J)
    # LAPACK's divide-and-conquer SVD directly: numpy's wrapper costs more than the 8x6 SVD
    U, S, Vt, info = lapack.dgesdd(J, full_matrices=0)
    if info != 0:
        U, S, Vt = np.linalg.svd(J, full_matrices=False)  # did not converge: numpy's fallback path
    rank = int(np.sum(rcond * S[0] < S)) if S[0] > 0 else 0
    if rank < min(J.shape):
        raise SingularInteraction(
            f"interaction matrix {J.shape} has rank {rank} < {min(J.shape)} "
            f"(singular values {np.array2string(S, precision=3)})",
            S,
            rank,
            min(J.shape),
            J,
        )
    return (Vt.T / S) @ U.T


def stability_margin(J, J_hat_pinv) -> float:
    r"""Smallest eigenvalue of sym(J Ĵ⁺) (K <= M) or sym(Ĵ⁺ J) (K > M)."""
    J = np.asarray(J, dtype=float)
    P = J @ J_hat_pinv if J.shape[0] <= J.shape[1] else J_hat_pinv @ J
    return float(np.linalg.eigvalsh(0.5 * (P + P.T))[0])


def continuous_start(q_dot_law, q_dot0, t: float, mu: float) -> Vec:
    r"""Mansard & Chaumette's continuous start: :math:`\dot q = \dot q_{law} - e^{-\mu t}\dot q_{law}(0)`.

    Zero command at ``t = 0`` whatever the initial error; the term vanishes with rate ``mu`` [1/s].
    """
    return np.asarray(q_dot_law, dtype=float) - math.exp(-mu * t) * np.asarray(q_dot0, dtype=float)


@dataclass(frozen=True)
class IBVS:
    r"""Image-based law :math:`\dot q = -\lambda (\hat L\,{}^cJ_q)^+ e` on any :class:`FeatureSet`.

    Parameters
    ----------
    gain : float or AdaptiveGain
        λ [1/s], or a callable of ``|e|``.
    L_from : {"current", "desired", "mean", "mean_pinv", "given"}
        Which L̂ (``"given"``: pass ``L_hat=`` to the call, e.g. a Broyden estimate).
    stop_error : float
        The stop criterion: ``ServoStep.converged`` is ``|e| < stop_error``.
    mu : float
        Continuous-start rate [1/s] (0: off). Pass ``t`` and ``q_dot0`` to the call.
    rcond : float
        Relative singular-value threshold of the rank check.
    warn_margin : bool
        Issue a :class:`StabilityWarning` when the margin is <= 0.

    Call
    ----
    ``law(s, s_star, cJq=None, *, L_hat=None, L_true=None, t=None, q_dot0=None) -> ServoStep``

    ``cJq`` (6, M): robot Jacobian (None: free camera, M = 6). ``L_true`` (K, 6): the true
    interaction matrix used for the margin when known (default: ``s.interaction()``).
    """

    gain: float | AdaptiveGain = 0.5
    L_from: Literal["current", "desired", "mean", "mean_pinv", "given"] = "current"
    stop_error: float = 1e-3
    mu: float = 0.0
    rcond: float = 1e-8
    warn_margin: bool = True
    mode: str = field(default="ibvs", repr=False)

    def __post_init__(self) -> None:
        if self.L_from not in L_CHOICES:
            raise ValueError(f"L_from: expected one of {L_CHOICES}, got {self.L_from!r}")
        if not callable(self.gain) and not self.gain > 0:
            raise ValueError(f"gain: expected > 0, got {self.gain!r}")

    def _check(self, s: FeatureSet) -> None:
        pass

    def __call__(
        self,
        s: FeatureSet,
        s_star: FeatureSet,
        cJq=None,
        *,
        L_hat=None,
        L_true=None,
        t: float | None = None,
        q_dot0=None,
    ) -> ServoStep:
        self._check(s)
        mask = s.joint_mask(s_star)
        e = s.error(s_star, mask)
        L = s.interaction(mask)
        J_of = (lambda M: M) if cJq is None else (lambda M: M @ cJq)
        if self.L_from == "current":
            Lh = L
        elif self.L_from == "desired":
            Lh = s_star.interaction(mask)
        elif self.L_from in ("mean", "mean_pinv"):
            Lh = 0.5 * (L + s_star.interaction(mask))
        else:
            if L_hat is None:
                raise ValueError("L_hat: required when L_from='given'")
            Lh = np.asarray(L_hat, dtype=float)
            if Lh.shape != L.shape:
                raise ValueError(f"L_hat: expected shape {L.shape}, got {Lh.shape}")
        if self.L_from == "mean_pinv":
            Jp = 0.5 * (pinv_checked(J_of(L), self.rcond) + pinv_checked(J_of(s_star.interaction(mask)), self.rcond))
        else:
            Jp = pinv_checked(J_of(Lh), self.rcond)
        norm = math.sqrt(float(np.dot(e, e)))
        lam = _gain(self.gain, norm)
        q_law = -lam * (Jp @ e)
        q = q_law
        if self.mu > 0 and t is not None:
            q = continuous_start(q_law, q_law if q_dot0 is None else q_dot0, t, self.mu)
        if L_true is None and Lh is L and self.L_from == "current":
            # J Ĵ⁺ with Ĵ = J of full rank (pinv_checked passed) is the identity (K <= M), as is
            # Ĵ⁺ J (K > M): the margin is exactly 1, no eigenvalue problem to solve.
            margin = 1.0
        else:
            margin = stability_margin(J_of(L if L_true is None else np.asarray(L_true, dtype=float)), Jp)
        if self.warn_margin and not margin > 0:
            warnings.warn(
                f"{self.mode}: stability margin {margin:.3g} <= 0 (L L̂⁺ not positive)", StabilityWarning, stacklevel=2
            )
        return ServoStep(e, L, Lh, q, q_law, margin, lam, norm, norm < self.stop_error, self.mode)


@dataclass(frozen=True)
class PBVS(IBVS):
    r"""Position-based law on :class:`PoseFeature` ``(t, θu)`` (free camera: ``cJq = None``).

    With ``kind="cdTc"`` and ``L_from="current"`` the law is
    :math:`v = -\lambda R^T t,\ \omega = -\lambda\theta u`: the camera centre moves on a
    straight line to the goal. With a robot Jacobian (6, M) the 6-D law is projected by the
    pseudo-inverse (least squares); for a unicycle prefer :class:`PosturePBVS`.
    """

    mode: str = field(default="pbvs", repr=False)

    def _check(self, s: FeatureSet) -> None:
        if not all(isinstance(f, PoseFeature) for f in s.features):
            raise TypeError("PBVS: s must hold PoseFeature features")


@dataclass(frozen=True)
class Hybrid25D(IBVS):
    r"""2½-D visual servoing (Malis, Chaumette & Boudet 1999) on :class:`Hybrid25DFeature`.

    ``s = (x, y, log(Z/Z*), θu)``; θu of ``cdRc`` and Z/Z* come from the homography between
    the current and reference images (build with :meth:`Hybrid25DFeature.from_homography`).
    The 6x6 L is block upper-triangular and invertible for Z > 0: the rotation converges as in
    PBVS and the point moves on a straight line in the image.
    """

    mode: str = field(default="hybrid", repr=False)

    def _check(self, s: FeatureSet) -> None:
        if not any(isinstance(f, Hybrid25DFeature) for f in s.features):
            raise TypeError("Hybrid25D: s must hold a Hybrid25DFeature")


def robot_pose_error(cdTc: SE3, rTc: SE3) -> tuple[float, float, float]:
    """Current robot posture (x, y, phi) in the desired robot frame, from ``cdTc`` and the mount.

    ``rdTr = rTc @ cdTc @ inv(rTc)`` (fixed mount); returns its planar part [m, m, rad].
    """
    rTc = np.asarray(rTc, dtype=float)
    rdTr = rTc @ np.asarray(cdTc, dtype=float) @ inv_T(rTc)
    return float(rdTr[0, 3]), float(rdTr[1, 3]), math.atan2(rdTr[1, 0], rdTr[0, 0])


def posture_command(x: float, y: float, phi: float, gamma=0.5, k=1.0, h=1.0) -> tuple[float, float]:
    r"""Aicardi et al. (1995) posture law: ``(v, ω)`` from the robot pose ``(x, y, φ)`` in the goal frame.

    ``ρ = |(x, y)|``, ``θ = atan2(-y, -x)``, ``α = θ - φ``;
    :math:`v = \gamma\cos\alpha\,\rho`,
    :math:`\omega = k\alpha + \gamma\frac{\cos\alpha\sin\alpha}{\alpha}(\alpha + h\theta)`.
    """
    rho = math.hypot(x, y)
    theta = math.atan2(-y, -x) if rho > 1e-12 else 0.0
    alpha = wrap_angle(theta - phi)
    sinc = math.sin(alpha) / alpha if abs(alpha) > 1e-9 else 1.0
    return gamma * math.cos(alpha) * rho, k * alpha + gamma * math.cos(alpha) * sinc * (alpha + h * theta)


@dataclass(frozen=True, eq=False)
class PosturePBVS:
    r"""PBVS for the unicycle: the estimated pose error drives a posture controller.

    Aicardi, Casalino, Bicchi & Balestrino (1995), polar coordinates of the current robot in
    the goal frame: distance ``ρ``, ``θ = atan2(-y, -x)`` and ``α = θ - φ``:

    .. math:: v = \gamma\cos\alpha\,\rho,\qquad
              \omega = k\alpha + \gamma\frac{\cos\alpha\sin\alpha}{\alpha}(\alpha + h\theta)

    Globally converging (Lyapunov) for γ, k, h > 0, driving forward.

    Call: ``law(s, s_star, cJq=None) -> ServoStep`` with ``s`` a :class:`FeatureSet` of one
    ``PoseFeature`` of kind ``cdTc``; ``rTc`` (the mount) is part of the config. ``e`` in the
    step is the posture error (x, y, φ); L, L_hat are empty and margin is NaN (not defined for
    this law).
    """

    rTc: SE3
    gamma: float = 0.5
    k: float = 1.0
    h: float = 1.0
    stop_error: float = 1e-3

    def __call__(self, s: FeatureSet, s_star: FeatureSet | None = None, cJq=None, **_) -> ServoStep:
        f = s.features[0]
        if not isinstance(f, PoseFeature) or f.kind != "cdTc":
            raise TypeError("PosturePBVS: s must hold one PoseFeature of kind 'cdTc'")
        cdTc = np.eye(4)
        cdTc[:3, :3] = f.R
        cdTc[:3, 3] = f.t
        x, y, phi = robot_pose_error(cdTc, self.rTc)
        q = np.array(posture_command(x, y, phi, self.gamma, self.k, self.h))
        e = np.array([x, y, phi])
        n = float(np.linalg.norm(e))
        return ServoStep(
            e, np.zeros((0, 6)), np.zeros((0, 6)), q, q.copy(), math.nan, self.gamma, n, n < self.stop_error, "posture"
        )


@dataclass(frozen=True)
class SwitchingIBVSPBVS:
    r"""Switch between IBVS and PBVS with hysteresis.

    Criterion (stated): in IBVS mode, switch to PBVS when the IBVS command would make the
    camera **retreat** along its optical axis faster than ``retreat_enter`` [m/s]
    (``v_z < -retreat_enter``) or a point is closer than ``border_enter_px`` to the image
    border. In PBVS mode, return to IBVS only when both hold with margin: ``v_z >= -retreat_exit``
    (``retreat_exit < retreat_enter``) and every point is farther than ``border_exit_px``
    (> ``border_enter_px``). Free camera only (v_z is the camera twist).

    Call: ``law(s, s_star, pose, pose_star, *, mode, border_px=inf) -> ServoStep`` where
    ``pose``/``pose_star`` are PoseFeature sets, ``mode`` the previous mode ("ibvs"/"pbvs") and
    ``border_px`` the smallest distance of a point to the border [px]. The returned step's
    ``mode`` is the one to pass next time. In PBVS mode the step's ``e``/``L``/``margin`` are
    PBVS's, while ``error_norm``/``converged`` always refer to the image error (stop criterion).
    """

    ibvs: IBVS = field(default_factory=IBVS)
    pbvs: PBVS = field(default_factory=PBVS)
    retreat_enter: float = 0.02
    retreat_exit: float = 0.005
    border_enter_px: float = 10.0
    border_exit_px: float = 30.0

    def __post_init__(self) -> None:
        if not (self.retreat_exit < self.retreat_enter and self.border_exit_px > self.border_enter_px):
            raise ValueError(
                "SwitchingIBVSPBVS: hysteresis needs retreat_exit < retreat_enter and border_exit_px > border_enter_px"
            )

    def __call__(
        self, s, s_star, pose, pose_star, *, mode: str = "ibvs", border_px: float = math.inf, cJq=None
    ) -> ServoStep:
        step_i = self.ibvs(s, s_star, cJq)
        vz = float(step_i.q_dot[2])
        if mode == "ibvs":
            switch = vz < -self.retreat_enter or border_px < self.border_enter_px
            new = "pbvs" if switch else "ibvs"
        else:
            back = vz >= -self.retreat_exit and border_px > self.border_exit_px
            new = "ibvs" if back else "pbvs"
        if new == "ibvs":
            return step_i
        step_p = self.pbvs(pose, pose_star, cJq)
        return ServoStep(
            step_p.e,
            step_p.L,
            step_p.L_hat,
            step_p.q_dot,
            step_p.q_dot_law,
            step_p.margin,
            step_p.gain,
            step_i.error_norm,
            step_i.converged,
            "pbvs",
        )
