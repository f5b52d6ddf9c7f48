import numpy as np
import pytest
from _cases import CASES, clothoid_turn, spline8_path
from _reference import reference_time

from vservo.control import InfeasibleProfile, SplinePath, turning_points, velocity_profile


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    make, kw = CASES[request.param]
    path = make()
    return request.param, path, kw, velocity_profile(path, **kw)


def test_traversal_time_matches_independent_solver(case):
    name, path, kw, prof = case
    kw = dict(kw)
    wheel = kw.pop("wheel", None)
    T_ref, rel_change, _ = reference_time(
        path, kw["at_max"], kw["ar_max"], kw.get("v_max", np.inf), wheel=wheel, n0=8000, levels=2
    )
    assert rel_change < 1e-3, f"{name}: reference not converged ({rel_change:.2e})"
    assert abs(prof.traversal_time - T_ref) / T_ref < 5e-3, (name, prof.traversal_time, T_ref)


def test_constraints_hold_on_the_sampled_trajectory(case):
    """Check the limits on a fine time sampling (not on the solver's own grid values)."""
    name, path, kw, prof = case
    traj = prof.trajectory(0.002)
    at = np.gradient(traj.v, traj.t)
    ar = traj.v * traj.omega
    ratio = (at / kw["at_max"]) ** 2 + (ar / kw["ar_max"]) ** 2
    assert ratio.max() <= 1 + 1e-3, (name, ratio.max())
    assert prof.max_ellipse_ratio <= 1 + 1e-6
    assert traj.v.max() <= kw.get("v_max", np.inf) * (1 + 1e-9)
    if "wheel" in kw:
        r, b, wmax = kw["wheel"]
        assert np.max(np.abs(traj.v) + np.abs(traj.omega) * b / 2) <= r * wmax * (1 + 1e-6)
    # the trajectory really follows the path and ends at its end
    np.testing.assert_allclose([traj.x[-1], traj.y[-1]], path.position([path.u_max])[0], atol=1e-6)
    np.testing.assert_allclose(traj.v[[0, -1]], [0.0, 0.0], atol=1e-9)


def test_long_path_has_many_turning_points():
    path = CASES["long50m"][0]()
    prof = velocity_profile(path, **CASES["long50m"][1])
    assert 45 < path.length < 60
    assert len(prof.turning_points_u) >= 20


def test_flat_curvature_maximum_rides_the_arc_at_the_radial_limit():
    path = clothoid_turn()
    prof = velocity_profile(path, at_max=1.0, ar_max=1.0)
    assert prof.turning_points_u[:2] == pytest.approx([1.5, 1.9], abs=1e-12)
    on_arc = (prof.u >= 1.5) & (prof.u <= 1.9)
    np.testing.assert_allclose(prof.v[on_arc], np.sqrt(1.0 / 4.0), atol=1e-9)
    # a naive strict-maximum search finds no turning point on the arc: the profile would
    # then exceed the radial limit there. Ours never does:
    np.testing.assert_array_less(prof.v**2 * np.abs(prof.kappa), 1.0 + 1e-9)


def test_turning_points_strict_flat_kink_and_boundary():
    ak = np.array([0.0, 1.0, 3.0, 1.0, 2.0, 2.0, 2.0, 0.5, 0.7, 0.9])
    mask, runs = turning_points(ak)
    assert runs == [(2, 2), (4, 6), (9, 9)]
    assert mask.tolist() == [False, False, True, False, True, True, True, False, False, True]
    # kink at a spline knot: |kappa| of a spline with a corner-like waypoint peaks at the knot
    p = SplinePath([[0, 0], [1, 0], [2, 0.0], [2.2, 0.6], [3, 0.6], [4, 0.6]])
    prof = velocity_profile(p, at_max=1.0, ar_max=1.0)
    ak_nodes = np.abs(prof.kappa)
    i_max = int(np.argmax(ak_nodes))
    assert np.isclose(
        ak_nodes[i_max], np.abs(p.curvature(p.u_min + np.linspace(0, 1, 20001) * (p.u_max - p.u_min))).max(), rtol=1e-3
    )
    assert prof.max_ellipse_ratio <= 1 + 1e-6


def test_schedule_inverts_time():
    prof = velocity_profile(spline8_path(), at_max=1.0, ar_max=1.5, v_max=1.5)
    assert np.all(np.diff(prof.t) > 0)
    np.testing.assert_allclose(prof.u_of_t(prof.t[::50]), prof.u[::50], atol=1e-6)
    np.testing.assert_allclose(prof.u_dot_of_u(prof.u[10:-10:50]), prof.u_dot[10:-10:50], rtol=1e-6)


