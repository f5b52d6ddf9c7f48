"""``vservo teach``: teach by showing in a rendered scene — approach, hand off, servo."""

from __future__ import annotations

import sys
from pathlib import Path

from ._cliutil import EXIT_FAILED, EXIT_OK, UserError, add_json_flag, emit_json, parse_pose

HELP = (
    "teach by showing: approach with MPC, then servo on image features, in a rendered scene; "
    "or, with --target, make a goal folder from a real photo"
)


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
        help="with --target: the robot and camera mount (a [robot] table as in scene files; default: "
        "the scene format's defaults, a level camera 0.3 m up, 0.1 m ahead of the axle)",
    )
    p.add_argument("--start", help="start pose x,y,phi_deg (default: the scene's start)")
    p.add_argument("--scheme", default="ibvs", choices=["ibvs", "pbvs", "hybrid"], help="servo scheme (default ibvs)")
    p.add_argument(
        "--features",
        choices=list(KINDS),
        help="features to servo on (default: the scene's first kind: dots, tags, lines, regions, keypoints)",
    )
    p.add_argument("--out", required=True, help="run folder to write")
    p.add_argument("--save-frames", action="store_true", help="save servo-phase frames as lossless PNGs in frames/")
    p.add_argument("--no-video", action="store_true", help="do not write video.mp4")
    p.add_argument("--bag", action="store_true", help="also write the run as an MCAP ROS 2 bag (run.mcap)")
    p.add_argument("--standoff", type=float, default=0.3, help="pre-goal distance behind the goal [m] (default 0.3)")
    p.add_argument("--dt", type=float, default=0.05, help="control period [s] (default 0.05)")
    p.add_argument(
        "--odometry-noise", type=float, default=0.01, help="relative std of odometry increments (default 0.01)"
    )
    p.add_argument("--max-steps", type=int, default=600, help="servo-phase step limit (default 600)")
    p.add_argument("--seed", type=int, default=0, help="random seed (odometry noise); recorded in the outputs")
    add_json_flag(p)


def options_from_args(args, out: Path):

    from vservo.scenes import load_scene

    from ._teach import TeachOptions

    scene = load_scene(args.scene or "default")
    start = parse_pose(args.start, "--start") if args.start else None
    if start is not None:
        scene.check_pose(start, "--start")
    ref = None
    if args.reference:
        from vservo.vision import InputError, read_image

        try:
            ref = read_image(args.reference, "--reference")  # the one image reader
        except InputError as exc:
            raise UserError(str(exc)) from None
    for name, val, lo in (("--dt", args.dt, 1e-3), ("--standoff", args.standoff, 0.0)):
        if not val >= lo:
            raise UserError(f"{name}: expected a number >= {lo}, got {val}")
    if not 0 <= args.odometry_noise < 1:
        raise UserError(f"--odometry-noise: expected a value in [0, 1), got {args.odometry_noise}")
    if args.max_steps < 1:
        raise UserError(f"--max-steps: expected >= 1, got {args.max_steps}")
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
        bag=args.bag,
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


def run_goal(args) -> int:
    """``teach --target``: the goal folder from a real photo (no scene, no motion)."""
    from vservo.scenes import SceneError, load_robot, load_targets
    from vservo.vision import InputError, load_camera, read_image

    from ._goal import make_goal
    from ._pipeline import ServoConfig
    from ._teach import default_features

    if args.scene is not None:
        raise UserError("--scene: not with --target (a goal from a photo needs no scene)")
    if not args.reference or not args.camera:
        raise UserError("--target: needs --reference PHOTO and --camera CAM")
    try:
        targets = load_targets(args.target)
        camera = load_camera(args.camera)
        photo = read_image(args.reference, "--reference")
        robot = load_robot(args.robot)  # None: the scene format's defaults
    except (SceneError, InputError) as exc:
        raise UserError(str(exc)) from None
    features = args.features or default_features(targets)
    cfg = ServoConfig.defaults_for(args.scheme, features, dt=args.dt, robot=robot)
    res = make_goal(photo, camera, targets, cfg, Path(args.out), robot=robot)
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
    from ._teach import run_teach

    if args.target:
        return run_goal(args)
    for name in ("camera", "robot"):
        if getattr(args, name):
            raise UserError(f"--{name}: only with --target (a scene has its own camera and robot)")
    opt = options_from_args(args, Path(args.out))
    return report(run_teach(opt).to_dict(), args.json)
