r"""Camera calibration from views of a chessboard or a ChArUco board (OpenCV's method).

A board is given as ``chessboard:COLSxROWS:SQUARE_M`` (COLS x ROWS *inner* corners) or
``charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT`` (COLS x ROWS *squares*, DICT one of
:data:`CHARUCO_DICTS`). Board points are in the board's frame (metres, z = 0), rows from the
top.

:func:`calibrate_views` finds the board in every view (``cv2.findChessboardCornersSB``, whose
corners are sub-pixel by construction; ``cv2.aruco.CharucoDetector`` for ChArUco), leaves out
the views where it is not found (with the reason), calibrates with ``cv2.calibrateCamera``
(pinhole, 5-coefficient plumb-bob distortion), then leaves out the views whose own RMS
reprojection error is an outlier (:data:`OUTLIER_FACTOR` times the median, at least
:data:`OUTLIER_MIN_PX`) and calibrates again on the rest.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field

import cv2
import numpy as np

from ._camera import Camera
from ._image import as_gray

__all__ = [
    "BoardSpec",
    "CalibrationFailed",
    "CalibrationResult",
    "CHARUCO_DICTS",
    "parse_board",
    "detect_board",
    "calibrate_views",
]

#: ChArUco dictionaries by name
CHARUCO_DICTS = {
    "4x4_50": cv2.aruco.DICT_4X4_50,
    "4x4_100": cv2.aruco.DICT_4X4_100,
    "4x4_250": cv2.aruco.DICT_4X4_250,
    "5x5_100": cv2.aruco.DICT_5X5_100,
    "5x5_250": cv2.aruco.DICT_5X5_250,
    "6x6_250": cv2.aruco.DICT_6X6_250,
    "7x7_250": cv2.aruco.DICT_7X7_250,
    "aruco_original": cv2.aruco.DICT_ARUCO_ORIGINAL,
    "apriltag_36h11": cv2.aruco.DICT_APRILTAG_36h11,
}

#: a view whose RMS reprojection error exceeds this multiple of the views' median is an outlier
#: (a mis-ordered or partly wrong detection gives several times the median; blur and
#: distortion residuals stay within ~2x on the real and rendered sets we tried)
OUTLIER_FACTOR = 3.0
#: ... and exceeds this [px] (so that a set of excellent views does not reject a merely good one)
OUTLIER_MIN_PX = 0.5
#: fewest views with the board found for a calibration (intrinsics + 5 distortion coefficients)
MIN_VIEWS = 3
#: fewest ChArUco corners in a view (a homography needs 4; 6 leaves some redundancy)
MIN_CHARUCO_CORNERS = 6


@dataclass(frozen=True)
class BoardSpec:
    """A calibration board.

    Attributes
    ----------
    kind : {"chessboard", "charuco"}
    cols, rows : int
        Inner corners (chessboard) or squares (ChArUco) across and down.
    square_m : float
        Square side [m].
    marker_m : float
        ChArUco marker side [m] (0 for a chessboard).
    dictionary : str
        ChArUco dictionary name (:data:`CHARUCO_DICTS`; "" for a chessboard).
    """

    kind: str
    cols: int
    rows: int
    square_m: float
    marker_m: float = 0.0
    dictionary: str = ""

    def object_points(self) -> np.ndarray:
        """All corners in the board frame, (N, 3) [m]: chessboard row-major from the top-left
        inner corner; ChArUco in OpenCV's corner-id order."""
        if self.kind == "charuco":
            return np.asarray(self._charuco().getChessboardCorners(), float).reshape(-1, 3)
        c, r = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        return np.column_stack([c.ravel() * self.square_m, r.ravel() * self.square_m, np.zeros(c.size)])

    def _charuco(self):
        board = cv2.aruco.CharucoBoard(
            (self.cols, self.rows),
            self.square_m,
            self.marker_m,
            cv2.aruco.getPredefinedDictionary(CHARUCO_DICTS[self.dictionary]),
        )
        return board

    def describe(self) -> str:
        if self.kind == "chessboard":
            return f"chessboard {self.cols}x{self.rows} inner corners, {self.square_m * 1000:g} mm squares"
        return (
            f"ChArUco {self.cols}x{self.rows} squares of {self.square_m * 1000:g} mm, "
            f"{self.marker_m * 1000:g} mm markers ({self.dictionary})"
        )


