"""Line features in their own terms: the (rho, theta) error's pixel equivalent, and the merge gap."""

from __future__ import annotations

import numpy as np
import pytest

import vservo.vision as V

CAM = V.Camera(500.0, 520.0, 319.5, 239.5, 640, 480)


def test_pixel_equivalent_hand_values():
    f, lever = V.line_px_scales(CAM)
    assert f == pytest.approx(510.0) and lever == pytest.approx(800.0 / np.sqrt(12.0))
    e = V.line_error_px([0.01, 0.0], [0.3, 0.3 + 0.002], [0.0, 0.0], [0.3, 0.3], f, lever)
    assert e == pytest.approx([5.1, 0.002 * 800.0 / np.sqrt(12.0)], abs=1e-12)
    # theta is wrapped: 2 pi - 0.001 from the reference is 0.001 away
    e2 = V.line_error_px([0.0], [np.pi - 0.0005], [0.0], [-np.pi + 0.0005], f, lever)
    assert e2[0] == pytest.approx(0.001 * lever, rel=1e-9)


def test_pixel_equivalent_is_the_rms_distance_on_a_chord():
    """Sample a chord as long as the image diagonal, centred on the reference line's foot: the
    RMS distance (in px, at the focal length) of its points to the other line matches, to first order."""
    rng = np.random.default_rng(0)
    f, lever = V.line_px_scales(CAM)
    D = np.hypot(CAM.width, CAM.height) / f  # chord length in normalized units (one focal)
    for _ in range(20):
        rho, th = rng.uniform(-0.3, 0.3), rng.uniform(-np.pi, np.pi)
        d_rho, d_th = rng.normal(0, 2e-3), rng.normal(0, 2e-3)
        n = np.array([np.cos(th), np.sin(th)])
        t = np.array([-n[1], n[0]])
        s = np.linspace(-D / 2, D / 2, 20001)
        P = rho * n + s[:, None] * t  # points of the reference line
        n2 = np.array([np.cos(th + d_th), np.sin(th + d_th)])
        dist = P @ n2 - (rho + d_rho)  # to the other line
        rms = np.sqrt(np.mean(dist**2)) * f
        e = V.line_error_px([rho + d_rho], [th + d_th], [rho], [th], f, lever)[0]
        assert e == pytest.approx(rms, rel=0.02, abs=0.01)


def test_measurement_error_uses_rho_theta_not_segments():
    ref = V.Measurement.from_lines(["a", "b"], [0.1, -0.2], [0.5, 2.0], CAM)
    moved = V.Measurement.from_lines(["a", "b"], [0.1, -0.2], [0.5, 2.0], CAM, uv_px=[[10.0, 20.0], [300.0, 100.0]])
    assert moved.error_px(ref) == 0.0  # same lines, other supports: no error
    off = V.Measurement.from_lines(["a", "b"], [0.1 + 0.002, -0.2], [0.5, 2.0], CAM)
    assert off.error_px(ref) == pytest.approx(np.sqrt(0.5) * 0.002 * 510.0)


def _edge_image(gap_px):
    """A dark-over-light horizontal edge at v = 240 with a gap of background in it."""
    img = np.full((480, 640), 200, np.uint8)
    img[:240] = 60
    a, b = 320 - gap_px // 2, 320 + gap_px // 2
    img[200:280, a:b] = 130  # a mid-grey patch: no edge there
    return img


@pytest.mark.parametrize("gap", [10, 100])
def test_merge_gap_limit(gap):
    L = V.detect_lines(_edge_image(gap), CAM, min_length_px=60)
    on_edge = np.abs(L.endpoints_px[:, :, 1].mean(axis=1) - 239.5) < 3  # not the patch's own sides
    ends = L.endpoints_px[on_edge]
    assert len(ends) == (1 if gap < V.MERGE_GAP_PX else 2), (gap, ends)
    for e in ends:  # no line spans the gap wider than the limit
        span = np.sort(e[:, 0])
        assert not (span[0] < 320 - gap / 2 - 5 and span[1] > 320 + gap / 2 + 5) or gap < V.MERGE_GAP_PX
