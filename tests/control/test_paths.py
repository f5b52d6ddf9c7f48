import numpy as np
import pytest
from _cases import clothoid_turn, figure8_path, spline8_path

from vservo.control import (
    DiffDrive,
    ParametricPath,
    load_path_csv,
    load_path_toml,
    path_between_poses,
    unicycle_step,
)


def _paths():
    return {
        "spline": spline8_path(),
        "hermite": path_between_poses((0, 0, 0.3), (2.0, 1.0, 2.0), kappa_start=0.5, kappa_end=-1.0),
        "clothoid": clothoid_turn(),
        "figure8": figure8_path(),
    }


@pytest.mark.parametrize("name", ["spline", "hermite", "clothoid", "figure8"])
def test_derivatives_match_finite_differences(name):
    p = _paths()[name]
    rng = np.random.default_rng(3)
    span = p.u_max - p.u_min
    u = p.u_min + span * (0.02 + 0.96 * rng.random(25))
    # stay away from breakpoints, where 3rd derivatives jump
    bp = np.asarray(p.breakpoints)
    u = u[np.min(np.abs(u[:, None] - bp[None, :]), axis=1) > 1e-3 * span]
    h = 1e-5 * span
    D = p.derivatives(u, 3)
    Dp = p.derivatives(u + h, 3)
    Dm = p.derivatives(u - h, 3)
    for order in range(3):
        fd = (Dp[order] - Dm[order]) / (2 * h)
        scale = max(1.0, np.abs(D[order + 1]).max())
        np.testing.assert_allclose(fd, D[order + 1], atol=1e-5 * scale, err_msg=f"order {order + 1}")


def test_hermite_meets_the_poses_and_curvatures():
    qs, qg = (0.0, 0.0, 0.3), (2.0, 1.0, 2.0)
    p = path_between_poses(qs, qg, tangent_length=1.7, kappa_start=0.5, kappa_end=-1.0)
    np.testing.assert_allclose(p.position([0.0, 1.0]), [qs[:2], qg[:2]], atol=1e-12)
    np.testing.assert_allclose(p.heading([0.0, 1.0]), [qs[2], qg[2]], atol=1e-12)
    np.testing.assert_allclose(p.curvature([0.0, 1.0]), [0.5, -1.0], atol=1e-12)
    np.testing.assert_allclose(p.speed([0.0, 1.0]), [1.7, 1.7], atol=1e-12)


def test_arc_length_and_curvature_of_a_circle():
    R = 0.8
    circ = ParametricPath(
        lambda u, o: [
            np.column_stack([R * np.cos(u + d * np.pi / 2), R * np.sin(u + d * np.pi / 2)]) for d in range(o + 1)
        ],
        (0, 3.0),
    )
    np.testing.assert_allclose(circ.length, 3.0 * R, atol=1e-10)
    np.testing.assert_allclose(circ.arc_length([1.0, 2.5]), [R, 2.5 * R], atol=1e-10)
    np.testing.assert_allclose(circ.curvature([0.3, 2.0]), 1 / R, atol=1e-12)


def test_clothoid_path_geometry():
    p = clothoid_turn()
    np.testing.assert_allclose(p.curvature([0.5, 1.25, 1.7, 2.15, 3.0]), [0, 2.0, 4.0, 2.0, 0], atol=1e-12)
    # heading gain = integral of kappa = 0.5*4*0.5*2 + 4*0.4 = 3.6 rad
    np.testing.assert_allclose(p.heading([3.4])[0], np.arctan2(np.sin(3.6), np.cos(3.6)), atol=1e-12)
    # |p'| = 1: parameter is arc length
    np.testing.assert_allclose(p.length, 3.4, atol=1e-12)
    # position integrates the tangent: compare with a fine trapezoid of (cos phi, sin phi)
    s = np.linspace(0, 3.4, 200001)
    ph = np.unwrap(p.heading(s))
    x = np.trapezoid(np.cos(ph), s)
    y = np.trapezoid(np.sin(ph), s)
    np.testing.assert_allclose(p.position([3.4])[0], [x, y], atol=1e-8)


def test_spline_interpolates_and_is_c2_at_knots():
    p = spline8_path()
    np.testing.assert_allclose(p.position(p.knots), p.points, atol=1e-12)
    k = p.knots[1:-1]
    for order in (0, 1, 2):
        a = p.derivatives(k - 1e-9, 2)[order]
        b = p.derivatives(k + 1e-9, 2)[order]
        np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_allclose(p.curvature([p.u_min, p.u_max]), 0.0, atol=1e-12)  # natural


