"""The renderer's pixels against the camera model: projection, depth, determinism, memory."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vservo.scenes import load_scene, render, scene_from_dict
from vservo.vision import Camera, inv_T, make_T, rot_z

pytestmark = pytest.mark.render

# fx != fy and an off-centre principal point
CAM = Camera(560.0, 585.0, 331.7, 228.3, 640, 480)

TEST_SCENE = {
    "name": "test-accuracy",
    "goal": [0.0, 0.0, 0.0],
    "start": [0.0, 0.0, 0.0],
    "background": [0.3, 0.3, 0.3],
    "ground": {"size": [20.0, 20.0], "center": [0.0, 0.0]},
    "targets": [
        # a vertical target plane x = 3, facing -x; dots on a white plate
        {
            "type": "dots",
            "name": "dots",
            "position": [3.0, 0.0, 1.0],
            "facing_deg": 180.0,
            "points": [[-0.12, 0.1], [0.12, 0.1], [0.12, -0.1], [-0.12, -0.1], [0.0, 0.0]],
            "radius": 0.008,
            "plate": [0.5, 0.4],
        },
        {
            "type": "polygon",
            "name": "slab",
            "position": [3.0, 1.2, 1.0],
            "facing_deg": 180.0,
            "vertices": [[-0.4, 0.4], [0.4, 0.4], [0.4, -0.4], [-0.4, -0.4]],
            "color": [0.5, 0.5, 0.9],
        },
        {
            "type": "checker",
            "name": "chk",
            "position": [3.0, 0.0, 1.5],
            "facing_deg": 180.0,
            "rows": 4,
            "cols": 5,
            "square": 0.08,
        },
    ],
}


def _look_at(eye, target, roll=0.0):
    """wTc of an OpenCV camera at ``eye`` looking at ``target`` (world z up), rolled by ``roll``."""
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.column_stack([x, y, z]) @ rot_z(roll)
    return make_T(R, eye)


def _poses(centre, n=24, seed=0, dmin=0.8, dmax=2.5, max_angle=55.0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        d = rng.uniform(dmin, dmax)
        az = np.radians(rng.uniform(-max_angle, max_angle))
        el = np.radians(rng.uniform(-25, 25))
        normal = np.array([-np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        eye = centre + d * normal
        aim = centre + rng.uniform(-0.04, 0.04, 3)
        out.append(_look_at(eye, aim, np.radians(rng.uniform(-20, 20))))
    return out


@pytest.fixture(scope="module")
def scene():
    return scene_from_dict(TEST_SCENE)


def _dot_centroid(gray, uv0, r_px):
    """Intensity-weighted centroid of a dark dot on white, in a window of radius 2.5 r around uv0."""
    w = int(np.ceil(2.5 * r_px + 3))
    u0, v0 = int(round(uv0[0])), int(round(uv0[1]))
    patch = gray[v0 - w : v0 + w + 1, u0 - w : u0 + w + 1].astype(float)
    weight = np.clip(255.0 - patch, 0, None)
    vv, uu = np.mgrid[v0 - w : v0 + w + 1, u0 - w : u0 + w + 1]
    s = weight.sum()
    return np.array([(weight * uu).sum() / s, (weight * vv).sum() / s])


def test_projected_points_land_on_rendered_features(scene):
    """Dot centroids vs the centroid of the projected disk polygon; checker corners vs projection."""
    dot_err, corner_err, centre_bias = [], [], []
    dots = scene.target("dots")
    for wTc in _poses(np.array([3.0, 0.0, 1.25]), n=24):
        out = render(scene, wTc, CAM)
        gray = cv2.cvtColor(out.rgb, cv2.COLOR_RGB2GRAY)
        truth = scene.truth(wTc, CAM, margin=25)
        regions = {r["id"]: r for r in truth["regions"]}
        for pid, P_w in dots.points:
            if pid not in regions:
                continue
            reg = regions[pid]
            r_px = np.sqrt(reg["area_px"] / np.pi)
            c = _dot_centroid(gray, reg["centroid_px"], r_px)
            dot_err.append(np.linalg.norm(c - reg["centroid_px"]))
            uv_centre, _ = CAM.project_world(wTc, P_w[None])
            centre_bias.append(np.linalg.norm(reg["centroid_px"] - uv_centre[0]))
        pts = [p for p in truth["points"] if p["target"] == "chk"]
        if pts:
            uv = np.array([p["uv_px"] for p in pts], np.float32)
            guess = np.round(uv).astype(np.float32).reshape(-1, 1, 2)
            crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
            refined = cv2.cornerSubPix(gray, guess, (4, 4), (-1, -1), crit).reshape(-1, 2)
            corner_err.extend(np.linalg.norm(refined - uv, axis=1))
    dot_err, corner_err = np.array(dot_err), np.array(corner_err)
    assert len(dot_err) >= 60 and len(corner_err) >= 100
    print(
        f"dots: n={len(dot_err)} mean {dot_err.mean():.3f} max {dot_err.max():.3f} px; "
        f"checker corners: n={len(corner_err)} mean {corner_err.mean():.3f} max {corner_err.max():.3f} px; "
        f"perspective bias of the dot centroid: max {max(centre_bias):.4f} px"
    )
    assert dot_err.mean() <= 0.1 and dot_err.max() <= 0.25
    assert corner_err.mean() <= 0.1 and corner_err.max() <= 0.25


def test_half_pixel_offset_matters(scene):
    """Without the +0.5 px principal-point fix the dots would be 0.5 px off: the test can see it."""
    wTc = _look_at(np.array([1.8, 0.0, 1.0]), np.array([3.0, 0.0, 1.0]))
    shifted = Camera(CAM.fx, CAM.fy, CAM.cx - 0.5, CAM.cy - 0.5, CAM.width, CAM.height)
    gray = cv2.cvtColor(render(scene, wTc, shifted).rgb, cv2.COLOR_RGB2GRAY)
    reg = {r["id"]: r for r in scene.truth(wTc, CAM)["regions"]}["dot4"]
    c = _dot_centroid(gray, reg["centroid_px"], np.sqrt(reg["area_px"] / np.pi))
    np.testing.assert_allclose(c - reg["centroid_px"], [-0.5, -0.5], atol=0.1)


@pytest.mark.parametrize("distance", [0.5, 1.0, 2.0, 3.5, 5.0])
@pytest.mark.parametrize("az_deg", [-55.0, 0.0, 40.0])
def test_depth_equals_geometric_depth(scene, distance, az_deg):
    """z-depth of the rendered slab (a plain square in the plane x = 3) vs ray-plane intersection."""
    slab = scene.target("slab")
    centre = slab.wTt[:3, 3]
    az = np.radians(az_deg)
    eye = centre + distance * np.array([-np.cos(az), np.sin(az), 0.0])
    wTc = _look_at(eye, centre, 0.2)
    out = render(scene, wTc, CAM)
    cTw = inv_T(wTc)
    n_c = cTw[:3, :3] @ slab.wTt[:3, 2]
    D_c = -n_c @ (cTw[:3, :3] @ centre + cTw[:3, 3])
    ((_, poly_w),) = slab.regions
    uv, _ = CAM.project_world(wTc, poly_w)
    mask = np.zeros((CAM.height, CAM.width), np.uint8)
    cv2.fillConvexPoly(mask, np.round(uv).astype(np.int32), 1)
    mask = cv2.erode(mask, np.ones((5, 5), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    mask = mask.astype(bool) & (out.depth > 0)
    vv, uu = np.nonzero(mask)
    xy = CAM.pixel_to_normalized(np.column_stack([uu, vv]))
    Z_geo = -D_c / (xy @ n_c[:2] + n_c[2])
    err = np.abs(out.depth[mask].astype(float) - Z_geo)
    assert mask.sum() > 500
    print(
        f"depth at {distance} m: max error {err.max() * 1000:.4f} mm, median {np.median(err) * 1000:.4f} mm over {mask.sum()} px"
    )
    assert err.max() <= 1e-3


def test_rendering_is_deterministic(scene):
    wTc = _poses(np.array([3.0, 0.0, 1.25]), n=1, seed=5)[0]
    a, b = render(scene, wTc, CAM), render(scene, wTc, CAM)
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def test_memory_flat_and_two_scenes_alternate(scene):
    other = load_scene("default")
    cam_small = CAM.scaled(320, 240)
    wTc_a = _look_at(np.array([1.8, 0.2, 1.1]), np.array([3.0, 0.0, 1.2]))
    wTc_b = other.rig.wTc(other.goal)
    ref_a = render(scene, wTc_a, cam_small).rgb
    ref_b = render(other, wTc_b, cam_small).rgb
    for _ in range(20):
        render(scene, wTc_a, cam_small)
    rss0 = _rss_mb()
    for k in range(200):
        if k % 2:
            out = render(scene, wTc_a, cam_small)
            assert np.array_equal(out.rgb, ref_a)
        else:
            out = render(other, wTc_b, cam_small)
            assert np.array_equal(out.rgb, ref_b)
    growth = _rss_mb() - rss0
    print(f"RSS growth over 200 renders: {growth:.1f} MB")
    assert growth < 5.0  # measured 0.1-1 MB
    # and the second scene is still geometrically right: its tag corners at the truth
    gray = cv2.cvtColor(render(other, wTc_b, other.camera).rgb, cv2.COLOR_RGB2GRAY)
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11))
    corners, ids, _ = det.detectMarkers(gray)
    assert ids is not None and list(np.ravel(ids)) == [0]
    truth = {p["id"]: p["uv_px"] for p in other.truth(wTc_b)["points"]}
    expected = np.array([truth[f"tag0:{k}"] for k in range(4)])
    assert np.abs(corners[0].reshape(4, 2) - expected).max() < 1.5  # unrefined detector corners
