"""vservo sweep: a real dask scheduler and workers, resume after a kill, exceptions as rows, the spec."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from vservo.servo.app.cli import main

HERE = Path(__file__).parent
ENV = {**os.environ, "PYOPENGL_PLATFORM": "egl"}
#: what may differ between two runs of the same row: its wall time
VOLATILE = {"wall_time_s"}


def _spec(tmp: Path, runs: int, extra: str = "", name: str = "spec.toml") -> Path:
    text = f"""
runs = {runs}
seed = 7
task = "sim"
base = "{HERE / "sweep_base.toml"}"
{extra}
[vary]
start_rotation_z_deg = [0.0, 180.0]
start_translation_m = [0.0, 0.6]
pixel_noise_px = [0.0, 1.0]
focal_error = [-0.2, 0.2]
"""
    p = tmp / name
    p.write_text(text)
    return p


def _rows(folder: Path) -> list[dict]:
    with open(folder / "results.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in VOLATILE} for r in csv.DictReader(f)]


def _cli(*args, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "vservo.servo.app.cli", "sweep", *map(str, args), "--no-progress"],
        env=ENV,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _dask(*args) -> list[str]:
    exe = Path(sys.executable).parent / "dask"
    return [str(exe), *args] if exe.exists() else [sys.executable, "-m", "dask", *args]


def _wait_for(cond, timeout: float, what: str) -> None:
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.1)


def test_scheduler_and_two_workers_give_the_rows_of_one_local_worker(tmp_path):
    spec = _spec(tmp_path, 60, "batch_size = 4")
    sched_file = tmp_path / "scheduler.json"
    procs = [
        subprocess.Popen(
            _dask("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", sched_file),
            env=ENV,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        _wait_for(sched_file.exists, 120, "the dask scheduler")
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    _dask(
                        "worker",
                        address,
                        "--host",
                        "127.0.0.1",
                        "--nworkers",
                        "1",
                        "--nthreads",
                        "1",
                        "--no-dashboard",
                        "--memory-limit",
                        "2GiB",
                    ),
                    env=ENV,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        remote = _cli(spec, "--out", tmp_path / "remote", "--scheduler", address, "--json")
        assert remote.returncode == 0, remote.stderr
        s = json.loads(remote.stdout)
        assert s["scheduler"] == address and s["workers"] >= 1
        pids = set(s["worker_rss_mb"])
        assert len(pids) == 2, f"both workers should have run batches, got {pids}"
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    local = _cli(spec, "--out", tmp_path / "local", "--workers", "1", "--json")
    assert local.returncode == 0, local.stderr
    assert json.loads(local.stdout)["workers"] == 1
    rows_remote, rows_local = _rows(tmp_path / "remote"), _rows(tmp_path / "local")
    assert [int(r["run"]) for r in rows_local] == list(range(60))
    assert rows_remote == rows_local
    # not a trivial sweep: some runs converge, some do not (rotations up to 180 deg)
    conv = {r["converged"] for r in rows_local}
    assert conv == {"0", "1"}, conv


def test_a_killed_sweep_resumes_and_loses_only_the_runs_in_flight(tmp_path):
    spec = _spec(tmp_path, 240, "batch_size = 3")
    out = tmp_path / "sweep"
    p = subprocess.Popen(
        [sys.executable, "-m", "vservo.servo.app.cli", "sweep", str(spec), "--out", str(out), "--workers", "1"],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    results = out / "results.csv"

    def some_rows():
        return results.exists() and results.read_text().count("\n") >= 1 + 15

    try:
        _wait_for(some_rows, 300, "the first rows")
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=20)
    before = _rows(out)
    assert 15 <= len(before) < 240, f"the kill came too late to test a resume ({len(before)} rows)"
    # the torn last line, if any, is what the kill could have cut: every full row is kept
    r = _cli(spec, "--out", out, "--workers", "1", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["runs_done"] == 240
    assert s["runs_this_call"] == 240 - len(before)
    after = _rows(out)
    assert [int(x["run"]) for x in after] == list(range(240))
    by_run = {x["run"]: x for x in after}
    for x in before:
        assert by_run[x["run"]] == x
    # the resumed rows are the rows an uninterrupted sweep gives (a fresh sweep of runs 0-29 ... of
    # the same spec would take as long: compare with the same runs computed in this process)
    from vservo.servo.app import load_sweep_spec, run_sweep_batch

    fresh = run_sweep_batch(load_sweep_spec(spec), [0, 100, 239])
    for row in fresh:
        got = by_run[str(row["run"])]
        assert got["converged"] == ("1" if row["converged"] else "0")
        assert got["steps"] == str(row["steps"])
        assert got["failure"] == row["failure"]
        assert float(got["start_rotation_z_deg"]) == row["start_rotation_z_deg"]


def test_a_run_that_raises_is_a_row_with_its_reason(tmp_path):
    spec = tmp_path / "user.toml"
    spec.write_text(
        f'runs = 40\nseed = 3\ntask = "python"\nfunction = "{HERE / "user_task.py"}:run"\n[vary]\nx = [0.0, 1.0]\n'
    )
    out = tmp_path / "sweep"
    r = _cli(spec, "--out", out, "--workers", "1", "--json")
    assert r.returncode == 0, r.stderr
    rows = _rows(out)
    assert len(rows) == 40
    raised = [x for x in rows if float(x["x"]) > 0.9]
    assert raised, "the seed should draw some x > 0.9"
    for x in raised:
        assert x["failure"] == "exception" and x["stop_rule"] == "exception" and x["converged"] == "0"
        assert x["reason"].startswith("RuntimeError: x = ") and "out of this model's range" in x["reason"]
    ok = [x for x in rows if float(x["x"]) <= 0.9]
    assert all(x["failure"] in ("", "timeout") and x["reason"] == "ok" for x in ok)
    s = json.loads(r.stdout)
    assert s["failures"]["exception"] == len(raised)
    assert s["converged"] == sum(float(x["x"]) < 0.5 for x in rows)


def test_a_run_that_kills_its_worker_is_a_row(tmp_path):
    """A run that ends its worker process (a driver's segfault, os._exit) is found in its batch of
    four and recorded as a row with the reason; the other runs of the batch and the sweep go on."""
    from vservo.servo.app._sweep_spec import draw_run

    spec = tmp_path / "user.toml"
    spec.write_text(
        f'runs = 8\nseed = 3\ntask = "python"\nbatch_size = 4\nfunction = "{HERE / "user_task.py"}:exits_on_run_2"\n'
        "[vary]\nx = [0.0, 1.0]\n"
    )
    from vservo.servo.app._sweep_spec import load_sweep_spec

    sp = load_sweep_spec(spec)
    x2 = draw_run(sp.seed, sp.payload()["vary"], 2)[1]["x"]
    out = tmp_path / "sweep"
    # the scheduler gives up on a task at the first worker death (default: after 3), to keep this short
    env = {**ENV, "VSERVO_TEST_KILLER_X": repr(x2), "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"}
    r = subprocess.run(
        [sys.executable, "-m", "vservo.servo.app.cli", "sweep", str(spec), "--out", str(out), "--workers", "1"]
        + ["--no-progress", "--json"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    rows = {int(x["run"]): x for x in _rows(out)}
    assert sorted(rows) == list(range(8))
    dead = rows.pop(2)
    assert dead["failure"] == "exception" and dead["stop_rule"] == "exception" and dead["converged"] == "0"
    assert "worker process died running it, alone" in dead["reason"] and "KilledWorker" in dead["reason"]
    assert float(dead["x"]) == x2 and dead["seed"] == str(draw_run(sp.seed, sp.payload()["vary"], 2)[0])
    assert all(x["converged"] == "1" and x["reason"] == "ok" for x in rows.values())
    assert json.loads(r.stdout)["failures"] == {"exception": 1}


def test_a_sweep_stopped_and_resumed_with_sigstop_finishes_every_run_once(tmp_path):
    """SIGSTOP of the whole sweep (scheduler, workers) for longer than the workers' time to live,
    then SIGCONT: the scheduler drops the workers and the client gets some tasks back cancelled
    ("already forgotten"). Those are submitted again and the sweep ends as usual (this ended a
    26-minute-paused atlas row with an internal error before; worker-ttl is cut to 2 s here)."""
    spec = tmp_path / "slow.toml"
    spec.write_text(
        f'runs = 40\nseed = 1\ntask = "python"\nbatch_size = 1\nfunction = "{HERE / "user_task.py"}:sleeps"\n'
        "[vary]\nx = [0.0, 1.0]\n"
    )
    out = tmp_path / "o"
    env = {**ENV, "DASK_DISTRIBUTED__SCHEDULER__WORKER_TTL": "2s"}
    cmd = [sys.executable, "-m", "vservo.servo.app.cli", "sweep", str(spec), "--out", str(out), "--workers", "2"]
    p = subprocess.Popen(
        [*cmd, "--no-progress", "--json"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        _wait_for(lambda: len(_rows(out)) >= 4 if (out / "results.csv").exists() else False, 120, "first rows")
        os.killpg(p.pid, signal.SIGSTOP)
        time.sleep(10)
        os.killpg(p.pid, signal.SIGCONT)
        stdout, stderr = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 0, stderr
    runs = [int(r["run"]) for r in _rows(out)]
    assert sorted(runs) == list(range(40))  # each once
    assert json.loads(stdout)["runs_done"] == 40
    assert json.loads((out / "summary.json").read_text())["status"] == "done"


def test_a_task_the_cluster_keeps_losing_ends_the_sweep_with_its_summary(tmp_path, monkeypatch):
    """A batch whose task fails (not a run in it) is submitted again; after MAX_RESUBMITS more
    failures the sweep ends: the rows so far kept, summary.json says "failed" and why."""
    import cloudpickle
    import user_task

    from vservo.servo.app import _sweep

    cloudpickle.register_pickle_by_value(user_task)  # the workers need not import tests/sweep
    try:
        monkeypatch.setattr(_sweep, "run_batch", user_task.lost_batch)
        spec_path = _spec(tmp_path, 3, "batch_size = 3")
        out = tmp_path / "o"
        from vservo.servo.app._sweep_spec import load_sweep_spec

        with pytest.raises(RuntimeError, match=r"lost the task of runs 0-2 4 times .*ConnectionResetError"):
            _sweep.run_sweep(load_sweep_spec(spec_path), out, workers=1, progress=False)
    finally:
        cloudpickle.unregister_pickle_by_value(user_task)
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "failed" and "lost the task of runs 0-2" in s["error"] and s["runs_done"] == 0
    assert (out / "results.csv").read_text().splitlines()[0].startswith("run,seed")


def test_batch_failures_split_record_or_resubmit():
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker

    from vservo.servo.app._sweep import MAX_RESUBMITS, _batch_failed

    killed = KilledWorker("run_batch-1", SimpleNamespace(address="tcp://127.0.0.1:1"), 3)
    assert _batch_failed(killed, [4, 5, 6], 0) == ([[4], [5], [6]], [])
    assert _batch_failed(killed, [5], 0) == ([], [5])  # a suspect: run again alone at the end
    cancelled = FutureCancelledError("run_batch-1", "already forgotten")
    assert _batch_failed(cancelled, [1, 2], MAX_RESUBMITS - 1) == ([[1, 2]], [])
    with pytest.raises(RuntimeError, match="runs 1-2"):
        _batch_failed(cancelled, [1, 2], MAX_RESUBMITS)


def test_rows_do_not_depend_on_order_or_batches(tmp_path):
    from vservo.servo.app import load_sweep_spec, run_sweep_batch

    spec = load_sweep_spec(_spec(tmp_path, 20))
    a = run_sweep_batch(spec, list(range(12)))
    b = run_sweep_batch(spec, [11, 5, 0]) + run_sweep_batch(spec, [3])
    strip = [{k: v for k, v in r.items() if k not in VOLATILE} for r in a]
    by = {r["run"]: r for r in strip}
    for r in b:
        assert {k: v for k, v in r.items() if k not in VOLATILE} == by[r["run"]]
    # a different spec seed draws other inputs
    other = load_sweep_spec(_spec(tmp_path, 20, name="o.toml").parent / "o.toml")
    assert run_sweep_batch(other, [0])[0]["start_rotation_z_deg"] == a[0]["start_rotation_z_deg"]
    text = (tmp_path / "o.toml").read_text().replace("seed = 7", "seed = 8")
    (tmp_path / "o.toml").write_text(text)
    assert (
        run_sweep_batch(load_sweep_spec(tmp_path / "o.toml"), [0])[0]["start_rotation_z_deg"]
        != a[0]["start_rotation_z_deg"]
    )


@pytest.mark.parametrize(
    "text, message",
    [
        ("runs = 0\n", "key 'runs': expected an integer >= 1"),
        ('runs = 5\ntask = "sim"\nbase = "nope.toml"\n', "key 'base': file not found"),
        ('runs = 5\ntask = "teach"\nbase = "default"\n[vary]\nstart_x = [-9.0, 0.5]\n', "off the map"),
        ('runs = 5\nbase = "BASE"\n[vary]\nstart_z = [0.0, 1.0]\n', "key 'vary.start_z'"),
        ('runs = 5\nbase = "BASE"\n[vary]\nfocal_error = [0.3, 0.1]\n', "low <= high"),
        ('runs = 5\nbase = "BASE"\n[vary]\ngain = [-1.0, 1.0]\n', "key 'vary.gain'"),
        ('runs = 5\nbase = "BASE"\nshots = 3\n', "key 'shots': unknown"),
        ('runs = 5\ntask = "teach"\nbase = "default"\n[teach]\nrobot = "nope.toml"\n', "key 'teach.robot'"),
        (
            'runs = 5\ntask = "teach"\nbase = "default"\n[teach]\nrobot = 3\n',
            "key 'teach.robot': expected a robot file",
        ),
        # a pan joint that PBVS cannot drive, refused before any run
        ('runs = 5\ntask = "teach"\nbase = "tags"\n[teach]\nscheme = "pbvs"\nrobot = "PAN"\n', "key 'teach.robot'"),
    ],
)
def test_bad_spec_is_exit_2_naming_the_key(tmp_path, capsys, text, message):
    spec = tmp_path / "bad.toml"
    pan = HERE.parents[1] / "data" / "sweeps" / "robot-pan.toml"
    spec.write_text(text.replace("BASE", str(HERE / "sweep_base.toml")).replace("PAN", str(pan)))
    code = main(["sweep", str(spec), "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "o" / "results.csv").exists()


def test_a_folder_of_another_spec_is_refused(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "spec.toml").write_text("runs = 1\n")
    (out / "results.csv").write_text("run,seed\n0,1\n")
    code = main(["sweep", str(_spec(tmp_path, 3)), "--out", str(out)])
    assert code == 2
    assert "holds the results of another spec" in capsys.readouterr().err
    assert (out / "results.csv").read_text() == "run,seed\n0,1\n"


def test_a_folder_another_sweep_is_running_in_is_refused(tmp_path, capsys):
    """Two sweeps into one folder would both run the missing runs and append them twice: the
    second is refused (exit 2, naming the holder) and changes nothing; once the first ends, the
    same command runs."""
    from vservo.servo.app._sweep import folder_lock

    spec, out = _spec(tmp_path, 3), tmp_path / "o"
    out.mkdir()
    with folder_lock(out):  # another sweep, as far as the lock can tell (its own open file)
        code = main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress"])
        err = capsys.readouterr().err
        assert code == 2, err
        assert "in use by another running sweep" in err and f"pid {os.getpid()}" in err and "Traceback" not in err
        assert not (out / "results.csv").exists() and not (out / "spec.toml").exists()
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    assert sorted(int(r["run"]) for r in _rows(out)) == [0, 1, 2]


@pytest.mark.render
def test_teach_sweep_runs_rendered_teach_with_noise_and_focal_error(tmp_path):
    spec = tmp_path / "teach.toml"
    spec.write_text(
        'runs = 2\nseed = 0\ntask = "teach"\nbase = "default"\n[teach]\nscheme = "ibvs"\nfeatures = "dots"\n'
        "[vary]\nstart_x = [0.6, 0.7]\nstart_y = [-0.1, 0.1]\nstart_phi_deg = [-5.0, 5.0]\n"
        "image_noise_std = [2.0, 2.0]\nfocal_error = [0.05, 0.05]\n"
    )
    r = _cli(spec, "--out", tmp_path / "o", "--workers", "1", "--json", timeout=600)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["runs_done"] == 2  # stdout is the JSON alone (the workers print elsewhere)
    rows = _rows(tmp_path / "o")
    assert len(rows) == 2
    for x in rows:
        assert x["failure"] != "exception", x["reason"]
        assert x["converged"] == "1", x
        assert x["stop_rule"] in ("feature_threshold", "settled"), x
        # a 5 % focal error biases the goal seen through the wrong intrinsics only a little
        assert float(x["final_position_error_m"]) < 0.03


def test_a_teach_sweeps_robot_file_reaches_every_run(tmp_path, monkeypatch):
    """``[teach] robot = FILE`` (the atlas's pan row): the spec carries the file's text, the
    worker parses it once, and each run's TeachOptions gets that robot (run_teach stubbed: no
    rendering); the shipped pan robot is the scenario matrix's pan-row robot."""
    import dataclasses

    from vservo.scenes import load_scene
    from vservo.servo.app import _sweep_tasks, load_sweep_spec, row_robot

    spec = load_sweep_spec(HERE.parents[1] / "data" / "sweeps" / "atlas-teach-ibvs-dots-pan.toml")
    payload = spec.payload()
    assert "pan_joint = true" in payload["robot_text"]
    seen = []

    class _Result:
        def to_dict(self):
            return {"converged": True, "stop_rule": "feature_threshold", "steps": 1}

    def fake_run_teach(opt):
        seen.append(opt.robot)
        return _Result()

    monkeypatch.setattr("vservo.servo.app._teach.run_teach", fake_run_teach)
    _sweep_tasks._cache.clear()
    state = _sweep_tasks._state(payload)
    for seed in (1, 2):
        _sweep_tasks.teach_run(state, payload["teach"], {"start_x": 0.5, "start_y": 0.0}, seed)
    want = row_robot("ibvs-dots-pan", load_scene("default"))
    assert len(seen) == 2 and all(dataclasses.asdict(r) == dataclasses.asdict(want) for r in seen)
    assert want.pan_joint and want != load_scene("default").robot
    # without the key, the scene's robot (None in the options)
    seen.clear()
    plain = dict(payload, teach={k: v for k, v in payload["teach"].items() if k != "robot"}, robot_text="", digest="x")
    _sweep_tasks._cache.clear()
    _sweep_tasks.teach_run(_sweep_tasks._state(plain), plain["teach"], {}, 1)
    assert seen == [None]
    _sweep_tasks._cache.clear()


def test_start_rotation_about_a_given_axis_and_the_drawn_start(tmp_path):
    from vservo.servo.app import load_sweep_spec, run_sweep_batch

    p = tmp_path / "axis.toml"
    p.write_text(
        f'runs = 4\nseed = 2\nbase = "{HERE / "sweep_base.toml"}"\n[vary]\nstart_rotation_deg = [10.0, 80.0]\n'
        "start_rotation_axis = [0.0, 0.0, 2.0]\n"
    )
    spec = load_sweep_spec(p)
    assert spec.varied == ["start_rotation_deg"] and spec.fixed["start_rotation_axis"] == [0.0, 0.0, 1.0]
    for row in run_sweep_batch(spec, range(4)):
        # a rotation about the optical axis only: the start is the goal turned by the drawn angle
        assert abs(row["start_angle_deg"] - row["start_rotation_deg"]) < 1e-9
        assert row["start_offset_m"] < 1e-12
        assert row["converged"] and row["stop_rule"] == "feature_threshold" and row["failure"] == ""


def test_every_matrix_row_has_an_atlas_spec_of_its_own():
    """data/sweeps/atlas-teach-<row>.toml for each scenario-matrix row: its scene, scheme and
    features, >= 500 runs, a start box holding the row's three starts, and the row's robot."""
    import dataclasses

    from vservo.scenes import load_robot, load_scene
    from vservo.servo.app import MATRIX, load_sweep_spec, row_robot, row_starts

    data = HERE.parents[1] / "data" / "sweeps"
    for name, scene, scheme, features in MATRIX:
        spec = load_sweep_spec(data / f"atlas-teach-{name}.toml")
        assert spec.task == "teach" and spec.base == scene, (name, spec.base)
        assert (spec.teach["scheme"], spec.teach["features"]) == (scheme, features), name
        assert spec.runs >= 500
        box = {p.name: (p.low, p.high) for p in spec.vary}
        for x, y, phi in row_starts(name, scene):
            for key, v in (("start_x", x), ("start_y", y), ("start_phi_deg", phi)):
                lo, hi = box[key]
                assert lo <= v <= hi, (name, key, v, (lo, hi))
        assert box["focal_error"] == (-0.1, 0.1) and box["image_noise_std"][1] > 0
        want = row_robot(name, load_scene(scene))
        got = load_robot(spec.teach["robot"]) if "robot" in spec.teach else load_scene(scene).robot
        assert dataclasses.asdict(got) == dataclasses.asdict(want), name
