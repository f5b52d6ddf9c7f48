"""``vservo teach``: teach by showing in a rendered scene — approach, hand off, servo."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ._cliutil import (
    EXIT_FAILED,
    EXIT_OK,
    UserError,
    add_force_flag,
    add_json_flag,
    check_camera,
    check_input_file,
    check_output_dir,
    emit_json,
    fmt_value,
    integer,
    load_camera_arg,
    number,
    parse_pose,
    read_image_arg,
    seed_type,
)

HELP = "teach by showing: approach with MPC, then servo on image features, in a rendered scene"

#: shortest control period [s]: below it the run is thousands of renders per simulated second
MIN_DT_S = 1e-3
#: most servo-phase steps (--max-steps): at the renderer's 20-50 frames/s, 30-80 minutes
MAX_SERVO_STEPS = 100_000
#: most approach steps: the planned approach is refused when even its lower bound (straight
#: line at the limits of speed and acceleration) needs more (7-17 minutes of rendering)
MAX_APPROACH_STEPS = 20_000


def add_arguments(p) -> None:
    from vservo.servo.kinds import KINDS  # the registry names every kind (no list kept here)

    p.add_argument("--scene", help="built-in scene or scene TOML (default: default; not with --target)")
    p.add_argument("--reference", help="reference image taken at the goal (default: rendered at the scene's goal)")
    p.add_argument(
        "--target",
        metavar="TARGET",
        help="target file ([[targets]] tables): make a goal folder from the --reference photo, without a scene",
    )
    p.add_argument("--camera", metavar="CAM", help="with --target: the calibration of the camera that took the photo")
    p.add_argument(
        "--robot",
        metavar="TOML",
        help="the robot and camera mount (a [robot] table as in scene files, e.g. with pan_joint = true); "
        "with --scene it replaces the scene's robot; with --target the default is the scene format's "
        "defaults, a level camera 0.3 m up, 0.1 m ahead of the axle",
    )
    p.add_argument("--start", help="start pose x,y,phi_deg (default: the scene's start)")
    p.add_argument("--scheme", default="ibvs", choices=["ibvs", "pbvs", "hybrid"], help="servo scheme (default ibvs)")
    p.add_argument(
        "--features",
        choices=list(KINDS),
        help="features to servo on (default: the scene's first kind: dots, tags, lines, regions, keypoints)",
    )
    p.add_argument("--out", required=True, help="run folder to write (new or empty, unless --force)")
    add_force_flag(p)
    p.add_argument("--save-frames", action="store_true", help="save servo-phase frames as lossless PNGs in frames/")
    p.add_argument("--no-video", action="store_true", help="do not write video.mp4")
    p.add_argument("--bag", action="store_true", help="also write the run as an MCAP ROS 2 bag (run.mcap)")
    p.add_argument(
        "--standoff",
        type=number(0.0, what="a distance [m]"),
        default=0.3,
        help="pre-goal distance behind the goal [m] (default 0.3; the pre-goal must be on the map)",
    )
    p.add_argument(
        "--dt",
        type=number(MIN_DT_S, what="a control period [s]"),
        default=0.05,
        help="control period [s] (default 0.05; at most the robot radius / v_max)",
    )
    p.add_argument(
        "--odometry-noise",
        type=number(0.0, 1.0, hi_open=True, what="a relative standard deviation"),
        default=0.01,
        help="relative std of odometry increments (default 0.01)",
    )
    p.add_argument(
        "--max-steps",
        type=integer(1, MAX_SERVO_STEPS, "30-80 minutes of rendering"),
        default=600,
        help="servo-phase step limit (default 600)",
    )
    p.add_argument("--seed", type=seed_type(), default=0, help="random seed (odometry noise); recorded in the outputs")
    add_json_flag(p)


def check_scene(scene, start, dt: float, standoff: float, user_reference: bool, robot=None) -> None:
    """Refuse a scene and options that would not fit in memory, take forever or leave the map.

    The approach's duration is bounded below by a straight line at the robot's limits of speed
    and acceleration, ``max(d / v_max, 2 sqrt(d / a_max))``; the planned path is longer.
    """
    check_camera(scene.camera, scene.source)
    rb = robot if robot is not None else scene.robot
    # one step at full speed must stay within the footprint: walls are checked once a step
    dt_max = rb.radius / rb.v_max
    if dt > dt_max:
        raise UserError(
            f"--dt: expected a control period <= {dt_max:.4g} s (the robot radius {rb.radius:g} m / v_max "
            f"{rb.v_max:g} m/s: one step must not move farther than the footprint), got {fmt_value(dt)}",
            "--dt",
        )
    goal = scene.goal
    pregoal = (goal[0] - standoff * math.cos(goal[2]), goal[1] - standoff * math.sin(goal[2]), goal[2])
    if not user_reference:  # with a user's photo the goal is known after PnP only (checked by the run)
        try:
            scene.check_pose(pregoal, "pre-goal")
        except ValueError as exc:
            raise UserError(f"--standoff {fmt_value(standoff)}: {exc}", "--standoff") from None
    d = math.hypot(pregoal[0] - start[0], pregoal[1] - start[1])
    t_min = max(d / rb.v_max, 2.0 * math.sqrt(d / rb.a_max))
    if t_min / dt > MAX_APPROACH_STEPS:
        raise UserError(
            f"{scene.source}: the approach over {d:.3g} m at robot v_max = {rb.v_max:g} m/s, a_max = {rb.a_max:g} "
            f"m/s^2 takes at least {t_min:.6g} s = {t_min / dt:.0f} steps of {dt:g} s, above the limit "
            f"{MAX_APPROACH_STEPS} steps",
            scene.source,
        )


def options_from_args(args, out: Path):
    from vservo.scenes import load_scene

    from ._teach import TeachOptions

    start = parse_pose(args.start, "--start") if args.start else None
    ref = read_image_arg(args.reference, "--reference") if args.reference else None
    scene = load_scene(args.scene or "default")
    if start is not None:
        scene.check_pose(start, "--start")
    cam = scene.camera
    if ref is not None and ref.shape[:2] != (cam.height, cam.width):
        raise UserError(
            f"--reference {args.reference}: expected a {cam.width}x{cam.height} image (the scene camera), "
            f"got {ref.shape[1]}x{ref.shape[0]}",
            "--reference",
        )
    inputs = {"--reference": args.reference}
    if args.scene and Path(str(args.scene)).is_file():
        inputs["--scene"] = args.scene
    robot = None
    if getattr(args, "robot", None) is not None:
        from vservo.scenes import SceneError, load_robot

        check_input_file(args.robot, "--robot", text=True, what="TOML file")
        inputs["--robot"] = args.robot
        try:
            robot = load_robot(args.robot)
        except SceneError as exc:
            raise UserError(str(exc), "--robot") from None
    check_output_dir(out, "--out", inputs)
    check_scene(scene, start or scene.start, args.dt, args.standoff, ref is not None, robot)
    if robot is not None:
        from ._teach import default_features, servo_config_for

        try:  # a robot the scheme or features cannot drive (a pan joint: ibvs on point features)
            servo_config_for(scene, args.scheme, args.features or default_features(scene), args.dt, robot=robot)
        except ValueError as exc:
            raise UserError(f"--robot {args.robot}: {exc}", "--robot") from None
    from ._runfolder import TEACH_OUTPUTS, prepare_run_folder

    prepare_run_folder(out, getattr(args, "force", False), TEACH_OUTPUTS)  # last: nothing refused after it
    return TeachOptions(
        scene=scene,
        out=out,
        start=start,
        reference_image=ref,
        scheme=args.scheme,
        features=args.features,
        standoff=args.standoff,
        dt=args.dt,
        odometry_noise=args.odometry_noise,
        seed=args.seed,
        save_frames=args.save_frames,
        video=not args.no_video,
        plots=True,
        max_servo_steps=args.max_steps,
        progress=not args.json,
        bag=getattr(args, "bag", False),
        robot=robot,
    )


def report(summary: dict, as_json: bool) -> int:
    if as_json:
        emit_json(summary)
    else:
        state = (
            f"converged ({summary.get('stop_rule', '')})"
            if summary["converged"]
            else f"did not converge ({summary.get('reason', '')})"
        )

        def num(key, fmt, scale=1.0):
            v = summary.get(key)
            return "n/a" if v is None else format(v * scale, fmt)

        print(
            f"teach: {state} after {summary['steps']} steps ({summary.get('time_s') or 0:.1f} s simulated); "
            f"final error {num('final_feature_error_px', '.3f')} px, {num('final_position_error_m', '.2f', 100)} cm, "
            f"{num('final_heading_error_deg', '.2f')} deg",
            file=sys.stderr,
        )
        print(f"outputs in {Path(summary['outputs']['summary']).parent}/", file=sys.stderr)
    if summary.get("interrupted"):
        return 130
    return EXIT_OK if summary["converged"] else EXIT_FAILED


def execute(opt, as_json: bool) -> tuple[int, dict]:
    """Run teach, report it; a run that raised leaves a finished summary saying why."""
    from ._runfolder import finish_failed
    from ._teach import run_teach

    try:
        summary = run_teach(opt).to_dict()
    except BaseException as exc:
        finish_failed(opt.out, exc)
        raise
    return report(summary, as_json), summary


def run_goal(args) -> int:
    """``teach --target``: the goal folder from a real photo (no scene, no motion)."""
    from vservo.scenes import SceneError, load_robot, load_targets

    from ._goal import make_goal
    from ._pipeline import ServoConfig
    from ._runfolder import GOAL_OUTPUTS, prepare_run_folder
    from ._teach import default_features

    if args.scene is not None:
        raise UserError("--scene: not with --target (a goal from a photo needs no scene)")
    if not args.reference or not args.camera:
        raise UserError("--target: needs --reference PHOTO and --camera CAM")
    photo = read_image_arg(args.reference, "--reference")
    camera = load_camera_arg(args.camera, "--camera")
    check_input_file(args.target, "--target", text=True, what="TOML file")
    if args.robot is not None:
        check_input_file(args.robot, "--robot", text=True, what="TOML file")
    inputs = {"--reference": args.reference, "--camera": args.camera, "--target": args.target, "--robot": args.robot}
    out = check_output_dir(args.out, "--out", inputs)
    try:
        targets = load_targets(args.target)
        robot = load_robot(args.robot)  # None: the scene format's defaults
    except SceneError as exc:
        raise UserError(str(exc)) from None
    if robot.pan_joint:  # replay and live, which take the goal folder, drive (v, omega) only
        raise UserError(
            f"--robot {args.robot}: a goal folder is for replay and live, which drive a 2-DOF robot; "
            "got a robot with a pan joint",
            "--robot",
        )
    features = args.features or default_features(targets)
    cfg = ServoConfig.defaults_for(args.scheme, features, dt=args.dt, robot=robot)
    prepare_run_folder(out, args.force, GOAL_OUTPUTS)
    res = make_goal(photo, camera, targets, cfg, out, robot=robot)
    d = res.to_dict()
    if args.json:
        emit_json(d)
    else:
        print(
            f"teach: goal folder {res.goal_dir}/ ({res.n_features} {res.features}, target found by {res.goal_from})",
            file=sys.stderr,
        )
    return EXIT_OK


def run(args) -> int:
    if args.target:
        return run_goal(args)
    if args.camera:
        raise UserError("--camera: only with --target (a scene has its own camera)")
    opt = options_from_args(args, check_output_dir(args.out, "--out"))
    return execute(opt, args.json)[0]
