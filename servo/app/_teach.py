r"""Teach by showing in a rendered scene: reference, approach, handoff, servo.

The run (:func:`run_teach`) is THE run loop of :mod:`._loop` against the rendered simulation
(:class:`._world.SimWorld`):

1. **Reference.** The user's reference image, or one rendered at the scene's goal. Its
   features are measured by the kind; the known targets seen in it (tags, dots, poster) give
   the desired camera pose ``wTcd`` by PnP, hence the goal robot pose. Reference features are
   tied to the scene's geometry (3D points, planes) by the kind's ``from_scene``.
2. **Approach** (:func:`._loop.approach_phase`): planned path, time-optimal profile, MPC on
   odometry corrected by the pose from known targets.
3. **Handoff** (:func:`._loop.handoff`): the criterion :data:`._loop.HANDOFF_CRITERION`,
   recorded value by value in ``summary.json`` (``handoff``).
4. **Servo** (:func:`._loop.servo_phase`) until a stop rule (``stop_rule``), a time-out or a
   safe stop (features lost beyond the hold policy).
"""

from __future__ import annotations

import math
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vservo.control import DiffDrive
from vservo.scenes import Dots, Poster, Scene, Tag, TargetSet, render
from vservo.servo import border_distance_px
from vservo.servo.kinds import KINDS, FeatureModel, Reference, get_kind, get_scheme
from vservo.vision import (
    Camera,
    KeypointMatcher,
    detect_dots,
    detect_tags,
    inv_T,
    localize_points,
    pose_from_points,
    refine_homography,
    wrap_angle,
)

from ._draw import annotate, fmt_cmd
from ._loop import Localizer, PanTarget, approach_phase, planar_pose, servo_phase
from ._pipeline import ServoConfig, build_reference
from ._results import TeachResult
from ._runfolder import CsvLog, RunFolder, VideoOut
from ._safety import Collision, check_goal
from ._signals import Interrupts
from ._world import SimWorld

__all__ = [
    "CONVERGED_RULES",
    "LOG_COLUMNS",
    "TeachOptions",
    "default_features",
    "estimate_camera_pose",
    "reference_from_scene",
    "reference_from_targets",
    "run_teach",
    "servo_config_for",
]

LOG_COLUMNS = [
    "step",
    "t",
    "phase",
    "x",
    "y",
    "phi",
    "x_est",
    "y_est",
    "phi_est",
    "v",
    "omega",
    "feature_error_px",
    "margin",
    "n_features",
    "status",
    "stop_rule",
    "error_norm",
    "saturation",
    "x_ref",
    "y_ref",
    "localized",
]


@dataclass(frozen=True, eq=False)
class TeachOptions:
    """Options of :func:`run_teach` (the CLI's ``vservo teach`` flags).

    Outputs are off unless asked: ``out`` (a run folder: log.csv, summary.json, config.toml,
    plots with ``plots``, video.mp4 with ``video``, frames with ``save_frames``); without ``out``
    nothing is written, so a sweep can call :func:`run_teach` hundreds of times in one process.
    """

    scene: Scene
    out: Path | None = None
    start: tuple | None = None
    reference_image: np.ndarray | None = None  # RGB uint8; None: rendered at the scene goal
    scheme: str = "ibvs"
    features: str | None = None
    standoff: float = 0.3  # m
    dt: float = 0.05  # s
    odometry_noise: float = 0.01  # relative std of v and omega increments
    seed: int = 0
    save_frames: bool = False
    video: bool = False
    plots: bool = False
    max_servo_steps: int = 600
    max_handoff_wait: int = 60
    progress: bool = False
    servo_overrides: dict = field(default_factory=dict)
    bag: bool = False  # with ``out``: the run as an MCAP ROS 2 bag, run.mcap (:mod:`._bag`)
    #: the robot (default the scene's): e.g. the scene's robot with a pan joint under its camera
    robot: DiffDrive | None = None


def default_features(scene: Scene | TargetSet) -> str:
    """The first registered feature kind whose targets the scene (or target file) has."""
    kinds = {t.kind for t in scene.targets}
    for name, kind in KINDS.items():
        if kinds & set(kind.scene_targets):
            return name
    raise ValueError(f"scene {scene.name!r}: has no targets to servo on")


