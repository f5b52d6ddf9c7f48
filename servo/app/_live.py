r"""``vservo live``: THE run loop (:mod:`._loop`) with a real world — a camera in, a command sink out.

:class:`LiveWorld` is the third implementation of the World protocol (:mod:`._world`): frames
from OpenCV's ``VideoCapture`` (a device index, a video file, an RTSP/HTTP URL or a GStreamer
pipeline) read by a thread, commands out as one JSON line per frame
``{"t", "v", "omega", "status", "phase"}`` on standard output or as UDP datagrams, the clock of
the frames, no odometry (dead reckoning on the commands between fixes), no truth.

The world frame of a live run is the goal: its origin on the ground under the robot at the goal
pose, x forward, z up (:func:`._goal.goal_frame_pose`); the goal robot pose is (0, 0, 0).

Far from the goal (the first fix farther than ``standoff``): the approach — pose by PnP on the
target, planned path, time-optimal profile, MPC, dead reckoning between fixes — then THE handoff
(:func:`._loop.handoff`) and the servo; near it: the servo at once.

Safety:

- every frame gets exactly one command line; a frame the loop sends no command for (the
  converged frame, a safe stop, an unreadable frame, a frame without a fix before the
  approach) gets a zero command;
- no frame for ``timeout`` seconds: a zero command at once (status ``stalled``), then the run
  stops (``stop_rule = "timeout"``) unless frames come back within the hold (the servo's
  ``hold_steps`` periods);
- status ``lost``: the servo step itself commands zero (hold still) and stops after its hold
  (``stop_rule = "lost"``);
- SIGINT, SIGTERM: a last zero command (``status = "interrupted"``), then the summary; exit
  130 / 143;
- a command is never older than one frame: each line is computed from the newest frame (a live
  camera's older frames are dropped by the reader thread) and carries that frame's time ``t``.

A video file plays at its own frame rate (tests and demos): frames are handed to the loop no
sooner than their time in the file, and none is dropped, so the commands are those of
``vservo replay`` on the same file.
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from vservo.control import tracking_error
from vservo.vision import Camera, Frame, InputError, inv_T, open_source

from ._goal import Goal, goal_frame_pose, load_goal
from ._loop import Localizer, approach_phase, handoff, planar_pose, servo_phase
from ._pipeline import StepState, servo_step
from ._runfolder import CsvLog, RunFolder
from ._signals import Interrupted, Interrupts

__all__ = [
    "LOG_COLUMNS",
    "CaptureReader",
    "CommandSink",
    "LiveOptions",
    "LiveResult",
    "LiveWorld",
    "StdoutSink",
    "UdpSink",
    "open_capture",
    "parse_sink",
    "run_live",
]

#: seconds without a frame before the zero command (``--timeout`` default): a few frame periods
#: of a 10-30 fps camera, long enough not to trip on the jitter of a USB camera
DEFAULT_TIMEOUT_S = 0.5
#: the live loop's frame period [s] when the source does not tell its rate (a 20 fps camera)
DEFAULT_DT = 0.05

LOG_COLUMNS = [
    "frame",
    "t",
    "phase",
    "status",
    "v",
    "omega",
    "x_est",
    "y_est",
    "phi_est",
    "localized",
    "feature_error_px",
    "margin",
    "n_features",
    "stop_rule",
    "wall_s",
]


# =========================================================================== sinks
class CommandSink(Protocol):
    """Where the command lines go: ``send(line)`` (one JSON object, no newline), ``close()``."""

    name: str

    def send(self, line: str) -> None: ...

    def close(self) -> None: ...


class StdoutSink:
    """Commands as JSON lines on a text stream (standard output by default)."""

    name = "stdout"

    def __init__(self, stream=None):
        self.stream = stream if stream is not None else sys.stdout

    def send(self, line: str) -> None:
        self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        pass


class UdpSink:
    """Commands as UDP datagrams, one JSON line (UTF-8, newline-terminated) each."""

    def __init__(self, host: str, port: int):
        self.host, self.port = host, int(port)
        self.name = f"udp://{host}:{port}"
        self.sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, line: str) -> None:
        with contextlib.suppress(OSError):  # a receiver that is not there must not stop the robot's loop
            self.sock.sendto((line + "\n").encode(), (self.host, self.port))

    def close(self) -> None:
        self.sock.close()


def parse_sink(spec: str) -> CommandSink:
    """``stdout`` or ``udp://HOST:PORT`` -> a sink; ``InputError`` naming ``--sink`` otherwise."""
    if spec == "stdout":
        return StdoutSink()
    if spec.startswith("udp://"):
        rest = spec[len("udp://") :]
        host, _, port = rest.rpartition(":")
        host = host.strip("[]")
        try:
            p = int(port)
            if not host or not 0 < p < 65536:
                raise ValueError
        except ValueError:
            raise InputError(f"--sink: expected udp://HOST:PORT (port 1-65535), got {spec!r}") from None
        try:
            socket.getaddrinfo(host, p, type=socket.SOCK_DGRAM)
        except OSError as exc:
            raise InputError(f"--sink: cannot resolve host {host!r} ({exc})") from None
        return UdpSink(host, p)
    raise InputError(f"--sink: expected 'stdout' or 'udp://HOST:PORT', got {spec!r}")


