"""Helpers of the replay tests (a module name of its own: every test folder has a conftest, and
``from conftest import`` picks whichever was imported first)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
from _clitools import read_rows, vservo  # noqa: F401  (re-exported to the tests)

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "data" / "sample"


def sample_args(sample) -> list:
    """``--reference``, ``--camera`` and ``--config`` of the shipped sample (data/sample)."""
    return [
        "--reference",
        sample / "reference.png",
        "--camera",
        sample / "camera.yaml",
        "--config",
        sample / "config.toml",
    ]


def summary(out_dir) -> dict:
    return json.loads((Path(out_dir) / "summary.json").read_text())


def write_pngs(folder: Path, frames_rgb, names=None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for j, rgb in enumerate(frames_rgb):
        name = names[j] if names else f"frame_{j:06d}.png"
        cv2.imwrite(str(folder / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return folder
