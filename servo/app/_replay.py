r"""Offline replay: the servo step of ``teach`` run on recorded frames (video, image folder, ROS bag).

Frame sources (:func:`open_source`) yield :class:`Frame` objects in stream order: the RGB image
(or ``None`` with a reason when the frame could not be decoded), its time ``t`` [s] and a
``source`` label (file name or frame time). Each decodable frame of the right size goes through
:func:`vservo.servo.app._pipeline.servo_step` — the very function the teach loop calls — with the state
threaded from frame to frame, so that replaying a teach run's saved frames with its
``config.toml`` reproduces its servo-phase commands bit for bit.

Per-frame status (``log.csv``):

- ``ok`` / ``partial``: the step's status (all / some reference features matched);
- ``lost``: too few features (the pipeline's ``lost`` and ``stop``; ``step_status`` keeps which);
- ``unreadable``: the frame could not be decoded or has the wrong size; logged with the reason
  in ``detail``, the servo state is not advanced.

Times: videos ``frame_index / fps``; image folders the teach log's ``t`` when the folder is the
``frames/`` folder of the teach run whose ``config.toml`` is given, else ``index * dt``; bags the
message time (``header.stamp``, or the record time when the stamp is zero), from the first frame.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
import tomllib
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vservo.vision import Camera, load_camera

from ._draw import annotate, fmt_cmd
from ._pipeline import FeatureModel, Reference, ServoConfig, StepResult, StepState, build_reference, servo_step
from ._runfolder import CsvLog, RunFolder, VideoOut, read_log

__all__ = [
    "BAG_SUFFIXES",
    "IMAGE_SUFFIXES",
    "LOG_COLUMNS",
    "Frame",
    "FrameSource",
    "InputError",
    "ReplayOptions",
    "camera_from_camera_info",
    "decode_image_message",
    "default_config",
    "load_replay_config",
    "open_source",
    "replay_frames",
    "run_replay",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm", ".pnm")
BAG_SUFFIXES = (".bag", ".mcap", ".db3")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"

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
    "mode",
    "detail",
]

#: a forward-looking camera at the robot origin (camera z = robot x, camera x = -robot y), used
#: without ``--config``: ServoConfig's identity mount would make (v, omega) meaningless


class InputError(ValueError):
    """Bad input (file, folder, bag, calibration, reference, config): one line naming it."""


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame of a recording.

    ``image``: RGB uint8 (H, W, 3), or None when it could not be decoded (``error`` says why);
    ``t``: time [s]; ``source``: file name (folders) or frame time (videos, bags).
    """

    index: int
    source: str
    t: float
    image: np.ndarray | None
    error: str = ""


# =========================================================================== frame sources
class FrameSource:
    """Base of the frame sources: iterate to get :class:`Frame` objects; ``close()`` when done."""

    kind = ""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.camera: Camera | None = None  # calibration found in the input itself (bag CameraInfo)
        self.length: int | None = None  # number of frames when known
        self.fps: float | None = None  # nominal frame rate when known
        self.info: dict = {}

    def __iter__(self) -> Iterator[Frame]:  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        pass

    def describe(self) -> dict:
        return {
            "path": str(self.path),
            "kind": self.kind,
            "frames_announced": self.length,
            "fps": self.fps,
            **self.info,
        }


def _read_image_file(path: Path) -> tuple[np.ndarray | None, str]:
    try:
        data = np.fromfile(str(path), np.uint8)
    except OSError as exc:
        return None, f"cannot read file: {exc.strerror or exc}"
    if data.size == 0:
        return None, "empty file"
    bgr = _imdecode(data)
    if bgr is None:
        return None, "cannot decode the image (corrupt or truncated file)"
    return _to_rgb(bgr), ""


def _imdecode(data: np.ndarray):
    try:
        return cv2.imdecode(data, cv2.IMREAD_COLOR)
    except cv2.error:
        return None


def _to_rgb(img: np.ndarray) -> np.ndarray:
    if img.dtype != np.uint8:
        img = (img >> 8).astype(np.uint8) if img.dtype == np.uint16 else np.clip(img, 0, 255).astype(np.uint8)
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


