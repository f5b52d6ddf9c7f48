r"""Teach by showing: approach with the MPC, hand off, servo on image features — in a rendered scene.

The run (:func:`run_teach`):

1. **Reference.** The user's reference image, or one rendered at the scene's goal. Its
   features are measured; the known targets seen in it (tags, dots, poster) give the desired
   camera pose ``wTcd`` by PnP, hence the goal robot pose. Reference features are tied to the
   scene's geometry (3D points, planes) by projecting the scene at ``wTcd``.
2. **Approach.** A quintic path from the start to a pre-goal pose (``standoff`` behind the goal,
   on its heading, so that the final servo runs straight ahead), the time-optimal velocity
   profile, tracked by the closed-form MPC. The robot pose used by the MPC is odometry (with
   optional multiplicative noise, seeded) corrected by the PnP pose estimate whenever a known
   target is seen.
3. **Handoff** once the profile is finished and every reference feature is seen and matched
   with a positive stability margin (logged as ``handoff``).
4. **Servo** with :func:`vservo.servo.app._pipeline.servo_step` until converged, a time-out or a safe
   stop (features lost beyond the hold policy).
"""

from __future__ import annotations

import contextlib
import math
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from vservo.control import MPCTracker, path_between_poses, tracking_error, unicycle_step, velocity_profile
from vservo.scenes import Dots, Poster, Scene, Tag, render
from vservo.vision import (
    Camera,
    KeypointMatcher,
    detect_dots,
    detect_tags,
    inv_T,
    solve_pnp,
    wrap_angle,
)

from ._draw import annotate, fmt_cmd
from ._pipeline import (
    FeatureModel,
    Reference,
    ServoConfig,
    StepState,
    build_reference,
    servo_step,
)
from ._runfolder import CsvLog, RunFolder, VideoOut

__all__ = ["TeachOptions", "TeachError", "run_teach", "estimate_camera_pose", "planar_pose", "reference_from_scene"]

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
    "error_norm",
    "saturation",
    "x_ref",
    "y_ref",
    "localized",
]


#: weight of a PnP pose estimate against odometry, per frame (a complementary filter)
LOCALIZATION_GAIN = 0.2
LOCALIZATION_GATE_M, LOCALIZATION_GATE_RAD = 0.15, math.radians(8.0)  # innovation gate vs odometry
LOCALIZATION_FULL_RANGE_M = 1.2  # full gain within this range of the target frame's origin, (r0/r)^2 beyond
#: replan from the corrected pose once the target has been seen for this many frames after at
#: least REPLAN_MIN_BLIND frames without it (the odometry drift is then corrected, and the MPC
#: alone could not remove a lateral offset near the end of the path)
REPLAN_AFTER_SEEN, REPLAN_MIN_BLIND, REPLAN_MIN_DIST = 8, 10, 0.25
#: hand off past the pre-goal once the (estimated) robot is on the goal's line, or at the path's end
HANDOFF_LATERAL_M, HANDOFF_HEADING_RAD = 0.003, math.radians(0.6)


class TeachError(RuntimeError):
    """The run itself failed (not bad input): e.g. the handoff criterion was never met."""


@dataclass(eq=False)
class TeachOptions:
    scene: Scene
    out: Path
    start: tuple | None = None
    reference_image: np.ndarray | None = None  # RGB uint8; None: rendered at the scene goal
    scheme: str = "ibvs"
    features: str | None = None
    standoff: float = 0.3  # m
    dt: float = 0.05  # s
    odometry_noise: float = 0.01  # relative std of v and omega increments
    seed: int = 0
    save_frames: bool = False
    video: bool = True
    plots: bool = True
    max_servo_steps: int = 600
    max_handoff_wait: int = 60
    progress: bool = True
    servo_overrides: dict = field(default_factory=dict)


def planar_pose(wTr) -> tuple[float, float, float]:
    """(x, y, phi) of a robot pose ``wTr`` (its x axis projected on the ground)."""
    return float(wTr[0, 3]), float(wTr[1, 3]), math.atan2(wTr[1, 0], wTr[0, 0])


def default_features(scene: Scene) -> str:
    kinds = {t.kind for t in scene.targets}
    for kind, feat in (
        ("dots", "dots"),
        ("tag", "tags"),
        ("frame", "lines"),
        ("tape", "lines"),
        ("region", "regions"),
        ("poster", "keypoints"),
    ):
        if kind in kinds:
            return feat
    raise ValueError(f"scene {scene.name!r}: has no targets to servo on")


