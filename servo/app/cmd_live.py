"""``vservo live``: the run loop on a real camera, commands to stdout or UDP."""

from __future__ import annotations

import sys
from pathlib import Path

from ._cliutil import EXIT_FAILED, EXIT_OK, UserError, add_json_flag, check_output_dir, emit_json, integer, number

HELP = "drive to a goal on a real camera: approach when far, servo when near; one JSON command per frame"


def add_arguments(p) -> None:
    p.add_argument("--goal", required=True, metavar="GOAL_DIR", help="goal folder written by 'vservo teach --target'")
    p.add_argument(
        "--source",
        required=True,
        metavar="DEVICE|URL|VIDEO",
        help="camera: device index (0), RTSP/HTTP URL, GStreamer pipeline (with '!'), or a video file "
        "(played at its own frame rate)",
    )
    p.add_argument(
        "--sink",
        default="stdout",
        metavar="stdout|udp://HOST:PORT",
        help='where the commands go: JSON lines {"t", "v", "omega", "status", "phase"} (default stdout)',
    )
    p.add_argument(
        "--timeout",
        type=number(0.0, lo_open=True, what="a number of seconds"),
        default=None,
        metavar="S",
        help="seconds without a frame before the zero command and the stop (default 0.5)",
    )
    p.add_argument("--record", metavar="DIR", help="write the run folder (log.csv, summary.json, config.toml)")
    p.add_argument(
        "--bag", action="store_true", help="with --record: also write the run as an MCAP ROS 2 bag (run.mcap)"
    )
    p.add_argument(
        "--standoff",
        type=number(0.0, what="a distance [m]"),
        default=0.3,
        help="pre-goal distance behind the goal [m] (default 0.3)",
    )
    p.add_argument("--max-steps", type=integer(1), default=None, help="servo-phase step limit (default: none)")
    add_json_flag(p)


def run(args) -> int:
    from vservo.vision import InputError

    from ._live import DEFAULT_TIMEOUT_S, LiveOptions, run_live

    if not Path(args.goal).is_dir():
        raise UserError(f"--goal {args.goal}: expected a goal folder (vservo teach --target), got no such folder")
    if args.record:
        check_output_dir(args.record, "--record", {"--goal": args.goal, "--source": args.source})
    timeout = DEFAULT_TIMEOUT_S if args.timeout is None else args.timeout
    if not timeout > 0:
        raise UserError(f"--timeout: expected a number of seconds > 0, got {args.timeout}")
    if not args.standoff >= 0:
        raise UserError(f"--standoff: expected a distance >= 0 m, got {args.standoff}")
    if args.max_steps is not None and args.max_steps < 1:
        raise UserError(f"--max-steps: expected >= 1, got {args.max_steps}")
    opt = LiveOptions(
        goal=Path(args.goal),
        source=args.source,
        sink=args.sink,
        timeout=timeout,
        record=Path(args.record) if args.record else None,
        bag=args.bag,
        standoff=args.standoff,
        max_steps=args.max_steps,
    )
    try:
        result = run_live(opt)
    except InputError as exc:
        raise UserError(str(exc)) from None
    d = result.to_dict()
    if args.sink != "stdout" and args.json:
        emit_json(d)
    elif args.sink != "stdout" or not args.json:
        state = f"converged ({d['stop_rule']})" if d["converged"] else f"stopped: {d['stop_rule']} ({d['reason']})"
        print(f"live: {state}; {d['frames']} frames, {d['frames_ok']} ok", file=sys.stderr)
    if result.interrupted:
        return 128 + int(result.signum or 2)
    return EXIT_OK if result.converged else EXIT_FAILED
