"""Shared fixtures of the live tests: a goal folder made from the shipped sample (no scene)."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest
from _livetools import DOCK, FIRST_FRAME, N_FRAMES, SAMPLE, read_rows, vservo


@pytest.fixture(scope="session")
def goal(tmp_path_factory) -> Path:
    """A goal folder from the sample's reference photo, the dock target file and the calibration."""
    out = tmp_path_factory.mktemp("goal") / "goal"
    rc, _, err = vservo(
        "teach", "--reference", SAMPLE / "reference.png", "--target", DOCK, "--camera", SAMPLE / "camera.yaml",
        "--out", out, "--json",
    )  # fmt: skip
    assert rc == 0, err
    return out


@pytest.fixture(scope="session")
def short_video(tmp_path_factory) -> Path:
    """N_FRAMES frames of the sample video from FIRST_FRAME, losslessly (FFV1 in .mkv), at 20 fps."""
    cap = cv2.VideoCapture(str(SAMPLE / "servo.mp4"))
    path = tmp_path_factory.mktemp("video") / "short.mkv"
    w = None
    for _ in range(FIRST_FRAME):
        assert cap.read()[0]
    for _ in range(N_FRAMES):
        ok, bgr = cap.read()
        assert ok
        if w is None:
            w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 20.0, (bgr.shape[1], bgr.shape[0]))
        w.write(bgr)
    w.release()
    cap.release()
    return path


@pytest.fixture(scope="session")
def replay_rows(tmp_path_factory, goal, short_video) -> list[dict]:
    """``vservo replay`` of the short video with the goal's config: the commands live must give."""
    out = tmp_path_factory.mktemp("replay") / "r"
    rc, _, err = vservo(
        "replay", short_video, "--reference", goal / "reference.png", "--config", goal / "config.toml",
        "--out", out, "--no-video", "--no-plots", "--json",
    )  # fmt: skip
    assert rc == 0, err
    rows = read_rows(out / "log.csv")
    assert len(rows) == N_FRAMES and {r["status"] for r in rows} == {"ok"}
    return rows