# --------------------------------------------------------------------------- pose from known targets
def estimate_camera_pose(image, camera: Camera, scene: Scene | TargetSet, matchers: dict | None = None, wTc_pred=None):
    """``wTc`` from the known targets seen in ``image`` (tags, with the dots seen beside them;
    else dots; else poster), or None.

    ``w`` is the frame of ``scene``'s targets: a scene's world, or a target file's own frame.

    Returns ``(wTc, how, reproj_px)`` (``how``: ``"tags"``, ``"tags+dots"``, ``"dots"``,
    ``"poster"``). With a prediction ``wTc_pred``, an ambiguous planar pose (the two IPPE
    solutions fit about equally well: small or far targets) is resolved by taking the solution
    nearer to the prediction.

    A tag alone is a small planar target: its pose is well fixed along the line of sight but
    poorly in rotation (measured on the default scene's 0.12 m tag at 0.6-1.5 m: robot lateral
    errors up to ±5 cm and headings up to ±2.5°, coupled). When dot targets are in view too,
    their blobs are associated through the tag's pose (:func:`vservo.vision.localize_points`
    with it as the prior) and one PnP runs on the tag corners and the dots together
    (:func:`_fuse_dots`).
    """
    tags = [t for t in scene.targets if isinstance(t, Tag)]
    if tags:
        families = {t.family for t in tags}
        tag_P: list = []
        tag_uv: list = []
        for fam in families:
            ts = detect_tags(image, fam)
            for tid, corners in zip(ts.ids, ts.corners_px):
                for tg in tags:
                    if tg.family == fam and tg.marker_id == int(tid):
                        tag_P.extend(p for _, p in tg.points)
                        tag_uv.extend(corners)
        if len(tag_P) >= 4:
            res = _pnp_world(np.array(tag_P), np.array(tag_uv), camera, "tags", wTc_pred)
            if res[0] is not None:
                return _fuse_dots(image, camera, scene, np.array(tag_P), np.array(tag_uv), res, wTc_pred)
            return res
    for dt_ in scene.targets:
        if isinstance(dt_, Dots) and len(dt_.points) >= 4:
            res = _dots_pose(image, camera, dt_, wTc_pred)
            if res is not None:
                return res
    for pt in scene.targets:
        if isinstance(pt, Poster):
            matchers = matchers if matchers is not None else {}
            if pt.name not in matchers:
                matchers[pt.name] = KeypointMatcher(pt.image, n_features=1500)
            m = matchers[pt.name].match(image)
            if len(m.ref_index) >= 12:
                res = _poster_aligned(image, camera, pt, m.model, wTc_pred)
                if res is not None:
                    return res
                P_w = pt._to_w(pt.image_to_target(m.ref_uv_px))
                return _pnp_world(P_w, m.uv_px, camera, "poster", wTc_pred)
    return None, "none", math.nan


#: the poster's texture points whose image under the aligned homography give its pose: a grid
#: over the texture (corners of a 5 % margin), those at least this far inside the image [px]
POSTER_GRID = (8, 10)
POSTER_GRID_MARGIN_PX = 3.0


def _poster_aligned(image, camera, pt, H0, wTc_pred=None):
    """The poster's pose from its homography refined by image alignment
    (:func:`vservo.vision.refine_homography`), or None (no homography, ECC refused, fewer than
    12 grid points in view). The keypoints' own PnP is 10x less accurate across the line of
    sight (measured at 0.15-1.2 m before the goal: robot lateral error median 15.6 mm, 106 mm
    worst, heading 0.50 deg; aligned: 1.4 mm, 7.8 mm, 0.05 deg), which left the unicycle a lateral
    offset at the handoff that its servo law cannot remove."""
    if H0 is None:
        return None
    H, _ = refine_homography(pt.image, image, H0)
    if H is None:
        return None
    h, w = pt.image.shape[:2]
    gx, gy = np.meshgrid(
        np.linspace(0.05 * w, 0.95 * w, POSTER_GRID[0]), np.linspace(0.05 * h, 0.95 * h, POSTER_GRID[1])
    )
    g = np.column_stack([gx.ravel(), gy.ravel()])
    uv = cv2.perspectiveTransform(g[None], H)[0]
    mg = POSTER_GRID_MARGIN_PX
    ok = (
        (uv[:, 0] >= mg) & (uv[:, 0] <= camera.width - 1 - mg) & (uv[:, 1] >= mg) & (uv[:, 1] <= camera.height - 1 - mg)
    )
    if ok.sum() < 12:
        return None
    res = _pnp_world(pt._to_w(pt.image_to_target(g[ok])), uv[ok], camera, "poster", wTc_pred)
    return res if res[0] is not None else None


