"""Peer benchmark: the time-optimal velocity profile against TOPP-RA, and its scaling in samples.

Peer cases (same path, same limits, alternating rounds): ``velocity_profile`` against
TOPP-RA (``toppra.algorithm.TOPPRA``) on the same path parameterized by arc length, the
friction ellipse as a linear constraint on (s'', s'^2) inscribed 64-gon (TOPP-RA handles
linear constraints only; the inscribed polygon is feasible and 0.12 % slower than the
ellipse), ``v_max`` and the wheel limit as bounds on s'^2, 1000 grid points. Printed with
each: the traversal times of both and of the independent phase-plane solver of the tests
(``tests/control/_reference.py``, converged grid), to show who is exact.

Scaling (no peer): the profile of a lemniscate through N samples (a C² spline through them)
for N = 1500, 1999, 2000, 2002, 10000: median time and peak traced memory (tracemalloc, a
separate run); and the turning points reported on dense paths (100,000 samples, exact and
rounded to 1e-11 m) next to the local maxima of |kappa| on the grid.
"""

from __future__ import annotations

import math
import sys
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _peers  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _lemniscate(n, decimals=None):
    import numpy as np

    t = np.linspace(0, 2 * np.pi, n, endpoint=False) + 0.1
    d = 1 + np.sin(t) ** 2
    P = np.column_stack([2 * np.cos(t) / d, 2 * np.sin(t) * np.cos(t) / d])
    return np.round(P, decimals) if decimals else P


def _toppra_case(path, at, ar, v_max, wheel, n_grid=1000, sides=64):
    """A callable running TOPP-RA on ``path`` and returning its traversal time."""
    import numpy as np
    import toppra
    import toppra.algorithm as algo
    from toppra.constraint import DiscretizationType, LinearConstraint

    uu = np.linspace(path.u_min, path.u_max, 20001)
    s_u = np.asarray(path.arc_length(uu), float)
    L = float(s_u[-1])
    ss = np.linspace(0.0, L, 200)
    tp = toppra.SplineInterpolator(ss, ss[:, None])  # q(s) = s: the path parameter is arc length

    def kappa_at(s):
        return np.abs(path.curvature(np.interp(s, s_u, uu)))

    th = (np.arange(sides) + 0.5) * 2 * np.pi / sides
    F = np.column_stack([np.cos(th), np.sin(th)])
    g = np.full(sides, math.cos(math.pi / sides))  # the inscribed polygon: feasible

    class Ellipse(LinearConstraint):
        def __init__(self):
            super().__init__()
            self.identical = True
            self.set_discretization_type(DiscretizationType.Interpolation)

        def compute_constraint_params(self, path_, gridpoints, *args, **kwargs):
            k = kappa_at(gridpoints)
            N = len(gridpoints)
            a = np.column_stack([np.full(N, 1.0 / at), np.zeros(N)])  # v = (s''/at, kappa s'^2/ar)
            b = np.column_stack([np.zeros(N), k / ar])
            c = np.zeros((N, 2))
            xmax = np.full(N, v_max**2 if np.isfinite(v_max) else 1e6)
            if wheel is not None:
                xmax = np.minimum(xmax, (wheel.v_limit(k)) ** 2)
            xbound = np.column_stack([np.zeros(N), xmax])
            return a, b, c, F, g, None, xbound

    grid = np.linspace(0.0, L, n_grid + 1)
    cons = [Ellipse()]

    def run():
        inst = algo.TOPPRA(cons, tp, gridpoints=grid, parametrizer="ParametrizeConstAccel")
        _, sd, _, _ = inst.compute_parameterization(0.0, 0.0, return_data=True)
        sd = np.maximum(np.asarray(sd, float), 0.0)
        v = sd[:-1] + sd[1:]
        return float(np.sum(2.0 * np.diff(grid) / np.where(v > 0, v, np.inf)))

    return run


def main(argv=None) -> int:
    args = _peers.parser(__doc__).parse_args(argv)
    tree = _peers.use_tree(args.tree)
    import numpy as np

    sys.path.insert(0, str(ROOT / "tests" / "control"))
    from _cases import CASES
    from _reference import reference_time

    from vservo.control import DiffDrive, SplinePath, turning_points, velocity_profile

    rows = []
    for name in ("spline8", "figure8", "clothoid", "long50m"):
        make, kw = CASES[name]
        path = make()
        kw = dict(kw)
        wheel = kw.pop("wheel", None)
        wheel_dd = DiffDrive(*wheel) if wheel is not None else None
        v_max = kw.get("v_max", np.inf)
        T_ref = reference_time(path, kw["at_max"], kw["ar_max"], v_max, wheel=wheel, n0=8000, levels=2)[0]
        peer = _toppra_case(path, kw["at_max"], kw["ar_max"], v_max, wheel_dd)
        out = {}

        def ours(path=path, kw=kw, wheel=wheel, out=out):
            out["ours"] = velocity_profile(path, wheel=wheel, **kw).traversal_time

        def toppra_run(peer=peer, out=out):
            out["peer"] = peer()

        t = _peers.alternate({"ours": ours, "peer": toppra_run}, args.rounds)
        rows.append(
            _peers.row(
                "profile",
                f"{name} ({path.length:.1f} m)",
                t["ours"],
                t["peer"],
                "TOPP-RA 64-gon, 1000 pts",
                f"T ours {out['ours']:.4f} s, TOPP-RA {out['peer']:.4f} s, reference {T_ref:.4f} s",
            )
        )
    _peers.emit(rows, args.json, tree)

    # scaling in the number of samples (no peer)
    print("\n# profile of a lemniscate through N samples: median time, peak traced memory")
    scaling = []
    for n in (1500, 1999, 2000, 2002, 10000):
        path = SplinePath(_lemniscate(n))
        ts = []
        for _ in range(max(3, args.rounds // 3)):
            p2 = SplinePath(_lemniscate(n))
            t0 = time.perf_counter()
            velocity_profile(p2, 1.0, 1.5, v_max=1.5)
            ts.append(time.perf_counter() - t0)
        tracemalloc.start()
        prof = velocity_profile(path, 1.0, 1.5, v_max=1.5)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        r = {"samples": n, "time_ms": float(np.median(ts) * 1e3), "peak_MB": peak / 1e6, "nodes": int(prof.u.size)}
        scaling.append(r)
        print(f"N {n:6d}: {r['time_ms']:8.1f} ms  {r['peak_MB']:7.1f} MB  ({r['nodes']} nodes)")
    print("\n# turning points reported on dense paths (local maxima of |kappa| on the grid)")
    tps = []
    for n, dec in ((100000, None), (100000, 11)):
        prof = velocity_profile(SplinePath(_lemniscate(n, dec)), 1.0, 1.5, v_max=1.5)
        n_max = len(turning_points(np.abs(prof.kappa))[1])
        r = {"samples": n, "rounded": dec, "turning_points": len(prof.turning_points_u), "local_maxima": n_max}
        tps.append(r)
        what = "exact" if dec is None else f"rounded to 1e-{dec} m"
        print(f"lemniscate {n} samples, {what}: {r['turning_points']} turning points ({n_max} local maxima)")
    if args.json:
        import json

        doc = json.loads(Path(args.json).read_text())
        doc.update({"scaling": scaling, "turning_points": tps})
        Path(args.json).write_text(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
