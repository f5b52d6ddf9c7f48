"""The teach scenario matrix (scheme x features x scene x 3 starts): convergence and final errors.

Runs every row of servo/app/_scenarios.py and prints a table (the README's table comes from
it); ``--json FILE`` writes the rows. ``--jobs 2`` runs two scenarios at once (spawned
processes: one GL context each).

``--seeds N`` runs every start with the odometry-noise seeds 0..N-1 and adds a table per row and
start: runs converged, median and worst final position error. One run of a start is one draw:
the approach is chaotic (a change of 1e-7 m in the first pose estimate grows ~20x per step
through the pose-from-tags at range, and the handoff's true lateral offset - which a unicycle's
servo law cannot remove - is set by where it lands), so a before/after comparison of the matrix
is a comparison of these per-start distributions, not of seed 0 alone.
"""

from __future__ import annotations

import math
import multiprocessing as mp

from _common import parser, report


def run_one(args):
    name, scene_name, scheme, features, start, k, seed = args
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
        seed=seed,
    )
    s = run_teach(opt).to_dict()
    return {
        "row": name,
        "k": k,
        "seed": seed,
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
    p.add_argument("--starts", help="comma-separated start indices (default: all three)")
    p.add_argument("--seeds", type=int, default=1, help="odometry-noise seeds 0..N-1 per start (default 1)")
    args = p.parse_args()
    from vservo.servo.app import MATRIX, row_starts

    rows = [r for r in MATRIX if not args.rows or r[0] in args.rows.split(",")]
    ks = None if not args.starts else {int(k) for k in args.starts.split(",")}
    jobs = [
        (n, sc, sch, f, st, k, seed)
        for (n, sc, sch, f) in rows
        for k, st in enumerate(row_starts(n, sc))
        if ks is None or k in ks
        for seed in range(args.seeds)
    ]
    if args.jobs > 1:
        with mp.get_context("spawn").Pool(args.jobs) as pool:
            results = pool.map(run_one, jobs)
    else:
        results = [run_one(j) for j in jobs]
    report(
        f"teach scenario matrix (640x480, dt 0.05 s, odometry noise 1 %, seeds 0..{args.seeds - 1})",
        results,
        [
            ("row", "row"),
            ("start", "start"),
            ("seed", "seed"),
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
        extra={"per_start": per_start(results)} if args.seeds > 1 else None,
    )
    if args.seeds > 1:
        report(
            "per row and start over the seeds",
            per_start(results),
            [
                ("row", "row"),
                ("start", "start"),
                ("converged", "converged"),
                ("position_mm_median", "pos mm median"),
                ("position_mm_max", "pos mm max"),
                ("failed_seeds", "failed seeds"),
            ],
            None,
        )


def per_start(results: list[dict]) -> list[dict]:
    """Per (row, start): runs converged of runs, median and worst final position error [mm]."""
    import statistics

    out = []
    for key in dict.fromkeys((r["row"], r["start"]) for r in results):
        rs = [r for r in results if (r["row"], r["start"]) == key]
        pos = [r["position_mm"] for r in rs]
        out.append(
            {
                "row": key[0],
                "start": key[1],
                "converged": f"{sum(r['converged'] for r in rs)}/{len(rs)}",
                "position_mm_median": statistics.median(pos),
                "position_mm_max": max(pos),
                "failed_seeds": " ".join(str(r["seed"]) for r in rs if not r["converged"]) or "-",
            }
        )
    return out


if __name__ == "__main__":
    main()
