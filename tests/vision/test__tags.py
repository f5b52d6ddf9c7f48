"""The tag refinement's profile search (``_crossings`` of the numpy implementation, the reference
of the compiled one: tests/vision/_tags_numpy.py) against a plain reference.

``_crossings`` finds, per profile, the change across the mid level nearest the profile centre
with one element-wise maximum of integer keys over a sample-major array; the reference below
is the textbook form (per quad, per profile: the weights ``K - |j - centre|`` in float32, the
first ``argmax``). Same offsets and flags, bit for bit, including ties (a centre halfway between
two changes) and samples exactly at the mid level. The dark and light levels are sums of three
weighted samples; ``_end_levels`` looks the products up in a table and adds them in order, which
must reproduce the ``einsum`` the former implementation (and the reference here) used, for every
pair of grey levels.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.vision._tags_numpy import _PROFILE_STEP, _crossings, _end_levels, _sampling


def _reference(prof_kmr, half, ns, min_step):
    """Per profile: mid level from the end samples, the change nearest the centre, its crossing."""
    K, M, r = prof_kmr.shape
    off = np.zeros((M, r))
    ok = np.zeros((M, r), bool)
    # the end levels as the former implementation summed them (an einsum over all profiles at
    # once: the same shapes give the same roundings); what is checked is the search that follows
    lo_all, hi_all = _einsum_levels(prof_kmr, ns)
    for m in range(M):
        centre = half[m] / _PROFILE_STEP - 0.5
        wgt = np.array([np.float32(K - abs(j - centre)) for j in range(K - 1)])
        for i in range(r):
            p = prof_kmr[:, m, i]
            lo, hi = lo_all[m, i], hi_all[m, i]
            mid = 0.5 * (lo + hi)
            above = p > mid
            score = (above[1:] != above[:-1]) * wgt
            j = int(np.argmax(score))
            crossed = score[j] > 0
            p0 = p[j] - mid
            den = p0 - (p[j + 1] - mid)
            o = -half[m] + _PROFILE_STEP * (j + p0 / (den if crossed else 1.0))
            good = (hi - lo) > min_step and crossed and abs(o) < half[m]
            off[m, i], ok[m, i] = (o if good else 0.0), good
    return off, ok


def _einsum_levels(prof_kmr, ns):
    """Dark and light levels (M, r) each: the means of the first and last ``clip(ns // 4, 1, 3)``
    samples as the former implementation computed them (einsum with weights 1/k or 0)."""
    M = prof_kmr.shape[1]
    k = np.array([min(max(n // 4, 1), 3) for n in ns])
    w3 = np.array([[1.0 / kk if t < kk else 0.0 for t in range(3)] for kk in k])
    tail = np.array([[min(max(n - kk + t, 0), n - 1) for t in range(3)] for n, kk in zip(ns, k)])
    lo = np.einsum("mjr,mj->mr", np.ascontiguousarray(prof_kmr[:3].transpose(1, 0, 2)), w3)
    hi = np.einsum("mjr,mj->mr", prof_kmr[tail, np.arange(M)[:, None]], w3)
    return lo, hi


def _profiles(rng, half, ns, r):
    """Step edges (dark -> light) at random offsets, blurred, noisy, some flat, as uint8 (K, M, r)."""
    K = int(ns.max())
    M = len(ns)
    out = np.zeros((K, M, r), np.uint8)
    for m in range(M):
        s = -half[m] + _PROFILE_STEP * np.minimum(np.arange(K), ns[m] - 1)
        for i in range(r):
            edge = rng.uniform(-0.8, 0.8) * half[m]
            dark, light = rng.integers(10, 80), rng.integers(120, 250)
            v = dark + (light - dark) / (1 + np.exp(-(s - edge) / rng.uniform(0.2, 0.8)))
            v += rng.normal(0, rng.choice([0.0, 2.0, 8.0]), K)
            if rng.random() < 0.1:
                v[:] = dark  # flat: no crossing
            out[:, m, i] = np.clip(np.round(v), 0, 255)
    return out


@pytest.mark.parametrize("seed", range(4))
def test_crossings_equal_the_plain_search(seed):
    rng = np.random.default_rng(seed)
    half = np.array([4.0, 1.0, 2.5, 1.3, 3.75, 1.9])  # 4.0 and 2.5: a half-integer centre (ties)
    ns = np.floor(2.0 * half / _PROFILE_STEP + 1e-9).astype(int) + 1
    prof = _profiles(rng, half, ns, 96)
    off, ok = _crossings(prof, half, ns, 15.0)
    ref_off, ref_ok = _reference(prof, half, ns, 15.0)
    assert ok.any() and not ok.all()
    np.testing.assert_array_equal(ok, ref_ok)
    np.testing.assert_array_equal(off, ref_off)


def test_crossings_tie_goes_to_the_earlier_change():
    """Two changes at the same distance from the centre: the first one, as argmax would pick."""
    half = np.array([4.0])  # centre 15.5: changes at j = 15 and j = 16 weigh the same
    ns = np.array([33])
    p = np.full(33, 20, np.uint8)
    p[16:] = 200  # rise between samples 15 and 16 ...
    p[17] = 20  # ... a dip back at 17 (change at 16), then up again (change at 17)
    prof = p[:, None, None]
    off, ok = _crossings(prof, half, ns, 15.0)
    ref_off, ref_ok = _reference(prof, half, ns, 15.0)
    assert ok[0, 0] and ref_ok[0, 0]
    assert off[0, 0] == ref_off[0, 0]
    assert -half[0] + _PROFILE_STEP * 15 <= off[0, 0] <= -half[0] + _PROFILE_STEP * 16  # the change at j = 15


@pytest.mark.parametrize("ns", [(5, 9), (13, 33)])  # k = 1 and 2, 3 and 3
def test_end_levels_equal_the_einsum_means(ns):
    """Every pair of grey levels in the first two and in the last two samples (the third random)."""
    ns = np.array(ns)
    K, M, r = int(ns.max()), len(ns), 256 * 256
    prof = np.random.default_rng(7).integers(0, 256, (K, M, r), dtype=np.uint8)
    a, b = np.divmod(np.arange(r), 256)
    for m, n in enumerate(ns):
        prof[0, m], prof[1, m] = a, b
        prof[n - 1, m], prof[n - 2, m] = a, b
    lohi = _end_levels(prof.reshape(-1), _sampling(ns - 1, r))
    lo, hi = _einsum_levels(prof, ns)
    k3 = np.minimum(np.maximum(ns // 4, 1), 3) == 3
    f = prof[:3, k3].astype(float)
    # the order of the sum matters (so this test can fail): another one differs somewhere
    assert not k3.any() or (f[0] / 3 + (f[1] / 3 + f[2] / 3) != lo[k3]).any()
    np.testing.assert_array_equal(lohi[:, 0], lo)
    np.testing.assert_array_equal(lohi[:, 1], hi)
