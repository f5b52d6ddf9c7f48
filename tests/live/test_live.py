"""``vservo live`` from a video file, to stdout and to UDP on 127.0.0.1; a stalling camera; SIGTERM;
exit codes; and the live loop closed on a simulated robot (approach, handoff, servo)."""

from __future__ import annotations

import json
import math
import queue
import signal
import socket
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import pytest
from _livetools import N_FRAMES, SAMPLE, json_lines, vservo

from vservo.servo.app import LiveOptions, run_live
from vservo.vision import Frame


def _same_commands(lines, rows):
    """Live's command lines against replay's log rows: the same floats, bit for bit."""
    assert len(lines) == len(rows)
    assert [ln["v"] for ln in lines] == [float(r["v"]) for r in rows]
    assert [ln["omega"] for ln in lines] == [float(r["omega"]) for r in rows]
    assert [ln["t"] for ln in lines] == [float(r["t"]) for r in rows]


def test_live_video_to_stdout_one_line_per_frame_as_replay(goal, short_video, replay_rows):
    rc, out, err = vservo("live", "--goal", goal, "--source", short_video, "--sink", "stdout")
    assert rc == 1, err  # the video ends before the goal is reached: ran, not converged
    lines = json_lines(out)
    summary = lines[-1]["summary"]
    cmds = lines[:-1]
    assert all(set(c) == {"t", "v", "omega", "status", "phase"} for c in cmds)
    # one line per frame, the commands of replay on the same frames; then the last zero command
    _same_commands(cmds[:N_FRAMES], replay_rows)
    assert [c["phase"] for c in cmds[:N_FRAMES]] == ["servo"] * N_FRAMES  # started near the goal
    assert cmds[N_FRAMES:] == [
        {"t": cmds[N_FRAMES - 1]["t"], "v": 0.0, "omega": 0.0, "status": "stop", "phase": "servo"}
    ]
    assert summary["frames"] == summary["frames_ok"] == N_FRAMES
    assert summary["converged"] is False and summary["stop_rule"] == "lost" and "end of the input" in summary["reason"]
    assert summary["outputs"] == {}
    assert summary["handoff"]["ready"] is True
    # the file plays at its own frame rate (20 fps): no faster than its duration
    assert summary["wall_time_s"] >= (N_FRAMES - 1) / 20.0


def test_live_video_to_udp_on_loopback(goal, short_video, replay_rows):
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    port = rx.getsockname()[1]
    try:
        rc, out, err = vservo(
            "live", "--goal", goal, "--source", short_video, "--sink", f"udp://127.0.0.1:{port}", "--json"
        )
        assert rc == 1, err
        rx.settimeout(0.5)
        grams = []
        with pytest.raises(TimeoutError):  # socket.timeout: all datagrams read
            while True:
                grams.append(rx.recv(65536))
    finally:
        rx.close()
    assert all(g.endswith(b"\n") and g.count(b"\n") == 1 for g in grams)  # one JSON line per datagram
    cmds = [json.loads(g) for g in grams]
    _same_commands(cmds[:N_FRAMES], replay_rows)
    assert len(cmds) == N_FRAMES + 1 and cmds[-1]["v"] == cmds[-1]["omega"] == 0.0
    summary = json.loads(out)  # --json with a UDP sink: stdout is exactly the summary
    assert summary["frames"] == N_FRAMES and summary["sink"] == f"udp://127.0.0.1:{port}"


class _RecordingSink:
    name = "test"

    def __init__(self):
        self.lines: list[tuple[float, dict]] = []

    def send(self, line: str) -> None:
        self.lines.append((time.monotonic(), json.loads(line)))

    def close(self) -> None:
        pass


def _sample_frames(n):
    cap = cv2.VideoCapture(str(SAMPLE / "servo.mp4"))
    out = []
    for _ in range(n):
        ok, bgr = cap.read()
        assert ok
        out.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    cap.release()
    return out


def test_a_stalling_camera_gets_a_zero_command_within_timeout_plus_one_frame(goal):
    period, timeout, n = 0.1, 0.3, 5
    images = _sample_frames(n)
    release = threading.Event()

    def camera():  # n frames at 10 fps, then the camera hangs (a stuck driver)
        for k, img in enumerate(images):
            yield Frame(k, f"{k * period:.6f}", k * period, img)
        release.wait(20)

    sink = _RecordingSink()
    try:
        res = run_live(
            LiveOptions(goal=goal, frames=camera(), paced=True, dt=period, timeout=timeout, sink_object=sink)
        )
    finally:
        release.set()
    statuses = [d["status"] for _, d in sink.lines]
    assert statuses[:n] == ["ok"] * n and statuses[n] == "stalled", statuses
    t_stall, stall = sink.lines[n]
    assert stall["v"] == stall["omega"] == 0.0
    # the stall is noticed --timeout after the last command, and within --timeout + one frame
    # period of when the next frame was due
    gap = t_stall - sink.lines[n - 1][0]
    assert timeout - 0.02 <= gap <= timeout + period, gap
    # frame k is due (paced) no later than the first command + k periods; when the loop kept up
    # with the camera, the zero command came within --timeout + one period of the missing frame
    due = sink.lines[0][0] + n * period
    if sink.lines[n - 1][0] <= due:
        assert t_stall - due <= timeout + period
    assert res.stop_rule == "timeout" and not res.converged and res.frames == n
    assert len(sink.lines) == n + 1  # after the zero command nothing else moves the robot