def _pnp_world(P_w, uv, camera, how, wTc_pred=None):
    """``(wTc, how, reproj_px)`` from world points and their pixels (``(None, "none", nan)`` if none)."""
    # express in a frame where the points are planar if they are (IPPE is exact for planes)
    c = P_w.mean(axis=0)
    _, _, Vt = np.linalg.svd(P_w - c)
    wTf = np.eye(4)
    wTf[:3, :3] = Vt.T if np.linalg.det(Vt.T) > 0 else Vt.T @ np.diag([1, 1, -1])
    wTf[:3, 3] = c
    P_f = (P_w - c) @ wTf[:3, :3]
    if np.abs(P_f[:, 2]).max() < 1e-6:
        P_f[:, 2] = 0.0
    prior = None if wTc_pred is None else inv_T(wTc_pred) @ wTf
    sol = pose_from_points(P_f, uv, camera, prior)
    if sol is None:
        return None, "none", math.nan
    return wTf @ inv_T(sol.cTt), how, sol.reproj_px


#: a dot target whose dots span fewer pixels than this gives no pose to localize on: measured on
#: the default scene's 4-dot target at 1.6-2.2 m (35-48 px), its position error is 0.4-3 cm, worse
#: than odometry over the seconds it takes to see the tag again
DOTS_MIN_SPAN_PX = 60.0


def _fuse_dots(image, camera, scene, P_w, uv, tag_pose, wTc_pred=None):
    """The tags' pose ``tag_pose`` = ``(wTc, how, reproj_px)`` refined with the scene's dot
    targets in view: each target's blobs associated through that pose, then one PnP on the tag
    corners and the associated dots; ``tag_pose`` unchanged when no dot target is found or the
    joint fit is not better than :data:`FUSED_MAX_REPROJ_PX`."""
    dot_targets = [t for t in scene.targets if isinstance(t, Dots) and len(t.points) >= 4]
    if not dot_targets:
        return tag_pose
    dots = detect_dots(image)
    if len(dots) < 4:
        return tag_pose
    wTc_tag = tag_pose[0]
    P_all, uv_all = [P_w], [uv]
    for target in dot_targets:
        P_tw = np.array([p for _, p in target.points])
        tTw = inv_T(target.wTt)
        P_t = P_tw @ tTw[:3, :3].T + tTw[:3, 3]
        sol, assign = localize_points(P_t, dots.uv_px, camera, inv_T(wTc_tag) @ target.wTt)
        if sol is None:
            continue
        ok = assign >= 0
        P_all.append(P_tw[ok])
        uv_all.append(dots.uv_px[assign[ok]])
    if len(P_all) == 1:
        return tag_pose
    fused = _pnp_world(
        np.vstack(P_all), np.vstack(uv_all), camera, "tags+dots", wTc_tag if wTc_pred is None else wTc_pred
    )
    if fused[0] is None or not fused[2] < FUSED_MAX_REPROJ_PX:
        return tag_pose
    return fused


#: the joint tag + dots fit is kept when its RMS reprojection error is below this [px]: tag corners
#: and blob centroids are both sub-pixel (0.02-0.3 px measured on the rendered scenes), so a larger
#: error means a dot was associated wrongly or the blobs are not the target's
FUSED_MAX_REPROJ_PX = 0.5


def _dots_pose(image, camera, target: Dots, wTc_pred=None):
    """Pose from a dot target's blobs: :func:`vservo.vision.localize_points` (no permutation search)."""
    dots = detect_dots(image)
    if len(dots) < 4:
        return None
    P_w = np.array([p for _, p in target.points])
    tTw = inv_T(target.wTt)
    P_t = P_w @ tTw[:3, :3].T + tTw[:3, 3]
    prior = None if wTc_pred is None else inv_T(wTc_pred) @ target.wTt
    sol, assign = localize_points(P_t, dots.uv_px, camera, prior)
    if sol is None:
        return None
    # the extent of the dots found (clutter blobs do not count)
    if np.ptp(dots.uv_px[assign[assign >= 0]], axis=0).max() < DOTS_MIN_SPAN_PX:
        return None
    return target.wTt @ inv_T(sol.cTt), "dots", sol.reproj_px