# --------------------------------------------------------------------------- pose from known targets
def estimate_camera_pose(image, camera: Camera, scene: Scene, matchers: dict | None = None, wTc_pred=None):
    """``wTc`` from the known targets seen in ``image`` (tags, else dots, else poster), or None.

    Returns ``(wTc, how, reproj_px)``. With a prediction ``wTc_pred``, an ambiguous planar pose
    (the two IPPE solutions fit about equally well: small or far targets) is resolved by taking
    the solution nearer to the prediction.
    """
    tags = [t for t in scene.targets if isinstance(t, Tag)]
    if tags:
        families = {t.family for t in tags}
        P_w, uv = [], []
        for fam in families:
            ts = detect_tags(image, fam)
            for tid, corners in zip(ts.ids, ts.corners_px):
                for t in tags:
                    if t.family == fam and t.marker_id == int(tid):
                        P_w.extend(p for _, p in t.points)
                        uv.extend(corners)
        if len(P_w) >= 4:
            return _pnp_world(np.array(P_w), np.array(uv), camera, "tags", wTc_pred)
    for t in scene.targets:
        if isinstance(t, Dots) and len(t.points) >= 4:
            res = _dots_pose(image, camera, t)
            if res is not None:
                return res
    for t in scene.targets:
        if isinstance(t, Poster):
            matchers = matchers if matchers is not None else {}
            if t.name not in matchers:
                matchers[t.name] = KeypointMatcher(t.image, n_features=1500)
            m = matchers[t.name].match(image)
            if len(m.ref_index) >= 12:
                P_w = t._to_w(t.image_to_target(m.ref_uv_px))
                return _pnp_world(P_w, m.uv_px, camera, "poster", wTc_pred)
    return None, "none", math.nan


def _pnp_world(P_w, uv, camera, how, wTc_pred=None):
    # express in a frame where the points are planar if they are (IPPE is exact for planes)
    c = P_w.mean(axis=0)
    _, _, Vt = np.linalg.svd(P_w - c)
    wTf = np.eye(4)
    wTf[:3, :3] = Vt.T if np.linalg.det(Vt.T) > 0 else Vt.T @ np.diag([1, 1, -1])
    wTf[:3, 3] = c
    P_f = (P_w - c) @ wTf[:3, :3]
    planar = np.abs(P_f[:, 2]).max() < 1e-6
    if planar:
        P_f[:, 2] = 0.0
    try:
        res = solve_pnp(P_f, uv, camera, "ippe" if planar else "sqpnp")
    except (ValueError, cv2.error):
        return None, "none", math.nan
    sols = [sol for sol in res.solutions if sol.cTt[2, 3] > 0]
    if not sols:
        return None, "none", math.nan
    best = sols[0]
    if wTc_pred is not None and len(sols) > 1 and sols[1].reproj_px < 2.0 * max(sols[0].reproj_px, 0.05):

        def dist(sol):
            wTc = wTf @ inv_T(sol.cTt)
            return np.linalg.norm(wTc[:3, 3] - wTc_pred[:3, 3]) + 0.5 * np.linalg.norm(wTc[:3, 2] - wTc_pred[:3, 2])

        best = min(sols[:2], key=dist)
    return wTf @ inv_T(best.cTt), how, best.reproj_px


def _dots_pose(image, camera, target: Dots):
    from itertools import permutations

    dots = detect_dots(image)
    if len(dots) < 4:
        return None
    P_w = np.array([p for _, p in target.points])
    n = len(P_w)
    if n > 6 or len(dots) > 12:
        return None
    best = None
    for combo in permutations(range(len(dots)), n):
        uv = dots.uv_px[list(combo)]
        wTc, how, err = _pnp_world(P_w, uv, camera, "dots")
        if wTc is not None and (best is None or err < best[2]):
            best = (wTc, how, err)
    return best if best is not None and best[2] < 1.0 else None


