"""servo.app._runfolder: folder safety (refuse, --force clears only what the command writes),
the summary written first as running, atomic files, whole log rows."""

from __future__ import annotations

import json
import os

import pytest

from vservo.servo.app._cliutil import UserError
from vservo.servo.app._runfolder import (
    REPLAY_OUTPUTS,
    TEACH_OUTPUTS,
    CsvLog,
    RunFolder,
    finish_failed,
    fresh_folder,
    prepare_run_folder,
    read_log,
    write_atomic,
)


def _old_run(d):
    """A previous teach run in ``d`` and a file of the user's beside it."""
    d.mkdir(parents=True, exist_ok=True)
    for name in ("log.csv", "features.csv", "config.toml", "reference.png", "video.mp4", "path.png"):
        (d / name).write_text("old")
    (d / "frames").mkdir()
    for j in range(3):
        (d / "frames" / f"frame_{j:06d}.png").write_text("old")
    (d / "extra_plot.png").write_text("old")  # listed by the old run's summary
    summary = {"converged": True, "status": "done", "outputs": {"x": str(d / "extra_plot.png")}}
    (d / "summary.json").write_text(json.dumps(summary))
    (d / "notes.txt").write_text("mine")
    (d / ".summary.json.123.tmp").write_text("torn")


def test_new_and_empty_folders_are_fine_and_not_created(tmp_path):
    assert prepare_run_folder(tmp_path / "new", False, TEACH_OUTPUTS) == tmp_path / "new"
    assert not (tmp_path / "new").exists()
    (tmp_path / "empty").mkdir()
    prepare_run_folder(tmp_path / "empty", False, TEACH_OUTPUTS, create=True)
    assert (tmp_path / "empty").is_dir()


def test_non_empty_folder_is_refused_naming_the_input(tmp_path):
    _old_run(tmp_path / "run")
    with pytest.raises(UserError, match=r"--out .*run: folder is not empty .*--force") as e:
        prepare_run_folder(tmp_path / "run", False, TEACH_OUTPUTS)
    assert e.value.input == "--out"
    assert (tmp_path / "run" / "summary.json").exists()  # nothing touched


def test_force_removes_what_the_command_writes_and_only_that(tmp_path):
    d = tmp_path / "run"
    _old_run(d)
    (d / "frames" / "my_photo.png").write_text("mine")
    prepare_run_folder(d, True, TEACH_OUTPUTS)
    left = sorted(p.relative_to(d).as_posix() for p in d.rglob("*"))
    assert left == ["frames", "frames/my_photo.png", "notes.txt"]


def test_force_for_replay_keeps_teach_outputs(tmp_path):
    d = tmp_path / "run"
    _old_run(d)
    prepare_run_folder(d, True, REPLAY_OUTPUTS)
    assert not (d / "log.csv").exists() and not (d / "summary.json").exists() and not (d / "video.mp4").exists()
    assert (d / "config.toml").exists() and (d / "reference.png").exists() and (d / "frames").is_dir()


def test_fresh_folder_numbers_a_taken_name(tmp_path):
    base = tmp_path / "demo-1"
    assert fresh_folder(base) == base
    base.mkdir()
    (tmp_path / "demo-1-2").mkdir()
    assert fresh_folder(base) == tmp_path / "demo-1-3"


def test_summary_is_running_from_the_start_then_done(tmp_path):
    run = RunFolder(tmp_path / "r")
    run.write_summary({"converged": False}, status="running")
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["status"] == "running" and s["converged"] is False
    run.write_summary({"converged": True})
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["status"] == "done" and s["converged"] is True and s["outputs"]["summary"].endswith("summary.json")


def test_a_run_that_raised_leaves_no_running_summary(tmp_path):
    RunFolder(tmp_path / "r").write_summary({"converged": False}, status="running")
    finish_failed(tmp_path / "r", ValueError("reference image: no known target\nmore"))
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["status"] == "done" and s["converged"] is False
    assert s["error"] == "ValueError: reference image: no known target"
    # a finished summary is left as it is
    finish_failed(tmp_path / "r", RuntimeError("later"))
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["error"].startswith("ValueError")


def test_write_atomic_replaces_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "a.json"
    p.write_text("old")
    write_atomic(p, '{"new": 1}')
    assert p.read_text() == '{"new": 1}' and [q.name for q in tmp_path.iterdir()] == ["a.json"]


@pytest.mark.parametrize("where", ["write", "fsync", "replace"])
def test_write_atomic_interrupted_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch, where):
    """A signal (raised as an exception by the CLI's guard) inside the write: the old file stays
    whole and the temporary goes (the random-moment signal tests found one left)."""
    from vservo.servo.app import _runfolder

    p = tmp_path / "summary.json"
    p.write_text("old")

    def interrupt(*a, **k):
        raise KeyboardInterrupt

    if where == "write":
        real_open = open

        class Breaking:
            def __init__(self, f):
                self.f = f

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                self.f.close()

            def write(self, data):
                self.f.write(data[: len(data) // 2])
                raise KeyboardInterrupt

        monkeypatch.setattr("builtins.open", lambda *a, **k: Breaking(real_open(*a, **k)))
    elif where == "fsync":
        monkeypatch.setattr(_runfolder.os, "fsync", interrupt)
    else:
        monkeypatch.setattr(_runfolder.os, "replace", interrupt)
    with pytest.raises(KeyboardInterrupt):
        write_atomic(p, '{"new": 1}')
    monkeypatch.undo()
    assert p.read_text() == "old"
    assert [q.name for q in tmp_path.iterdir()] == ["summary.json"]


def test_log_rows_reach_the_file_at_once(tmp_path):
    log = CsvLog(tmp_path / "log.csv", ["step", "v", "phase"])
    log.write_many([{"step": 0, "v": 0.25, "phase": "a,b"}, {"step": 1, "v": float("nan"), "phase": "x"}])
    # unbuffered: another reader sees both rows before close
    rows = read_log(tmp_path / "log.csv")
    assert list(rows["step"]) == [0.0, 1.0] and list(rows["phase"]) == ["a,b", "x"]
    log.close()
    assert log.closed
    with pytest.raises(ValueError, match="closed"):
        log.write({"step": 2})
    assert os.path.getsize(tmp_path / "log.csv") == len(b'step,v,phase\r\n0,0.25,"a,b"\r\n1,nan,x\r\n')


def test_a_run_cut_before_its_first_summary_gets_one(tmp_path):
    d = tmp_path / "r"
    d.mkdir()
    (d / "log.csv").write_text("step\n")
    finish_failed(d, KeyboardInterrupt())
    s = json.loads((d / "summary.json").read_text())
    assert s["status"] == "done" and s["stop_rule"] == "interrupted" and s["interrupted"] is True
    finish_failed(tmp_path / "empty-or-missing", KeyboardInterrupt())
    assert not (tmp_path / "empty-or-missing").exists()
