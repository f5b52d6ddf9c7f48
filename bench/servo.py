"""Benchmark: µs per control step (features + L̂ + law) for 4 points, free camera (6 DOF).

Rows (all in the same run, same inputs):

- ``fast/<L̂>``: ``servo.FastPointIBVS`` (preallocated, one matrix product for L, LAPACK
  Cholesky solve), for L̂ = current / mean / desired.
- ``api/current``: the general API, ``FeatureSet.from_points`` + ``IBVS`` (SVD pinv with rank
  check, stability margin, ServoStep).
- ``naive/current``: a textbook implementation (per-point rows in Python lists, ``np.vstack``,
  ``np.linalg.pinv``), the reference for the speed-up ratio.

Usage: ``python bench/servo.py [--repeat N] [--json [PATH]]``. Prints a table of medians on
stdout (on stderr with ``--json`` to stdout); target: fast/current median <= 20 µs.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

# this file is named servo.py: keep its folder off sys.path so ``import servo`` finds the package
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))

from vservo.servo import IBVS, FastPointIBVS, FeatureSet  # noqa: E402

TARGET_US = 20.0


def naive_step(xy, Z, xy_star, gain):
    rows = []
    e = []
    for (x, y), z, (xs, ys) in zip(xy, Z, xy_star):
        rows.append([-1 / z, 0, x / z, x * y, -(1 + x * x), y])
        rows.append([0, -1 / z, y / z, 1 + y * y, -x * y, -x])
        e += [x - xs, y - ys]
    L = np.vstack([np.array(r) for r in rows])
    return -gain * np.linalg.pinv(L) @ np.array(e)


def median_us(fn, repeat: int, batch: int = 50) -> tuple[float, float]:
    for _ in range(batch):  # warm-up
        fn()
    per = []
    for _ in range(repeat):
        t0 = time.perf_counter_ns()
        for _ in range(batch):
            fn()
        per.append((time.perf_counter_ns() - t0) / batch / 1e3)
    per = np.array(per)
    return float(np.median(per)), float(np.percentile(per, 90))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200, help="timed batches of 50 steps (default 200)")
    ap.add_argument(
        "--json",
        nargs="?",
        const="-",
        default=None,
        metavar="PATH",
        help="write JSON (to PATH, or stdout when no PATH is given)",
    )
    args = ap.parse_args(argv)

    rng = np.random.default_rng(0)
    xy_star = np.array([[-0.1333, -0.1333], [0.1333, -0.1333], [0.1333, 0.1333], [-0.1333, 0.1333]])
    Z_star = np.full(4, 0.75)
    xy = xy_star + rng.normal(0, 0.05, (4, 2))
    Z = Z_star + rng.uniform(0, 0.3, 4)
    gain = 0.5

    fasts = {}
    for L_from in ("current", "mean", "desired"):
        f = FastPointIBVS(4, gain, L_from)
        f.set_desired(xy_star, Z_star)
        fasts[L_from] = f
    law = IBVS(gain=gain, warn_margin=False)
    s_star = FeatureSet.from_points(xy_star, Z_star)

    def api():
        return law(FeatureSet.from_points(xy, Z), s_star).q_dot

    # same answer from all implementations
    v_ref = naive_step(xy, Z, xy_star, gain)
    np.testing.assert_allclose(fasts["current"](xy, Z, xy_star), v_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(api(), v_ref, rtol=1e-9, atol=1e-12)

    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        naive_med, naive_p90 = median_us(lambda: naive_step(xy, Z, xy_star, gain), args.repeat)
        for name, f in fasts.items():
            med, p90 = median_us(lambda f=f: f(xy, Z, xy_star), args.repeat)
            rows.append({"name": f"fast/{name}", "median_us": med, "p90_us": p90})
        med, p90 = median_us(api, args.repeat)
        rows.append({"name": "api/current", "median_us": med, "p90_us": p90})
    rows.append({"name": "naive/current", "median_us": naive_med, "p90_us": naive_p90})
    for r in rows:
        r["speedup_vs_naive"] = naive_med / r["median_us"]

    out_stream = sys.stderr if args.json == "-" else sys.stdout
    print(f"servo control step, 4 points, 6 DOF ({platform.python_version()}, numpy {np.__version__})", file=out_stream)
    print(f"{'implementation':<16}{'median µs':>11}{'p90 µs':>10}{'× naive':>10}", file=out_stream)
    for r in rows:
        print(
            f"{r['name']:<16}{r['median_us']:>11.2f}{r['p90_us']:>10.2f}{r['speedup_vs_naive']:>10.1f}", file=out_stream
        )
    fast_med = rows[0]["median_us"]
    print(
        f"target fast/current <= {TARGET_US:.0f} µs: {'met' if fast_med <= TARGET_US else 'NOT met'} ({fast_med:.2f} µs)",
        file=out_stream,
    )
    if args.json is not None:
        doc = {
            "benchmark": "servo_step_4points_6dof",
            "unit": "us",
            "target_us": TARGET_US,
            "target_met": fast_med <= TARGET_US,
            "rows": rows,
            "repeat": args.repeat,
            "batch": 50,
        }
        text = json.dumps(doc, indent=2)
        if args.json == "-":
            print(text)
        else:
            with open(args.json, "w") as fh:
                fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
