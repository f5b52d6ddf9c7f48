"""``vservo calibrate`` on real third-party chessboard photos and on rendered boards of known intrinsics."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.real._zhang import calibrate_zhang
from vservo.vision import Camera, calibrate_views, detect_board, load_camera, make_T, parse_board

REAL = Path(__file__).resolve().parents[2] / "data" / "real"
CHESS = REAL / "chessboard"
BOARD_REAL = "chessboard:9x6:0.025"


def _cli(*args, cwd=None):
    p = subprocess.run(
        [sys.executable, "-m", "vservo.servo.app.cli", "calibrate", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
    )
    return p.returncode, p.stdout, p.stderr


def _rgb(path):
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


@pytest.fixture(scope="module")
def real_cli(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    code, out, err = _cli(CHESS, "--board", BOARD_REAL, "--out", d / "cam.yml", "--plot", d / "cal.png", "--json")
    assert code == 0, err
    return json.loads(out), d


def test_real_chessboard_photos_against_an_independent_calibration(real_cli):
    """OpenCV's calibration (through the CLI) vs Zhang + LM written for the test, same corners."""
    doc, d = real_cli
    for key in ("rms_px", "fx", "fy", "cx", "cy", "dist", "width", "height", "views_used", "views_rejected"):
        assert key in doc
    assert len(doc["per_view_rms_px"]) == len(doc["views_used"]) == 13
    assert doc["rms_px"] < 0.4
    board = parse_board(BOARD_REAL)
    obj, img = [], []
    for f in doc["views_used"]:
        uv, P, why = detect_board(_rgb(f), board)
        assert uv is not None, why
        obj.append(P)
        img.append(uv)
    K, dist, rms, ok = calibrate_zhang(obj, img)
    assert ok
    print(
        f"real chessboard photos (13 views, 640x480): OpenCV RMS {doc['rms_px']:.3f} px fx {doc['fx']:.2f} "
        f"fy {doc['fy']:.2f} cx {doc['cx']:.2f} cy {doc['cy']:.2f}; independent Zhang+LM RMS {rms:.3f} px "
        f"fx {K[0, 0]:.2f} fy {K[1, 1]:.2f} cx {K[0, 2]:.2f} cy {K[1, 2]:.2f}"
    )
    # the same model and data: the two optimizers must land on the same minimum
    assert abs(rms - doc["rms_px"]) < 0.01
    assert abs(K[0, 0] / doc["fx"] - 1) < 0.002 and abs(K[1, 1] / doc["fy"] - 1) < 0.002
    assert abs(K[0, 2] - doc["cx"]) < 1.0 and abs(K[1, 2] - doc["cy"]) < 1.0
    # and OpenCV's own calibration of these photos (shipped with them, other corners, fixed
    # aspect ratio) agrees on the focal length within 1.5 %
    ref = load_camera(CHESS / "opencv_left_intrinsics.yml")
    assert abs(doc["fx"] / ref.fx - 1) < 0.015
    cam = load_camera(d / "cam.yml")
    assert cam.has_distortion and abs(cam.fx - doc["fx"]) < 1e-6
    assert (d / "cal.png").stat().st_size > 10_000


def test_views_without_the_board_are_listed_and_left_out(tmp_path):
    no_board = REAL / "charuco_board.jpg"  # 640x480, a ChArUco board: no 9x6 chessboard
    other_size = REAL / "box.png"
    code, out, err = _cli(
        CHESS / "left01.jpg", CHESS / "left02.jpg", CHESS / "left03.jpg", CHESS / "left04.jpg", no_board,
        "--board", BOARD_REAL, "--out", tmp_path / "c.yml", "--json",
    )  # fmt: skip
    assert code == 0, err
    rej = {Path(r["file"]).name: r["reason"] for r in json.loads(out)["views_rejected"]}
    assert "no 9x6 chessboard found" in rej["charuco_board.jpg"]
    code, out, err = _cli(CHESS, other_size, "--board", BOARD_REAL, "--out", tmp_path / "d.yml", "--json")
    rej = {Path(r["file"]).name: r["reason"] for r in json.loads(out)["views_rejected"]}
    assert "differs from the first view's 640x480" in rej["box.png"]


