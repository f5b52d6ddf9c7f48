r"""Monte Carlo sweeps on dask.distributed: ``results.csv`` one row per run, resumable, deterministic.

:func:`run_sweep` runs the runs of a :class:`~._sweep_spec.SweepSpec` not yet in
``DIR/results.csv`` on a dask cluster: a local one of ``workers`` processes by default (spawned,
one thread each: one renderer per process, nothing rendered in the client), or an existing one
by its scheduler address (``dask scheduler`` + ``dask worker``, dask-jobqueue, Kubernetes). Tasks
are batches of runs (:func:`batch_size`), so the scheduler's ~1 ms per task stays small next to
the runs. Each finished batch's rows are appended and flushed at once, so a killed sweep loses
only the batches in flight; running the same spec into the same folder again skips the runs
already recorded. When all runs are in, ``results.csv`` is rewritten sorted by run (atomically)
and the report (``summary.json``, plots) is drawn from it.

Every column of a row except ``wall_time_s`` depends only on the spec and the run index.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import json
import logging
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from ._cliutil import to_jsonable
from ._runfolder import _cell
from ._sweep_spec import SweepSpec, draw_run
from ._sweep_tasks import COLUMNS, run_batch

__all__ = [
    "SWEEP_WORKER_CONFIG",
    "SweepResult",
    "run_sweep",
    "run_sweep_batch",
    "read_results",
    "batch_size",
    "results_columns",
]

log = logging.getLogger("vservo")

#: aim at ~16 tasks per worker (load balance at the end, a moving progress bar), ...
TASKS_PER_WORKER = 16
#: ... but at most this many runs per task: what a kill loses per worker (sim runs: ~0.1 s each)
MAX_BATCH = {"sim": 50, "teach": 1, "python": 50}


@dataclass(frozen=True)
class SweepResult:
    """What a sweep did; ``to_dict()`` is the ``vservo sweep --json`` object (CLI.md)."""

    summary: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dict(self.summary)


def results_columns(spec: SweepSpec) -> list[str]:
    """``run, seed``, the varied keys (their drawn values), the task's columns, ``wall_time_s``."""
    return ["run", "seed", *spec.varied, *COLUMNS[spec.task], "wall_time_s"]


def batch_size(spec: SweepSpec, todo: int, workers: int) -> int:
    """Runs per task: the spec's ``batch_size``, else ~``TASKS_PER_WORKER`` tasks per worker."""
    if spec.batch_size:
        return spec.batch_size
    return max(1, min(MAX_BATCH[spec.task], math.ceil(todo / max(1, workers * TASKS_PER_WORKER))))


def read_results(path) -> tuple[list[str], list[dict]]:
    """Header and rows (strings) of a ``results.csv``; a torn last line (killed mid-write) is dropped."""
    path = Path(path)
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    lines = text.splitlines()
    if not lines:
        return [], []
    reader = csv.reader(lines)
    header = next(reader)
    rows = [dict(zip(header, r)) for r in reader if len(r) == len(header)]
    return header, rows


def run_sweep_batch(spec: SweepSpec, indices) -> list[dict]:
    """The rows of runs ``indices`` of ``spec``, computed in this process (what a worker returns).

    For checking or re-running single rows (a failing run's index from ``results.csv``).
    """
    return run_batch(spec.payload(), [int(i) for i in indices])["rows"]


def _format(row: dict, columns: list[str]) -> list[str]:
    return [_cell(row.get(c)) for c in columns]


def _write_json(path: Path, obj) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(to_jsonable(obj), indent=2))
    tmp.replace(path)


#: the file a running sweep holds an exclusive ``flock`` on (with its pid inside, for the message)
LOCK_NAME = ".sweep.lock"


