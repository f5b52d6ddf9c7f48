r"""Straight edges as lines (ρ, θ) in normalized coordinates, matched to reference lines.

A line is :math:`x \cos\theta + y \sin\theta = \rho` in normalized coordinates. Detected lines
are *oriented*: the normal :math:`(\cos\theta, \sin\theta)` points from the dark to the light
side of the edge, which makes (ρ, θ) unique and tells apart the two edges of a strip. The same
geometric line is also :math:`(-\rho, \theta + \pi)`; :func:`match_lines` returns, for each
reference line, the representative whose θ is nearest the reference θ (so that θ − θ* stays
small and ρ keeps its sign continuity).

Pipeline: LSD segments (``cv2.createLineSegmentDetector``) -> polarity of each segment ->
greedy merge of collinear segments with the same polarity, each joined segment within
``merge_gap_px`` of the support grown so far -> sub-pixel refit of the merged line from
mid-level crossings of intensity profiles across the edge (as for tag sides) -> (ρ, θ).

The error of a line feature is measured in its own terms, (Δρ, Δθ), never on the detected
segments (whose extent changes with occlusion and contrast): :func:`line_error_px` states
its pixel equivalent.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from ._geometry import wrap_angle
from ._image import as_gray, edge_offsets

__all__ = [
    "LineSet",
    "detect_lines",
    "match_lines",
    "LineMatch",
    "line_from_points",
    "nearest_representative",
    "line_error_px",
    "line_px_scales",
    "MERGE_GAP_PX",
]

#: largest gap [px] along a line between the support merged so far and a segment that joins it.
#: LSD breaks one straight edge at noise, texture and small occluders into pieces a few px to
#: ~20 px apart; on real footage, collinear but distinct edges (a roof edge and a wall edge
#: 250 px away across background) were merged without a limit.
MERGE_GAP_PX = 24.0


@dataclass(frozen=True, eq=False)
class LineSet:
    """Lines found in one image, longest first.

    Attributes
    ----------
    rho : ndarray (N,)
        Normalized offset ρ (unitless, metres at Z = 1 m).
    theta : ndarray (N,)
        Normal angle θ [rad] in [-π, π), normal pointing from dark to light.
    endpoints_px : ndarray (N, 2, 2)
        Extreme points of the merged support along the line [px].
    length_px : ndarray (N,)
        Total length of the merged segments [px].
    """

    rho: np.ndarray
    theta: np.ndarray
    endpoints_px: np.ndarray
    length_px: np.ndarray

    def __len__(self) -> int:
        return len(self.rho)


def line_from_points(xy0, xy1) -> tuple[np.ndarray, np.ndarray]:
    """Oriented (ρ, θ) of the lines through normalized points ``xy0``, ``xy1`` (N, 2).

    The normal is ``(d_y, -d_x)`` for the direction ``d = xy1 - xy0`` (ρ may be negative);
    θ in [-π, π). Returns ``(rho (N,), theta (N,))``.
    """
    a = np.asarray(xy0, float).reshape(-1, 2)
    b = np.asarray(xy1, float).reshape(-1, 2)
    d = b - a
    n = np.column_stack([d[:, 1], -d[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    theta = np.arctan2(n[:, 1], n[:, 0])
    rho = np.sum(n * a, axis=1)
    return rho, wrap_angle(theta)


def nearest_representative(rho, theta, theta_ref) -> tuple[np.ndarray, np.ndarray]:
    """Choose (ρ, θ) or (−ρ, θ + π) so that θ is nearest ``theta_ref``; θ returned within π/2 of it."""
    rho = np.asarray(rho, float)
    theta = np.asarray(theta, float)
    d = wrap_angle(theta - theta_ref)
    flip = np.abs(d) > np.pi / 2
    rho2 = np.where(flip, -rho, rho)
    d2 = np.where(flip, wrap_angle(d + np.pi), d)
    return rho2, theta_ref + d2


_LSD = None


def _lsd():
    global _LSD
    if _LSD is None:
        _LSD = cv2.createLineSegmentDetector()
    return _LSD


def detect_lines(
    image,
    camera,
    *,
    min_length_px: float = 30.0,
    merge_angle_deg: float = 2.0,
    merge_dist_px: float = 2.0,
    merge_gap_px: float = MERGE_GAP_PX,
    refine: bool = True,
    max_lines: int = 64,
    min_contrast: float = 20.0,
) -> LineSet:
    """Detect straight edges and return them as oriented lines in normalized coordinates.

    Parameters
    ----------
    image : ndarray (H, W) or (H, W, 3|4), uint8
    camera : Camera
        Intrinsics (endpoints are undistorted through it).
    min_length_px : float
        Minimum total length of a merged line [px]; segments shorter than a third of it are
        ignored.
    merge_angle_deg, merge_dist_px : float
        Segments join a line if their direction is within ``merge_angle_deg`` and both
        endpoints within ``merge_dist_px`` of it (and their polarity agrees).
    merge_gap_px : float
        ... and if the gap along the line between the segment and the support merged so far
        (grown from the longest segment outwards) is at most this [px] (:data:`MERGE_GAP_PX`).
    refine : bool
        Refit each line from sub-pixel edge crossings (recommended; LSD alone is ~0.3 px).
    max_lines : int
        Keep at most this many lines (longest first).
    min_contrast : float
        Minimum dark/light difference across the edge [grey levels].

    Returns
    -------
    LineSet
        Possibly empty.
    """
    gray = as_gray(image)
    segs = _lsd().detect(gray)[0]
    if segs is None or len(segs) == 0:
        return _empty()
    segs = np.asarray(segs, float).reshape(-1, 4)
    a, b = segs[:, :2], segs[:, 2:]
    length = np.linalg.norm(b - a, axis=1)
    keep = length >= max(4.0, min_length_px / 3.0)
    a, b, length = a[keep], b[keep], length[keep]
    if len(a) == 0:
        return _empty()
    d = (b - a) / length[:, None]
    nrm = np.column_stack([d[:, 1], -d[:, 0]])
    mid = 0.5 * (a + b)
    # polarity: orient the normal from dark to light
    side = np.stack([mid + 2.0 * nrm, mid - 2.0 * nrm])
    vals = cv2.remap(
        gray,
        side[..., 0].astype(np.float32).reshape(2, -1),
        side[..., 1].astype(np.float32).reshape(2, -1),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(float)
    contrast = vals[0] - vals[1]
    flip = contrast < 0
    nrm[flip] *= -1
    good = np.abs(contrast) >= 0.5 * min_contrast
    a, b, length, nrm, mid = a[good], b[good], length[good], nrm[good], mid[good]
    order = np.argsort(-length)
    used = np.zeros(len(a), bool)
    cos_tol = np.cos(np.radians(merge_angle_deg))
    out_n, out_c, out_ends, out_len, out_members = [], [], [], [], []
    for i in order:
        if used[i]:
            continue
        n_i, c_i = nrm[i], mid[i]
        members = None
        for _ in range(2):
            dot = nrm @ n_i
            da = np.abs((a - c_i) @ n_i)
            db = np.abs((b - c_i) @ n_i)
            members = (~used) & (dot >= cos_tol) & (da <= merge_dist_px) & (db <= merge_dist_px)
            members[i] = True
            members = _chain_members(members, a, b, i, c_i, n_i, merge_gap_px)
            # length-weighted TLS of the member segments (scatter of uniform segments)
            L = length[members]
            m = mid[members]
            dd = b[members] - a[members]
            c_i = (L[:, None] * m).sum(0) / L.sum()
            D = m - c_i
            S = (L[:, None, None] * (D[:, :, None] * D[:, None, :] + dd[:, :, None] * dd[:, None, :] / 12.0)).sum(0)
            phi = 0.5 * np.arctan2(2.0 * S[0, 1], S[0, 0] - S[1, 1])  # direction of the line
            n_new = np.array([-np.sin(phi), np.cos(phi)])
            n_i = n_new if n_new @ n_i >= 0 else -n_new
        total = float(length[members].sum())
        if total < min_length_px:
            used[i] = True  # too short on its own; members may still join longer lines
            continue
        used |= members
        t_dir = np.array([-n_i[1], n_i[0]])
        ts = np.concatenate([(a[members] - c_i) @ t_dir, (b[members] - c_i) @ t_dir])
        ends = np.array([c_i + ts.min() * t_dir, c_i + ts.max() * t_dir])
        out_members.append(np.flatnonzero(np.asarray(members)))
        out_n.append(n_i)
        out_c.append(c_i)
        out_ends.append(ends)
        out_len.append(total)
        if len(out_n) >= max_lines:
            break
    if not out_n:
        return _empty()
    n_px, c_px, ends = np.array(out_n), np.array(out_c), np.array(out_ends)
    if refine:
        n_px, c_px, ends = _refine_all(gray, a, b, out_members, n_px, c_px, ends)
    ends = np.asarray(ends)
    # oriented line through the endpoints in normalized coordinates (distortion: endpoints only)
    xy0 = camera.pixel_to_normalized(ends[:, 0])
    xy1 = camera.pixel_to_normalized(ends[:, 1])
    # order the endpoints so that the normal (d_y, -d_x) of 0->1 is the dark->light normal
    t_px = ends[:, 1] - ends[:, 0]
    right = np.column_stack([t_px[:, 1], -t_px[:, 0]])
    swap = np.sum(right * n_px, axis=1) < 0
    xy0s = np.where(swap[:, None], xy1, xy0)
    xy1s = np.where(swap[:, None], xy0, xy1)
    rho, theta = line_from_points(xy0s, xy1s)
    return LineSet(rho, theta, ends, np.array(out_len))


def _chain_members(members, a, b, seed: int, c, n, gap_px: float) -> np.ndarray:
    """Keep the candidate segments connected to segment ``seed`` along the line (c, n).

    Candidates are projected on the line direction as intervals; starting from the seed's
    interval, the support grows by every interval within ``gap_px`` of it, until none is.
    Returns the new member mask (N,) bool.
    """
    idx = np.flatnonzero(members)
    if len(idx) <= 1:
        return members
    t_dir = np.array([-n[1], n[0]])
    ta, tb = (a[idx] - c) @ t_dir, (b[idx] - c) @ t_dir
    lo, hi = np.minimum(ta, tb), np.maximum(ta, tb)
    k0 = int(np.flatnonzero(idx == seed)[0])
    keep = np.zeros(len(idx), bool)
    keep[k0] = True
    s_lo, s_hi = lo[k0], hi[k0]
    while True:  # grow the support until no candidate is within the gap of it
        near = ~keep & (lo <= s_hi + gap_px) & (hi >= s_lo - gap_px)
        if not near.any():
            break
        keep |= near
        s_lo, s_hi = min(s_lo, lo[near].min()), max(s_hi, hi[near].max())
    out = np.zeros_like(members)
    out[idx[keep]] = True
    return out


def line_px_scales(camera) -> tuple[float, float]:
    r"""Pixel equivalents of the line errors: ``(px_per_rho, px_per_rad)``.

    A line (ρ, θ) in normalized coordinates is compared to its reference on a chord as long
    as the image diagonal D [px], centred on the foot of the perpendicular from the principal
    point. An offset Δρ moves every point of the chord by :math:`f\,Δρ` px (f the mean focal
    length); a rotation Δθ about the chord's middle moves a point at s px from it by s Δθ, whose
    RMS over the chord is :math:`D Δθ / \sqrt{12}`. So ``px_per_rho = f`` and
    ``px_per_rad = D / sqrt(12)``.
    """
    f = 0.5 * (float(camera.fx) + float(camera.fy))
    return f, float(np.hypot(camera.width, camera.height)) / np.sqrt(12.0)


def line_error_px(rho, theta, rho_ref, theta_ref, px_per_rho: float, px_per_rad: float) -> np.ndarray:
    r"""Pixel equivalent of the error of lines (ρ, θ) against (ρ*, θ*), (K,) [px].

    .. math:: e = \sqrt{(f\,Δρ)^2 + (D\,Δθ)^2 / 12}

    the RMS distance, on a chord as long as the image diagonal D, between the line and its
    reference (:func:`line_px_scales`); Δθ is wrapped to [-π, π). The two representatives of
    a line are not mixed: (ρ, θ) must be the representative nearest θ* (as
    :func:`match_lines` returns it).
    """
    d_rho = np.asarray(rho, float) - np.asarray(rho_ref, float)
    d_th = wrap_angle(np.asarray(theta, float) - np.asarray(theta_ref, float))
    return np.hypot(px_per_rho * d_rho, px_per_rad * d_th)


def _fit_lines_grouped(E, g, n_lines, w=None):
    """Closed-form TLS line per group: centres (L, 2) and unit normals (L, 2)."""
    w = np.ones(len(E)) if w is None else w
    sw = np.bincount(g, w, n_lines)
    sw = np.where(sw > 0, sw, 1.0)
    cx = np.bincount(g, w * E[:, 0], n_lines) / sw
    cy = np.bincount(g, w * E[:, 1], n_lines) / sw
    dx, dy = E[:, 0] - cx[g], E[:, 1] - cy[g]
    sxx = np.bincount(g, w * dx * dx, n_lines)
    syy = np.bincount(g, w * dy * dy, n_lines)
    sxy = np.bincount(g, w * dx * dy, n_lines)
    phi = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    return np.column_stack([cx, cy]), np.column_stack([-np.sin(phi), np.cos(phi)])


def _refine_all(gray, a, b, members, n_px, c_px, ends):
    """Refit all lines from sub-pixel edge crossings sampled along their member segments (one remap)."""
    P_l: list[np.ndarray] = []
    G_l: list[np.ndarray] = []
    for li, mem in enumerate(members):
        for p, q in zip(a[mem], b[mem]):
            k = max(2, int(np.linalg.norm(q - p) / 4))
            t = np.linspace(0.1, 0.9, k)
            P_l.append(p[None] + t[:, None] * (q - p)[None])
            G_l.append(np.full(k, li))
    P, G = np.concatenate(P_l), np.concatenate(G_l)
    nn = n_px[G]
    P = P - ((P - c_px[G]) * nn).sum(axis=1, keepdims=True) * nn  # onto the current lines
    off, ok = edge_offsets(gray, P, nn, 2.5)
    E, g = P[ok] + off[ok, None] * nn[ok], G[ok]
    L = len(members)
    cnt = np.bincount(g, minlength=L)
    c, n = _fit_lines_grouped(E, g, L)
    r = np.abs(((E - c[g]) * n[g]).sum(axis=1))
    med = np.array([np.median(r[g == i]) if cnt[i] else 0.0 for i in range(L)])
    keep = r <= np.maximum(3.0 * 1.4826 * med[g], 0.05)
    c2, n2 = _fit_lines_grouped(E[keep], g[keep], L)
    cnt2 = np.bincount(g[keep], minlength=L)
    use = cnt2 >= 6
    n2 = np.where(((n2 * n_px).sum(axis=1) < 0)[:, None], -n2, n2)
    n_out = np.where(use[:, None], n2, n_px)
    c_out = np.where(use[:, None], c2, c_px)
    t_dir = np.column_stack([-n_out[:, 1], n_out[:, 0]])
    s = ((ends - c_out[:, None]) * t_dir[:, None]).sum(axis=2)  # (L, 2)
    ends_out = c_out[:, None] + s[..., None] * t_dir[:, None]
    return n_out, c_out, ends_out


def _empty() -> LineSet:
    return LineSet(np.zeros(0), np.zeros(0), np.zeros((0, 2, 2)), np.zeros(0))


@dataclass(frozen=True, eq=False)
class LineMatch:
    """Detected lines aligned to a list of K reference lines.

    Attributes
    ----------
    index : ndarray (K,) int
        Index into the detected :class:`LineSet` per reference line, -1 if unmatched.
    rho, theta : ndarray (K,)
        Matched line, representative nearest the reference θ (NaN if unmatched).
    cost : ndarray (K,)
        Assignment cost (NaN if unmatched).
    """

    index: np.ndarray
    rho: np.ndarray
    theta: np.ndarray
    cost: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return self.index >= 0


def match_lines(
    lines: LineSet,
    ref_rho,
    ref_theta,
    *,
    oriented: bool = False,
    focal_px: float = 500.0,
    angle_scale_deg: float = 5.0,
    offset_scale_px: float = 10.0,
    max_cost: float = 9.0,
) -> LineMatch:
    r"""Optimal assignment of detected lines to reference lines.

    Cost of pairing detection i with reference j (representatives chosen per pair):

    .. math:: c_{ij} = (\Delta\theta / \sigma_\theta)^2 + (f\,\Delta\rho / \sigma_\rho)^2

    with the reference (ρ*, θ*) as given (``oriented=True``: only the detection's own
    orientation is allowed, i.e. edge polarity must agree; use it when the reference comes from
    :func:`detect_lines` on the reference image). Pairs with cost above ``max_cost`` are not
    matched. Solved with ``scipy.optimize.linear_sum_assignment``.

    Parameters
    ----------
    lines : LineSet
        Detections in the current image.
    ref_rho, ref_theta : array_like (K,)
        Reference lines (normalized ρ, θ [rad]).
    oriented : bool
        Require the same edge polarity.
    focal_px : float
        Converts Δρ to pixels for the cost.
    angle_scale_deg, offset_scale_px : float
        σ_θ [deg] and σ_ρ [px] of the cost.
    max_cost : float
        Gate on the cost.

    Returns
    -------
    LineMatch
        Aligned to the reference list (length K).
    """
    rr = np.asarray(ref_rho, float).ravel()
    rt = np.asarray(ref_theta, float).ravel()
    if rr.shape != rt.shape:
        raise ValueError(f"ref_rho, ref_theta: expected equal lengths, got {rr.shape} and {rt.shape}")
    K = len(rr)
    idx = np.full(K, -1)
    rho_o = np.full(K, np.nan)
    th_o = np.full(K, np.nan)
    cost_o = np.full(K, np.nan)
    if K == 0 or len(lines) == 0:
        return LineMatch(idx, rho_o, th_o, cost_o)
    r_i, t_i = lines.rho[:, None], lines.theta[:, None]
    if oriented:
        dth = wrap_angle(t_i - rt[None])
        rho_c = np.broadcast_to(r_i, dth.shape)
        th_c = rt[None] + dth
    else:
        rho_c, th_c = nearest_representative(
            np.broadcast_to(r_i, (len(lines), K)), np.broadcast_to(t_i, (len(lines), K)), rt[None]
        )
        dth = th_c - rt[None]
    drho = rho_c - rr[None]
    C = (np.degrees(dth) / angle_scale_deg) ** 2 + (focal_px * drho / offset_scale_px) ** 2
    Cg = np.where(max_cost >= C, C, 1e6)
    ri, ci = linear_sum_assignment(Cg)
    for i, j in zip(ri, ci):
        if C[i, j] <= max_cost:
            idx[j] = i
            rho_o[j] = rho_c[i, j]
            th_o[j] = th_c[i, j]
            cost_o[j] = C[i, j]
    return LineMatch(idx, rho_o, th_o, cost_o)
