"""Private helpers of the servo step (servo/app/_pipeline.py)."""

from __future__ import annotations

import math

import numpy as np

from vservo.control import CameraMount, DiffDrive
from vservo.servo import camera_jacobian
from vservo.servo.app._pipeline import _centroid_pan_jacobian


def test_centroid_pan_jacobian_against_finite_differences():
    """The centroid's x rate per pan rate against a central difference of the pan angle, with a
    tilted camera (the pan axis is then not the camera's y axis) and points at several depths."""
    rng = np.random.default_rng(3)
    robot = DiffDrive(mount=CameraMount((0.1, 0.02, 0.3), math.radians(12.0)), pan_joint=True)
    P_w = np.column_stack([rng.uniform(1.5, 3.0, 6), rng.uniform(-0.6, 0.6, 6), rng.uniform(0.0, 0.6, 6)])
    q = np.array([0.2, -0.1, 0.15, 0.0])

    def xy_at(pan):
        wTc = robot.camera_pose(np.r_[q[:3], pan])
        P_c = (P_w - wTc[:3, 3]) @ wTc[:3, :3]
        return P_c[:, :2] / P_c[:, 2:]

    for pan in (-0.6, 0.0, 0.4):
        eps = 1e-6
        fd = (xy_at(pan + eps)[:, 0].mean() - xy_at(pan - eps)[:, 0].mean()) / (2 * eps)
        J = _centroid_pan_jacobian(xy_at(pan), camera_jacobian(robot, np.r_[q[:3], pan]))
        assert abs(J - fd) < 1e-7 * max(1.0, abs(fd))
