r"""The unicycle with a pan joint: the base servos, the pan keeps the target in view.

A demonstration of the tasks of :mod:`._tasks` on the robot (ideal features, exact projection):

- **base-only**: the posture law of Aicardi et al. (:class:`PosturePBVS`'s law, on the robot's
  pose error) drives the base from a start with a lateral offset; the camera is fixed
  (pan = 0), and on the way the robot turns away from the target: the features leave the image.
- **with the pan**: the same base law is the main task, ``J_1 = [I_2, 0]`` on
  ``q̇ = (v, ω, pan rate)``; the visibility task (the centroid's x at its desired value,
  ``J_2 = L_xg cJq``) runs in its null space (:func:`prioritized`: the pan rate compensates the
  base's motion and re-centres the target), plus the pan's joint-limit avoidance
  (:func:`joint_limit_task`) and a hard clamp at the limits. The features stay in view.

The pose error of the base law is the robot's true pose here (the simulator's ground truth);
on the rendered robot it would come from PnP on the visible features, which is why keeping them
in view matters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vservo.control import CameraMount, DiffDrive
from vservo.vision import Camera, inv_T, make_T, rot_z

from ._features import point_interaction
from ._laws import posture_command
from ._robots import border_distance_px, camera_jacobian
from ._tasks import pan_command

__all__ = ["PAN_DEMO_TARGET", "PanRunResult", "simulate_pan_visibility"]

#: the wall target of the demonstration: a 0.2 m square 0.7 m ahead of the goal, world frame
PAN_DEMO_TARGET = np.array([[2.997, 0.1, 0.2], [2.997, -0.1, 0.2], [2.997, -0.1, 0.4], [2.997, 0.1, 0.4]])
GOAL = np.array([2.3, 0.0, 0.0])


@dataclass(frozen=True, eq=False)
class PanRunResult:
    """Outcome of :func:`simulate_pan_visibility`.

    ``reason``: ``"converged"`` (robot pose error below the tolerance), ``"lost"`` (a feature left
    the image), ``"max_steps"``. ``centroid_star_px``: u of the centroid at the goal. ``history`` has per-step ``q`` (x, y, φ[, pan]), ``centroid_px``
    (u of the features' centroid), ``min_border_px`` (nearest feature to the border) and the command.
    """

    converged: bool
    reason: str
    steps: int
    final_position_error_m: float
    final_heading_error_rad: float
    final_pan_rad: float
    max_abs_pan_rad: float
    min_border_px: float
    centroid_star_px: float
    history: dict


def simulate_pan_visibility(
    start,
    pan: bool,
    *,
    camera: Camera | None = None,
    dt: float = 0.05,
    max_steps: int = 2000,
    pan_limit: float = math.radians(60.0),
    visibility_gain: float = 2.0,
    joint_limit_gain: float = 2.0,
    tol_m: float = 2e-3,
    tol_rad: float = math.radians(0.2),
) -> PanRunResult:
    """Drive from ``start`` = (x, y, φ) [m, m, rad] to the goal (2.3, 0, 0) with the posture law.

    ``pan``: with the pan joint and the visibility + joint-limit secondary tasks (pan limits
    ``±pan_limit``), or base-only (camera fixed). The run stops when a feature leaves the image
    (``"lost"``), when the robot is within ``tol_m`` and ``tol_rad`` of the goal and the pan
    within ``tol_rad`` of 0 (``"converged"``), or after ``max_steps``.
    """
    cam = camera or Camera(554.3, 554.3, 319.5, 239.5, 640, 480)
    robot = DiffDrive(
        r=0.05, b=0.3, omega_wheel_max=10.0, mount=CameraMount((0.1, 0.0, 0.3)), pan_joint=pan, pan_rate_max=1.5
    )
    q = np.array(list(start) + ([0.0] if pan else []), dtype=float)
    goal_q = np.array(list(GOAL) + ([0.0] if pan else []))
    P_goal = (PAN_DEMO_TARGET - robot.camera_pose(goal_q)[:3, 3]) @ robot.camera_pose(goal_q)[:3, :3]
    xg_star = float(np.mean(P_goal[:, 0] / P_goal[:, 2]))
    wTg = make_T(rot_z(GOAL[2]), [GOAL[0], GOAL[1], 0.0])
    hist: dict = {"q": [], "centroid_px": [], "min_border_px": [], "command": []}
    reason, steps, min_border, max_pan = "max_steps", max_steps, math.inf, 0.0
    for k in range(max_steps + 1):
        wTc = robot.camera_pose(q)
        P_c = (PAN_DEMO_TARGET - wTc[:3, 3]) @ wTc[:3, :3]
        uv, Z = cam.project(P_c)
        border = border_distance_px(uv, cam)
        if not np.all(Z > 0):
            border = -math.inf
        min_border = min(min_border, border)
        hist["q"].append(q.tolist())
        hist["centroid_px"].append(float(np.mean(uv[:, 0])))
        hist["min_border_px"].append(border)
        if border < 0:
            reason, steps = "lost", k
            break
        gTr = inv_T(wTg) @ robot.robot_pose(q)
        x, y, phi = gTr[0, 3], gTr[1, 3], math.atan2(gTr[1, 0], gTr[0, 0])
        if math.hypot(x, y) < tol_m and abs(phi) < tol_rad and (not pan or abs(q[3]) < tol_rad):
            reason, steps = "converged", k
            break
        if k == max_steps:
            break
        v, w = posture_command(x, y, phi)
        if pan:
            xy = P_c[:, :2] / P_c[:, 2:]
            Lp = point_interaction(xy[:, 0], xy[:, 1], P_c[:, 2])
            J2 = Lp[0::2].mean(axis=0) @ camera_jacobian(robot, q)  # d x_g / d q_dot, (3,)
            xg = float(np.mean(xy[:, 0]))
            u = pan_command([v, w], J2, -visibility_gain * (xg - xg_star), q[3], pan_limit, dt, joint_limit_gain)
        else:
            u = np.array([v, w])
        u, _ = robot.saturate(u)
        hist["command"].append(u.tolist())
        q = robot.step(q, u, dt)
        if pan:
            max_pan = max(max_pan, abs(float(q[3])))
    gTr = inv_T(wTg) @ robot.robot_pose(q)
    return PanRunResult(
        reason == "converged",
        reason,
        int(steps),
        float(math.hypot(gTr[0, 3], gTr[1, 3])),
        abs(math.atan2(gTr[1, 0], gTr[0, 0])),
        float(q[3]) if pan else 0.0,
        max_pan,
        float(min_border),
        float(cam.fx * xg_star + cam.cx),
        hist,
    )