# --------------------------------------------------------------------------- reference from scene
def reference_from_scene(image, camera: Camera, scene: Scene, cfg: ServoConfig) -> tuple[Reference, np.ndarray, str]:
    """:func:`reference_from_targets` with the scene's targets (their frame is the world):
    ``(reference, wTcd, how)``."""
    return reference_from_targets(image, camera, scene.target_set(), cfg)


def reference_from_targets(
    image, camera: Camera, targets: TargetSet, cfg: ServoConfig, tTcd=None
) -> tuple[Reference, np.ndarray, str]:
    """Reference features tied to the targets' geometry, and the desired camera pose ``tTcd``.

    The pose of the targets is found by PnP in ``image`` (tags with the dots beside them, else dots,
    else poster:
    :func:`estimate_camera_pose`), then the kind ties each reference feature to the targets'
    features projected at that pose (``kind.from_scene``): 3D points in the targets' frame,
    planes in the desired camera frame. Nothing comes from a renderer. ``tTcd`` given (tests:
    the true pose) skips the PnP. ``targets`` is a :class:`vservo.scenes.TargetSet` (a target
    file, or a scene's targets in the world frame).

    Raises ``ValueError`` naming what was not found when the image shows no known target or
    too few of the chosen features.
    """
    how = "given"
    if tTcd is None:
        tTcd, how, _ = estimate_camera_pose(image, camera, targets)
    if tTcd is None:
        raise ValueError(
            f"reference image: no known target of {targets.name!r} found ({', '.join(targets.kinds())}); "
            "cannot tell where the goal is"
        )
    wTcd = np.asarray(tTcd, float)
    kind = get_kind(cfg.features)
    base = build_reference(image, camera, replace(cfg, scheme="ibvs"), min_features=1)
    meas = base.measurement
    truth = targets.truth(wTcd, camera)
    cdTw = inv_T(wTcd)
    tie = kind.from_scene(meas, truth, targets.seen_with(camera), wTcd)
    need = max(kind.defaults.reference_min, get_scheme(cfg.scheme).min_features)
    if tie.found < need:
        raise ValueError(
            f"reference image: found {tie.found} {kind.name} on the targets of {targets.name!r} (need at least {need})"
        )
    sub = meas.subset(np.array(tie.keep))
    if tie.points_w:
        # a common target frame: the fitted plane of the points (z = 0 when coplanar)
        P_w = np.array(tie.points_w)
        fin = np.isfinite(P_w).all(axis=1)
        c = P_w[fin].mean(axis=0)
        _, _, Vt = np.linalg.svd(P_w[fin] - c)
        R = Vt.T if np.linalg.det(Vt.T) > 0 else Vt.T @ np.diag([1, 1, -1])
        P_t = (P_w - c) @ R
        P_t[np.abs(P_t[:, 2]) < 1e-9, 2] = 0.0  # NaN rows stay NaN
        wTt = np.eye(4)
        wTt[:3, :3], wTt[:3, 3] = R, c
        cdTt = cdTw @ wTt
        P_cd = P_w @ cdTw[:3, :3].T + cdTw[:3, 3]
        model = FeatureModel(ids=sub.ids, points_t=P_t, Z_star=P_cd[:, 2], cdTt=cdTt)
    else:
        model = FeatureModel(ids=sub.ids, planes_cd=np.array(tie.planes_cd))
    ref = Reference(sub, model, camera, base.matcher, kind.name)
    return ref, wTcd, how


# --------------------------------------------------------------------------- the run
def servo_config_for(
    scene: Scene, scheme: str, features: str, dt: float, overrides: dict | None = None, robot: DiffDrive | None = None
) -> ServoConfig:
    """The servo configuration of a teach run: the scene's robot and camera mount (or ``robot``)."""
    rb = scene.robot if robot is None else robot
    return ServoConfig.defaults_for(scheme, features, dt=dt, robot=rb, **(overrides or {}))


