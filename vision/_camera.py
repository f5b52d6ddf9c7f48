r"""Pinhole camera model with optional OpenCV distortion, and calibration files.

Pixels ``uv_px`` (N, 2) follow OpenCV: the centre of the top-left pixel is (0, 0), u to the
right, v down. Normalized coordinates ``xy = (X/Z, Y/Z)`` are undistorted.

.. math:: u = f_x x + c_x, \qquad v = f_y y + c_y

Calibration files: OpenCV FileStorage YAML (``camera_matrix``, ``distortion_coefficients``,
``image_width``, ``image_height``) and ROS ``camera_info`` YAML are both read; both are written.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from ._geometry import Mat, Vec

__all__ = ["Camera", "CalibrationError", "load_camera", "save_camera"]


class CalibrationError(ValueError):
    """A calibration file could not be read: the message names the file and the field."""


@dataclass(frozen=True)
class Camera:
    """Intrinsics and image size of a pinhole camera.

    Parameters
    ----------
    fx, fy : float
        Focal lengths [px], > 0.
    cx, cy : float
        Principal point [px], OpenCV convention (pixel centres at integers).
    width, height : int
        Image size [px], > 0.
    dist : tuple of float
        OpenCV distortion coefficients (k1, k2, p1, p2[, k3, ...]); empty or zeros for none.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    dist: tuple[float, ...] = field(default=())

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            val = getattr(self, name)
            if not (np.isfinite(val) and val > 0):
                raise ValueError(f"Camera.{name}: expected a focal length > 0 px, got {val!r}")
        for name in ("cx", "cy"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"Camera.{name}: expected a finite value, got {getattr(self, name)!r}")
        for name in ("width", "height"):
            val = getattr(self, name)
            if int(val) != val or val <= 0:
                raise ValueError(f"Camera.{name}: expected a positive integer, got {val!r}")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        d = tuple(float(x) for x in self.dist)
        if len(d) not in (0, 4, 5, 8, 12, 14):
            raise ValueError(f"Camera.dist: expected 0, 4, 5, 8, 12 or 14 coefficients, got {len(d)}")
        if not all(np.isfinite(d)):
            raise ValueError(f"Camera.dist: expected finite values, got {d}")
        object.__setattr__(self, "dist", d)
        object.__setattr__(self, "_distorted", any(abs(x) > 0 for x in d))
        object.__setattr__(self, "_f", np.array([self.fx, self.fy], dtype=float))
        object.__setattr__(self, "_c", np.array([self.cx, self.cy], dtype=float))

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_K(cls, K, width: int, height: int, dist=()) -> Camera:
        """Camera from a 3x3 intrinsic matrix ``K``."""
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3):
            raise ValueError(f"K: expected shape (3, 3), got {K.shape}")
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], width, height, tuple(np.ravel(dist)))

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float) -> Camera:
        """Square-pixel camera with the principal point at the image centre."""
        f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2.0)
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)

    def scaled(self, width: int, height: int) -> Camera:
        """The same camera at another resolution (intrinsics scaled, pixel centres kept)."""
        sx, sy = width / self.width, height / self.height
        return Camera(
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            width,
            height,
            self.dist,
        )

    # ----------------------------------------------------------------- properties
    @property
    def K(self) -> Mat:
        """Intrinsic matrix (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        """True if any distortion coefficient is non-zero."""
        return self._distorted

    # computed once in __post_init__ (the class is frozen): project() asks on every call
    _distorted: bool = field(default=False, init=False, repr=False, compare=False)
    _f: np.ndarray = field(default_factory=lambda: np.ones(2), init=False, repr=False, compare=False)
    _c: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False, repr=False, compare=False)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) [px]."""
        return self.width, self.height

    # ----------------------------------------------------------------- conversions
    def pixel_to_normalized(self, uv_px) -> Mat:
        """Pixels (N, 2) -> undistorted normalized coordinates (N, 2)."""
        uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
        if self.has_distortion and len(uv):
            crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
            # the default runs 5 fixed iterations: too few towards the corners with strong distortion
            out = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, np.array(self.dist), None, None, None, crit)
            return np.asarray(out, float).reshape(-1, 2)
        return np.column_stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy])

    def normalized_to_pixel(self, xy) -> Mat:
        """Normalized coordinates (N, 2) -> pixels (N, 2), applying the distortion model."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if self.has_distortion and len(xy):
            P = np.column_stack([xy, np.ones(len(xy))])
            uv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), self.K, np.array(self.dist))
            return np.asarray(uv, float).reshape(-1, 2)
        return np.column_stack([self.fx * xy[:, 0] + self.cx, self.fy * xy[:, 1] + self.cy])

    def project(self, P_c) -> tuple[Mat, Vec]:
        """Project points in the camera frame (N, 3) [m] to pixels.

        Returns ``(uv_px (N, 2), Z (N,))``. Points with Z <= 0 get NaN pixels; check ``Z > 0``.
        """
        P = np.asarray(P_c, dtype=float).reshape(-1, 3)
        Z = P[:, 2].copy()
        if len(Z) and Z.min() > 0 and not self._distorted:  # the common case: one division, no masks
            uv = P[:, :2] / Z[:, None]
            uv *= self._f
            uv += self._c
            return uv, Z
        behind = Z <= 0
        uv = self.normalized_to_pixel(P[:, :2] / np.where(behind, 1.0, Z)[:, None])
        uv[behind] = np.nan
        return uv, Z

    def project_world(self, wTc, P_w) -> tuple[Mat, Vec]:
        """Project world points (N, 3) seen from camera pose ``wTc`` (4, 4)."""
        wTc = np.asarray(wTc, dtype=float)
        R, t = wTc[:3, :3], wTc[:3, 3]
        P_c = (np.asarray(P_w, dtype=float).reshape(-1, 3) - t) @ R
        return self.project(P_c)

    def in_view(self, uv_px, margin: float = 0.0) -> NDArrayBool:
        """Boolean mask (N,): pixel inside the image, at least ``margin`` px from the border."""
        uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
        lo = -0.5 + margin
        u, v = uv[:, 0], uv[:, 1]
        # comparisons with NaN are False: non-finite pixels are out of view without a separate test
        return (u >= lo) & (u <= self.width - 0.5 - margin) & (v >= lo) & (v <= self.height - 0.5 - margin)

    def undistort_image(self, image):
        """Undistorted copy of an image taken by this camera (same K)."""
        if not self.has_distortion:
            return image
        return cv2.undistort(image, self.K, np.array(self.dist))

    def to_dict(self) -> dict:
        return {
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "dist": list(self.dist),
        }


NDArrayBool = np.ndarray


# --------------------------------------------------------------------- calibration files
def _ros_matrix(doc: dict, key: str, rows: int, cols: int, path: Path, optional=False):
    if key not in doc:
        if optional:
            return None
        raise CalibrationError(f"{path}: missing field '{key}'")
    node = doc[key]
    data = node.get("data") if isinstance(node, dict) else node
    try:
        arr = np.asarray(data, dtype=float).ravel()
    except (TypeError, ValueError):
        raise CalibrationError(f"{path}: field '{key}': expected a list of numbers, got {data!r}") from None
    if rows and cols and arr.size != rows * cols:
        raise CalibrationError(f"{path}: field '{key}': expected {rows * cols} values, got {arr.size}")
    return arr.reshape(rows, cols) if rows and cols else arr


def _read_size(doc, key, path):
    if key not in doc:
        raise CalibrationError(f"{path}: missing field '{key}'")
    val = doc[key]
    if not isinstance(val, (int, float)) or int(val) != val or val <= 0:
        raise CalibrationError(f"{path}: field '{key}': expected a positive integer, got {val!r}")
    return int(val)


def load_camera(path) -> Camera:
    """Read a calibration file (OpenCV FileStorage YAML/XML/JSON, or ROS ``camera_info`` YAML).

    Raises ``CalibrationError`` (a ``ValueError``) naming the file and the field at fault.
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: calibration file not found")
    text = path.read_text(errors="replace")
    if text.lstrip().startswith("%YAML") or "opencv-matrix" in text or path.suffix.lower() in (".xml", ".json"):
        return _load_opencv(path)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise CalibrationError(f"{path}: expected a mapping of calibration fields, got {type(doc).__name__}")
    if "K" in doc and "camera_matrix" not in doc:  # a ROS 2 CameraInfo message dumped as YAML
        doc = {
            "camera_matrix": doc["K"] if "k" not in doc else doc["k"],
            "image_width": doc.get("width"),
            "image_height": doc.get("height"),
            "distortion_coefficients": doc.get("D", []),
        }
    K = _ros_matrix(doc, "camera_matrix", 3, 3, path)
    dist = _ros_matrix(doc, "distortion_coefficients", 0, 0, path, optional=True)
    width = _read_size(doc, "image_width", path)
    height = _read_size(doc, "image_height", path)
    return _camera_checked(K, width, height, dist if dist is not None else (), path)


