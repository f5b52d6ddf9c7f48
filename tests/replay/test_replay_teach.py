"""Replay of a rendered teach run: lossless frames reproduce teach exactly; mp4v stays close."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from _replaytools import read_rows, summary, vservo

pytestmark = pytest.mark.render

#: mp4v (OpenCV's MPEG-4 part 2 at its default quality) against the lossless PNG frames, servo
#: phase of the default scene: measured max |dv| = 1.6e-4 m/s and |domega| = 3.0e-5 rad/s over
#: the sample's 84 frames (v up to 0.18 m/s); the tolerances leave a factor ~3
ATOL_V = 5e-4  # m/s
ATOL_OMEGA = 1e-4  # rad/s
ATOL_ERR_PX = 0.1  # px, RMS feature error


def _servo_rows(run):
    return [r for r in read_rows(run / "log.csv") if r["phase"] == "servo"]


def _replay(run, input_path, out, *extra):
    rc, _, err = vservo(
        "replay",
        input_path,
        "--reference",
        run / "reference.png",
        "--camera",
        run / "camera.yaml",
        "--config",
        run / "config.toml",
        "--out",
        out,
        "--no-video",
        "--no-plots",
        "--json",
        *extra,
    )
    assert rc == 0, err
    return read_rows(out / "log.csv")


@pytest.fixture(scope="module")
def run(teach_run):
    from vservo.scenes import load_scene
    from vservo.vision import save_camera

    if not (teach_run / "camera.yaml").exists():
        save_camera(load_scene("default").camera, teach_run / "camera.yaml")
    return teach_run


def test_teach_frames_with_config_reproduce_teach_commands_bit_for_bit(run, tmp_path):
    teach = _servo_rows(run)
    rows = _replay(run, run / "frames", tmp_path / "r")
    assert len(rows) == len(teach) >= 10
    # the CSV holds repr(float): equal strings are equal floats, bit for bit
    assert [r["v"] for r in rows] == [r["v"] for r in teach]
    assert [r["omega"] for r in rows] == [r["omega"] for r in teach]
    assert [r["t"] for r in rows] == [r["t"] for r in teach]  # the teach log's times
    assert [r["feature_error_px"] for r in rows] == [r["feature_error_px"] for r in teach]
    assert [r["status"] for r in rows] == [r["status"] for r in teach] == ["ok"] * len(teach)
    assert rows[0]["source"] == "frame_000000.png"
    assert float(rows[0]["v"]) != 0.0  # a moving robot, not a trivially equal zero command


def test_a_copied_frames_folder_uses_index_times_and_same_commands(run, tmp_path):
    import shutil

    shutil.copytree(run / "frames", tmp_path / "copy")
    rows = _replay(run, tmp_path / "copy", tmp_path / "r")
    teach = _servo_rows(run)
    assert [r["v"] for r in rows] == [r["v"] for r in teach]  # t does not enter the command
    dt = 0.05
    np.testing.assert_allclose([float(r["t"]) for r in rows], np.arange(len(teach)) * dt, atol=1e-12)
    assert summary(tmp_path / "r")["input"]["time_from"] == "index * dt"


def test_mp4v_video_is_ok_on_every_frame_and_close_to_lossless(run, tmp_path):
    teach = _servo_rows(run)
    frames = sorted((run / "frames").glob("frame_*.png"))
    video = tmp_path / "servo.mp4"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 20.0, (640, 480))
    for f in frames:
        vw.write(cv2.imread(str(f)))
    vw.release()
    rows = _replay(run, video, tmp_path / "r")
    assert len(rows) == len(frames)
    K = int(rows[0]["n_reference"])
    visible = [int(r["n_features"]) == K for r in teach]  # target fully visible (lossless)
    assert all(visible)
    assert [r["status"] for r, vis in zip(rows, visible) if vis] == ["ok"] * sum(visible)
    v = np.array([float(r["v"]) for r in rows])
    w = np.array([float(r["omega"]) for r in rows])
    v0 = np.array([float(r["v"]) for r in teach])
    w0 = np.array([float(r["omega"]) for r in teach])
    np.testing.assert_allclose(v, v0, rtol=0, atol=ATOL_V)
    np.testing.assert_allclose(w, w0, rtol=0, atol=ATOL_OMEGA)
    e = np.array([float(r["feature_error_px"]) for r in rows])
    e0 = np.array([float(r["feature_error_px"]) for r in teach])
    np.testing.assert_allclose(e, e0, rtol=0, atol=ATOL_ERR_PX)
    np.testing.assert_allclose([float(r["t"]) for r in rows], np.arange(len(rows)) / 20.0, atol=1e-9)
