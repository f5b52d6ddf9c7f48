r"""The compiled kernels of the tag edge refinement (:mod:`._tags`), with numba.

Imported on the first refinement, not with :mod:`._tags`: this module takes ~0.15 s to import
(numba's import) and its kernels ~0.15 s more to load on their first call (numba's typing
tables; +0.2 s where scipy is not imported yet: numba looks for its BLAS), which ``vservo
--help`` and the commands without tags must not pay. Compiling them takes ~11 s, once: they are
cached on disk (``cache=True``: in ``__pycache__`` beside this file, or numba's user cache
folder where this one is read-only, or not at all where neither is writable; numba recompiles
when this file or the CPU changes).

A pass of :func:`._tags._refine_pass` is, for the M quads it refines,

1. :func:`profile_map`: the sides, their profile lengths, normals and sample points, and the
   float32 map of all samples for ``cv2.remap`` (bilinear in OpenCV's fixed point: not redone
   here);
2. ``cv2.remap``;
3. :func:`edge_points`: the mid-level crossing of each profile, the edge points, and the total
   least-squares sums of each side;
4. ``np.arctan2`` of those sums: numpy's own (on AVX-512 its SIMD arctangent, which differs from
   the C library's by an ulp in ~2 % of the cases, so it is not called from a kernel);
5. :func:`drop_outliers`: the line normals, the crossings farther than 3 robust sigmas from
   their line and the sums without them; ``np.arctan2`` again where a side lost some;
6. :func:`intersect`: the corners, written into the quads that moved plausibly.

They reproduce the numpy implementation they replace bit for bit (tests/vision/_tags_numpy.py
keeps it as the reference): the same operations in the same order, so every sum is numpy's
(pairwise along a contiguous last axis from an identity of 0, see :func:`_pairwise`; in order
over an outer axis) and the complex arithmetic is numpy's loops' (Smith's division by a real;
complex ``abs`` and multiply with the product-sum fused, as numpy's SIMD loops do on CPUs with
FMA: :data:`NUMPY_FUSES` tells). No ``fastmath``: it would reorder the arithmetic.
"""

from __future__ import annotations

import logging
import math
import os

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

#: Sampling step along the edge profiles [px] (the crossing is interpolated linearly between
#: samples), as ``edge_offsets``' default. A power of 2: ``2 R / step`` is then ``(2 / step) R``
#: exactly (the number of samples).
_STEP = 0.25
_SAMPLES_PER_PX = 2.0 / _STEP


def _njit(fn):
    """``numba.njit(cache=True)``, or without the disk cache where numba finds no writable place
    for it (a read-only install and a read-only home): compiled on each start instead (said
    once)."""
    if _DISK_CACHE:
        try:
            return numba.njit(cache=True)(fn)
        except RuntimeError as err:  # numba: "cannot cache function ...: no locator available"
            _DISK_CACHE.clear()
            logging.getLogger("vservo").warning("tag refinement kernels not cached, compiled at each start: %s", err)
    return numba.njit(fn)


_DISK_CACHE = [True]  # emptied when numba cannot cache


@intrinsic
def _fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (LLVM's fma: the instruction, or the C library's fma)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        f64 = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [f64], ir.FunctionType(f64, [f64, f64, f64]))
        return builder.call(fn, args)

    return sig, codegen


def _numpy_fuses() -> tuple[bool, bool]:
    """Whether numpy's complex ``abs`` and complex multiply round ``a * b + c`` once: true for
    its SIMD loops on CPUs with FMA (AVX2, AVX-512), false on the SSE baseline. Probed on values
    whose results differ: ``|5 + 2i|`` is 5.385164807134504 fused, ...505 not; the real part of
    ``(1 + 2^-30 + i)^2`` keeps its 2^-60 only fused."""
    a = 1.0 + 2.0**-30
    cabs = float(np.abs(np.array([5.0 + 2.0j]))[0]) == 5.385164807134504
    cmul = float((np.array([complex(a, 1.0)]) * np.array([complex(a, 1.0)]))[0].real) != 2.0**-29
    return cabs, cmul


