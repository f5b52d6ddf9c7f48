"""Registration, pose from points (the one ambiguity rule) and localization without permutations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vservo.vision import (
    AMBIGUITY_RATIO,
    Camera,
    localize_points,
    make_T,
    pose_from_points,
    register_points,
    rot_x,
    rot_y,
    solve_pnp,
    tag_object_points,
)

CAM = Camera(600.0, 600.0, 319.5, 239.5, 640, 480)


def _pattern(K, seed=0):
    rng = np.random.default_rng(seed)
    cols = 3 if K == 6 else 4
    g = np.array([(i % cols, i // cols) for i in range(K)], float) * 0.08 + rng.uniform(-0.01, 0.01, (K, 2))
    return np.column_stack([g - g.mean(axis=0), np.zeros(K)])


def _view(d, yaw_deg, pitch_deg):
    R = rot_y(math.radians(yaw_deg)) @ rot_x(math.radians(pitch_deg) + math.pi)
    return make_T(R, [0.03, -0.02, d])


@pytest.mark.parametrize("K", [6, 12])
@pytest.mark.parametrize("yaw", [-30.0, 0.0, 25.0])
def test_localize_points_without_prior_finds_the_assignment(K, yaw):
    P = _pattern(K)
    cTt = _view(1.4, yaw, 8.0)
    uv, _ = CAM.project(P @ cTt[:3, :3].T + cTt[:3, 3])
    rng = np.random.default_rng(3)
    perm = rng.permutation(K)
    det = uv[perm] + rng.normal(0, 0.05, (K, 2))
    sol, assign = localize_points(P, det, CAM)
    assert sol is not None
    np.testing.assert_array_equal(assign, np.argsort(perm))
    assert np.linalg.norm(sol.cTt[:3, 3] - cTt[:3, 3]) < 0.01
    # the same blobs under another pattern (rows swapped) do not localize as a good pose
    wrong = P.copy()
    wrong[[0, K - 1], 0] = wrong[[K - 1, 0], 0] * 1.7
    bad, _ = localize_points(wrong, det, CAM, max_reproj_px=0.5)
    assert bad is None or bad.reproj_px > 0.5


def test_localize_points_with_prior_and_clutter():
    P = _pattern(6)
    cTt = _view(1.2, 20.0, 5.0)
    uv, _ = CAM.project(P @ cTt[:3, :3].T + cTt[:3, 3])
    rng = np.random.default_rng(4)
    det = np.vstack([uv, rng.uniform([40, 40], [600, 440], (6, 2))])
    prior = make_T(cTt[:3, :3], cTt[:3, 3] + [0.02, 0.0, 0.03])
    sol, assign = localize_points(P, det, CAM, prior)
    assert sol is not None
    np.testing.assert_array_equal(assign, np.arange(6))


def test_register_points_similarity():
    ref = np.array([[100.0, 100.0], [200.0, 100.0], [160.0, 220.0], [90.0, 180.0]])
    c, s = math.cos(0.2), math.sin(0.2)
    det = 1.3 * ref @ np.array([[c, -s], [s, c]]).T + [30.0, -12.0]
    pred = register_points(ref, det[::-1], gate_px=3.0)
    np.testing.assert_allclose(pred, det, atol=1e-6)


def test_pose_from_points_ambiguity_rule_uses_the_prior():
    """A small, far, nearly fronto-parallel tag: IPPE's two solutions fit equally well; the prior decides."""
    P = tag_object_points(0.05)
    cTt = make_T(rot_y(math.radians(12.0)) @ rot_x(math.pi), [0.05, 0.0, 2.5])
    uv, _ = CAM.project(P @ cTt[:3, :3].T + cTt[:3, 3])
    uv = uv + np.random.default_rng(0).normal(0, 0.1, uv.shape)
    res = solve_pnp(P, uv, CAM, "ippe")
    assert len(res.solutions) == 2
    s0, s1 = res.solutions
    assert s1.reproj_px <= AMBIGUITY_RATIO * max(s0.reproj_px, 0.05)  # ambiguous by the rule
    for sol in (s0, s1):  # whichever one the prior is near is the one returned
        got = pose_from_points(P, uv, CAM, prior_cTt=sol.cTt)
        np.testing.assert_allclose(got.cTt, sol.cTt, atol=1e-12)
    assert pose_from_points(P, uv, CAM).reproj_px == s0.reproj_px  # no prior: the best fit


def _register_points_loop(ref_uv, det_uv, gate_px, max_rotation=math.pi / 4):
    """An independent reference: the pair-by-pair loop (the algorithm as first written)."""
    K, N = len(ref_uv), len(det_uv)
    a1 = int(np.argmax(np.linalg.norm(ref_uv - ref_uv[0], axis=1)))
    dr = complex(*(ref_uv[a1] - ref_uv[0]))
    refc = ref_uv[:, 0] + 1j * ref_uv[:, 1]
    detc = det_uv[:, 0] + 1j * det_uv[:, 1]
    best, best_n, best_err = None, 0, np.inf
    for i in range(N):
        for j in range(N):
            if i == j:
                continue
            z = (detc[j] - detc[i]) / dr
            if not 0.25 < abs(z) < 4.0 or abs(np.angle(z)) > max_rotation:
                continue
            proj = detc[i] + z * (refc - complex(*ref_uv[0]))
            d = np.abs(proj[:, None] - detc[None, :]).min(axis=1)
            inl = d < gate_px * max(1.0, abs(z))
            n, err = int(inl.sum()), float(d[inl].sum())
            if n > best_n or (n == best_n and err < best_err):
                best, best_n, best_err = proj, n, err
    if best is None or best_n < min(K, 3):
        return None
    pred = np.column_stack([best.real, best.imag])
    d = np.linalg.norm(pred[:, None, :] - det_uv[None, :, :], axis=2)
    nn = d.argmin(axis=1)
    inl = d[np.arange(K), nn] < gate_px * 2
    if inl.sum() >= 3:
        A = np.column_stack([ref_uv[inl], np.ones(inl.sum())])
        M, *_ = np.linalg.lstsq(A, det_uv[nn[inl]], rcond=None)
        pred = np.column_stack([ref_uv, np.ones(K)]) @ M
    return pred


@pytest.mark.parametrize("seed", range(8))
def test_register_points_matches_the_pairwise_loop(seed):
    rng = np.random.default_rng(seed)
    K = int(rng.integers(3, 9))
    ref = rng.uniform(100, 500, (K, 2))
    ang = 0.3 * rng.standard_normal()
    c, s = math.cos(ang), math.sin(ang)
    det = (rng.uniform(0.6, 1.5) * ref @ np.array([[c, -s], [s, c]]).T + rng.uniform(-50, 50, 2))[rng.permutation(K)]
    det = np.vstack([det[: K - int(rng.integers(0, 2))], rng.uniform(0, 640, (int(rng.integers(0, 6)), 2))])
    det = det + rng.normal(0, 0.3, det.shape)
    a, b = register_points(ref, det, 6.0), _register_points_loop(ref, det, 6.0)
    assert (a is None) == (b is None)
    if a is not None:
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