class _Outputs:
    """The run folder's writers, or nothing at all (no ``out``)."""

    def __init__(self, opt: TeachOptions, dt: float, pan: bool = False):
        self.run = RunFolder(opt.out) if opt.out is not None else None
        run = self.run
        self.log = CsvLog(run.file("log.csv", "log") if run else None, LOG_COLUMNS + (PAN_LOG_COLUMNS if pan else []))
        self.flog = CsvLog(run.file("features.csv", "features_log") if run else None, FEATURE_LOG_COLUMNS)
        self.video = VideoOut(run.file("video.mp4", "video"), 1.0 / dt) if (run and opt.video) else None
        self.bag = None
        if run and opt.bag:
            from ._bag import RunBag

            self.bag = RunBag(run.file("run.mcap", "bag"), opt.scene.camera)
        self.frames_dir = None
        if run and opt.save_frames:
            self.frames_dir = run.path / "frames"
            self.frames_dir.mkdir(exist_ok=True)
            run.outputs["frames"] = str(self.frames_dir)

    def close(self) -> None:
        self.log.close()
        self.flog.close()
        if self.video is not None:
            self.video.close()
        if self.bag is not None:
            self.bag.close()

    def to_bag(self, frame, phase: str, status: str, v: float, omega: float, q) -> None:
        """One step into the bag: the frame, the command, phase and status, the true pose."""
        if self.bag is not None:
            self.bag.frame(frame.t, frame.image, phase)
            self.bag.command(frame.t, v, omega)
            self.bag.state(frame.t, phase, status)
            self.bag.odometry(frame.t, q, v, omega)


FEATURE_LOG_COLUMNS = ["step", "t", "id", "u", "v", "valid", "u_ref", "v_ref"]
#: a robot with a pan joint also logs the joint's angle [rad] and its command [rad/s]
PAN_LOG_COLUMNS = ["pan", "pan_rate"]


def _reference_points_w(reference: Reference, wTcd) -> np.ndarray | None:
    """The reference features' 3D points in the world (N, 3) [m] (finite rows), or None (no points)."""
    m = reference.model
    if m.points_t is None or m.cdTt is None:
        return None
    wTt = np.asarray(wTcd, float) @ m.cdTt
    P = np.asarray(m.points_t, float) @ wTt[:3, :3].T + wTt[:3, 3]
    P = P[np.isfinite(P).all(axis=1)]
    return P if len(P) else None


def _pan_target(robot: DiffDrive, features: str, points_w, wTcd, camera: Camera) -> PanTarget | None:
    """The approach's visibility target of a pan robot (None without a pan joint); refuses kinds
    without 3D points (the task keeps the target's points in view)."""
    if not robot.pan_joint:
        return None
    if points_w is None:
        raise ValueError(
            f"robot: a pan joint needs features with 3D points to keep in view (dots, tags, keypoints, ...); "
            f"features {features!r} have none"
        )
    cdTw = inv_T(wTcd)
    P_cd = points_w @ cdTw[:3, :3].T + cdTw[:3, 3]
    return PanTarget(points_w, float(np.mean(P_cd[:, 0] / P_cd[:, 2])), camera)


class _BorderWatch:
    """The smallest distance [px] of the reference features' points (projected at the true camera
    pose) to the image border over a run (negative: a point left the image; minus the image width:
    behind the camera), and the pan's extremes."""

    def __init__(self, points_w, camera: Camera, world: SimWorld):
        self.P, self.camera, self.world = points_w, camera, world
        self.min_px = math.nan
        self.max_abs_pan = 0.0

    def see(self) -> None:
        self.max_abs_pan = max(self.max_abs_pan, abs(self.world.pan))
        if self.P is None:
            return
        wTc = self.world.wTc()
        P_c = (self.P - wTc[:3, 3]) @ wTc[:3, :3]
        if not np.all(P_c[:, 2] > 1e-9):  # behind the camera: as far out as an image width
            b = -float(self.camera.width)
        else:
            uv, _ = self.camera.project(P_c)
            b = border_distance_px(uv, self.camera)
        self.min_px = b if not self.min_px <= b else self.min_px

    def pan_summary(self) -> dict:
        rb = self.world.robot
        return {
            "final_rad": float(self.world.pan),
            "max_abs_rad": float(max(self.max_abs_pan, abs(self.world.pan))),
            "limit_rad": float(rb.pan_limit),
            "rate_max_rad_s": float(rb.pan_rate_max),
        }


