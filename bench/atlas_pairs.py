"""Where two rendered atlas rows end, run by run: the final poses of same-input runs, re-run.

Rows that share their spec's seed and start box (``data/sweeps/atlas-teach-*.toml``) draw the same
start, image noise and focal error for run *i*. Their ``results.csv`` keeps each run's distance to
the goal and its heading error, not where it stands, so equal distances do not say the two runs
stand at one point. This script re-runs run *i* of both rows (``run_sweep_batch``, the rows'
own code path) and prints each final robot pose in the goal's frame: forward along the goal
heading, left of the goal's line, heading error; beside it the distance to the goal of the
re-run and of the published row (``docs/atlas/teach-<row>-results.csv.gz``): a run is chaotic
and another CPU's SIMD changes its last bits, so a row computed elsewhere ends a little
differently here. Used in docs/atlas.md for the rows whose failures stand near the same-input
IBVS runs' stops.

    .venv/bin/python bench/atlas_pairs.py hybrid-keypoints ibvs-keypoints 4 16
    .venv/bin/python bench/atlas_pairs.py pbvs-tags ibvs-tags 1 5 --json pairs.json

A rendered run takes 6-110 s (a time-out runs to the servo phase's step limit).
"""

from __future__ import annotations

import argparse
import csv
import gzip
import math
import os
from pathlib import Path

from _common import report

ROOT = Path(__file__).resolve().parent.parent
SPECS = ROOT / "data" / "sweeps"
PUBLISHED = ROOT / "docs" / "atlas"


def published_distance_mm(row_name: str, index: int) -> float:
    """Run ``index``'s final distance to the goal [mm] in the published rows (NaN: not published)."""
    path = PUBLISHED / f"teach-{row_name}-results.csv.gz"
    if not path.is_file():
        return math.nan
    with gzip.open(path, "rt", newline="") as f:
        for r in csv.DictReader(f):
            if int(r["run"]) == index:
                return 1e3 * float(r["final_position_error_m"])
    return math.nan


def goal_frame(pose, goal) -> tuple[float, float, float]:
    """``pose`` (x, y, phi) in the frame of ``goal`` (x, y, phi): (forward m, left m, heading rad)."""
    dx, dy = pose[0] - goal[0], pose[1] - goal[1]
    c, s = math.cos(goal[2]), math.sin(goal[2])
    dphi = math.atan2(math.sin(pose[2] - goal[2]), math.cos(pose[2] - goal[2]))
    return c * dx + s * dy, -s * dx + c * dy, dphi


def final_pose_run(row_name: str, index: int) -> tuple[dict, tuple, tuple]:
    """Re-run run ``index`` of atlas row ``row_name``: (its sweep row, final pose, goal pose).

    The sweep's teach task returns only its columns; the final pose is read from the teach
    result that ``run_teach`` returns, by wrapping it for this one call.
    """
    from vservo.servo.app import _teach, load_sweep_spec, run_sweep_batch

    seen: list = []
    run_teach = _teach.run_teach

    def observed(opt):
        result = run_teach(opt)
        seen.append(result)
        return result

    _teach.run_teach = observed
    try:
        [row] = run_sweep_batch(load_sweep_spec(SPECS / f"atlas-teach-{row_name}.toml"), [index])
    finally:
        _teach.run_teach = run_teach
    return row, tuple(seen[-1].final_pose), tuple(seen[-1].goal)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("row_a", help="atlas row, e.g. hybrid-keypoints (data/sweeps/atlas-teach-ROW.toml)")
    ap.add_argument("row_b", help="the row it is compared with, e.g. ibvs-keypoints")
    ap.add_argument("runs", nargs="+", type=int, help="run indices")
    ap.add_argument("--json", metavar="FILE", help="also write the table as JSON ('-' for stdout)")
    a = ap.parse_args(argv)
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    for name in (a.row_a, a.row_b):
        if not (SPECS / f"atlas-teach-{name}.toml").is_file():
            ap.error(f"row {name!r}: expected data/sweeps/atlas-teach-{name}.toml, which does not exist")
    rows = []
    for i in a.runs:
        out = {"run": i}
        poses = []
        for tag, name in (("a", a.row_a), ("b", a.row_b)):
            row, pose, goal = final_pose_run(name, i)
            fwd, left, dphi = goal_frame(pose, goal)
            poses.append(pose)
            out |= {f"{tag}_converged": bool(row["converged"]), f"{tag}_fwd_mm": 1e3 * fwd,
                    f"{tag}_left_mm": 1e3 * left, f"{tag}_heading_deg": math.degrees(dphi),
                    f"{tag}_goal_mm": 1e3 * float(row["final_position_error_m"]),
                    f"{tag}_published_mm": published_distance_mm(name, i)}  # fmt: skip
        out["apart_mm"] = 1e3 * math.hypot(poses[0][0] - poses[1][0], poses[0][1] - poses[1][1])
        rows.append(out)
        print(f"run {i}: {out}", flush=True)
    cols = [("run", "run")]
    for tag, name in (("a", a.row_a), ("b", a.row_b)):
        cols += [(f"{tag}_converged", f"{name} converged"), (f"{tag}_fwd_mm", "forward mm"),
                 (f"{tag}_left_mm", "left mm"), (f"{tag}_heading_deg", "heading deg"),
                 (f"{tag}_goal_mm", "to goal mm"), (f"{tag}_published_mm", "published mm")]  # fmt: skip
    cols.append(("apart_mm", "apart mm"))
    report(f"final poses in the goal frame: {a.row_a} vs {a.row_b}", rows, cols, a.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
