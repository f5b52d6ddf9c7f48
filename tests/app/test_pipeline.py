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