@contextlib.contextmanager
def folder_lock(out: Path):
    """Hold the sweep folder ``out`` for this process, or refuse with ``ValueError``.

    Two sweeps appending to one ``results.csv`` would each run the same missing runs and write
    them twice. The lock is ``flock`` on ``out/.sweep.lock``: the kernel drops it when its process
    ends, however it ends, so a killed sweep leaves nothing to clean before a resume. Where
    ``fcntl`` is missing (Windows) the folder is not locked.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on POSIX
        yield
        return
    with open(out / LOCK_NAME, "a+") as f:  # closing the descriptor releases the lock
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "?"
            raise ValueError(
                f"--out: {out} is in use by another running sweep (pid {holder}); "
                "wait for it to end (or stop it), then run again to resume, or use another folder"
            ) from None
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        yield


def _prepare(spec: SweepSpec, out: Path) -> tuple[list[str], set[int]]:
    """Check that DIR is new or holds this spec's sweep; returns the columns and the runs done."""
    columns = results_columns(spec)
    spec_copy = out / "spec.toml"
    results = out / "results.csv"
    if spec_copy.exists():
        if spec_copy.read_text() != spec.text:
            raise ValueError(
                f"--out: {out} holds the results of another spec ({spec_copy} differs from {spec.path}); "
                "use a new folder"
            )
    elif results.exists():
        raise ValueError(f"--out: {results} exists but no spec.toml beside it: not a sweep folder of vservo")
    else:
        spec_copy.write_text(spec.text)
    done: set[int] = set()
    if results.exists():
        header, rows = read_results(results)
        if header and header != columns:
            raise ValueError(f"--out: {results}: expected the columns {columns}, found {header}")
        done = {int(r["run"]) for r in rows}
        # rewrite without a torn last line, so that appended rows start on a line of their own
        with open(results, newline="") as f:
            text = f.read()
        if text and not text.endswith("\n"):
            with open(results, "w", newline="") as f:
                f.write(text[: text.rfind("\n") + 1])
    return columns, done


#: dask settings of the local cluster's workers (the nanny hands the client's config to them):
#: - spawned processes: a forked process hangs once its parent has a GL context (RENDERING.md);
#: - no statistical profiler: a worker samples its task thread's stack every 10 ms and keeps an
#:   hour of 1 s profile trees (``profile_history``); measured with tracemalloc over 2,800 sim
#:   runs in one worker, those trees were the top allocations and the worker's resident memory
#:   grew 5 kB a run (136 -> 161 MB over 5,000 runs per worker in the 10^4-run atlas). Workers of
#:   an existing cluster (``--scheduler``) take their own config: start them with
#:   ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False`` for the same effect;
#: - glibc's own malloc tuning, not dask's ``MALLOC_TRIM_THRESHOLD_=65536``: setting any trim
#:   threshold turns off glibc's sliding mmap threshold, so every frame-sized array (a 640x480
#:   image is 0.9 MB) is a fresh mmap, zero-filled, and munmapped when freed. Measured in two
#:   workers of this cluster side by side on one poster teach run (120 steps, run 1 of the
#:   keypoints atlas row): 20.9-21.8 s with that variable, 16.2-16.3 s without, the rows
#:   identical (docs/atlas.md); the workers' memory is watched in ``memory.csv`` as before.
#:   dask's one-thread BLAS settings are kept.
SWEEP_WORKER_CONFIG = {
    "distributed.worker.multiprocessing-method": "spawn",
    "distributed.worker.profile.enabled": False,
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
}


#: how often a batch whose task the cluster lost (cancelled, a lost connection: not the batch's
#: own doing) is submitted again before the sweep gives up; a SIGSTOP of the whole sweep for
#: 26 min cancelled one task on resume ("already forgotten") and ended that sweep (session 15)
MAX_RESUBMITS = 3


def _batch_failed(exc: BaseException, batch: list[int], resubmits: int) -> tuple[list[list[int]], list[int]]:
    """What to do when a batch's task raised instead of returning rows: ``(batches to submit
    again, suspects)``; raises when the cluster keeps losing the batch.

    - Its worker process died while it was on that worker, as often as the scheduler allows
      (``KilledWorker``). A batch of several runs is split into single runs, so the one that
      kills its worker is found whatever the batching. A single run is a suspect: the scheduler
      blames every task queued on a dying worker, so a suspect is run again alone at the end
      (:func:`_confirm`) before it is recorded as a run that kills its worker.
    - Anything else (the task cancelled or lost with the cluster's state, a connection dropped):
      the same batch again, up to :data:`MAX_RESUBMITS` times.
    """
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker

    msg = _describe(exc)
    if isinstance(exc, KilledWorker):
        return ([[i] for i in batch], []) if len(batch) > 1 else ([], list(batch))
    if resubmits < MAX_RESUBMITS:
        kind = "cancelled" if isinstance(exc, FutureCancelledError) else "failed"
        log.warning("sweep: the task of runs %s %s (%s): submitted again", _span(batch), kind, msg)
        return [batch], []
    raise RuntimeError(f"the cluster lost the task of runs {_span(batch)} {resubmits + 1} times (last: {msg})")