def _camera_checked(K, width, height, dist, path) -> Camera:
    if K[2, 2] != 1 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0:
        raise CalibrationError(
            f"{path}: field 'camera_matrix': expected [[fx,0,cx],[0,fy,cy],[0,0,1]], got {K.tolist()}"
        )
    try:
        return Camera.from_K(K, width, height, tuple(np.ravel(dist)))
    except ValueError as exc:
        raise CalibrationError(f"{path}: {exc}") from None


def _load_opencv(path: Path) -> Camera:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise CalibrationError(f"{path}: OpenCV could not parse the file")
        node = fs.getNode("camera_matrix")
        if node.empty():
            raise CalibrationError(f"{path}: missing field 'camera_matrix'")
        K = node.mat()
        if K is None or K.shape != (3, 3):
            raise CalibrationError(f"{path}: field 'camera_matrix': expected a 3x3 matrix")
        d = fs.getNode("distortion_coefficients")
        dist = () if d.empty() or d.mat() is None else tuple(d.mat().ravel())
        size = []
        for key in ("image_width", "image_height"):
            n = fs.getNode(key)
            if n.empty() or not n.isInt() and not n.isReal():
                raise CalibrationError(f"{path}: missing field '{key}'")
            val = n.real()
            if int(val) != val or val <= 0:
                raise CalibrationError(f"{path}: field '{key}': expected a positive integer, got {val!r}")
            size.append(int(val))
    finally:
        fs.release()
    return _camera_checked(np.asarray(K, dtype=float), size[0], size[1], dist, path)


def save_camera(camera: Camera, path, fmt: str = "opencv", name: str = "vservo") -> Path:
    """Write a calibration file: ``fmt`` = ``"opencv"`` (FileStorage YAML) or ``"ros"`` (camera_info)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    dist = np.array(camera.dist if camera.dist else (0.0,) * 5, dtype=float)
    if fmt == "opencv":
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", camera.width)
        fs.write("image_height", camera.height)
        fs.write("camera_matrix", camera.K)
        fs.write("distortion_coefficients", dist.reshape(1, -1))
        fs.release()
    elif fmt == "ros":
        P = np.hstack([camera.K, np.zeros((3, 1))])
        doc = {
            "image_width": camera.width,
            "image_height": camera.height,
            "camera_name": name,
            "camera_matrix": {"rows": 3, "cols": 3, "data": camera.K.ravel().tolist()},
            "distortion_model": "plumb_bob",
            "distortion_coefficients": {"rows": 1, "cols": len(dist), "data": dist.tolist()},
            "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).ravel().tolist()},
            "projection_matrix": {"rows": 3, "cols": 4, "data": P.ravel().tolist()},
        }
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
    else:
        raise ValueError(f"fmt: expected 'opencv' or 'ros', got {fmt!r}")
    return path
