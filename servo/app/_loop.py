r"""THE run loop: approach -> handoff -> servo, against a :class:`~._world.World`.

Each phase is one function; what is specific to the world (simulation, recording, live robot)
is behind the World protocol, what is specific to a feature kind behind the kind's object.

- :func:`approach_phase`: a quintic path from the start to a pre-goal pose (``standoff`` behind
  the goal, on its heading) and on to the goal, the time-optimal velocity profile, tracked by
  the closed-form MPC on a pose estimate: odometry corrected by the pose from known targets
  (:class:`Localizer`) with a complementary filter; replanned once the target is re-acquired
  after a blind stretch.
- :func:`handoff`: THE handoff test (:data:`HANDOFF_CRITERION` says exactly what it checks; the
  log records each checked value).
- :func:`servo_phase`: :func:`~._pipeline.servo_step` on every frame until a stop rule, a
  time-out or a safe stop (features lost beyond the hold policy).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import cast

import numpy as np

from vservo.control import (
    InfeasibleProfile,
    MPCTracker,
    SplinePath,
    path_between_poses,
    tracking_error,
    velocity_profile,
    wTr_of,
)
from vservo.servo import border_distance_px, camera_jacobian, pan_command, point_interaction
from vservo.vision import Camera, Frame, inv_T, wrap_angle

from ._pipeline import Reference, ServoConfig, StepResult, StepState, servo_step
from ._results import stalled_at
from ._world import PanWorld, World, _unicycle

__all__ = [
    "HANDOFF_CRITERION",
    "HANDOFF_HEADING_RAD",
    "HANDOFF_LATERAL_M",
    "HANDOFF_PAN_RAD",
    "ApproachOutcome",
    "HandoffCheck",
    "Localizer",
    "PanTarget",
    "PhaseOutcome",
    "approach_pan_command",
    "approach_path",
    "approach_phase",
    "handoff",
    "servo_phase",
]

#: weight of a pose estimate from known targets against odometry, per frame (a complementary filter)
LOCALIZATION_GAIN = 0.2
LOCALIZATION_GATE_M, LOCALIZATION_GATE_RAD = 0.15, math.radians(8.0)  # innovation gate vs odometry
LOCALIZATION_FULL_RANGE_M = 1.2  # full gain within this range of the target frame's origin, (r0/r)^2 beyond
#: a pose estimate counts when its reprojection error is below this [px] and the camera height
#: is within LOCALIZATION_HEIGHT_M of the mount's
LOCALIZATION_REPROJ_PX, LOCALIZATION_HEIGHT_M = 1.0, 0.05
#: replan from the corrected pose once the target has been seen for this many frames after at
#: least REPLAN_MIN_BLIND frames without it (the odometry drift is then corrected, and the MPC
#: alone could not remove a lateral offset near the end of the path); at most REPLAN_MAX times
REPLAN_AFTER_SEEN, REPLAN_MIN_BLIND, REPLAN_MIN_DIST, REPLAN_MAX = 8, 10, 0.25, 3
#: hand off past the pre-goal once the estimated robot is on the goal's line (within these of
#: the reference path), or at the path's end
HANDOFF_LATERAL_M, HANDOFF_HEADING_RAD = 0.003, math.radians(0.6)
#: the target must have been localized in this many consecutive frames to count as lined up
HANDOFF_SEEN_FRAMES = 5
#: pan robot: the handoff also waits for the pan within this of 0 [rad] (the servo phase brings it
#: the rest of the way: 0.05 deg turns the image by 0.5 px, and the base, servoing that away
#: while it drives the last 0.3 m, would end ~0.3 mm off the goal's line)
HANDOFF_PAN_RAD = math.radians(0.05)
HANDOFF_PAN_CRITERION = "; with a pan joint, the pan within 0.05 deg of 0"
#: pan robot, approach: the visibility task re-centres the target's centroid at this rate [1/s]
APPROACH_VISIBILITY_GAIN = 2.0
#: ... and the pan comes back to 0 at APPROACH_PAN_RETURN_GAIN [1/s] where the target would be in
#: view at pan 0: fully once every point would be APPROACH_RETURN_BORDER_PX[1] from the border,
#: not at all below APPROACH_RETURN_BORDER_PX[0] (a linear blend between; the reference shows the
#: dots ~150 px from the border, so the pan is back at 0 before the goal)
APPROACH_PAN_RETURN_GAIN = 3.0
APPROACH_RETURN_BORDER_PX = (40.0, 120.0)
HANDOFF_CRITERION = (
    "past the pre-goal, and either lined up (estimated lateral error < 3 mm and heading error < 0.6 deg "
    "from the reference path, known target localized in the last 5 frames) or at the path's end; "
    "then every reference feature seen and matched (step status ok) with a stability margin > 0 "
    "(or undefined: posture PBVS)"
)


@dataclass(frozen=True, eq=False)
class HandoffCheck:
    """What :func:`handoff` checked, value by value (logged in summary.json as ``handoff``)."""

    ready: bool
    past_pregoal: bool
    lined_up: bool
    at_path_end: bool
    lateral_m: float
    heading_rad: float
    seen_frames: int
    status: str = ""
    margin: float = math.nan
    feature_error_px: float = math.nan
    pan_rad: float | None = None  # pan robot: the pan angle checked

    def to_dict(self) -> dict:
        if self.pan_rad is not None:
            return {**self._dict(), "pan_rad": self.pan_rad, "criterion": HANDOFF_CRITERION + HANDOFF_PAN_CRITERION}
        return self._dict()

    def _dict(self) -> dict:
        return {
            "ready": self.ready,
            "past_pregoal": self.past_pregoal,
            "lined_up": self.lined_up,
            "at_path_end": self.at_path_end,
            "lateral_m": self.lateral_m,
            "heading_rad": self.heading_rad,
            "seen_frames": self.seen_frames,
            "status": self.status,
            "margin": self.margin,
            "feature_error_px": self.feature_error_px,
            "criterion": HANDOFF_CRITERION,
        }


def handoff(
    k: int, k_pre: int, n_traj: int, seen: int, e_trk, step: Callable[[], StepResult], pan: float | None = None
) -> HandoffCheck:
    """THE handoff test (see :data:`HANDOFF_CRITERION`; with a pan joint, also
    :data:`HANDOFF_PAN_CRITERION`).

    Parameters
    ----------
    k, k_pre, n_traj : int
        Current index on the reference trajectory, the first index past the pre-goal, its length.
    seen : int
        Consecutive frames in which a known target was localized.
    e_trk : (3,)
        Tracking error of the estimated pose against the reference (along, lateral, heading).
    step : callable
        Runs the servo step on the current frame (only called when the path conditions hold).
    pan : float, optional
        The pan joint's angle [rad] (a robot with a pan joint).
    """
    lateral, heading = float(e_trk[1]), float(e_trk[2])
    past = k >= k_pre
    lined_up = seen >= HANDOFF_SEEN_FRAMES and abs(lateral) < HANDOFF_LATERAL_M and abs(heading) < HANDOFF_HEADING_RAD
    at_end = k >= n_traj - 1
    pan_f = None if pan is None else float(pan)
    if not (past and (lined_up or at_end)) or (pan_f is not None and not abs(pan_f) < HANDOFF_PAN_RAD):
        return HandoffCheck(False, past, lined_up, at_end, lateral, heading, seen, pan_rad=pan_f)
    res = step()
    # NaN margin: not defined for the law (posture PBVS) - only a known bad margin blocks
    ready = res.status == "ok" and not res.margin <= 0
    return HandoffCheck(
        ready, past, lined_up, at_end, lateral, heading, seen, res.status, float(res.margin), res.feature_error_px,
        pan_f,
    )  # fmt: skip


class Localizer:
    """Pose of the camera from the known targets in an image: ``wTc, how, reprojection [px]``.

    A callable ``locate(image, wTc_pred) -> (wTc or None, how, reproj_px)`` (teach: the scene's
    tags, dots and posters), and the mount ``rTc`` to turn a camera pose into a robot pose.
    """

    def __init__(self, locate: Callable, rTc: np.ndarray):
        self.locate = locate
        self.rTc = rTc

    def correct(self, image, q_est: np.ndarray, wTr: Callable, rTc=None) -> tuple[np.ndarray, bool]:
        """The complementary-filter update of ``q_est`` from one image: ``(q_est, localized)``.

        ``rTc``: the mount at the current pan angle (a robot with a pan joint; default the fixed mount).
        """
        rTc = self.rTc if rTc is None else rTc
        wTc_est, _, reproj = self.locate(image, wTr(q_est) @ rTc)
        if wTc_est is None or not reproj < LOCALIZATION_REPROJ_PX:
            return q_est, False
        q_meas = np.array(planar_pose(wTc_est @ inv_T(rTc)))
        d = q_meas - q_est
        d[2] = wrap_angle(d[2])
        # plausible (camera height as mounted) and consistent with odometry (gate)
        if not (
            abs(wTc_est[2, 3] - self.rTc[2, 3]) < LOCALIZATION_HEIGHT_M
            and math.hypot(d[0], d[1]) < LOCALIZATION_GATE_M
            and abs(d[2]) < LOCALIZATION_GATE_RAD
        ):
            return q_est, False
        # a far target gives a poor pose (its error grows with the square of the range)
        rng_m = float(np.linalg.norm(inv_T(wTc_est)[:3, 3]))
        gain = LOCALIZATION_GAIN * min(1.0, (LOCALIZATION_FULL_RANGE_M / max(rng_m, 1e-3)) ** 2)
        return q_est + gain * d, True


def planar_pose(wTr) -> tuple[float, float, float]:
    """(x, y, phi) of a robot pose ``wTr`` (its x axis projected on the ground)."""
    return float(wTr[0, 3]), float(wTr[1, 3]), math.atan2(wTr[1, 0], wTr[0, 0])


def approach_path(q_start, pregoal, goal, step: float = 0.01):
    """Start -> pre-goal (quintic Hermite, headings matched) then straight on to the goal.

    The straight end lets the MPC settle on the goal's line before the handoff at the
    pre-goal: a unicycle cannot remove a lateral offset once it stands still. Both pieces are
    sampled every ``step`` m and joined by one C² interpolating spline.
    """
    curve = path_between_poses(q_start, pregoal)
    n = max(int(curve.length / step), 8)
    u = np.linspace(curve.u_min, curve.u_max, n + 1)
    pts = curve.position(u)
    d = math.hypot(goal[0] - pregoal[0], goal[1] - pregoal[1])
    if d > step:
        s = np.arange(step, d + 1e-9, step)
        line = np.column_stack([pregoal[0] + s * math.cos(goal[2]), pregoal[1] + s * math.sin(goal[2])])
        pts = np.vstack([pts, line])
    keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-6])
    return SplinePath(pts[keep])


@dataclass(frozen=True, eq=False)
class PanTarget:
    """What the approach's visibility task keeps in view (a robot with a pan joint).

    Attributes
    ----------
    points_w : ndarray, (N, 3)
        The reference features' 3D points in the world [m].
    x_star : float
        Their centroid's normalized image x in the reference image (taken with the pan at 0).
    camera : Camera
    """

    points_w: np.ndarray
    x_star: float
    camera: Camera


def approach_pan_command(target: PanTarget, robot, q_est, pan: float, base, returning: bool, dt: float) -> np.ndarray:
    r"""The approach's command ``(v, omega, pan rate)`` for a robot with a pan joint.

    The base's command ``base`` (the MPC's) is the main task; in its null space
    (:func:`vservo.servo.pan_command`) the pan keeps the target centred (the visibility task:
    the centroid of the target's points, projected at the estimated pose ``q_est`` and the pan
    angle, at its reference value, with the base's effect on it compensated) or comes back to 0
    (``APPROACH_PAN_RETURN_GAIN``): back to 0 where the target would be in view at pan 0 (the
    blend of :data:`APPROACH_RETURN_BORDER_PX`), and always with ``returning`` (past the pre-goal).
    """
    ret = pan_command(base, [0.0, 0.0, 1.0], -APPROACH_PAN_RETURN_GAIN * pan, pan, robot.pan_limit, dt)
    if returning:
        return ret
    cam = target.camera
    wTc0 = robot.mount.wTc(q_est, 0.0)
    P0 = (target.points_w - wTc0[:3, 3]) @ wTc0[:3, :3]
    w_ret = 0.0
    if np.all(P0[:, 2] > 1e-3):
        uv, _ = cam.project(P0)
        b0 = border_distance_px(uv, cam)
        lo, hi = APPROACH_RETURN_BORDER_PX
        w_ret = min(max((b0 - lo) / (hi - lo), 0.0), 1.0)
    if w_ret >= 1.0:
        return ret
    wTc = robot.mount.wTc(q_est, pan)
    P_c = (target.points_w - wTc[:3, 3]) @ wTc[:3, :3]
    if not np.all(P_c[:, 2] > 1e-3):
        return ret
    xy = P_c[:, :2] / P_c[:, 2:]
    L = point_interaction(xy[:, 0], xy[:, 1], P_c[:, 2])
    J2 = L[0::2].mean(axis=0) @ camera_jacobian(robot, (0.0, 0.0, 0.0, pan))  # d x_g / d q_dot, (3,)
    if abs(J2[2]) < 1e-9:
        return ret
    rate = -APPROACH_VISIBILITY_GAIN * (float(np.mean(xy[:, 0])) - target.x_star)
    vis = pan_command(base, J2, rate, pan, robot.pan_limit, dt)
    return (1.0 - w_ret) * vis + w_ret * ret  # the base entries are ``base`` in both


def _pan_world(world: World, robot) -> PanWorld | None:
    """The world as a :class:`~._world.PanWorld` for a robot with a pan joint (None without one);
    refuses a world that cannot turn the joint and read it back."""
    if not robot.pan_joint:
        return None
    if not callable(getattr(world, "pan_angle", None)):
        raise ValueError(
            f"robot: has a pan joint, but this world ({type(world).__name__}) cannot turn it or read its angle "
            "(the simulation can; recordings and the live command sink carry (v, omega) only)"
        )
    return cast(PanWorld, world)


@dataclass(eq=False)
class PhaseOutcome:
    """How a phase ended: ``steps``, ``time_s``, ``stop_rule`` (``""``: none), ``reason`` (words)."""

    name: str
    steps: int = 0
    time_s: float = 0.0
    stop_rule: str = ""
    reason: str = ""
    extra: dict = field(default_factory=dict)
    last: StepResult | None = None

    def to_dict(self) -> dict:
        return {"name": self.name, "steps": self.steps, "time_s": self.time_s, **self.extra}


@dataclass(eq=False)
class ApproachOutcome(PhaseOutcome):
    """The approach's outcome plus the handoff (its check and the frame it was made on)."""

    handoff: HandoffCheck | None = None
    frame: Frame | None = None
    planned: np.ndarray | None = None
    planned_time_s: float = math.nan
    path_length_m: float = math.nan


def approach_phase(
    world: World,
    robot,
    localizer: Localizer,
    reference: Reference,
    cfg: ServoConfig,
    q_est: np.ndarray,
    goal,
    pregoal,
    standoff: float,
    max_handoff_wait: int,
    record: Callable,
    pan_target: PanTarget | None = None,
) -> tuple[ApproachOutcome, np.ndarray]:
    """Drive to the pre-goal on the planned, profiled path; returns ``(outcome, q_est)``.

    ``record(frame, v, omega, q_est, result or None, saturation, ref_xy, localized)`` is called
    once per step (before the command is sent; with a pan joint also ``pan_rate=``). A robot with
    a pan joint needs ``pan_target`` (:func:`approach_pan_command`: the pan keeps the target in
    view, and is back at 0 for the handoff).
    """
    dt = world.dt
    pan_world = _pan_world(world, robot)
    if pan_world is not None and pan_target is None:
        raise ValueError("approach: a robot with a pan joint needs the target to keep in view (pan_target)")
    t0 = world.clock()

    def plan(q_from, v_start):
        path = approach_path(q_from, pregoal, goal)
        profile = velocity_profile(
            path,
            at_max=robot.a_max,
            ar_max=robot.ar_max,
            v_max=robot.v_max,
            wheel=robot,
            v_start=min(max(v_start, 0.0), 0.9 * robot.v_max),
            v_end=0.0,
        )
        traj = profile.trajectory(dt)
        if hasattr(world, "check_route"):  # a simulated world: the walls and the map are known
            world.check_route(np.column_stack([traj.x, traj.y]))
        # the handoff may happen once the reference has passed the pre-goal (standoff from the goal)
        d_goal = np.hypot(traj.x - goal[0], traj.y - goal[1])
        past = np.flatnonzero(d_goal <= standoff + 1e-9)
        k_pre = int(past[0]) if len(past) else len(traj.t) - 1
        return path, profile, traj, MPCTracker(traj), k_pre

    path, profile, traj, tracker, k_pre = plan(q_est, 0.0)
    planned_all = [np.column_stack([traj.x, traj.y])]
    out = ApproachOutcome("approach", planned_time_s=float(profile.traversal_time), path_length_m=float(path.length))
    k, waited, unseen, seen, replans, last_blind, steps = 0, 0, 0, 0, 0, 0, 0
    replans_refused = 0
    v = 0.0
    while True:
        n_traj = len(traj.t)
        frame = world.frame()
        if frame is None or frame.image is None:  # a live camera stalled, ended or gave garbage
            out.stop_rule, out.reason = "lost", "no frame from the camera"
            break
        pan = pan_world.pan_angle() if pan_world is not None else None
        rTc_now = robot.mount.rTc_at(pan) if pan is not None else None
        q_est, localized = localizer.correct(frame.image, q_est, wTr_of, rTc_now)
        seen, unseen = (seen + 1, unseen) if localized else (0, unseen + 1)
        # re-acquired the target after flying blind on odometry: replan from the corrected pose
        if (
            localized
            and seen == REPLAN_AFTER_SEEN
            and last_blind >= REPLAN_MIN_BLIND
            and replans < REPLAN_MAX
            and math.hypot(pregoal[0] - q_est[0], pregoal[1] - q_est[1]) > REPLAN_MIN_DIST
        ):
            try:
                path, profile, traj, tracker, k_pre = plan(q_est, v)
            except InfeasibleProfile:
                # the corrected pose's path bends too sharply near its start for the speed the
                # robot has (found by the rendered atlas: 3 of 500 runs ended in this exception):
                # keep tracking the current plan, the MPC corrects the pose error along it
                replans_refused += 1
            else:
                planned_all.append(np.column_stack([traj.x, traj.y]))
                replans += 1
                k = 0
                n_traj = len(traj.t)
        if not localized:
            last_blind = unseen
        kk = min(k, n_traj - 1)
        e_trk = tracking_error(q_est, (traj.x[kk], traj.y[kk], traj.phi[kk]))
        res_box: list[StepResult] = []

        def step_now(fr=frame, box=res_box, pan=pan):
            res, _ = servo_step(fr.image, fr.t, reference, cfg, StepState(), pan=pan)
            box.append(res)
            return res

        check = handoff(k, k_pre, n_traj, seen, e_trk, step_now, pan)
        res = res_box[0] if res_box else None
        waited += check.at_path_end and check.past_pregoal and (check.lined_up or check.at_path_end)
        if check.ready:
            out.handoff, out.frame = check, frame
            break
        if waited > max_handoff_wait:
            out.handoff = check
            out.stop_rule = "timeout"
            out.reason = (
                f"handoff criterion not met within {max_handoff_wait} steps at the path's end ({HANDOFF_CRITERION})"
            )
            break
        if k < n_traj - 1:
            v, w = tracker.command(kk, q_est)
            if pan is None:  # (a pan robot's command is saturated with its pan rate, below)
                (v, w), scale = robot.saturate([v, w])
            else:
                scale = 1.0
        else:  # the profile is done: wait (standing) for the handoff criterion
            v, w, scale = 0.0, 0.0, 1.0
        if pan_world is not None and pan is not None:
            assert pan_target is not None
            u = approach_pan_command(pan_target, robot, q_est, pan, [v, w], k >= k_pre, dt)
            u, scale = robot.saturate(u)  # the one rule: a pan rate above its limit slows the base too
            v, w = float(u[0]), float(u[1])
            record(frame, v, w, q_est, res, scale, (traj.x[kk], traj.y[kk]), localized, pan_rate=float(u[2]))
            pan_world.send(v, w, float(u[2]))
        else:
            record(frame, v, w, q_est, res, scale, (traj.x[kk], traj.y[kk]), localized)
            world.send(v, w)
        q_est = _integrate_odometry(world, q_est, v, w)
        steps += 1
        k += 1
    out.steps, out.time_s = steps, world.clock() - t0
    out.extra = {"replans": replans, "replans_refused": replans_refused}
    out.planned = np.vstack(planned_all)
    return out, q_est


def _integrate_odometry(world: World, q_est, v, w):
    odo = world.odometry()
    vm, wm = (v, w) if odo is None else odo
    return _unicycle(q_est, vm, wm, world.dt)


def servo_phase(
    world: World,
    reference: Reference,
    cfg: ServoConfig,
    record: Callable,
    *,
    first: Frame | None = None,
    max_steps: int | None = None,
    until_stop_rule: bool = True,
    q_est: np.ndarray | None = None,
    tolerate_errors: tuple = (),
) -> PhaseOutcome:
    """Servo on every frame; returns the outcome.

    ``record(frame, status, result or None, detail)`` is called once per frame. A frame without
    an image, or of the wrong size, is ``unreadable`` and leaves the servo state where it was.
    With ``until_stop_rule`` the phase ends at the first stop rule or safe stop (teach, live);
    without, it runs to the end of the frames (replay). Exceptions of ``tolerate_errors`` types
    raised by the step mark that frame ``lost`` (replay) instead of ending the run. A phase that
    runs out of its ``max_steps`` says whether its feature error had stalled
    (``extra["stalled"]``, :func:`._results.stalled_at`: a local minimum rather than a slow
    convergence), in its ``reason`` too.
    """
    camera = world.camera
    pan_world = _pan_world(world, cfg.robot)
    t0 = world.clock() if first is None else first.t
    out = PhaseOutcome("servo", stop_rule="timeout", reason="time-out")
    state = StepState()
    n = 0
    errors: list[float] = []  # the feature error [px] of each step (the stall test of a time-out)
    keep_errors = max_steps is not None  # only a bounded phase can time out
    frame = first
    while max_steps is None or n < max_steps:
        if frame is None:
            frame = world.frame()
        if frame is None:
            out.stop_rule, out.reason = ("", "end of the input") if not until_stop_rule else ("lost", "no more frames")
            break
        n += 1
        img = frame.image
        if img is None or img.shape[:2] != (camera.height, camera.width):
            detail = frame.error or "cannot decode the frame"
            if img is not None:
                detail = f"frame is {img.shape[1]}x{img.shape[0]}, expected {camera.width}x{camera.height}"
            record(frame, "unreadable", None, detail)
            frame = None
            continue
        try:
            if pan_world is not None:
                res, new_state = servo_step(img, frame.t, reference, cfg, state, camera, pan=pan_world.pan_angle())
            else:
                res, new_state = servo_step(img, frame.t, reference, cfg, state, camera)
        except tolerate_errors as exc:
            s = str(exc).strip()
            record(frame, "lost", None, f"servo step failed: {type(exc).__name__}: {s.splitlines()[0] if s else ''}")
            frame = None
            continue
        state = new_state
        out.last = res
        if keep_errors:
            errors.append(float(res.feature_error_px))
        record(frame, res.status, res, "")
        if until_stop_rule and res.converged:
            out.stop_rule, out.reason = res.stop_rule, f"converged ({res.stop_rule})"
            break
        if until_stop_rule and res.status == "stop":
            out.stop_rule, out.reason = "lost", "safe stop: features lost beyond the hold policy"
            break
        if pan_world is not None:
            pan_world.send(res.v, res.omega, res.pan_rate)
        else:
            world.send(res.v, res.omega)
        if q_est is not None:  # dead reckoning goes on (logged as the estimate)
            q_est[:] = _integrate_odometry(world, q_est, res.v, res.omega)
        frame = None
    if out.stop_rule == "timeout":
        low = stalled_at(errors)
        out.extra["stalled"] = low is not None
        if low is not None:
            out.reason = f"time-out at a local minimum (the error stalled at {low:.3g} px)"
    # a closed loop's phase lasts its control periods; a recording's, its frames' time span
    out.steps, out.time_s = n, (n * world.dt if until_stop_rule else _elapsed(world, t0))
    return out


def _elapsed(world: World, t0: float) -> float:
    t = world.clock()
    return float(t - t0) if math.isfinite(t) and math.isfinite(t0) else math.nan
