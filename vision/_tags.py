r"""AprilTag / ArUco fiducials through ``cv2.aruco.ArucoDetector`` with sub-pixel corners.

Corner order is OpenCV's: top-left, top-right, bottom-right, bottom-left of the upright
marker (the order ``solvePnP(..., SOLVEPNP_IPPE_SQUARE)`` expects with object points
``[-s/2, s/2, 0], [s/2, s/2, 0], [s/2, -s/2, 0], [-s/2, -s/2, 0]``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from ._image import as_gray

__all__ = ["TagSet", "detect_tags", "refine_quad_edges", "TAG_FAMILIES", "tag_corner_ids", "tag_families_in"]

TAG_FAMILIES = {
    "apriltag_36h11": cv2.aruco.DICT_APRILTAG_36h11,
    "apriltag_25h9": cv2.aruco.DICT_APRILTAG_25h9,
    "apriltag_16h5": cv2.aruco.DICT_APRILTAG_16h5,
    "aruco_4x4_50": cv2.aruco.DICT_4X4_50,
    "aruco_5x5_100": cv2.aruco.DICT_5X5_100,
    "aruco_6x6_250": cv2.aruco.DICT_6X6_250,
    "aruco_original": cv2.aruco.DICT_ARUCO_ORIGINAL,
}


@dataclass(frozen=True, eq=False)
class TagSet:
    """Tags found in one image, sorted by id.

    Attributes
    ----------
    ids : ndarray (N,) int
        Marker ids.
    corners_px : ndarray (N, 4, 2)
        Corners [px], OpenCV order TL, TR, BR, BL.
    """

    ids: np.ndarray
    corners_px: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    def corner_ids(self) -> list[str]:
        """Feature ids ``"tag<ID>:<k>"`` for all corners, (4N,) in the order of ``uv_px``."""
        return [f"tag{int(i)}:{k}" for i in self.ids for k in range(4)]

    @property
    def uv_px(self) -> np.ndarray:
        """All corners stacked, (4N, 2) [px]."""
        return self.corners_px.reshape(-1, 2)


def tag_corner_ids(tag_ids) -> list[str]:
    """``["tag<ID>:0", ..., "tag<ID>:3", ...]`` for each id in ``tag_ids``."""
    return [f"tag{int(i)}:{k}" for i in tag_ids for k in range(4)]


@lru_cache(maxsize=16)
def _detector(family: str, refine: str, win: int) -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = {
        "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
        "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
        "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
        "none": cv2.aruco.CORNER_REFINE_NONE,
    }[refine]
    params.cornerRefinementWinSize = win
    params.cornerRefinementMaxIterations = 50
    params.cornerRefinementMinAccuracy = 0.005
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(TAG_FAMILIES[family]), params)


def detect_tags(image, family: str = "apriltag_36h11", *, refine: str = "edges", win_px: int = 5) -> TagSet:
    """Detect fiducial markers.

    Parameters
    ----------
    image : ndarray (H, W) or (H, W, 3|4), uint8
        Grey or RGB(A) image.
    family : str
        One of :data:`TAG_FAMILIES` (default AprilTag 36h11).
    refine : {"edges", "subpix", "contour", "apriltag", "none"}
        Corner refinement. ``edges`` (default): OpenCV's ``CORNER_REFINE_SUBPIX``, then each
        outer side is located at sub-pixel precision (mid-level crossing of intensity profiles
        across the edge), fitted with a line, and the corners are the intersections of
        adjacent sides. ``cornerSubPix`` alone is biased ~0.15 px towards the marker centre
        (the corner is not an isolated X-junction); the edge fit is not.
    win_px : int
        Half-size of the corner refinement window [px].

    Returns
    -------
    TagSet
        Sorted by id; duplicates of an id keep the first detection. Empty if none found.
    """
    if family not in TAG_FAMILIES:
        raise ValueError(f"family: expected one of {sorted(TAG_FAMILIES)}, got {family!r}")
    if refine not in ("edges", "subpix", "contour", "apriltag", "none"):
        raise ValueError(f"refine: expected 'edges', 'subpix', 'contour', 'apriltag' or 'none', got {refine!r}")
    gray = as_gray(image)
    corners, ids, _ = _detector(family, "subpix" if refine == "edges" else refine, int(win_px)).detectMarkers(gray)
    if ids is None or len(ids) == 0:
        return TagSet(np.zeros(0, int), np.zeros((0, 4, 2)))
    ids = np.asarray(ids).ravel().astype(int)
    cs = np.concatenate(corners).reshape(-1, 4, 2).astype(float)
    if refine == "edges":
        cs = _refine_edges_iterated(gray, cs, 2 + _BITS.get(family, 6))
    order = ids.argsort(kind="stable")
    ids, cs = ids[order], cs[order]
    first = np.ones(len(ids), bool)  # the first detection of each id (as np.unique's return_index)
    first[1:] = ids[1:] != ids[:-1]
    return TagSet(ids[first], cs[first])


def tag_families_in(image, skip: str | None = None) -> dict[str, int]:
    """Which tag families the image contains: ``{family: number of tags}`` (families with none left out).

    Every family of :data:`TAG_FAMILIES` but ``skip`` is tried (OpenCV's detector, no
    refinement), most tags first. Used to tell a user who asked for one family what the image
    holds instead (a small dictionary such as 16h5 can also decode a few markers of a larger
    one: the counts say which dominates).
    """
    gray = as_gray(image)
    found = {}
    for fam in TAG_FAMILIES:
        if fam == skip:
            continue
        _, ids, _ = _detector(fam, "none", 5).detectMarkers(gray)
        if ids is not None and len(ids):
            found[fam] = len(np.unique(np.asarray(ids).ravel()))
    return dict(sorted(found.items(), key=lambda kv: -kv[1]))


_BITS = {
    "apriltag_36h11": 6,
    "apriltag_25h9": 5,
    "apriltag_16h5": 4,
    "aruco_4x4_50": 4,
    "aruco_5x5_100": 5,
    "aruco_6x6_250": 6,
    "aruco_original": 5,
}


def refine_quad_edges(gray: np.ndarray, quad_px, *, cells: int = 8, n_samples: int = 24) -> np.ndarray:
    """Refine the corners of a dark square on a light surround by fitting its four sides.

    Parameters
    ----------
    gray : ndarray (H, W) uint8
        Grey image.
    quad_px : ndarray (4, 2)
        Initial corners [px] (error well below one marker cell), in cyclic order.
    cells : int
        Marker width in cells (border included): limits the profile half-length to 0.7 cell,
        so profiles stay on the black border.
    n_samples : int
        Profiles per side.

    Returns
    -------
    ndarray (4, 2)
        Refined corners [px]; the input is returned unchanged where a side cannot be fitted.
    """
    return _refine_pass(as_gray(gray), np.reshape(quad_px, (1, 4, 2)), cells, n_samples)[0][0]


#: Profiles per side (as the former per-side implementation: its results are reproduced).
_PROFILES_PER_SIDE = 24

#: Grey-level step a profile needs between its dark and light ends to be used, as
#: ``edge_offsets``' default (the profile sampling step is vision/_tags_jit.py's).
_MIN_STEP = 15.0


def _refine_edges_iterated(gray: np.ndarray, quads: np.ndarray, cells: int, passes: int = 3) -> np.ndarray:
    """:func:`_refine_pass` repeated (the profiles re-centred on the refined sides) until the
    corners move < 0.05 px, at most ``passes`` times; a quad whose corners ran more than
    ``max(3, 0.8 cell)`` px from OpenCV's keeps OpenCV's. All quads of an image are processed
    together (the per-quad loop of the former implementation, same results)."""
    jit = _kernels()
    q0 = np.array(quads, float).reshape(-1, 4, 2)
    q = q0.copy()
    idx = np.arange(len(q))  # the quads still moving
    for _ in range(passes):
        if not len(idx):
            break
        idx = _refine_at(gray, q, idx, cells, _PROFILES_PER_SIDE, True, jit)
    jit.keep_runaways(q0, q, float(cells))  # refinement ran away: keep OpenCV's corners
    return q


def _refine_pass(gray: np.ndarray, q: np.ndarray, cells: int, n_samples: int, robust: bool = True):
    """One refinement pass of M quads ``q`` (M, 4, 2) float, all at once.

    Per side: ``n_samples`` profiles across it (bilinear, one ``cv2.remap`` for the image),
    the mid-level crossing of each (dark inside -> light outside), a total-least-squares line
    through the crossings (with ``robust``: one outlier-rejection pass), and the corners as
    intersections of adjacent lines. A quad keeps its input corners where a side is under
    4 px, has fewer than 5 valid profiles, or the new corners move more than
    ``max(3, 0.8 cell)`` px.

    Returns the corners (M, 4, 2) and which quads moved by 0.05 px or more (M,) bool.
    """
    out = np.array(q, float).reshape(-1, 4, 2)
    moved = np.zeros(len(out), bool)
    if len(out):
        moved[_refine_at(gray, out, np.arange(len(out)), cells, int(n_samples), robust, _kernels())] = True
    return out, moved


def _refine_at(gray, q, idx, cells, n_samples, robust, jit):
    """:func:`_refine_pass` of the quads ``q[idx]``, in place in ``q`` (M, 4, 2) C-contiguous
    float: the kernels of vision/_tags_jit.py around ``cv2.remap`` and numpy's ``arctan2`` (a
    kernel's, the C library's, would differ from it by an ulp at times: see that module).
    Returns the indices of the quads that moved by 0.05 px or more."""
    cells = float(cells)  # one compiled version for int and float (the arithmetic is float's)
    fused_abs, fused_mul = jit.NUMPY_FUSES
    mxy, R, side, ns, fit, nrm, P = jit.profile_map(q, idx, cells, _unit_steps(n_samples), fused_abs, fused_mul)
    # (the map has M * 4 * n_samples columns: cv2.remap takes fewer than 32767)
    prof = cv2.remap(gray, mxy, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    XY, ok, cnt, c, yx = jit.edge_points(prof, R, ns, nrm, P, _MIN_STEP)
    angle2 = np.arctan2(yx[0], yx[1])
    lines, refit, c2, yx2, anyrefit = jit.drop_outliers(XY, ok, cnt, c, angle2, robust)
    if anyrefit:
        angle2 = np.arctan2(yx2[0], yx2[1])
    return jit.intersect(q, idx, cells, side, fit, cnt, c, lines, refit, c2, angle2)


@lru_cache(maxsize=1)
def _kernels():
    """vision/_tags_jit.py, imported on the first refinement (numba with it). Says so (INFO on the
    ``vservo`` logger, which the CLI prints) when its kernels are not in numba's disk cache yet:
    the first refinement then compiles them, ~11 s, once per install."""
    from . import _tags_jit

    if _tags_jit.cached_on_disk() is False:
        logging.getLogger("vservo").info("compiling the tag edge-fit kernels (once, ~11 s; numba caches them on disk)")
    return _tags_jit


_UNIT_STEPS: dict[int, np.ndarray] = {}


def _unit_steps(n: int) -> np.ndarray:
    """``np.linspace(0, 1, n)``, computed once per ``n``."""
    v = _UNIT_STEPS.get(n)
    if v is None:
        v = _UNIT_STEPS[n] = np.linspace(0.0, 1.0, n)
    return v