def test_an_outlier_view_is_left_out():
    """A view through another lens (a photo re-warped with a strong off-centre radial distortion)."""
    board = parse_board(BOARD_REAL)
    views = [(f.name, _rgb(f)) for f in sorted(CHESS.glob("*.jpg"))]
    img = views[3][1]
    h, w = img.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    cx, cy = 200.0, 150.0
    r2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / 400.0**2
    warped = cv2.remap(img, cx + (xx - cx) * (1 + 0.25 * r2), cy + (yy - cy) * (1 + 0.25 * r2), cv2.INTER_LINEAR)
    res = calibrate_views([*views, ("other_lens.jpg", warped)], board)
    rej = dict(res.views_rejected)
    assert "other_lens.jpg" in rej and rej["other_lens.jpg"].startswith("outlier: view RMS"), res.views_rejected
    assert "other_lens.jpg" not in res.views_used and len(res.views_used) == 13 and res.rms_px < 0.4


def test_bad_input_and_overwrite(tmp_path):
    out = tmp_path / "cam.yml"
    out.write_text("keep me")
    code, _, err = _cli(CHESS, "--board", BOARD_REAL, "--out", out)
    assert code == 2 and "exists" in err and out.read_text() == "keep me"
    for bad, msg in (
        ("chessboard:9x6", "expected chessboard:COLSxROWS"),
        ("chessboard:9by6:0.02", "COLSxROWS"),
        ("chessboard:9x6:-1", "SQUARE_M must be > 0"),
        ("charuco:5x7:0.04:0.05:6x6_250", "MARKER_M must be > 0 and smaller"),
        ("charuco:5x7:0.04:0.02:7x3", "DICT must be one of"),
    ):
        code, _, err = _cli(CHESS, "--board", bad, "--out", tmp_path / "x.yml")
        assert code == 2 and msg in err and "Traceback" not in err, (bad, err)
    code, _, err = _cli(tmp_path / "nothing", "--board", BOARD_REAL, "--out", tmp_path / "x.yml")
    assert code == 2 and "no such file or folder" in err
    code, out_, err = _cli(REAL / "building.jpg", "--board", BOARD_REAL, "--out", tmp_path / "y.yml", "--json")
    assert code == 1 and not (tmp_path / "y.yml").exists()
    assert json.loads(out_)["views_rejected"][0]["reason"].startswith("no 9x6 chessboard")
    code, _, err = _cli(CHESS, "--board", BOARD_REAL, "--out", out, "--force", "--format", "ros")
    assert code == 0 and abs(load_camera(out).fx - 531.9) < 5


def test_real_charuco_photo_is_detected():
    """The webcam photo of a printed ChArUco board (5x7 squares, DICT_6X6_250): all 24 corners."""
    board = parse_board("charuco:5x7:0.04:0.02:6x6_250")
    uv, P, why = detect_board(_rgb(REAL / "charuco_board.jpg"), board)
    assert uv is not None, why
    assert len(uv) == 24 and P.shape == (24, 3)
    # the corners of a planar board are related to the board by one homography (after
    # undistortion with the calibration shipped beside the photo): sub-pixel residual
    cam = load_camera(REAL / "charuco_camera.yml")
    und = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, np.array(cam.dist), P=cam.K).reshape(-1, 2)
    H, _ = cv2.findHomography(P[:, :2], und, 0)
    p = cv2.perspectiveTransform(P[:, :2].reshape(-1, 1, 2), H).reshape(-1, 2)
    res = np.linalg.norm(p - und, axis=1)
    print(f"real ChArUco photo: 24 corners, homography residual RMS {np.sqrt(np.mean(res**2)):.3f} px")
    assert np.sqrt(np.mean(res**2)) < 0.6


# ------------------------------------------------------------------ rendered boards
CAM = Camera(612.0, 598.0, 327.4, 236.8, 640, 480)


def _look_at(eye, target, roll):
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    R = np.column_stack([x, y, z]) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return make_T(R, eye)