# =========================================================================== camera source
_END = object()


class CaptureReader:
    """Frames of an iterable read by a thread; :meth:`get` waits for the next one.

    ``paced``: hand each frame over no sooner than its time ``t`` after the start (a video file
    playing at its own rate), and never drop one (the reader waits for the loop). Not paced (a
    live camera): keep only the newest frame, dropping older ones, so that a command is never
    computed from a stale frame.
    """

    def __init__(self, frames: Iterable[Frame], paced: bool, on_close: Callable | None = None):
        self.paced = paced
        self._q: queue.Queue = queue.Queue(maxsize=1)
        self._stop = threading.Event()
        self._on_close = on_close
        self.dropped = 0
        self.error: str | None = None
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, args=(iter(frames),), daemon=True, name="vservo-capture")
        self._thread.start()

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.05)
                return True
            except queue.Full:
                if not self.paced and item is not _END:  # a live camera: the newest frame wins
                    with contextlib.suppress(queue.Empty):
                        self._q.get_nowait()
                        self.dropped += 1
        return False

    def _run(self, it: Iterator[Frame]) -> None:
        try:
            for fr in it:
                if self._stop.is_set():
                    return
                if self.paced:
                    wait = self._t0 + fr.t - time.monotonic()
                    if wait > 0 and self._stop.wait(wait):
                        return
                if not self._put(fr):
                    return
        except Exception as exc:  # a camera that fails mid-run ends the stream; the loop stops safely
            self.error = f"{type(exc).__name__}: {exc}"
        self._put(_END)

    def get(self, timeout: float):
        """The next frame, :data:`_END` at the end, or None after ``timeout`` seconds without one."""
        try:
            return self._q.get(timeout=timeout)
        except queue.Empty:
            return None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        if self._on_close is not None:
            self._on_close()


def _is_device(spec: str) -> bool:
    return spec.isdigit()


