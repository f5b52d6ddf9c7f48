"""Paths shared by the profile tests (all seeded / deterministic)."""

import numpy as np

from vservo.control import ClothoidPath, ParametricPath, SplinePath

W8 = 2 * np.pi


def _fig8(u, order):
    A = 0.7
    out = []
    for d in range(order + 1):
        ph = d * np.pi / 2
        out.append(
            np.column_stack(
                [
                    1.1 * (d == 0) + A * W8**d * np.sin(W8 * u + ph),
                    0.9 * (d == 0) + A * (2 * W8) ** d * np.sin(2 * W8 * u + ph),
                ]
            )
        )
    return out


def figure8_path():
    return ParametricPath(_fig8, (0.0, 1.0))


def spline8_path():
    W = np.array([[0, 0], [1, 0.5], [2, -0.3], [3, 0.8], [4, 0], [5, 1], [6, 0.2], [7, 0.5]], float)
    return SplinePath(W)


def clothoid_turn():
    """Line 1 m, clothoid 0.5 m to kappa = 4 1/m, arc 0.4 m (flat maximum), clothoid, line."""
    return ClothoidPath([0, 1.0, 1.5, 1.9, 2.4, 3.4], [0, 0, 4.0, 4.0, 0, 0], start=(0, 0, 0))


def long_path():
    """About 50 m of zig-zag through 22 waypoints: ~20 turns."""
    rng = np.random.default_rng(7)
    x = np.linspace(0, 40, 22)
    y = 0.8 * (-1.0) ** np.arange(22) + rng.uniform(-0.2, 0.2, 22)
    return SplinePath(np.column_stack([x, y]))


CASES = {
    "figure8": (figure8_path, dict(at_max=0.5, ar_max=0.8, v_max=0.8, wheel=(0.03, 0.2, 30.0))),
    "spline8": (spline8_path, dict(at_max=1.0, ar_max=1.5, v_max=1.5)),
    "clothoid": (clothoid_turn, dict(at_max=1.0, ar_max=1.0)),
    "long50m": (long_path, dict(at_max=1.0, ar_max=1.5, v_max=2.0, wheel=(0.05, 0.3, 40.0))),
}