def test_csv_chord_length_and_u_column(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("x,y\n0,0\n3,4\n6,8\n")
    p = load_path_csv(f)
    np.testing.assert_allclose(p.knots, [0, 5, 10], atol=1e-12)
    np.testing.assert_allclose(p.length, 10.0, atol=1e-9)
    g = tmp_path / "pu.csv"
    g.write_text("u,x,y\n0,0,0\n1,1,0\n2,2,1\n3,3,1\n")
    q = load_path_csv(g)
    np.testing.assert_allclose(q.knots, [0, 1, 2, 3], atol=0)


@pytest.mark.parametrize(
    "text,match",
    [
        ("x,z\n0,0\n1,1\n", r"missing column 'y'"),
        ("x,y\n0,0\n1,abc\n2,2\n", r"row 3, column 'y': expected a number, got 'abc'"),
        ("x,y\n0,0\n1,nan\n", r"row 3, column 'y': expected a finite number"),
        ("x,y\n0,0\n1,1\n1,1\n", r"row 4, columns 'x','y': point repeats"),
        ("u,x,y\n0,0,0\n1,1,1\n1,2,2\n", r"row 4, column 'u': expected strictly increasing"),
        ("x,y\n0,0\n", r"at least 2 data rows"),
    ],
)
def test_csv_bad_input_names_file_column_row(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(ValueError, match=match) as ei:
        load_path_csv(f)
    assert "bad.csv" in str(ei.value)


def test_toml_waypoints(tmp_path):
    f = tmp_path / "w.toml"
    f.write_text("waypoints = [[0, 0], [1, 1], [2, 0]]\n")
    p = load_path_toml(f)
    np.testing.assert_allclose(p.position(p.knots), [[0, 0], [1, 1], [2, 0]], atol=1e-12)
    g = tmp_path / "bad.toml"
    g.write_text("points = [[0, 0]]\n")
    with pytest.raises(ValueError, match="missing key 'waypoints'"):
        load_path_toml(g)


def test_unicycle_exact_arc_against_fine_integration():
    q0 = np.array([0.3, -0.2, 0.7])
    for v, w in [(0.8, 2.5), (0.5, 0.0), (-0.3, -4.0), (0.0, 1.0)]:
        q = q0.copy()
        for _ in range(20000):
            q = unicycle_step(q, v, w, 0.5 / 20000, "euler")
        np.testing.assert_allclose(unicycle_step(q0, v, w, 0.5), q, atol=2e-5)
        # exact steps compose: two halves = one whole (Euler does not)
        np.testing.assert_allclose(
            unicycle_step(unicycle_step(q0, v, w, 0.25), v, w, 0.25), unicycle_step(q0, v, w, 0.5), atol=1e-12
        )
    e2 = unicycle_step(unicycle_step(q0, 0.8, 2.5, 0.25, "euler"), 0.8, 2.5, 0.25, "euler")
    assert np.abs(e2 - unicycle_step(q0, 0.8, 2.5, 0.5, "euler")).max() > 1e-3


def test_diff_drive_wheels_and_saturation():
    dd = DiffDrive(r=0.05, b=0.3, omega_wheel_max=20.0)
    wR, wL = dd.wheel_speeds(0.5, 2.0)
    np.testing.assert_allclose([wR, wL], [(0.5 + 0.3) / 0.05, (0.5 - 0.3) / 0.05], atol=1e-12)
    np.testing.assert_allclose(dd.from_wheels(wR, wL), (0.5, 2.0), atol=1e-12)
    (v, w), scale = dd.saturate((1.5, 4.0))  # wheels 42 and 18 rad/s -> scaled by 20/42
    np.testing.assert_allclose(scale, 20.0 / 42.0, atol=1e-12)
    np.testing.assert_allclose(w / v, 4.0 / 1.5, atol=1e-12)
    np.testing.assert_allclose(max(map(abs, dd.wheel_speeds(v, w))), 20.0, atol=1e-12)
    u, scale = dd.saturate((0.2, 0.1))
    assert u.tolist() == [0.2, 0.1] and scale == 1.0
    np.testing.assert_allclose(dd.v_limit(2.0), 0.05 * 20 / (1 + 0.3), atol=1e-12)
    # body limits: the same rule (one factor for the whole command, direction kept)
    u, scale = DiffDrive(omega_wheel_max=np.inf, v_max=1.0, omega_max=15.0).saturate((2.0, -20.0))
    np.testing.assert_allclose(u, (1.0, -10.0), atol=1e-12)
    assert scale == 0.5
    with pytest.raises(ValueError, match="DiffDrive.r"):
        DiffDrive(r=0.0)
