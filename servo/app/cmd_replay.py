"""``vservo replay``: the servo step on recorded frames (video, image folder, ROS bag), offline."""

from __future__ import annotations

import sys
from pathlib import Path

from ._cliutil import (
    EXIT_OK,
    add_force_flag,
    add_json_flag,
    check_input_file,
    check_output_dir,
    emit_json,
    integer,
    load_camera_arg,
    number,
    read_image_arg,
)

HELP = "replay recorded frames (video, image folder, ROS bag) through the servo step: features, error, command"


def add_arguments(p) -> None:
    p.add_argument(
        "input",
        metavar="INPUT",
        help="video file (mp4, avi, mkv, ...), folder of images (sorted by name), a single image, "
        "or ROS bag (ROS 1 .bag; ROS 2 folder with metadata.yaml, .mcap or .db3)",
    )
    p.add_argument("--reference", required=True, metavar="IMG", help="reference image (the view at the goal)")
    p.add_argument(
        "--camera",
        metavar="CAM",
        help="calibration file (OpenCV or ROS camera_info YAML); default: the bag's CameraInfo, "
        "else the [camera] table of --config",
    )
    p.add_argument(
        "--config",
        metavar="TOML",
        help="a teach run's config.toml (robot, mount, scheme, features, gains, feature model)",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output folder (log.csv, summary.json, video.mp4, plot); new or empty, unless --force",
    )
    add_force_flag(p)
    p.add_argument("--topic", help="image topic of the bag (default: the raw image topic with the most messages)")
    p.add_argument("--no-video", action="store_true", help="do not write the annotated video.mp4")
    p.add_argument("--no-plots", action="store_true", help="do not draw replay.png")
    p.add_argument("--bag", action="store_true", help="also write the replay as an MCAP ROS 2 bag (run.mcap)")
    p.add_argument(
        "--features",
        choices=["dots", "tags", "lines", "regions", "keypoints"],
        help="features to servo on, without --config (default dots)",
    )
    p.add_argument(
        "--scheme", choices=["ibvs", "pbvs", "hybrid"], help="servo scheme (default: the config's, else ibvs)"
    )
    p.add_argument(
        "--depth",
        type=number(0.0, lo_open=True, what="a depth [m]"),
        metavar="Z",
        help="constant feature depth [m] without --config (default 1.0)",
    )
    p.add_argument("--max-frames", type=integer(1), metavar="N", help="stop after N frames")
    add_json_flag(p)


def run(args) -> int:
    from ._replay import ReplayOptions, run_replay
    from ._runfolder import REPLAY_OUTPUTS, finish_failed, prepare_run_folder

    # the user's files, checked before anything is written; the run checks what they contain
    read_image_arg(args.reference, "--reference")
    if args.camera:
        load_camera_arg(args.camera, "--camera")
    if args.config:
        check_input_file(args.config, "--config", text=True, what="TOML file")
    inputs = {"INPUT": args.input, "--reference": args.reference, "--camera": args.camera, "--config": args.config}
    check_output_dir(args.out, "--out", inputs)
    prepare_run_folder(args.out, args.force, REPLAY_OUTPUTS)
    opt = ReplayOptions(
        input=Path(args.input),
        reference=Path(args.reference),
        out=Path(args.out),
        camera=Path(args.camera) if args.camera else None,
        config=Path(args.config) if args.config else None,
        topic=args.topic,
        features=args.features,
        scheme=args.scheme,
        depth=args.depth,
        video=not args.no_video,
        plots=not args.no_plots,
        progress=not args.json,
        max_frames=args.max_frames,
        bag=args.bag,
    )
    try:
        summary = run_replay(opt).to_dict()
    except BaseException as exc:
        finish_failed(args.out, exc)
        raise
    if args.json:
        emit_json(summary)
    else:
        print(
            f"replay: {summary['frames']} frames ({summary['frames_ok']} ok, {summary['frames_partial']} partial, "
            f"{summary['frames_lost']} lost, {summary['frames_stopped']} stopped, "
            f"{summary['frames_unreadable']} unreadable) at "
            f"{summary['fps']:.0f} frames/s",
            file=sys.stderr,
        )
        print(f"outputs in {Path(summary['outputs']['summary']).parent}/", file=sys.stderr)
    return 130 if summary.get("interrupted") else EXIT_OK
