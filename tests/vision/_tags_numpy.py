"""The numpy implementation of the tag edge refinement that the compiled kernels replaced
(``vision/_tags.py`` before numba), kept as the reference the tests compare them with, bit for
bit: ``refine_quad_edges`` and the iterated refinement of ``detect_tags`` (``edges``), and the
pieces ``tests/vision/test__tags.py`` checks against plain loops. Unchanged but for this
docstring, the imports and :func:`refine_quad_edges` (the public function's body, here).
"""

from __future__ import annotations

import cv2
import numpy as np

from vservo.vision._image import as_gray
from vservo.vision._tags import _unit_steps


def refine_quad_edges(gray: np.ndarray, quad_px, *, cells: int = 8, n_samples: int = 24) -> np.ndarray:
    """``vservo.vision.refine_quad_edges`` as it was."""
    q = np.ascontiguousarray(np.asarray(quad_px, float).reshape(1, 4, 2))
    return _refine_pass(as_gray(gray), q, cells, n_samples)[0][0]


#: Sampling step along the edge profiles [px] (the crossing is interpolated linearly between
#: samples), as ``edge_offsets``' default. A power of 2: ``2 R / step`` is then ``(2 / step) R``
#: exactly (the number of samples below).
_PROFILE_STEP = 0.25
_SAMPLES_PER_PX = 2.0 / _PROFILE_STEP


def _refine_edges_iterated(gray: np.ndarray, quads: np.ndarray, cells: int, passes: int = 3) -> np.ndarray:
    """:func:`_refine_pass` repeated (the profiles re-centred on the refined sides) until the
    corners move < 0.05 px, at most ``passes`` times; a quad whose corners ran more than
    ``max(3, 0.8 cell)`` px from OpenCV's keeps OpenCV's. All quads of an image are processed
    together (the per-quad loop of the former implementation, same results)."""
    q0 = np.array(quads, float).reshape(-1, 4, 2)
    q, moving = _refine_pass(gray, q0, cells, _PROFILES_PER_SIDE)  # first pass: all, no gather
    idx = np.flatnonzero(moving)  # the quads still moving
    for _ in range(passes - 1):
        if not len(idx):
            break
        q1, moving = _refine_pass(gray, q[idx], cells, _PROFILES_PER_SIDE)
        q[idx] = q1
        idx = idx[moving]
    # np.linalg.norm's arithmetic (sqrt of the sum of squares) without its wrapper; mean = sum / 4
    d0 = q0 - q0[:, _NEXT]
    cell = np.add.reduce(np.sqrt(np.add.reduce(d0 * d0, axis=2)), axis=1) / 4 / cells
    d = q - q0
    ran = np.maximum.reduce(np.sqrt(np.add.reduce(d * d, axis=2)), axis=1) > np.maximum(3.0, 0.8 * cell)
    q[ran] = q0[ran]  # refinement ran away: keep OpenCV's corners
    return q


#: Profiles per side (as the former per-side implementation: its results are reproduced).
_PROFILES_PER_SIDE = 24


