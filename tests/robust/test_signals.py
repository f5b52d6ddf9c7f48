"""SIGINT and SIGTERM at random moments of teach and replay, and kill -9.

Each interrupted run must end with exit code 130 (SIGINT) or 143 (SIGTERM) — none swallowed —
and leave a valid ``summary.json`` (``"status": "done"``, interrupted), a playable
``video.mp4``, whole log rows and a last zero command. A run killed with SIGKILL leaves whole
rows and never a stale success.

The moments are drawn (seeded) uniformly over the duration of an uninterrupted run of the same
command. ``make test`` runs ``VSERVO_SIGNAL_TRIALS`` (default 5) moments per command and
signal; the issue's 50 are ``VSERVO_SIGNAL_TRIALS=50``.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from _robust import vservo

pytestmark = pytest.mark.render

TRIALS = int(os.environ.get("VSERVO_SIGNAL_TRIALS", "5"))
#: the moments are drawn over this fraction of an uninterrupted run (the machine's load varies)
SPAN = 0.7
#: a short teach run: the default scene, 20 servo steps after the approach (~110 steps)
TEACH = ["teach", "--scene", "default", "--max-steps", "20", "--save-frames", "--json"]


class _Late:
    """Signals that reach the test after the command returned (not the command's to handle)."""

    def __init__(self):
        self.count = 0

    def __call__(self, signum, frame):
        self.count += 1

    def __enter__(self):
        self._old = {s: signal.signal(s, self) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)


def _interrupted(argv, delay: float, sig: int):
    """Run ``vservo argv`` in-process with ``sig`` sent to this process after ``delay`` s.

    Returns ``(rc, stdout, stderr, delivered)``; ``delivered`` is False when the run ended
    before the signal was sent, or the signal reached the test after the command returned.
    """
    sent: list[float] = []

    def fire():
        sent.append(time.perf_counter())
        os.kill(os.getpid(), sig)

    with _Late() as late:
        timer = threading.Timer(delay, fire)
        timer.start()
        rc, out, err = vservo(*argv)
        timer.cancel()
        timer.join()
        time.sleep(0.01)  # a signal sent at the very end is handled here
    return rc, out, err, bool(sent) and late.count == 0


def _rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        return list(csv.reader(f))


def _check_folder(out: Path, sig: int, command: str) -> dict:
    """The run folder of an interrupted run; returns what was found."""
    if not out.exists() or not (out / "summary.json").exists():
        # interrupted before the run folder was made: nothing may have been written
        assert not (out / "log.csv").exists()
        return {"folder": False}
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "done", s
    rows = _rows(out / "log.csv") if (out / "log.csv").exists() else [[]]
    header, body = rows[0], rows[1:]
    assert all(len(r) == len(header) for r in body), "a torn row"
    found = {"folder": True, "rows": len(body), "video_frames": 0, "during_run": True}
    if s.get("stop_rule") == "interrupted":
        assert s["interrupted"] is True and s.get("converged", False) is False, s
        assert signal.Signals(sig).name in s["reason"], s
        if command == "teach" and body:  # the last command, stop, is the last row
            last = dict(zip(header, body[-1]))
            assert last["phase"] == "stop" and float(last["v"]) == 0.0 and float(last["omega"]) == 0.0, last
        if s.get("final_command"):
            assert s["final_command"] == [0.0, 0.0], s
        if command == "replay" and body:
            assert s["final_command"] == [0.0, 0.0], s
    else:  # the signal came during the cleanup of a finished run: its result stands, whole
        found["during_run"] = False
        n = s["steps"] if command == "teach" else s["frames"]
        assert n == len(body), s
    video = out / "video.mp4"
    if video.exists():
        cap = cv2.VideoCapture(str(video))
        assert cap.isOpened(), "video.mp4 does not open"
        n = 0
        while cap.read()[0]:
            n += 1
        cap.release()
        assert n >= 1, "video.mp4 has no frame"
        found["video_frames"] = n
    for p in out.glob("*.png"):
        assert cv2.imread(str(p)) is not None, f"{p.name} is truncated"
    assert not list(out.glob(".*.tmp")), "a temporary file was left"
    return found


@pytest.fixture(scope="module")
def teach_run(tmp_path_factory):
    """An uninterrupted short teach run: its duration and its frames (the replay input)."""
    base = tmp_path_factory.mktemp("signals")
    times = []
    for k in range(2):  # the second run is warm (the first pays for the renderer's start-up)
        out = base / f"teach{k}"
        t0 = time.perf_counter()
        rc, doc, err = vservo(*TEACH, "--out", out)
        assert rc in (0, 1), err
        times.append(time.perf_counter() - t0)
    return out, min(times)


def _replay_argv(teach: Path) -> list[str]:
    return [
        "replay",
        str(teach / "frames"),
        "--reference",
        str(teach / "reference.png"),
        "--camera",
        str(teach / "camera.yaml"),
        "--config",
        str(teach / "config.toml"),
        "--json",
    ]


@pytest.fixture(scope="module")
def replay_setup(teach_run, tmp_path_factory):
    teach, _ = teach_run
    from vservo.scenes import load_scene
    from vservo.vision import save_camera

    save_camera(load_scene("default").camera, teach / "camera.yaml")
    base = tmp_path_factory.mktemp("signals")
    times = []
    for k in range(2):
        t0 = time.perf_counter()
        rc, _, err = vservo(*_replay_argv(teach), "--out", base / f"replay{k}")
        assert rc == 0, err
        times.append(time.perf_counter() - t0)
    return _replay_argv(teach), min(times)


def _random_trials(command: str, argv: list[str], duration: float, sig: int, out_dir: Path, seed: int) -> None:
    """``TRIALS`` runs of ``argv`` interrupted by ``sig`` at moments drawn over ``SPAN * duration``."""
    delays = np.random.default_rng(seed).uniform(0.0, SPAN * duration, TRIALS)
    swallowed, late = [], 0
    for j, delay in enumerate(delays):
        out = out_dir / f"{command}{j}"
        rc, _, err, delivered = _interrupted([*argv, "--out", out], float(delay), sig)
        if not delivered:
            late += 1
            continue
        if rc != 128 + sig:
            swallowed.append((float(delay), rc, err[-300:]))
            continue
        assert "Traceback" not in err, err
        _check_folder(out, sig, command)
    name = signal.Signals(sig).name
    print(f"{command} {name}: {TRIALS - late} of {TRIALS} delivered during the run, {len(swallowed)} swallowed")
    assert swallowed == [], f"{len(swallowed)} of {TRIALS} interrupts swallowed: {swallowed}"
    assert late < TRIALS, "every signal came after the run: the moments are wrong"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_teach_interrupted_at_random_moments(teach_run, tmp_path, sig):
    _random_trials("teach", TEACH, teach_run[1], sig, tmp_path, 1000 + sig)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_replay_interrupted_at_random_moments(replay_setup, tmp_path, sig):
    argv, duration = replay_setup
    _random_trials("replay", argv, duration, sig, tmp_path, 2000 + sig)


def test_kill_9_leaves_whole_rows_and_no_stale_success(teach_run, tmp_path):
    """SIGKILL cannot be handled: what is on disk must still be consistent."""
    _, duration = teach_run
    rng = np.random.default_rng(9)
    for j, delay in enumerate(rng.uniform(2.0, 2.0 + 0.8 * duration, max(2, TRIALS // 2))):
        out = tmp_path / f"k{j}"
        proc = subprocess.Popen(
            [sys.executable, "-m", "vservo.servo.app.cli", *TEACH, "--out", str(out)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            proc.wait(timeout=float(delay))
        except subprocess.TimeoutExpired:
            proc.kill()
        proc.wait(timeout=60)
        if not (out / "summary.json").exists():
            assert not (out / "log.csv").exists()
            continue
        s = json.loads((out / "summary.json").read_text())  # never a torn summary
        rows = _rows(out / "log.csv") if (out / "log.csv").exists() else [[]]
        assert all(len(r) == len(rows[0]) for r in rows[1:]), "a torn row"
        if s["status"] == "running":  # killed mid-run: no claim of success
            assert s["converged"] is False, s
        else:  # finished before the kill (or killed while drawing the plots): this run's result
            assert s["status"] == "done" and s["steps"] == len(rows) - 1, s


def _interrupt_after_rows(argv, out: Path, rows: int, sig: int):
    """Run ``vservo argv`` in-process and send ``sig`` once ``out/log.csv`` has ``rows`` rows."""
    stop = threading.Event()

    def watch():
        while not stop.is_set():
            log = out / "log.csv"
            if log.exists() and log.read_bytes().count(b"\n") > rows:
                os.kill(os.getpid(), sig)
                return
            time.sleep(0.02)

    with _Late():
        t = threading.Thread(target=watch, daemon=True)
        t.start()
        rc, doc, err = vservo(*argv)
        stop.set()
        t.join()
        time.sleep(0.01)
    return rc, doc, err


def test_rerun_into_an_interrupted_folder_needs_force_and_leaves_no_stale_file(tmp_path):
    out = tmp_path / "again"
    rc, _, err = _interrupt_after_rows([*TEACH, "--out", out], out, 30, signal.SIGINT)
    assert rc == 130, err
    old = json.loads((out / "summary.json").read_text())
    assert old["stop_rule"] == "interrupted" and old["status"] == "done"
    (out / "notes.txt").write_text("mine")
    rc, _, err = vservo(*TEACH, "--out", out)
    assert rc == 2 and "not empty" in err and "--force" in err
    rc, doc, err = vservo(*TEACH, "--out", out, "--force")
    assert rc in (0, 1), err
    s = json.loads(doc)
    assert s["status"] == "done" and s["stop_rule"] != "interrupted" and (out / "notes.txt").read_text() == "mine"
    frames = sorted(p.name for p in (out / "frames").iterdir())
    assert frames == [f"frame_{j:06d}.png" for j in range(len(frames))]  # no stale frame after the last
    rows = _rows(out / "log.csv")
    assert len(rows) - 1 == s["steps"]


def test_sigterm_in_a_separate_process_is_143_with_a_playable_video(tmp_path):
    """The console script itself: SIGTERM from outside (a supervisor, ``kill``)."""
    out = tmp_path / "term"
    proc = subprocess.Popen(
        [sys.executable, "-m", "vservo.servo.app.cli", *TEACH, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    t0 = time.time()
    while time.time() - t0 < 300 and proc.poll() is None:
        log = out / "log.csv"
        if log.exists() and log.read_bytes().count(b"\n") > 40:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    doc, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    assert json.loads(doc)["stop_rule"] == "interrupted"
    found = _check_folder(out, signal.SIGTERM, "teach")
    assert found["during_run"] and found["video_frames"] == found["rows"] - 1  # every step but the stop row


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_a_step_is_recorded_keeps_its_video_frame(tmp_path, monkeypatch, sig):
    """A signal between a step's log row and its video frame (seen in CI: 41 rows, 40 frames).

    The signal is sent from inside the video writer, before the frame is written: the step's
    recording is deferred, so its frame is written and the run ends at the next step's check.
    """
    from vservo.servo.app import _runfolder

    write = _runfolder.VideoOut.write
    calls = [0]

    def write_then_signalled(self, bgr):
        calls[0] += 1
        if calls[0] == 8:
            os.kill(os.getpid(), sig)  # the handler runs here, in the main thread, before the write
        write(self, bgr)

    monkeypatch.setattr(_runfolder.VideoOut, "write", write_then_signalled)
    out = tmp_path / "mid"
    with _Late() as late:
        rc, doc, err = vservo(*TEACH, "--out", out)
        time.sleep(0.01)
    assert late.count == 0 and rc == 128 + sig, err
    assert json.loads(doc)["stop_rule"] == "interrupted"
    found = _check_folder(out, sig, "teach")
    assert found["during_run"] and found["rows"] == 9  # the 8 steps recorded and the stop row
    assert found["video_frames"] == found["rows"] - 1
