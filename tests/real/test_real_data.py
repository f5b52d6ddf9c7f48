"""Real third-party photos and videos (data/real, licences in its README): what rendered scenes never show.

Tags on a webcam photo of a printed ChArUco board, regions on a photo of coins, calibration
files with distortion, keypoints on a real pair of different sizes and on a real moving-camera
clip (ok -> partial -> lost -> stop), a static-camera clip (commands near zero), lines on real
footage (error in (rho, theta) small on the static camera), EXIF orientation.
"""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

import cv2
import numpy as np
import pytest

import vservo.vision as V
from vservo.servo.app.cli import main

REAL = Path(__file__).resolve().parents[2] / "data" / "real"


def _rgb(name):
    return cv2.cvtColor(cv2.imread(str(REAL / name)), cv2.COLOR_BGR2RGB)


def _frames(name):
    cap = cv2.VideoCapture(str(REAL / name))
    out = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        out.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    return out


def _cam_file(tmp_path, shape, name="cam.yml"):
    return str(V.save_camera(V.Camera.from_fov(shape[1], shape[0], 60.0), tmp_path / name))


def _features(capsys, *args):
    rc = main(["features", *map(str, args), "--json"])
    cap = capsys.readouterr()
    assert cap.out.strip(), f"exit {rc}: {cap.err}"
    return rc, json.loads(cap.out), cap.err


def test_real_data_set_is_small_and_licensed():
    files = [p for p in REAL.rglob("*") if p.is_file()]
    assert sum(p.stat().st_size for p in files) <= 5 * 1024 * 1024
    readme = (REAL / "README.md").read_text()
    for p in files:
        if p.suffix in (".md", ".txt"):
            continue
        assert p.name in readme or p.parent.name in readme, f"{p.name}: no source/licence line in README"


# ------------------------------------------------------------------ tags
def test_tags_on_a_real_photo_name_the_family_found(tmp_path, capsys, caplog):
    caplog.set_level(logging.INFO, logger="vservo")
    """Default family on an ArUco photo: none found, and the message says which family is there."""
    img = REAL / "charuco_board.jpg"
    cam = REAL / "charuco_camera.yml"
    rc, out, err = _features(capsys, img, "--camera", cam, "--kind", "tags")
    assert rc == 0 and out["n_tags"] == 0 and out["points"] == []
    assert out["families_found"]["aruco_6x6_250"] == 17
    said = err + caplog.text
    assert "no apriltag_36h11 tag found" in said and "try --family aruco_6x6_250" in said
    rc = main(["features", str(img), "--camera", str(cam), "--kind", "tags", "--family", "aruco_6x6_250"])
    said = capsys.readouterr().err + caplog.text
    assert rc == 0 and "17 tags (68 corners) found" in said


def test_real_tag_corners_fit_the_printed_board(capsys):
    """The 17 markers' 68 corners vs the board's geometry (one homography after undistortion)."""
    rc, out, _ = _features(
        capsys, REAL / "charuco_board.jpg", "--camera", REAL / "charuco_camera.yml", "--family", "aruco_6x6_250"
    )
    board = V.parse_board("charuco:5x7:0.04:0.02:6x6_250")._charuco()
    obj = {int(i): np.asarray(c, float).reshape(4, 3) for i, c in zip(board.getIds().ravel(), board.getObjPoints())}
    P = np.concatenate([obj[t["id"]][:, :2] for t in out["tags"]])
    uv = np.concatenate([np.asarray(t["corners_px"]) for t in out["tags"]])
    cam = V.load_camera(REAL / "charuco_camera.yml")
    und = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, np.array(cam.dist), P=cam.K).reshape(-1, 2)
    H, _ = cv2.findHomography(P, und, 0)
    r = np.linalg.norm(cv2.perspectiveTransform(P.reshape(-1, 1, 2), H).reshape(-1, 2) - und, axis=1)
    print(
        f"real ArUco photo: 68 tag corners vs the board plane: RMS {np.sqrt(np.mean(r**2)):.3f} px, max {r.max():.3f}"
    )
    assert len(out["tags"]) == 17 and np.sqrt(np.mean(r**2)) < 0.5