def test_start_and_end_speeds():
    path = spline8_path()
    p = velocity_profile(path, at_max=1.0, ar_max=1.5, v_max=1.5, v_start=0.5, v_end=0.3)
    np.testing.assert_allclose(p.v[[0, -1]], [0.5, 0.3], atol=1e-12)
    p0 = velocity_profile(path, at_max=1.0, ar_max=1.5, v_max=1.5)
    assert p.traversal_time < p0.traversal_time


def test_infeasible_start_speed_says_where_and_why():
    path = clothoid_turn()
    with pytest.raises(InfeasibleProfile, match=r"v_start=3 m/s: cannot brake .* at u=1\.5 .*radial limit") as ei:
        velocity_profile(path, at_max=1.0, ar_max=1.0, v_start=3.0)
    assert isinstance(ei.value, ValueError) and ei.value.u == pytest.approx(1.5)
    with pytest.raises(InfeasibleProfile, match=r"v_start=2 m/s exceeds the limit 1 m/s at u=0 \(v_max\)"):
        velocity_profile(path, at_max=1.0, ar_max=1.0, v_max=1.0, v_start=2.0)
    with pytest.raises(InfeasibleProfile, match=r"v_end=1\.5 m/s: cannot accelerate"):
        velocity_profile(path, at_max=0.1, ar_max=1.0, v_end=1.5)
    with pytest.raises(ValueError, match="at_max: expected a positive"):
        velocity_profile(path, at_max=0.0, ar_max=1.0)


def _ellipse_inside_cells(prof, m=16):
    """The ellipse ratio at m sub-points of every cell: a constant per cell, w = v^2 linear in
    arc length, kappa of the path itself there (not the solver's bound)."""
    tau = np.linspace(0.0, 1.0, m + 1)
    u = prof.u[:-1, None] + tau[None] * np.diff(prof.u)[:, None]
    s = prof.path.arc_length(u.ravel()).reshape(u.shape)
    w = prof.v[:-1, None] ** 2 + 2 * prof.a_t_cells[:, None] * (s - prof.s[:-1, None])
    k = prof.path.curvature(u.ravel()).reshape(u.shape)
    return (prof.a_t_cells[:, None] / prof.at_max) ** 2 + (np.maximum(w, 0) * k / prof.ar_max) ** 2


SHARP = dict(at_max=0.8, ar_max=1.2, v_max=1.5, v_start=0.2, v_end=0.1)


@pytest.mark.parametrize("name", [*sorted(CASES), "clothoid-sharp"])
def test_ellipse_holds_between_the_nodes(name):
    """The profile must hold the ellipse to 1 + 1e-3 everywhere; the test asks 1 + 1e-4."""
    make, kw = (clothoid_turn, SHARP) if name == "clothoid-sharp" else CASES[name]
    prof = velocity_profile(make(), **kw)
    inside = _ellipse_inside_cells(prof)
    assert inside.max() <= 1 + 1e-4, (name, inside.max())
    assert prof.max_ellipse_ratio <= 1 + 1e-9
    # the reported bound covers what the dense check sees
    assert inside.max() <= prof.max_ellipse_ratio + 1e-4


def _lemniscate(n, decimals=None):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False) + 0.1
    d = 1 + np.sin(t) ** 2
    P = np.column_stack([2 * np.cos(t) / d, 2 * np.sin(t) * np.cos(t) / d])
    return np.round(P, decimals) if decimals else P


def test_dense_samples_report_only_the_real_curvature_maxima():
    exact = velocity_profile(SplinePath(_lemniscate(30000)), 1.0, 1.5, v_max=1.5)
    # samples rounded to 1e-11 m: the spline's |kappa| oscillates from knot to knot
    dense = velocity_profile(SplinePath(_lemniscate(30000, decimals=11)), 1.0, 1.5, v_max=1.5)
    _, runs = turning_points(np.abs(dense.kappa))
    assert len(runs) > 5000
    assert 3 <= len(dense.turning_points_u) <= len(exact.turning_points_u) <= 10
    # the lobe tip in the middle of the path (t = pi: |kappa| = 3 / a = 1.5 1/m) is one of them
    mid = dense.path.knots[round((np.pi - 0.1) / (2 * np.pi) * 30000)]
    u_tp = np.array(dense.turning_points_u)
    i = int(np.argmin(np.abs(u_tp - mid)))
    assert abs(u_tp[i] - mid) < 0.01 * dense.path.u_max
    assert abs(dense.path.curvature([u_tp[i]])[0]) == pytest.approx(1.5, abs=0.02)
    # every reported one is also a turning point of the exact path (within 1 % of the length)
    u_ex = np.array(exact.turning_points_u)
    assert np.all(np.min(np.abs(u_tp[:, None] - u_ex[None, :]), axis=1) < 0.01 * dense.path.u_max)
    assert abs(dense.traversal_time - exact.traversal_time) / exact.traversal_time < 2e-3
