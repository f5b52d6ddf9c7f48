"""`vservo sim` with the new feature names: convergence on the free camera and the unicycle.

Run stops at the config's stop_error (1e-4 on the feature error norm; luminance: 0.05 grey-level
RMS on the finest level); the assertions on the pose are the tighter acceptance limits.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vservo.servo import load_sim_config, simulate
from vservo.servo.app.cli import main
from vservo.vision import make_T, thetau, thetau_to_R

DATA = Path(__file__).resolve().parents[2] / "data" / "sim"


# measured (README table): steps, final position error
@pytest.mark.parametrize(
    "name, max_pos_m, max_rot_rad",
    [
        ("segments", 1e-4, 2e-4),
        ("polar", 2e-3, 3e-3),
        ("points3d", 2e-4, 5e-4),
        ("depth", 2e-4, 5e-4),
    ],
)
def test_free_camera_example_converges(name, max_pos_m, max_rot_rad, capsys):
    rc = main(["sim", "--config", str(DATA / f"{name}.toml"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["converged"], out["reason"]
    assert out["final_error_norm"] < 1e-4
    assert out["final_position_error_m"] < max_pos_m and out["final_rotation_error_rad"] < max_rot_rad


def test_segments_normalized_form_converges():
    cfg = load_sim_config(DATA / "segments.toml")
    doc = {"segment_form": "normalized"}
    r = simulate(load_sim_config({**_doc(DATA / "segments.toml"), **doc}))
    assert r.converged and r.final_position_error_m < 1e-4 and r.final_rotation_error_rad < 2e-4
    assert cfg.extra["normalized"] is False


def _doc(path):
    import tomllib

    return tomllib.loads(path.read_text())


def test_ellipse_converges_but_for_the_roll_about_the_normal():
    """Five features: the circle's normal and centre converge, the roll about the normal stays."""
    cfg = load_sim_config(DATA / "ellipse.toml")
    r = simulate(cfg)
    assert r.converged and r.final_error_norm < 1e-4
    assert r.final_position_error_m < 6e-3  # measured 4.1 mm (n_ij ~ 1e-2: weak on depth)
    # the start's roll about the optical axis (50 deg, the normal at the goal) is not observed
    start_roll = np.linalg.norm(thetau(cfg.goal[:3, :3].T @ cfg.start[:3, :3]))
    assert r.final_rotation_error_rad == pytest.approx(0.877, abs=0.01) and start_roll > 0.85


def test_vanishing_point_servoes_the_rotation_only():
    cfg = load_sim_config(DATA / "vanishing.toml")
    r = simulate(cfg)
    assert r.converged and r.final_error_norm < 1e-4
    # translation is not observed: the 5 cm offset of the start stays
    assert r.final_position_error_m == pytest.approx(0.05, abs=1e-6)
    # the tilt and pan go; the roll about the strips' direction (not seen) is what is left
    hist = r.history["rotation_error_rad"]
    assert hist[-1] < 0.25 * hist[0]


# ------------------------------------------------------------------------- unicycle
WALL = [[2.997, 0.1, 0.2], [2.997, -0.1, 0.2], [2.997, -0.1, 0.4], [2.997, 0.1, 0.4]]
UNI = dict(
    robot="unicycle",
    camera=dict(fx=554.3, fy=554.3, cx=319.5, cy=239.5, width=640, height=480),
    target={"points": WALL},
    dt=0.1,
    gain=0.5,
    max_steps=2000,
    stop_error=1e-4,
    mount={"offset": [0.1, 0.0, 0.3]},
    goal={"x": 2.3, "y": 0.0, "phi_deg": 0.0},
)


@pytest.mark.parametrize("kind", ["ellipse", "segments", "polar", "points3d", "depth"])
def test_unicycle_converges_from_half_a_metre_back(kind):
    r = simulate(load_sim_config({**UNI, "features": kind, "start": {"x": 1.8, "y": 0.0, "phi_deg": 0.0}}))
    assert r.converged, r.reason
    assert r.final_position_error_m < 2e-3 and r.final_rotation_error_rad < 1e-6


@pytest.mark.parametrize("kind", ["ellipse", "points3d"])
def test_unicycle_converges_from_a_heading_error(kind):
    """10 deg of heading at the goal position: these kinds converge; segments, polar and depth
    stop at a lateral offset of 0.3-1.4 mm (the 2-DOF local minimum, README)."""
    r = simulate(load_sim_config({**UNI, "features": kind, "start": {"x": 2.3, "y": 0.0, "phi_deg": 10.0}}))
    assert r.converged, r.reason
    assert r.final_position_error_m < 1e-3 and r.final_rotation_error_rad < 1e-3


# ------------------------------------------------------------------------- luminance
def _luminance_start(seed):
    cfg = _doc(DATA / "luminance_poster.toml")
    rng = np.random.default_rng(seed)
    d = rng.normal(size=3)
    d *= 0.10 / np.linalg.norm(d)
    a = rng.normal(size=3)
    a *= math.radians(10.0) / np.linalg.norm(a)
    goal = np.array(cfg["goal"]["wTc"], float)
    cfg["start"] = {"wTc": (goal @ make_T(thetau_to_R(a), d)).tolist()}
    return cfg


def test_luminance_example_converges_from_10cm_10deg(capsys):
    rc = main(["sim", "--config", str(DATA / "luminance_poster.toml"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["converged"]
    assert out["final_error_norm"] < 0.05
    assert out["final_position_error_m"] < 1e-3 and out["final_rotation_error_rad"] < math.radians(0.05)
    assert out["history"]["level"][-1] == 4  # finished on the finest level


LUMINANCE_FAILS = pytest.mark.xfail(
    strict=True, reason="start 1 of 20 that the photometric law does not reach (18/20 converge, README)"
)


@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=LUMINANCE_FAILS), 2, 3, 4])
def test_luminance_converges_from_random_10cm_10deg_offsets(seed):
    r = simulate(load_sim_config(_luminance_start(seed)))
    assert r.converged, r.reason
    assert r.final_position_error_m < 1e-3 and r.final_rotation_error_rad < math.radians(0.05)
    assert r.steps < 100


def test_luminance_config_errors_name_the_key():
    cfg = _luminance_start(1)
    with pytest.raises(ValueError, match="'target.texture'"):
        load_sim_config({**cfg, "target": {**cfg["target"], "texture": "no_such_image.png"}})
    with pytest.raises(ValueError, match="'luminance.step_px'"):
        load_sim_config({**cfg, "luminance": {"step_px": 0}})
    with pytest.raises(ValueError, match="'noise_px'"):
        load_sim_config({**cfg, "noise_px": 0.5})
    doc = _doc(DATA / "vanishing.toml")
    doc["target"] = {"points": [[1, 0.25, 0], [3, 0.25, 0], [1, -0.25, 0], [3, -0.5, 0]]}
    with pytest.raises(ValueError, match="parallel lines"):
        load_sim_config(doc)