def parse_board(text: str) -> BoardSpec:
    """Parse ``chessboard:COLSxROWS:SQUARE_M`` or ``charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT``.

    Raises
    ------
    ValueError
        Naming ``--board``, what was expected and what was found.
    """
    usage = "expected chessboard:COLSxROWS:SQUARE_M or charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT"
    parts = str(text).strip().split(":")
    kind = parts[0].lower()
    if kind not in ("chessboard", "charuco") or len(parts) != (3 if kind == "chessboard" else 5):
        raise ValueError(f"--board: {usage}, got {text!r}")
    m = re.fullmatch(r"(\d+)[xX](\d+)", parts[1])
    if not m:
        raise ValueError(f"--board: COLSxROWS must be two integers like 9x6, got {parts[1]!r}")
    cols, rows = int(m.group(1)), int(m.group(2))
    least = 2 if kind == "chessboard" else 3
    if cols < least or rows < least:
        raise ValueError(f"--board: expected at least {least}x{least}, got {cols}x{rows}")
    try:
        square = float(parts[2])
        marker = float(parts[3]) if kind == "charuco" else 0.0
    except ValueError:
        raise ValueError(f"--board: sizes must be numbers in metres, got {':'.join(parts[2:4])!r}") from None
    if not (np.isfinite(square) and square > 0):
        raise ValueError(f"--board: SQUARE_M must be > 0 m, got {parts[2]!r}")
    if kind == "chessboard":
        return BoardSpec("chessboard", cols, rows, square)
    if not (np.isfinite(marker) and 0 < marker < square):
        raise ValueError(f"--board: MARKER_M must be > 0 and smaller than SQUARE_M ({square} m), got {parts[3]!r}")
    dic = parts[4].lower().removeprefix("dict_")
    if dic not in CHARUCO_DICTS:
        raise ValueError(f"--board: DICT must be one of {', '.join(CHARUCO_DICTS)}, got {parts[4]!r}")
    return BoardSpec("charuco", cols, rows, square, marker, dic)


def detect_board(image, board: BoardSpec) -> tuple[np.ndarray | None, np.ndarray | None, str]:
    """Find the board in one image.

    Returns
    -------
    uv_px : ndarray (N, 2) or None
        Corners found [px] (sub-pixel).
    P_b : ndarray (N, 3) or None
        The same corners in the board frame [m].
    reason : str
        Why nothing was returned ("" when found).
    """
    gray = as_gray(image)
    if board.kind == "chessboard":
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        ok, corners = cv2.findChessboardCornersSB(gray, (board.cols, board.rows), flags=flags)
        if not ok or corners is None:
            return None, None, f"no {board.cols}x{board.rows} chessboard found"
        return np.asarray(corners, float).reshape(-1, 2), board.object_points(), ""
    det = cv2.aruco.CharucoDetector(board._charuco())
    cc, ci, _, mi = det.detectBoard(gray)
    if ci is None or len(ci) < MIN_CHARUCO_CORNERS:
        n_m = 0 if mi is None else len(mi)
        n_c = 0 if ci is None else len(ci)
        return None, None, f"ChArUco board: {n_c} corners ({n_m} markers) found, need {MIN_CHARUCO_CORNERS}"
    ids = np.asarray(ci, int).ravel()
    uv = np.asarray(cc, float).reshape(-1, 2)
    P = board.object_points()[ids]
    # corners on one line cannot give a homography: need a 2-D spread
    if np.linalg.matrix_rank(P[:, :2] - P[:, :2].mean(0), tol=1e-9) < 2:
        return None, None, "ChArUco corners found are collinear"
    return uv, P, ""


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """A calibration and how each view took part.

    Attributes
    ----------
    camera : Camera
        Intrinsics and distortion (plumb-bob k1, k2, p1, p2, k3).
    rms_px : float
        RMS reprojection error over all corners of the views used [px].
    views_used : list of str
    per_view_rms_px : list of float
        RMS reprojection error of each view used [px] (same order).
    views_rejected : list of (str, str)
        (view, reason) of the views left out.
    corners_px : list of ndarray (N_i, 2)
        Corners of each view used [px] (for the coverage plot).
    board : BoardSpec
    """

    camera: Camera
    rms_px: float
    views_used: list
    per_view_rms_px: list
    views_rejected: list
    corners_px: list
    board: BoardSpec
    rvecs: list = field(default_factory=list)
    tvecs: list = field(default_factory=list)


