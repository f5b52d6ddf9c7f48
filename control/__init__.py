"""control: the approach phase -- paths, time-optimal velocity profiles, unicycle and
THE robot model (differential drive with camera mount), and trajectory-tracking controllers (closed-form MPC, PSO-MPC,
constrained MPC as a QP).

Imports only ``vision`` (for ``wrap_angle``) and third-party libraries.
"""

from typing import TYPE_CHECKING

from vservo.vision._lazy import attach

# The public names, one list: imported for type checkers here, and on first use at run time
# (PEP 562 __getattr__ below), so importing the package loads no submodule yet.
if TYPE_CHECKING:
    from ._io import load_path, load_path_csv, load_path_toml, read_csv_columns
    from ._mpc import (
        B_C,
        MPCTracker,
        PredictionModel,
        QPTracker,
        error_dynamics,
        error_jacobians,
        tracking_error,
    )
    from ._paths import ClothoidPath, HermitePath, ParametricPath, Path, SplinePath, path_between_poses
    from ._profile import InfeasibleProfile, Profile, turning_points, velocity_profile
    from ._pso import PSOResult, PSOTracker, pso_minimize
    from ._robot import CameraMount, DiffDrive, mount_pose, saturate, unicycle_rJq, unicycle_step, wTr_of
    from ._track import TRACKERS, Tracker, TrackResult, make_tracker, track
    from ._trajectory import (
        BUILTIN_TRAJECTORIES,
        Trajectory,
        builtin_trajectory,
        circle,
        figure8,
        load_trajectory_csv,
        trajectory_from_samples,
    )

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "B_C",
    "MPCTracker",
    "PredictionModel",
    "QPTracker",
    "error_dynamics",
    "error_jacobians",
    "tracking_error",
    "PSOResult",
    "PSOTracker",
    "pso_minimize",
    "TRACKERS",
    "Tracker",
    "TrackResult",
    "make_tracker",
    "track",
    "BUILTIN_TRAJECTORIES",
    "ClothoidPath",
    "DiffDrive",
    "HermitePath",
    "InfeasibleProfile",
    "ParametricPath",
    "Path",
    "Profile",
    "SplinePath",
    "Trajectory",
    "builtin_trajectory",
    "circle",
    "figure8",
    "load_path",
    "load_path_csv",
    "load_path_toml",
    "load_trajectory_csv",
    "path_between_poses",
    "read_csv_columns",
    "trajectory_from_samples",
    "turning_points",
    "unicycle_rJq",
    "saturate",
    "mount_pose",
    "wTr_of",
    "CameraMount",
    "unicycle_step",
    "velocity_profile",
]
