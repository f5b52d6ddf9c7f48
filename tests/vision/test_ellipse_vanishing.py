"""Ellipse, frame corners (segment end points), vanishing points and the poster's luminance,
measured on rendered images against the renderer's ground truth; and synthetic unit checks.

Measured (640x480, flat shading; printed with ``-s``): disk centroid within 0.02 px and n_ij
within 0.4 % of the projected 96-gon; frame corners within 0.14 px; tape vanishing point within
0.4 px; the poster render equals the homography warp of its texture up to an affine intensity
map with 4-7 grey levels RMS (lit shading, gamma, texture filtering), gradients correlated > 0.995.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

import vservo.vision as V
from vservo.servo import EllipseFeature, image_gradients, polygon_moments, roi_pixels, texture_homography, warp_texture

render_mark = pytest.mark.render


def _report(name, vals, unit):
    vals = np.abs(np.asarray(vals, float))
    print(f"{name}: mean {vals.mean():.4f} max {vals.max():.4f} {unit} (n={len(vals)})")


# --------------------------------------------------------------------------- synthetic
def test_vanishing_point_of_exact_lines_and_at_infinity():
    vp = np.array([0.3, -0.2])
    th = np.array([0.1, 0.7, 1.9, -2.5])
    rho = np.cos(th) * vp[0] + np.sin(th) * vp[1]
    x, y, rms = V.vanishing_point(rho, th)
    assert (x, y) == pytest.approx(tuple(vp), abs=1e-12) and rms < 1e-12
    with pytest.raises(ValueError, match="infinity"):
        V.vanishing_point([0.1, 0.3], [0.4, 0.4])
    with pytest.raises(ValueError, match=">= 2"):
        V.vanishing_point([0.1], [0.4])


def test_line_intersections_and_segments():
    # the square |x| = 0.1, |y| = 0.1 as lines (top y = -0.1, right x = 0.1, bottom y = 0.1, left x = -0.1)
    rho = [0.1, 0.1, 0.1, 0.1]
    th = [-math.pi / 2, 0.0, math.pi / 2, math.pi]
    c = V.line_intersections(rho, th, [(3, 0), (0, 1), (1, 2), (2, 3)])
    np.testing.assert_allclose(c, [[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]], atol=1e-15)
    seg = V.segments_from_corners(c)
    assert seg.shape == (4, 2, 2) and np.allclose(seg[3, 1], c[0])
    with pytest.raises(ValueError, match="parallel"):
        V.line_intersections(rho, th, [(0, 2)])


def test_ellipse_of_a_drawn_ellipse_and_of_a_square():
    cam = V.Camera(500.0, 500.0, 160.0, 120.0, 320, 240)
    # the filled ellipse (semi-axes 60 and 35 px, 30 deg) by 8x8 supersampling of its coverage
    ss = 8
    v, u = (np.mgrid[0 : 240 * ss, 0 : 320 * ss] + 0.5) / ss - 0.5
    c, sn = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
    du, dv = u - 150.3, v - 110.7
    inside = ((c * du + sn * dv) / 60.0) ** 2 + ((-sn * du + c * dv) / 35.0) ** 2 <= 1.0
    cover = inside.reshape(240, ss, 320, ss).mean(axis=(1, 3))[..., None]
    img = np.round(255 * (1 - cover) + np.array([200, 20, 20]) * cover).astype(np.uint8)
    e = V.measure_ellipse(img, cam, color=(200, 20, 20))
    assert e is not None and not e.touches_border and e.ellipse_residual < 0.01
    np.testing.assert_allclose(e.centroid_px, [150.3, 110.7], atol=0.05)
    # n20 + n02 = (A^2 + B^2)/16 in pixels^2 / f^2 for full axes A, B
    assert (e.values[2] + e.values[4]) * 500.0**2 == pytest.approx((120.0**2 + 70.0**2) / 16.0, rel=0.01)
    sq = np.full((240, 320, 3), 255, np.uint8)
    cv2.rectangle(sq, (100, 60), (180, 140), (200, 20, 20), -1)
    s = V.measure_ellipse(sq, cam, color=(200, 20, 20))
    assert s is not None and s.ellipse_residual > 0.04  # a square is not an ellipse: (4/π)/(4/√12)... ≈ 4.7 %
    assert V.measure_ellipse(np.full((240, 320, 3), 255, np.uint8), cam, color=(200, 20, 20)) is None


# --------------------------------------------------------------------------- rendered
@pytest.fixture(scope="module")
def default_scene(gl):
    from vservo.scenes import load_scene

    return load_scene("default")


def _poses(scene, n, dx, dy, dphi_deg):
    g = np.array(scene.goal, float)
    return [
        scene.rig.wTc(
            np.array([g[0] - dx * k, g[1] + dy * (k - (n - 1) / 2), math.radians(dphi_deg * (k - (n - 1) / 2))])
        )
        for k in range(n)
    ]


@render_mark
def test_disk_ellipse_vs_truth(default_scene):
    from vservo.scenes import render

    sc, cam = default_scene, default_scene.camera
    disk = sc.target("disk")
    dxy, dn = [], []
    for wTc in _poses(sc, 5, 0.3, 0.1, 5.0):
        rgb = render(sc, wTc, depth=False).rgb
        e = V.measure_ellipse(rgb, cam, color=np.array([0.8, 0.1, 0.1]) * 255)
        assert e is not None and not e.touches_border and e.ellipse_residual < 0.005
        cTw = V.inv_T(wTc)
        Pc = disk.regions[0][1] @ cTw[:3, :3].T + cTw[:3, 3]
        truth = EllipseFeature.from_moments(polygon_moments(Pc[:, :2] / Pc[:, 2:]), (0.0, 0.0, 1.0)).value()
        d = e.values - truth
        dxy += list(d[:2] * cam.fx)
        dn += list(d[2:] / truth[2:].max())
    _report("disk centroid", dxy, "px")
    _report("disk n_ij", dn, "(relative)")
    assert np.max(np.abs(dxy)) < 0.1 and np.max(np.abs(dn)) < 0.01


@render_mark
def test_frame_corners_vs_truth(default_scene):
    """Corners of the frame's outer edge (segment end points) as intersections of detected lines."""
    from vservo.scenes import render

    sc, cam = default_scene, default_scene.camera
    ids = [f"frame:outer_{s}" for s in ("top", "right", "bottom", "left")]
    pairs = [(3, 0), (0, 1), (1, 2), (2, 3)]  # TL, TR, BR, BL
    errs, seen = [], 0
    for wTc in _poses(sc, 5, 0.25, 0.08, 4.0):
        truth = {ln["id"]: ln for ln in sc.truth(wTc)["lines"]}
        if not all(i in truth for i in ids):
            continue
        seen += 1
        rt = np.array([truth[i]["rho"] for i in ids])
        tt = np.array([truth[i]["theta"] for i in ids])
        m = V.match_lines(V.detect_lines(render(sc, wTc, depth=False).rgb, cam), rt, tt, focal_px=cam.fx)
        assert m.valid.all()
        c_det = cam.normalized_to_pixel(V.line_intersections(m.rho, m.theta, pairs))
        c_tru = cam.normalized_to_pixel(V.line_intersections(rt, tt, pairs))
        errs += list(np.linalg.norm(c_det - c_tru, axis=1))
    _report("frame corners", errs, "px")
    assert seen >= 3 and np.max(errs) < 0.3


