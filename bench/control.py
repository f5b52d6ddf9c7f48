"""Benchmark of the approach-phase controllers and velocity profiles.

Per-step time (median and max, microseconds) of each tracker on the built-in figure8 at
h in {5, 10, 20}, RMS / max / steady-state (t >= 15 s) tracking errors, and the planning time
(median of repeats) of each test profile. ``--json FILE`` writes the numbers.

    .venv/bin/python bench/control.py [--json out.json] [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "control"))

from _cases import CASES  # noqa: E402

from vservo.control import MPCTracker, PSOTracker, QPTracker, builtin_trajectory, track, velocity_profile  # noqa: E402

TARGETS = {"mpc_us_h10": 50.0, "pso_ms": 10.0, "profile_50m_ms": 50.0}


def bench_trackers(horizons, quick=False):
    traj, q0 = builtin_trajectory("figure8")
    rows = []
    makers = {
        "mpc (precomputed gains)": lambda h: MPCTracker(traj, horizon=h),
        "mpc (online solve)": lambda h: MPCTracker(traj, horizon=h, precompute=False),
        "qp (osqp)": lambda h: QPTracker(traj, horizon=h),
        "pso (2h vars)": lambda h: PSOTracker(traj, horizon=h, seed=0),
        "pso (constant u)": lambda h: PSOTracker(traj, horizon=h, constant_control=True, seed=0),
        "pso (nonlinear, const u)": lambda h: PSOTracker(
            traj, horizon=h, constant_control=True, nonlinear=True, iterations=20, seed=0
        ),
    }
    for h in horizons:
        for name, make in makers.items():
            if quick and "nonlinear" in name and h > 5:
                continue
            t0 = time.perf_counter()
            ctl = make(h)
            setup = time.perf_counter() - t0
            res = track(traj, ctl, q0)
            rows.append(
                {
                    "controller": name,
                    "horizon": h,
                    "setup_ms": setup * 1e3,
                    "step_us_median": res.step_time_us_median,
                    "step_us_max": float(res.step_time_s.max() * 1e6),
                    "rms_position_error_m": res.rms_position_error_m,
                    "max_position_error_m": res.max_position_error_m,
                    "steady_max_position_error_m": res.max_position_error_after(15.0),
                    "rms_heading_error_rad": res.rms_heading_error_rad,
                    "Ts_s": traj.Ts,
                }
            )
    return rows


def bench_profiles(repeats=7):
    rows = []
    for name, (make, kw) in CASES.items():
        path = make()
        velocity_profile(path, **kw)  # warm caches (arc-length table), not counted
        times = []
        for _ in range(repeats):
            path = make()
            t0 = time.perf_counter()
            prof = velocity_profile(path, **kw)
            times.append(time.perf_counter() - t0)
        rows.append(
            {
                "path": name,
                "length_m": float(prof.s[-1]),
                "turning_points": len(prof.turning_points_u),
                "grid_nodes": int(prof.u.size),
                "plan_ms_median": float(np.median(times) * 1e3),
                "traversal_time_s": prof.traversal_time,
                "max_ellipse_ratio": prof.max_ellipse_ratio,
            }
        )
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write results to this JSON file")
    ap.add_argument("--quick", action="store_true", help="skip the slow nonlinear PSO at h > 5")
    args = ap.parse_args(argv)
    tr = bench_trackers([5, 10, 20], quick=args.quick)
    pr = bench_profiles()
    print(f"{'controller':28s} {'h':>3s} {'median us':>10s} {'max us':>9s} {'rms mm':>8s} {'max mm':>8s} {'ss mm':>8s}")
    for r in tr:
        print(
            f"{r['controller']:28s} {r['horizon']:3d} {r['step_us_median']:10.1f} {r['step_us_max']:9.0f} "
            f"{r['rms_position_error_m'] * 1e3:8.3f} {r['max_position_error_m'] * 1e3:8.2f} {r['steady_max_position_error_m'] * 1e3:8.4f}"
        )
    print()
    print(f"{'profile':10s} {'length m':>9s} {'TPs':>4s} {'nodes':>6s} {'plan ms':>8s} {'T s':>8s} {'ellipse':>9s}")
    for r in pr:
        print(
            f"{r['path']:10s} {r['length_m']:9.2f} {r['turning_points']:4d} {r['grid_nodes']:6d} {r['plan_ms_median']:8.2f} "
            f"{r['traversal_time_s']:8.3f} {r['max_ellipse_ratio']:9.6f}"
        )
    mpc10 = next(r for r in tr if r["controller"].startswith("mpc (pre") and r["horizon"] == 10)
    pso10 = next(r for r in tr if r["controller"] == "pso (2h vars)" and r["horizon"] == 10)
    p50 = next(r for r in pr if r["path"] == "long50m")
    checks = {
        "mpc_us_h10": (mpc10["step_us_median"], TARGETS["mpc_us_h10"]),
        "pso_ms": (pso10["step_us_median"] / 1e3, TARGETS["pso_ms"]),
        "profile_50m_ms": (p50["plan_ms_median"], TARGETS["profile_50m_ms"]),
    }
    print()
    for k, (val, target) in checks.items():
        print(f"target {k:16s} {val:8.2f} <= {target:g}: {'ok' if val <= target else 'MISSED'}")
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {
                    "trackers": tr,
                    "profiles": pr,
                    "targets": {k: {"value": v, "target": t, "ok": v <= t} for k, (v, t) in checks.items()},
                },
                indent=2,
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
