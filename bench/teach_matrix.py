"""The teach scenario matrix (scheme x features x scene x 3 starts): convergence and final errors.

Runs every row of servo/app/_scenarios.py and prints a table (the README's table comes from
it); ``--json FILE`` writes the rows. ``--jobs 2`` runs two scenarios at once (spawned
processes: one GL context each).
"""

from __future__ import annotations

import math
import multiprocessing as mp

from _common import parser, report


def run_one(args):
    name, scene_name, scheme, features, start, k = args
    from vservo.scenes import load_scene
    from vservo.servo.app import TeachOptions, row_robot, run_teach

    scene = load_scene(scene_name)
    opt = TeachOptions(
        scene=scene,
        robot=row_robot(name, scene),
        start=(start[0], start[1], math.radians(start[2])),
        scheme=scheme,
        features=features,
        video=False,
        plots=False,
        progress=False,
    )
    s = run_teach(opt).to_dict()
    return {
        "row": name,
        "scene": scene_name,
        "start": f"{start[0]},{start[1]},{start[2]:.0f}",
        "converged": s["converged"],
        "steps": s["steps"],
        "position_mm": s["final_position_error_m"] * 1e3,
        "heading_deg": s["final_heading_error_deg"],
        "feature_px": s["final_feature_error_px"],
        "stop_rule": s["stop_rule"],
        "reason": s["reason"],
        "wall_s": s["wall_time_s"],
        "min_border_px": s["min_border_px"],
        "max_pan_deg": math.degrees(s["pan"]["max_abs_rad"]) if "pan" in s else math.nan,
    }


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--rows", help="comma-separated row names (default: all)")
    args = p.parse_args()
    from vservo.servo.app import MATRIX, row_starts

    rows = [r for r in MATRIX if not args.rows or r[0] in args.rows.split(",")]
    jobs = [(n, sc, sch, f, st, k) for (n, sc, sch, f) in rows for k, st in enumerate(row_starts(n, sc))]
    if args.jobs > 1:
        with mp.get_context("spawn").Pool(args.jobs) as pool:
            results = pool.map(run_one, jobs)
    else:
        results = [run_one(j) for j in jobs]
    report(
        "teach scenario matrix (640x480, dt 0.05 s, odometry noise 1 %, seed 0)",
        results,
        [
            ("row", "row"),
            ("start", "start"),
            ("converged", "conv"),
            ("steps", "steps"),
            ("position_mm", "pos mm"),
            ("heading_deg", "head deg"),
            ("feature_px", "feat px"),
            ("wall_s", "wall s"),
            ("min_border_px", "border px"),
            ("max_pan_deg", "max pan deg"),
            ("stop_rule", "stop rule"),
        ],
        args.json,
    )


if __name__ == "__main__":
    main()
