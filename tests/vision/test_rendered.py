"""Extractors against the renderer's ground truth (640x480, 0.5-3 m, oblique up to 60 deg).

Each scene is rendered once per module at a few seeded poses; every image is also tested
with Gaussian noise (sigma = 2 grey levels) and with blur (sigma = 0.8 px) plus noise.
Accuracy figures are printed with ``-s``.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import vservo.vision as V

pytestmark = pytest.mark.render

VARIANTS = ("clean", "noise", "blur+noise")


def look_at(position, target, roll=0.0):
    """OpenCV camera pose ``wTc`` at ``position`` looking at ``target`` (world z up), rolled."""
    z = np.asarray(target, float) - position
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.column_stack([x, y, z]) @ V.rot_z(roll)
    return V.make_T(R, position)


def poses_around(wTt, centre_w, n, rng, d_range=(0.5, 3.0), max_oblique_deg=60.0, aim_jitter=0.03):
    """n camera poses facing the target plane (normal = wTt z axis) from distance d, obliquity <= max."""
    out = []
    nz, ny = wTt[:3, 2], wTt[:3, 1]
    nx = np.cross(ny, nz)
    for k in range(n):
        d = d_range[0] + (d_range[1] - d_range[0]) * (k + rng.uniform()) / n
        ob = np.radians(max_oblique_deg) * np.sqrt(rng.uniform())
        az = rng.uniform(-np.pi, np.pi)
        direction = np.cos(ob) * nz + np.sin(ob) * (np.cos(az) * nx + 0.35 * np.sin(az) * ny)
        direction /= np.linalg.norm(direction)
        pos = centre_w + d * direction
        pos[2] = max(pos[2], 0.15)
        aim = centre_w + rng.normal(0, aim_jitter * d, 3)
        out.append(look_at(pos, aim, rng.uniform(-0.2, 0.2)))
    return out


def variant(img, name, rng):
    if name == "clean":
        return img
    out = img.astype(np.float32)
    if "blur" in name:
        out = cv2.GaussianBlur(out, (0, 0), 0.8)
    out = out + rng.normal(0.0, 2.0, out.shape)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def default_frames(gl):
    from vservo.scenes import load_scene, render

    scene = load_scene("default")
    rng = np.random.default_rng(11)
    centre = np.array([2.997, 0.0, 0.3])
    frames = []
    for wTc in poses_around(scene.target("frame").wTt, centre, 24, rng):
        out = render(scene, wTc, depth=False)
        frames.append((wTc, out.rgb, scene.truth(wTc)))
    return scene, frames


def _report(name, values, unit):
    v = np.asarray(values, float)
    print(f"\n{name}: n={len(v)} mean={v.mean():.4f} {unit} median={np.median(v):.4f} max={v.max():.4f}")


def test_render_pose_set_covers_the_brief(default_frames):
    scene, frames = default_frames
    c = np.array([2.997, 0.0, 0.3])
    d = [np.linalg.norm(w[:3, 3] - c) for w, _, _ in frames]
    ob = [np.degrees(np.arccos(abs(w[:3, 2] @ scene.target("frame").wTt[:3, 2]))) for w, _, _ in frames]
    assert len(frames) >= 20 and min(d) < 0.7 and max(d) > 2.6 and max(ob) > 40


@pytest.mark.parametrize("var", VARIANTS)
def test_dot_centres_vs_truth(default_frames, var):
    scene, frames = default_frames
    rng = np.random.default_rng(12)
    n_w = scene.target("dots").wTt[:3, 2]
    raw, corr, found, total = [], [], 0, 0
    for wTc, rgb, truth in frames:
        img = variant(rgb, var, rng)
        tp = [p for p in truth["points"] if p["id"].startswith("dot")]
        tp = [p for p in tp if V.Camera.in_view(scene.camera, p["uv_px"][None], 15)[0]]
        if not tp:
            continue
        dots = V.detect_dots(img)
        uv_t = np.array([p["uv_px"] for p in tp])
        total += len(tp)
        idx = V.associate_nearest(dots.uv_px, uv_t, 3.0)
        ok = idx >= 0
        found += int(ok.sum())
        if not ok.any():
            continue
        raw += list(np.linalg.norm(dots.uv_px[idx[ok]] - uv_t[ok], axis=1))
        n_c = wTc[:3, :3].T @ n_w
        cc = V.circle_centre(dots.uv_px[idx[ok]], dots.cov_px[idx[ok]], scene.camera, n_c)
        corr += list(np.linalg.norm(cc - uv_t[ok], axis=1))
    _report(f"dots raw centroid [{var}]", raw, "px")
    _report(f"dots circle-centre corrected [{var}]", corr, "px")
    assert found >= 0.9 * total and total >= 40
    assert np.mean(raw) <= 0.2
    assert np.mean(corr) <= 0.2


@pytest.mark.parametrize("var", VARIANTS)
def test_tag_corners_vs_truth(default_frames, var):
    scene, frames = default_frames
    rng = np.random.default_rng(13)
    errs, seen, found = [], 0, 0
    for _wTc, rgb, truth in frames:
        img = variant(rgb, var, rng)
        tp = {p["id"]: p["uv_px"] for p in truth["points"] if p["id"].startswith("tag0:")}
        if len(tp) < 4:
            continue
        seen += 1
        m = V.measure_tags(img, scene.camera, tag_ids=[0])
        if not m.valid.all():
            continue
        found += 1
        uv_t = np.array([tp[f"tag0:{k}"] for k in range(4)])
        errs += list(np.linalg.norm(m.uv_px - uv_t, axis=1))
    _report(f"tag corners [{var}]", errs, "px")
    assert seen >= 15 and found >= 0.9 * seen
    assert np.mean(errs) <= 0.3


def _oriented_truth(truth, camera, frame_centre_uv):
    """Truth lines with the dark->light orientation (frame bar dark on a light wall)."""
    rho, th, ids = [], [], []
    c = camera.pixel_to_normalized(frame_centre_uv[None])[0]
    for ln in truth["lines"]:
        r, t = ln["rho"], ln["theta"]
        s = np.cos(t) * c[0] + np.sin(t) * c[1] - r  # > 0: centre on the normal's side
        outer = ":outer_" in ln["id"]
        if (outer and s > 0) or (not outer and s < 0):
            r, t = -r, V.wrap_angle(t + np.pi)
        rho.append(r)
        th.append(t)
        ids.append(ln["id"])
    return ids, np.array(rho), np.array(th)


@pytest.mark.parametrize("var", VARIANTS)
def test_lines_vs_truth(default_frames, var):
    scene, frames = default_frames
    rng = np.random.default_rng(14)
    cam = scene.camera
    fw = scene.target("frame").wTt
    dth, drho, matched, total = [], [], 0, 0
    for wTc, rgb, truth in frames:
        img = variant(rgb, var, rng)
        # only lines seen over >= 60 px and away from the border (partly visible edges are short)
        lines = []
        for ln in truth["lines"]:
            uv = ln["uv_px"]
            a, b = uv[0], uv[1]
            ok, p0, p1 = cv2.clipLine(
                (8, 8, cam.width - 16, cam.height - 16), tuple(int(v) for v in a), tuple(int(v) for v in b)
            )
            if ok and np.hypot(p1[0] - p0[0], p1[1] - p0[1]) >= 60:
                lines.append(ln)
        if not lines:
            continue
        centre_uv, _ = cam.project_world(wTc, fw[:3, 3][None])
        ids, rho_t, th_t = _oriented_truth({"lines": lines}, cam, centre_uv[0])
        L = V.detect_lines(img, cam)
        m = V.match_lines(L, rho_t, th_t, oriented=True, focal_px=cam.fx, angle_scale_deg=1.0, offset_scale_px=1.0)
        total += len(ids)
        matched += int(m.valid.sum())
        dth += list(np.degrees(np.abs(m.theta[m.valid] - th_t[m.valid])))
        drho += list(np.abs(m.rho[m.valid] - rho_t[m.valid]) * cam.fx)
    _report(f"lines theta [{var}]", dth, "deg")
    _report(f"lines rho [{var}]", drho, "px")
    assert total >= 60 and matched >= 0.85 * total
    assert np.mean(dth) <= 0.2
    assert np.mean(drho) <= 0.5


@pytest.mark.parametrize("var", VARIANTS)
def test_region_area_vs_truth(default_frames, var):
    scene, frames = default_frames
    rng = np.random.default_rng(15)
    cam = scene.camera
    rel, dc, seen = [], [], 0
    red = np.array([0.8, 0.1, 0.1]) * 255
    for _wTc, rgb, truth in frames:
        img = variant(rgb, var, rng)
        tr = [r for r in truth["regions"] if r["id"] == "disk" and cam.in_view(r["polygon_px"], 3).all()]
        if not tr:
            continue
        seen += 1
        regs = V.segment_regions(img, cam, color=red, min_area_px=20)
        assert regs, "disk not segmented"
        r = regs[0]
        rel.append(abs(r.area_px / tr[0]["area_px"] - 1.0) * 100)
        dc.append(np.linalg.norm(r.centroid_px - tr[0]["centroid_px"]))
    _report(f"disk area [{var}]", rel, "%")
    _report(f"disk centroid [{var}]", dc, "px")
    assert seen >= 15
    assert np.mean(rel) <= 1.0


@pytest.fixture(scope="module")
def tag_frames_15m(gl):
    from vservo.scenes import load_scene, render

    scene = load_scene("tags")
    t = scene.target("tag0")
    rng = np.random.default_rng(16)
    frames = []
    for wTc in poses_around(t.wTt, t.wTt[:3, 3], 8, rng, d_range=(1.5, 1.5), max_oblique_deg=45.0, aim_jitter=0.02):
        frames.append((wTc, render(scene, wTc, depth=False).rgb))
    return scene, t, frames


@pytest.mark.parametrize("var", VARIANTS)
def test_pnp_tag_at_1_5m(tag_frames_15m, var):
    scene, tag, frames = tag_frames_15m
    rng = np.random.default_rng(17)
    dt, dr = [], []
    for wTc, rgb in frames:
        img = variant(rgb, var, rng)
        m = V.measure_tags(img, scene.camera, tag_ids=[0])
        assert m.valid.all()
        res = V.solve_pnp_tag(m.uv_px, tag.size, scene.camera)
        assert len(res.solutions) == 2
        cTt = V.inv_T(wTc) @ tag.wTt
        dt.append(np.linalg.norm(res.cTt[:3, 3] - cTt[:3, 3]) * 1000)
        dr.append(np.degrees(np.linalg.norm(V.thetau(res.cTt[:3, :3].T @ cTt[:3, :3]))))
    _report(f"PnP tag 1.5 m position [{var}]", dt, "mm")
    _report(f"PnP tag 1.5 m rotation [{var}]", dr, "deg")
    assert np.mean(dt) <= 5.0 and np.mean(dr) <= 0.5


@pytest.fixture(scope="module")
def poster_frames(gl):
    from vservo.scenes import load_scene, render

    scene = load_scene("poster")
    p = scene.target("poster")
    rng = np.random.default_rng(18)
    ref_wTc = look_at(p.wTt[:3, 3] + 1.0 * p.wTt[:3, 2], p.wTt[:3, 3])
    ref = render(scene, ref_wTc, depth=False).rgb
    cur = []
    for wTc in poses_around(p.wTt, p.wTt[:3, 3], 8, rng, d_range=(0.7, 2.0), max_oblique_deg=40.0, aim_jitter=0.02):
        cur.append((wTc, render(scene, wTc, depth=False).rgb))
    return scene, p, ref_wTc, ref, cur


def _plane_homography(camera, wTc_a, wTc_b, corners_w):
    a, _ = camera.project_world(wTc_a, corners_w)
    b, _ = camera.project_world(wTc_b, corners_w)
    G, _ = cv2.findHomography(a, b, 0)
    return G


@pytest.mark.parametrize("var", ("clean", "blur+noise"))
def test_poster_keypoint_matching_correct(poster_frames, var):
    scene, poster, ref_wTc, ref, cur = poster_frames
    rng = np.random.default_rng(19)
    corners_w = np.array([P for _, P in poster.points])
    km = V.KeypointMatcher(ref)
    correct, total, n_views = 0, 0, 0
    for wTc, rgb in cur:
        uv_c, _ = scene.camera.project_world(wTc, corners_w)
        if not scene.camera.in_view(uv_c).all():
            continue
        n_views += 1
        mt = km.match(variant(rgb, var, rng))
        assert len(mt) >= 30
        G = _plane_homography(scene.camera, ref_wTc, wTc, corners_w)
        p = np.column_stack([mt.ref_uv_px, np.ones(len(mt))]) @ G.T
        err = np.linalg.norm(p[:, :2] / p[:, 2:] - mt.uv_px, axis=1)
        correct += int((err <= 2.0).sum())
        total += len(mt)
    print(f"\nposter matching [{var}]: {n_views} views, {total} inliers, {100 * correct / max(total, 1):.2f} % correct")
    assert n_views >= 5 and correct >= 0.95 * total


def test_homography_decomposition_on_poster(poster_frames):
    scene, poster, ref_wTc, ref, cur = poster_frames
    km = V.KeypointMatcher(ref)
    n_t = V.inv_T(ref_wTc)[:3, :3] @ poster.wTt[:3, 2]  # target normal in the reference camera
    d_star = float(-(V.inv_T(ref_wTc) @ poster.wTt)[:3, 3] @ n_t)
    for wTc, rgb in cur[:4]:
        mt = km.match(rgb)
        sol = V.decompose_homography(mt.model, scene.camera, mt.ref_uv_px, n_ref_hint=n_t)[0]
        cTcd = V.inv_T(wTc) @ ref_wTc
        assert np.degrees(np.linalg.norm(V.thetau(sol.R.T @ cTcd[:3, :3]))) < 2.0  # a fitted H is good to ~1 deg
        assert np.linalg.norm(sol.t_over_d * d_star - cTcd[:3, 3]) < 0.05
