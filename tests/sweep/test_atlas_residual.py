"""bench/atlas_residual.py: the unicycle's smallest image error at a lateral offset from the goal.

docs/atlas.md explains the IBVS-segments failures with it (they stall at that minimum), so its
optimiser is checked against an independent dense grid search and its geometry at zero offset.
"""

from __future__ import annotations

import numpy as np
import pytest
from _benchtools import load_bench

from vservo.scenes import load_scene


@pytest.fixture(scope="module")
def ar():
    return load_bench("atlas_residual")


@pytest.fixture(scope="module")
def scene():
    return load_scene("default")


def _points(ar, scene, word):
    return next(P for name, P in ar.feature_points(scene).items() if word in name)


def test_no_offset_no_error(ar, scene):
    for P in ar.feature_points(scene).values():
        e, dx, psi = ar.residual(scene, P, 0.0)
        assert e < 1e-6 and abs(dx) < 1e-6 and abs(psi) < 1e-6


def test_minimum_matches_a_dense_grid(ar, scene):
    """Nelder-Mead's minimum against a brute-force grid over forward offset and heading."""
    P = _points(ar, scene, "frame corners")
    d = 0.010
    e, dx, psi = ar.residual(scene, P, d)
    gx, gy, gphi = scene.goal
    ref = ar._pixels(scene, P, scene.goal)
    best = np.inf
    for fx in np.linspace(-0.004, 0.004, 81):
        for h in np.radians(np.linspace(-1.5, 0.0, 151)):
            q = (gx + fx * np.cos(gphi) - d * np.sin(gphi), gy + fx * np.sin(gphi) + d * np.cos(gphi), gphi + h)
            best = min(best, float(np.sqrt(np.mean(np.sum((ar._pixels(scene, P, q) - ref) ** 2, axis=1)))))
    # the grid (0.1 mm, 0.01 deg) sits 3e-4 px above the minimum here (measured): 0.002 leaves ~7x
    assert e <= best + 1e-9
    assert best - e < 0.002
    # a sideways offset cannot be turned away: the minimum stays well above zero
    assert e > 0.5


def test_wide_frame_leaves_more_error_than_dots(ar, scene):
    """The frame spans the image, the dots a sixth of it: at 10 mm the frame's corners keep > 5x the error."""
    frame = ar.residual(scene, _points(ar, scene, "frame corners"), 0.010)[0]
    dots = ar.residual(scene, _points(ar, scene, "(dots)"), 0.010)[0]
    assert frame > 5 * dots
