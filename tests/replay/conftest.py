"""Shared fixtures of the replay tests: the shipped sample, its frames, one teach run (rendered)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from _replaytools import SAMPLE, sample_args, vservo, write_pngs


@pytest.fixture(scope="session")
def sample() -> Path:
    return SAMPLE


@pytest.fixture(scope="session")
def sample_frames() -> list[np.ndarray]:
    """The first 12 frames of the sample video, decoded (RGB)."""
    cap = cv2.VideoCapture(str(SAMPLE / "servo.mp4"))
    frames = []
    while len(frames) < 12:
        ok, bgr = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    cap.release()
    assert len(frames) == 12
    return frames


@pytest.fixture(scope="session")
def frames_dir(tmp_path_factory, sample_frames) -> Path:
    """The 12 decoded sample frames as lossless PNGs."""
    return write_pngs(tmp_path_factory.mktemp("frames") / "frames", sample_frames)


@pytest.fixture(scope="session")
def folder_replay(tmp_path_factory, frames_dir, sample) -> Path:
    """Replay of ``frames_dir`` with the sample's calibration and config (the lossless baseline)."""
    out = tmp_path_factory.mktemp("folder_replay")
    rc, _, err = vservo(
        "replay",
        frames_dir,
        *sample_args(sample),
        "--out",
        out,
        "--no-video",
        "--no-plots",
        "--json",
    )
    assert rc == 0, err
    return out


@pytest.fixture(scope="session")
def teach_run(tmp_path_factory, gl) -> Path:
    """One short rendered teach run with its servo-phase frames saved (shared by the render tests)."""
    out = tmp_path_factory.mktemp("teach") / "run"
    rc, _, err = vservo(
        "teach", "--scene", "default", "--out", out, "--save-frames", "--no-video", "--max-steps", "30", "--json"
    )
    assert rc in (0, 1), err  # 1: not converged within 30 steps
    n_frames = len(list((out / "frames").glob("frame_*.png")))
    n_servo = sum(1 for line in (out / "log.csv").read_text().splitlines()[1:] if ",servo," in line)
    assert n_frames == n_servo and 10 <= n_frames <= 30
    return out