def test_annotation_marks_scale_with_the_image(tmp_path, capsys):
    big = cv2.resize(cv2.imread(str(REAL / "charuco_board.jpg")), None, fx=2.5, fy=2.5)
    p = tmp_path / "big.png"
    cv2.imwrite(str(p), big)
    cam = _cam_file(tmp_path, big.shape)
    sizes = {}
    for name, path in (("small", REAL / "charuco_board.jpg"), ("big", p)):
        ann = tmp_path / f"{name}_ann.png"
        c = REAL / "charuco_camera.yml" if name == "small" else cam
        main(["features", str(path), "--camera", str(c), "--family", "aruco_6x6_250", "--annotate", str(ann)])
        a, b = cv2.imread(str(ann)).astype(int), cv2.imread(str(path)).astype(int)
        sizes[name] = int((np.abs(a - b).sum(axis=2) > 60).sum())  # pixels drawn over
    capsys.readouterr()
    ratio = sizes["big"] / sizes["small"]
    # marks scale with the image: the drawn area grows like the image area (2.5^2), not stays put
    assert 2.5**2 * 0.5 < ratio < 2.5**2 * 1.6, sizes


# ------------------------------------------------------------------ regions
def test_regions_on_a_real_photo_follow_a_shift():
    """Coins (light on dark): the same regions after an integer shift, centroids moved by it.

    ``np.roll`` keeps the grey-level histogram (so Otsu's threshold) exactly; the shift is small
    enough that no coin reaches the border (regions touching it are invalid by design).
    """
    img = cv2.imread(str(REAL / "coins.png"), cv2.IMREAD_GRAYSCALE)
    cam = V.Camera.from_fov(img.shape[1], img.shape[0], 60.0)
    ref = V.measure_regions(img, cam, polarity="light")
    shift = np.array([-4.0, -3.0])
    moved = np.roll(img, (-3, -4), axis=(0, 1))
    m = V.measure_regions(moved, cam, ref, polarity="light")
    ok = m.valid & ref.valid
    assert ref.n_valid >= 10 and ok.sum() == ref.n_valid
    d = m.uv_px[ok] - ref.uv_px[ok] - shift
    area = np.asarray(m.extra["area_px"])[ok] / np.asarray(ref.extra["area_px"])[ok]
    print(
        f"real coins: {ok.sum()} regions, centroid shift error max {np.abs(d).max():.4f} px, area ratio {area.min():.4f}-{area.max():.4f}"
    )
    assert np.abs(d).max() < 0.05 and np.abs(area - 1).max() < 0.01


# ------------------------------------------------------------------ calibration files
@pytest.mark.parametrize("name", ["charuco_camera.yml", "chessboard/opencv_left_intrinsics.yml"])
def test_real_calibration_files_with_distortion(name):
    cam = V.load_camera(REAL / name)
    assert cam.has_distortion and abs(cam.dist[0]) > 0.1
    u, v = np.meshgrid(np.linspace(20, cam.width - 20, 9), np.linspace(20, cam.height - 20, 7))
    uv = np.column_stack([u.ravel(), v.ravel()])
    xy = cam.pixel_to_normalized(uv)
    # OpenCV's forward model (projectPoints) takes our undistorted points back to the pixels
    P = np.column_stack([xy, np.ones(len(xy))])
    back, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), cam.K, np.array(cam.dist))
    assert np.abs(back.reshape(-1, 2) - uv).max() < 0.02
    assert np.abs(cam.normalized_to_pixel(xy) - uv).max() < 0.02
    # (OpenCV's undistortPoints with its default 5 iterations is off by up to 77 px in the
    # corners of the ChArUco webcam's file (k3 = 2.95): the camera iterates to convergence)