#: (complex abs fused, complex multiply fused) in numpy on this machine: passed to the kernels
#: (not read by them as globals, which numba would freeze into the disk cache).
NUMPY_FUSES = _numpy_fuses()


@_njit
def _pairwise_block(a, lo, n):
    """numpy's pairwise sum of ``a[lo:lo + n]`` for ``n <= 128`` (one block): in order below 8
    terms; else 8 interleaved partial sums combined as a tree, then the rest in order."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@_njit
def _pairwise(a, lo, n):
    """numpy's pairwise sum of ``a[lo:lo + n]`` (its float64 add reduction along a contiguous
    axis, without the identity it starts from): blocks of up to 128 as
    :func:`_pairwise_block`, longer ones halved (at a multiple of 8) and the halves' sums
    added. The halving is numpy's recursion, unrolled on a stack here (numba's disk cache
    crashes on recursive functions)."""
    if n <= 128:
        return _pairwise_block(a, lo, n)
    # post-order walk of the halving tree: (start, length, halves pushed) and the sums so far
    nodes = np.empty((192, 3), np.int64)
    sums = np.empty(96)
    top, ns = 0, 0
    nodes[0, 0], nodes[0, 1], nodes[0, 2] = lo, n, 0
    while top >= 0:
        start, length, split = nodes[top, 0], nodes[top, 1], nodes[top, 2]
        if length <= 128:
            sums[ns] = _pairwise_block(a, start, length)
            ns += 1
            top -= 1
        elif split:
            sums[ns - 2] = sums[ns - 2] + sums[ns - 1]  # first half + second half
            ns -= 1
            top -= 1
        else:
            h = length // 2
            h -= h % 8
            nodes[top, 2] = 1
            nodes[top + 1, 0], nodes[top + 1, 1], nodes[top + 1, 2] = start + h, length - h, 0
            nodes[top + 2, 0], nodes[top + 2, 1], nodes[top + 2, 2] = start, h, 0
            top += 2
    return sums[0]


@_njit
def _maximum(a, b):
    """``np.maximum(a, b)``: NaN if either is."""
    return a if a != a or a >= b else b


@_njit
def _cabs(x, y, fused):
    """numpy's ``abs`` of ``x + iy`` (its SIMD loop): ``larger * sqrt(1 + (smaller / larger)^2)``."""
    ax, ay = abs(x), abs(y)
    if ax == np.inf or ay == np.inf:
        return np.inf
    if ax != ax or ay != ay:
        return np.nan
    larger, smaller = max(ax, ay), min(ax, ay)
    ratio = smaller / larger if larger != 0.0 else 0.0
    if fused:
        return math.sqrt(_fma(ratio, ratio, 1.0)) * larger
    return math.sqrt(ratio * ratio + 1.0) * larger


@_njit
def _tls_sums(x, y, w, count, buf):
    """The weighted total-least-squares line through ``x, y`` (n,), weights ``w`` (n,) of 0 and 1
    summing to ``count``: the centre ``(cx, cy)`` and the arctangent's arguments ``2 Sxy,
    Sxx - Syy`` of the scatter matrix (the line's angle is half that arctangent). ``buf`` (n,)
    is scratch."""
    n = len(x)
    ws = max(float(count), 1e-300)
    for i in range(n):
        buf[i] = w[i] * x[i]
    cx = (0.0 + _pairwise(buf, 0, n)) / ws
    for i in range(n):
        buf[i] = w[i] * y[i]
    cy = (0.0 + _pairwise(buf, 0, n)) / ws
    for i in range(n):
        buf[i] = (w[i] * (x[i] - cx)) * (x[i] - cx)
    sxx = 0.0 + _pairwise(buf, 0, n)
    for i in range(n):
        buf[i] = (w[i] * (y[i] - cy)) * (y[i] - cy)
    syy = 0.0 + _pairwise(buf, 0, n)
    for i in range(n):
        buf[i] = (w[i] * (x[i] - cx)) * (y[i] - cy)
    sxy = 0.0 + _pairwise(buf, 0, n)
    return cx, cy, 2.0 * sxy, sxx - syy