def _board_poses(centre, n, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        d = rng.uniform(0.7, 1.1)
        az, el = np.radians(rng.uniform(-40, 40)), np.radians(rng.uniform(-30, 30))
        eye = centre + d * np.array([-np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        out.append(_look_at(eye, centre + rng.uniform(-0.05, 0.05, 3), np.radians(rng.uniform(-25, 25))))
    return out


@pytest.mark.render
def test_rendered_checker_target_gives_the_known_intrinsics(tmp_path):
    """The scenes' `checker` target rendered from 14 poses: focal within 0.5 %, principal point within 1 px."""
    from vservo.scenes import render, scene_from_dict

    scene = scene_from_dict(
        {
            "name": "calib",
            "goal": [0.0, 0.0, 0.0],
            "start": [0.0, 0.0, 0.0],
            "background": [0.5, 0.5, 0.5],
            "ground": {"size": [20.0, 20.0], "center": [0.0, 0.0]},
            "targets": [
                {
                    "type": "checker",
                    "name": "board",
                    "position": [3.0, 0.0, 1.5],
                    "facing_deg": 180.0,
                    "rows": 7,
                    "cols": 9,
                    "square": 0.05,
                }
            ],
        }
    )
    views = tmp_path / "views"
    views.mkdir()
    for k, wTc in enumerate(_board_poses(np.array([3.0, 0.0, 1.5]), 14, seed=3)):
        rgb = render(scene, wTc, CAM).rgb
        cv2.imwrite(str(views / f"v{k:02d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    code, out, err = _cli(views, "--board", "chessboard:8x6:0.05", "--out", tmp_path / "cam.yml", "--json")
    assert code == 0, err
    doc = json.loads(out)
    print(
        f"rendered checker ({len(doc['views_used'])} views): RMS {doc['rms_px']:.3f} px; fx {doc['fx']:.2f} "
        f"(true {CAM.fx}), fy {doc['fy']:.2f} ({CAM.fy}), cx {doc['cx']:.2f} ({CAM.cx}), cy {doc['cy']:.2f} ({CAM.cy})"
    )
    assert len(doc["views_used"]) >= 12
    assert abs(doc["fx"] / CAM.fx - 1) < 0.005 and abs(doc["fy"] / CAM.fy - 1) < 0.005
    assert abs(doc["cx"] - CAM.cx) < 1.0 and abs(doc["cy"] - CAM.cy) < 1.0


def test_charuco_views_of_known_intrinsics():
    """A ChArUco board image (OpenCV's generator) seen from 12 poses through K (exact homographies)."""
    board = parse_board("charuco:7x5:0.04:0.03:5x5_100")
    px_per_m = 4000.0
    W, H = int(7 * 0.04 * px_per_m), int(5 * 0.04 * px_per_m)
    art = board._charuco().generateImage((W, H), marginSize=0)
    margin = 60
    art = cv2.copyMakeBorder(art, margin, margin, margin, margin, cv2.BORDER_CONSTANT, value=255)
    # board frame (x right, y down, metres) -> art pixels (pixel centres at integers)
    A = np.array([[px_per_m, 0, margin - 0.5], [0, px_per_m, margin - 0.5], [0, 0, 1]])
    rng = np.random.default_rng(5)
    views = []
    centre = np.array([0.14, 0.10, 0.0])
    for k in range(12):
        rv = np.radians(rng.uniform(-35, 35, 3)) * np.array([1, 1, 0.5])
        R = cv2.Rodrigues(rv)[0]
        t = -R @ centre + np.array([*rng.uniform(-0.03, 0.03, 2), rng.uniform(0.45, 0.65)])
        Hb = CAM.K @ np.column_stack([R[:, 0], R[:, 1], t])  # board (x, y, 1) -> image
        Himg = Hb @ np.linalg.inv(A)
        # supersampled warp (x4) then area-averaged, an image integrated over its pixels:
        # a small-image coordinate u is u_big = 4 (u + 0.5) - 0.5 in the large one
        S = np.array([[4.0, 0, 1.5], [0, 4.0, 1.5], [0, 0, 1]])
        big = cv2.warpPerspective(art, S @ Himg, (640 * 4, 480 * 4), flags=cv2.INTER_LINEAR, borderValue=128)
        img = cv2.resize(big, (640, 480), interpolation=cv2.INTER_AREA)
        views.append((f"c{k}", img))
    res = calibrate_views(views, board)
    c = res.camera
    print(
        f"ChArUco rendered ({len(res.views_used)} views): RMS {res.rms_px:.3f} px; fx {c.fx:.2f} ({CAM.fx}) "
        f"fy {c.fy:.2f} ({CAM.fy}) cx {c.cx:.2f} ({CAM.cx}) cy {c.cy:.2f} ({CAM.cy}); left out {res.views_rejected}"
    )
    assert len(res.views_used) >= 10
    assert abs(c.fx / CAM.fx - 1) < 0.005 and abs(c.fy / CAM.fy - 1) < 0.005
    assert abs(c.cx - CAM.cx) < 1.0 and abs(c.cy - CAM.cy) < 1.0
