"""Synthetic test images drawn exactly: supersampled shapes averaged down (area sampling)."""

from __future__ import annotations

import cv2
import numpy as np

from vservo.vision import Camera

CAM = Camera(500.0, 505.0, 319.5, 239.5, 640, 480)
S = 8  # supersampling factor


def _hi(uv, S=S):
    """Low-res pixel coords (centres at integers) -> high-res fixed-point (4 shift bits)."""
    return np.round(((np.asarray(uv, float) + 0.5) * S - 0.5) * 16).astype(np.int32)


def canvas(bg=210, shape=(480, 640)):
    return np.full((shape[0] * S, shape[1] * S), bg, np.uint8)


def down(big):
    h, w = big.shape[:2]
    return cv2.resize(big, (w // S, h // S), interpolation=cv2.INTER_AREA)


def ellipses(centres, axes, angle_deg=30.0, fg=30, bg=210, shape=(480, 640)):
    big = canvas(bg, shape)
    for c in centres:
        cc = _hi(c)
        cv2.ellipse(
            big,
            (int(cc[0]), int(cc[1])),
            (int(axes[0] * S * 16), int(axes[1] * S * 16)),
            angle_deg,
            0,
            360,
            fg,
            -1,
            cv2.LINE_8,
            4,
        )
    return down(big)


def polygons(polys, fg=30, bg=210, shape=(480, 640)):
    big = canvas(bg, shape)
    for P in polys:
        cv2.fillPoly(big, [_hi(P).reshape(-1, 1, 2)], fg, cv2.LINE_8, 4)
    return down(big)


def tag_image(dst_px, marker_id=7, family=cv2.aruco.DICT_APRILTAG_36h11, shape=(480, 640)):
    """A 36h11 marker (white quiet zone) warped so that its outer corners land on ``dst_px`` (4, 2)."""
    d = cv2.aruco.getPredefinedDictionary(family)
    m = cv2.aruco.generateImageMarker(d, marker_id, 80)
    mk = np.pad(m, 40, constant_values=255)
    sq = np.array([[40, 40], [120, 40], [120, 120], [40, 120]], np.float32)  # edge coordinates
    Hc = cv2.getPerspectiveTransform(sq, (np.asarray(dst_px, float) + 0.5).astype(np.float32))
    T = lambda a: np.array([[1, 0, a], [0, 1, a], [0, 0, 1.0]])  # noqa: E731
    Hw = T(-0.5) @ np.diag([S, S, 1.0]) @ Hc @ T(0.5)
    big = cv2.warpPerspective(mk, Hw, (shape[1] * S, shape[0] * S), flags=cv2.INTER_NEAREST, borderValue=255)
    return down(big)


def degrade(img, rng, sigma_noise=2.0, blur=0.8, gain=0.8, offset=20.0):
    out = img.astype(float) * gain + offset
    if blur:
        out = cv2.GaussianBlur(out, (0, 0), blur)
    out = out + rng.normal(0.0, sigma_noise, out.shape)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def texture(rng, shape=(480, 640)):
    """Blurred random blobs: a keypoint-rich, KLT-trackable texture."""
    small = rng.uniform(0, 255, (shape[0] // 8, shape[1] // 8)).astype(np.float32)
    img = cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(rng.uniform(0, 255, shape).astype(np.float32), (0, 0), 1.5)
    return np.clip(0.6 * img + 0.8 * (fine - fine.mean()) + 20, 0, 255).astype(np.uint8)
