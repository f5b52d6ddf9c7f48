"""``vservo demo``: ``teach`` on the built-in default scene from its default start, into a new run folder."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ._cliutil import add_force_flag, add_json_flag, check_output_dir

HELP = "teach on the default scene from its default start, into a new run folder (runs/demo-<time>)"


def add_arguments(p) -> None:
    p.add_argument("--out", help="run folder (default: a new runs/demo-<date>-<time>)")
    add_force_flag(p)
    p.add_argument("--scheme", default="ibvs", choices=["ibvs", "pbvs", "hybrid"], help="servo scheme (default ibvs)")
    p.add_argument(
        "--features", choices=["dots", "tags", "lines", "regions", "keypoints"], help="features (default: dots)"
    )
    add_json_flag(p)


def run(args) -> int:
    from ._runfolder import fresh_folder
    from .cmd_teach import execute, options_from_args

    if args.out is None:  # a new folder, numbered if that second's name is taken
        out = check_output_dir(fresh_folder(f"runs/demo-{time.strftime('%Y%m%d-%H%M%S')}"))
    else:
        out = check_output_dir(args.out)
    ns = _Args(
        scene="default",
        reference=None,
        start=None,
        scheme=args.scheme,
        features=args.features,
        save_frames=False,
        no_video=False,
        standoff=0.3,
        dt=0.05,
        odometry_noise=0.01,
        max_steps=600,
        seed=0,
        json=args.json,
        force=args.force,
    )
    opt = options_from_args(ns, out)
    code, summary = execute(opt, args.json)
    if not args.json:
        outs = summary["outputs"]
        print(
            "look at: "
            + ", ".join(Path(outs[k]).name for k in ("video", "plot_path", "plot_error", "plot_features") if k in outs),
            file=sys.stderr,
        )
    return code


class _Args:
    def __init__(self, **kw):
        self.__dict__.update(kw)
