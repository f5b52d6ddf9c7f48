"""Reading paths and trajectories from CSV and TOML files (validated at the boundary)."""

from __future__ import annotations

import csv
import math
import tomllib
from pathlib import Path as FsPath

import numpy as np

from ._paths import SplinePath

__all__ = ["read_csv_columns", "load_path_csv", "load_path_toml", "load_path"]


def read_csv_columns(file, required: tuple[str, ...], optional: tuple[str, ...] = (), min_rows: int = 2) -> dict:
    """Read numeric columns of a CSV file with a header row.

    Parameters
    ----------
    file : str or os.PathLike
        CSV file (header row, then one sample per row). Extra columns are ignored.
    required, optional : tuple of str
        Column names (case-insensitive, surrounding spaces ignored).
    min_rows : int
        Minimum number of data rows.

    Returns
    -------
    dict
        Column name -> float array (N,), for every required column and the optional ones present.

    Raises
    ------
    ValueError
        Naming the file, the column and the row (1-based, header = row 1) of the problem.
    """
    f = FsPath(file)
    try:
        text = f.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ValueError(f"{f}: cannot read file ({exc.strerror or exc})") from None
    numbered = [
        (i, line)
        for i, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    rows = list(csv.reader(line for _, line in numbered))
    lineno = [i for i, _ in numbered]
    if not rows:
        raise ValueError(f"{f}: empty file, expected a header row with columns {', '.join(required)}")
    header = [h.strip().lower() for h in rows[0]]
    missing = [c for c in required if c not in header]
    if missing:
        raise ValueError(f"{f}: missing column {missing[0]!r} in header {rows[0]!r} (expected {', '.join(required)})")
    want = [c for c in (*required, *optional) if c in header]
    idx = {c: header.index(c) for c in want}
    data: dict[str, list] = {c: [] for c in want}
    for r, row in zip(lineno[1:], rows[1:]):
        for c in want:
            j = idx[c]
            cell = row[j].strip() if j < len(row) else ""
            try:
                val = float(cell)
            except ValueError:
                raise ValueError(f"{f}: row {r}, column {c!r}: expected a number, got {cell!r}") from None
            if not math.isfinite(val):
                raise ValueError(f"{f}: row {r}, column {c!r}: expected a finite number, got {cell!r}")
            data[c].append(val)
    data_lines = np.asarray(lineno[1:], dtype=int)
    n = len(rows) - 1
    if n < min_rows:
        raise ValueError(f"{f}: expected at least {min_rows} data rows, got {n}")
    out = {c: np.asarray(v, dtype=float) for c, v in data.items()}
    out["_line"] = data_lines  # file line number of each data row (1-based)
    return out


def load_path_csv(file, bc_type="natural") -> SplinePath:
    """Path from a CSV of dense samples ``x,y`` (optional ``u``), fitted by a C² spline.

    Parameters
    ----------
    file : str or os.PathLike
        CSV with header; columns ``x`` [m], ``y`` [m] and optionally ``u`` (strictly
        increasing). Without ``u`` the parameter is the cumulative chord length [m].
    bc_type : str
        Spline boundary condition (see :class:`SplinePath`).

    Raises
    ------
    ValueError
        Bad file, column, value, non-increasing ``u`` or repeated points (file, column and
        row named).
    """
    cols = read_csv_columns(file, ("x", "y"), ("u",), min_rows=2)
    P = np.column_stack([cols["x"], cols["y"]])
    if "u" in cols:
        u = cols["u"]
        bad = np.flatnonzero(~(np.diff(u) > 0))
        if bad.size:
            r = cols["_line"][bad[0] + 1]
            raise ValueError(
                f"{file}: row {r}, column 'u': expected strictly increasing values, got {u[bad[0] + 1]!r} after {u[bad[0]]!r}"
            )
        return SplinePath(P, u=u, bc_type=bc_type)
    chord = np.hypot(*np.diff(P, axis=0).T)
    bad = np.flatnonzero(chord <= 1e-12)
    if bad.size:
        r = cols["_line"][bad[0] + 1]
        raise ValueError(
            f"{file}: row {r}, columns 'x','y': point repeats the previous row (chord-length parameter needs distinct points)"
        )
    return SplinePath(P, bc_type=bc_type)


def load_path_toml(file) -> SplinePath:
    """Path from a TOML file with ``waypoints = [[x, y], ...]`` (and optional ``u = [...]``,
    ``bc_type = "natural"``), fitted by a C² interpolating spline."""
    f = FsPath(file)
    try:
        cfg = tomllib.loads(f.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{f}: cannot read file ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{f}: invalid TOML ({exc})") from None
    if "waypoints" not in cfg:
        raise ValueError(f"{f}: missing key 'waypoints' (expected [[x, y], ...] in metres)")
    try:
        P = np.asarray(cfg["waypoints"], dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{f}: 'waypoints': expected a list of [x, y] number pairs") from None
    if P.ndim != 2 or P.shape[1] != 2 or P.shape[0] < 2:
        raise ValueError(f"{f}: 'waypoints': expected at least 2 [x, y] pairs, got shape {P.shape}")
    try:
        return SplinePath(P, u=cfg.get("u"), bc_type=cfg.get("bc_type", "natural"))
    except ValueError as exc:
        raise ValueError(f"{f}: {exc}") from None


def load_path(file) -> SplinePath:
    """:func:`load_path_toml` for ``*.toml``, else :func:`load_path_csv`."""
    return load_path_toml(file) if str(file).lower().endswith(".toml") else load_path_csv(file)