class FolderSource(FrameSource):
    """Images in a folder, sorted by file name; ``times`` maps a file name to its time [s]."""

    kind = "folder"

    def __init__(self, path: Path, dt: float, times: dict | None = None, files: list[Path] | None = None):
        super().__init__(path)
        if files is None:
            files = sorted(
                (p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
                key=lambda p: p.name,
            )
        if not files:
            raise InputError(f"{path}: folder has no images ({', '.join(s[1:] for s in IMAGE_SUFFIXES[:4])}, ...)")
        self.files = files
        self.dt = float(dt)
        self.times = times or {}
        self.length = len(files)
        self.fps = 1.0 / self.dt
        self.info = {
            "time_from": "teach log" if self.times else "index * dt",
            "first": files[0].name,
            "last": files[-1].name,
        }

    def __iter__(self) -> Iterator[Frame]:
        for i, p in enumerate(self.files):
            img, err = _read_image_file(p)
            t = self.times.get(p.name, i * self.dt)
            yield Frame(i, p.name, float(t), img, err)


class VideoSource(FrameSource):
    """A video file read with ``cv2.VideoCapture``; ``t = index / fps``."""

    kind = "video"

    #: reads that may fail in a row before the stream is taken as ended
    MAX_BAD_RUN = 3

    def __init__(self, path: Path, dt: float):
        super().__init__(path)
        self.cap = cv2.VideoCapture(str(self.path))
        if not self.cap.isOpened():
            self.cap.release()
            raise InputError(f"{path}: cannot open as a video (not a video file, or a codec OpenCV cannot read)")
        fps = float(self.cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if math.isfinite(fps) and 0 < fps < 1e4 else 1.0 / dt
        n = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.length = n if n > 0 else None
        self.info = {"time_from": "index / fps", "fps_from": "video" if self.fps == fps else "config dt"}

    def __iter__(self) -> Iterator[Frame]:
        i = 0
        bad = 0
        while True:
            try:
                ok, bgr = self.cap.read()
            except cv2.error:
                ok, bgr = False, None
            if not ok or bgr is None:
                bad += 1
                if bad > self.MAX_BAD_RUN or self.length is None or i + bad > self.length:
                    break  # the end of the stream
                continue
            for j in range(bad):  # failed reads followed by a good one: frames that did not decode
                k = i + j
                yield Frame(k, _fmt_t(k / self.fps), k / self.fps, None, "cannot decode this video frame")
            i += bad
            bad = 0
            yield Frame(i, _fmt_t(i / self.fps), i / self.fps, _to_rgb(bgr))
            i += 1
        self.info["frames_read"] = i

    def close(self) -> None:
        self.cap.release()


def _fmt_t(t: float) -> str:
    return f"{t:.6f}"


class BagSource(FrameSource):
    """Images of one topic of a ROS 1 (.bag) or ROS 2 (folder with metadata.yaml, .mcap, .db3) bag."""

    kind = "bag"

    def __init__(self, path: Path, topic: str | None = None):
        super().__init__(path)
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore

        try:
            self.reader = AnyReader([self.path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            self.reader.open()
        except (AnyReaderError, FileNotFoundError, OSError, ValueError, KeyError) as exc:
            raise InputError(f"{path}: cannot read as a ROS bag ({_one_line(exc)})") from None
        except Exception as exc:  # rosbags raises assorted errors on damaged files
            raise InputError(f"{path}: cannot read as a ROS bag ({type(exc).__name__}: {_one_line(exc)})") from None
        conns = list(self.reader.connections)  # (AnyReader.close() clears its list)
        all_topics = ", ".join(sorted({c.topic for c in conns})) or "none"
        images = {}
        for c in conns:
            if c.msgtype in IMAGE_TYPES:
                images.setdefault(c.topic, []).append(c)
        if topic is not None:
            if topic not in images:
                self.close()
                have = ", ".join(sorted(images)) or "none"
                raise InputError(
                    f"--topic: {topic!r} is not an image topic of {path} (image topics: {have}; "
                    f"all topics: {all_topics})"
                )
        else:
            if not images:
                self.close()
                raise InputError(
                    f"{path}: bag has no sensor_msgs/Image or CompressedImage topic (topics: {all_topics})"
                )
            # raw images first, then the topic with the most messages
            topic = sorted(
                images,
                key=lambda tp: (images[tp][0].msgtype != IMAGE_TYPES[0], -sum(c.msgcount for c in images[tp]), tp),
            )[0]
        self.topic = topic
        self.connections = images[topic]
        self.msgtype = self.connections[0].msgtype
        self.length = sum(c.msgcount for c in self.connections) or None
        self.info = {
            "topic": topic,
            "msgtype": self.msgtype,
            "image_topics": sorted(images),
            "time_from": "message time",
        }
        self.camera, self.info["camera_info_topic"], self.info["camera_info_note"] = self._camera_info(conns)

    def _camera_info(self, conns):
        infos = [c for c in conns if c.msgtype == CAMERA_INFO_TYPE]
        if not infos:
            return None, None, "no CameraInfo topic"
        ns = self.topic.rsplit("/", 1)[0]
        infos.sort(key=lambda c: (not c.topic.startswith(ns + "/"), c.topic))
        for c in infos:
            for conn, _, raw in self.reader.messages(connections=[c]):
                try:
                    msg = self.reader.deserialize(raw, conn.msgtype)
                    cam = camera_from_camera_info(msg)
                except Exception as exc:  # a bad CameraInfo is not fatal: --camera may be given
                    return None, c.topic, f"CameraInfo on {c.topic} not usable: {_one_line(exc)}"
                return cam, c.topic, "" if cam is not None else f"CameraInfo on {c.topic} is uncalibrated (K = 0)"
        return None, None, "CameraInfo topic has no messages"

    def __iter__(self) -> Iterator[Frame]:
        t0 = None
        for i, (conn, stamp, raw) in enumerate(self.reader.messages(connections=self.connections)):
            ns, img, err = int(stamp), None, ""
            try:
                msg = self.reader.deserialize(raw, conn.msgtype)
                hs = _stamp_ns(getattr(msg, "header", None))
                if hs:
                    ns = hs
                img, err = decode_image_message(msg)
            except Exception as exc:
                err = f"cannot deserialize the message: {_one_line(exc)}"
            if t0 is None:
                t0 = ns
            yield Frame(i, f"{ns // 10**9}.{ns % 10**9:09d}", (ns - t0) * 1e-9, img, err)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.reader.close()


def _one_line(exc) -> str:
    s = str(exc).strip()
    return s.splitlines()[0] if s else type(exc).__name__


def _stamp_ns(header) -> int:
    st = getattr(header, "stamp", None)
    if st is None:
        return 0
    sec = getattr(st, "sec", getattr(st, "secs", 0))
    nsec = getattr(st, "nanosec", getattr(st, "nsecs", 0))
    return int(sec) * 10**9 + int(nsec)


_ENCODINGS = {  # encoding -> (channels, dtype, conversion to RGB or None)
    "rgb8": (3, np.uint8, None),
    "bgr8": (3, np.uint8, cv2.COLOR_BGR2RGB),
    "8UC3": (3, np.uint8, cv2.COLOR_BGR2RGB),
    "rgba8": (4, np.uint8, cv2.COLOR_RGBA2RGB),
    "bgra8": (4, np.uint8, cv2.COLOR_BGRA2RGB),
    "8UC4": (4, np.uint8, cv2.COLOR_BGRA2RGB),
    "mono8": (1, np.uint8, cv2.COLOR_GRAY2RGB),
    "8UC1": (1, np.uint8, cv2.COLOR_GRAY2RGB),
    "mono16": (1, np.uint16, cv2.COLOR_GRAY2RGB),
    "16UC1": (1, np.uint16, cv2.COLOR_GRAY2RGB),
    "rgb16": (3, np.uint16, None),
    "bgr16": (3, np.uint16, cv2.COLOR_BGR2RGB),
}


def decode_image_message(msg) -> tuple[np.ndarray | None, str]:
    """RGB uint8 image (H, W, 3) from a ``sensor_msgs/Image`` or ``CompressedImage`` message.

    Returns ``(image, "")``, or ``(None, reason)`` when it cannot be decoded. 16-bit images are
    scaled to 8 bits (the high byte).
    """
    data = np.asarray(getattr(msg, "data", b""), np.uint8).ravel()
    if hasattr(msg, "encoding"):  # raw Image
        enc = str(msg.encoding)
        if enc not in _ENCODINGS:
            return None, f"image encoding {enc!r} not supported ({', '.join(_ENCODINGS)})"
        ch, dtype, conv = _ENCODINGS[enc]
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
        isz = np.dtype(dtype).itemsize
        if h <= 0 or w <= 0:
            return None, f"empty image ({w}x{h})"
        if step < w * ch * isz or data.size < step * h:
            return None, f"image data too short: {data.size} bytes for {w}x{h} {enc} with step {step}"
        rows = data[: step * h].reshape(h, step)[:, : w * ch * isz]
        arr = np.ascontiguousarray(rows).view(np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<"))
        arr = arr.reshape(h, w, ch) if ch > 1 else arr.reshape(h, w)
        if isz == 2:
            arr = (arr.astype(np.uint16) >> 8).astype(np.uint8)
        if conv is None:
            return np.ascontiguousarray(arr), ""
        return cv2.cvtColor(arr, conv), ""
    if data.size == 0:
        return None, "empty compressed image"
    bgr = _imdecode(data)
    if bgr is None:
        return None, f"cannot decode the compressed image (format {getattr(msg, 'format', '?')!r})"
    return _to_rgb(bgr), ""


def camera_from_camera_info(msg) -> Camera | None:
    """:class:`vision.Camera` from a ``sensor_msgs/CameraInfo`` message (ROS 1 or ROS 2 field
    names); None when it is uncalibrated (K all zero)."""
    K = np.asarray(getattr(msg, "k", getattr(msg, "K", None)), float).reshape(3, 3)
    if not np.any(K):
        return None
    d = np.asarray(getattr(msg, "d", getattr(msg, "D", ())), float).ravel()
    model = str(getattr(msg, "distortion_model", "plumb_bob") or "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial", "") and np.any(d):
        raise ValueError(f"distortion model {model!r} is not supported (plumb_bob, rational_polynomial)")
    if len(d) and not np.any(d):
        d = np.zeros(0)
    return Camera.from_K(K, int(msg.width), int(msg.height), tuple(d))


def open_source(path, *, topic: str | None = None, dt: float = 0.05, times: dict | None = None) -> FrameSource:
    """The frame source for ``path``: a video file, an image file or folder, or a ROS bag.

    Raises :class:`InputError` (a ``ValueError``) naming ``path`` when it cannot be read.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    if topic is not None and not (path.suffix.lower() in BAG_SUFFIXES or (path.is_dir() and _bag_dir(path))):
        raise InputError(f"--topic: only for ROS bags; {path} is not a bag")
    if path.is_dir():
        bag = _bag_dir(path)
        if bag is not None:
            return BagSource(bag, topic)
        return FolderSource(path, dt, times)
    if path.suffix.lower() in BAG_SUFFIXES:
        return BagSource(path, topic)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return FolderSource(path.parent, dt, times, files=[path])
    return VideoSource(path, dt)


def _bag_dir(path: Path) -> Path | None:
    """A ROS 2 bag folder (metadata.yaml), or the single .mcap/.db3 file of a folder without images."""
    if (path / "metadata.yaml").is_file():
        return path
    files = [p for p in path.iterdir() if p.is_file()]
    if any(p.suffix.lower() in IMAGE_SUFFIXES for p in files):
        return None
    store = [p for p in files if p.suffix.lower() in (".mcap", ".db3")]
    return store[0] if len(store) == 1 else None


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


def _read_rgb(path, name: str) -> np.ndarray:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{name}: {p}: no such file")
    img, err = _read_image_file(p)
    if img is None:
        raise InputError(f"{name}: {p}: {err}")
    return img


# =========================================================================== the loop
@dataclass
class ReplayOptions:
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
    doc = {}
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
        ref_rgb = _read_rgb(opt.reference, "--reference")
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


def replay_frames(frames, reference: Reference, cfg: ServoConfig, camera: Camera | None = None):
    """Run the servo step over ``frames`` (iterable of :class:`Frame`); yields ``(frame, status,
    result or None, detail)`` per frame. Unreadable frames (no image, wrong size) leave the
    state where it was."""
    camera = camera or reference.camera
    state = StepState()
    for fr in frames:
        img = fr.image
        if img is None:
            yield fr, "unreadable", None, fr.error or "cannot decode the frame"
            continue
        if img.shape[:2] != (camera.height, camera.width):
            yield (
                fr,
                "unreadable",
                None,
                f"frame is {img.shape[1]}x{img.shape[0]}, expected {camera.width}x{camera.height}",
            )
            continue
        try:
            res, new_state = servo_step(img, fr.t, reference, cfg, state, camera)
        except (ValueError, RuntimeError, ArithmeticError, cv2.error, np.linalg.LinAlgError) as exc:
            yield fr, "lost", None, f"servo step failed: {type(exc).__name__}: {_one_line(exc)}"
            continue
        state = new_state
        status = "lost" if res.status in ("lost", "stop") else res.status
        yield fr, status, res, ""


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


def run_replay(opt: ReplayOptions) -> dict:
    """Replay a recording; write the run folder (log.csv, summary.json, video.mp4, plot); return
    the summary (see CLI.md ``replay``). Bad input raises :class:`InputError` / ``ValueError``
    before anything is written; a replay interrupted midway keeps its log and summary."""
    from tqdm import tqdm

    t_start = time.perf_counter()
    s = _setup(opt)
    src, reference, cfg, camera = s.source, s.reference, s.cfg, s.camera
    K = len(reference.measurement)
    run = RunFolder(opt.out)
    logf = CsvLog(run.file("log.csv", "log"), LOG_COLUMNS)
    video = VideoOut(run.file("video.mp4", "video"), src.fps or 1.0 / cfg.dt) if opt.video else None
    counts = {"ok": 0, "partial": 0, "lost": 0, "unreadable": 0}
    summary = {
        "frames": 0,
        "frames_ok": 0,
        "frames_partial": 0,
        "frames_lost": 0,
        "frames_unreadable": 0,
        "fps": math.nan,
        "seed": int(s.doc.get("run", {}).get("seed", 0)) if s.doc else 0,
        "input": src.describe(),
        "reference": str(opt.reference),
        "camera": camera.to_dict(),
        "camera_from": s.camera_from,
        "config": str(opt.config) if opt.config else None,
        "scheme": cfg.scheme,
        "features": cfg.features,
        "n_reference_features": K,
        "interrupted": False,
    }
    bar = tqdm(
        total=src.length if opt.max_frames is None else min(src.length or opt.max_frames, opt.max_frames),
        disable=not opt.progress,
        file=sys.stderr,
        unit="frame",
        dynamic_ncols=True,
        desc="replay",
    )
    first_unreadable, first_lost, converged_at, last = [], [], None, None
    n = 0
    t_loop = time.perf_counter()

    def frames():
        yield from s.first
        yield from s.frames

    try:
        for fr, status, res, detail in replay_frames(frames(), reference, cfg, camera):
            logf.write(_row(fr, status, res, detail, K))
            if video is not None:
                video.write(_annotated(fr, status, res, detail, reference, cfg, camera))
            counts[status] += 1
            n += 1
            if status == "unreadable" and len(first_unreadable) < 20:
                first_unreadable.append({"frame": fr.index, "source": fr.source, "detail": detail})
            if status == "lost" and len(first_lost) < 20:
                first_lost.append(fr.index)
            if res is not None:
                last = res
                if res.converged and converged_at is None:
                    converged_at = fr.index
            bar.update(1)
            if opt.max_frames is not None and n >= opt.max_frames:
                break
    except KeyboardInterrupt:
        summary["interrupted"] = True
    except BaseException as exc:  # recorded, then re-raised: the log keeps the rows written so far
        summary["error"] = f"{type(exc).__name__}: {_one_line(exc)}"
        raise
    finally:
        wall = time.perf_counter() - t_loop
        bar.close()
        logf.close()
        if video is not None:
            video.close()
        src.close()
        summary.update(
            {
                "frames": n,
                "frames_ok": counts["ok"],
                "frames_partial": counts["partial"],
                "frames_lost": counts["lost"],
                "frames_unreadable": counts["unreadable"],
                "fps": n / wall if wall > 0 and n else math.nan,
                "loop_time_s": wall,
                "wall_time_s": time.perf_counter() - t_start,
                "first_converged_frame": converged_at,
                "lost_frames": first_lost,
                "unreadable_frames": first_unreadable,
                "final_feature_error_px": float(last.feature_error_px) if last is not None else math.nan,
                "final_margin": float(last.margin) if last is not None else math.nan,
                "input": src.describe(),
            }
        )
        if video is None:
            run.outputs.pop("video", None)
        if opt.plots and n:
            try:
                from ._plots import replay_plots

                run.outputs.update(replay_plots(run.path))
            except Exception as exc:  # plots must not hide the replay's result
                summary["plot_error"] = f"{type(exc).__name__}: {exc}"
        run.write_summary(summary)
    return summary