def open_capture(spec: str, dt: float) -> tuple[Iterable[Frame], bool, float, Callable | None, dict]:
    """``(frames, paced, frame period, close, info)`` for ``--source`` ``spec``.

    A device index (``0``), an existing video file (played at its own rate, through THE frame
    reader :func:`vservo.vision.open_source`), a URL (``rtsp://``, ``http://``, ...) or a
    GStreamer pipeline (contains ``!``; OpenCV built with GStreamer). ``InputError`` naming
    ``--source`` when it cannot be opened.
    """
    p = Path(spec)
    if not _is_device(spec) and "://" not in spec and "!" not in spec:
        if not p.exists():
            raise InputError(f"--source: {spec}: no such file, and not a device index, URL or GStreamer pipeline")
        src = open_source(p, dt=dt)
        if src.kind != "video":
            src.close()
            raise InputError(f"--source: {spec}: expected a video file, a device index, a URL or a pipeline")
        period = 1.0 / src.fps if src.fps else dt
        return src, True, period, src.close, {"kind": "video", "path": str(p), "fps": src.fps}
    if _is_device(spec):
        cap = cv2.VideoCapture(int(spec))
        kind = "device"
    elif "!" in spec:
        cap = cv2.VideoCapture(spec, cv2.CAP_GSTREAMER)
        kind = "gstreamer"
    else:
        cap = cv2.VideoCapture(spec)
        kind = "url"
    if not cap.isOpened():
        cap.release()
        raise InputError(f"--source: cannot open {spec!r} as a {kind} with OpenCV's VideoCapture")
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    period = 1.0 / fps if math.isfinite(fps) and 1.0 <= fps <= 1000.0 else dt
    t0 = time.monotonic()

    def frames() -> Iterator[Frame]:
        k = 0
        while True:
            ok, bgr = cap.read()
            if not ok or bgr is None:
                return  # the device went away or the stream ended
            t = time.monotonic() - t0
            rgb = cv2.cvtColor(bgr, cv2.COLOR_GRAY2RGB if bgr.ndim == 2 else cv2.COLOR_BGR2RGB)
            yield Frame(k, f"{t:.6f}", t, rgb)
            k += 1

    return frames(), False, period, cap.release, {"kind": kind, "source": spec, "fps": fps}


# =========================================================================== the world
class LiveWorld:
    """A camera and a command sink behind the World protocol (see the module docstring).

    Every frame the loop takes gets exactly one command line: the loop's :meth:`send`, or a
    zero command when the loop sends none for it (see :meth:`frame`).
    """

    def __init__(
        self,
        reader: CaptureReader,
        sink,
        camera: Camera,
        dt: float,
        timeout: float,
        hold: float,
        on_command: Callable | None = None,
    ):
        self.reader = reader
        self.sink = sink
        self.camera = camera
        self.dt = float(dt)
        self.timeout = float(timeout)
        self.hold = float(hold)
        self.on_command = on_command
        self.t = 0.0
        self.current: Frame | None = None
        self._sent = True
        self.phase = "approach"
        self.status = ""
        self.stop_rule = ""
        self.reason = ""
        self.frames = 0
        self.lines = 0
        self.last_command_wall = math.nan
        self.last_command = (0.0, 0.0)

    def emit(self, v: float, omega: float, status: str | None = None) -> None:
        """One command line ``{"t", "v", "omega", "status", "phase"}`` to the sink."""
        st = self.status if status is None else status
        line = json.dumps({"t": self.t, "v": float(v), "omega": float(omega), "status": st, "phase": self.phase})
        self.sink.send(line)
        self.lines += 1
        self.last_command = (float(v), float(omega))
        self.last_command_wall = time.monotonic()
        if self.on_command is not None:
            self.on_command(self.current, float(v), float(omega), st, self.phase)

    def _flush(self) -> None:
        if not self._sent and self.current is not None:
            self.emit(0.0, 0.0)
            self._sent = True

    def frame(self) -> Frame | None:
        self._flush()
        if self.stop_rule:
            return None
        fr = self.reader.get(self.timeout)
        if fr is None:  # stalled: stop the robot at once, then wait out the hold
            self.emit(0.0, 0.0, "stalled")
            fr = self.reader.get(self.hold)
            if fr is None:
                self.stop_rule = "timeout"
                self.reason = f"no frame for {self.timeout:g} s (+ {self.hold:g} s hold): stopped"
                return None
        if fr is _END:
            self.stop_rule = "lost"
            self.reason = "end of the input" + (f" ({self.reader.error})" if self.reader.error else "")
            return None
        self.current, self._sent = fr, False
        self.t = fr.t
        self.frames += 1
        self.status = ""
        return fr

    def send(self, v: float, omega: float) -> None:
        if self._sent:  # one command per frame: a second one waits for the next frame
            return
        self.emit(v, omega)
        self._sent = True

    def clock(self) -> float:
        return self.t

    def odometry(self) -> None:
        return None

    def truth(self) -> None:
        return None

    def stop(self, status: str, always: bool = False) -> None:
        """The last zero command (a signal: ``always``; else only if the last one was not zero)."""
        self._flush()
        if always or self.last_command != (0.0, 0.0):
            self.emit(0.0, 0.0, status)

    def close(self) -> None:
        self._flush()
        self.reader.close()


