"""Localization from dots alone: pose of a known dot pattern from unlabelled blobs, ms per frame.

A planar dot pattern of K points (K = 6 and 12; 12 blobs detected for K = 12, 6 blobs + 6
clutter blobs for ``6+clutter``) seen from 1.0-2.0 m at up to 35° off-axis; the blobs are
the projections with 0.1 px noise, shuffled. ``vision.localize_points`` without a prior pose
(the worst case: the reference image, or after a long blind stretch) and with the odometry
prior (the approach). Reports median ms per frame and the fraction of frames whose pose is
with every blob assigned to its dot and the position within 1 % of the range. The permutation search it replaces took 270-340 ms per frame
with 6 blobs and was not run with 12 (11,880 PnPs).
"""

from __future__ import annotations

import math
import statistics
import time

from _common import parser, report


def pattern(K: int):
    import numpy as np

    rng = np.random.default_rng(K)
    cols = 3 if K == 6 else 4
    g = np.array([(i % cols, i // cols) for i in range(K)], float) * 0.08
    g += rng.uniform(-0.01, 0.01, g.shape)  # irregular: no symmetric ambiguity
    return np.column_stack([g - g.mean(axis=0), np.zeros(K)])


def views(n: int, seed: int = 0):
    import numpy as np

    from vservo.vision import make_T, rot_x, rot_y

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        d = rng.uniform(1.0, 2.0)
        R = rot_y(math.radians(rng.uniform(-35, 35))) @ rot_x(math.radians(rng.uniform(-15, 15)) + math.pi)
        out.append(make_T(R, [rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), d]))
    return out


def permutation_peer(P, uv, cam):
    """The search localize_points replaced (vservo before issue 10): every ordered choice of K of
    the N blobs, one IPPE PnP each, the least reprojection error wins."""
    from itertools import permutations

    from vservo.vision import solve_pnp

    best = None
    for combo in permutations(range(len(uv)), len(P)):
        try:
            res = solve_pnp(P, uv[list(combo)], cam, "ippe")
        except Exception:
            continue
        sols = [s for s in res.solutions if s.cTt[2, 3] > 0]
        if sols and (best is None or sols[0].reproj_px < best.reproj_px):
            best = sols[0]
    return best if best is not None and best.reproj_px < 1.0 else None


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--peer", action="store_true", help="also time the permutation search (6 blobs only)")
    args = p.parse_args()
    import numpy as np

    from vservo.vision import Camera, localize_points, make_T, rot_z

    cam = Camera(600.0, 600.0, 319.5, 239.5, 640, 480)
    n = args.repeat or 60
    rows = []
    for name, K, clutter in (("6 blobs", 6, 0), ("6 dots + 6 clutter", 6, 6), ("12 blobs", 12, 0)):
        P = pattern(K)
        rng = np.random.default_rng(1)
        for prior_name in ("none", "odometry"):
            times, ok = [], 0
            for cTt in views(n):
                uv, _ = cam.project(P @ cTt[:3, :3].T + cTt[:3, 3])
                uv = uv + rng.normal(0, 0.1, uv.shape)
                if clutter:
                    uv = np.vstack([uv, rng.uniform([40, 40], [600, 440], (clutter, 2))])
                perm = rng.permutation(len(uv))
                uv = uv[perm]
                truth = np.argsort(perm)[:K]  # detection index of each pattern point
                prior = None
                if prior_name == "odometry":
                    prior = make_T(rot_z(math.radians(1.5)) @ cTt[:3, :3], cTt[:3, 3] + [0.02, -0.01, 0.03])
                t0 = time.perf_counter()
                sol, assign = localize_points(P, uv, cam, prior)
                times.append(time.perf_counter() - t0)
                if sol is not None:
                    dT = np.linalg.inv(cTt) @ sol.cTt
                    ok += bool(np.array_equal(assign, truth)) and np.linalg.norm(dT[:3, 3]) < 0.01 * cTt[2, 3]
            rows.append(
                {
                    "case": name,
                    "prior": prior_name,
                    "ms": statistics.median(times) * 1e3,
                    "ms_max": max(times) * 1e3,
                    "correct": ok / n,
                }
            )
    if args.peer:
        P = pattern(6)
        rng = np.random.default_rng(1)
        times = []
        for cTt in views(min(n, 10)):
            uv, _ = cam.project(P @ cTt[:3, :3].T + cTt[:3, 3])
            uv = (uv + rng.normal(0, 0.1, uv.shape))[rng.permutation(6)]
            t0 = time.perf_counter()
            permutation_peer(P, uv, cam)
            times.append(time.perf_counter() - t0)
        rows.append(
            {
                "case": "6 blobs",
                "prior": "permutations (before)",
                "ms": statistics.median(times) * 1e3,
                "ms_max": max(times) * 1e3,
                "correct": None,
            }
        )
    report(
        "localization from dots alone (vision.localize_points), per frame",
        rows,
        [("case", "case"), ("prior", "prior"), ("ms", "median ms"), ("ms_max", "max ms"), ("correct", "correct")],
        args.json,
        {"target_ms_12_blobs": 5.0},
    )


if __name__ == "__main__":
    main()