def _refine_pass(gray: np.ndarray, q: np.ndarray, cells: int, n_samples: int, robust: bool = True):
    """One refinement pass of M quads ``q`` (M, 4, 2) C-contiguous float, vectorised over quads,
    sides and profiles.

    Per side: ``n_samples`` profiles across it (bilinear, one ``cv2.remap`` for the image),
    the mid-level crossing of each (dark inside -> light outside), a total-least-squares line
    through the crossings (with ``robust``: one outlier-rejection pass), and the corners as
    intersections of adjacent lines. A quad keeps its input corners where a side is under
    4 px, has fewer than 5 valid profiles, or the new corners move more than
    ``max(3, 0.8 cell)`` px. Points are complex numbers ``x + iy`` (or x and y stacked) here.

    Returns the corners (M, 4, 2) and which quads moved by 0.05 px or more (M,) bool.
    """
    M = len(q)
    if M == 0:
        return q.copy(), np.zeros(0, bool)
    # Fewest numpy calls: each costs microseconds on these small arrays, more than the arithmetic
    # (mean -> sum / 4 and clip -> minimum/maximum below give the same values, faster; the
    # reductions are the ufuncs' own, without the ndarray-method wrappers).
    z = q.view(np.complex128)[..., 0]  # (M, 4) corners x + iy, a view; side k runs from corner k to k+1
    e = z.take(_NEXT, axis=1) - z
    L = np.abs(e)
    side = np.add.reduce(L, axis=1) / 4
    R = np.minimum(np.maximum(0.7 * side / cells, 1.0), 4.0)  # profile half-length per quad [px]
    fit = L >= 4  # (M, 4) sides that can be fitted (a quad is kept where all can)
    L = np.maximum(L, 1e-9)
    nrm = -1j * e / L  # (dy, -dx): a unit normal, flipped below to point outwards
    inward = (np.conj(nrm) * (z + 0.5 * e - np.add.reduce(z, axis=1, keepdims=True) / 4)).real < 0
    np.negative(nrm, out=nrm, where=inward)
    m = np.minimum(0.15, 1.5 * R[:, None] / L + 0.05)[..., None]  # (M, 4, 1) margins at the side ends
    P = z[..., None] + e[..., None] * (m + (1.0 - 2.0 * m) * _unit_steps(n_samples))
    # profiles: s = -R + step * j (as edge_offsets: np.arange(-R, R, step), ns = floor(2 R / step
    # + 1e-9) + 1 samples, the floor a truncation as R > 0); past a quad's own ns samples they
    # repeat its last one, so no crossing can appear there
    sampling = _sampling((_SAMPLES_PER_PX * R + 1e-9).astype(int), 4 * n_samples)
    sT = sampling[3] - R  # (K, M) s, transposed
    K = len(sT)
    # Sample-major layout (K, M, 4, n): the search along a profile is then a reduction over the
    # first axis, element-wise over all profiles at once (no loop over profiles in numpy). The
    # points P + s nrm, summed in complex128 and rounded once to float32: the x, y pairs of one
    # map.
    pts = (sT[:, :, None] * nrm).reshape(K, M * 4).repeat(n_samples, axis=1)
    pts += P.reshape(-1)
    mxy = pts.view(np.float64).astype(np.float32).reshape(K, M * 4 * n_samples, 2)  # (remap: < 32767 columns)
    prof = cv2.remap(gray, mxy, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)  # (K, M*4*n) uint8
    off, ok = _crossings_at(prof.reshape(K, M, 4 * n_samples), R, sampling, 15.0)
    off = off.reshape(M, 4, n_samples)
    ok = ok.reshape(M, 4, n_samples)
    cnt = np.add.reduce(ok, axis=2)  # (M, 4) valid profiles per side
    fit &= cnt >= 5
    # edge points P + off nrm (off = 0 where not ok) as x and y stacked (2, M, 4, n): one array
    # op for both coordinates below (the same products and sums as on the complex points)
    XY = np.multiply(
        off, nrm.view(np.float64).reshape(M, 4, 1, 2).transpose(3, 0, 1, 2), out=np.empty((2, M, 4, n_samples))
    )
    XY += P.view(np.float64).reshape(M, 4, n_samples, 2).transpose(3, 0, 1, 2)
    # G: the line normals (lx, ly) of the sides (k -> k+1) in rows 1, 2 and those of the sides
    # (k-1 -> k), (a1, b1), in rows 3, 4, b1 again in row 0: each product below is then one
    # array op on slices (the pairs it needs are adjacent rows)
    G = np.empty((5, M, 4))
    l = G[1:3]
    c, D = _tls_lines(XY, ok.astype(float), cnt, l)
    if robust:
        _refit_without_outliers(XY, ok, cnt, c, l, D)
    # lines n . x = n . c; corner k: side (k-1 -> k) with side (k -> k+1), by Cramer's rule
    lc = l * c
    rr = np.empty((2, M, 4))  # c1, rhs: n . c of the sides (k-1 -> k) and (k -> k+1)
    np.add(lc[0], lc[1], out=rr[1])
    rr[1].take(_PREV, axis=1, out=rr[0], mode="clip")
    l.take(_PREV, axis=2, out=G[3:5], mode="clip")
    G[0] = G[4]
    u = G[2:0:-1] * G[3::-3]  # ly a1, lx b1
    det = np.subtract(u[0], u[1], out=u[0])
    fit &= np.abs(det) >= 1e-12
    det[det == 0] = 1.0
    num = rr * G[2:4]  # c1 ly, rhs a1
    num -= rr[::-1] * G[0:2]  # - rhs b1, - c1 lx
    out = np.empty_like(q)
    outT = np.divide(num, det, out=out.transpose(2, 0, 1))  # x, y of the corners (2, M, 4)
    d = np.subtract(outT, q.transpose(2, 0, 1), out=num)
    moved = np.maximum.reduce(np.hypot(d[0], d[1]), axis=1)
    # (moved <= the finite limit is False for NaN and inf: no separate isfinite)
    good = np.logical_and.reduce(fit, axis=1) & (moved <= np.maximum(3.0, 0.8 * side / cells))
    return np.where(good[:, None, None], out, q), good & (moved >= 0.05)