# =========================================================================== the run
@dataclass(frozen=True)
class LiveOptions:
    """Options of :func:`run_live` (the CLI's ``vservo live`` flags). ``frames`` (an iterable of
    :class:`vservo.vision.Frame`, with ``paced``) replaces ``source`` (tests: a stalling camera)."""

    goal: Path
    source: str = ""
    sink: str = "stdout"
    timeout: float = DEFAULT_TIMEOUT_S
    record: Path | None = None
    bag: bool = False
    standoff: float = 0.3
    max_handoff_wait: int = 60
    max_steps: int | None = None
    frames: Iterable[Frame] | None = None
    paced: bool = True
    dt: float | None = None
    sink_object: CommandSink | None = None


@dataclass(frozen=True, eq=False)
class LiveResult:
    """The outcome of a live run (``to_dict()`` is summary.json and the ``{"summary": ...}`` line)."""

    frames: int
    frames_ok: int
    converged: bool
    stop_rule: str
    reason: str = ""
    phases: tuple = ()
    handoff: dict | None = None
    interrupted: bool = False
    signum: int | None = None
    commands: int = 0
    dropped_frames: int = 0
    source: dict = field(default_factory=dict)
    sink: str = ""
    goal: str = ""
    features: str = ""
    scheme: str = ""
    seed: int = 0
    status: str = "done"
    wall_time_s: float = math.nan
    outputs: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "frames": self.frames,
            "frames_ok": self.frames_ok,
            "converged": self.converged,
            "stop_rule": self.stop_rule,
            "reason": self.reason,
            "phases": list(self.phases),
            "handoff": self.handoff,
            "interrupted": self.interrupted,
            "commands": self.commands,
            "dropped_frames": self.dropped_frames,
            "source": self.source,
            "sink": self.sink,
            "goal": self.goal,
            "features": self.features,
            "scheme": self.scheme,
            "seed": self.seed,
            "status": self.status,
            "wall_time_s": self.wall_time_s,
            "outputs": dict(self.outputs),
        }


class _Recorder:
    """``--record DIR``: log.csv, summary.json, config.toml, reference.png; ``--bag``: run.mcap."""

    def __init__(self, opt: LiveOptions, goal: Goal):
        self.run = RunFolder(opt.record) if opt.record is not None else None
        self.log = CsvLog(self.run.file("log.csv", "log") if self.run else None, LOG_COLUMNS)
        self.bag = None
        if self.run is not None:
            import shutil

            shutil.copyfile(goal.path / "config.toml", self.run.file("config.toml", "config"))
            shutil.copyfile(goal.path / "reference.png", self.run.file("reference.png", "reference"))
            if opt.bag:
                from ._bag import RunBag

                self.bag = RunBag(self.run.file("run.mcap", "bag"), goal.camera)
        self.rows: dict = {}
        self.ok = 0
        self.t_wall0 = time.monotonic()

    def step(self, frame: Frame, phase: str, q_est, localized: bool, res) -> None:
        """What the loop knew at this frame (written when its command goes out)."""
        self.rows = {
            "frame": frame.index,
            "t": frame.t,
            "phase": phase,
            "x_est": q_est[0] if q_est is not None else math.nan,
            "y_est": q_est[1] if q_est is not None else math.nan,
            "phi_est": q_est[2] if q_est is not None else math.nan,
            "localized": localized,
            "feature_error_px": res.feature_error_px if res is not None else math.nan,
            "margin": res.margin if res is not None else math.nan,
            "n_features": res.n_features if res is not None else 0,
            "stop_rule": res.stop_rule if res is not None else "",
        }
        if self.bag is not None and frame.image is not None:
            self.bag.frame(frame.t, frame.image, phase)

    def command(self, frame: Frame | None, v: float, omega: float, status: str, phase: str) -> None:
        if status == "ok":
            self.ok += 1
        if frame is None:
            return
        row = dict(self.rows) if self.rows.get("frame") == frame.index else {"frame": frame.index, "t": frame.t}
        row.update(phase=phase, status=status, v=v, omega=omega, wall_s=time.monotonic() - self.t_wall0)
        self.log.write(row)
        self.rows = {}
        if self.bag is not None:
            self.bag.command(frame.t, v, omega)
            self.bag.state(frame.t, phase, status)

    def close(self) -> None:
        self.log.close()
        if self.bag is not None:
            self.bag.close()


