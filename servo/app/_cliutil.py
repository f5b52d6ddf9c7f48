"""Shared pieces of the command line: user errors, pose parsing, JSON output, logging."""

from __future__ import annotations

import json
import logging
import math
import sys
from pathlib import Path

import numpy as np

log = logging.getLogger("vservo")

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class UserError(Exception):
    """Bad input from the user: printed as one line, exit code 2, no traceback."""


def parse_pose(text: str, name: str = "--pose") -> tuple[float, float, float]:
    """Parse ``x,y,phi_deg`` into (x [m], y [m], phi [rad])."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        if len(parts) != 3:
            raise ValueError
        x, y, phi_deg = (float(p) for p in parts)
    except ValueError:
        raise UserError(f"{name}: expected 'x,y,phi_deg' (three numbers), got {text!r}") from None
    if not all(math.isfinite(v) for v in (x, y, phi_deg)):
        raise UserError(f"{name}: expected finite numbers, got {text!r}")
    return x, y, math.radians(phi_deg)


def parse_size(text: str, name: str = "--size") -> tuple[int, int]:
    """Parse ``WxH`` into (width, height) in pixels."""
    try:
        w, h = (int(p) for p in str(text).lower().split("x"))
        if w <= 0 or h <= 0 or w > 8192 or h > 8192:
            raise ValueError
    except ValueError:
        raise UserError(f"{name}: expected WIDTHxHEIGHT in pixels (e.g. 640x480), got {text!r}") from None
    return w, h


def to_jsonable(obj):
    """numpy arrays and scalars, Paths and tuples to plain JSON types; NaN/inf to null."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def emit_json(obj) -> None:
    """Write exactly one JSON object to standard output."""
    sys.stdout.write(json.dumps(to_jsonable(obj), indent=2) + "\n")
    sys.stdout.flush()


def setup_logging(verbose: bool = False) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(message)s",
        stream=sys.stderr,
    )
    logging.getLogger("OpenGL").setLevel(logging.WARNING)  # "No OpenGL_accelerate module loaded"
    logging.getLogger("trimesh").setLevel(logging.WARNING)


def add_json_flag(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
