r"""Offline replay: the servo step of ``teach`` run on recorded frames (video, image folder, ROS bag).

Frame sources (:func:`open_source`) yield :class:`Frame` objects in stream order: the RGB image
(or ``None`` with a reason when the frame could not be decoded), its time ``t`` [s] and a
``source`` label (file name or frame time). Each decodable frame of the right size goes through
:func:`vservo.servo.app._pipeline.servo_step` — the very function the teach loop calls — with the state
threaded from frame to frame, so that replaying a teach run's saved frames with its
``config.toml`` reproduces its servo-phase commands bit for bit.

Per-frame status (``log.csv``):

- ``ok`` / ``partial``: the step's status (all / some reference features matched);
- ``lost``: too few features (the pipeline's ``lost`` and ``stop``; ``step_status`` keeps which;
  the summary counts them apart: ``frames_lost`` held waiting to re-acquire, ``frames_stopped``
  after the hold ran out);
- ``unreadable``: the frame could not be decoded or has the wrong size; logged with the reason
  in ``detail``, the servo state is not advanced.

Times: videos ``frame_index / fps``; image folders the teach log's ``t`` when the folder is the
``frames/`` folder of the teach run whose ``config.toml`` is given, else ``index * dt``; bags the
message time (``header.stamp``, or the record time when the stamp is zero), from the first frame.
"""

from __future__ import annotations

import math
import signal
import sys
import time
import tomllib
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vservo.vision import Camera, Frame, FrameSource, InputError, load_camera, open_source, read_image

from ._draw import annotate, fmt_cmd
from ._loop import servo_phase
from ._pipeline import FeatureModel, Reference, ServoConfig, StepResult, build_reference
from ._results import ReplayResult
from ._runfolder import CsvLog, RunFolder, VideoOut, read_log
from ._signals import Interrupts
from ._world import RecordedWorld

__all__ = ["LOG_COLUMNS", "STEP_ERRORS", "ReplayOptions", "default_config", "load_replay_config", "run_replay"]

LOG_COLUMNS = [
    "frame",
    "source",
    "t",
    "status",
    "v",
    "omega",
    "vx",
    "vy",
    "vz",
    "wx",
    "wy",
    "wz",
    "feature_error_px",
    "margin",
    "n_features",
    "n_reference",
    "error_norm",
    "saturation",
    "step_status",
    "converged",
    "stop_rule",
    "mode",
    "detail",
]


def _one_line(exc) -> str:
    s = str(exc).strip()
    return s.splitlines()[0] if s else type(exc).__name__


# =========================================================================== configuration
def default_config(features: str = "dots", scheme: str = "ibvs") -> ServoConfig:
    """The servo configuration used without ``--config``: ``ServoConfig.defaults_for`` (a
    forward-looking camera at the robot origin)."""
    return ServoConfig.defaults_for(scheme, features)