def _confirm(submit, run: int) -> dict:
    """Run a suspect alone (nothing else in flight): its task's result, or, when it kills its
    worker again, a result holding its row (``failure = exception``, the reason)."""
    from distributed.scheduler import KilledWorker

    fut = submit([run])
    try:
        return fut.result()
    except KilledWorker as exc:
        reason = f"its worker process died running it, alone, every time the scheduler retried it ({_describe(exc)})"
        return {
            "rows": [
                {"run": run, "converged": False, "stop_rule": "exception", "failure": "exception", "reason": reason}
            ]
        }
    finally:
        fut.release()


def _describe(exc: BaseException) -> str:
    try:
        return f"{type(exc).__name__}: {exc}".replace("\n", " ")
    except Exception:  # an exception whose own message fails: its type is still worth saying
        return type(exc).__name__


def _lost_row(payload: dict, out: dict) -> dict:
    """The row of a run whose task never returned: its drawn inputs and seed, as a worker writes them."""
    seed, inputs = draw_run(payload["seed"], payload["vary"], out["run"])
    return {"run": out["run"], "seed": seed, **inputs, **out, "wall_time_s": math.nan}


def _span(batch: list[int]) -> str:
    return str(batch[0]) if len(batch) == 1 else f"{batch[0]}-{batch[-1]}"


def _client(workers: int | None, scheduler: str | None):
    """A dask client: to ``scheduler`` or to a new local cluster of ``workers`` spawned processes."""
    import dask
    from distributed import Client, LocalCluster

    dask.config.set(SWEEP_WORKER_CONFIG)
    for name in ("distributed", "tornado"):  # their INFO lines and shutdown noise are not ours to show
        logging.getLogger(name).setLevel(logging.CRITICAL)
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"--scheduler: cannot reach a dask scheduler at {scheduler!r} ({exc})") from None
        return client, None
    n = workers or os.cpu_count() or 1
    with warnings.catch_warnings():
        # the scheduler's HTTP routes (loopback only) take another port when 8787 is taken
        warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,  # no dashboard
            silence_logs=logging.ERROR,
        )
    return Client(cluster), cluster


