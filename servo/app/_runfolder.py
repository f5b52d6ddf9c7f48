"""Run folders: ``log.csv`` flushed row by row, ``summary.json``, ``config.toml``, video, frames.

A run that fails midway keeps what it wrote: the log is flushed after every row and the
summary is rewritten at the end whatever happened (with ``"interrupted": true`` on SIGINT).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import cv2
import numpy as np
import tomli_w

from ._cliutil import to_jsonable

__all__ = ["CsvLog", "RunFolder", "VideoOut", "read_log"]


class CsvLog:
    """A CSV log with a fixed header, flushed after every row."""

    def __init__(self, path: Path | None, columns: list[str]):
        """``path`` None: count the rows, write nothing (a run without outputs)."""
        self.path = Path(path) if path is not None else None
        self.columns = list(columns)
        self.rows = 0
        self._f = None
        if self.path is not None:
            self._f = open(self.path, "w", newline="")  # noqa: SIM115 (closed by close(); a log lives across steps)
            self._w = csv.writer(self._f)
            self._w.writerow(self.columns)
            self._f.flush()

    def write(self, row: dict) -> None:
        self.write_many([row])

    def write_many(self, rows: list[dict]) -> None:
        """Several rows (one step's), flushed once."""
        if self._f is not None:
            self._w.writerows([_cell(r.get(c)) for c in self.columns] for r in rows)
            self._f.flush()
        self.rows += len(rows)

    def close(self) -> None:
        if self._f is not None and not self._f.closed:
            self._f.close()


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        return "nan" if not math.isfinite(v) else repr(float(v))
    if isinstance(v, (np.integer,)):
        return str(int(v))
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    return str(v)


def read_log(path) -> dict[str, np.ndarray]:
    """A log as columns: numeric columns as float arrays, the others as string arrays."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return {}
    header, body = rows[0], rows[1:]
    out = {}
    for j, name in enumerate(header):
        col = [r[j] if j < len(r) else "" for r in body]
        try:
            out[name] = np.array([float(c) if c != "" else np.nan for c in col])
        except ValueError:
            out[name] = np.array(col)
    return out


class VideoOut:
    """An mp4v video written frame by frame (BGR uint8); opened at the first frame."""

    def __init__(self, path: Path, fps: float):
        self.path = Path(path)
        self.fps = float(fps)
        self._w: cv2.VideoWriter | None = None
        self.frames = 0

    def write(self, bgr: np.ndarray) -> None:
        if self._w is None:
            h, w = bgr.shape[:2]
            fourcc = cv2.VideoWriter.fourcc(*"mp4v")
            self._w = cv2.VideoWriter(str(self.path), fourcc, self.fps, (w, h))
            if not self._w.isOpened():
                raise OSError(f"cannot open video writer for {self.path}")
        self._w.write(bgr)
        self.frames += 1

    def close(self) -> None:
        if self._w is not None:
            self._w.release()
            self._w = None


class RunFolder:
    """The output folder of a run."""

    def __init__(self, path, overwrite_ok: bool = True):
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise ValueError(f"--out: {self.path} exists and is not a folder")
        self.path.mkdir(parents=True, exist_ok=True)
        self.outputs: dict[str, str] = {}

    def file(self, name: str, key: str | None = None) -> Path:
        p = self.path / name
        if key:
            self.outputs[key] = str(p)
        return p

    def write_json(self, name: str, obj, key: str | None = None) -> Path:
        p = self.file(name, key)
        tmp = p.with_suffix(p.suffix + ".tmp")
        tmp.write_text(json.dumps(to_jsonable(obj), indent=2))
        tmp.replace(p)
        return p

    def write_summary(self, summary: dict) -> dict:
        """Attach the outputs written so far to ``summary`` and write ``summary.json`` (atomically)."""
        summary["outputs"] = dict(self.outputs)
        summary["outputs"]["summary"] = str(self.file("summary.json"))
        self.write_json("summary.json", summary, "summary")
        return summary

    def write_toml(self, name: str, obj: dict, key: str | None = None) -> Path:
        p = self.file(name, key)
        p.write_text(tomli_w.dumps(_toml_clean(obj)))
        return p


def _toml_clean(obj):
    """TOML has no null or NaN-safe arrays of mixed types: drop None, convert numpy."""
    if isinstance(obj, dict):
        return {str(k): _toml_clean(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [_toml_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _toml_clean(obj.tolist())
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj
