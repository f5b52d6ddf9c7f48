r"""The per-frame servo step shared by ``teach``, ``replay`` (and ``live``): image in, command out.

One function, :func:`servo_step`, turns a camera image into a measurement, the feature error,
the interaction-matrix margin and the wheel command, with all state passed in and returned
(:class:`StepState`). It uses the image, the reference and the configuration only — never the
renderer or the simulated robot — so that replaying a teach run's frames with its
``config.toml`` reproduces its commands exactly. What is specific to a feature kind (how to
measure, how to build the features, its defaults) is the kind's object (``vservo.servo.kinds``);
what is specific to a scheme (IBVS, PBVS, 2½D) is the scheme's.

Field-of-view policy (stated, and logged per step as ``status``):

- features within ``border_px`` of the image border are down-weighted (weight falls linearly
  to 0 at the border), so the law steers them back in before they are lost;
- lost features keep their row; their image position is predicted from the others (the
  homography fitted to the features still seen, :func:`vision.predict_uv`) and used to
  re-associate them when they come back;
- ``partial`` (some lost, at least ``min_features`` seen): servo on what is seen, slowed by the
  fraction seen; ``lost`` (fewer): hold still for up to ``hold_steps`` steps waiting to
  re-acquire, then ``stop`` — the robot never drives blind.

Stop rules (:attr:`StepResult.stop_rule`, see the README's table): ``feature_threshold`` — the
RMS feature error below ``stop_px`` for ``settle_steps`` steps in a row with every feature seen
(IBVS, 2½D); ``pose_threshold`` — PBVS: the estimated robot position error below
``stop_pose_m`` and heading error below ``stop_pose_rad`` for ``settle_steps`` steps (pixels
below ``stop_px`` as a sanity bound); ``settled`` — IBVS/2½D only: the command has died out
(``|v| < still_v``, ``|omega| < still_omega``) with the error below ``settle_px``, for
``settle_steps`` steps (a 2-DOF robot cannot remove every image error: a local minimum).

A robot with a pan joint (``cfg.robot.pan_joint``; the step is then given the joint's angle,
``pan`` [rad]): the camera Jacobian has three columns, ``cJq = cVr rJq`` at the pan angle and the
pan rate's twist. The main task is the base's: the kind's law on the base columns (so the image
error is servoed by the wheels exactly as on a 2-DOF robot with the camera at that pan angle).
The pan's tasks run in its null space (:func:`vservo.servo.pan_command`: ``J_1 = [I_2, 0]``, the
base command is left as it is): the pan is brought back to 0 (``PAN_RETURN_GAIN``), and when a
feature comes within ``PAN_VISIBILITY_BORDER_PX`` of the border the visibility task turns it to
bring the features' centroid back to its reference position; joint-limit avoidance and a hard
clamp keep it in its range. Why back to 0: the reference image is taken with the pan at 0, and
an image (the camera's pose) fixes the robot's pose only together with the pan angle (camera
heading = phi + pan); the stop rules of a pan robot also require ``|pan| < STOP_PAN_RAD``, so
the final robot pose is the goal's.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from vservo.control import CameraMount, DiffDrive
from vservo.servo import (
    L_CHOICES,
    AdaptiveGain,
    ServoError,
    border_distance_px,
    camera_jacobian,
    pan_command,
    visibility_task,
)
from vservo.servo.kinds import (
    KINDS,
    SCHEMES,
    FeatureModel,
    Reference,
    border_weights,
    get_kind,
    get_scheme,
    plane_depths,
    pnp_pose,
    point_depths,
)
from vservo.vision import Camera, Measurement, predict_uv

__all__ = [
    "STOP_RULES",
    "FeatureModel",
    "Reference",
    "ServoConfig",
    "StepResult",
    "StepState",
    "build_reference",
    "servo_step",
]

#: pan robot: rate [1/s] at which the servo step brings the pan back to 0 (its time constant,
#: 0.5 s, is shorter than the servo phase's ~2-5 s, so the pan is back before the image error is)
PAN_RETURN_GAIN = 2.0
#: pan robot: the visibility task of the servo step acts once a feature is within this of the
#: border [px] (fully at the border; the border weighting starts at 15 px, this earlier)
PAN_VISIBILITY_BORDER_PX = 60.0
#: ... and then re-centres the features' centroid at this rate [1/s]
PAN_VISIBILITY_GAIN = 2.0
#: pan robot: the stop rules also need the pan within this of 0 [rad] (0.01 deg turns the image by
#: 0.1 px; a pan left at 0.05 deg had the run settle at 0.6 px)
STOP_PAN_RAD = math.radians(0.01)

#: what can end a run (``stop_rule`` in summary.json and the log; shared/CLI.md)
STOP_RULES = ("feature_threshold", "settled", "pose_threshold", "timeout", "lost", "interrupted")


def _default_robot() -> DiffDrive:
    """The robot without a scene or config (replay): the default scene's wheels and limits, a
    level forward-looking camera at the robot origin (so that (v, omega) mean something)."""
    return DiffDrive(r=0.05, b=0.3, omega_wheel_max=20.0, v_max=0.5, omega_max=1.5, mount=CameraMount())


@dataclass(frozen=True)
class ServoConfig:
    """Everything the servo step needs besides the images (written to ``config.toml``).

    Gains: ``gain`` is λ [1/s] or ``(l0, linf, slope)`` for the adaptive gain. ``stop_px``,
    ``min_features``, ``border_px`` and ``L_from`` default (None) to the feature kind's values
    (``vservo.servo.kinds``; PBVS bounds ``stop_px`` by 1 px: it stops on its pose test). A
    combination the kind or scheme does not support is refused here, never overridden.
    """

    scheme: str = "ibvs"
    features: str = "dots"
    gain: float | tuple = (2.0, 0.6, 30.0)
    L_from: str | None = None
    dt: float = 0.05
    stop_px: float | None = None
    settle_steps: int = 3
    settle_px: float = 1.0  # ... or below this while the command has died out:
    still_v: float = 5e-4  # |v| [m/s] and
    still_omega: float = 2e-3  # |omega| [rad/s] below these
    max_steps: int = 600
    min_features: int | None = None
    hold_steps: int = 10
    border_px: float | None = None
    posture_gains: tuple = (0.6, 1.5, 1.0)  # PosturePBVS gamma, k, h
    pbvs_near_m: float = 0.08  # PBVS: posture law beyond this distance to the goal, (t, theta u) law within
    stop_pose_m: float = 0.002  # PBVS stop: estimated position error [m] ...
    stop_pose_rad: float = 0.003  # ... and heading error [rad]
    robot: DiffDrive = field(default_factory=_default_robot)  # THE robot model, with its camera mount
    ransac_seed: int = 0  # OpenCV RNG seed, set before every step

    def __post_init__(self) -> None:
        scheme = get_scheme(self.scheme)
        kind = get_kind(self.features)
        d = kind.defaults
        if self.scheme not in d.schemes:
            raise ValueError(
                f"features: scheme {self.scheme!r} works with "
                f"{', '.join(k for k, v in KINDS.items() if self.scheme in v.defaults.schemes)}, got {self.features!r}"
            )
        stop = d.stop_px if scheme.stop_px_bound is None else scheme.stop_px_bound
        for name, default in (
            ("L_from", d.L_from),
            ("stop_px", stop),
            ("min_features", d.min_features),
            ("border_px", d.border_px),
        ):
            if getattr(self, name) is None:
                object.__setattr__(self, name, default)
        if self.L_from not in L_CHOICES:
            raise ValueError(f"L_from: expected one of {', '.join(L_CHOICES)}, got {self.L_from!r}")
        if self.L_from not in d.L_choices:
            raise ValueError(
                f"L_from: features {self.features!r} support {', '.join(d.L_choices)} only "
                f"(their interaction matrix needs the desired planes), got {self.L_from!r}"
            )
        if not self.dt > 0:
            raise ValueError(f"dt: expected > 0 s, got {self.dt!r}")
        if not (self.stop_px is not None and self.stop_px > 0):
            raise ValueError(f"stop_px: expected > 0 px, got {self.stop_px!r}")
        if not isinstance(self.robot, DiffDrive):
            raise ValueError(f"robot: expected a vservo.control.DiffDrive, got {type(self.robot).__name__}")
        if self.robot.pan_joint and self.scheme != "ibvs":
            raise ValueError(
                f"robot: a pan joint works with scheme 'ibvs' only (the pose laws of {self.scheme!r} take the "
                f"camera mount at pan 0), got scheme {self.scheme!r}"
            )
        if self.robot.pan_joint and not kind.has_points:
            raise ValueError(
                "robot: a pan joint needs point features to keep in view "
                f"({', '.join(k for k, v in KINDS.items() if v.has_points)}), got features {self.features!r}"
            )

    @classmethod
    def defaults_for(cls, scheme: str = "ibvs", features: str = "dots", **kw) -> ServoConfig:
        """The configuration for a scheme and feature kind with that kind's defaults; ``kw``
        override any field."""
        return cls(scheme=scheme, features=features, **kw)

    @property
    def rTc(self) -> np.ndarray:
        """The camera mount ``rTc`` (4, 4) of the robot."""
        return self.robot.mount.rTc

    @property
    def law_gain(self):
        """λ for the laws: a number, or the :class:`AdaptiveGain` of ``(l0, linf, slope)``."""
        return AdaptiveGain(*self.gain) if isinstance(self.gain, (tuple, list)) else self.gain

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["gain"] = list(self.gain) if isinstance(self.gain, (tuple, list)) else self.gain
        d["posture_gains"] = list(self.posture_gains)
        rb = self.robot
        d["robot"] = {
            "wheel_radius": rb.r,
            "wheel_base": rb.b,
            "wheel_speed_max": rb.omega_wheel_max,
            "v_max": rb.v_max,
            "omega_max": rb.omega_max,
            "mount": rb.mount.to_dict(),
        }
        if rb.pan_joint:  # written only for a pan robot: a 2-DOF robot's config is as before
            d["robot"].update(pan_joint=True, pan_rate_max=rb.pan_rate_max, pan_limit=rb.pan_limit)
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> ServoConfig:
        known = set(cls.__dataclass_fields__)
        extra = sorted(set(d) - known)
        if extra:
            raise ValueError(f"{source}: [servo].{extra[0]}: unknown key")
        d = dict(d)
        if "gain" in d and isinstance(d["gain"], list):
            d["gain"] = tuple(d["gain"])
        if "posture_gains" in d:
            d["posture_gains"] = tuple(d["posture_gains"])
        try:
            if "robot" in d:
                rb = dict(d["robot"])
                keys = {"wheel_radius", "wheel_base", "wheel_speed_max", "v_max", "omega_max", "mount"}
                keys |= {"pan_joint", "pan_rate_max", "pan_limit"}
                bad = sorted(set(rb) - keys)
                if bad:
                    raise ValueError(f"[servo.robot].{bad[0]}: unknown key")
                pan: dict = {}
                if rb.get("pan_joint", False):
                    if rb["pan_joint"] is not True:
                        raise ValueError(f"[servo.robot].pan_joint: expected true or false, got {rb['pan_joint']!r}")
                    pan = dict(
                        pan_joint=True,
                        pan_rate_max=float(rb.get("pan_rate_max", 1.0)),
                        pan_limit=float(rb.get("pan_limit", math.pi / 2)),
                    )
                d["robot"] = DiffDrive(
                    r=float(rb.get("wheel_radius", 0.05)),
                    b=float(rb.get("wheel_base", 0.3)),
                    omega_wheel_max=float(rb.get("wheel_speed_max", 20.0)),
                    v_max=float(rb.get("v_max", 0.5)),
                    omega_max=float(rb.get("omega_max", 1.5)),
                    mount=CameraMount.from_dict(rb.get("mount", {})),
                    **pan,
                )
            return cls(**d)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{source}: [servo]: {exc}") from None


@dataclass(frozen=True, eq=False)
class StepState:
    """What one step hands to the next."""

    k: int = 0
    previous: Measurement | None = None
    lost_steps: int = 0
    settled: int = 0
    q_dot0: np.ndarray | None = None
    cTt: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class StepResult:
    """The outcome of one frame.

    ``status``: ``ok`` / ``partial`` (all / some features matched), ``lost`` (too few: holding
    still), ``stop`` (lost for longer than the hold policy). ``converged`` is True on the step
    that meets a stop rule; ``stop_rule`` names it (``""`` otherwise).
    """

    k: int
    t: float
    status: str
    measurement: Measurement
    predicted_uv_px: np.ndarray
    v: float
    omega: float
    twist: np.ndarray  # camera twist (6,) of the command, camera frame
    feature_error_px: float
    error_norm: float
    margin: float
    n_features: int
    converged: bool
    cTt: np.ndarray | None = None
    mode: str = ""
    saturation: float = 1.0
    stop_rule: str = ""
    pose_error: tuple | None = None  # PBVS: estimated robot pose error (x, y, phi) [m, m, rad]
    pan_rate: float = 0.0  # pan robot: the pan joint's command [rad/s] (0 without a pan joint)


# --------------------------------------------------------------------------- reference
def build_reference(
    image,
    camera: Camera,
    cfg: ServoConfig,
    model: FeatureModel | None = None,
    object_points=None,
    planes_cd=None,
    min_features: int | None = None,
) -> Reference:
    """Measure the reference image and attach the feature model.

    ``object_points``: mapping id -> 3D point in a common target frame (for PnP); ``planes_cd``:
    mapping id -> plane in the desired camera frame, or one plane (4,) for all. Raises
    ``ValueError`` naming what was not found when the reference shows too little.
    """
    kind = get_kind(cfg.features)
    meas, matcher = kind.reference(image, camera, with_model=model is not None)
    assert cfg.min_features is not None
    need = max(min_features or max(cfg.min_features, kind.defaults.reference_min), 1)
    if meas.n_valid < need:
        raise ValueError(
            f"reference image: found {meas.n_valid} {kind.name} (need at least {need}); does it show the target?"
        )
    K = len(meas)
    if model is None:
        points_t = None
        if object_points is not None:
            points_t = np.array([object_points.get(i, (np.nan,) * 3) for i in meas.ids], float)
            if not np.isfinite(points_t).all(axis=1).any():
                points_t = None
        pl = None
        if planes_cd is not None:
            if isinstance(planes_cd, dict):
                pl = np.array([planes_cd.get(i, (np.nan,) * 4) for i in meas.ids], float)
            else:
                pl = np.tile(np.asarray(planes_cd, float).reshape(1, 4), (K, 1))
        model = FeatureModel(ids=meas.ids, points_t=points_t, planes_cd=pl)
        cdTt = pnp_pose(model, meas, camera)
        Z_star = point_depths(model, cdTt, K) if cdTt is not None else None
        if Z_star is None and pl is not None and kind.has_points:
            Z_star = plane_depths(meas, pl)
        model = replace(model, cdTt=cdTt, Z_star=Z_star)
    elif model.ids and tuple(model.ids) != meas.ids:
        pos = {fid: i for i, fid in enumerate(meas.ids)}
        missing = [fid for fid in model.ids if fid not in pos or not meas.valid[pos[fid]]]
        if missing:
            raise ValueError(
                f"reference image: {len(missing)} of the configuration's {len(model.ids)} {kind.name} not found "
                f"(e.g. {missing[0]!r}); was the config written for this reference?"
            )
        meas = meas.subset([pos[fid] for fid in model.ids])
    model = kind.default_model(model, K)
    if get_scheme(cfg.scheme).needs_pose and model.cdTt is None:
        raise ValueError(
            f"reference image: {cfg.scheme.upper()} needs the 3D geometry of the {kind.name} (4+ known points) "
            "to estimate the pose; none could be estimated"
        )
    return Reference(meas, model, camera, matcher, kind.name)


# --------------------------------------------------------------------------- the step
def servo_step(
    image,
    t: float,
    reference: Reference,
    cfg: ServoConfig,
    state: StepState,
    camera: Camera | None = None,
    pan: float | None = None,
) -> tuple[StepResult, StepState]:
    """One control step from one image. Pure in (image, t, reference, cfg, state[, pan]).

    ``pan``: the pan joint's angle [rad], needed (only) when ``cfg.robot`` has a pan joint.
    """
    camera = camera or reference.camera
    if cfg.robot.pan_joint:
        if pan is None:
            raise ValueError("servo step: the robot has a pan joint, and the step needs its angle (pan)")
        pan = float(pan)
    else:
        pan = None
    kind, scheme = KINDS[cfg.features], SCHEMES[cfg.scheme]
    # OpenCV's RANSAC draws from a process-wide RNG: reseed it so that a frame's result cannot
    # depend on what ran before (teach and replay call it in different orders).
    cv2.setRNGSeed(cfg.ransac_seed)
    meas = kind.measure(image, camera, reference, state.previous, t)
    ref = reference.measurement
    K = len(meas)
    pred = predict_uv(ref, meas if meas.n_valid else state.previous)
    n_valid = meas.n_valid
    if pan is None:
        cJq = cJq_all = camera_jacobian(cfg.robot)
    else:  # (6, 3) at the pan angle; the law servos the base's columns (the main task)
        cJq_all = camera_jacobian(cfg.robot, (0.0, 0.0, 0.0, pan))
        cJq = cJq_all[:, :2]
    err_px = meas.error_px(ref)
    assert cfg.min_features is not None and cfg.border_px is not None and cfg.stop_px is not None
    min_needed = max(min(cfg.min_features, K), scheme.min_features)

    def result(status, q, *, margin=math.nan, norm=math.nan, cTt=None, stop_rule="", mode="", scale=1.0, pose=None):
        v, w = float(q[0]), float(q[1])
        q_all = np.array([v, w]) if pan is None else np.array([v, w, float(q[2])])
        return StepResult(
            k=state.k,
            t=t,
            status=status,
            measurement=meas,
            predicted_uv_px=pred,
            v=v,
            omega=w,
            twist=cJq_all @ q_all,
            feature_error_px=err_px,
            error_norm=norm,
            margin=margin,
            n_features=n_valid,
            converged=bool(stop_rule),
            cTt=cTt,
            mode=mode,
            saturation=scale,
            stop_rule=stop_rule,
            pose_error=pose,
            pan_rate=0.0 if pan is None else float(q[2]),
        )

    def hold():
        lost = state.lost_steps + 1
        status = "lost" if lost <= cfg.hold_steps else "stop"
        return result(status, np.zeros(cfg.robot.dof)), replace(state, k=state.k + 1, lost_steps=lost, settled=0)

    if n_valid < min_needed:
        return hold()
    valid = meas.valid & ref.valid
    weights = border_weights(np.where(valid[:, None], meas.uv_px, np.nan), camera, cfg.border_px)
    cTt = kind.pose(reference, meas, camera, state.cTt)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the margin is logged; the law's warning would flood
            ls = scheme.step(kind, meas, reference, cfg, cJq, valid, weights, cTt)
    except ServoError:
        return hold()
    step = ls.step
    if step is None:
        return hold()
    q = np.asarray(step.q_dot, float)
    if pan is not None:  # the pan's tasks in the null space of the base's
        q = _pan_command(q, pan, meas, ref, valid, camera, cJq_all, cfg)
    frac = kind.ok_fraction(int(valid.sum()), int(ref.valid.sum()))
    status = "ok" if frac >= 1.0 else "partial"
    if status == "partial":
        q = q * frac  # slow down while features are missing
    q, scale = cfg.robot.saturate(q)
    rule = _stop_test(cfg, scheme.needs_pose, err_px, q, ls.pose_error)
    if pan is not None and not abs(pan) < STOP_PAN_RAD:  # the robot's pose is the goal's at pan 0 only
        rule = ""
    settled = state.settled + 1 if (status == "ok" and rule) else 0
    stop_rule = rule if settled >= cfg.settle_steps else ""
    new_state = StepState(state.k + 1, meas, 0, settled, state.q_dot0 if state.q_dot0 is not None else q, cTt)
    res = result(
        status,
        q,
        margin=float(step.margin),
        norm=float(step.error_norm),
        cTt=cTt,
        stop_rule=stop_rule,
        mode=step.mode,
        scale=scale,
        pose=ls.pose_error,
    )
    return res, new_state


def _pan_command(q_base, pan: float, meas, ref, valid, camera: Camera, cJq, cfg: ServoConfig) -> np.ndarray:
    """``(v, omega, pan rate)``: the base's command as the law gave it, the pan brought back to 0
    and, near the border, re-centring the features (see the module docstring)."""
    rate = -PAN_RETURN_GAIN * pan
    uv = meas.uv_px[valid]
    if len(uv):
        border = border_distance_px(uv, camera)
        w = min(max((PAN_VISIBILITY_BORDER_PX - border) / PAN_VISIBILITY_BORDER_PX, 0.0), 1.0)
        if w > 0.0:
            xy = camera.pixel_to_normalized(uv)
            xy_star = camera.pixel_to_normalized(ref.uv_px[valid])
            j_pan = _centroid_pan_jacobian(xy, cJq)
            if abs(j_pan) > 1e-9:
                g = visibility_task(
                    [0.0, 0.0, j_pan], np.mean(xy[:, 0]), np.mean(xy_star[:, 0]), 2, 3, PAN_VISIBILITY_GAIN
                )
                rate = (1.0 - w) * rate + w * float(g[2])
    rb = cfg.robot
    return pan_command(q_base, [0.0, 0.0, 1.0], rate, pan, rb.pan_limit, cfg.dt)


def _centroid_pan_jacobian(xy, cJq) -> float:
    """``d x_g / d(pan rate)``: the centroid's normalized x rate per pan rate, for points at ``xy``
    (N, 2) (normalized) and the pan column of ``cJq`` (6, 3). The pan axis goes through the camera
    centre, so only the rotational part of the points' x rows counts (no depth needed)."""
    x, y = xy[:, 0], xy[:, 1]
    return float(np.mean(np.column_stack([x * y, -(1.0 + x * x), y]) @ cJq[3:, 2]))


def _stop_test(cfg: ServoConfig, needs_pose: bool, err_px: float, q, pose_error) -> str:
    """The stop rule this step meets (``""``: none); see the module docstring.

    PBVS meets only ``pose_threshold`` (its pose test, with pixels as a sanity bound); IBVS and
    2½D meet ``feature_threshold`` or, when the command has died out near the goal, ``settled``.
    """
    assert cfg.stop_px is not None
    small = err_px < cfg.stop_px
    if needs_pose:
        if pose_error is None:
            return ""
        x_r, y_r, phi_r = pose_error
        pose_ok = math.hypot(x_r, y_r) < cfg.stop_pose_m and abs(phi_r) < cfg.stop_pose_rad
        return "pose_threshold" if (small and pose_ok) else ""
    if small:
        return "feature_threshold"
    still = abs(q[0]) < cfg.still_v and abs(q[1]) < cfg.still_omega
    return "settled" if (err_px < cfg.settle_px and still) else ""
