"""Result objects of ``run_teach`` and ``run_replay``: ``to_dict()`` IS the JSON (summary.json, ``--json``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

__all__ = ["ReplayResult", "TeachResult", "stalled_at", "STALL_PROGRESS", "STALL_WINDOW"]

#: A run that ran out of steps with its error stalled is at a local minimum, not slow: less than
#: 1 % relative decrease of the smallest error over the last 10 % of the steps against the 10 %
#: before. THE stall rule of sim runs (the sweep's taxonomy) and of the servo phase (teach, live).
STALL_PROGRESS, STALL_WINDOW = 0.01, 0.1


def stalled_at(errors) -> float | None:
    """Where the error history ``errors`` (one value per step, NaN where none) stalled at its end
    (see :data:`STALL_PROGRESS`): the smallest error of the last window, or None when it did not
    stall, is too short to tell, or a window has no value."""
    import numpy as np

    e = np.asarray(errors, float)
    w = max(2, int(math.ceil(STALL_WINDOW * len(e))))
    if len(e) < 2 * w:
        return None
    last, before = e[-w:], e[-2 * w : -w]
    if not (np.isfinite(last).any() and np.isfinite(before).any()):
        return None
    low = float(np.nanmin(last))
    return low if low > (1.0 - STALL_PROGRESS) * float(np.nanmin(before)) else None


def _plain(v):
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, list):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v


@dataclass(frozen=True, eq=False)
class TeachResult:
    """The outcome of a teach run (the keys of shared/CLI.md ``teach``).

    ``converged`` is True exactly when ``stop_rule`` is one of ``feature_threshold``,
    ``settled``, ``pose_threshold``; ``stop_rule`` names the rule that ended the run (also
    ``timeout``, ``lost``, ``interrupted``) and ``reason`` says it in words. Errors are against
    the scene's goal, or the goal estimated from the reference photo when one was given.
    """

    converged: bool
    stop_rule: str
    steps: int
    time_s: float
    final_feature_error_px: float
    final_position_error_m: float
    final_heading_error_deg: float
    scheme: str
    features: str
    seed: int
    phases: tuple = ()
    outputs: dict = field(default_factory=dict)
    reason: str = ""
    status: str = "done"
    interrupted: bool = False
    scene: str = ""
    start: tuple = ()
    goal: tuple = ()
    goal_estimated: tuple = ()
    goal_from: str = ""
    final_pose: tuple = ()
    final_margin: float = math.nan
    handoff: dict | None = None
    planned_time_s: float = math.nan
    path_length_m: float = math.nan
    wall_time_s: float = math.nan
    plot_error: str | None = None
    #: the last command sent to the robot (v, omega); (0, 0) after an interrupt or a collision
    final_command: tuple = ()
    #: the smallest distance [px] of the reference features' 3D points, projected at the true
    #: camera pose, to the image border over the run (< 0: one left the image; NaN: no points)
    min_border_px: float = math.nan
    #: a robot with a pan joint: ``final_rad``, ``max_abs_rad``, ``limit_rad``, ``rate_max_rad_s``
    pan: dict | None = None

    def to_dict(self) -> dict:
        """The JSON object (summary.json, ``vservo teach --json``)."""
        d = {f.name: _plain(getattr(self, f.name)) for f in fields(self)}
        for k in ("plot_error", "pan"):
            if d[k] is None:
                del d[k]
        return d


@dataclass(frozen=True, eq=False)
class ReplayResult:
    """The outcome of a replay (the keys of shared/CLI.md ``replay``).

    ``stop_rule`` is the first stop rule a frame met (``""``: none; a replay processes every
    frame whatever), ``first_converged_frame`` its frame index; or ``interrupted``.
    """

    frames: int
    frames_ok: int
    frames_partial: int
    frames_lost: int
    frames_unreadable: int
    fps: float
    seed: int
    scheme: str
    features: str
    n_reference_features: int
    stop_rule: str = ""
    first_converged_frame: int | None = None
    #: frames after the hold ran out (step status ``stop``; logged ``lost``), not in frames_lost
    frames_stopped: int = 0
    outputs: dict = field(default_factory=dict)
    status: str = "done"
    interrupted: bool = False
    input: dict = field(default_factory=dict)
    reference: str = ""
    camera: dict = field(default_factory=dict)
    camera_from: str = ""
    config: str | None = None
    loop_time_s: float = math.nan
    wall_time_s: float = math.nan
    lost_frames: tuple = ()
    unreadable_frames: tuple = ()
    final_feature_error_px: float = math.nan
    final_margin: float = math.nan
    error: str | None = None
    plot_error: str | None = None
    #: the last command given to the world (v, omega); (0, 0) after an interrupt
    final_command: tuple = ()
    #: what ended the replay, in words ("interrupted (SIGTERM)"; "" at the end of the input)
    reason: str = ""

    def to_dict(self) -> dict:
        """The JSON object (summary.json, ``vservo replay --json``)."""
        d = {f.name: _plain(getattr(self, f.name)) for f in fields(self)}
        for k in ("error", "plot_error"):
            if d[k] is None:
                del d[k]
        return d