def _refit_without_outliers(XY, ok, cnt, c, l, D) -> None:
    """The lines ``c``, ``l`` (2, M, 4) fitted again, in place, without the crossings farther
    than 3 robust sigmas (>= 0.05 px) from them, where that leaves at least 5 (else the first
    fit stands). ``XY`` (2, M, 4, n) points, ``ok`` (M, 4, n) the valid ones, ``cnt`` (M, 4)
    their number, ``D`` (2, M, 4, n) the points relative to ``c``, as :func:`_tls_lines` gives."""
    r = D * l[..., None]
    absr = np.abs(np.add(r[0], r[1], out=r[0]))  # |(x - cx) lx + (y - cy) ly|
    # median of |r| over the valid profiles of each side (invalid ones sorted to the end); a
    # side without any (cnt 0) has keep all False whatever its median
    n = absr.shape[2]
    srt = np.where(ok, absr, np.inf)
    srt.sort(axis=2)
    srt = srt.reshape(-1)
    at = ((cnt + _LOWER_UPPER) >> 1) + _arange(0, srt.size, n).reshape(cnt.shape)  # (2, M, 4); >> 1: // 2
    med = 0.5 * np.add.reduce(srt.take(at), axis=0)
    keep = ok & (absr <= np.maximum(3.0 * 1.4826 * med, 0.05)[..., None])
    nk = np.add.reduce(keep, axis=2)
    refit = (nk < cnt) & (nk >= 5)  # some outliers, enough left: fit again without them
    if np.logical_or.reduce(refit, axis=None):
        l2 = np.empty_like(l)
        c2, _ = _tls_lines(XY, keep.astype(float), nk, l2)
        np.copyto(c, c2, where=refit)
        np.copyto(l, l2, where=refit)


_LOWER_UPPER = np.array([-1, 0]).reshape(2, 1, 1)  # (cnt - 1) // 2, cnt // 2: the middle ones
_NEXT = np.array([1, 2, 3, 0])
_PREV = np.array([3, 0, 1, 2])


def _crossings(prof: np.ndarray, half: np.ndarray, ns: np.ndarray, min_step: float):
    """Mid-level crossing nearest 0 of each profile (dark -> light), as ``edge_offsets``.

    ``prof`` (K, M, r) uint8: sample j of the r profiles of each quad, at ``s = -half + step * j``
    [px], of which the first ``ns`` (M,) are distinct (the rest repeat the last one). The dark
    and light levels are the means of the first and last ``clip(ns // 4, 1, 3)`` samples.
    Returns (offset [px] (M, r), ok (M, r)); invalid offsets are 0.
    """
    return _crossings_at(prof, half, _sampling(ns - 1, prof.shape[2]), min_step)


def _crossings_at(prof: np.ndarray, half: np.ndarray, sampling: tuple, min_step: float):
    """:func:`_crossings` with the constants of its ``ns`` from :func:`_sampling`."""
    K, M, r = prof.shape
    pf = prof.reshape(-1)
    lohi = _end_levels(pf, sampling)
    mid = 0.5 * np.add.reduce(lohi, axis=1)
    # prof holds integers: prof > mid <=> prof > floor(mid) (0 <= mid <= 255, the floor a
    # truncation), compared in uint8
    above = prof > mid.astype(np.uint8)
    ch = np.not_equal(above[1:], above[:-1]).view(np.uint8)  # (K-1, M, r): 1 where j -> j+1 changes
    # the change nearest the profile centre: largest weight w = K - |j - centre| (float32), on a
    # tie the smaller j (as the former per-profile argmax), as the rank of j in that order: key
    # K-1 for the nearest, 1 for the farthest, 0 where there is no change; one element-wise
    # maximum. The order: a stable ascending sort of -w = |j - centre| - K (float64 a - b is
    # -(b - a) exactly and the float32 rounding is symmetric: the same ties, kept in j order).
    d = np.subtract(_arange(K - 1), (half / _PROFILE_STEP - 0.5)[:, None])
    np.abs(d, out=d)
    order = np.subtract(d, K, out=d).astype(np.float32).argsort(axis=1, kind="stable")  # (M, K-1): j by decreasing w
    at_m = _arange(M)[:, None]
    keys = np.empty((M, K - 1), np.uint8)
    keys[at_m, order] = _arange(K - 1, 0, -1, np.uint8)
    np.multiply(ch, keys.T[..., None], out=ch)
    best = np.maximum.reduce(ch, axis=0)  # (M, r) key of the chosen change
    crossed = best > 0
    # key -> j: order[m, K - 1 - key]; without a change (key 0) any j in range (clipped): its
    # offset is discarded (ok False)
    jj = order.reshape(-1).take(((K - 1) - best) + _arange(0, M * (K - 1), K - 1)[:, None], mode="clip")
    flat = jj * (M * r) + _arange(M * r).reshape(M, r)
    p01 = pf.take(flat + _arange(0, 2 * M * r, M * r)[:, None, None]) - mid  # samples j and j+1, minus mid
    p0 = p01[0]
    den = p0 - p01[1]  # non-zero where the profile crosses mid between j and j+1
    hcol = half[:, None]
    off = _PROFILE_STEP * (jj + p0 / np.where(crossed, den, 1.0)) - hcol
    ok = ((lohi[:, 1] - lohi[:, 0]) > min_step) & crossed & (np.abs(off) < hcol)
    off[~ok] = 0.0
    return off, ok