class CalibrationFailed(ValueError):
    """Too few usable views; ``rejected`` lists (view, reason)."""

    def __init__(self, message: str, rejected: list):
        super().__init__(message)
        self.rejected = rejected


def _calibrate(obj, img, size):
    flags = 0
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        [o.astype(np.float32) for o in obj],
        [u.astype(np.float32) for u in img],
        size,
        None,
        None,
        flags=flags,
        criteria=crit,
    )
    per = []
    for o, u, r, t in zip(obj, img, rvecs, tvecs):
        p, _ = cv2.projectPoints(o, r, t, K, dist)
        per.append(float(np.sqrt(np.mean(np.sum((p.reshape(-1, 2) - u) ** 2, axis=1)))))
    return float(rms), K, dist.ravel(), rvecs, tvecs, per


def calibrate_views(views: Iterable, board: BoardSpec, *, min_views: int = MIN_VIEWS) -> CalibrationResult:
    """Calibrate from ``views``, an iterable of ``(name, image)``.

    Views where the board is not found, of another size than the first, or outliers (own RMS
    above ``max(OUTLIER_FACTOR * median, OUTLIER_MIN_PX)`` after the first calibration) are left
    out with the reason.

    Raises
    ------
    CalibrationFailed
        Fewer than ``min_views`` usable views (the reasons in ``.rejected``).
    """
    names, obj, img = [], [], []
    rejected: list = []
    size = None
    for name, image in views:
        if image is None:
            rejected.append((name, "not a readable image"))
            continue
        h, w = image.shape[:2]
        if size is None:
            size = (w, h)
        elif (w, h) != size:
            rejected.append((name, f"size {w}x{h} differs from the first view's {size[0]}x{size[1]}"))
            continue
        uv, P, why = detect_board(image, board)
        if uv is None:
            rejected.append((name, why))
            continue
        names.append(name)
        obj.append(P)
        img.append(uv)
    if size is None or len(names) < min_views:
        raise CalibrationFailed(
            f"board ({board.describe()}) found in {len(names)} views, need at least {min_views}", rejected
        )
    rms, K, dist, rvecs, tvecs, per = _calibrate(obj, img, size)
    limit = max(OUTLIER_FACTOR * float(np.median(per)), OUTLIER_MIN_PX)
    out = [k for k, e in enumerate(per) if e > limit]
    if out and len(names) - len(out) >= min_views:
        for k in out:
            rejected.append((names[k], f"outlier: view RMS {per[k]:.2f} px > {limit:.2f} px"))
        keep = [k for k in range(len(names)) if k not in out]
        names, obj, img = [names[k] for k in keep], [obj[k] for k in keep], [img[k] for k in keep]
        rms, K, dist, rvecs, tvecs, per = _calibrate(obj, img, size)
    cam = Camera.from_K(K, size[0], size[1], tuple(float(d) for d in dist))
    return CalibrationResult(
        cam, rms, names, per, rejected, img, board, [np.ravel(r) for r in rvecs], [np.ravel(t) for t in tvecs]
    )
