"""``refine_homography``: a planar texture's homography by image alignment (ECC), against the
exact warp that made the image."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vservo.vision import refine_homography


def _texture(seed: int, w: int = 300, h: int = 240) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(t, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def _homography(scale: float, seed: int) -> np.ndarray:
    """Template px -> image px: a perspective view of the texture in a 640x480 image."""
    rng = np.random.default_rng(seed)
    src = np.float32([[0, 0], [299, 0], [299, 239], [0, 239]])
    c = np.array([320.0, 240.0])
    dst = (src - [150, 120]) * scale + c + rng.uniform(-12, 12, (4, 2))
    return cv2.getPerspectiveTransform(src, dst.astype(np.float32))


def _corners(H):
    c = np.array([[[0.0, 0.0], [299.0, 0.0], [299.0, 239.0], [0.0, 239.0]]])
    return cv2.perspectiveTransform(c, H)[0]


def _perturbed(H, seed: int, px: float):
    rng = np.random.default_rng(seed)
    src = np.float32([[0, 0], [299, 0], [299, 239], [0, 239]])
    return cv2.getPerspectiveTransform(src, (_corners(H) + rng.uniform(-px, px, (4, 2))).astype(np.float32))


@pytest.mark.parametrize("scale, tol_px", [(1.4, 0.01), (0.7, 0.02)])
def test_the_alignment_recovers_the_warp(scale, tol_px):
    """From keypoint-like corners (±1.5 px) to the true ones: magnified, the texture at full
    resolution (measured 0.003-0.004 px); minified, the reduced template against an image that
    was not antialiased like it (measured 0.003-0.011 px). With the template's border in the
    alignment these were 0.18-0.22 and 0.12-0.14 px (ECC_BORDER_PX)."""
    T = _texture(0)
    for seed in range(3):
        H = _homography(scale, seed)
        image = cv2.warpPerspective(T, H, (640, 480), flags=cv2.INTER_LINEAR)
        H0 = _perturbed(H, 10 + seed, 1.5)
        assert np.abs(_corners(H0) - _corners(H)).max() > 0.5
        Hr, rho = refine_homography(T, image, H0)
        assert Hr is not None and rho > 0.95, rho
        assert np.abs(_corners(Hr) - _corners(H)).max() < tol_px


def test_an_unrelated_image_is_refused():
    """Another texture where the target should be: the correlation stays low, no homography."""
    T = _texture(0)
    H = _homography(1.2, 0)
    other = cv2.warpPerspective(_texture(5), H, (640, 480), flags=cv2.INTER_LINEAR)
    Hr, rho = refine_homography(T, other, H)
    assert Hr is None and rho < 0.9


def test_a_slide_beyond_the_keypoints_precision_is_refused():
    """An initial homography 6.6-7.7 px off: ECC finds the true warp (correlation 0.999), but
    that moved a corner more than ECC_MAX_MOVE_PX (the keypoints are within ~2 px of the truth),
    so it is not taken: the move gate refuses it, not the correlation."""
    from vservo.vision._pose import ECC_MAX_MOVE_PX

    T = _texture(0)
    H = _homography(1.4, 1)
    image = cv2.warpPerspective(T, H, (640, 480), flags=cv2.INTER_LINEAR)
    for seed in range(3):
        H0 = _perturbed(H, seed, 8.0)
        assert np.abs(_corners(H0) - _corners(H)).max() > ECC_MAX_MOVE_PX
        Hr, rho = refine_homography(T, image, H0)
        assert Hr is None and rho > 0.95, rho


def test_bad_initial_homography():
    with pytest.raises(ValueError, match="H0"):
        refine_homography(_texture(0), _texture(1), np.eye(2))
