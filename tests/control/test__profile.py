"""Private helpers of control/_profile.py: the grid and the turning-point filter."""

import numpy as np

from vservo.control import SplinePath, turning_points
from vservo.control._profile import _grid, _prominent


def _grid_dense_reference(path, ds, n_min, n_max):
    """The grid by the all-pairs distance (the former implementation), for small inputs."""
    import math

    n = int(np.clip(math.ceil(path.length / ds), n_min, n_max))
    u = np.linspace(path.u_min, path.u_max, n + 1)
    bp = np.asarray(path.breakpoints, float)
    bp = bp[(bp > path.u_min) & (bp < path.u_max)]
    u = np.union1d(u, bp)
    du = (path.u_max - path.u_min) / n
    near = np.abs(u[:, None] - bp[None, :]).min(axis=1)
    return u[~((near > 0) & (near < 1e-6 * du))]


def test_grid_equals_the_all_pairs_version():
    rng = np.random.default_rng(3)
    for n in (5, 50, 700):
        x = np.cumsum(rng.uniform(0.05, 0.3, n))
        P = np.column_stack([x, np.sin(x)])
        path = SplinePath(P)
        for ds, n_min in ((0.01, 100), (0.05, 10), (0.2, 7)):
            np.testing.assert_array_equal(_grid(path, ds, n_min, 8000), _grid_dense_reference(path, ds, n_min, 8000))
    # a uniform node 1e-9 of a cell from a breakpoint is dropped, the breakpoint kept
    path = SplinePath([[0, 0], [0.5 + 1e-10, 0.1], [1, 0]], u=[0.0, 0.5 + 1e-10, 1.0])
    g = _grid(path, 0.1, 10, 10)
    assert 0.5 + 1e-10 in g and 0.5 not in g and g.size == 11


def test_prominent_keeps_real_bumps_and_drops_wiggle():
    x = np.linspace(0, 1, 4001)
    bumps = np.exp(-(((x - 0.3) / 0.05) ** 2)) + 0.6 * np.exp(-(((x - 0.7) / 0.05) ** 2))
    wiggle = 2e-4 * np.sin(2 * np.pi * 800 * x)
    ak = bumps + wiggle
    _, runs = turning_points(ak)
    assert len(runs) > 400
    kept = _prominent(ak, runs, 1e-3 * ak.max())
    assert [round(x[a], 2) for a, _ in kept] == [0.3, 0.7]
    # plateaus and boundary maxima survive, as in turning_points
    ak = np.array([2.0, 1.0, 0.5, 3.0, 3.0, 3.0, 0.2, 0.9, 0.899, 0.9, 0.1, 1.5])
    _, runs = turning_points(ak)
    assert _prominent(ak, runs, 0.01) == [(0, 0), (3, 5), (7, 7), (11, 11)]
    # the highest of two maxima closer than delta
    assert _prominent(ak, runs, 1.0) == [(0, 0), (3, 5), (11, 11)]
