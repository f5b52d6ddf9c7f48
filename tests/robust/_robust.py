"""Helpers of the robustness tests (a module name of its own: other test folders have a conftest)."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "data" / "sample"
SIM_EXAMPLE = ROOT / "data" / "sim" / "ibvs_4points.toml"
DEFAULT_SCENE = ROOT / "scenes" / "builtin" / "default.toml"


def vservo(*args) -> tuple[int, str, str]:
    """Run ``vservo ARGS`` in-process: (exit code, stdout, stderr)."""
    from vservo.servo.app.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()
