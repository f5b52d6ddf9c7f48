"""The per-frame servo step: purity, field-of-view policy, prediction of lost features, configs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vservo.servo.app import FeatureModel, ServoConfig, StepState, servo_step
from vservo.servo.kinds import border_weights

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def setup():
    from vservo.scenes import load_scene, render
    from vservo.servo.app import reference_from_scene, servo_config_for

    scene = load_scene("default")
    cfg = servo_config_for(scene, "ibvs", "dots", 0.05)
    ref, wTcd, _ = reference_from_scene(render(scene, scene.rig.wTc(scene.goal)).rgb, scene.camera, scene, cfg)
    return scene, cfg, ref


def test_step_is_pure(setup):
    from vservo.scenes import render

    scene, cfg, ref = setup
    img = render(scene, scene.rig.wTc((2.05, 0.01, 0.02))).rgb
    a, sa = servo_step(img, 0.0, ref, cfg, StepState())
    b, sb = servo_step(img.copy(), 0.0, ref, cfg, StepState())
    assert (a.v, a.omega, a.feature_error_px, a.margin) == (b.v, b.omega, b.feature_error_px, b.margin)
    assert a.status == "ok" and a.v > 0  # behind the goal: drive forward
    assert sa.k == sb.k == 1


def test_partial_view_slows_down_and_predicts_the_lost_features():
    """Tags scene, turning right on the spot: tag corners leave the image on the left."""
    from vservo.scenes import load_scene, render
    from vservo.servo.app import reference_from_scene, servo_config_for

    scene = load_scene("tags")
    cfg = servo_config_for(scene, "ibvs", "tags", 0.05)
    ref, _, _ = reference_from_scene(render(scene, scene.rig.wTc(scene.goal)).rgb, scene.camera, scene, cfg)
    state = StepState()
    for phi_deg in np.arange(0.0, -30.0, -0.5):
        q = (2.0, 0.0, math.radians(phi_deg))
        img = render(scene, scene.rig.wTc(q)).rgb
        res, state = servo_step(img, 0.0, ref, cfg, state)
        if res.status == "partial":
            break
    assert res.status == "partial", "no pose with some corners out of view"
    lost = ~res.measurement.valid
    assert lost.any() and res.n_features >= cfg.min_features
    # the lost corners' predicted positions (from the homography of the corners still seen) are
    # where the scene projects them, inside the image (a tag cut by the border is not detected)
    # or beyond it
    truth = scene.truth(scene.rig.wTc(q), scene.camera, margin=-400)  # margin < 0: outside too
    P = {p["id"]: p["uv_px"] for p in truth["points"]}
    err = [
        np.linalg.norm(uv - P[fid]) for fid, uv in zip(np.array(res.measurement.ids)[lost], res.predicted_uv_px[lost])
    ]
    assert max(err) < 2.0, err
    assert min(res.predicted_uv_px[lost][:, 0]) < 100  # they are the ones on the left


def test_lost_holds_then_stops(setup):
    scene, cfg, ref = setup
    blank = np.full((scene.camera.height, scene.camera.width, 3), 200, np.uint8)
    state = StepState()
    statuses = []
    for k in range(cfg.hold_steps + 2):
        res, state = servo_step(blank, k * cfg.dt, ref, cfg, state)
        statuses.append(res.status)
        assert res.v == 0.0 and res.omega == 0.0  # never drives blind
    assert statuses[: cfg.hold_steps] == ["lost"] * cfg.hold_steps
    assert statuses[cfg.hold_steps :] == ["stop", "stop"]


def test_border_weights():
    from vservo.vision import Camera

    cam = Camera(500, 500, 319.5, 239.5, 640, 480)
    uv = np.array([[320.0, 240.0], [-0.5, 240.0], [7.0, 240.0], [320.0, 479.5 - 15.0], [np.nan, np.nan]])
    w = border_weights(uv, cam, 15.0)
    np.testing.assert_allclose(w, [1.0, 0.0, 7.5 / 15.0, 1.0, 0.0], atol=1e-12)


def test_config_round_trip():
    from vservo.control import CameraMount, DiffDrive

    robot = DiffDrive(
        r=0.04, b=0.25, omega_wheel_max=15.0, v_max=0.4, omega_max=1.0, mount=CameraMount((0.1, 0.0, 0.3), 0.1)
    )
    cfg = ServoConfig(scheme="hybrid", features="tags", gain=(3.0, 0.5, 20.0), robot=robot)
    assert ServoConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match=r"\[servo\]\.bogus: unknown key"):
        ServoConfig.from_dict({**cfg.to_dict(), "bogus": 1})
    with pytest.raises(ValueError, match="scheme 'pbvs' works with"):
        ServoConfig(scheme="pbvs", features="lines")
    m = FeatureModel(("a", "b"), np.array([[0.0, 0.0, 0.0], [np.nan, np.nan, np.nan]]), None, np.array([1.0, np.nan]))
    back = FeatureModel.from_dict(m.to_dict())
    np.testing.assert_array_equal(np.isnan(back.points_t), np.isnan(m.points_t))
    np.testing.assert_array_equal(np.isnan(back.Z_star), [False, True])


def test_reference_dots_without_a_model_are_the_dot_target(setup):
    """No model (replay without --config): blobs of another size (tag cells, the disk) are dropped."""
    from vservo.scenes import render
    from vservo.servo.app import build_reference

    scene, cfg, _ = setup
    wTc = scene.rig.wTc(scene.goal)
    ref = build_reference(render(scene, wTc).rgb, scene.camera, ServoConfig(features="dots"))
    truth = np.array([p["uv_px"] for p in scene.truth(wTc)["points"] if p["id"].startswith("dot")])
    assert len(ref.measurement) == 4
    d = np.linalg.norm(ref.measurement.uv_px[:, None] - truth[None], axis=2).min(axis=1)
    assert d.max() < 0.5


# --------------------------------------------------------------------------- a robot with a pan joint
@pytest.fixture(scope="module")
def pan_setup(setup):
    from dataclasses import replace

    scene, cfg, ref = setup
    robot = replace(scene.robot, pan_joint=True, pan_limit=math.radians(60.0), pan_rate_max=math.radians(90.0))
    return scene, replace(cfg, robot=robot), ref


def test_pan_step_leaves_the_base_command_as_the_law_gives_it(setup, pan_setup):
    """The main task (the base's command) is unchanged by the pan's tasks: at pan p it is the
    command of a 2-DOF robot whose camera is mounted panned by p, to the last bit; at pan 0 it is
    the 2-DOF robot's. Features well inside the image: the pan only comes back to 0."""
    from dataclasses import replace

    from vservo.control import CameraMount
    from vservo.scenes import render
    from vservo.servo.app import STOP_PAN_RAD
    from vservo.servo.app._pipeline import PAN_RETURN_GAIN

    scene, cfg2, ref = setup
    _, cfg, _ = pan_setup
    q = (2.05, 0.01, 0.02)
    for pan in (0.0, 0.05, -0.08):
        mt = scene.robot.mount
        fixed = replace(cfg2, robot=replace(scene.robot, mount=CameraMount(mt.xyz, mt.tilt, mt.pan + pan)))
        img = render(scene, cfg.robot.mount.wTc(q, pan)).rgb
        a, _ = servo_step(img, 0.0, ref, cfg, StepState(), pan=pan)
        b, _ = servo_step(img, 0.0, ref, fixed, StepState())
        assert a.status == b.status == "ok" and a.saturation == b.saturation == 1.0
        assert (a.v, a.omega) == (b.v, b.omega)
        assert a.pan_rate == -PAN_RETURN_GAIN * pan  # brought back to 0; no visibility term this far inside
        assert a.twist[5 - 1] != 0 or pan == 0.0
    # the stop rules wait for the pan: at the goal's image but panned, no rule is met
    img = render(scene, cfg.robot.mount.wTc(scene.goal, 2 * STOP_PAN_RAD)).rgb
    st = StepState()
    for _ in range(cfg.settle_steps + 1):
        r, st = servo_step(img, 0.0, ref, cfg, st, pan=2 * STOP_PAN_RAD)
        assert r.stop_rule == ""
    with pytest.raises(ValueError, match="needs its angle"):
        servo_step(img, 0.0, ref, cfg, StepState())


def test_pan_step_turns_towards_features_near_the_border(pan_setup):
    """At the goal's position, the base turned 28 deg left and the pan at 0: the dots sit near the
    right border and the return to 0 asks nothing; the visibility task turns the pan right, and
    the farther out the dots, the faster (its weight grows to the border)."""
    from vservo.scenes import render

    scene, cfg, ref = pan_setup
    rates = []
    for deg in (20.0, 27.0, 28.0):
        q = (scene.goal[0], scene.goal[1], math.radians(deg))
        r, _ = servo_step(render(scene, cfg.robot.mount.wTc(q, 0.0)).rgb, 0.0, ref, cfg, StepState(), pan=0.0)
        assert r.n_features == 4
        border = scene.camera.width - 1 - np.nanmax(r.measurement.uv_px[:, 0])
        rates.append((border, r.pan_rate))
    assert rates[0][0] > 60 and rates[0][1] == 0.0  # farther than 60 px from the border: no visibility term
    assert rates[2][0] < rates[1][0] < 60 and rates[2][1] < rates[1][1] < 0.0


def test_pan_config_round_trip_and_refusals(pan_setup):
    from dataclasses import replace

    from vservo.servo.app import RecordedWorld, servo_phase

    _, cfg, ref = pan_setup
    back = ServoConfig.from_dict(cfg.to_dict())
    assert back.to_dict() == cfg.to_dict() and back.robot.pan_joint  # (the servo keeps no a_max, radius)
    assert (back.robot.pan_limit, back.robot.pan_rate_max) == (cfg.robot.pan_limit, cfg.robot.pan_rate_max)
    assert "pan_joint" not in ServoConfig().to_dict()["robot"]  # a 2-DOF robot's config is as before
    with pytest.raises(ValueError, match="pan joint works with scheme 'ibvs' only"):
        replace(cfg, scheme="pbvs", features="tags")
    world = RecordedWorld([], ref.camera, 0.05)
    with pytest.raises(ValueError, match="cannot turn it"):
        servo_phase(world, ref, cfg, lambda *a: None)
    with pytest.raises(ValueError, match="cannot turn a pan joint"):
        world.send(0.0, 0.0, 0.1)


def test_sim_world_renders_and_stops_the_pan(pan_setup):
    from vservo.scenes import render
    from vservo.servo.app import SimWorld

    scene, cfg, _ = pan_setup
    world = SimWorld(scene, (2.0, 0.0, 0.0), 0.05, 0.0, np.random.default_rng(0), robot=cfg.robot)
    world.send(0.0, 0.0, 2.0)
    assert world.pan_angle() == pytest.approx(0.1)
    np.testing.assert_array_equal(world.frame().image, render(scene, cfg.robot.mount.wTc((2.0, 0.0, 0.0), 0.1)).rgb)
    for _ in range(20):
        world.send(0.0, 0.0, 2.0)
    assert world.pan == cfg.robot.pan_limit  # the joint's hard stop


def test_pan_robot_needs_point_features(pan_setup):
    _, cfg, _ = pan_setup
    with pytest.raises(ValueError, match="pan joint needs point features.*got features 'lines'"):
        ServoConfig(features="lines", robot=cfg.robot)
