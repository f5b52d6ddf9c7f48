"""``KeypointMatcher.prefetch``: detection started ahead in a worker thread gives the matches that
``match`` finds alone, and is used only for the very array it was started on."""

from __future__ import annotations

import cv2
import numpy as np

from vservo.vision import KeypointMatcher


def _texture(seed: int, shape=(240, 320)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur((rng.random(shape) * 255).astype(np.uint8), (0, 0), 1.5)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)


def _warped(img: np.ndarray, angle_deg: float, shift_px: float) -> np.ndarray:
    h, w = img.shape
    A = cv2.getRotationMatrix2D((w / 2, h / 2), angle_deg, 1.0)
    A[:, 2] += shift_px
    return cv2.warpAffine(img, A, (w, h), borderMode=cv2.BORDER_REFLECT)


def _same(a, b) -> None:
    assert a.accepted == b.accepted and a.reason == b.reason
    assert a.n_candidates == b.n_candidates and a.n_inliers == b.n_inliers
    np.testing.assert_array_equal(a.ref_index, b.ref_index)
    np.testing.assert_array_equal(a.uv_px, b.uv_px)
    np.testing.assert_array_equal(a.distance, b.distance)


def test_prefetched_match_equals_the_direct_match():
    ref = _texture(0)
    frames = [_warped(ref, a, s) for a, s in ((2.0, 3.0), (-4.0, -5.0), (6.0, 1.5))]
    ahead, direct = KeypointMatcher(ref), KeypointMatcher(ref)
    ahead.prefetch(frames[0])
    for k, img in enumerate(frames):
        if k + 1 < len(frames):
            ahead.prefetch(frames[k + 1])  # one frame ahead, as the replay does
        cv2.setRNGSeed(0)
        got = ahead.match(img)
        cv2.setRNGSeed(0)
        want = direct.match(img)
        assert want.accepted and len(want) >= 15
        _same(got, want)


def test_a_prefetch_is_not_used_for_another_array():
    ref = _texture(1)
    a, b = _warped(ref, 3.0, 2.0), _warped(ref, -7.0, 6.0)
    m, direct = KeypointMatcher(ref), KeypointMatcher(ref)
    m.prefetch(a)
    cv2.setRNGSeed(0)
    got = m.match(b)  # not the prefetched array: b's own keypoints
    cv2.setRNGSeed(0)
    want = direct.match(b)
    _same(got, want)
    cv2.setRNGSeed(0)
    want_a = direct.match(a)
    assert not np.array_equal(want.uv_px, want_a.uv_px)  # the two frames differ: the check can fail
