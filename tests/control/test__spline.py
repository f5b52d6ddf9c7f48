"""control/_spline.py against scipy.interpolate.CubicSpline (the reference it replaces)."""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline as Scipy

from vservo.control._spline import CubicSpline


@pytest.mark.parametrize("bc", ["natural", "not-a-knot", "clamped", "periodic", ((1, (0.3, -0.2)), (2, (-1.0, 0.5)))])
@pytest.mark.parametrize("n", [2, 3, 4, 7, 200])
def test_matches_scipy(bc, n):
    rng = np.random.default_rng(n)
    x = np.cumsum(rng.uniform(0.1, 2.0, n))
    y = np.column_stack([np.sin(x), rng.normal(size=n)])
    if bc == "periodic":
        y[-1] = y[0]
    try:
        ref = Scipy(x, y, bc_type=bc, axis=0)
    except ValueError as exc:  # e.g. scipy's own limits on 2 points
        pytest.skip(f"scipy: {exc}")
    ours = CubicSpline(x, y, bc_type=bc, axis=0)
    xq = np.concatenate([np.linspace(x[0] - 0.5, x[-1] + 0.5, 777), x])
    for nu in range(4):
        scale = max(1.0, float(np.abs(ref(xq, nu)).max()))
        np.testing.assert_allclose(ours(xq, nu), ref(xq, nu), atol=1e-11 * scale, rtol=0, err_msg=f"nu={nu}")


def test_shapes_and_errors():
    x = np.arange(5.0)
    cs = CubicSpline(x, x**2, bc_type="natural")
    assert cs(2.5).shape == () and cs(np.zeros((3, 2))).shape == (3, 2)
    assert CubicSpline(x, np.ones((5, 2)))(np.zeros(4)).shape == (4, 2)
    with pytest.raises(ValueError, match="strictly increasing"):
        CubicSpline([0, 1, 1], [0, 1, 2])
    with pytest.raises(ValueError, match="nu"):
        cs(1.0, 4)