@render_mark
def test_tape_vanishing_point_vs_truth(gl):
    from vservo.scenes import load_scene, render

    sc = load_scene("lines")
    cam = sc.camera
    errs = []
    for k in range(4):
        wTc = sc.rig.wTc(np.array([1.3 + 0.2 * k, 0.05 * (k - 1.5), math.radians(3 * (k - 1.5))]))
        tape = [ln for ln in sc.truth(wTc)["lines"] if ln["id"].startswith("tape:")]
        assert len(tape) == 4
        m = V.match_lines(
            V.detect_lines(render(sc, wTc, depth=False).rgb, cam),
            [ln["rho"] for ln in tape],
            [ln["theta"] for ln in tape],
            focal_px=cam.fx,
        )
        assert m.valid.sum() >= 3
        x, y, _ = V.vanishing_point(m.rho[m.valid], m.theta[m.valid])
        d_c = wTc[:3, :3].T @ np.array([1.0, 0.0, 0.0])  # the strips' direction, camera frame
        errs.append(np.hypot(x - d_c[0] / d_c[2], y - d_c[1] / d_c[2]) * cam.fx)
    _report("tape vanishing point", errs, "px")
    assert max(errs) < 1.0


@render_mark
def test_poster_render_is_the_homography_warp_of_its_texture(gl):
    """What the luminance simulator assumes: the rendered poster = warp of its texture (affine in
    intensity: lit shading), so the photometric feature measured on renders is the same signal."""
    from vservo.scenes import load_scene, render

    sc = load_scene("poster")
    cam, poster = sc.camera, sc.target("poster")
    tex = cv2.cvtColor(poster.image, cv2.COLOR_RGB2GRAY).astype(float)
    rms, corr = [], []
    for k in range(3):
        wTc = sc.rig.wTc(np.array([2.0 - 0.2 * k, 0.05 * (k - 1), math.radians(3 * (k - 1))]))
        g = cv2.cvtColor(np.ascontiguousarray(render(sc, wTc, depth=False).rgb), cv2.COLOR_RGB2GRAY).astype(float)
        w = warp_texture(
            tex, texture_homography(cam, V.inv_T(wTc) @ poster.wTt, tex.shape, poster.width, poster.height), cam.size
        )
        uv, _ = cam.project_world(wTc, np.array([p for _, p in poster.points]))
        mask = np.zeros(g.shape, np.uint8)
        cv2.fillConvexPoly(mask, np.round(uv).astype(np.int32), 1)
        roi = roi_pixels(mask, 1, 4).astype(int)
        a, b = w[roi[:, 1], roi[:, 0]], g[roi[:, 1], roi[:, 0]]
        A = np.column_stack([a, np.ones_like(a)])
        coef = np.linalg.lstsq(A, b, rcond=None)[0]
        rms.append(float(np.sqrt(np.mean((b - A @ coef) ** 2))))
        _, gu, _ = image_gradients(g, 2.0)
        _, wu, _ = image_gradients(w, 2.0)
        corr.append(float(np.corrcoef(gu[roi[:, 1], roi[:, 0]], wu[roi[:, 1], roi[:, 0]])[0, 1]))
    _report("poster vs warp, RMS", rms, "grey levels")
    assert max(rms) < 9.0 and min(corr) > 0.99
