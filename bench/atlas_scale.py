"""Sweep throughput: runs/s of sim and rendered-teach sweeps with 1 and 2 dask workers.

Times the sweep's own task (``run_sweep_batch``: what a worker runs, batches of the sweep's size) on a
local dask cluster, after a warm-up batch per worker (imports, first render), so that cluster
start-up is not counted. Rounds alternate 1 and 2 workers (the machine is shared: the ratio of
the medians is the figure); the load average is printed with each round.

    .venv/bin/python bench/atlas_scale.py [--sim-runs 400] [--teach-runs 6] [--rounds 3]
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

from _common import parser, report

ROOT = Path(__file__).resolve().parent.parent


def _rate(spec_path: Path, workers: int, runs: int, batch: int) -> float:
    import dask
    from distributed import Client, LocalCluster, wait

    from vservo.servo.app import SWEEP_WORKER_CONFIG, load_sweep_spec, run_sweep_batch

    dask.config.set(SWEEP_WORKER_CONFIG)  # the sweep's own worker settings (spawn, no profiler)
    spec = load_sweep_spec(spec_path)
    with (
        LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        [sf] = client.scatter([spec], broadcast=True)
        # warm-up: one batch on every worker (imports, base config, first render)
        warm = [
            client.submit(run_sweep_batch, sf, [10_000 + k], pure=False, workers=[w])
            for k, w in enumerate(client.nthreads())
        ]
        wait(warm)
        idx = list(range(runs))
        t0 = time.perf_counter()
        futs = [client.submit(run_sweep_batch, sf, idx[k : k + batch], pure=False) for k in range(0, runs, batch)]
        wait(futs)
        dt = time.perf_counter() - t0
        assert sum(len(f.result()) for f in futs) == runs
    return runs / dt


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--sim-runs", type=int, default=400)
    p.add_argument("--teach-runs", type=int, default=6)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--sim-spec", default=str(ROOT / "data/sweeps/atlas-camera-ibvs-current.toml"))
    p.add_argument("--teach-spec", default=str(ROOT / "data/sweeps/atlas-teach-ibvs-dots.toml"))
    args = p.parse_args()
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    rows = []
    cases = [("sim (free camera, 4 points, IBVS)", args.sim_spec, args.sim_runs, 10)] if args.sim_runs else []
    if args.teach_runs:
        cases.append(("rendered teach (default scene, IBVS dots)", args.teach_spec, args.teach_runs, 1))
    for name, spec, runs, batch in cases:
        rates: dict[int, list[float]] = {1: [], 2: []}
        loads = []
        for _ in range(args.rounds):
            for w in (1, 2):
                loads.append(os.getloadavg()[0])
                rates[w].append(_rate(Path(spec), w, runs, batch))
                print(f"{name}: {w} worker(s) {rates[w][-1]:.2f} runs/s (load {loads[-1]:.1f})", flush=True)
        m1, m2 = statistics.median(rates[1]), statistics.median(rates[2])
        rows.append(
            {
                "case": name,
                "runs": runs,
                "runs_per_s_1": m1,
                "runs_per_s_2": m2,
                "speedup": m2 / m1,
                "runs_per_min_2": 60 * m2,
                "load_min": min(loads),
                "load_max": max(loads),
            }
        )
    report(
        "sweep throughput, median of alternating rounds (2 shared cores)",
        rows,
        [
            ("case", "case"),
            ("runs", "runs"),
            ("runs_per_s_1", "runs/s 1 worker"),
            ("runs_per_s_2", "runs/s 2 workers"),
            ("speedup", "speed-up"),
            ("runs_per_min_2", "runs/min 2 workers"),
            ("load_min", "load min"),
            ("load_max", "load max"),
        ],
        args.json,
    )


if __name__ == "__main__":
    main()