@_njit
def profile_map(q, idx, cells, steps, fused_abs, fused_mul):
    """The profiles of the quads ``q[idx]`` ((N, 4, 2) corners [px], side k from corner k to
    k+1), ``len(steps)`` per side at ``steps`` (n,) (``linspace(0, 1, n)``) along its middle.

    Returns the remap map (K, M * 4 * n, 2) float32 (sample j of profile i of side k of quad m
    in column ``(4 m + k) n + i``) and, per quad (M,): the profile half-length R [px], the mean
    side length, the number of distinct samples (past it a profile repeats its last one); per
    side (M, 4): whether it is 4 px or longer, its outward unit normal (M, 4, 2); per profile
    its point on the side (M, 4, n, 2).
    """
    M, n = len(idx), len(steps)
    R = np.empty(M)
    side = np.empty(M)
    ns = np.empty(M, np.int64)
    fit = np.empty((M, 4), np.bool_)
    nrm = np.empty((M, 4, 2))
    P = np.empty((M, 4, n, 2))
    e = np.empty((4, 2))
    L = np.empty(4)
    for m in range(M):
        z = q[idx[m]]
        for k in range(4):
            e[k, 0] = z[(k + 1) % 4, 0] - z[k, 0]
            e[k, 1] = z[(k + 1) % 4, 1] - z[k, 1]
            L[k] = _cabs(e[k, 0], e[k, 1], fused_abs)
        side[m] = (0.0 + (((0.0 + L[0]) + L[1]) + L[2]) + L[3]) / 4
        R[m] = min(max(0.7 * side[m] / cells, 1.0), 4.0)
        ns[m] = int(_SAMPLES_PER_PX * R[m] + 1e-9) + 1
        # the centroid, as a complex sum of 4 (pairwise: two pairs) divided by 4 + 0i
        sx = 0.0 + ((z[0, 0] + z[1, 0]) + (z[2, 0] + z[3, 0]))
        sy = 0.0 + ((z[0, 1] + z[1, 1]) + (z[2, 1] + z[3, 1]))
        rat4 = 0.0 / 4.0
        scl4 = 1.0 / (4.0 + 0.0 * rat4)
        mx = (sx + sy * rat4) * scl4
        my = (sy - sx * rat4) * scl4
        for k in range(4):
            ex, ey = e[k, 0], e[k, 1]
            fit[m, k] = L[k] >= 4
            Lk = max(L[k], 1e-9)
            # -1j * e (numpy's complex multiply; -1j is -0.0 - 1j), divided by Lk + 0i (Smith)
            wx = -0.0 * ex + ey
            wy = -0.0 * ey - ex
            rat = 0.0 / Lk
            scl = 1.0 / (Lk + 0.0 * rat)
            nx = (wx + wy * rat) * scl
            ny = (wy - wx * rat) * scl
            # outwards: conj(n) * (mid-side - centroid) has a real part >= 0
            hx = 0.5 * ex - 0.0 * ey
            hy = 0.5 * ey + 0.0 * ex
            w2x = (z[k, 0] + hx) - mx
            w2y = (z[k, 1] + hy) - my
            if fused_mul:
                dot = _fma(nx, w2x, -(-ny * w2y))
            else:
                dot = nx * w2x - (-ny * w2y)
            if dot < 0:
                nx, ny = -nx, -ny
            nrm[m, k, 0] = nx
            nrm[m, k, 1] = ny
            mk = min(0.15, 1.5 * R[m] / Lk + 0.05)  # margin at the side ends
            # z + e * (u + 0i) (numpy's complex product, with its zero terms: they set the
            # signs of zeros, as in s * (n + 0i) below)
            for i in range(n):
                u = mk + (1.0 - 2.0 * mk) * steps[i]
                P[m, k, i, 0] = z[k, 0] + (ex * u - ey * 0.0)
                P[m, k, i, 1] = z[k, 1] + (ex * 0.0 + ey * u)
    K = 0
    for m in range(M):
        K = max(K, ns[m])
    mxy = np.empty((K, M * 4 * n, 2), np.float32)
    for j in range(K):
        for m in range(M):
            s = _STEP * min(j, ns[m] - 1) - R[m]
            for k in range(4):
                nx, ny = nrm[m, k, 0], nrm[m, k, 1]
                sx = s * nx - 0.0 * ny
                sy = s * ny + 0.0 * nx
                col = (4 * m + k) * n
                for i in range(n):
                    mxy[j, col + i, 0] = np.float32(sx + P[m, k, i, 0])
                    mxy[j, col + i, 1] = np.float32(sy + P[m, k, i, 1])
    return mxy, R, side, ns, fit, nrm, P


