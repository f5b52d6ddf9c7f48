"""Run folders: ``log.csv`` flushed row by row, ``summary.json``, ``config.toml``, video, frames.

Nothing lost, nothing stale, nothing of the user's overwritten:

- a folder that is not empty is refused unless ``--force``, which removes what the command
  writes (:data:`TEACH_OUTPUTS`, :data:`REPLAY_OUTPUTS` and the outputs the previous run listed
  in its ``summary.json``), and only that (:func:`prepare_run_folder`);
- ``summary.json`` is written first with ``"status": "running"`` and replaced at the end with
  ``"status": "done"``, so no kill leaves an earlier run's success beside a new log;
- each step's log rows are written with one ``write`` system call (no torn row after kill -9)
  and flushed; JSON, TOML and plots are written to a temporary file and renamed (atomic).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
from pathlib import Path

import cv2
import numpy as np
import tomli_w

from ._cliutil import UserError, to_jsonable

__all__ = [
    "CsvLog",
    "RunFolder",
    "VideoOut",
    "read_log",
    "prepare_run_folder",
    "write_atomic",
    "fresh_folder",
    "finish_failed",
    "TEACH_OUTPUTS",
    "GOAL_OUTPUTS",
    "REPLAY_OUTPUTS",
]

#: what ``teach`` writes into its folder (``--force`` removes these, and only these)
TEACH_OUTPUTS = (
    "log.csv",
    "features.csv",
    "summary.json",
    "config.toml",
    "reference.png",
    "video.mp4",
    "planned_path.csv",
    "path.png",
    "error.png",
    "commands.png",
    "features.png",
    "run.mcap",
    "frames/",
)
#: what ``teach --target`` writes into its goal folder
GOAL_OUTPUTS = ("reference.png", "camera.yaml", "target.toml", "config.toml")
#: what ``replay`` writes into its folder
REPLAY_OUTPUTS = ("log.csv", "summary.json", "video.mp4", "replay.png", "run.mcap")


def write_atomic(path, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename:
    a reader (or a kill) sees the old file or the new one, never a part. An exception on the
    way (SIGINT or SIGTERM raise one from the CLI's guard, at any byte code) removes the
    temporary file before it goes on: only ``kill -9`` can leave one (``prepare_run_folder``
    clears it)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


def prepare_run_folder(path, force: bool, outputs: tuple[str, ...], name: str = "--out", create: bool = False) -> Path:
    """Make ``path`` ready for a run: new, empty, or (``force``) cleared of what the command writes.

    A non-empty folder without ``force`` raises :class:`UserError` listing a few entries. With
    ``force``, removes ``outputs`` (names; ``"frames/"`` a folder of ``frame_*.png``) and the
    files the previous run listed under ``outputs`` in its ``summary.json`` when they are inside
    the folder; anything else stays.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f"{name} {p}: is a file, expected a folder", name)
    if p.is_dir():
        entries = sorted(e.name for e in p.iterdir())
        if entries and not force:
            shown = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
            raise UserError(
                f"{name} {p}: folder is not empty ({shown}); use --force to replace a previous run's outputs "
                "there (and only those), or give a new folder",
                name,
            )
        if entries:
            _clear(p, outputs)
    if create:
        p.mkdir(parents=True, exist_ok=True)
    return p


def fresh_folder(path) -> Path:
    """``path`` if it does not exist, else the first of ``path-2``, ``path-3``, ... that does not."""
    p = Path(path)
    k = 2
    while p.exists():
        p = Path(f"{path}-{k}")
        k += 1
    return p