def load_replay_config(path) -> tuple[ServoConfig, FeatureModel, dict]:
    """(ServoConfig, FeatureModel, the whole document) from a teach run's ``config.toml``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"--config: {path}: no such file")
    try:
        doc = tomllib.loads(path.read_text(errors="replace"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"--config: {path}: not valid TOML ({_one_line(exc)})") from None
    if not isinstance(doc.get("servo"), dict):
        raise InputError(f"--config: {path}: no [servo] table (expected a teach run's config.toml)")
    cfg = ServoConfig.from_dict(doc["servo"], f"--config {path}")
    if cfg.robot.pan_joint:  # the step needs the pan angle of every frame, which a recording does not carry
        raise InputError(f"--config: {path}: [servo.robot] has a pan joint; replay drives a 2-DOF robot only")
    try:
        model = FeatureModel.from_dict(doc.get("model", {}))
    except (TypeError, ValueError) as exc:
        raise InputError(f"--config: {path}: [model]: {_one_line(exc)}") from None
    return cfg, model, doc


def teach_times(config_path: Path, folder: Path) -> dict:
    """File name -> t of the teach run's servo-phase rows, when ``folder`` is the ``frames/``
    folder of the teach run that wrote ``config_path`` (``{}`` otherwise)."""
    run_dir = config_path.resolve().parent
    try:
        same = folder.resolve() == (run_dir / "frames").resolve()
    except OSError:
        return {}
    log_path = run_dir / "log.csv"
    if not same or not log_path.is_file():
        return {}
    try:
        log = read_log(log_path)
        t = log["t"][log["phase"] == "servo"]
    except (KeyError, ValueError, IndexError, OSError):
        return {}
    return {f"frame_{j:06d}.png": float(tj) for j, tj in enumerate(t)}


# =========================================================================== the loop
@dataclass(frozen=True)
class ReplayOptions:
    """Options of :func:`run_replay` (the CLI's ``vservo replay`` flags)."""

    input: Path
    reference: Path
    out: Path
    camera: Path | None = None
    config: Path | None = None
    topic: str | None = None
    features: str | None = None
    scheme: str | None = None
    depth: float | None = None
    video: bool = True
    plots: bool = True
    progress: bool = True
    max_frames: int | None = None
    bag: bool = False  # the replay as an MCAP ROS 2 bag, run.mcap (:mod:`._bag`)


@dataclass
class _Setup:
    source: FrameSource
    reference: Reference
    cfg: ServoConfig
    camera: Camera
    camera_from: str
    first: list  # the frames read while probing the size (the last one decodable)
    frames: Iterator[Frame]
    doc: dict = field(default_factory=dict)


def _setup(opt: ReplayOptions) -> _Setup:
    """Everything validated before any output is written (bad input -> InputError / ValueError)."""
    doc: dict = {}
    if opt.config is not None:
        cfg, model, doc = load_replay_config(opt.config)
        if opt.features is not None and opt.features != cfg.features:
            raise InputError(
                f"--features: {opt.features!r} differs from the config's {cfg.features!r} "
                "(its feature model is for those); drop --features or --config"
            )
        if opt.depth is not None:
            raise InputError("--depth: only without --config (the config's feature model gives the depths)")
        if opt.scheme is not None and opt.scheme != cfg.scheme:
            cfg = ServoConfig.from_dict({**cfg.to_dict(), "scheme": opt.scheme}, "--scheme")
    else:
        cfg = default_config(opt.features or "dots", opt.scheme or "ibvs")
        depth = 1.0 if opt.depth is None else float(opt.depth)
        if not (math.isfinite(depth) and depth > 0):
            raise InputError(f"--depth: expected a depth > 0 m, got {opt.depth}")
        model = FeatureModel(Z_default=depth)
    times = (
        teach_times(Path(opt.config), Path(opt.input)) if opt.config is not None and Path(opt.input).is_dir() else {}
    )
    source = open_source(opt.input, topic=opt.topic, dt=cfg.dt, times=times)
    try:
        if opt.camera is not None:
            camera, camera_from = load_camera(opt.camera), str(opt.camera)
            if source.camera is not None and source.camera.size != camera.size:
                warnings.warn(
                    f"--camera {opt.camera} is {camera.width}x{camera.height} but the bag's CameraInfo "
                    f"is {source.camera.width}x{source.camera.height}; using --camera",
                    stacklevel=2,
                )
        elif source.camera is not None:
            camera, camera_from = source.camera, f"CameraInfo {source.info.get('camera_info_topic')}"
        elif isinstance(doc.get("camera"), dict):
            try:
                camera = Camera(**doc["camera"])
            except (TypeError, ValueError) as exc:
                raise InputError(f"--config: {opt.config}: [camera]: {_one_line(exc)}") from None
            camera_from = f"{opt.config} [camera]"
        else:
            note = f" ({source.info['camera_info_note']})" if source.info.get("camera_info_note") else ""
            raise InputError(
                f"--camera: required: neither {opt.input}{note} nor a --config [camera] table gives the calibration"
            )
        frames = iter(source)
        first, skipped = None, []
        for fr in frames:  # the first decodable frame fixes the size (the frames before are unreadable)
            if first is not None:
                skipped.append(first)
            first = fr
            if fr.image is not None:
                break
        if first is None:
            raise InputError(f"{opt.input}: holds no frames")
        if first.image is None:
            raise InputError(f"{opt.input}: no frame could be decoded ({first.error})")
        h, w = first.image.shape[:2]
        if (w, h) != camera.size:
            raise InputError(
                f"--camera: the calibration ({camera_from}) is {camera.width}x{camera.height} but the "
                f"frames of {opt.input} are {w}x{h}"
            )
        ref_rgb = read_image(opt.reference, "--reference")
        if ref_rgb.shape[:2] != (camera.height, camera.width):
            raise InputError(
                f"--reference: {opt.reference} is {ref_rgb.shape[1]}x{ref_rgb.shape[0]} but the "
                f"calibration ({camera_from}) is {camera.width}x{camera.height}"
            )
        try:
            reference = build_reference(ref_rgb, camera, cfg, model)
        except ValueError as exc:
            hint = "" if opt.config is not None else " (choose the kind with --features)"
            raise InputError(f"--reference: {opt.reference}: {_one_line(exc)}{hint}") from None
    except BaseException:
        source.close()
        raise
    return _Setup(source, reference, cfg, camera, camera_from, skipped + [first], frames, doc)


def _row(fr: Frame, status: str, res: StepResult | None, detail: str, K: int) -> dict:
    row = {"frame": fr.index, "source": fr.source, "t": fr.t, "status": status, "detail": detail, "n_reference": K}
    if res is None:
        nan = math.nan
        row.update(
            v=nan,
            omega=nan,
            vx=nan,
            vy=nan,
            vz=nan,
            wx=nan,
            wy=nan,
            wz=nan,
            feature_error_px=nan,
            margin=nan,
            n_features=0,
            error_norm=nan,
            saturation=nan,
            step_status="",
            converged=False,
            stop_rule="",
            mode="",
        )
        return row
    tw = np.asarray(res.twist, float)
    row.update(
        v=res.v,
        omega=res.omega,
        vx=tw[0],
        vy=tw[1],
        vz=tw[2],
        wx=tw[3],
        wy=tw[4],
        wz=tw[5],
        feature_error_px=res.feature_error_px,
        margin=res.margin,
        n_features=res.n_features,
        error_norm=res.error_norm,
        saturation=res.saturation,
        step_status=res.status,
        converged=res.converged,
        stop_rule=res.stop_rule,
        mode=res.mode,
    )
    return row


def _annotated(
    fr: Frame, status: str, res: StepResult | None, detail: str, reference: Reference, cfg: ServoConfig, camera: Camera
) -> np.ndarray:
    head = f"replay {cfg.scheme}/{cfg.features}  frame {fr.index}  t {fr.t:.2f} s"
    if res is None:
        img = fr.image
        if img is not None and img.shape[:2] == (camera.height, camera.width):
            bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        else:
            bgr = np.full((camera.height, camera.width, 3), 40, np.uint8)
        return annotate(bgr, lines=[head, detail[:70]], status=status)
    assert fr.image is not None  # a result is only made from a decoded frame
    bgr = cv2.cvtColor(fr.image, cv2.COLOR_RGB2BGR)
    tw = res.twist
    return annotate(
        bgr,
        measurement=res.measurement,
        reference=reference.measurement,
        predicted_uv_px=res.predicted_uv_px,
        status=status,
        lines=[
            head,
            f"error {res.feature_error_px:.2f} px  margin {res.margin:.2f}  "
            f"{res.n_features}/{len(reference.measurement)} features",
            fmt_cmd(res.v, res.omega),
            "twist v " + " ".join(f"{x:+.3f}" for x in tw[:3]) + "  w " + " ".join(f"{x:+.3f}" for x in tw[3:]),
        ],
    )


#: exceptions of a servo step on a recorded frame that mark that frame lost instead of ending
#: the replay (a damaged frame must not stop the replay of the rest)
STEP_ERRORS = (ValueError, RuntimeError, ArithmeticError, cv2.error, np.linalg.LinAlgError)


def run_replay(opt: ReplayOptions | None = None, **kw) -> ReplayResult:
    """Replay a recording with THE run loop's servo phase (:func:`._loop.servo_phase`) against
    the recorded world; write the run folder (log.csv, summary.json, video.mp4, plot) and return
    a :class:`ReplayResult` (``to_dict()`` is summary.json). ``run_replay(ReplayOptions(...))`` or
    ``run_replay(input=..., reference=..., out=...)``. Bad input raises :class:`InputError` /
    ``ValueError`` before anything is written; a replay interrupted midway keeps its log and
    summary."""
    from tqdm import tqdm

    opt = ReplayOptions(**kw) if opt is None else (replace(opt, **kw) if kw else opt)
    t_start = time.perf_counter()
    s = _setup(opt)
    src, reference, cfg, camera = s.source, s.reference, s.cfg, s.camera
    K = len(reference.measurement)
    run = RunFolder(opt.out)
    logf = CsvLog(run.file("log.csv", "log"), LOG_COLUMNS)
    video = VideoOut(run.file("video.mp4", "video"), src.fps or 1.0 / cfg.dt) if opt.video else None
    bag = None
    if opt.bag:
        from ._bag import RunBag

        bag = RunBag(run.file("run.mcap", "bag"), camera)
    counts = {"ok": 0, "partial": 0, "lost": 0, "unreadable": 0, "stopped": 0}
    head: dict[str, Any] = {
        "seed": int(s.doc.get("run", {}).get("seed", 0)) if s.doc else 0,
        "reference": str(opt.reference),
        "camera": camera.to_dict(),
        "camera_from": s.camera_from,
        "config": str(opt.config) if opt.config else None,
        "scheme": cfg.scheme,
        "features": cfg.features,
        "n_reference_features": K,
    }
    run.write_summary({**head, "status": "running", "input": src.describe()})
    bar = tqdm(
        total=src.length if opt.max_frames is None else min(src.length or opt.max_frames, opt.max_frames),
        disable=not opt.progress,
        file=sys.stderr,
        unit="frame",
        dynamic_ncols=True,
        desc="replay",
    )
    first_unreadable: list[dict] = []
    first_lost: list[int] = []
    state: dict = {"converged_at": None, "rule": "", "last": None}

    def frames():
        yield from s.first
        yield from s.frames

    def record(fr: Frame, status: str, res: StepResult | None, detail: str) -> None:
        guard.check()  # a signal whose exception was lost (a destructor, a C callback) ends the replay here
        with guard.deferred():  # the frame's row, counts and video frame: all of them or none
            if status == "stop" or (res is not None and res.status == "stop"):
                counts["stopped"] += 1  # logged "lost" (the contract's statuses), counted apart
            status = "lost" if status in ("lost", "stop") else status
            logf.write(_row(fr, status, res, detail, K))
            if bag is not None and fr.image is not None and res is not None:
                bag.frame(fr.t, fr.image, "servo")
                bag.command(fr.t, res.v, res.omega)
                bag.state(fr.t, "servo", status)
            if video is not None:
                video.write(_annotated(fr, status, res, detail, reference, cfg, camera))
            counts[status] += 1
            if status == "unreadable" and len(first_unreadable) < 20:
                first_unreadable.append({"frame": fr.index, "source": fr.source, "detail": detail})
            if status == "lost" and len(first_lost) < 20:
                first_lost.append(fr.index)
            if res is not None:
                state["last"] = res
                if res.converged and state["converged_at"] is None:
                    state["converged_at"], state["rule"] = fr.index, res.stop_rule
            bar.update(1)

    world = RecordedWorld(frames(), camera, cfg.dt)
    interrupted, error = False, None
    t_loop = time.perf_counter()
    with Interrupts() as guard:  # SIGINT and SIGTERM; shares the CLI's guard when there is one
        try:
            servo_phase(
                world, reference, cfg, record, max_steps=opt.max_frames, until_stop_rule=False,
                tolerate_errors=STEP_ERRORS,
            )  # fmt: skip
        except KeyboardInterrupt:
            interrupted = True
            world.send(0.0, 0.0)  # the last command: stop
        except BaseException as exc:  # recorded, then re-raised: the log keeps the rows written so far
            error = f"{type(exc).__name__}: {_one_line(exc)}"
            raise
        finally:
            with guard.deferred():  # the cleanup runs to its end: a signal now only sets the flag
                wall = time.perf_counter() - t_loop
                bar.close()
                logf.close()
                if video is not None:
                    video.close()
                if bag is not None:
                    bag.close()
                src.close()
                if video is None:
                    run.outputs.pop("video", None)
                n = logf.rows
                last = state["last"]
                result = ReplayResult(
                    frames=n,
                    frames_ok=counts["ok"],
                    frames_partial=counts["partial"],
                    frames_lost=counts["lost"] - counts["stopped"],
                    frames_stopped=counts["stopped"],
                    frames_unreadable=counts["unreadable"],
                    fps=n / wall if wall > 0 and n else math.nan,
                    stop_rule="interrupted" if interrupted else state["rule"],
                    first_converged_frame=state["converged_at"],
                    interrupted=interrupted,
                    input=src.describe(),
                    loop_time_s=wall,
                    wall_time_s=time.perf_counter() - t_start,
                    lost_frames=tuple(first_lost),
                    unreadable_frames=tuple(first_unreadable),
                    final_feature_error_px=float(last.feature_error_px) if last is not None else math.nan,
                    final_margin=float(last.margin) if last is not None else math.nan,
                    error=error,
                    final_command=tuple(world.commands[-1][1:]) if world.commands else (),
                    reason=f"interrupted ({signal.Signals(guard.signum or signal.SIGINT).name})" if interrupted else "",
                    **head,
                )
                d = run.write_summary(result.to_dict())  # the result first: plots may fail or be cut
                if opt.plots and n:
                    try:
                        from ._plots import replay_plots

                        run.outputs.update(replay_plots(run.path))
                    except Exception as exc:  # plots must not hide the replay's result
                        result = replace(result, plot_error=f"{type(exc).__name__}: {exc}")
                    d = run.write_summary(result.to_dict())
    return replace(result, outputs=d["outputs"])