def _summary_line(result: LiveResult) -> str:
    from ._cliutil import to_jsonable

    return json.dumps({"summary": to_jsonable(result.to_dict())})


def run_live(opt: LiveOptions | None = None, **kw) -> LiveResult:
    """Drive to the goal of ``opt.goal`` on the frames of ``opt.source`` (see the module docstring).

    Bad input (goal folder, source, sink, options) raises :class:`vservo.vision.InputError`
    before any command is sent. With the stdout sink, the summary is the last line
    (``{"summary": {...}}``).
    """
    opt = LiveOptions(**kw) if opt is None else (replace(opt, **kw) if kw else opt)
    if not (math.isfinite(opt.timeout) and opt.timeout > 0):
        raise InputError(f"--timeout: expected a number of seconds > 0, got {opt.timeout}")
    if opt.bag and opt.record is None:
        raise InputError("--bag: needs --record DIR (the bag is written into the run folder)")
    if opt.record is not None and (Path(opt.record) / "run.mcap").exists():
        raise InputError(f"--record: {opt.record} already holds a run.mcap (never overwritten)")
    t_start = time.perf_counter()
    goal = load_goal(opt.goal)
    sink: CommandSink = opt.sink_object if opt.sink_object is not None else parse_sink(opt.sink)
    cfg, camera = goal.cfg, goal.camera
    if opt.frames is not None:
        frames, paced, period, close, info = opt.frames, opt.paced, (opt.dt or cfg.dt), None, {"kind": "frames"}
    else:
        frames, paced, period, close, info = open_capture(opt.source, opt.dt or cfg.dt)
    dt = float(opt.dt or period or DEFAULT_DT)
    rec = _Recorder(opt, goal)
    reader = CaptureReader(frames, paced, close)
    world = LiveWorld(reader, sink, camera, dt, opt.timeout, cfg.hold_steps * dt, rec.command)
    wTt = goal_frame_pose(goal)
    tTw = inv_T(wTt)
    rTc = cfg.rTc
    matchers: dict = {}

    def locate(image, wTc_pred):
        from ._teach import estimate_camera_pose

        tTc_pred = None if wTc_pred is None else tTw @ wTc_pred
        tTc, how, err = estimate_camera_pose(image, camera, goal.targets, matchers, tTc_pred)
        return (None if tTc is None else wTt @ tTc), how, err

    localizer = Localizer(locate, rTc)
    head = {"goal": str(goal.path), "features": cfg.features, "scheme": cfg.scheme, "sink": sink.name}
    if rec.run is not None:
        rec.run.write_summary({**head, "status": "running", "converged": False, "stop_rule": "", "frames": 0})
    phases: list[dict] = []
    stop_rule, reason, handoff_info, signum = "", "", None, None
    q_holder: dict = {"q": None}

    def record_approach(frame, v, w, q_e, res, scale, ref_xy, localized):
        world.phase = "approach"
        world.status = res.status if res is not None else ("ok" if localized else "blind")
        rec.step(frame, "approach", q_e, localized, res)

    def record_servo(frame, status, res, detail):
        world.phase = "servo"
        world.status = status
        rec.step(frame, "servo", q_holder["q"], False, res)

    with Interrupts() as guard:
        try:
            # ---------------------------------------------------- where are we? (first fix)
            q_est = None
            first = None
            misses = 0
            while q_est is None:
                guard.check()
                fr = world.frame()
                if fr is None:
                    break
                world.phase, world.status = "approach", "blind"
                if fr.image is None or fr.image.shape[:2] != (camera.height, camera.width):
                    world.status = "unreadable"
                    rec.step(fr, "approach", None, False, None)
                    continue
                wTc, _, err = locate(fr.image, None)
                if wTc is not None and err < 1.0:
                    q_est = np.array(planar_pose(wTc @ inv_T(rTc)))
                    first = fr
                    break
                rec.step(fr, "approach", None, False, None)  # no fix: this frame's command is zero
                misses += 1
                if misses > cfg.hold_steps:
                    stop_rule, reason = "lost", f"target not found in the first {misses} frames: stopped"
                    break
            if q_est is not None and not stop_rule:
                q_holder["q"] = q_est
                near = math.hypot(q_est[0], q_est[1]) <= opt.standoff
                servo_first = first
                assert first is not None
                if not near:
                    # the first fix's frame gets a zero command; the approach starts on the next
                    rec.step(first, "approach", q_est, True, None)
                    world.status = "ok"
                    pregoal = (-opt.standoff, 0.0, 0.0)
                    approach, q_est = approach_phase(
                        world, goal.robot, localizer, goal.reference, cfg, q_est, (0.0, 0.0, 0.0), pregoal,
                        opt.standoff, opt.max_handoff_wait, record_approach,
                    )  # fmt: skip
                    q_holder["q"] = q_est
                    phases.append(approach.to_dict())
                    if approach.handoff is not None:
                        handoff_info = approach.handoff.to_dict()
                    stop_rule, reason = approach.stop_rule, approach.reason
                    servo_first = approach.frame
                else:
                    # near: THE handoff test on this frame (path conditions met: past the pre-goal)
                    box: list = []

                    def step_now(fr=first, box=box):
                        res, _ = servo_step(fr.image, fr.t, goal.reference, cfg, StepState())
                        box.append(res)
                        return res

                    # no path: past the pre-goal and at its end by definition; the tracking error is
                    # the estimated pose's against the goal line (logged, as in teach)
                    e_trk = tracking_error(q_est, (0.0, 0.0, 0.0))
                    check = handoff(1, 0, 2, 1, e_trk, step_now)
                    handoff_info = check.to_dict()
                    phases.append({"name": "approach", "steps": 0, "time_s": 0.0, "skipped": "started near the goal"})
                if not stop_rule and world.stop_rule == "":
                    servo = servo_phase(
                        world, goal.reference, cfg, record_servo, first=servo_first, max_steps=opt.max_steps,
                        q_est=q_holder["q"],
                    )  # fmt: skip
                    phases.append(servo.to_dict())
                    stop_rule, reason = servo.stop_rule, servo.reason
            if world.stop_rule:  # the world's reason (stall, end of input) names the stop
                stop_rule, reason = world.stop_rule, world.reason
        except Interrupted as exc:
            signum = exc.signum
            stop_rule, reason = "interrupted", f"interrupted ({'SIGTERM' if signum == 15 else 'SIGINT'})"
        finally:
            with guard.deferred():
                world.stop("interrupted" if signum is not None else "stop", always=signum is not None)
                world.close()
                rec.close()
                if guard.signum is not None and signum is None:
                    signum = guard.signum
                    stop_rule, reason = "interrupted", "interrupted"
    from ._teach import CONVERGED_RULES

    result = LiveResult(
        frames=world.frames,
        frames_ok=rec.ok,
        converged=stop_rule in CONVERGED_RULES,
        stop_rule=stop_rule,
        reason=reason,
        phases=tuple(phases),
        handoff=handoff_info,
        interrupted=signum is not None,
        signum=signum,
        commands=world.lines,
        dropped_frames=reader.dropped,
        source=info,
        wall_time_s=time.perf_counter() - t_start,
        seed=0,
        goal=head["goal"],
        features=head["features"],
        scheme=head["scheme"],
        sink=head["sink"],
    )
    if rec.run is not None:
        d = rec.run.write_summary(result.to_dict())
        result = replace(result, outputs=d["outputs"])
    if isinstance(sink, StdoutSink):
        sink.send(_summary_line(result))
    sink.close()
    return result