def finish_failed(path, exc: BaseException) -> None:
    """Replace a ``"running"`` summary left by a run that raised (or write one, if the run was cut
    before its first summary): ``"done"``, not converged, and why (``stop_rule = "interrupted"``
    for SIGINT / SIGTERM, else ``error``)."""
    p = Path(path) / "summary.json"
    if not p.exists():  # cut before the first summary: one is written if the run wrote anything
        if not p.parent.is_dir() or not any(p.parent.iterdir()):
            return
        doc: dict = {"status": "running", "converged": False}
    else:
        try:
            doc = json.loads(p.read_text())
        except (OSError, ValueError):
            return
    if not isinstance(doc, dict) or doc.get("status") != "running":
        return
    doc.update(status="done", converged=False)
    if isinstance(exc, KeyboardInterrupt):
        import signal

        name = signal.Signals(getattr(exc, "signum", signal.SIGINT)).name
        doc.update(stop_rule="interrupted", interrupted=True, reason=f"interrupted ({name})")
    else:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        doc["error"] = f"{type(exc).__name__}: {msg}"
    write_atomic(p, json.dumps(to_jsonable(doc), indent=2))


def _clear(p: Path, outputs: tuple[str, ...]) -> None:
    names = {o.rstrip("/") for o in outputs}
    try:
        prev = json.loads((p / "summary.json").read_text()).get("outputs", {})
        for f in prev.values() if isinstance(prev, dict) else ():
            q = Path(str(f))
            if q.parent.resolve() == p.resolve():
                names.add(q.name)
    except (OSError, ValueError, AttributeError):
        pass
    for n in names:
        q = p / n
        if q.is_dir() and not q.is_symlink():
            for f in q.glob("frame_*.png"):
                f.unlink()
            with_other = any(q.iterdir())
            if not with_other:
                q.rmdir()
        elif q.exists() or q.is_symlink():
            q.unlink()
    for q in p.glob(".*.tmp"):  # temporary files of a killed run
        q.unlink()


class CsvLog:
    """A CSV log with a fixed header; each call's rows reach the file in one ``write`` system call.

    Unbuffered: a process killed at any moment (even ``kill -9``) leaves whole rows only.
    ``path`` None: count the rows, write nothing (a run without outputs).
    """

    def __init__(self, path: Path | None, columns: list[str]):
        self.path = Path(path) if path is not None else None
        self.columns = list(columns)
        self.rows = 0
        self._fd: int | None = None
        self._open = True
        if self.path is not None:
            self._fd = os.open(str(self.path), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            self._write([self.columns])

    def _write(self, rows) -> None:
        if not self._open:
            raise ValueError(f"{self.path}: log is closed")
        if self._fd is None:
            return
        buf = io.StringIO()
        csv.writer(buf).writerows(rows)
        data = buf.getvalue().encode()
        while data:  # a regular file takes it whole; a short write is finished, never interleaved
            n = os.write(self._fd, data)
            data = data[n:]

    def write(self, row: dict) -> None:
        self.write_many([row])

    def write_many(self, rows: list[dict]) -> None:
        """Several rows (one step's), written at once."""
        self._write([_cell(r.get(c)) for c in self.columns] for r in rows)
        self.rows += len(rows)

    @property
    def closed(self) -> bool:
        return not self._open

    def close(self) -> None:
        self._open = False
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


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
            writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter.fourcc(*"mp4v"), self.fps, (w, h))
            if not writer.isOpened():
                raise OSError(f"cannot open video writer for {self.path}")
            self._w = writer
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
        return write_atomic(p, json.dumps(to_jsonable(obj), indent=2))

    def write_summary(self, summary: dict, status: str | None = None) -> dict:
        """Attach the outputs written so far to ``summary`` and write ``summary.json`` (atomically).

        ``status``: ``"running"`` for the summary written at the start, ``"done"`` at the end;
        None keeps the summary's own ``"status"`` (``"done"`` if it has none).
        """
        if status is not None:
            summary["status"] = status
        summary.setdefault("status", "done")
        summary["outputs"] = dict(self.outputs)
        summary["outputs"]["summary"] = str(self.file("summary.json"))
        self.write_json("summary.json", summary, "summary")
        return summary

    def write_toml(self, name: str, obj: dict, key: str | None = None) -> Path:
        p = self.file(name, key)
        return write_atomic(p, tomli_w.dumps(_toml_clean(obj)))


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