def _end_levels(pf: np.ndarray, sampling: tuple) -> np.ndarray:
    """The dark and light levels (M, 2, r) of the flat (K, M, r) profiles ``pf``: the sums over
    their 3 first and 3 last samples of sample * weight (1/k or 0), in that order, each product
    rounded (what ``einsum("mjr,mj->mr")`` computes, as the former implementation did:
    tests/vision/test__tags.py checks every pair of grey levels); a reduction over an outer
    axis adds in order."""
    _, ends_at, w_ends, _ = sampling
    return np.add.reduce(pf.take(ends_at) * w_ends, axis=2)


_ARANGES: dict[tuple, np.ndarray] = {}
_SAMPLING: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}


def _arange(*args) -> np.ndarray:
    """``np.arange(*args)``, computed once per arguments (read-only)."""
    a = _ARANGES.get(args)
    if a is None:
        a = np.arange(*args)
        a.flags.writeable = False
        if len(_ARANGES) > 1024:  # bounded: shapes vary with the number of tags
            _ARANGES.clear()
        a = _ARANGES.setdefault(args, a)
    return a


def _sampling(t: np.ndarray, r: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What depends only on the profiles' numbers of distinct samples ``ns = t + 1`` (M,) and
    the number of profiles per quad ``r``, cached (the same quads give the same ``ns`` pass
    after pass), read-only:

    - ``ns`` (M,);
    - the indices (M, 2, 3, r) in the flat (K, M, r) profiles of their first 3 and last 3
      samples (the last ``k = clip(ns // 4, 1, 3)``; entries past k clipped to stay in the
      profile: they carry weight 0);
    - the weights (M, 2, 3, 1) of those samples, 1/k or 0;
    - the sample positions relative to ``-half``, transposed (K, M): ``step * min(j, ns - 1)``
      for ``j < K = max(ns)`` (past its ``ns`` a profile repeats its last sample).
    """
    key = (t.tobytes(), r)
    got = _SAMPLING.get(key)
    if got is None:
        ns = t + 1
        M = len(ns)
        k = np.minimum(np.maximum(ns // 4, 1), 3)
        rows = np.empty((M, 6), int)
        rows[:, :3] = _AR3
        rows[:, 3:] = np.minimum(np.maximum(ns[:, None] - k[:, None] + _AR3, 0), (ns - 1)[:, None])
        ends_at = (rows * (M * r) + np.arange(M)[:, None] * r)[..., None] + np.arange(r)
        w_ends = np.tile((k[:, None] > _AR3) / k[:, None], 2)[..., None]  # (M, 6, 1) 1/k or 0
        stepsT = np.ascontiguousarray((_PROFILE_STEP * np.minimum(np.arange(int(ns.max())), (ns - 1)[:, None])).T)
        got = (ns, ends_at.reshape(M, 2, 3, r), w_ends.reshape(M, 2, 3, 1), stepsT)
        for a in got:
            a.flags.writeable = False
        if len(_SAMPLING) > 256:
            _SAMPLING.clear()
        got = _SAMPLING.setdefault(key, got)
    return got


_AR3 = np.arange(3)


def _tls_lines(XY: np.ndarray, w: np.ndarray, count: np.ndarray, l_out: np.ndarray):
    """Weighted total-least-squares lines through points ``XY`` (2, ..., n) (x and y stacked),
    weights ``w`` (..., n) of 0 and 1, ``count`` (...) their sums: returns the centres ``c``
    (2, ...) and the points relative to them ``D`` (2, ..., n), and writes the unit normals into
    ``l_out`` (2, ...). The normal is the minor axis of the 2x2 scatter matrix, in closed form
    (the major axis has angle ``atan2(2 Sxy, Sxx - Syy) / 2``)."""
    ws = np.maximum(count, 1e-300)  # the sum of the weights (whole numbers: exact either way)
    c = np.add.reduce(w * XY, axis=-1) / ws
    D = XY - c[..., None]
    wD = w * D
    S = np.empty((3, *w.shape))  # w dx dx, w dy dy, w dx dy
    np.multiply(wD, D, out=S[:2])
    np.multiply(wD[0], D[1], out=S[2])
    sxx, syy, sxy = np.add.reduce(S, axis=-1)
    th = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    np.negative(np.sin(th), out=l_out[0])
    np.cos(th, out=l_out[1])
    return c, D