def test_sigterm_gets_a_last_zero_command_and_exit_143(goal):
    cmd = [sys.executable, "-m", "vservo.servo.app.cli", "live", "--goal", str(goal), "--source"]
    p = subprocess.Popen([*cmd, str(SAMPLE / "servo.mp4")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        got = [p.stdout.readline() for _ in range(3)]  # three frames' commands: the loop runs
        p.send_signal(signal.SIGTERM)
        rest, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    lines = json_lines("".join(got) + rest)
    assert p.returncode == 143, err
    summary = lines[-1]["summary"]
    last = lines[-2]
    assert last["v"] == last["omega"] == 0.0 and last["status"] == "interrupted"
    assert summary["interrupted"] is True and summary["stop_rule"] == "interrupted"
    assert summary["frames"] < 90  # stopped midway


@pytest.mark.parametrize(
    "args, msg",
    [
        (["--goal", "nowhere"], "--goal"),
        (["--sink", "udp://127.0.0.1:notaport"], "--sink"),
        (["--sink", "tcp://x:1"], "--sink"),
        (["--source", "no_such_video.mp4"], "--source"),
        (["--bag"], "--bag"),
        (["--timeout", "0"], "--timeout"),
    ],
)
def test_bad_input_is_exit_2_with_a_message(goal, short_video, tmp_path, args, msg):
    base = {"--goal": str(goal), "--source": str(short_video)}
    for k in ("--goal", "--source"):
        if k in args:
            base.pop(k)
    argv = [x for kv in base.items() for x in kv] + args
    rc, out, err = vservo("live", *argv)
    assert rc == 2 and msg in err and "Traceback" not in err, err
    assert out == ""  # no command was sent


def test_record_folder(goal, short_video, tmp_path, replay_rows):
    out = tmp_path / "rec"
    rc, stdout, err = vservo("live", "--goal", goal, "--source", short_video, "--record", out)
    assert rc == 1, err
    from _livetools import read_rows

    rows = read_rows(out / "log.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "done" and summary["frames"] == N_FRAMES
    assert json_lines(stdout)[-1]["summary"]["outputs"]["log"] == str(out / "log.csv")
    assert [float(r["v"]) for r in rows[:N_FRAMES]] == [float(r["v"]) for r in replay_rows]
    assert (out / "config.toml").read_bytes() == (goal / "config.toml").read_bytes()


class _SimRobot:
    """A simulated robot behind a camera and a command sink: each command line moves the
    rendered robot by one period and renders the next frame (in the loop's thread: GL)."""

    name = "sim"

    def __init__(self, scene, start, dt):
        from vservo.servo.app import SimWorld

        self.world = SimWorld(scene, start, dt, 0.0, np.random.default_rng(0))
        self.q: queue.Queue = queue.Queue()
        self.q.put(self.world.frame())
        self.lines: list[dict] = []

    def send(self, line: str) -> None:
        d = json.loads(line)
        self.lines.append(d)
        self.world.send(d["v"], d["omega"])
        self.q.put(self.world.frame())

    def frames(self):
        while True:
            yield self.q.get(timeout=60)

    def close(self) -> None:
        pass


@pytest.mark.render
def test_live_loop_on_a_simulated_robot_approaches_hands_off_and_converges(goal):
    """The goal folder of the photo (no scene); the robot 1 m away: approach (PnP fixes, path,
    profile, MPC), THE handoff, servo, converged; the true robot at the scene's goal."""
    from vservo.scenes import load_scene

    scene = load_scene("default")
    robot = _SimRobot(scene, (1.4, 0.25, math.radians(-8.0)), 0.05)
    res = run_live(LiveOptions(goal=goal, frames=robot.frames(), paced=False, dt=0.05, timeout=30, sink_object=robot))
    assert res.converged, res.reason
    assert [p["name"] for p in res.phases] == ["approach", "servo"] and res.phases[0]["steps"] > 10
    assert res.handoff["ready"] is True
    phases = [d["phase"] for d in robot.lines]
    assert phases == sorted(phases)  # approach lines, then servo lines ("approach" < "servo")
    q = robot.world.truth()
    assert math.hypot(q[0] - scene.goal[0], q[1] - scene.goal[1]) < 0.01
    assert abs(math.degrees(q[2] - scene.goal[2])) < 1.0
    assert robot.lines[-1]["v"] == robot.lines[-1]["omega"] == 0.0  # it stops at the goal
