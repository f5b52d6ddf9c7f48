r"""The ellipse of a disk in the image, as the servo feature (x_g, y_g, n20, n11, n02).

The image of a planar disk is an ellipse; the feature is read from the segmented region's
moments (:func:`segment_regions`, sub-pixel coverage weights): centroid
``x_g = m10/a``, ``y_g = m01/a`` and ``n_ij = mu_ij / a`` (normalized coordinates). The same
moments tell how ellipse-like the region is: a filled ellipse has area
:math:`a = 4\pi\sqrt{n_{20} n_{02} - n_{11}^2}` and zero third-order central moments, so
``ellipse_residual = |a / (4π sqrt(det n)) - 1|`` is ~0 for a disk seen whole and grows when it
is cut by the image border, occluded, or is not a disk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._regions import Region, segment_regions

__all__ = ["EllipseMeasure", "ellipse_of_region", "measure_ellipse"]


@dataclass(frozen=True, eq=False)
class EllipseMeasure:
    """One measured ellipse.

    Attributes
    ----------
    values : ndarray, (5,)
        ``(x_g, y_g, n20, n11, n02)``, normalized coordinates.
    m : ndarray, (4, 4)
        The region's raw moments (normalized coordinates), for the interaction matrix.
    centroid_px : ndarray, (2,)
    area_px : float
    ellipse_residual : float
        ``|a / (4π sqrt(n20 n02 - n11²)) - 1|`` (0 for a whole ellipse).
    touches_border : bool
    """

    values: np.ndarray
    m: np.ndarray
    centroid_px: np.ndarray
    area_px: float
    ellipse_residual: float
    touches_border: bool


def ellipse_of_region(region: Region) -> EllipseMeasure:
    """The ellipse feature of a segmented region."""
    m = region.m
    a = float(m[0, 0])
    if not a > 0:
        raise ValueError(f"region: area must be > 0, got {a!r}")
    mu = region.mu
    n20, n11, n02 = mu[2, 0] / a, mu[1, 1] / a, mu[0, 2] / a
    det = n20 * n02 - n11 * n11
    resid = abs(a / (4.0 * math.pi * math.sqrt(det)) - 1.0) if det > 0 else math.inf
    vals = np.array([region.xg, region.yg, n20, n11, n02])
    return EllipseMeasure(
        vals, m.copy(), np.asarray(region.centroid_px, float), float(region.area_px), resid, region.touches_border
    )


def measure_ellipse(
    image, camera, *, color=None, color_tol: float = 60.0, polarity: str = "dark", min_area_px: float = 50.0
):
    """The largest region of ``color`` (RGB 0..255) or ``polarity`` as an ellipse, or None.

    Parameters are those of :func:`segment_regions`. Returns an :class:`EllipseMeasure` (check
    ``touches_border`` and ``ellipse_residual`` before servoing on it) or ``None`` when nothing
    is segmented.
    """
    regions = segment_regions(
        image, camera, color=color, color_tol=color_tol, polarity=polarity, min_area_px=min_area_px
    )
    if not regions:
        return None
    return ellipse_of_region(regions[0])
