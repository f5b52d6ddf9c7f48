"""``vservo sweep``: a Monte Carlo sweep on dask.distributed; ``DIR/results.csv`` one row per run.

Exit codes: 0 the sweep ran (whatever the runs' outcomes: they are its result), 2 bad input (the
spec, the folder, one another sweep is running in, an unreachable scheduler), 3 the cluster kept
losing a task (submitted 3 times more; the rows so far kept, ``summary.json`` at ``"failed"`` with
the ``error``), 130 / 143 interrupted by SIGINT / SIGTERM (the rows so far kept, the summary
written; run the same command again to resume). With ``--json`` standard output is one JSON object with ``runs``,
``runs_done``, ``converged``, ``success_rate``, ``success_rate_ci95``, ``failures``, ``workers``,
``wall_time_s``, ``runs_per_s``, ``outputs`` (CLI.md).
"""

from __future__ import annotations

import logging

from ._cliutil import EXIT_OK, UserError, add_json_flag, check_input_file, check_output_dir, emit_json, integer

EXIT_TERMINATED = 143

HELP = "Monte Carlo sweep of sim or teach runs on dask (local cluster or --scheduler); resumable"

log = logging.getLogger("vservo")

#: most local worker processes: each loads NumPy, OpenCV and a renderer (~200-400 MB)
MAX_WORKERS = 256
#: most runs in one sweep: the runs to do are listed up front (one int each) and results.csv
#: holds one row per run (~200 bytes): 10 million runs is 2 GB of results
MAX_RUNS = 10_000_000


def add_arguments(parser) -> None:
    parser.add_argument("spec", metavar="SPEC", help="sweep spec (TOML, see CLI.md)")
    parser.add_argument("--out", required=True, metavar="DIR", help="sweep folder (the same folder resumes)")
    g = parser.add_mutually_exclusive_group()
    g.add_argument(
        "--workers",
        type=integer(1, MAX_WORKERS, "each is a process of a few hundred MB"),
        default=None,
        metavar="N",
        help="local worker processes (default: cores)",
    )
    g.add_argument("--scheduler", default=None, metavar="ADDRESS", help="an existing dask scheduler, tcp://HOST:PORT")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    add_json_flag(parser)


class _Terminated(KeyboardInterrupt):
    """SIGTERM, turned into an interrupt so that the sweep writes its summary before exiting."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def run(args) -> int:
    import signal

    from ._sweep import run_sweep
    from ._sweep_spec import load_sweep_spec

    check_input_file(args.spec, "SPEC", text=True, what="TOML file")
    check_output_dir(args.out, "--out")  # the same folder resumes: its spec copy may be SPEC
    spec = load_sweep_spec(args.spec)  # ValueError naming the key -> exit 2
    if spec.runs > MAX_RUNS:
        raise UserError(f"SPEC {args.spec}: runs = {spec.runs} is above the limit {MAX_RUNS}", "runs")
    old = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        res = run_sweep(spec, args.out, workers=args.workers, scheduler=args.scheduler, progress=not args.no_progress)
    except _Terminated:
        log.info("vservo sweep: terminated (SIGTERM); the rows so far are kept, run again to resume")
        return EXIT_TERMINATED
    finally:
        signal.signal(signal.SIGTERM, old)
    s = res.to_dict()
    if args.json:
        emit_json(s)
    else:
        lo, hi = s.get("success_rate_ci95", [float("nan")] * 2)
        log.info(
            "%d/%d runs: %d converged of %d served (%.1f %%, 95 %% CI %.1f-%.1f %%), failures %s; %d workers, %.1f runs/s",
            s["runs_done"],
            s["runs"],
            s.get("converged", 0),
            s.get("runs_served", 0),
            100 * s.get("success_rate", float("nan")),
            100 * lo,
            100 * hi,
            s.get("failures", {}),
            s["workers"],
            s["runs_per_s"],
        )
    return EXIT_OK
