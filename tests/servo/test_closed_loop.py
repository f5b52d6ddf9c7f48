"""Closed-loop behaviour in the ideal-feature simulator (exact projection, seeded noise).

Free camera task (ViSP's classic): square of side 0.2 m, start cTt = (0.15, -0.1, 1 m;
θu = (10°, -10°, 50°)), goal cdTt = (0, 0, 0.75 m); world = target frame.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vservo.control import CameraMount, DiffDrive
from vservo.servo import (
    IBVS,
    PBVS,
    FeatureSet,
    PoseFeature,
    PosturePBVS,
    SwitchingIBVSPBVS,
    load_sim_config,
    simulate,
)
from vservo.vision import Camera, exp_twist, inv_T, make_T, thetau_to_R

SQ = 0.1
POINTS = [[-SQ, -SQ, 0.0], [SQ, -SQ, 0.0], [SQ, SQ, 0.0], [-SQ, SQ, 0.0]]
CAMERA = dict(fx=800.0, fy=800.0, cx=320.0, cy=240.0, width=640, height=480)


def cam(t, tu_deg):
    """Camera table for the config from the target pose in the camera, cTt."""
    return {"wTc": inv_T(make_T(thetau_to_R(np.radians(tu_deg)), t)).tolist()}


GOAL = cam([0, 0, 0.75], [0, 0, 0])
START = cam([0.15, -0.1, 1.0], [10, -10, 50])
START_170 = cam([0, 0, 0.75], [0, 0, 170])
BASE = dict(camera=CAMERA, target={"points": POINTS}, dt=0.1, max_steps=1500, stop_error=1e-4, start=START, goal=GOAL)
ADAPTIVE = [2.0, 0.3, 30.0]  # lambda(0), lambda(inf), slope


def run(**kw):
    return simulate(load_sim_config({**BASE, **kw}))


# ----------------------------------------------------------------------------- free camera
@pytest.mark.parametrize("interaction", ["current", "desired", "mean", "mean_pinv"])
def test_ibvs_converges_each_L_hat_constant_and_adaptive(interaction):
    const = run(interaction=interaction, gain=0.5)
    adapt = run(interaction=interaction, gain=ADAPTIVE)
    for r in (const, adapt):
        assert r.converged, r.reason
        assert r.final_error_norm < 1e-4
        assert r.final_position_error_m < 1e-3 and r.final_rotation_error_rad < 1e-3
        assert r.points_always_in_view
    # measured (dt 0.1 s, stop 1e-4): current 165 vs 84, desired 173 vs 98, mean 170 vs 91,
    # mean_pinv 173 vs 95 steps (constant 0.5 vs adaptive [2, 0.3, 30])
    assert adapt.steps < const.steps, (const.steps, adapt.steps)


def test_ibvs_constant_depth_converges():
    r = run(depth=0.75, gain=0.5)
    assert r.converged and r.final_position_error_m < 1e-3


def test_ibvs_current_retreats_under_170_deg_rotation():
    r = run(start=START_170, interaction="current", gain=0.5)
    assert not r.converged
    assert r.reason == "retreat"  # stopped as a retreat, not left to produce garbage
    z = np.array(r.history["camera_position"])[:, 2]  # camera z in the target frame (target at z = 0)
    assert z[-1] < 3 * z[0] < 0  # moved back along the optical axis, far beyond the start (0.75 m)
    assert all(math.isfinite(v) for v in r.history["error_norm"])


def test_ibvs_mean_converges_under_170_deg_rotation():
    r = run(start=START_170, interaction="mean", gain=0.5)
    assert r.converged and r.final_rotation_error_rad < 1e-3 and r.points_always_in_view


def _chord_deviation(P):
    a, b = P[0], P[-1]
    d = b - a
    n = np.linalg.norm(d)
    if n < 1e-12:
        return float(np.max(np.linalg.norm(P - a, axis=1)))
    u = d / n
    rel = P - a
    return float(np.max(np.linalg.norm(rel - np.outer(rel @ u, u), axis=1)))


def test_pbvs_pure_rotation_170_deg_camera_centre_stays():
    r = run(start=START_170, features="pbvs", gain=0.5)
    assert r.converged and r.final_rotation_error_rad < 1e-3
    assert _chord_deviation(np.array(r.history["camera_position"])) < 1e-9


def test_pbvs_170_deg_with_translation_straight_line():
    """In continuous time the PBVS camera centre moves on the segment to the goal
    (d t/dt = -lambda t). The exact exp-map step rotates while it translates, which bows each
    step by O(lambda dt theta): measured 0.80 % of the path length at lambda dt = 0.05 and
    0.31 % at 0.02, i.e. it vanishes with the step."""
    start = cam([0.1, -0.05, 1.0], [0, 0, 170])
    coarse = run(start=start, features="pbvs", gain=0.5, dt=0.1)
    fine = run(start=start, features="pbvs", gain=1.0, dt=0.02)
    devs = []
    for r in (coarse, fine):
        assert r.converged and r.final_position_error_m < 1e-3 and r.final_rotation_error_rad < 1e-3
        P = np.array(r.history["camera_position"])
        devs.append(_chord_deviation(P) / np.linalg.norm(P[-1] - P[0]))
    assert devs[0] < 0.01 and devs[1] < 0.005 and devs[1] < 0.5 * devs[0], devs


def test_hybrid_25d_converges_and_keeps_points_in_view():
    r = run(start=cam([0.1, -0.05, 1.0], [0, 0, 170]), features="hybrid", gain=0.5, border_px=5.0)
    assert r.converged and r.points_always_in_view and r.final_position_error_m < 1e-3


def test_lines_and_moments_converge():
    r = run(features="lines", gain=0.5)
    assert r.converged and r.final_position_error_m < 1e-3
    # moments: an irregular quadrilateral (alpha defined); (xn, yn, an, alpha) control 4 DOF
    quad = [[-0.12, -0.08, 0.0], [0.1, -0.1, 0.0], [0.14, 0.09, 0.0], [-0.08, 0.12, 0.0]]
    r = run(features="moments", gain=0.5, target={"points": quad}, start=cam([0.05, -0.03, 0.9], [0, 0, 30]))
    assert r.converged and r.final_error_norm < 1e-4


def test_switching_ibvs_pbvs_handles_170_deg():
    camera = Camera(**CAMERA)
    P_w = np.array(POINTS)
    wTg = np.array(GOAL["wTc"])
    wTc = np.array(START_170["wTc"])

    def feats(T):
        P_c = (P_w - T[:3, 3]) @ T[:3, :3]
        return FeatureSet.from_points(P_c[:, :2] / P_c[:, 2:], P_c[:, 2]), P_c

    s_star, _ = feats(wTg)
    law = SwitchingIBVSPBVS(IBVS(gain=0.5, stop_error=1e-4), PBVS(gain=0.5))
    mode, modes = "ibvs", []
    for _ in range(600):
        s, P_c = feats(wTc)
        uv, _ = camera.project(P_c)
        border = float(
            np.min(
                np.concatenate(
                    [uv[:, 0] + 0.5, camera.width - 0.5 - uv[:, 0], uv[:, 1] + 0.5, camera.height - 0.5 - uv[:, 1]]
                )
            )
        )
        pose = FeatureSet((PoseFeature.from_cdTc(inv_T(wTg) @ wTc),))
        step = law(s, s_star, pose, FeatureSet((PoseFeature.desired(),)), mode=mode, border_px=border)
        mode = step.mode
        modes.append(mode)
        if step.converged:
            break
        wTc = wTc @ exp_twist(step.q_dot * 0.1)
    assert step.converged
    assert modes[0] == "pbvs" and modes[-1] == "ibvs"  # started in PBVS (retreat), finished in IBVS
    assert sum(a != b for a, b in zip(modes, modes[1:])) <= 2  # hysteresis: no chattering
    assert abs(wTc[2, 3] - wTg[2, 3]) < 1e-3


# ----------------------------------------------------------------------------- robustness
@pytest.mark.parametrize("focal_error", [-0.2, 0.2])
def test_ibvs_tolerates_focal_error(focal_error):
    r = run(focal_error=focal_error, gain=0.5)
    assert r.converged and r.final_position_error_m < 1e-3


def test_ibvs_noise_floor():
    """0.5 px noise: the error settles to a noise floor (measured in pixels)."""
    r = run(noise_px=0.5, gain=0.5, units="pixels", stop_error=1e-9, max_steps=400, seed=7)
    assert not r.converged and r.reason == "max_steps"
    e = np.array(r.history["error_norm"][-200:])
    pos = np.array(r.history["position_error_m"][-200:])
    # measured over the last 200 of 400 steps (seeds 1, 7, 11, 23; lambda dt = 0.05):
    # mean |e| 1.36-1.40 px (the noise itself: 0.5 px * sqrt(8) = 1.41 px), camera position
    # error 2.2-3.4 mm mean / < 7.5 mm max, rotation 3-4.4 mrad mean / < 10 mrad max
    assert 1.0 < e.mean() < 1.8, e.mean()
    assert pos.mean() < 5e-3 and pos.max() < 1.2e-2, (pos.mean(), pos.max())
    assert np.array(r.history["rotation_error_rad"][-200:]).max() < 1.5e-2


# ----------------------------------------------------------------------------- unicycle
Z_C = 0.3 - 0.9 * math.tan(math.radians(10.0))
WALL = [[1.0, 0.15, Z_C + 0.1], [1.0, -0.05, Z_C + 0.1], [1.0, -0.05, Z_C - 0.1], [1.0, 0.15, Z_C - 0.1]]
UNI = dict(
    robot="unicycle",
    target={"points": WALL},
    mount={"offset": [0.1, 0.05, 0.3], "tilt_deg": 10.0},
    goal={"x": 0.0, "y": 0.0, "phi_deg": 0.0},
    gain=0.5,
    dt=0.1,
    max_steps=3000,
    stop_error=1e-4,
)


@pytest.mark.parametrize(
    "start", [(-0.3, 0.1, 5), (-0.4, 0.0, 15), (0.15, 0.08, -8), (-0.25, 0.2, -5), (-0.1, -0.1, 0)]
)
def test_unicycle_with_pan_joint_converges_from_lateral_offsets(start):
    """Camera off-centre (0.1, 0.05, 0.3) m and tilted 10° down, on a pan joint (3 DOF).

    With the camera ahead of the wheel axle and a pan joint the camera's planar pose is
    locally fully actuated, so 4 points can be servoed to zero from lateral offsets.
    """
    x, y, ph = start
    r = run(
        **UNI,
        start={"x": x, "y": y, "phi_deg": ph},
        unicycle={"pan": True, "max_wheel_speed": 4.0, "max_pan_rate": 0.5},
    )
    assert r.converged and r.final_error_norm < 1e-4
    assert r.max_wheel_speed <= 4.0 + 1e-9  # wheel limits respected
    assert r.points_always_in_view


@pytest.mark.parametrize("dx", [-0.3, -0.15, 0.1])
def test_unicycle_2dof_converges_from_reachable_starts(dx):
    """Without pan (2 DOF), IBVS on 4 points only reaches e = 0 from starts the flow can undo:
    here offsets along the robot's heading. Lateral/heading offsets end in a local minimum
    (the approach phase or PosturePBVS handles those)."""
    r = run(**UNI, start={"x": dx, "y": 0.0, "phi_deg": 0.0}, unicycle={"max_wheel_speed": 4.0})
    assert r.converged and r.final_error_norm < 1e-4 and r.max_wheel_speed <= 4.0 + 1e-9


def test_unicycle_saturation_active():
    r = run(**UNI, start={"x": -0.4, "y": 0.0, "phi_deg": 15}, unicycle={"pan": True, "max_wheel_speed": 4.0})
    assert r.max_wheel_speed == pytest.approx(4.0, abs=1e-9)  # the limit was hit and held


@pytest.mark.parametrize("q0", [(-0.5, 0.3, 0.2), (-0.4, -0.3, -0.5), (-0.3, 0.2, -0.6)])
def test_posture_pbvs_from_lateral_offsets(q0):
    robot = DiffDrive(r=0.05, b=0.3, omega_wheel_max=4.0, mount=CameraMount((0.1, 0.05, 0.3), math.radians(10)))
    rTc = robot.mount.rTc
    law = PosturePBVS(rTc, gamma=0.5, k=1.5, h=1.0, stop_error=1e-3)
    wTcd = robot.camera_pose([0.0, 0.0, 0.0])
    q = np.array(q0, dtype=float)
    for _ in range(2000):
        cdTc = inv_T(wTcd) @ robot.camera_pose(q)
        step = law(FeatureSet((PoseFeature.from_cdTc(cdTc),)))
        if step.converged:
            break
        u, _ = robot.saturate(step.q_dot)
        q = robot.step(q, u, 0.1)
    assert step.converged
    assert np.linalg.norm(q[:2]) < 1e-3 and abs(q[2]) < 1e-3
