"""vision: SE(3) geometry, the camera model and calibration files, image -> measurements, pose.

Imports nothing else of vservo: usable alone.
"""

from ._camera import CalibrationError, Camera, load_camera, save_camera
from ._geometry import (
    SE3,
    Mat,
    Vec,
    as_pose,
    exp_twist,
    inv_T,
    log_T,
    make_T,
    rot_x,
    rot_y,
    rot_z,
    skew,
    thetau,
    thetau_to_R,
    twist_transform,
    wrap_angle,
)

__all__ = [
    "SE3", "Mat", "Vec", "CalibrationError", "Camera", "as_pose", "exp_twist", "inv_T",
    "load_camera", "log_T", "make_T", "rot_x", "rot_y", "rot_z", "save_camera", "skew",
    "thetau", "thetau_to_R", "twist_transform", "wrap_angle",
]