# ------------------------------------------------------------------ keypoints
def test_keypoints_real_pair_of_different_sizes_and_a_pair_that_does_not_overlap(capsys, caplog):
    cam = REAL / "charuco_camera.yml"
    rc, out, _ = _features(
        capsys, REAL / "box_in_scene.png", "--reference", REAL / "box.png", "--camera", cam, "--kind", "keypoints"
    )
    kp = out["keypoints"]
    assert rc == 0 and kp["accepted"] and kp["inliers"] >= 20 and kp["inlier_ratio"] > 0.5
    assert len(out["matches"]) == kp["inliers"] and kp["model"]["type"] == "homography"
    # the box (324x223) lands inside the scene (512x384) through the fitted model
    H = np.array(kp["model"]["matrix"])
    c = cv2.perspectiveTransform(np.float32([[0, 0], [323, 0], [323, 222], [0, 222]]).reshape(-1, 1, 2), H)
    assert (c.reshape(-1, 2) > 0).all() and (c.reshape(-1, 2) < [512, 384]).all()
    rc, out, err = _features(
        capsys, REAL / "building.jpg", "--reference", REAL / "box.png", "--camera", cam, "--kind", "keypoints"
    )
    kp = out["keypoints"]
    refused = (
        f"non-overlapping real pair: {kp['candidates']} candidates, {kp['inliers']} RANSAC inliers -> {kp['reason']}"
    )
    assert rc == 0 and not kp["accepted"] and out["matches"] == [] and out["points"] == []
    assert "keypoint matches refused" in err + caplog.text
    rc, out, _ = _features(
        capsys, REAL / "box_in_scene.png", "--reference", REAL / "box.png", "--camera", cam,
        "--kind", "keypoints", "--detector", "sift",
    )  # fmt: skip
    assert out["keypoints"]["detector"] == "sift" and out["keypoints"]["accepted"]
    rc = main(["features", str(REAL / "building.jpg"), "--reference", str(REAL / "box.png"), "--camera", str(cam)])
    assert rc == 2 and "only --kind keypoints matches a reference of another size" in capsys.readouterr().err
    print(refused)


