r"""THE image and frame reader: image files, videos, image folders and ROS bags.

Every command reads pixels through this module, so that every command sees the same pixels:
RGB uint8, EXIF orientation applied, gray/alpha resolved to RGB, 16-bit scaled by the high byte.

Frame sources (:func:`open_source`) yield :class:`Frame` objects in stream order: the RGB image
(or ``None`` with a reason when the frame could not be decoded), its time ``t`` [s] and a
``source`` label (file name or frame time).

Times: videos ``frame_index / fps``; image folders ``times[file name]`` when given, else
``index * dt``; bags the message time (``header.stamp``, or the record time when the stamp is
zero), from the first frame.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ._camera import Camera

__all__ = [
    "BAG_SUFFIXES",
    "IMAGE_SUFFIXES",
    "BagSource",
    "FolderSource",
    "Frame",
    "FrameSource",
    "InputError",
    "VideoSource",
    "camera_from_camera_info",
    "decode_image_message",
    "image_truncation",
    "open_source",
    "read_image",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm", ".pnm")
BAG_SUFFIXES = (".bag", ".mcap", ".db3")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"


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


def read_image(path, name: str = "") -> np.ndarray:
    """THE image reader: RGB uint8 (H, W, 3) from an image file, as every command sees it.

    EXIF orientation applied; gray and colour+alpha become RGB (alpha dropped); 16-bit images are
    scaled to 8 bits by their high byte (the same rule as 16-bit bag images). ``name`` (e.g. the
    option, ``--reference``) prefixes the message of the :class:`InputError` raised when the file
    is missing or cannot be decoded.
    """
    p = Path(path)
    label = f"{name}: {p}" if name else str(p)
    if not p.is_file():
        raise InputError(f"{label}: no such file")
    img, err = _read_image_file(p)
    if img is None:
        raise InputError(f"{label}: {err}")
    return img


def _read_image_file(path: Path) -> tuple[np.ndarray | None, str]:
    try:
        data = np.fromfile(str(path), np.uint8)
    except OSError as exc:
        return None, f"cannot read file: {exc.strerror or exc}"
    if data.size == 0:
        return None, "empty file"
    cut = image_truncation(data)
    if cut:  # a decoder would return the part before the cut, with no error
        return None, cut
    bgr = _imdecode(data)
    if bgr is None:
        return None, "cannot decode the image (corrupt or truncated file)"
    return _to_rgb(bgr), ""


def image_truncation(data) -> str | None:
    """Why an encoded PNG or JPEG is incomplete, or None (complete, or another format).

    OpenCV decodes a JPEG cut short without an error (the missing rows grey). JPEG: an
    end-of-image marker must follow the last start-of-scan marker; PNG: the ``IEND`` chunk must
    end the data. Other formats are left to the decoder.
    """
    b = data if isinstance(data, bytes) else np.asarray(data, np.uint8).tobytes()
    if b[:2] == b"\xff\xd8":
        sos = b.rfind(b"\xff\xda")
        if sos < 0 or b.find(b"\xff\xd9", sos) < 0:
            return "truncated JPEG (no end-of-image marker after the image data)"
    elif b[:8] == b"\x89PNG\r\n\x1a\n" and b"IEND" not in b[-64:]:
        return "truncated PNG (no IEND chunk at the end)"
    return None


def _imdecode(data: np.ndarray):
    # IMREAD_COLOR applies the EXIF orientation and gives 3 channels (gray and alpha resolved);
    # ANYDEPTH keeps 16 bits, scaled below by _to_rgb with the one rule (high byte)
    try:
        return cv2.imdecode(data, cv2.IMREAD_COLOR | cv2.IMREAD_ANYDEPTH)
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
        self.fps: float = fps if math.isfinite(fps) and 0 < fps < 1e4 else 1.0 / dt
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
        images: dict[str, list] = {}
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
    cut = image_truncation(data)
    if cut:
        return None, cut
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