def run_teach(opt: TeachOptions | None = None, **kw) -> TeachResult:
    """Teach by showing in a rendered scene: reference, approach, handoff, servo.

    ``run_teach(TeachOptions(scene=..., seed=3))`` or ``run_teach(scene=..., seed=3)`` (keywords
    override the options' fields). Returns a :class:`TeachResult` (``to_dict()`` is summary.json).
    Bad input (a start off the ground, a reference that does not fit) raises ``ValueError``
    before anything is written.
    """
    from tqdm import tqdm

    opt = TeachOptions(**kw) if opt is None else (replace(opt, **kw) if kw else opt)
    t_start = time.perf_counter()
    scene = opt.scene
    camera = scene.camera
    start = tuple(opt.start) if opt.start is not None else scene.start
    scene.check_pose(start, "--start")
    features = opt.features or default_features(scene)
    robot = scene.robot if opt.robot is None else opt.robot
    cfg = servo_config_for(scene, opt.scheme, features, opt.dt, opt.servo_overrides, robot)
    rng = np.random.default_rng(opt.seed)

    # ---------------------------------------------------------------- reference
    if opt.reference_image is None:
        ref_rgb = render(scene, robot.mount.wTc(scene.goal), camera).rgb  # the pan (if any) at 0
        goal_true = scene.goal
    else:
        ref_rgb = opt.reference_image
        if ref_rgb.shape[:2] != (camera.height, camera.width):
            raise ValueError(
                f"--reference: expected a {camera.width}x{camera.height} image (the scene camera), "
                f"got {ref_rgb.shape[1]}x{ref_rgb.shape[0]}"
            )
        goal_true = None
    reference, wTcd, how = reference_from_scene(ref_rgb, camera, scene, cfg)
    points_w = _reference_points_w(reference, wTcd)
    pan_target = _pan_target(robot, features, points_w, wTcd, camera)
    rTc = robot.mount.rTc
    goal = planar_pose(wTcd @ inv_T(rTc))
    pregoal = (goal[0] - opt.standoff * math.cos(goal[2]), goal[1] - opt.standoff * math.sin(goal[2]), goal[2])
    gt = goal_true or goal

    outs = _Outputs(opt, opt.dt, robot.pan_joint)
    run = outs.run
    if run is not None:
        cv2.imwrite(str(run.file("reference.png", "reference")), cv2.cvtColor(ref_rgb, cv2.COLOR_RGB2BGR))
        config = {
            "run": {
                "scene": scene.name,
                "scene_source": scene.source,
                "start": list(start),
                "start_deg": [start[0], start[1], math.degrees(start[2])],
                "scheme": opt.scheme,
                "features": features,
                "seed": opt.seed,
                "standoff": opt.standoff,
                "odometry_noise": opt.odometry_noise,
                "reference": "reference.png",
                "goal_estimated": list(goal),
                "goal_from": how,
            },
            "camera": camera.to_dict(),
            "servo": cfg.to_dict(),
            "model": reference.model.to_dict(),
        }
        run.write_toml("config.toml", config, "config")
    head: dict[str, Any] = {
        "scheme": opt.scheme,
        "features": features,
        "seed": opt.seed,
        "scene": scene.name,
        "start": tuple(start),
        "goal": tuple(gt),
        "goal_estimated": tuple(goal),
        "goal_from": how,
    }
    if run is not None:  # written at the start as running, replaced at the end
        run.write_summary({**head, "status": "running", "converged": False, "stop_rule": "", "steps": 0})

    # the module's ``render`` looked up now: what renders the reference renders every frame
    world = SimWorld(scene, start, opt.dt, opt.odometry_noise, rng, render=render, robot=robot)
    # the reference features' distance to the image border along the run, from the true pose
    border = _BorderWatch(points_w, camera, world)
    q_est = np.array(start, float)
    bar = tqdm(
        total=None,
        disable=True if not opt.progress else None,
        file=sys.stderr,
        unit="step",
        dynamic_ncols=True,
        mininterval=0.25,
    )
    matchers: dict = {}
    localizer = Localizer(lambda img, pred: estimate_camera_pose(img, camera, scene, matchers, pred), rTc)
    step_no = [0]

    def record_approach(frame, v, w, q_e, res, scale, ref_xy, localized, pan_rate=None):
        guard.check()  # a signal whose exception was lost (a destructor, a C callback) ends the run here
        with guard.deferred():  # the step's row, frames and video frame: all of them or none
            border.see()
            _log_row(
                outs.log, step_no[0], frame.t, "approach", world.q, q_e, v, w, res, scale, *ref_xy, localized,
                _pan_cols(world, pan_rate),
            )  # fmt: skip
            outs.to_bag(frame, "approach", res.status if res is not None else "", v, w, world.q)
            if outs.video is not None:
                bgr = cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR)
                outs.video.write(annotate(bgr, lines=[f"approach  step {step_no[0]}", fmt_cmd(v, w)]))
        step_no[0] += 1
        bar.set_description("approach")
        bar.update(1)

    servo_q_est = q_est  # replaced by the approach's estimate

    def record_servo(frame, status, res, detail):
        guard.check()
        with guard.deferred():  # the step's row, frames and video frame: all of them or none
            j = step_no[0] - servo_start[0]
            bgr = cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR)
            if outs.frames_dir is not None:
                cv2.imwrite(str(outs.frames_dir / f"frame_{j:06d}.png"), bgr)
            rm, m = reference.measurement, res.measurement
            outs.flog.write_many(
                [
                    {
                        "step": step_no[0],
                        "t": frame.t,
                        "id": fid,
                        "u": m.uv_px[i, 0],
                        "v": m.uv_px[i, 1],
                        "valid": bool(m.valid[i]),
                        "u_ref": rm.uv_px[i, 0],
                        "v_ref": rm.uv_px[i, 1],
                    }
                    for i, fid in enumerate(m.ids[:200])
                ]
            )
            border.see()
            _log_row(
                outs.log, step_no[0], frame.t, "servo", world.q, servo_q_est, res.v, res.omega, res, res.saturation,
                math.nan, math.nan, False, _pan_cols(world, res.pan_rate if res is not None else 0.0),
            )  # fmt: skip
            outs.to_bag(frame, "servo", res.status, res.v, res.omega, world.q)
            if outs.video is not None:
                outs.video.write(
                    annotate(
                        bgr,
                        measurement=res.measurement,
                        reference=reference.measurement,
                        predicted_uv_px=res.predicted_uv_px,
                        status=res.status,
                        lines=[
                            f"servo {opt.scheme}/{features}  step {j}",
                            f"error {res.feature_error_px:.2f} px  margin {res.margin:.2f}",
                            fmt_cmd(res.v, res.omega),
                        ],
                    )
                )
        step_no[0] += 1
        bar.set_description(f"servo err {res.feature_error_px:.2f}px")
        bar.update(1)

    servo_start = [0]
    phases: list[dict] = []
    stop_rule, reason, interrupted = "", "", False
    handoff_info = None
    planned = None
    approach = None
    last = None
    final_command = None
    with Interrupts() as guard:  # SIGINT and SIGTERM; shares the CLI's guard when there is one
        try:
            # the goal the reference gives, and the pre-goal, must be places the robot can stand
            check_goal(scene, goal, "goal estimated from the reference")
            check_goal(scene, pregoal, f"pre-goal ({opt.standoff:g} m behind the goal)")
            approach, q_est = approach_phase(
                world, robot, localizer, reference, cfg, q_est, goal, pregoal, opt.standoff,
                opt.max_handoff_wait, record_approach, pan_target,
            )  # fmt: skip
            planned = approach.planned
            phases.append(approach.to_dict())
            handoff_info = approach.handoff.to_dict() if approach.handoff is not None else None
            if handoff_info is not None:
                handoff_info.update(step=step_no[0], t=world.clock())
            if approach.stop_rule:
                stop_rule, reason = approach.stop_rule, approach.reason
            else:
                servo_start[0] = step_no[0]
                servo_q_est = q_est
                servo = servo_phase(
                    world, reference, cfg, record_servo, first=approach.frame, max_steps=opt.max_servo_steps,
                    q_est=q_est,
                )  # fmt: skip
                last = servo.last
                phases.append(servo.to_dict())
                stop_rule, reason = servo.stop_rule, servo.reason
        except BaseException as exc:
            # a signal's exception can come out wrapped: raised inside a PyOpenGL call's ctypes
            # conversion it leaves as ctypes.ArgumentError (seen once in the SIGINT test under
            # load: exit 3 instead of 130); once a signal has come, it is what ended the run
            signalled = guard.signum is not None or isinstance(exc, KeyboardInterrupt)
            if not (signalled or isinstance(exc, Collision)):
                raise
            if not signalled:  # a collision: the robot stands where it was, the motion was refused
                stop_rule, reason = "collision", f"collision: {exc}"
            else:
                signum = guard.signum if guard.signum is not None else int(getattr(exc, "signum", signal.SIGINT))
                name = signal.Signals(signum).name
                interrupted, stop_rule, reason = True, "interrupted", f"interrupted ({name})"
            if approach is None:
                phases.append({"name": "approach", "steps": step_no[0], "time_s": world.clock()})
            elif len(phases) < 2 and not approach.stop_rule:
                n = step_no[0] - servo_start[0]
                phases.append({"name": "servo", "steps": n, "time_s": n * opt.dt})
            final_command = (0.0, 0.0)
        with guard.deferred():  # the cleanup runs to its end: a signal now only sets the flag
            if final_command is not None:  # the last command, stop, logged as its own row
                q_e = servo_q_est if servo_start[0] else q_est
                _log_row(
                    outs.log, step_no[0], world.clock(), "stop", world.q, q_e, 0.0, 0.0, None, 1.0, math.nan,
                    math.nan, False, _pan_cols(world, 0.0),
                )  # fmt: skip
                world.send(0.0, 0.0)
            bar.close()
            outs.close()
            q_true = world.truth()
            if run is not None and planned is not None:
                np.savetxt(
                    run.file("planned_path.csv", "planned_path"), planned, delimiter=",", header="x,y", comments=""
                )
            steps = outs.log.rows
            result = TeachResult(
                converged=stop_rule in CONVERGED_RULES,
                stop_rule=stop_rule,
                steps=steps,
                time_s=steps * opt.dt,
                final_feature_error_px=float(last.feature_error_px) if last is not None else math.nan,
                final_position_error_m=float(math.hypot(q_true[0] - gt[0], q_true[1] - gt[1])),
                final_heading_error_deg=float(abs(math.degrees(wrap_angle(q_true[2] - gt[2])))),
                phases=tuple(phases),
                reason=reason,
                interrupted=interrupted,
                final_pose=tuple(float(x) for x in q_true),
                final_margin=float(last.margin) if last is not None else math.nan,
                handoff=handoff_info,
                planned_time_s=approach.planned_time_s if approach is not None else math.nan,
                path_length_m=approach.path_length_m if approach is not None else math.nan,
                wall_time_s=time.perf_counter() - t_start,
                final_command=final_command or (),
                min_border_px=border.min_px,
                pan=border.pan_summary() if robot.pan_joint else None,
                **head,
            )
            if run is None:
                return result
            run.write_summary(result.to_dict())  # the result first: plots may fail or be cut
            if opt.plots:
                try:
                    from ._plots import teach_plots

                    run.outputs.update(teach_plots(run.path, reference, planned, scene))
                except Exception as exc:  # plots must not hide the run's result
                    result = replace(result, plot_error=f"{type(exc).__name__}: {exc}")
            d = run.write_summary(result.to_dict())
            return replace(result, outputs=d["outputs"])