# --------------------------------------------------------------------------- reference from scene
def reference_from_scene(image, camera: Camera, scene: Scene, cfg: ServoConfig) -> tuple[Reference, np.ndarray, str]:
    """Reference (features tied to the scene's geometry) and the desired camera pose ``wTcd``.

    Raises ``ValueError`` naming what was not found when the image shows no known target or
    too few of the chosen features.
    """
    wTcd, how, err = estimate_camera_pose(image, camera, scene)
    if wTcd is None:
        kinds = sorted({t.kind for t in scene.targets})
        raise ValueError(
            f"reference image: no known target of scene {scene.name!r} found ({', '.join(kinds)}); "
            "cannot tell where the goal is"
        )
    base = build_reference(image, camera, replace(cfg, scheme="ibvs"), min_features=1)
    meas = base.measurement
    truth = scene.truth(wTcd, camera)
    cdTw = inv_T(wTcd)
    kind = cfg.features
    keep, pts_w, planes = [], [], []
    if kind in ("dots", "tags"):
        cand = {p["id"]: p for p in truth["points"]}
        for i, fid in enumerate(meas.ids):
            if not meas.valid[i]:
                continue
            if kind == "tags":
                p = cand.get(fid)
            else:
                d = [
                    (np.linalg.norm(p["uv_px"] - meas.uv_px[i]), p) for p in cand.values() if p["id"].startswith("dot")
                ]
                p = min(d, key=lambda x: x[0])[1] if d else None
                if p is not None and np.linalg.norm(p["uv_px"] - meas.uv_px[i]) > 4.0:
                    p = None
            if p is not None:
                keep.append(i)
                pts_w.append(p["P_w"])
    elif kind == "keypoints":
        # every reference keypoint keeps its row (the matcher reports them all); those off the
        # poster get no 3D point (NaN) and are used with the default depth
        posters = [t for t in scene.targets if isinstance(t, Poster)] or [t for t in scene.targets]
        for i in range(len(meas)):
            ray = np.array([*meas.values[i], 1.0])
            P = None
            for t in posters:
                P = _ray_plane(wTcd, ray, t)
                if P is not None:
                    break
            keep.append(i)
            pts_w.append(P if P is not None else np.full(3, np.nan))
    elif kind == "lines":
        for i in range(len(meas)):
            if not meas.valid[i]:
                continue
            rho, th = meas.values[i]
            best, bd = None, 1e9
            for ln in truth["lines"]:
                dth = abs(wrap_angle(th - ln["theta"]))
                r = ln["rho"]
                if dth > math.pi / 2:
                    dth, r = math.pi - dth, -r
                d = dth * 50 + abs(rho - r) * 50
                if d < bd:
                    best, bd = ln, d
            if best is not None and bd < 0.5:
                keep.append(i)
                planes.append(best["plane_c"])
    elif kind == "regions":
        region_targets = {t.name for t in scene.targets if t.kind == "region"}
        regs = [r for r in truth["regions"] if r["target"] in region_targets]
        for i in range(len(meas)):
            if not meas.valid[i] or not regs:
                continue
            d = [(np.linalg.norm(r["centroid_px"] - meas.uv_px[i]), r) for r in regs]
            dist, r = min(d, key=lambda x: x[0])
            if dist < 3.0 and abs(r["area_px"] - meas.extra["area_px"][i]) < 0.05 * r["area_px"]:
                t = scene.target(r["target"])
                keep.append(i)
                n_c = cdTw[:3, :3] @ t.plane_w[:3]
                planes.append(np.append(n_c, t.plane_w[:3] @ wTcd[:3, 3] + t.plane_w[3]))
    need = 4 if kind in ("dots", "tags") else (20 if kind == "keypoints" else 1)
    if cfg.scheme in ("pbvs", "hybrid"):
        need = max(need, 4)
    found = len(keep) if kind != "keypoints" else int(np.isfinite(np.array(pts_w)).all(axis=1).sum())
    if found < need:
        raise ValueError(f"reference image: found {found} {kind} on the scene's targets (need at least {need})")
    keep = np.array(keep)
    sub = meas.subset(keep)
    if pts_w:
        # a common target frame: the fitted plane of the points (z = 0 when coplanar)
        P_w = np.array(pts_w)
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
        model = FeatureModel(sub.ids, P_t, None, P_cd[:, 2], cdTt)
    else:
        model = FeatureModel(sub.ids, None, np.array(planes), None, None)
    ref = Reference(sub, model, camera, base.matcher if kind == "keypoints" else None)
    return ref, wTcd, how


