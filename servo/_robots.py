r"""Robots that carry the camera: the free-flying camera and the unicycle with a camera mount.

Frames: world ``w`` (z up), robot ``r`` (x forward, y left, z up), camera ``c`` (OpenCV).
A robot maps its joint velocities ``q_dot`` (M,) to the camera twist
:math:`v_c = {}^cJ_q \dot q` (camera frame), so the robot interaction matrix is
``L @ cJq`` (K x M).

Unicycle: ``q = (x, y, phi)`` [m, m, rad] (plus the pan angle [rad] with a pan joint),
command ``u = (v, omega)`` [m/s, rad/s] (plus the pan rate [rad/s]).

.. math:: {}^cJ_q = {}^cV_r\,{}^rJ_q,\qquad {}^cV_r = \mathrm{twist\_transform}({}^rT_c^{-1}),
          \qquad {}^rJ_q = [e_1, e_6]

A forward-looking camera (no tilt) has camera z = robot x, camera x = -robot y,
camera y = -robot z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vservo.vision import SE3, Camera, Mat, Vec, as_pose, exp_twist, inv_T, make_T, rot_y, rot_z, twist_transform

from ._errors import FeatureLost

__all__ = [
    "R_ROBOT_CAMERA_FORWARD",
    "camera_mount",
    "unicycle_rJq",
    "unicycle_jacobian",
    "wheel_speeds",
    "saturate",
    "FreeCamera",
    "Unicycle",
    "visibility",
    "check_visibility",
]

#: ``rRc`` of a forward-looking camera: columns are the camera axes in the robot frame.
R_ROBOT_CAMERA_FORWARD = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def camera_mount(offset=(0.0, 0.0, 0.0), tilt: float = 0.0, yaw: float = 0.0) -> SE3:
    """Camera pose ``rTc`` (4, 4) on the robot.

    Parameters
    ----------
    offset : array_like, (3,)
        Camera centre in the robot frame [m] (x forward, y left, z up).
    tilt : float
        Downward pitch of the optical axis [rad] (positive looks down).
    yaw : float
        Rotation of the optical axis about robot z [rad] (positive looks left).
    """
    R = rot_z(yaw) @ rot_y(tilt) @ R_ROBOT_CAMERA_FORWARD
    return make_T(R, np.asarray(offset, dtype=float).reshape(3))


def unicycle_rJq() -> Mat:
    """``rJq`` (6, 2): (v, omega) -> robot body twist (v along x_r, omega about z_r)."""
    J = np.zeros((6, 2))
    J[0, 0] = 1.0
    J[5, 1] = 1.0
    return J


def unicycle_jacobian(rTc: SE3, pan: float | None = None, rTp: SE3 | None = None) -> Mat:
    r"""Camera Jacobian ``cJq`` of a unicycle carrying a camera at ``rTc``.

    Parameters
    ----------
    rTc : ndarray, (4, 4)
        Camera pose in the robot frame (at pan = 0 when a pan joint is used).
    pan : float, optional
        Pan angle [rad]. When given, the result is (6, 3) with the pan rate as third input.
    rTp : ndarray, (4, 4), optional
        Pan joint frame in the robot frame (joint axis = its z). Default: a vertical axis through
        the camera centre.

    Returns
    -------
    cJq : ndarray, (6, 2) or (6, 3)
        Maps (v [m/s], omega [rad/s][, pan rate rad/s]) to the camera twist (camera frame).
    """
    rTc = as_pose(rTc, "rTc")
    if pan is None:
        return twist_transform(inv_T(rTc)) @ unicycle_rJq()
    rTp = _default_rTp(rTc) if rTp is None else as_pose(rTp, "rTp")
    pTc = inv_T(rTp) @ rTc
    rTc_pan = rTp @ make_T(rot_z(pan)) @ pTc
    J = np.zeros((6, 3))
    J[:, :2] = twist_transform(inv_T(rTc_pan)) @ unicycle_rJq()
    J[:, 2] = twist_transform(inv_T(pTc))[:, 5]
    return J


def _default_rTp(rTc: SE3) -> SE3:
    return make_T(np.eye(3), rTc[:3, 3])


def wheel_speeds(v: float, omega: float, wheel_radius: float, wheel_base: float) -> tuple[float, float]:
    """Differential drive: ``(omega_R, omega_L) = ((v + omega b/2)/r, (v - omega b/2)/r)`` [rad/s]."""
    return (v + omega * wheel_base / 2.0) / wheel_radius, (v - omega * wheel_base / 2.0) / wheel_radius


def saturate(q_dot, limits, W=None) -> tuple[Vec, float]:
    r"""Scale the whole velocity vector so that every limit holds (direction kept).

    Parameters
    ----------
    q_dot : array_like, (M,)
        Command.
    limits : array_like, (P,) or scalar
        Bounds on ``|W @ q_dot|`` (> 0; ``inf`` for none).
    W : array_like, (P, M), optional
        Map to the limited quantities (e.g. wheel speeds); identity by default.

    Returns
    -------
    q_dot : ndarray, (M,)
        ``q_dot / max(1, max_i |W q_dot|_i / limit_i)``.
    scale : float
        The factor applied (1 when no limit is hit).
    """
    q = np.asarray(q_dot, dtype=float).reshape(-1)
    y = q if W is None else np.asarray(W, dtype=float) @ q
    lim = np.broadcast_to(np.asarray(limits, dtype=float), y.shape)
    if np.any(~(lim > 0)):
        raise ValueError(f"limits: expected values > 0, got {np.asarray(limits).tolist()}")
    ratio = float(np.max(np.abs(y) / lim)) if y.size else 0.0
    if ratio > 1.0:
        return q / ratio, 1.0 / ratio
    return q.copy(), 1.0


@dataclass(frozen=True)
class FreeCamera:
    """Free-flying camera: 6 DOF, ``q_dot = v_c``, state ``wTc`` integrated with the exp map.

    Parameters
    ----------
    max_linear, max_angular : float
        Optional speed bounds [m/s], [rad/s] applied by :meth:`saturate` (whole-vector scaling).
    """

    max_linear: float = math.inf
    max_angular: float = math.inf
    dof: int = 6

    def jacobian(self, state=None) -> Mat:
        """``cJq`` = I (6, 6)."""
        return np.eye(6)

    def camera_pose(self, wTc: SE3) -> SE3:
        return np.asarray(wTc, dtype=float)

    def saturate(self, q_dot) -> tuple[Vec, float]:
        """Scale the twist so that ``|v| <= max_linear`` and ``|w| <= max_angular``."""
        q = np.asarray(q_dot, dtype=float).reshape(6)
        r = max(float(np.linalg.norm(q[:3])) / self.max_linear, float(np.linalg.norm(q[3:])) / self.max_angular, 1.0)
        return q / r, 1.0 / r

    def step(self, wTc: SE3, q_dot, dt: float) -> SE3:
        """Exact integration: ``wTc @ exp_twist(v_c dt)``."""
        return np.asarray(wTc, dtype=float) @ exp_twist(np.asarray(q_dot, dtype=float) * dt)


@dataclass(frozen=True)
class Unicycle:
    """Differential-drive robot carrying a camera at ``rTc``, optionally on a pan joint.

    Parameters
    ----------
    rTc : ndarray, (4, 4)
        Camera pose in the robot frame (at pan = 0); see :func:`camera_mount`.
    wheel_radius, wheel_base : float
        [m].
    max_wheel_speed : float
        [rad/s]; commands are scaled as a whole so both wheels stay within it.
    pan : bool
        With a pan joint: state ``(x, y, phi, pan)``, command ``(v, omega, pan_rate)``.
    max_pan_rate : float
        [rad/s].
    rTp : ndarray, (4, 4), optional
        Pan joint frame (axis = its z); default a vertical axis through the camera centre.
    """

    rTc: SE3 = field(default_factory=lambda: camera_mount((0.0, 0.0, 0.3)))
    wheel_radius: float = 0.05
    wheel_base: float = 0.3
    max_wheel_speed: float = 10.0
    pan: bool = False
    max_pan_rate: float = 1.0
    rTp: SE3 | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "rTc", as_pose(self.rTc, "rTc"))
        for name in ("wheel_radius", "wheel_base", "max_wheel_speed", "max_pan_rate"):
            if not getattr(self, name) > 0:
                raise ValueError(f"Unicycle.{name}: expected > 0, got {getattr(self, name)!r}")
        if self.rTp is None:
            object.__setattr__(self, "rTp", _default_rTp(self.rTc))
        else:
            object.__setattr__(self, "rTp", as_pose(self.rTp, "rTp"))

    @property
    def dof(self) -> int:
        return 3 if self.pan else 2

    def _q(self, q) -> Vec:
        q = np.asarray(q, dtype=float).reshape(-1)
        n = 4 if self.pan else 3
        if q.shape != (n,):
            raise ValueError(f"q: expected shape ({n},) (x, y, phi{', pan' if self.pan else ''}), got {q.shape}")
        return q

    def robot_pose(self, q) -> SE3:
        """``wTr`` (4, 4) of the planar state."""
        q = self._q(q)
        return make_T(rot_z(q[2]), [q[0], q[1], 0.0])

    def mount(self, q) -> SE3:
        """``rTc`` at the current pan angle."""
        q = self._q(q)
        if not self.pan:
            return self.rTc
        rTp = as_pose(self.rTp, "rTp")
        return rTp @ make_T(rot_z(q[3])) @ inv_T(rTp) @ self.rTc

    def camera_pose(self, q) -> SE3:
        """``wTc`` (4, 4) = ``wTr(q) @ rTc(pan)``."""
        return self.robot_pose(q) @ self.mount(q)

    def jacobian(self, q) -> Mat:
        """``cJq`` (6, dof): command -> camera twist (camera frame)."""
        q = self._q(q)
        return unicycle_jacobian(self.rTc, q[3] if self.pan else None, self.rTp if self.pan else None)

    def wheel_matrix(self) -> Mat:
        """``W`` (P, dof): command -> (omega_R, omega_L[, pan rate])."""
        r, b = self.wheel_radius, self.wheel_base
        W = np.zeros((3 if self.pan else 2, self.dof))
        W[0, :2] = [1.0 / r, b / (2.0 * r)]
        W[1, :2] = [1.0 / r, -b / (2.0 * r)]
        if self.pan:
            W[2, 2] = 1.0
        return W

    def saturate(self, q_dot) -> tuple[Vec, float]:
        """Scale the whole command so both wheels (and the pan rate) are within their limits."""
        lim = [self.max_wheel_speed, self.max_wheel_speed] + ([self.max_pan_rate] if self.pan else [])
        return saturate(q_dot, lim, self.wheel_matrix())

    def step(self, q, q_dot, dt: float) -> Vec:
        """Exact integration for a constant command over ``dt`` [s] (an arc)."""
        q = self._q(q)
        u = np.asarray(q_dot, dtype=float).reshape(self.dof)
        wTr = self.robot_pose(q) @ exp_twist(np.array([u[0] * dt, 0, 0, 0, 0, u[1] * dt]))
        out = np.array(
            [wTr[0, 3], wTr[1, 3], math.atan2(wTr[1, 0], wTr[0, 0])] + ([q[3] + u[2] * dt] if self.pan else [])
        )
        return out


def visibility(P_c, camera: Camera, margin_px: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Flags of points behind the camera and outside the image.

    Parameters
    ----------
    P_c : array_like, (N, 3)
        Points in the camera frame [m].
    camera : Camera
    margin_px : float
        Points closer than this to the border count as outside.

    Returns
    -------
    behind, outside : ndarray of bool, (N,)
    """
    P = np.asarray(P_c, dtype=float).reshape(-1, 3)
    behind = ~(P[:, 2] > 1e-9)
    uv, _ = camera.project(P)
    outside = ~camera.in_view(uv, margin_px) & ~behind
    return behind, outside


def check_visibility(P_c, camera: Camera, margin_px: float = 0.0) -> None:
    """Raise :class:`FeatureLost` (with the flags) if any point is behind or outside."""
    behind, outside = visibility(P_c, camera, margin_px)
    if behind.any() or outside.any():
        raise FeatureLost(
            f"features lost: {int(behind.sum())} behind the camera, {int(outside.sum())} outside the image",
            behind,
            outside,
        )