#: the stop rules that count as converged
CONVERGED_RULES = ("feature_threshold", "settled", "pose_threshold")


def _pan_cols(world: SimWorld, pan_rate) -> dict:
    """The log's pan columns (a robot with a pan joint; none otherwise)."""
    if not world.robot.pan_joint:
        return {}
    return {"pan": world.pan, "pan_rate": 0.0 if pan_rate is None else pan_rate}


def _log_row(logf, step, t, phase, q, q_est, v, w, res, scale, xr, yr, localized, extra=None):
    logf.write(
        {
            **(extra or {}),
            "step": step,
            "t": t,
            "phase": phase,
            "x": q[0],
            "y": q[1],
            "phi": q[2],
            "x_est": q_est[0],
            "y_est": q_est[1],
            "phi_est": q_est[2],
            "v": v,
            "omega": w,
            "feature_error_px": res.feature_error_px if res is not None else math.nan,
            "margin": res.margin if res is not None else math.nan,
            "n_features": res.n_features if res is not None else 0,
            "status": res.status if res is not None else "",
            "stop_rule": res.stop_rule if res is not None else "",
            "error_norm": res.error_norm if res is not None else math.nan,
            "saturation": scale,
            "x_ref": xr,
            "y_ref": yr,
            "localized": localized,
        }
    )
