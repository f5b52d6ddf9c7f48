"""Shared fixtures of the live tests: a goal folder made from the shipped sample (no scene)."""

from __future__ import annotations

import contextlib
import csv
import io
import json
from pathlib import Path

import cv2
import pytest

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "data" / "sample"
DOCK = ROOT / "data" / "targets" / "dock.toml"
#: frames of the sample video used by the live tests (20 fps: one second), from FIRST_FRAME on:
#: the robot is then well inside the standoff (live servos at once, as replay does)
N_FRAMES, FIRST_FRAME = 20, 20


def vservo(*args) -> tuple[int, str, str]:
    """Run ``vservo ARGS`` in-process: (exit code, stdout, stderr)."""
    from vservo.servo.app.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def read_rows(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def json_lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.strip()]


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
