r"""servo: visual features, interaction matrices, L̂ estimation, control laws, robots, simulation.

Conventions: normalized image coordinates, camera twist ``(vx, vy, vz, wx, wy, wz)`` in the
camera frame (OpenCV), error ``e = s - s*``, law ``q_dot = -lambda (L_hat cJq)^+ e``.
Importing ``servo`` does not import the CLI (``servo.app``).

Typical use (what the teach loop and replay call)::

    from vservo.control import CameraMount, DiffDrive
    from vservo.servo import FeatureSet, IBVS, camera_jacobian

    s      = FeatureSet.from_points(xy, Z)            # xy (N, 2) normalized, Z (N,) [m]
    s_star = FeatureSet.from_points(xy_star, Z_star)  # from the reference image
    robot  = DiffDrive(r=0.05, b=0.3, omega_wheel_max=20.0, v_max=0.5, omega_max=1.5,
                       mount=CameraMount(xyz=(0.1, 0.0, 0.3), tilt=0.2))  # THE robot model
    cJq    = camera_jacobian(robot)                   # (6, 2): (v, omega) -> camera twist
    law    = IBVS(gain=0.5, L_from="mean", stop_error=1e-4)
    step   = law(s, s_star, cJq)                      # ServoStep(e, L, L_hat, q_dot, margin, ...)
    (v, omega), scale = robot.saturate(step.q_dot)    # the one saturation rule
    if step.converged: ...

Other features: ``FeatureSet.from_lines(rho_theta, planes)``, ``FeatureSet.from_moments(xy,
plane_ABC=...)`` (polygon) or ``(xy, Z=...)`` (point set), ``PoseFeature`` (PBVS),
``Hybrid25DFeature`` (2½D); sets add with ``+``. Laws: ``IBVS``, ``PBVS``, ``Hybrid25D``,
``PosturePBVS`` (unicycle), ``SwitchingIBVSPBVS``. Fast path for N points on a free camera:
``FastPointIBVS``.
"""

from typing import TYPE_CHECKING

from vservo.vision._lazy import attach

# The public names, one list: imported for type checkers here, and on first use at run time
# (PEP 562 __getattr__ below), so importing the package loads no submodule yet.
if TYPE_CHECKING:
    from ._errors import FeatureLost, ServoError, SingularInteraction, StabilityWarning
    from ._estimation import L_CHOICES, DepthFromMotion, broyden_update, depth_from_motion, depth_from_pose
    from ._fast import FastPointIBVS
    from ._features import (
        MOMENT_COMPONENTS,
        Feature,
        FeatureSet,
        Hybrid25DFeature,
        LineFeature,
        MomentFeature,
        PointFeature,
        PoseFeature,
        plane_inverse_depth,
        point_interaction,
        point_set_moments,
        polygon_moments,
        thetau_interaction,
    )
    from ._features_more import (
        DepthFeature,
        EllipseFeature,
        Point3DFeature,
        PolarPointFeature,
        SegmentFeature,
        VanishingPointFeature,
        circle_conic,
        ellipse_from_conic,
        ellipse_moments,
        vanishing_point_of_lines,
    )
    from ._laws import (
        IBVS,
        PBVS,
        AdaptiveGain,
        Hybrid25D,
        PosturePBVS,
        ServoStep,
        SwitchingIBVSPBVS,
        continuous_start,
        pinv_checked,
        posture_command,
        robot_pose_error,
        stability_margin,
    )
    from ._luminance import (
        LuminanceFeature,
        PhotometricLaw,
        PhotometricState,
        image_gradients,
        luminance_feature,
        roi_pixels,
        texture_homography,
        warp_texture,
    )
    from ._pan import PAN_DEMO_TARGET, PanRunResult, simulate_pan_visibility
    from ._robots import FreeCamera, border_distance_px, camera_jacobian, check_visibility, visibility
    from ._sim import FEATURE_KINDS, SimConfig, SimResult, load_sim_config, simulate
    from ._tasks import (
        RedundantLaw,
        TaskStep,
        joint_limit_task,
        large_projection_operator,
        null_space_projector,
        pan_command,
        prioritized,
        switching_weight,
        visibility_task,
        wheel_speed_task,
    )

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    # errors
    "ServoError",
    "FeatureLost",
    "SingularInteraction",
    "StabilityWarning",
    # features
    "Feature",
    "FeatureSet",
    "PointFeature",
    "LineFeature",
    "MomentFeature",
    "PoseFeature",
    "Hybrid25DFeature",
    "MOMENT_COMPONENTS",
    "point_interaction",
    "thetau_interaction",
    "polygon_moments",
    "point_set_moments",
    "plane_inverse_depth",
    "EllipseFeature",
    "SegmentFeature",
    "PolarPointFeature",
    "VanishingPointFeature",
    "Point3DFeature",
    "DepthFeature",
    "circle_conic",
    "ellipse_from_conic",
    "ellipse_moments",
    "vanishing_point_of_lines",
    "LuminanceFeature",
    "luminance_feature",
    "image_gradients",
    "roi_pixels",
    "texture_homography",
    "warp_texture",
    "PhotometricLaw",
    "PhotometricState",
    # estimation
    "L_CHOICES",
    "broyden_update",
    "depth_from_pose",
    "depth_from_motion",
    "DepthFromMotion",
    # laws
    "ServoStep",
    "IBVS",
    "PBVS",
    "Hybrid25D",
    "PosturePBVS",
    "SwitchingIBVSPBVS",
    "AdaptiveGain",
    "pinv_checked",
    "stability_margin",
    "continuous_start",
    "robot_pose_error",
    "posture_command",
    "FastPointIBVS",
    # tasks
    "RedundantLaw",
    "TaskStep",
    "null_space_projector",
    "large_projection_operator",
    "switching_weight",
    "prioritized",
    "joint_limit_task",
    "wheel_speed_task",
    "visibility_task",
    "pan_command",
    "PAN_DEMO_TARGET",
    "PanRunResult",
    "simulate_pan_visibility",
    # robots
    "FreeCamera",
    "border_distance_px",
    "camera_jacobian",
    "visibility",
    "check_visibility",
    # simulation
    "SimConfig",
    "SimResult",
    "load_sim_config",
    "simulate",
    "FEATURE_KINDS",
]
