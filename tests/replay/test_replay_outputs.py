"""The shipped sample replays (README command); outputs: log, summary, JSON, video, plot; a replay
stopped midway keeps its rows."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from _replaytools import read_rows, sample_args, summary, vservo

REQUIRED = [
    "frame",
    "source",
    "status",
    "v",
    "omega",
    "feature_error_px",
    "margin",
    "n_features",
    "vx",
    "vy",
    "vz",
    "wx",
    "wy",
    "wz",
]


def test_sample_is_small_and_complete(sample):
    names = {p.name for p in sample.iterdir()}
    assert {"servo.mp4", "reference.png", "camera.yaml", "config.toml", "make_sample.py"} <= names
    assert sum(p.stat().st_size for p in sample.iterdir() if p.is_file()) <= 2 * 1024 * 1024


def test_readme_command_replays_the_sample(tmp_path, sample):
    out = tmp_path / "replay-sample"
    rc, stdout, err = vservo(
        "replay",
        sample / "servo.mp4",
        *sample_args(sample),
        "--out",
        out,
        "--json",
    )
    assert rc == 0, err
    doc = json.loads(stdout)  # exactly one JSON object
    for k in ("frames", "frames_ok", "frames_lost", "fps", "seed", "outputs"):
        assert k in doc
    assert doc == summary(out)
    assert "frame/s" not in err  # --json: no progress bar
    cap = cv2.VideoCapture(str(sample / "servo.mp4"))
    n_video = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    assert n_video >= 40
    assert doc["frames"] == doc["frames_ok"] == n_video and doc["frames_lost"] == 0
    assert doc["fps"] > 0 and doc["input"]["kind"] == "video"
    rows = read_rows(out / "log.csv")
    assert len(rows) == n_video and all(c in rows[0] for c in REQUIRED)
    np.testing.assert_allclose([float(r["t"]) for r in rows], np.arange(n_video) / 20.0, atol=1e-9)
    # the command converges with the image error: last frames close to zero
    err_px = np.array([float(r["feature_error_px"]) for r in rows])
    assert err_px[0] > 20 and err_px[-1] < 0.5
    assert abs(float(rows[-1]["v"])) < 0.01 < float(rows[0]["v"])
    # twist = cJq (v, omega): forward speed along the optical axis, yaw about camera -y
    for r in rows[:5]:
        assert float(r["vz"]) == pytest.approx(float(r["v"]), abs=1e-12)
        assert float(r["wy"]) == pytest.approx(-float(r["omega"]), abs=1e-12)
    # annotated video: one frame per log row, the camera's size; and the plot
    cap = cv2.VideoCapture(doc["outputs"]["video"])
    n = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        assert img.shape == (480, 640, 3)
        n += 1
    cap.release()
    assert n == n_video
    assert (out / "replay.png").stat().st_size > 10_000
    assert set(doc["outputs"]) >= {"log", "video", "plot", "summary"}


def test_progress_bar_and_text_summary_on_stderr(tmp_path, frames_dir, sample):
    rc, stdout, err = vservo(
        "replay",
        frames_dir,
        *sample_args(sample),
        "--out",
        tmp_path / "o",
        "--no-video",
        "--no-plots",
    )
    assert rc == 0 and stdout == ""
    assert "frame/s" in err and "12 frames (12 ok" in err


def test_without_config_defaults_drive_towards_the_target(tmp_path, frames_dir, sample, folder_replay):
    rc, _, err = vservo(
        "replay",
        frames_dir,
        "--reference",
        sample / "reference.png",
        "--camera",
        sample / "camera.yaml",
        "--out",
        tmp_path / "o",
        "--no-video",
        "--no-plots",
        "--json",
        "--depth",
        "0.8",
    )
    assert rc == 0, err
    rows = read_rows(tmp_path / "o" / "log.csv")
    base = read_rows(folder_replay / "log.csv")
    assert [r["status"] for r in rows] == ["ok"] * 12
    np.testing.assert_allclose([float(r["t"]) for r in rows], np.arange(12) * 0.05, atol=1e-12)
    # a forward-looking mount: the same signs as the teach configuration's commands
    v, v0 = np.array([float(r["v"]) for r in rows]), np.array([float(r["v"]) for r in base])
    assert (v > 0).all() and (v0 > 0).all()
    # without the config's feature model every dot-like blob of the reference is a feature
    assert int(rows[0]["n_reference"]) >= int(base[0]["n_reference"]) == 4


def _interrupting(monkeypatch, exc, after):
    import vservo.servo.app._loop as rp  # the loop calls the step

    real = rp.servo_step
    calls = {"n": 0}

    def step(*a, **k):
        calls["n"] += 1
        if calls["n"] > after:
            raise exc
        return real(*a, **k)

    monkeypatch.setattr(rp, "servo_step", step)


def test_interrupted_replay_keeps_rows_and_writes_summary(tmp_path, frames_dir, sample, monkeypatch):
    from vservo.servo.app import ReplayOptions, run_replay

    _interrupting(monkeypatch, KeyboardInterrupt(), 5)
    out = tmp_path / "o"
    s = run_replay(
        ReplayOptions(
            frames_dir,
            sample / "reference.png",
            out,
            sample / "camera.yaml",
            sample / "config.toml",
            video=True,
            plots=False,
            progress=False,
        )
    )
    assert s.interrupted and s.frames == 5 and s.stop_rule == "interrupted"
    assert len(read_rows(out / "log.csv")) == 5 and summary(out)["frames"] == 5
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 5  # the video is closed properly too
    cap.release()


def test_replay_dying_midway_keeps_the_rows_written(tmp_path, frames_dir, sample, monkeypatch):
    from vservo.servo.app import ReplayOptions, run_replay

    _interrupting(monkeypatch, MemoryError("simulated"), 7)
    out = tmp_path / "o"
    with pytest.raises(MemoryError):
        run_replay(
            ReplayOptions(
                frames_dir,
                sample / "reference.png",
                out,
                sample / "camera.yaml",
                sample / "config.toml",
                video=False,
                plots=False,
                progress=False,
            )
        )
    rows = read_rows(out / "log.csv")
    assert [r["frame"] for r in rows] == [str(i) for i in range(7)]
    assert summary(out)["error"] == "MemoryError: simulated"


def test_a_failing_step_is_logged_and_the_replay_goes_on(tmp_path, frames_dir, sample, monkeypatch):
    from vservo.servo.app import ReplayOptions, run_replay

    _interrupting(monkeypatch, np.linalg.LinAlgError("SVD did not converge"), 10)
    out = tmp_path / "o"
    s = run_replay(
        ReplayOptions(
            frames_dir,
            sample / "reference.png",
            out,
            sample / "camera.yaml",
            sample / "config.toml",
            video=False,
            plots=False,
            progress=False,
        )
    )
    rows = read_rows(out / "log.csv")
    assert len(rows) == 12 and [r["status"] for r in rows[10:]] == ["lost", "lost"]
    assert "SVD did not converge" in rows[10]["detail"] and s.frames_lost == 2


def test_calibration_from_the_config_camera_table(tmp_path, frames_dir, sample, folder_replay):
    rc, _, err = vservo(
        "replay",
        frames_dir,
        "--reference",
        sample / "reference.png",
        "--config",
        sample / "config.toml",
        "--out",
        tmp_path / "o",
        "--no-video",
        "--no-plots",
        "--json",
    )
    assert rc == 0, err
    rows = read_rows(tmp_path / "o" / "log.csv")
    assert [r["v"] for r in rows] == [r["v"] for r in read_rows(folder_replay / "log.csv")]
    assert summary(tmp_path / "o")["camera_from"].endswith("[camera]")


def test_max_frames_and_single_image(tmp_path, frames_dir, sample):
    rc, _, err = vservo(
        "replay",
        frames_dir,
        *sample_args(sample),
        "--out",
        tmp_path / "o",
        "--no-video",
        "--no-plots",
        "--json",
        "--max-frames",
        "4",
    )
    assert rc == 0 and len(read_rows(tmp_path / "o" / "log.csv")) == 4
    rc, _, err = vservo(
        "replay",
        frames_dir / "frame_000002.png",
        *sample_args(sample),
        "--out",
        tmp_path / "p",
        "--no-video",
        "--no-plots",
        "--json",
    )
    rows = read_rows(tmp_path / "p" / "log.csv")
    assert rc == 0 and len(rows) == 1 and rows[0]["status"] == "ok"
