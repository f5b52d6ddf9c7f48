"""register_lines: the O(K^2) search finds the scale + shift of a line pattern, and equals the
exhaustive O(K^3) search (written here as the reference) when K is small."""

from __future__ import annotations

import math
from itertools import combinations, product
from types import SimpleNamespace

import numpy as np
import pytest

import vservo.vision as V

CAM = V.Camera(500.0, 500.0, 319.5, 239.5, 640, 480)


def _exhaustive(ref, lines, f_px, max_angle_deg=8.0, tol_px=4.0):
    """The former search: every triple of the K reference lines (kept as the test's reference)."""
    ok = np.flatnonzero(ref.valid)
    rr, rt = ref.values[ok, 0], ref.values[ok, 1]
    dr, dt = np.asarray(lines.rho, float), np.asarray(lines.theta, float)
    dang = np.abs((dt[None, :] - rt[:, None] + np.pi) % (2 * np.pi) - np.pi)
    compat = dang < math.radians(max_angle_deg)
    cand = [np.flatnonzero(compat[j])[:5] for j in range(len(ok))]
    rows = np.column_stack([rr, np.cos(rt), np.sin(rt)])
    triples = []
    for tri in combinations(range(len(ok)), 3):
        if any(len(cand[j]) == 0 for j in tri):
            continue
        sv = np.linalg.svd(rows[list(tri)], compute_uv=False)
        if sv[-1] > 1e-3 * sv[0]:
            triples.append((sv[-1] / sv[0], tri))
    triples = [tri for _, tri in sorted(triples, reverse=True)[:40]]
    A, b = [], []
    for tri in triples:
        for dets in product(*(cand[j] for j in tri)):
            A.append(rows[list(tri)])
            b.append(dr[list(dets)])
    x = np.linalg.solve(np.array(A), np.array(b)[..., None])[..., 0]
    x = x[(x[:, 0] > 0.3) & (x[:, 0] < 3.0)]
    pred = x @ rows.T
    d = np.where(compat[None], np.abs(pred[:, :, None] - dr[None, None, :]) * f_px, np.inf).min(axis=2)
    hits = (d < tol_px).sum(axis=1)
    resid = np.where(d < tol_px, d, 0.0).sum(axis=1)
    best = int(np.lexsort((resid, -hits))[0])
    return pred[best] if hits[best] >= 3 else None


def _pattern(K, seed, s=1.15, t=(0.03, -0.02), n_distract=10, noise_px=0.3):
    rng = np.random.default_rng(seed)
    rho = rng.uniform(-0.5, 0.5, K)
    th = rng.uniform(-np.pi, np.pi, K)
    ref = V.Measurement.from_lines([f"line{k}" for k in range(K)], rho, th, CAM)
    true = s * rho + t[0] * np.cos(th) + t[1] * np.sin(th)
    det_rho = np.concatenate([true + rng.normal(0, noise_px / 500.0, K), rng.uniform(-0.6, 0.6, n_distract)])
    det_th = np.concatenate([th + rng.normal(0, 0.002, K), rng.uniform(-np.pi, np.pi, n_distract)])
    perm = rng.permutation(len(det_rho))
    return ref, SimpleNamespace(rho=det_rho[perm], theta=det_th[perm]), true, perm


class _Lines:
    def __init__(self, rho, theta):
        self.rho, self.theta = rho, theta

    def __len__(self):
        return len(self.rho)


@pytest.mark.parametrize("K", [8, 32, 64])
def test_finds_the_scale_and_shift(K):
    ref, det, true, _ = _pattern(K, seed=K)
    pred = V.register_lines(ref, _Lines(det.rho, det.theta), 500.0)
    assert pred is not None
    err_px = np.abs(pred.values[:, 0] - true) * 500.0
    assert np.median(err_px) < 0.5 and (err_px < 4.0).mean() > 0.9


@pytest.mark.parametrize("seed", range(6))
def test_equals_the_exhaustive_search_up_to_the_anchor_count(seed):
    K = V.LINE_ANCHORS if seed % 2 else 9
    ref, det, _, _ = _pattern(K, seed=100 + seed, n_distract=20)
    lines = _Lines(det.rho, det.theta)
    ours = V.register_lines(ref, lines, 500.0)
    theirs = _exhaustive(ref, lines, 500.0)
    assert (ours is None) == (theirs is None)
    if ours is not None:
        assert np.allclose(ours.values[:, 0], theirs, rtol=0, atol=1e-12)  # the same hypothesis (to rounding)
