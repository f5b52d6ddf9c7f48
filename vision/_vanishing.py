r"""Intersections of image lines: the vanishing point of parallel 3D lines, segment end points.

Lines are ``x cos θ + y sin θ = ρ`` (normalized coordinates, as :func:`detect_lines`); in
homogeneous form :math:`\ell = (\cos\theta, \sin\theta, -\rho)`.

- :func:`vanishing_point`: the point :math:`p` minimising :math:`\sum_i (\ell_i^T p)^2` with
  :math:`|p| = 1` (the smallest right singular vector of the stacked lines), so two or more
  images of parallel 3D lines (the floor tape's edges) give their common vanishing point, and a
  point at infinity (lines parallel in the image) is reported as such, not as a huge number.
- :func:`line_intersections`: the corners where given pairs of lines meet (a frame's sides), the
  end points of its segments.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["vanishing_point", "line_intersections", "segments_from_corners"]


def _homogeneous(rho, theta) -> np.ndarray:
    rho = np.asarray(rho, float).reshape(-1)
    theta = np.asarray(theta, float).reshape(-1)
    if rho.shape != theta.shape:
        raise ValueError(f"rho, theta: expected the same length, got {rho.size} and {theta.size}")
    return np.column_stack([np.cos(theta), np.sin(theta), -rho])


def vanishing_point(rho, theta) -> tuple[float, float, float]:
    """Common point ``(x, y)`` of N >= 2 lines and its residual, ``(x, y, rms)``.

    ``rms`` is the RMS distance [normalized units] of the point to the lines (0 for exactly
    concurrent lines). Raises ``ValueError`` when the point is at infinity (the lines are
    parallel in the image, within 1e-9) or fewer than 2 lines are given.
    """
    Lh = _homogeneous(rho, theta)
    if len(Lh) < 2:
        raise ValueError(f"vanishing_point: expected >= 2 lines, got {len(Lh)}")
    p = np.linalg.svd(Lh)[2][-1]
    if abs(p[2]) < 1e-9 * np.linalg.norm(p[:2]):
        raise ValueError("vanishing_point: the lines are parallel in the image (vanishing point at infinity)")
    x, y = p[0] / p[2], p[1] / p[2]
    d = Lh @ np.array([x, y, 1.0])
    return float(x), float(y), float(math.sqrt(np.mean(d * d)))


def line_intersections(rho, theta, pairs) -> np.ndarray:
    """``xy`` (P, 2): the intersection of lines ``i`` and ``j`` for each ``(i, j)`` in ``pairs``.

    Raises ``ValueError`` for a pair of parallel lines.
    """
    Lh = _homogeneous(rho, theta)
    out = []
    for i, j in pairs:
        p = np.cross(Lh[i], Lh[j])
        if abs(p[2]) < 1e-12 * max(1.0, abs(p[0]), abs(p[1])):
            raise ValueError(f"line_intersections: lines {i} and {j} are parallel")
        out.append(p[:2] / p[2])
    return np.array(out).reshape(-1, 2)


def segments_from_corners(corners) -> np.ndarray:
    """The closed polygon's sides ``(P, 2, 2)``: corner k to corner k + 1 (normalized)."""
    c = np.asarray(corners, float).reshape(-1, 2)
    return np.stack([c, np.roll(c, -1, axis=0)], axis=1)
