"""Photometric servoing on rendered images of the poster scene (lit shading), free camera.

The reference image is rendered at the scene's goal camera, every step renders the current view
(320x240) and the luminance feature is measured on it; the law is the one of the simulator
(:class:`PhotometricLaw`, 2 cm / 2 deg per step at most). Start: 10 cm and 10 deg off (the
simulator's start 3). Stop rule: 0.05 grey levels RMS on the finest level. Measured: 64 steps,
0.33 mm, 0.021 deg (starts 0 and 2: 58 and 59 steps, 0.09 and 0.26 mm).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from vservo.servo import (
    FreeCamera,
    PhotometricLaw,
    PhotometricState,
    luminance_feature,
    plane_inverse_depth,
    roi_pixels,
)
from vservo.vision import inv_T, make_T, thetau, thetau_to_R

pytestmark = pytest.mark.render


def test_photometric_servo_on_rendered_poster_converges(gl):
    from vservo.scenes import load_scene, render

    sc = load_scene("poster")
    cam = sc.camera.scaled(320, 240)
    poster = sc.target("poster")
    goal = sc.rig.wTc(np.array([2.0, 0.0, 0.0]))

    def gray(wTc):
        rgb = np.ascontiguousarray(render(sc, wTc, cam, depth=False).rgb)
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(float)

    def plane_abc(wTc):
        cTt = inv_T(wTc) @ poster.wTt
        n = cTt[:3, 2]
        return plane_inverse_depth(np.append(n, -float(n @ cTt[:3, 3])))

    law = PhotometricLaw()
    uv, _ = cam.project_world(goal, np.array([p for _, p in poster.points]))
    mask = np.zeros((cam.height, cam.width), np.uint8)
    cv2.fillConvexPoly(mask, np.round(uv).astype(np.int32), 1)
    roi = roi_pixels(mask, 4, 4)
    I_star = gray(goal)
    s_star = [luminance_feature(I_star, cam, roi, plane_ABC=plane_abc(goal), sigma_px=s) for s in law.sigmas_px]
    rng = np.random.default_rng(3)
    d = rng.normal(size=3)
    d *= 0.10 / np.linalg.norm(d)
    a = rng.normal(size=3)
    a *= math.radians(10.0) / np.linalg.norm(a)
    wTc = goal @ make_T(thetau_to_R(a), d)
    robot = FreeCamera(0.02, math.radians(2.0))
    state, converged = PhotometricState(0, law.mu0), False
    for _ in range(150):
        level = state.level
        s = luminance_feature(gray(wTc), cam, roi, plane_ABC=plane_abc(wTc), sigma_px=law.sigmas_px[level])
        q, rms, _, state = law(s, s_star[level], None, state)
        if law.on_last_level(PhotometricState(level)) and rms < 0.05:
            converged = True
            break
        wTc = robot.step(wTc, robot.saturate(q)[0], 1.0)
    cdTc = inv_T(goal) @ wTc
    assert converged
    assert np.linalg.norm(cdTc[:3, 3]) < 1e-3
    assert np.linalg.norm(thetau(cdTc[:3, :3])) < math.radians(0.05)
