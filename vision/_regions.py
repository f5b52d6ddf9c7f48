r"""Segmented regions and their image moments, in pixels and in normalized coordinates.

Moments of a region :math:`\mathcal R` in normalized coordinates (x, y):

.. math::

    m_{ij} = \iint_{\mathcal R} x^i y^j \,dx\,dy, \qquad
    \mu_{ij} = \iint_{\mathcal R} (x - x_g)^i (y - y_g)^j \,dx\,dy,

area :math:`a = m_{00}`, centroid :math:`x_g = m_{10}/a, y_g = m_{01}/a`, orientation
:math:`\alpha = \tfrac12 \operatorname{atan2}(2\mu_{11}, \mu_{20} - \mu_{02})`, and the
normalized set :math:`a_n = Z^*\sqrt{a^*/a}`, :math:`x_n = a_n x_g`, :math:`y_n = a_n y_g`.

The integrals are sums over pixels weighted by the fraction of each pixel covered by the
region, estimated from the grey level (or colour) between the region's level and the local
background's, so anti-aliased or blurred borders count partially (area error ≪ 1 %); a
plain binary mask would be off by about half the perimeter at a mid-level threshold of a
blurred edge only when the blur is asymmetric, and by the whole border band otherwise.
With pixels :math:`u = f_x x + c_x`, :math:`\mu^{n}_{ij} = \mu^{px}_{ij} / (f_x^{i+1} f_y^{j+1})`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import comb

import cv2
import numpy as np

from ._image import as_gray, check_image

__all__ = ["Region", "segment_regions", "region_moments_from_weights", "normalized_area_features", "match_regions"]


@dataclass(frozen=True, eq=False)
class Region:
    """One segmented region.

    Attributes
    ----------
    area_px : float
        Area [px^2] (sum of coverage weights).
    centroid_px : ndarray (2,)
        Centroid [px].
    m : ndarray (4, 4)
        Raw moments ``m[i, j]`` (i + j <= 3) in normalized coordinates.
    mu : ndarray (4, 4)
        Central moments ``mu[i, j]`` in normalized coordinates.
    mu_px : ndarray (4, 4)
        Central moments in pixels (``mu_px[0, 0]`` = area_px).
    touches_border : bool
        The region reaches the image border (its moments are truncated).
    contour_px : ndarray (M, 2)
        Outer contour of the thresholded mask [px] (for drawing).
    """

    area_px: float
    centroid_px: np.ndarray
    m: np.ndarray
    mu: np.ndarray
    mu_px: np.ndarray
    touches_border: bool = False
    contour_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def a(self) -> float:
        """Area in normalized coordinates."""
        return float(self.m[0, 0])

    @property
    def xg(self) -> float:
        return float(self.m[1, 0] / self.m[0, 0])

    @property
    def yg(self) -> float:
        return float(self.m[0, 1] / self.m[0, 0])

    @property
    def alpha(self) -> float:
        r"""Orientation :math:`\tfrac12\operatorname{atan2}(2\mu_{11}, \mu_{20}-\mu_{02})` [rad], normalized coordinates."""
        return 0.5 * float(np.arctan2(2.0 * self.mu[1, 1], self.mu[2, 0] - self.mu[0, 2]))

    def values(self) -> np.ndarray:
        """(a, x_g, y_g, alpha) in normalized coordinates, (4,)."""
        return np.array([self.a, self.xg, self.yg, self.alpha])

    def normalized(self, Z_star: float, a_star: float) -> np.ndarray:
        """(a_n, x_n, y_n) given the desired depth ``Z_star`` [m] and desired area ``a_star``."""
        return normalized_area_features(self.a, self.xg, self.yg, Z_star, a_star)


def normalized_area_features(a, xg, yg, Z_star, a_star) -> np.ndarray:
    r"""Normalized area features (Tahri & Chaumette 2005).

    .. math:: a_n = Z^* \sqrt{a^* / a}, \quad x_n = a_n x_g, \quad y_n = a_n y_g

    Parameters
    ----------
    a, a_star : float
        Current and desired area (same units: normalized coordinates).
    xg, yg : float
        Current centroid, normalized.
    Z_star : float
        Depth of the target at the desired pose [m].

    Returns
    -------
    ndarray (3,)
        (a_n [m], x_n [m], y_n [m]).
    """
    if not (a > 0 and a_star > 0 and Z_star > 0):
        raise ValueError(f"normalized_area_features: expected a, a_star, Z_star > 0, got {a!r}, {a_star!r}, {Z_star!r}")
    an = Z_star * np.sqrt(a_star / a)
    return np.array([an, an * xg, an * yg])


def region_moments_from_weights(
    weights, camera, offset_px=(0.0, 0.0)
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Moments of a coverage-weight image.

    Parameters
    ----------
    weights : ndarray (h, w) float
        Coverage of each pixel in [0, 1].
    camera : Camera
        Intrinsics for the normalized moments.
    offset_px : (2,)
        Pixel coordinates of ``weights[0, 0]`` in the full image.

    Returns
    -------
    area_px, centroid_px (2,), m (4, 4), mu (4, 4), mu_px (4, 4)
    """
    mo = cv2.moments(np.asarray(weights, np.float32), binaryImage=False)
    a = mo["m00"]
    if a <= 0:
        raise ValueError("weights: empty region (zero total weight)")
    cu = mo["m10"] / a + offset_px[0]
    cv_ = mo["m01"] / a + offset_px[1]
    mu_px = np.zeros((4, 4))
    mu_px[0, 0] = a
    for i, j in ((2, 0), (1, 1), (0, 2), (3, 0), (2, 1), (1, 2), (0, 3)):
        mu_px[i, j] = mo[f"mu{i}{j}"]
    fx, fy = camera.fx, camera.fy
    mu = np.zeros((4, 4))
    for i in range(4):
        for j in range(4 - i):
            mu[i, j] = mu_px[i, j] / (fx ** (i + 1) * fy ** (j + 1))
    xg, yg = camera.pixel_to_normalized([[cu, cv_]])[0]
    m = np.zeros((4, 4))
    for i in range(4):
        for j in range(4 - i):
            m[i, j] = sum(
                comb(i, k) * comb(j, l) * xg ** (i - k) * yg ** (j - l) * mu[k, l]
                for k in range(i + 1)
                for l in range(j + 1)
            )
    return float(a), np.array([cu, cv_]), m, mu, mu_px


