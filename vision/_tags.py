r"""AprilTag / ArUco fiducials through ``cv2.aruco.ArucoDetector`` with sub-pixel corners.

Corner order is OpenCV's: top-left, top-right, bottom-right, bottom-left of the upright
marker (the order ``solvePnP(..., SOLVEPNP_IPPE_SQUARE)`` expects with object points
``[-s/2, s/2, 0], [s/2, s/2, 0], [s/2, -s/2, 0], [-s/2, -s/2, 0]``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from ._image import as_gray, edge_offsets, fit_line_tls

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
    cs = np.array([np.asarray(c, float).reshape(4, 2) for c in corners])
    if refine == "edges":
        cells = 2 + _BITS.get(family, 6)
        for i in range(len(cs)):
            q0 = cs[i].copy()
            for _ in range(3):  # re-centre the profiles on the refined sides
                q1 = refine_quad_edges(gray, cs[i], cells=cells)
                moved = float(np.max(np.linalg.norm(q1 - cs[i], axis=1)))
                cs[i] = q1
                if moved < 0.05:
                    break
            cell = np.mean(np.linalg.norm(q0 - np.roll(q0, -1, axis=0), axis=1)) / cells
            if np.max(np.linalg.norm(cs[i] - q0, axis=1)) > max(3.0, 0.8 * cell):
                cs[i] = q0  # refinement ran away: keep OpenCV's corners
    order = np.argsort(ids, kind="stable")
    ids, cs = ids[order], cs[order]
    _, first = np.unique(ids, return_index=True)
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
    q = np.asarray(quad_px, float).reshape(4, 2)
    centre = q.mean(axis=0)
    side = float(np.mean(np.linalg.norm(q - np.roll(q, -1, axis=0), axis=1)))
    R = float(np.clip(0.7 * side / cells, 1.0, 4.0))
    lines = []
    for k in range(4):
        a, b = q[k], q[(k + 1) % 4]
        L = float(np.linalg.norm(b - a))
        if L < 4:
            return q
        d = (b - a) / L
        nrm = np.array([d[1], -d[0]])
        if np.dot(nrm, 0.5 * (a + b) - centre) < 0:
            nrm = -nrm  # outward
        m = min(0.15, 1.5 * R / L + 0.05)
        t = np.linspace(m, 1 - m, n_samples)
        P = a[None] + (t * L)[:, None] * d[None]  # (n, 2) points on the side
        off, ok = edge_offsets(gray, P, nrm, R)  # dark inside -> light outside
        if ok.sum() < 5:
            return q
        E = P[ok] + off[ok, None] * nrm[None]
        for _ in range(2):  # TLS line fit with one outlier-rejection pass
            c, n_l = fit_line_tls(E)
            r = (E - c) @ n_l
            keep = np.abs(r) <= max(3 * np.median(np.abs(r)) * 1.4826, 0.05)
            if keep.all() or keep.sum() < 5:
                break
            E = E[keep]
        lines.append(np.array([n_l[0], n_l[1], -n_l @ c]))
    out = np.empty((4, 2))
    for k in range(4):
        p = np.cross(lines[k - 1], lines[k])  # side (k-1 -> k) with side (k -> k+1)
        if abs(p[2]) < 1e-12:
            return q
        out[k] = p[:2] / p[2]
    if np.max(np.linalg.norm(out - q, axis=1)) > max(3.0, 0.8 * side / cells):
        return q
    return out
