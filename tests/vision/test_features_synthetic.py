"""Extractors on synthetic images with exactly known geometry (no GL needed)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import vservo.vision as V
from tests.vision._synth import CAM, degrade, ellipses, polygons, tag_image, texture


def _nearest(det, truth):
    d = np.linalg.norm(det[None] - truth[:, None], axis=2)
    return d.min(axis=1)


# ------------------------------------------------------------------ dots
def test_dot_centroids_subpixel_under_uneven_lighting():
    rng = np.random.default_rng(0)
    c = np.column_stack([rng.uniform(40, 600, 12), rng.uniform(40, 440, 12)])
    img = ellipses(c, (6.0, 3.6))
    grad = np.linspace(0.45, 1.15, 640)[None, :]  # strong left-to-right lighting change
    img2 = np.clip(img * grad + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    for im, tol in ((img, 0.03), (img2, 0.1)):
        d = V.detect_dots(im)
        assert len(d) == 12
        err = _nearest(d.uv_px, c)
        assert err.max() < tol, err


def test_dots_light_polarity_and_otsu():
    c = np.array([[100.3, 100.7], [300.25, 200.5]])
    img = 240 - ellipses(c, (5, 5)) + 15  # light dots on dark
    d = V.detect_dots(img, polarity="light", threshold="otsu")
    assert len(d) == 2 and _nearest(d.uv_px, c).max() < 0.05


def test_circle_centre_from_conic_is_the_projected_centre():
    # a circle of radius 5 cm on a plane tilted 55 deg at 0.5 m: centroid and centre differ
    cTt = V.make_T(V.rot_y(np.radians(55)) @ V.rot_x(0.2), [0.05, -0.02, 0.5])
    a = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    P_t = np.column_stack([0.05 * np.cos(a), 0.05 * np.sin(a), np.zeros_like(a)])
    uv, _ = CAM.project(P_t @ cTt[:3, :3].T + cTt[:3, 3])
    centre, _ = CAM.project(cTt[:3, 3][None])
    # uniform ellipse moments from the exact boundary polygon (Green)
    m = cv2.moments(uv.astype(np.float32))
    g = np.array([m["m10"], m["m01"]]) / m["m00"]
    cov = np.array([[m["mu20"], m["mu11"]], [m["mu11"], m["mu02"]]]) / m["m00"]
    assert np.linalg.norm(g - centre[0]) > 0.5  # the bias is real at this size
    got = V.circle_centre(g, cov, CAM, cTt[:3, 2])
    assert np.linalg.norm(got[0] - centre[0]) < 0.01


# ------------------------------------------------------------------ tags
def test_tag_corners_edge_refinement_beats_cornersubpix():
    rng = np.random.default_rng(1)
    e_edges, e_sub = [], []
    for _ in range(6):
        dst = np.array([[200, 150], [420, 170], [430, 360], [190, 340]], float) + rng.uniform(-30, 30, (4, 2))
        img = degrade(tag_image(dst), rng)
        t = V.detect_tags(img)
        assert list(t.ids) == [7]
        e_edges.append(np.linalg.norm(t.corners_px[0] - dst, axis=1).mean())
        t2 = V.detect_tags(img, refine="subpix")
        e_sub.append(np.linalg.norm(t2.corners_px[0] - dst, axis=1).mean())
    assert np.mean(e_edges) < 0.05, e_edges
    assert np.mean(e_edges) < np.mean(e_sub)
    assert t.corner_ids() == ["tag7:0", "tag7:1", "tag7:2", "tag7:3"]


def test_tags_bad_family():
    with pytest.raises(ValueError, match="family"):
        V.detect_tags(np.zeros((10, 10), np.uint8), family="qr")


# ------------------------------------------------------------------ lines
def _quad_lines(P):
    xy = CAM.pixel_to_normalized(P)
    return V.line_from_points(xy, np.roll(xy, -1, axis=0))


def test_lines_rho_theta_accuracy_and_orientation():
    rng = np.random.default_rng(2)
    for _ in range(3):
        P = np.array([[150, 120], [480, 100], [500, 380], [130, 360]], float) + rng.uniform(-20, 20, (4, 2))
        img = degrade(polygons([P]), rng)
        L = V.detect_lines(img, CAM)
        r, th = _quad_lines(P)
        m = V.match_lines(L, r, th)
        assert m.valid.all()
        assert np.degrees(np.abs(m.theta - th)).max() < 0.05
        assert (np.abs(m.rho - r) * CAM.fx).max() < 0.2
        # polarity: the normal points from the dark polygon to the light background (outwards)
        n = np.column_stack([np.cos(L.theta[m.index]), np.sin(L.theta[m.index])])
        c = CAM.pixel_to_normalized(P.mean(axis=0)[None])[0]
        assert np.all(n @ c - L.rho[m.index] < 0)


def test_line_representative_nearest_reference():
    rho, th = V.nearest_representative(0.2, np.radians(170), np.radians(-175))
    assert np.isclose(rho, 0.2) and np.isclose(th, np.radians(-190))
    rho, th = V.nearest_representative(0.2, np.radians(10), np.radians(-175))
    assert np.isclose(rho, -0.2) and np.isclose(th, np.radians(-170))


def test_line_matching_is_aligned_and_flags_missing():
    P = np.array([[150, 120], [480, 100], [500, 380], [130, 360]], float)
    img = polygons([P])
    r, th = _quad_lines(P)
    # reference has an extra line far away: it must be flagged, order kept
    ref = V.Measurement.from_lines(["a", "b", "c", "d", "ghost"], np.append(r, 0.9), np.append(th, 0.3), CAM)
    m = V.measure_lines(img, CAM, ref)
    assert m.ids == ("a", "b", "c", "d", "ghost")
    assert m.valid.tolist() == [True, True, True, True, False]
    assert np.allclose(m.values[:4, 1], th, atol=1e-3)
    # a reference from the image itself matches with polarity
    ref2 = V.measure_lines(img, CAM)
    m2 = V.measure_lines(img, CAM, ref2)
    assert m2.valid.all() and np.allclose(m2.values, ref2.values, atol=1e-9)


# ------------------------------------------------------------------ regions
def test_region_moments_of_a_rectangle_by_hand():
    w, h, u0, v0 = 120, 60, 200, 150  # pixel squares [u0-0.5, u0+w-0.5) etc.
    img = np.full((480, 640), 220, np.uint8)
    img[v0 : v0 + h, u0 : u0 + w] = 20
    r = V.segment_regions(img, CAM)[0]
    assert r.area_px == pytest.approx(w * h, rel=1e-6)
    assert np.allclose(r.centroid_px, [u0 + (w - 1) / 2, v0 + (h - 1) / 2], atol=1e-6)
    # pixel-sum moments: mu20 = h * sum_k (k - mean)^2 = h * w (w^2 - 1) / 12
    assert r.mu_px[2, 0] == pytest.approx(h * w * (w * w - 1) / 12, rel=1e-6)
    assert r.a == pytest.approx(w * h / (CAM.fx * CAM.fy), rel=1e-6)
    assert r.mu[2, 0] == pytest.approx(r.mu_px[2, 0] / (CAM.fx**3 * CAM.fy), rel=1e-9)
    assert abs(r.alpha) < 1e-9
    xg, yg = CAM.pixel_to_normalized(r.centroid_px[None])[0]
    assert (r.xg, r.yg) == pytest.approx((xg, yg), abs=1e-12)
    assert r.m[2, 0] == pytest.approx(r.mu[2, 0] + r.a * xg * xg, rel=1e-9)
    an, xn, yn = r.normalized(Z_star=1.5, a_star=4 * r.a)
    assert an == pytest.approx(3.0) and xn == pytest.approx(3.0 * xg) and yn == pytest.approx(3.0 * yg)


def test_region_area_subpixel_and_orientation_follows_rotation():
    rng = np.random.default_rng(3)
    base = np.array([[-80, -30], [80, -30], [80, 30], [-80, 30]], float)
    for ang in (0.3, -0.7, 1.2):
        R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        P = base @ R.T + [320.3, 240.6]
        img = degrade(polygons([P]), rng)
        r = V.segment_regions(img, CAM)[0]
        assert r.area_px == pytest.approx(160 * 60, rel=0.005)
        assert np.allclose(r.centroid_px, [320.3, 240.6], atol=0.05)
        # alpha in normalized coordinates (fx != fy): compare with the exact polygon
        xy = CAM.pixel_to_normalized(P)
        m = cv2.moments(xy.astype(np.float64).astype(np.float32) * 1000)
        alpha = 0.5 * np.arctan2(2 * m["mu11"], m["mu20"] - m["mu02"])
        assert abs(V.wrap_angle(2 * (r.alpha - alpha))) / 2 < np.radians(0.2)


def test_region_moments_shift_invariance():
    P = np.array([[200, 150], [330, 170], [300, 260], [210, 240]], float)
    r0 = V.segment_regions(polygons([P]), CAM)[0]
    r1 = V.segment_regions(polygons([P + [40, 25]]), CAM)[0]
    assert np.allclose(r1.mu_px, r0.mu_px, rtol=1e-6, atol=1e-6)
    assert np.allclose(r1.centroid_px - r0.centroid_px, [40, 25], atol=1e-9)


def test_region_by_colour():
    img = np.full((120, 160, 3), 230, np.uint8)
    img[30:60, 40:100] = (200, 30, 30)
    img[70:100, 40:100] = (30, 30, 200)
    regs = V.segment_regions(img, CAM.scaled(160, 120), color=(200, 30, 30))
    assert len(regs) == 1 and regs[0].area_px == pytest.approx(30 * 60, rel=1e-6)


# ------------------------------------------------------------------ keypoints, KLT
def test_keypoints_match_a_warped_texture():
    rng = np.random.default_rng(4)
    ref = texture(rng)
    G = np.array([[0.9, 0.08, 30], [-0.05, 0.95, 10], [1e-5, 2e-5, 1.0]])
    cur = cv2.warpPerspective(ref, G, (640, 480), borderValue=0)
    km = V.KeypointMatcher(ref)
    mt = km.match(cur)
    assert len(mt) > 100
    p = np.column_stack([mt.ref_uv_px, np.ones(len(mt))]) @ G.T
    err = np.linalg.norm(p[:, :2] / p[:, 2:] - mt.uv_px, axis=1)
    assert np.mean(err < 2.0) >= 0.95
    meas = V.measure_keypoints(cur, CAM, km)
    assert len(meas) == len(km) and meas.n_valid == len(mt)
    assert np.all(np.isnan(meas.uv_px[~meas.valid]))


def test_klt_tracks_and_flags_lost_points():
    rng = np.random.default_rng(5)
    img0 = texture(rng)
    pts = V.KLTTracker.good_features(img0, 80)
    pts = pts[(pts[:, 0] > 60) & (pts[:, 0] < 580) & (pts[:, 1] > 60) & (pts[:, 1] < 420)]
    M = np.float32([[1, 0, 3.3], [0, 1, -2.1]])
    img1 = cv2.warpAffine(img0, M, (640, 480), borderMode=cv2.BORDER_REFLECT)
    img1[:, :320] = 128  # the left half is occluded: those points must be lost, not moved
    tr = V.KLTTracker()
    tr.start(img0, pts)
    st = tr.track(img1)
    right = pts[:, 0] > 340
    assert st.valid[right].mean() > 0.9
    assert np.allclose(st.uv_px[right & st.valid], pts[right & st.valid] + [3.3, -2.1], atol=0.1)
    left = pts[:, 0] < 300
    assert not st.valid[left].any() and np.isnan(st.uv_px[left]).all()
    assert len(st.uv_px) == len(pts)  # nothing dropped
    assert tr.needs_redetect == (st.n_valid < 0.5 * len(pts))
    tr.reseed(pts + [3.3, -2.1])  # every lost slot gets a position again (a re-detection)
    assert tr._valid.all()
    st2 = tr.track(img1)
    assert len(st2.valid) == len(pts) and st2.valid[right].mean() > 0.9


# ------------------------------------------------------------------ measurement semantics
def test_dot_measurement_aligned_and_lost_flagged():
    c = np.array([[100.0, 100.0], [300.0, 100.0], [300.0, 300.0], [100.0, 300.0]])
    ref = V.measure_dots(ellipses(c, (5, 5)), CAM)
    assert ref.ids == ("dot0", "dot1", "dot2", "dot3")
    assert np.allclose(ref.uv_px, c[[0, 1, 3, 2]], atol=0.05)  # detection order: rows, then columns
    # move the dots by a few pixels and hide one
    cur_c = c[[0, 1, 3]] + [4.0, -3.0]
    cur = V.measure_dots(ellipses(cur_c, (5, 5)), CAM, ref)
    assert cur.ids == ref.ids and len(cur) == 4 and cur.n_valid == 3
    lost = int(np.nonzero(~cur.valid)[0][0])
    assert np.allclose(ref.uv_px[lost], c[2], atol=0.05)
    assert np.isnan(cur.values[lost]).all() and cur.match[lost] == -1
    ok = cur.valid
    assert np.allclose(cur.uv_px[ok] - ref.uv_px[ok], [4.0, -3.0], atol=0.05)
    with pytest.raises(ValueError):
        cur.values[0, 0] = 1.0  # frozen
    pred = V.predict_uv(ref, cur)
    assert np.allclose(pred[lost], c[2] + [4.0, -3.0], atol=0.1)


def test_tag_measurement_by_id_keeps_reference_order():
    dst = np.array([[200, 150], [420, 170], [430, 360], [190, 340]], float)
    img = tag_image(dst, marker_id=7)
    m = V.measure_tags(img, CAM, tag_ids=[3, 7])
    assert m.ids[:4] == ("tag3:0", "tag3:1", "tag3:2", "tag3:3")
    assert m.valid.tolist() == [False] * 4 + [True] * 4
    assert np.allclose(m.uv_px[4:], dst, atol=0.1)
    assert np.allclose(m.values[4:], CAM.pixel_to_normalized(m.uv_px[4:]))


@pytest.mark.parametrize("kind", ["dots", "tags", "lines", "regions", "keypoints"])
def test_featureless_image_gives_zero_valid_features(kind):
    flat = np.full((480, 640, 3), 128, np.uint8)
    ref_img = tag_image(np.array([[200, 150], [420, 170], [430, 360], [190, 340]], float))
    if kind == "dots":
        ref = V.measure_dots(ellipses([[100, 100]], (5, 5)), CAM)
        m = V.measure_dots(flat, CAM, ref)
    elif kind == "tags":
        m = V.measure_tags(flat, CAM, V.measure_tags(ref_img, CAM))
    elif kind == "lines":
        m = V.measure_lines(flat, CAM, V.measure_lines(ref_img, CAM))
    elif kind == "regions":
        m = V.measure_regions(flat, CAM, V.measure_regions(ref_img, CAM))
    else:
        m = V.measure_keypoints(flat, CAM, V.KeypointMatcher(texture(np.random.default_rng(0))))
    assert len(m) > 0 and m.n_valid == 0 and not m.valid.any()


@pytest.mark.parametrize(
    "img, match",
    [
        (np.zeros((0, 0), np.uint8), "empty"),
        (np.zeros((48, 64), np.float32), "dtype uint8, got float32"),
        (np.zeros((48, 64), np.uint16), "dtype uint8, got uint16"),
        (np.zeros((48, 64, 2), np.uint8), "channels, got 2"),
        (np.zeros((48, 64, 3, 1), np.uint8), "shape"),
    ],
)
def test_bad_images_raise_value_error(img, match):
    for fn in (
        V.detect_dots,
        V.detect_tags,
        lambda i: V.detect_lines(i, CAM),
        lambda i: V.segment_regions(i, CAM),
        V.KeypointMatcher,
    ):
        with pytest.raises(ValueError, match=match):
            fn(img)
    with pytest.raises(TypeError, match="numpy array"):
        V.detect_dots([[1, 2]])


# ------------------------------------------------------------------ pose
def test_pnp_tag_returns_both_solutions_and_exact_pose():
    cTt = V.make_T(V.rot_y(0.5) @ V.rot_x(0.3), [0.1, 0.05, 1.5])
    obj = V.tag_object_points(0.15)
    uv, _ = CAM.project(obj @ cTt[:3, :3].T + cTt[:3, 3])
    res = V.solve_pnp_tag(uv, 0.15, CAM)
    assert len(res.solutions) == 2
    assert res.solutions[0].reproj_px < 1e-6 < res.solutions[1].reproj_px
    assert np.allclose(res.cTt, cTt, atol=1e-8)
    pts = np.random.default_rng(6).uniform(-0.3, 0.3, (12, 3))
    uv2, _ = CAM.project(pts @ cTt[:3, :3].T + cTt[:3, 3])
    for method in ("epnp", "iterative", "sqpnp"):
        assert np.allclose(V.solve_pnp(pts, uv2, CAM, method).cTt, cTt, atol=1e-6)
    with pytest.raises(ValueError, match="at least 4"):
        V.solve_pnp(pts[:3], uv2[:3], CAM)


def test_homography_decomposition_picks_the_physical_solution():
    rng = np.random.default_rng(7)
    n_t = np.array([0.2, -0.1, -1.0])  # target front normal in the reference camera (faces it)
    n_t /= np.linalg.norm(n_t)
    d = 1.8
    # plane points: n_ref . X = d with n_ref = -n_t (from the camera to the plane)
    n_ref = -n_t
    xy = rng.uniform(-0.4, 0.4, (30, 2))
    m = np.column_stack([xy, np.ones(30)])
    X = m * (d / (m @ n_ref))[:, None]
    R = V.rot_y(0.25) @ V.rot_x(-0.1) @ V.rot_z(0.15)
    t = np.array([0.3, -0.1, 0.5])
    uv_ref, _ = CAM.project(X)
    uv_cur, _ = CAM.project(X @ R.T + t)
    G, inl = V.estimate_homography(uv_ref, uv_cur)
    assert inl.all()
    sols = V.decompose_homography(G, CAM, uv_ref)
    assert 1 <= len(sols) <= 2 and all(s.score == 1.0 for s in sols)
    best = V.decompose_homography(G, CAM, uv_ref, n_ref_hint=n_t)[0]
    assert np.allclose(best.R, R, atol=1e-6)
    assert np.allclose(best.t_over_d * d, t, atol=1e-6)
    assert np.allclose(best.n_ref, n_ref, atol=1e-6)
    assert np.allclose(best.cTcd(d), V.make_T(R, t), atol=1e-6)


def test_small_tag_refinement_keeps_short_profiles_in_bounds():
    """Tags a few cells wide give edge profiles of 9-11 samples (R < 1.4 px): the light level
    then averages 2 samples, which must stay inside the profile (it indexed past it)."""
    from _synth import tag_image

    from vservo.vision import refine_quad_edges

    for side in (14.0, 16.0, 18.0, 22.0):
        c = np.array([[200.0, 200.0], [200 + side, 201.0], [199 + side, 200 + side], [199.0, 199 + side]])
        img = tag_image(c)
        q = refine_quad_edges(img, c + 0.4, cells=8)
        assert q.shape == (4, 2) and np.isfinite(q).all()