def segment_regions(
    image,
    camera,
    *,
    polarity: str = "dark",
    color=None,
    color_tol: float = 60.0,
    min_area_px: float = 50.0,
    max_regions: int = 16,
    band_px: int = 3,
) -> list[Region]:
    """Segment regions and measure their moments.

    Parameters
    ----------
    image : ndarray (H, W) or (H, W, 3|4), uint8
        Grey or RGB(A) image.
    camera : Camera
        Intrinsics.
    polarity : {"dark", "light"}
        Without ``color``: regions darker (default) or lighter than the Otsu threshold.
    color : (3,) RGB in 0..255, optional
        Segment pixels within ``color_tol`` (Euclidean RGB distance) of this colour instead.
    color_tol : float
        Colour distance gate [RGB levels].
    min_area_px : float
        Smallest region kept [px^2].
    max_regions : int
        Keep at most this many regions (largest first).
    band_px : int
        Width of the border band where pixel coverage is estimated [px].

    Returns
    -------
    list of Region
        Largest first; empty if nothing is segmented.
    """
    if polarity not in ("dark", "light"):
        raise ValueError(f"polarity: expected 'dark' or 'light', got {polarity!r}")
    img = check_image(image)
    if color is not None:
        col = np.asarray(color, float).ravel()
        if col.shape != (3,):
            raise ValueError(f"color: expected 3 values (RGB), got {col.shape}")
        if img.ndim == 2:
            raise ValueError("color: given, but the image has one channel")
        rgb = img[..., :3].astype(np.float32)
        dist = np.linalg.norm(rgb - col.astype(np.float32), axis=2)
        mask = (dist < color_tol).astype(np.uint8) * 255
        feat = rgb
    else:
        gray = as_gray(img)
        flag = cv2.THRESH_BINARY_INV if polarity == "dark" else cv2.THRESH_BINARY
        _, mask = cv2.threshold(gray, 0, 255, flag | cv2.THRESH_OTSU)
        if np.ptp(gray) < 20:  # flat image: nothing to segment
            return []
        feat = gray.astype(np.float32)[..., None]
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return []
    H, W = mask.shape
    cand = [k for k in range(1, n) if stats[k, 4] >= min_area_px]
    cand.sort(key=lambda k: -stats[k, 4])
    out = []
    ker_in = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * band_px + 1, 2 * band_px + 1))
    ker_out = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (4 * band_px + 1, 4 * band_px + 1))
    for k in cand[:max_regions]:
        x, y, w, h = stats[k, :4]
        mgn = 2 * band_px + 2
        xa, ya, xb, yb = max(0, x - mgn), max(0, y - mgn), min(W, x + w + mgn), min(H, y + h + mgn)
        lab = (labels[ya:yb, xa:xb] == k).astype(np.uint8)
        F = feat[ya:yb, xa:xb].reshape(yb - ya, xb - xa, -1)
        inner = cv2.erode(lab, ker_in, borderType=cv2.BORDER_REPLICATE).astype(bool)
        grown = cv2.dilate(lab, ker_in).astype(bool)
        outer = cv2.dilate(lab, ker_out).astype(bool) & ~grown & (labels[ya:yb, xa:xb] == 0)
        core = inner if inner.sum() >= 4 else lab.astype(bool)
        if outer.sum() < 4:
            wgt = lab.astype(np.float32)
        else:
            fg = np.median(F[core], axis=0)
            bg = np.median(F[outer], axis=0)
            d = fg - bg
            dd = float(d @ d)
            if dd < 100.0:
                wgt = lab.astype(np.float32)
            else:
                wgt = np.clip(((F - bg) @ d) / dd, 0.0, 1.0).astype(np.float32)
                wgt[core] = 1.0
                wgt[~grown] = 0.0
        touches = bool(x <= 0 or y <= 0 or x + w >= W or y + h >= H)
        area, c, m, mu, mu_px = region_moments_from_weights(wgt, camera, (xa, ya))
        cnts, _ = cv2.findContours(lab, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cnt = max(cnts, key=cv2.contourArea).reshape(-1, 2) + np.array([xa, ya]) if cnts else np.zeros((0, 2))
        out.append(Region(area, c, m, mu, mu_px, touches, cnt.astype(float)))
    return out


def match_regions(
    regions: list[Region], ref_centroid_px, ref_area_px, *, max_dist_px: float = 80.0, area_weight: float = 50.0
) -> np.ndarray:
    """Assign regions to K reference regions by centroid distance and log-area ratio.

    Cost ``|c - c*| + area_weight * |log(a / a*)|`` [px], gated at ``max_dist_px``
    (solved with ``linear_sum_assignment``). Returns ``index (K,)`` into ``regions``, -1 if none.
    """
    from scipy.optimize import linear_sum_assignment

    rc = np.asarray(ref_centroid_px, float).reshape(-1, 2)
    ra = np.asarray(ref_area_px, float).ravel()
    idx = np.full(len(rc), -1)
    if not regions or not len(rc):
        return idx
    c = np.array([r.centroid_px for r in regions])
    a = np.array([r.area_px for r in regions])
    D = np.linalg.norm(c[:, None] - rc[None], axis=2)
    C = D + area_weight * np.abs(np.log(a[:, None] / ra[None]))
    Cg = np.where(max_dist_px >= C, C, 1e9)
    ri, ci = linear_sum_assignment(Cg)
    for i, j in zip(ri, ci):
        if C[i, j] <= max_dist_px:
            idx[j] = i
    return idx
