import numpy as np
import pytest

from vservo.vision import CalibrationError, Camera, exp_twist, load_camera, save_camera

CAM = Camera(520.0, 540.0, 330.2, 236.7, 640, 480)
DIST = Camera(520.0, 540.0, 330.2, 236.7, 640, 480, (-0.21, 0.05, 0.001, -0.0005, 0.0))


@pytest.mark.parametrize("cam", [CAM, DIST])
def test_pixel_normalized_round_trip(cam):
    rng = np.random.default_rng(0)
    uv = rng.uniform([20, 20], [620, 460], size=(50, 2))
    np.testing.assert_allclose(cam.normalized_to_pixel(cam.pixel_to_normalized(uv)), uv, atol=1e-3)


def test_projection_reference_values():
    uv, Z = CAM.project([[0.1, -0.2, 2.0]])
    np.testing.assert_allclose(uv, [[520 * 0.05 + 330.2, 540 * -0.1 + 236.7]], atol=1e-12)
    assert Z[0] == 2.0


def test_project_world_behind_camera_is_nan():
    wTc = exp_twist([0.3, 0.1, -1.0, 0.1, 0.2, 0.0])
    P_w = wTc[:3, :3] @ np.array([0.0, 0.0, -1.0]) + wTc[:3, 3]  # 1 m behind
    uv, Z = CAM.project_world(wTc, P_w[None])
    assert Z[0] < 0 and np.all(np.isnan(uv))
    assert not CAM.in_view(uv)[0]


def test_in_view_margin():
    uv = np.array([[0.0, 0.0], [639.0, 479.0], [-1.0, 10.0], [320, 240]])
    np.testing.assert_array_equal(CAM.in_view(uv), [True, True, False, True])
    np.testing.assert_array_equal(CAM.in_view(uv, margin=5), [False, False, False, True])


def test_scaled_keeps_field_of_view():
    small = CAM.scaled(320, 240)
    # the same ray goes through the same relative image position
    xy = np.array([[0.1, -0.05]])
    uv_big = CAM.normalized_to_pixel(xy)
    uv_small = small.normalized_to_pixel(xy)
    np.testing.assert_allclose((uv_small + 0.5) * 2, uv_big + 0.5, atol=1e-9)


@pytest.mark.parametrize("fmt", ["opencv", "ros"])
@pytest.mark.parametrize("cam", [CAM, DIST])
def test_calibration_round_trip(tmp_path, fmt, cam):
    p = save_camera(cam, tmp_path / f"cam_{fmt}.yaml", fmt)
    back = load_camera(p)
    np.testing.assert_allclose(back.K, cam.K, atol=1e-9)
    assert (back.width, back.height) == (cam.width, cam.height)
    np.testing.assert_allclose(np.pad(back.dist, (0, 5))[:5], np.pad(cam.dist, (0, 5))[:5], atol=1e-12)


def test_malformed_calibration_names_file_and_field(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [1, 0, 0]}\n")
    with pytest.raises(CalibrationError, match=r"bad.yaml: field 'camera_matrix': expected 9 values, got 3"):
        load_camera(p)
    p.write_text("image_width: 640\ncamera_matrix: {rows: 3, cols: 3, data: [500, 0, 320, 0, 500, 240, 0, 0, 1]}\n")
    with pytest.raises(CalibrationError, match=r"bad.yaml: missing field 'image_height'"):
        load_camera(p)
    p.write_text(
        "image_width: -3\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [500, 0, 320, 0, 500, 240, 0, 0, 1]}\n"
    )
    with pytest.raises(CalibrationError, match=r"'image_width': expected a positive integer, got -3"):
        load_camera(p)
    p.write_text("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n")
    with pytest.raises(CalibrationError, match=r"bad.yaml: missing field 'camera_matrix'"):
        load_camera(p)
    with pytest.raises(CalibrationError, match="not found"):
        load_camera(tmp_path / "missing.yaml")
    p.write_text("[1, 2")
    with pytest.raises(CalibrationError, match="not valid YAML"):
        load_camera(p)


def test_camera_rejects_bad_values():
    with pytest.raises(ValueError, match=r"Camera.fx: expected a focal length > 0 px, got -1"):
        Camera(-1, 500, 320, 240, 640, 480)
    with pytest.raises(ValueError, match="Camera.width"):
        Camera(500, 500, 320, 240, 0, 480)
    with pytest.raises(ValueError, match="Camera.dist"):
        Camera(500, 500, 320, 240, 640, 480, (0.1, 0.2, 0.3))


def test_project_fast_path_equals_the_general_model():
    """The pinhole shortcut of Camera.project against OpenCV's projectPoints, with points behind."""
    import cv2

    rng = np.random.default_rng(4)
    P = rng.uniform(-1, 1, (50, 3)) + [0, 0, 2.0]
    P[::7, 2] = -0.5  # behind the camera
    P[3, 2] = 0.0
    for dist in ((), (0.05, -0.01, 0.001, 0.0005)):
        cam = Camera(500.0, 480.0, 320.0, 240.0, 640, 480, dist)
        uv, Z = cam.project(P)
        np.testing.assert_array_equal(Z, P[:, 2])
        front = P[:, 2] > 0
        assert np.isnan(uv[~front]).all() and np.isfinite(uv[front]).all()
        ref, _ = cv2.projectPoints(P[front], np.zeros(3), np.zeros(3), cam.K, np.array(dist) if dist else None)
        np.testing.assert_allclose(uv[front], ref.reshape(-1, 2), atol=1e-9)
    # all in front: the shortcut, the same numbers
    cam = Camera(500.0, 480.0, 320.0, 240.0, 640, 480)
    uv, _ = cam.project(P[P[:, 2] > 0])
    Q = P[P[:, 2] > 0]
    np.testing.assert_allclose(uv, np.column_stack([500 * Q[:, 0] / Q[:, 2] + 320, 480 * Q[:, 1] / Q[:, 2] + 240]))