def run_sweep(
    spec: SweepSpec,
    out,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    report: bool = True,
) -> SweepResult:
    """Run the spec's runs missing from ``out/results.csv``; write rows, ``summary.json``, plots.

    Parameters
    ----------
    spec : SweepSpec
        From :func:`load_sweep_spec`.
    out : path
        The sweep folder (created; a folder of another spec, or one another sweep is running
        in, is refused with ``ValueError``).
    workers : int, optional
        Worker processes of the local cluster (default: the number of cores).
    scheduler : str, optional
        Address of an existing dask scheduler (``tcp://host:port``); then ``workers`` is unused.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out):
        return _run_sweep(spec, out, workers, scheduler, progress, report)


def _run_sweep(
    spec: SweepSpec, out: Path, workers: int | None, scheduler: str | None, progress: bool, report: bool
) -> SweepResult:
    """:func:`run_sweep` with the folder held."""
    from tqdm import tqdm

    from ._sweep_report import write_report

    t0 = time.perf_counter()
    columns, done = _prepare(spec, out)
    todo = [i for i in range(spec.runs) if i not in done]
    summary_path = out / "summary.json"
    base = {"spec": str(spec.path), "spec_digest": spec.digest, "task": spec.task, "runs": spec.runs}
    _write_json(summary_path, {**base, "status": "running", "runs_done": len(done)})
    memory: dict[int, list[float]] = {}
    n_workers = 0
    interrupted: KeyboardInterrupt | None = None
    failed: Exception | None = None
    if todo:
        client, cluster = _client(workers, scheduler)
        try:
            n_workers = len(client.nthreads()) if scheduler else (workers or os.cpu_count() or 1)
            if scheduler:
                client.wait_for_workers(1, timeout=60)
                n_workers = len(client.nthreads())
            bs = batch_size(spec, len(todo), n_workers)
            payload = spec.payload()
            [payload_f] = client.scatter([payload], broadcast=True)
            batches = [todo[k : k + bs] for k in range(0, len(todo), bs)]
            from distributed import as_completed

            tasks: dict[str, tuple[list[int], int]] = {}  # future key -> (its runs, times resubmitted)

            def submit(b: list[int], resubmits: int = 0):
                fut = client.submit(run_batch, payload_f, b, pure=False)
                tasks[fut.key] = (b, resubmits)
                return fut

            futures = [submit(b) for b in batches]
            bar = tqdm(
                total=spec.runs,
                initial=len(done),
                unit="run",
                file=sys.stderr,
                disable=None if progress else True,
                dynamic_ncols=True,
                smoothing=0.1,
            )
            with open(out / "results.csv", "a", newline="") as f, open(out / "memory.csv", "a", newline="") as fm:
                w, wm = csv.writer(f), csv.writer(fm)
                if f.tell() == 0:
                    w.writerow(columns)
                    f.flush()
                if fm.tell() == 0:
                    wm.writerow(["worker_pid", "batch", "runs", "rss_mb"])

                def record(res: dict) -> None:
                    rows = [r if "seed" in r else _lost_row(payload, r) for r in res["rows"]]
                    w.writerows(_format(r, columns) for r in rows)
                    f.flush()
                    if "pid" in res:
                        mem = memory.setdefault(res["pid"], [])
                        mem.append(res["rss_mb"])
                        wm.writerow([res["pid"], len(mem), len(rows), _cell(res["rss_mb"])])
                        fm.flush()
                    bar.update(len(rows))

                try:
                    suspects: list[int] = []
                    pending = as_completed(futures)
                    for fut in pending:
                        b, resubmits = tasks.pop(fut.key)
                        try:
                            res = fut.result()
                        except (Exception, asyncio.CancelledError) as exc:  # the task, not a run in it
                            fut.release()
                            again, suspect = _batch_failed(exc, b, resubmits)
                            if again:  # the cluster may have dropped the payload with the task
                                [payload_f] = client.scatter([payload], broadcast=True)
                            for nb in again:
                                pending.add(submit(nb, resubmits + 1 if nb == b else 0))
                            suspects += suspect
                            continue
                        fut.release()
                        record(res)
                    for i in sorted(suspects):  # one at a time: a death is then this run's
                        [payload_f] = client.scatter([payload], broadcast=True)
                        record(_confirm(submit, i))
                except KeyboardInterrupt as exc:  # SIGINT, or SIGTERM turned into one by the CLI
                    interrupted = exc
                finally:
                    bar.close()
        except Exception as exc:  # the rows so far are kept and the summary says why it ended
            failed = exc
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    header, rows = read_results(out / "results.csv")
    if not interrupted and not failed and len({int(r["run"]) for r in rows}) >= spec.runs:
        rows.sort(key=lambda r: int(r["run"]))
        tmp = out / "results.csv.tmp"
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            w.writerows([r[c] for c in header] for r in rows)
        tmp.replace(out / "results.csv")
    wall = time.perf_counter() - t0
    summary = {
        **base,
        "status": "interrupted" if interrupted else ("failed" if failed else "done"),
        "runs_done": len(rows),
        "runs_this_call": len(rows) - len(done),
        "workers": n_workers,
        "scheduler": scheduler or "local",
        "wall_time_s": wall,
        "runs_per_s": (len(rows) - len(done)) / wall if wall > 0 and todo else math.nan,
        "worker_rss_mb": {
            str(pid): {"first": m[0], "last": m[-1], "max": max(m), "batches": len(m)} for pid, m in memory.items()
        },
    }
    if failed is not None:
        summary["error"] = f"{type(failed).__name__}: {failed}"
    outputs = {"results": str(out / "results.csv"), "spec": str(out / "spec.toml"), "summary": str(summary_path)}
    if (out / "memory.csv").exists():
        outputs["memory"] = str(out / "memory.csv")  # resident memory of each worker after each batch
    if report and rows:
        rep, plots = write_report(spec, rows, out)
        summary.update(rep)
        outputs.update(plots)
    summary["outputs"] = outputs
    _write_json(summary_path, summary)
    if interrupted is not None:
        raise interrupted
    if failed is not None:
        raise failed
    return SweepResult(summary)
