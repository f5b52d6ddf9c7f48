r"""Dot (blob) centres with sub-pixel accuracy.

A dot is a dark (or light) roughly elliptical blob. Detection: a local (adaptive) or global
(Otsu) threshold, connected components, shape gates. Measurement: intensity-weighted moments
relative to the *local* background, so the centroid does not depend on global lighting:

.. math::

    w(u, v) = \mathrm{clip}\left(\frac{I_{bg} - I(u, v)}{I_{bg} - I_{fg}}, 0, 1\right), \qquad
    \bar u = \frac{\sum w\,u}{\sum w}, \quad \bar v = \frac{\sum w\,v}{\sum w}

with :math:`I_{bg}` the median of a ring around the blob and :math:`I_{fg}` a low percentile
inside it. ``w`` is the fraction of each pixel covered by the dot (anti-aliased edges count
partially), so the result is the centroid of the projected ellipse.

Perspective bias: the centroid of the projected ellipse is not the projection of the disk's
centre; the offset grows like :math:`f (r/Z)^2` times the obliquity. Two ways to handle it:
keep dots small (radius/distance below ~1/50 keeps it under 0.1 px at f = 500 px), or call
:func:`circle_centre` with the plane normal (from a pose estimate) to get the projected
centre exactly: it is the pole of the plane's vanishing line with respect to the ellipse conic.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ._image import as_gray

__all__ = ["DotSet", "detect_dots", "circle_centre", "ellipse_conic"]

_K5 = np.ones((5, 5), np.uint8)


@dataclass(frozen=True, eq=False)
class DotSet:
    """Dots found in one image, in detection order (sorted by v, then u).

    Attributes
    ----------
    uv_px : ndarray (N, 2)
        Intensity-weighted centroids [px].
    cov_px : ndarray (N, 2, 2)
        Second central moments of the weighted blob [px^2]; for a uniform ellipse the
        semi-axes are 2 * sqrt(eigenvalues).
    area_px : ndarray (N,)
        Weighted area (sum of coverage weights) [px^2].
    contrast : ndarray (N,)
        Background minus foreground level [grey levels].
    """

    uv_px: np.ndarray
    cov_px: np.ndarray
    area_px: np.ndarray
    contrast: np.ndarray

    def __len__(self) -> int:
        return len(self.uv_px)


def _empty() -> DotSet:
    return DotSet(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0), np.zeros(0))


def detect_dots(
    image,
    *,
    polarity: str = "dark",
    threshold: str = "adaptive",
    block_px: int = 51,
    offset: float = 12.0,
    min_area_px: float = 6.0,
    max_area_px: float = 40000.0,
    min_fill: float = 0.55,
    max_aspect: float = 6.0,
    min_contrast: float = 20.0,
    border_px: int = 2,
) -> DotSet:
    """Detect dots and measure their sub-pixel centres.

    Parameters
    ----------
    image : ndarray (H, W) or (H, W, 3|4), uint8
        Grey or RGB(A) image.
    polarity : {"dark", "light"}
        Dots darker (default) or lighter than their surroundings.
    threshold : {"adaptive", "otsu"}
        Segmentation: local mean over ``block_px`` minus ``offset`` grey levels (robust to
        uneven lighting), or one global Otsu threshold.
    block_px : int
        Adaptive threshold window [px], odd; should exceed the largest dot diameter.
    offset : float
        Adaptive threshold margin [grey levels].
    min_area_px, max_area_px : float
        Accepted blob area range [px^2] (thresholded pixels).
    min_fill : float
        Minimum ratio of blob area to bounding-box area (an ellipse has pi/4).
    max_aspect : float
        Maximum ratio of the ellipse's major to minor axis.
    min_contrast : float
        Minimum background-minus-dot contrast [grey levels].
    border_px : int
        Blobs whose bounding box comes closer than this to the image border are rejected
        (a cut dot has a biased centroid).

    Returns
    -------
    DotSet
        Possibly empty (an image without dots is not an error).
    """
    if polarity not in ("dark", "light"):
        raise ValueError(f"polarity: expected 'dark' or 'light', got {polarity!r}")
    if threshold not in ("adaptive", "otsu"):
        raise ValueError(f"threshold: expected 'adaptive' or 'otsu', got {threshold!r}")
    gray = as_gray(image)
    g = gray if polarity == "dark" else 255 - gray  # work on dark dots
    H, W = g.shape
    if threshold == "adaptive":
        blk = int(block_px) | 1
        blk = max(3, min(blk, (min(H, W) - 1) | 1))
        binary = cv2.adaptiveThreshold(g, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, blk, offset)
    else:
        _, binary = cv2.threshold(g, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    if n <= 1:
        return _empty()
    x0, y0, bw, bh, area = (stats[1:, i] for i in range(5))
    keep = (
        (area >= min_area_px)
        & (area <= max_area_px)
        & (area >= min_fill * bw * bh)
        & (x0 >= border_px)
        & (y0 >= border_px)
        & (x0 + bw <= W - border_px)
        & (y0 + bh <= H - border_px)
        & (np.maximum(bw, bh) <= max_aspect * np.minimum(bw, bh) + 2)
    )
    idx = np.nonzero(keep)[0] + 1
    uv, covs, areas, contrasts = [], [], [], []
    gf = g.astype(np.float32)
    for k in idx:
        x, y, w, h = int(stats[k, 0]), int(stats[k, 1]), int(stats[k, 2]), int(stats[k, 3])
        m = max(3, int(0.25 * max(w, h)) + 2)
        xa, ya, xb, yb = max(0, x - m), max(0, y - m), min(W, x + w + m), min(H, y + h + m)
        lab = labels[ya:yb, xa:xb] == k
        roi = gf[ya:yb, xa:xb]
        inner = cv2.dilate(lab.astype(np.uint8), _K5).astype(bool)  # blob + 2 px edge band
        other = (labels[ya:yb, xa:xb] > 0) & ~lab
        ring = ~inner & ~other  # local background around it
        if ring.sum() < 8:
            continue
        bg = float(np.median(roi[ring]))
        vals = roi[lab]
        fg = float(np.partition(vals, len(vals) // 10)[len(vals) // 10])
        c = bg - fg
        if c < min_contrast:
            continue
        wgt = np.clip((bg - roi) / c, 0.0, 1.0)
        wgt[~inner | other] = 0.0
        s = float(wgt.sum())
        if s <= 0:
            continue
        mom = cv2.moments(wgt.astype(np.float32), binaryImage=False)
        cu, cv_ = mom["m10"] / mom["m00"], mom["m01"] / mom["m00"]
        cov = np.array([[mom["mu20"], mom["mu11"]], [mom["mu11"], mom["mu02"]]]) / mom["m00"]
        ev = np.linalg.eigvalsh(cov)
        if ev[0] <= 0 or ev[1] > max_aspect**2 * ev[0]:
            continue
        uv.append((cu + xa, cv_ + ya))
        covs.append(cov)
        areas.append(s)
        contrasts.append(c)
    if not uv:
        return _empty()
    uv_a = np.array(uv)
    order = np.lexsort((uv_a[:, 0], uv_a[:, 1]))
    return DotSet(uv_a[order], np.array(covs)[order], np.array(areas)[order], np.array(contrasts)[order])


def ellipse_conic(uv_px, cov_px) -> np.ndarray:
    r"""Homogeneous conic (3, 3) of the uniform ellipse with centroid ``uv_px`` and covariance ``cov_px``.

    The ellipse is :math:`(u - c)^T (4\Sigma)^{-1} (u - c) = 1`; the conic ``C`` satisfies
    :math:`p^T C p = 0` for homogeneous pixels ``p = (u, v, 1)``.
    """
    c = np.asarray(uv_px, float).reshape(2)
    Si = np.linalg.inv(4.0 * np.asarray(cov_px, float).reshape(2, 2))
    C = np.zeros((3, 3))
    C[:2, :2] = Si
    C[:2, 2] = C[2, :2] = -Si @ c
    C[2, 2] = c @ Si @ c - 1.0
    return C


def circle_centre(uv_px, cov_px, camera, n_c) -> np.ndarray:
    r"""Projection of the centre of a circle from its image ellipse and the plane normal.

    The image of the centre is the pole of the plane's vanishing line
    :math:`l_\infty = K^{-T} n` with respect to the ellipse conic ``C``:
    :math:`p_c \propto C^{-1} l_\infty`.

    Parameters
    ----------
    uv_px : ndarray (N, 2) or (2,)
        Ellipse centroids [px] (from :func:`detect_dots`).
    cov_px : ndarray (N, 2, 2) or (2, 2)
        Ellipse second moments [px^2].
    camera : Camera
        Intrinsics (no distortion assumed at the dot's scale).
    n_c : ndarray (3,) or (N, 3)
        Normal of the dots' plane in the camera frame (either orientation).

    Returns
    -------
    ndarray (N, 2)
        Projected circle centres [px].
    """
    uv = np.asarray(uv_px, float).reshape(-1, 2)
    cov = np.asarray(cov_px, float).reshape(-1, 2, 2)
    n = np.broadcast_to(np.asarray(n_c, float).reshape(-1, 3), (len(uv), 3))
    Kinv_T = np.linalg.inv(camera.K).T
    out = np.empty_like(uv)
    for i in range(len(uv)):
        C = ellipse_conic(uv[i], cov[i])
        p = np.linalg.solve(C, Kinv_T @ n[i])
        out[i] = p[:2] / p[2]
    return out