def _ray_plane(wTcd, ray_c, target):
    """World point where the camera ray hits ``target``'s rectangle (None if it misses)."""
    n = target.wTt[:3, 2]
    o = wTcd[:3, 3]
    d = wTcd[:3, :3] @ ray_c
    den = n @ d
    if abs(den) < 1e-9:
        return None
    s = n @ (target.wTt[:3, 3] - o) / den
    if s <= 0:
        return None
    P = o + s * d
    P_t = inv_T(target.wTt)[:3, :3] @ P + inv_T(target.wTt)[:3, 3]
    if isinstance(target, Poster) and (abs(P_t[0]) > target.width / 2 - 1e-3 or abs(P_t[1]) > target.height / 2 - 1e-3):
        return None
    return P


# --------------------------------------------------------------------------- the run
def approach_path(q_start, pregoal, goal, step: float = 0.01):
    """Start -> pre-goal (quintic Hermite, headings matched) then straight on to the goal.

    The straight end lets the MPC settle on the goal's line before the handoff at the
    pre-goal: a unicycle cannot remove a lateral offset once it stands still. Both pieces are
    sampled every ``step`` m and joined by one C² interpolating spline.
    """
    from vservo.control import SplinePath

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


class _Interrupted(Exception):
    pass


def servo_config_for(scene: Scene, scheme: str, features: str, dt: float, overrides: dict | None = None) -> ServoConfig:
    """The servo configuration of a teach run: the scene's robot and camera mount."""
    return ServoConfig.defaults_for(scheme, features, dt=dt, robot=scene.robot, **(overrides or {}))


