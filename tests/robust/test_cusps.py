"""Cusps: a path that reverses has curvature 0 at the reversal; it must be reported, never passed.

The cusp parameters are checked against an independent computation (the root of the spline's
derivative from SciPy, the known cusp of a closed-form curve).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from _robust import vservo
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq

from vservo.control import InfeasibleProfile, ParametricPath, SplinePath, velocity_profile


def _semicubical(a: float = 1.0):
    """(t^2, a t^3): the classic cusp at t = 0, where the tangent flips from -x to +x."""

    def fun(t, order):
        out = [np.column_stack([t**2, a * t**3]), np.column_stack([2 * t, 3 * a * t**2])]
        out += [np.column_stack([2 + 0 * t, 6 * a * t]), np.column_stack([0 * t, 6 * a + 0 * t])]
        return out[: order + 1]

    return ParametricPath(fun, (-1.0, 1.3))


def test_closed_form_cusp_is_found_where_it_is():
    c = _semicubical().cusps()
    assert c.shape == (1,) and abs(c[0]) < 1e-5


def test_straight_reversal_between_nodes_matches_the_spline_root():
    x = np.array([0.0, 1.0, 1.9, 1.5, 0.0])
    P = np.column_stack([x, np.zeros_like(x)])
    path = SplinePath(P)
    # independent: chord-length knots, natural spline x(u), the root of x'(u) in the third cell
    u = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(x)))])
    cs = CubicSpline(u, x, bc_type="natural")
    root = brentq(lambda s: cs(s, 1), u[1], u[3])
    c = path.cusps()
    assert c.shape == (1,) and abs(c[0] - root) < 1e-6


def test_no_cusp_on_smooth_paths_including_a_tight_turn():
    t = np.linspace(0, 2 * np.pi, 200)
    circle = SplinePath(np.column_stack([0.05 * np.cos(t), 0.05 * np.sin(t)])[:-1])  # 5 cm radius
    wave = SplinePath(np.column_stack([np.linspace(0, 7, 60), 0.5 * np.sin(1.3 * np.linspace(0, 7, 60))]))
    assert circle.cusps().size == 0 and wave.cusps().size == 0


@pytest.mark.parametrize("ends_at_rest", [True, False])
def test_profile_reports_the_reversal_as_infeasible(ends_at_rest):
    path = _semicubical()
    with pytest.raises(InfeasibleProfile) as e:
        velocity_profile(path, 1.0, 1.0, v_max=1.0, v_start=0.0 if ends_at_rest else 0.1)
    assert e.value.reason == "cusp" and abs(e.value.u) < 1e-5 and "u=" in str(e.value)


@pytest.mark.parametrize("name, u_true", [("cusp_csv", 2.0), ("cusp_between_csv", None)])
def test_cli_profile_of_a_reversing_path_exits_1_with_u(files, name, u_true):
    rc, out, err = vservo("profile", "--path", files[name], "--at-max", "1", "--ar-max", "1", "--v-max", "1", "--json")
    doc = json.loads(out)
    assert rc == 1 and doc["feasible"] is False and "reverses" in doc["reason"]
    if u_true is None:
        x = np.array([0.0, 1.0, 1.9, 1.5, 0.0])
        u = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(x)))])
        cs = CubicSpline(u, x, bc_type="natural")
        u_true = brentq(lambda s: cs(s, 1), u[1], u[3])
    assert abs(doc["u"] - u_true) < 1e-6
    assert "Traceback" not in err
