"""Helpers of the live tests (a module name of its own: every test folder has a conftest)."""

from __future__ import annotations

import contextlib
import csv
import io
import json
from pathlib import Path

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