@_njit
def crossings(prof, R, ns, min_step):
    """The mid-level crossing nearest the centre of each profile (dark -> light).

    ``prof`` (K, M, r) uint8: sample j of the r profiles of quad m at ``s = -R + step j`` [px],
    of which the first ``ns`` (M,) are distinct (the rest repeat the last one). The dark and
    light levels are the means of the first and last ``clip(ns // 4, 1, 3)`` samples (sums of
    sample * (1/k or 0) over 3, in order); the crossing is the change across ``floor(mid)``
    nearest the centre (by the float32 weight ``|j - centre| - K``, on a tie the first),
    interpolated linearly. Returns (offset [px] (M, r), ok (M, r)); invalid offsets are 0.
    """
    K, M, r = prof.shape
    off = np.zeros((M, r))
    ok = np.zeros((M, r), np.bool_)
    dist = np.empty(max(K - 1, 0), np.float32)
    for m in range(M):
        n = ns[m]
        k = min(max(n // 4, 1), 3)
        wk = 1.0 / k
        w0, w1, w2 = wk, wk if k > 1 else 0.0, wk if k > 2 else 0.0
        t0 = min(max(n - k, 0), n - 1)  # the last k samples (past k: clipped, weight 0)
        t1 = min(max(n - k + 1, 0), n - 1)
        t2 = min(max(n - k + 2, 0), n - 1)
        centre = R[m] / _STEP - 0.5
        for j in range(K - 1):
            dist[j] = np.float32(abs(j - centre) - K)
        # the changes j -> j+1 in the order they are preferred in (a stable sort: on a tie the
        # first), so that the search stops at the first change found: near the centre, mostly
        order = np.argsort(dist, kind="mergesort")
        for i in range(r):
            lo = ((0.0 + prof[0, m, i] * w0) + prof[1, m, i] * w1) + prof[2, m, i] * w2
            hi = ((0.0 + prof[t0, m, i] * w0) + prof[t1, m, i] * w1) + prof[t2, m, i] * w2
            if not (hi - lo) > min_step:
                continue
            mid = 0.5 * (lo + hi)
            level = np.uint8(mid)  # the samples are integers: > mid <=> > floor(mid)
            best = -1
            for t in range(K - 1):
                j = order[t]
                if (prof[j, m, i] > level) != (prof[j + 1, m, i] > level):
                    best = j
                    break
            if best < 0:
                continue
            p0 = prof[best, m, i] - mid
            den = p0 - (prof[best + 1, m, i] - mid)
            o = _STEP * (best + p0 / den) - R[m]
            if abs(o) < R[m]:
                off[m, i] = o
                ok[m, i] = True
    return off, ok


@_njit
def edge_points(prof, R, ns, nrm, P, min_step):
    """The edge points of the profiles ``prof`` (K, M * 4 * n) uint8 (as :func:`profile_map`
    laid them out) and the first line fits.

    Returns the points (M, 4, n, 2) (the profile's point on the side where it has no crossing),
    which are valid (M, 4, n), their number per side (M, 4), the centres of the sides' lines
    (M, 4, 2) and the arctangent's arguments (2, M, 4) of their angles.
    """
    M, n = P.shape[0], P.shape[2]
    off, ok2 = crossings(prof.reshape(prof.shape[0], M, 4 * n), R, ns, min_step)
    XY = np.empty((M, 4, n, 2))
    ok = ok2.reshape(M, 4, n)
    cnt = np.zeros((M, 4), np.int64)
    c = np.empty((M, 4, 2))
    yx = np.empty((2, M, 4))
    w = np.empty(n)
    buf = np.empty(n)
    for m in range(M):
        for k in range(4):
            for i in range(n):
                o = off[m, k * n + i]
                XY[m, k, i, 0] = o * nrm[m, k, 0] + P[m, k, i, 0]
                XY[m, k, i, 1] = o * nrm[m, k, 1] + P[m, k, i, 1]
                w[i] = 1.0 if ok[m, k, i] else 0.0
                cnt[m, k] += ok[m, k, i]
            c[m, k, 0], c[m, k, 1], yx[0, m, k], yx[1, m, k] = _tls_sums(
                XY[m, k, :, 0], XY[m, k, :, 1], w, cnt[m, k], buf
            )
    return XY, ok, cnt, c, yx


@_njit
def drop_outliers(XY, ok, cnt, c, angle2, robust):
    """The line normals from ``angle2`` (M, 4) (``arctan2`` of :func:`edge_points`' arguments),
    and with ``robust`` the fits again without the crossings farther than 3 robust sigmas (1.4826 median
    absolute residuals, >= 0.05 px) from the lines, where that leaves at least 5 (else the
    first fit stands).

    Returns the normals (M, 4, 2), which sides are fitted again (M, 4), their centres
    (M, 4, 2) and arctangent arguments (2, M, 4), and whether any side is.
    """
    M, n = XY.shape[0], XY.shape[2]
    lines = np.empty((M, 4, 2))
    refit = np.zeros((M, 4), np.bool_)
    c2 = np.zeros((M, 4, 2))
    yx2 = np.zeros((2, M, 4))
    absr = np.empty(n)
    srt = np.empty(n)
    keep = np.empty(n)
    buf = np.empty(n)
    anyrefit = False
    for m in range(M):
        for k in range(4):
            th = 0.5 * angle2[m, k]
            lx, ly = -math.sin(th), math.cos(th)
            lines[m, k, 0], lines[m, k, 1] = lx, ly
            nv = cnt[m, k]
            if nv == 0 or not robust:
                continue
            v = 0  # the valid |residuals| sorted into srt[:v] (insertion: at most n of them)
            for i in range(n):
                absr[i] = abs((XY[m, k, i, 0] - c[m, k, 0]) * lx + (XY[m, k, i, 1] - c[m, k, 1]) * ly)
                if ok[m, k, i]:
                    t = v
                    while t > 0 and srt[t - 1] > absr[i]:
                        srt[t] = srt[t - 1]
                        t -= 1
                    srt[t] = absr[i]
                    v += 1
            med = 0.5 * (srt[(nv - 1) >> 1] + srt[nv >> 1])
            limit = max(3.0 * 1.4826 * med, 0.05)
            nk = 0
            for i in range(n):
                kept = ok[m, k, i] and absr[i] <= limit
                keep[i] = 1.0 if kept else 0.0
                nk += kept
            if nk < nv and nk >= 5:  # some outliers, enough left: fit again without them
                refit[m, k] = True
                anyrefit = True
                c2[m, k, 0], c2[m, k, 1], yx2[0, m, k], yx2[1, m, k] = _tls_sums(
                    XY[m, k, :, 0], XY[m, k, :, 1], keep, nk, buf
                )
    return lines, refit, c2, yx2, anyrefit


@_njit
def intersect(q, idx, cells, side, fit, cnt, c, lines, refit, c2, angle2):
    """The corners of the quads ``q[idx]`` as the intersections of adjacent sides' lines
    (``lines``, centres ``c``; those of the sides in ``refit`` from ``c2`` and ``angle2``),
    written into ``q`` where every side could be fitted (4 px or longer, 5 crossings or more,
    not parallel to its neighbour) and no corner moved more than ``max(3, 0.8 cell)`` px.

    Returns the indices (into ``q``) of the quads whose corners moved by 0.05 px or more.
    """
    M = len(idx)
    moving = np.empty(M, np.int64)
    nmov = 0
    lx = np.empty(4)
    ly = np.empty(4)
    rhs = np.empty(4)
    out = np.empty((4, 2))
    for m in range(M):
        good = True
        for k in range(4):
            if refit[m, k]:
                th = 0.5 * angle2[m, k]
                lx[k], ly[k] = -math.sin(th), math.cos(th)
                cx, cy = c2[m, k, 0], c2[m, k, 1]
            else:
                lx[k], ly[k] = lines[m, k, 0], lines[m, k, 1]
                cx, cy = c[m, k, 0], c[m, k, 1]
            rhs[k] = lx[k] * cx + ly[k] * cy  # the line n . x = n . c
            good &= fit[m, k] and cnt[m, k] >= 5
        moved = 0.0
        z = q[idx[m]]
        for k in range(4):  # corner k: side k-1 with side k, by Cramer's rule
            a1, b1, c1 = lx[k - 1], ly[k - 1], rhs[k - 1]
            det = ly[k] * a1 - lx[k] * b1
            good &= abs(det) >= 1e-12
            if det == 0:
                det = 1.0
            out[k, 0] = (c1 * ly[k] - rhs[k] * b1) / det
            out[k, 1] = (rhs[k] * a1 - c1 * lx[k]) / det
            h = math.hypot(out[k, 0] - z[k, 0], out[k, 1] - z[k, 1])
            moved = h if k == 0 else _maximum(moved, h)
        # (moved <= the finite limit is False for NaN and inf)
        if good and moved <= max(3.0, 0.8 * side[m] / cells):
            z[:, :] = out
            if moved >= 0.05:
                moving[nmov] = idx[m]
                nmov += 1
    return moving[:nmov]


@_njit
def keep_runaways(q0, q, cells):
    """``q`` (M, 4, 2) back to ``q0`` where a corner ran more than ``max(3, 0.8 cell)`` px from
    it (cell: ``q0``'s mean side length / ``cells``, sides as Euclidean norms), in place."""
    for m in range(len(q0)):
        cell = 0.0
        for k in range(4):
            dx = q0[m, k, 0] - q0[m, (k + 1) % 4, 0]
            dy = q0[m, k, 1] - q0[m, (k + 1) % 4, 1]
            cell += math.sqrt((0.0 + dx * dx) + dy * dy)
        cell = (0.0 + cell) / 4 / cells
        ran = 0.0
        for k in range(4):
            dx = q[m, k, 0] - q0[m, k, 0]
            dy = q[m, k, 1] - q0[m, k, 1]
            d = math.sqrt((0.0 + dx * dx) + dy * dy)
            ran = d if k == 0 else _maximum(ran, d)
        if ran > max(3.0, 0.8 * cell):
            q[m] = q0[m]


#: the kernels a refinement calls (their disk cache decides whether a process compiles them)
KERNELS = (profile_map, edge_points, drop_outliers, intersect, keep_runaways)


def cached_on_disk() -> bool | None:
    """Whether every kernel has an index in numba's disk cache (then a process loads them in
    ~0.15 s instead of compiling for ~11 s); None where that cannot be told (no disk cache, or
    a numba whose cache objects look different: the attributes read here are numba's own)."""
    try:
        return all(os.path.exists(k._cache._cache_file._index_path) for k in KERNELS)
    except AttributeError:
        return None