def run_teach(opt: TeachOptions) -> dict:
    """Run approach + servo; write the run folder; return the summary (see CLI.md ``teach``)."""
    from tqdm import tqdm

    t_start = time.perf_counter()
    scene = opt.scene
    camera = scene.camera
    start = tuple(opt.start) if opt.start is not None else scene.start
    scene.check_pose(start, "--start")
    features = opt.features or default_features(scene)
    cfg = servo_config_for(scene, opt.scheme, features, opt.dt, opt.servo_overrides)
    rng = np.random.default_rng(opt.seed)
    run = RunFolder(opt.out)

    # ---------------------------------------------------------------- reference
    if opt.reference_image is None:
        ref_rgb = render(scene, scene.rig.wTc(scene.goal), camera).rgb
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
    rTc = scene.rig.rTc
    goal = planar_pose(wTcd @ inv_T(rTc))
    cv2.imwrite(str(run.file("reference.png", "reference")), cv2.cvtColor(ref_rgb, cv2.COLOR_RGB2BGR))
    pregoal = (goal[0] - opt.standoff * math.cos(goal[2]), goal[1] - opt.standoff * math.sin(goal[2]), goal[2])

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
    logf = CsvLog(run.file("log.csv", "log"), LOG_COLUMNS)
    video = VideoOut(run.file("video.mp4", "video"), 1.0 / opt.dt) if opt.video else None
    flog = CsvLog(run.file("features.csv", "features_log"), ["step", "t", "id", "u", "v", "valid", "u_ref", "v_ref"])
    frames_dir = None
    if opt.save_frames:
        frames_dir = run.path / "frames"
        frames_dir.mkdir(exist_ok=True)
        run.outputs["frames"] = str(frames_dir)

    summary = {
        "converged": False,
        "interrupted": False,
        "scheme": opt.scheme,
        "features": features,
        "seed": opt.seed,
        "scene": scene.name,
        "start": list(start),
        "goal": list(goal_true or goal),
        "goal_estimated": list(goal),
        "goal_from": how,
        "phases": [],
        "steps": 0,
        "reason": "",
    }
    old_handler = signal.getsignal(signal.SIGINT)

    def on_sigint(signum, frame):
        raise _Interrupted()

    with contextlib.suppress(ValueError):  # not the main thread
        signal.signal(signal.SIGINT, on_sigint)

    q_true = np.array(start, float)
    q_est = q_true.copy()
    step = 0
    t = 0.0
    # disable=None: tqdm stays quiet when stderr is not a terminal (CI logs, pipes)
    bar = tqdm(
        total=None,
        disable=True if not opt.progress else None,
        file=sys.stderr,
        unit="step",
        dynamic_ncols=True,
        mininterval=0.25,
    )
    last = {}
    planned = None
    try:
        # ------------------------------------------------------------ approach
        t0_phase, step0 = t, step
        rb = scene.robot

        def plan(q_from, v_start):
            path = approach_path(q_from, pregoal, goal)
            profile = velocity_profile(
                path,
                at_max=rb.a_max,
                ar_max=rb.ar_max,
                v_max=rb.v_max,
                wheel=rb,
                v_start=min(max(v_start, 0.0), 0.9 * rb.v_max),
                v_end=0.0,
            )
            traj = profile.trajectory(opt.dt)
            # the handoff may happen once the reference has passed the pre-goal (standoff from the goal)
            d_goal = np.hypot(traj.x - goal[0], traj.y - goal[1])
            past = np.flatnonzero(d_goal <= opt.standoff + 1e-9)
            k_pre = int(past[0]) if len(past) else len(traj.t) - 1
            return path, profile, traj, MPCTracker(traj), k_pre

        path, profile, traj, tracker, k_pre = plan(start, 0.0)
        planned = np.column_stack([traj.x, traj.y])
        planned_all = [planned]
        summary["planned_time_s"] = float(profile.traversal_time)
        summary["path_length_m"] = float(path.length)
        handoff_state = None
        matchers = {}
        k, waited, unseen, seen, replans, last_blind = 0, 0, 0, 0, 0, 0
        v = 0.0
        while True:
            n_traj = len(traj.t)
            wTc = scene.rig.wTc(q_true)
            frame = render(scene, wTc, camera, depth=False)
            wTc_est, _, reproj = estimate_camera_pose(frame.rgb, camera, scene, matchers, scene.rig.wTc(q_est))
            localized = False
            if wTc_est is not None and reproj < 1.0:
                q_meas = np.array(planar_pose(wTc_est @ inv_T(rTc)))
                d = q_meas - q_est
                d[2] = wrap_angle(d[2])
                # plausible (camera height as mounted) and consistent with odometry (gate)
                if (
                    abs(wTc_est[2, 3] - rTc[2, 3]) < 0.05
                    and math.hypot(d[0], d[1]) < LOCALIZATION_GATE_M
                    and abs(d[2]) < LOCALIZATION_GATE_RAD
                ):
                    # a far target gives a poor pose (its error grows with the square of the range)
                    rng_m = float(np.linalg.norm(inv_T(wTc_est)[:3, 3]))
                    gain = LOCALIZATION_GAIN * min(1.0, (LOCALIZATION_FULL_RANGE_M / max(rng_m, 1e-3)) ** 2)
                    q_est = q_est + gain * d
                    localized = True
            seen, unseen = (seen + 1, unseen) if localized else (0, unseen + 1)
            # re-acquired the target after flying blind on odometry: replan from the corrected pose
            if (
                localized
                and seen == REPLAN_AFTER_SEEN
                and last_blind >= REPLAN_MIN_BLIND
                and replans < 3
                and math.hypot(pregoal[0] - q_est[0], pregoal[1] - q_est[1]) > REPLAN_MIN_DIST
            ):
                path, profile, traj, tracker, k_pre = plan(q_est, v)
                planned_all.append(np.column_stack([traj.x, traj.y]))
                replans += 1
                k = 0
                n_traj = len(traj.t)
            if not localized:
                last_blind = unseen
            handoff = False
            res = None
            kk = min(k, n_traj - 1)
            e_trk = tracking_error(q_est, (traj.x[kk], traj.y[kk], traj.phi[kk]))
            lined_up = seen >= 5 and abs(e_trk[1]) < HANDOFF_LATERAL_M and abs(e_trk[2]) < HANDOFF_HEADING_RAD
            if k >= k_pre and (lined_up or k >= n_traj - 1):
                res, _ = servo_step(frame.rgb, t, reference, cfg, StepState())
                # NaN margin: not defined for the law (posture PBVS) - only a known bad margin blocks
                handoff = res.status == "ok" and not res.margin <= 0
                waited += k >= n_traj - 1
            if handoff:
                handoff_state = res
                break
            if waited > opt.max_handoff_wait:
                break
            if k < n_traj - 1:
                v, w = tracker.command(kk, q_est)
                (v, w), scale = rb.saturate([v, w])
            else:  # the profile is done: wait (standing) for the handoff criterion
                v, w, scale = 0.0, 0.0, 1.0
            _log_row(logf, step, t, "approach", q_true, q_est, v, w, res, scale, traj.x[kk], traj.y[kk], localized)
            if video is not None:
                video.write(annotate(frame.bgr, lines=[f"approach  step {step}", fmt_cmd(v, w)]))
            q_true = _unicycle(q_true, v, w, opt.dt)
            nv = 1 + opt.odometry_noise * rng.standard_normal(2)
            q_est = _unicycle(q_est, v * nv[0], w * nv[1], opt.dt)
            step += 1
            k += 1
            t += opt.dt
            bar.set_description(f"approach {k}/{n_traj}")
            bar.update(1)
        planned = np.vstack(planned_all)
        np.savetxt(run.file("planned_path.csv", "planned_path"), planned, delimiter=",", header="x,y", comments="")
        summary["phases"].append(
            {"name": "approach", "steps": step - step0, "time_s": t - t0_phase, "replans": replans}
        )
        if handoff_state is None:
            summary["reason"] = "handoff criterion not met (features not all seen with a positive margin)"
            raise TeachError(summary["reason"])
        summary["handoff"] = {
            "step": step,
            "t": t,
            "margin": handoff_state.margin,
            "feature_error_px": handoff_state.feature_error_px,
            "criterion": "all reference features seen and matched, stability margin > 0",
        }
        # ------------------------------------------------------------ servo
        t0_phase, step0 = t, step
        state = StepState()
        reason = "time-out"
        for j in range(opt.max_servo_steps):
            wTc = scene.rig.wTc(q_true)
            frame = render(scene, wTc, camera, depth=False)
            if frames_dir is not None:
                cv2.imwrite(str(frames_dir / f"frame_{j:06d}.png"), frame.bgr)
            res, state = servo_step(frame.rgb, t, reference, cfg, state)
            last = {"res": res}
            rm, m = reference.measurement, res.measurement
            flog.write_many(
                [
                    {
                        "step": step,
                        "t": t,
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
            _log_row(
                logf, step, t, "servo", q_true, q_est, res.v, res.omega, res, res.saturation, math.nan, math.nan, False
            )
            if video is not None:
                video.write(
                    annotate(
                        frame.bgr,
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
            bar.set_description(f"servo err {res.feature_error_px:.2f}px")
            bar.update(1)
            if res.converged:
                reason = "converged"
                step += 1
                t += opt.dt
                break
            if res.status == "stop":
                reason = "safe stop: features lost beyond the hold policy"
                step += 1
                t += opt.dt
                break
            q_true = _unicycle(q_true, res.v, res.omega, opt.dt)
            q_est = _unicycle(q_est, res.v, res.omega, opt.dt)
            step += 1
            t += opt.dt
        summary["phases"].append({"name": "servo", "steps": step - step0, "time_s": t - t0_phase})
        summary["converged"] = reason == "converged"
        summary["reason"] = reason
    except _Interrupted:
        summary["interrupted"] = True
        summary["reason"] = "interrupted (SIGINT)"
    finally:
        with contextlib.suppress(ValueError):
            signal.signal(signal.SIGINT, old_handler)
        bar.close()
        logf.close()
        flog.close()
        if video is not None:
            video.close()
        gt = goal_true or goal
        res = last.get("res")
        summary.update(
            {
                "steps": logf.rows,
                "time_s": t,
                "wall_time_s": time.perf_counter() - t_start,
                "final_pose": list(q_true),
                "final_position_error_m": float(math.hypot(q_true[0] - gt[0], q_true[1] - gt[1])),
                "final_heading_error_deg": float(abs(math.degrees(wrap_angle(q_true[2] - gt[2])))),
                "final_feature_error_px": float(res.feature_error_px) if res is not None else math.nan,
                "final_margin": float(res.margin) if res is not None else math.nan,
            }
        )
        if opt.plots:
            try:
                from ._plots import teach_plots

                run.outputs.update(teach_plots(run.path, reference, planned, scene))
            except Exception as exc:  # plots must not hide the run's result
                summary["plot_error"] = f"{type(exc).__name__}: {exc}"
        run.write_summary(summary)
    return summary


def _unicycle(q, v, w, dt):
    """Exact arc integration of the unicycle over ``dt`` (heading wrapped)."""
    out = np.array(unicycle_step(q, v, w, dt, "exact"), float)
    out[2] = wrap_angle(out[2])
    return out


def _log_row(logf, step, t, phase, q, q_est, v, w, res, scale, xr, yr, localized):
    logf.write(
        {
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
            "error_norm": res.error_norm if res is not None else math.nan,
            "saturation": scale,
            "x_ref": xr,
            "y_ref": yr,
            "localized": localized,
        }
    )