def _replay(tmp_path, clip, features, capsys):
    frames = _frames(clip)
    ref = tmp_path / "ref.png"
    cv2.imwrite(str(ref), cv2.cvtColor(frames[0], cv2.COLOR_RGB2BGR))
    cam = _cam_file(tmp_path, frames[0].shape)
    out = tmp_path / "out"
    rc = main(
        ["replay", str(REAL / clip), "--reference", str(ref), "--camera", cam, "--features", features,
         "--out", str(out), "--no-video", "--no-plots", "--json"]
    )  # fmt: skip
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    with open(out / "log.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return json.loads(cap.out), rows


def test_keypoint_replay_on_real_motion_ok_partial_lost_never_a_command_from_garbage(tmp_path, capsys):
    """A real hand-held clip moving away from the reference: ok, then partial, then lost, then stop."""
    doc, rows = _replay(tmp_path, "moving_camera.mp4", "keypoints", capsys)
    status = [r["status"] for r in rows]
    step = [r["step_status"] for r in rows]
    print(
        f"real moving clip, keypoints: {doc['frames_ok']} ok, {doc['frames_partial']} partial, "
        f"{doc['frames_lost']} lost, {doc['frames_stopped']} stopped"
    )
    assert len(rows) == 45 and "unreadable" not in status
    first = {s: status.index(s) for s in ("ok", "partial", "lost")}
    assert first["ok"] == 0 < first["partial"] < first["lost"]
    assert status[-8:] == ["lost"] * 8 and step[-1] == "stop"
    assert doc["frames_stopped"] >= 1 and doc["frames_lost"] >= 1
    assert doc["frames_ok"] + doc["frames_partial"] + doc["frames_lost"] + doc["frames_stopped"] == 45
    for r in rows:
        if r["status"] == "lost":
            assert float(r["v"]) == 0.0 and float(r["omega"]) == 0.0
        else:  # a command only from a match set that passed the gate
            assert int(r["n_features"]) >= V.GATE_MIN_INLIERS


def test_static_camera_commands_near_zero(tmp_path, capsys):
    doc, rows = _replay(tmp_path, "static_camera.mp4", "keypoints", capsys)
    v = np.array([float(r["v"]) for r in rows])
    w = np.array([float(r["omega"]) for r in rows])
    e = np.array([float(r["feature_error_px"]) for r in rows])
    print(
        f"real static camera, keypoints: max |v| {np.abs(v).max():.2e} m/s, max |w| {np.abs(w).max():.2e} rad/s, error <= {e.max():.2f} px"
    )
    assert doc["frames_ok"] == 40
    assert np.abs(v).max() < 1e-3 and np.abs(w).max() < 1e-3 and e.max() < 1.0


# ------------------------------------------------------------------ lines
def test_lines_on_a_static_camera_rho_theta_error_small_segment_midpoints_not():
    """People walk in front of the edges: segments grow and shrink, (rho, theta) stays."""
    frames = _frames("static_camera.mp4")
    cam = V.Camera.from_fov(frames[0].shape[1], frames[0].shape[0], 60.0)
    ref = V.measure_lines(frames[0], cam)
    f_px, lever = V.line_px_scales(cam)
    e_line, e_mid, frame_err = [], [], []
    for img in frames[1:]:
        m = V.measure_lines(img, cam, ref, match_kwargs={"offset_scale_px": 3.0, "angle_scale_deg": 2.0})
        ok = m.valid & ref.valid
        e_line.append(
            V.line_error_px(m.values[ok, 0], m.values[ok, 1], ref.values[ok, 0], ref.values[ok, 1], f_px, lever)
        )
        mids = np.asarray(m.extra["endpoints_px"])[ok].mean(axis=1) - np.asarray(ref.extra["endpoints_px"])[ok].mean(
            axis=1
        )
        e_mid.append(np.linalg.norm(mids, axis=1))
        frame_err.append(m.error_px(ref))
    el, em = np.concatenate(e_line), np.concatenate(e_mid)
    rms_mid = [np.sqrt(np.mean(x**2)) for x in e_mid]
    print(
        f"real static camera, {len(ref)} lines: (rho, theta) error median {np.median(el):.2f} px, "
        f"per-frame RMS median {np.median(frame_err):.2f} px; segment midpoints moved median {np.median(em):.1f}, "
        f"p90 {np.percentile(em, 90):.1f}, max {em.max():.0f} px (per-frame RMS median {np.median(rms_mid):.1f} px)"
    )
    assert np.median(el) < 1.5
    assert np.median(frame_err) * 5 < np.median(rms_mid)
    assert np.isclose(np.median(frame_err), np.median([np.sqrt(np.mean(x**2)) for x in e_line]))


def test_lines_on_a_real_photo_do_not_bridge_background():
    """building.jpg: before the gap limit one line spanned 671 px more than its own segments."""
    img = _rgb("building.jpg")
    cam = V.Camera.from_fov(img.shape[1], img.shape[0], 60.0)
    L = V.detect_lines(img, cam, max_lines=200)
    extent = np.linalg.norm(L.endpoints_px[:, 1] - L.endpoints_px[:, 0], axis=1)
    gaps = extent - L.length_px
    print(f"building.jpg: {len(L)} lines, extent - support max {gaps.max():.0f} px, median {np.median(gaps):.1f} px")
    assert len(L) >= 100 and gaps.max() < 8 * V.MERGE_GAP_PX


# ------------------------------------------------------------------ one image reader, EXIF
def test_exif_orientation_is_applied_by_every_command(tmp_path, capsys):
    """A real JPEG tagged 'rotate 90 CW' (as phones write): features and replay read the same pixels."""
    from PIL import Image

    src = Image.open(REAL / "charuco_board.jpg")
    exif = src.getexif()
    exif[0x0112] = 6  # Orientation: the stored image must be rotated 90 deg clockwise to display
    p = tmp_path / "phone.jpg"
    src.save(p, exif=exif, quality=95)
    upright = np.asarray(Image.open(p).transpose(Image.Transpose.ROTATE_270))  # what a viewer shows
    cam = _cam_file(tmp_path, upright.shape)
    rc, out, err = _features(capsys, p, "--camera", cam, "--family", "aruco_6x6_250")
    assert rc == 0 and (out["width"], out["height"]) == (480, 640) and "scaled" not in err
    assert out["n_tags"] == 17
    img = V.read_image(p)  # the one reader (replay, teach, calibrate use it too)
    assert img.shape == upright.shape and np.abs(img.astype(int) - upright).max() <= 2


@pytest.mark.parametrize("M", [((1.04, -12.0, -9.0)), ((0.95, 20.0, 10.0)), ((1.0, 15.0, -4.0))])
def test_line_pattern_found_among_64_real_lines(M):
    """Re-acquisition with the 64-line cap real images reach: the photo scaled and shifted."""
    s, du, dv = M
    photo = _rgb("building.jpg")
    cam = V.Camera.from_fov(photo.shape[1], photo.shape[0], 60.0)
    moved = cv2.warpAffine(photo, np.float32([[s, 0, du], [0, s, dv]]), photo.shape[1::-1])
    ref = V.measure_lines(photo, cam)
    assert len(ref) == 64
    f = cam.fx
    tx, ty = ((s - 1) * cam.cx + du) / f, ((s - 1) * cam.cy + dv) / f
    true = s * ref.values[:, 0] + tx * np.cos(ref.values[:, 1]) + ty * np.sin(ref.values[:, 1])
    pred = V.register_lines(ref, V.detect_lines(moved, cam), f)
    err = np.abs(pred.values[:, 0] - true) * f
    assert np.median(err) < 1.0 and (err < 4.0).mean() > 0.8
