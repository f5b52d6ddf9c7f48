r"""Robots that carry the camera: the free-flying camera, and the camera Jacobian of THE
differential-drive robot (:class:`vservo.control.DiffDrive`, which holds the camera mount).

Frames: world ``w`` (z up), robot ``r`` (x forward, y left, z up), camera ``c`` (OpenCV).
A robot maps its joint velocities ``q_dot`` (M,) to the camera twist
:math:`v_c = {}^cJ_q \dot q` (camera frame), so the robot interaction matrix is
``L @ cJq`` (K x M).

.. math:: {}^cJ_q = {}^cV_r\,{}^rJ_q,\qquad {}^cV_r = \mathrm{twist\_transform}({}^rT_c^{-1}),
          \qquad {}^rJ_q = [e_1, e_6]

With a pan joint (state ``(x, y, phi, pan)``, command ``(v, omega, pan_rate)``) the third column
is the pan rate's camera twist: a rotation about the vertical axis through the camera centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vservo.control import DiffDrive
from vservo.vision import SE3, Camera, Mat, Vec, exp_twist, inv_T, make_T, twist_transform

from ._errors import FeatureLost

__all__ = ["FreeCamera", "border_distance_px", "camera_jacobian", "visibility", "check_visibility"]


def camera_jacobian(robot: DiffDrive, q=None) -> Mat:
    r"""Camera Jacobian ``cJq = cVr @ rJq`` of ``robot`` (its mount at the state's pan angle).

    Parameters
    ----------
    robot : DiffDrive
        The robot and its camera mount.
    q : array_like, (4,), optional
        State ``(x, y, phi, pan)``; needed only with a pan joint (pan 0 when omitted).

    Returns
    -------
    cJq : ndarray, (6, 2) or (6, 3)
        Maps (v [m/s], omega [rad/s][, pan rate rad/s]) to the camera twist (camera frame).
    """
    if not robot.pan_joint:
        return _fixed_mount_jacobian(robot.mount.xyz, robot.mount.tilt, robot.mount.pan, robot)
    pan = 0.0 if q is None else float(np.asarray(q, float).reshape(-1)[3])
    rTc0 = robot.mount.rTc
    pTc = make_T(rTc0[:3, :3], np.zeros(3))  # pan joint frame: at the camera centre, axes of r
    J = np.zeros((6, 3))
    J[:, :2] = twist_transform(inv_T(robot.mount.rTc_at(pan))) @ robot.rJq()
    J[:, 2] = twist_transform(inv_T(pTc))[:, 5]
    return J


def _fixed_mount_jacobian(xyz, tilt, pan, robot: DiffDrive) -> Mat:
    key = (xyz, tilt, pan)
    J = _CJQ_CACHE.get(key)
    if J is None:
        J = twist_transform(inv_T(robot.mount.rTc)) @ robot.rJq()
        J.setflags(write=False)  # constant per mount, and asked for every frame: computed once
        if len(_CJQ_CACHE) > 32:
            _CJQ_CACHE.clear()
        _CJQ_CACHE[key] = J
    return J


_CJQ_CACHE: dict = {}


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


def border_distance_px(uv_px, camera: Camera) -> float:
    """The smallest distance [px] of the points ``uv_px`` (N, 2) to the image border, from the
    first and last pixel centres (0 and width - 1): negative when one is outside; ``inf`` for none."""
    uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
    if not len(uv):
        return math.inf
    return float(
        np.min(np.minimum.reduce([uv[:, 0], camera.width - 1 - uv[:, 0], uv[:, 1], camera.height - 1 - uv[:, 1]]))
    )


def check_visibility(P_c, camera: Camera, margin_px: float = 0.0) -> None:
    """Raise :class:`FeatureLost` (with the flags) if any point is behind or outside."""
    behind, outside = visibility(P_c, camera, margin_px)
    if behind.any() or outside.any():
        raise FeatureLost(
            f"features lost: {int(behind.sum())} behind the camera, {int(outside.sum())} outside the image",
            behind,
            outside,
        )
