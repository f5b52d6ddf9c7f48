"""Helpers of the live tests (a module name of its own: every test folder has a conftest)."""

from __future__ import annotations

import json
from pathlib import Path

from _clitools import read_rows, vservo  # noqa: F401  (re-exported to the tests)

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "data" / "sample"
DOCK = ROOT / "data" / "targets" / "dock.toml"
#: frames of the sample video used by the live tests (20 fps: one second), from FIRST_FRAME on:
#: the robot is then well inside the standoff (live servos at once, as replay does)
N_FRAMES, FIRST_FRAME = 20, 20


def json_lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.strip()]
