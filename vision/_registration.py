r"""Registration of known feature patterns in an image, pose from points, and localization.

- :func:`register_points`: where a reference point pattern lies among detected points (a
  similarity from point pairs, refined as an affine map) — dot (re-)acquisition.
- :func:`register_lines`: where a reference line pattern lies among detected lines (image
  scale + shift from line triples) — line acquisition.
- :func:`pose_from_points`: THE pose from 2D-3D correspondences, with the one rule for the
  planar two-fold (IPPE) ambiguity (see its docstring).
- :func:`localize_points`: the pose of a known point target (e.g. a dot pattern) from
  unlabelled detections, without trying every assignment (no permutation search).
"""

from __future__ import annotations

import math
from itertools import combinations

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from ._geometry import wrap_angle
from ._measurement import Measurement
from ._pose import PoseSolution, solve_pnp

__all__ = [
    "AMBIGUITY_RATIO",
    "LINE_ANCHORS",
    "localize_points",
    "pose_from_points",
    "register_lines",
    "register_points",
]


def register_points(ref_uv: np.ndarray, det_uv: np.ndarray, gate_px: float, max_rotation: float = math.pi / 4):
    """Where the reference point pattern lies among the detections: the similarity transform
    (from every pair of reference points to every pair of detections) that brings the most
    reference points within ``gate_px`` of a detection, refined as a least-squares affine map on
    those inliers. Returns the predicted positions (K, 2), or None."""
    K, N = len(ref_uv), len(det_uv)
    if K < 2 or N < 2 or N > 40:
        return None
    a0, a1 = 0, int(np.argmax(np.linalg.norm(ref_uv - ref_uv[0], axis=1)))
    ra, rb = ref_uv[a0], ref_uv[a1]
    dr = complex(*(rb - ra))
    if abs(dr) < 1e-9:
        return None
    refc = ref_uv[:, 0] + 1j * ref_uv[:, 1]
    detc = det_uv[:, 0] + 1j * det_uv[:, 1]
    # every ordered pair (i, j), i != j, of detections as the image of the pair (a0, a1),
    # in the order (i major, j minor): all hypotheses at once
    ii, jj = np.nonzero(~np.eye(N, dtype=bool))
    z = (detc[jj] - detc[ii]) / dr  # rotation + scale
    # symmetric patterns (a square of dots) are ambiguous under rotation: a wheeled
    # robot's camera does not roll, so only small image rotations are considered
    az = np.abs(z)
    keep = (az > 0.25) & (az < 4.0) & (np.abs(np.angle(z)) <= max_rotation)
    if not keep.any():
        return None
    ii, z, az = ii[keep], z[keep], az[keep]
    proj = detc[ii][:, None] + z[:, None] * (refc - complex(*ra))[None, :]  # (M, K)
    d = np.abs(proj[:, :, None] - detc[None, None, :]).min(axis=2)  # (M, K)
    inl = d < gate_px * np.maximum(1.0, az)[:, None]
    n = inl.sum(axis=1)
    err = np.where(inl, d, 0.0).sum(axis=1)
    # the most inliers, then the least residual, then the first hypothesis
    order = np.lexsort((np.arange(len(n)), err, -n))
    b = int(order[0])
    best, best_n = proj[b], int(n[b])
    if best_n == 0 or best_n < min(K, 3):
        return None
    pred = np.column_stack([best.real, best.imag])
    # refine with an affine fit on the inliers (captures mild perspective)
    d = np.linalg.norm(pred[:, None, :] - det_uv[None, :, :], axis=2)
    nn = d.argmin(axis=1)
    inl = d[np.arange(K), nn] < gate_px * 2
    if inl.sum() >= 3:
        A = np.column_stack([ref_uv[inl], np.ones(inl.sum())])
        M, *_ = np.linalg.lstsq(A, det_uv[nn[inl]], rcond=None)
        pred = np.column_stack([ref_uv, np.ones(K)]) @ M
    return pred


#: reference lines whose triples seed the hypotheses (the longest: the reference's order): the
#: cost of the search is fixed by it, not by the number of reference lines K (all K only score).
#: On a real photo (building.jpg) scaled 0.9-1.1 and shifted, 20 found the pattern at K = 32 and
#: 64 where 16 did not (the longest 16 lines' true matches were not all among their candidates)
LINE_ANCHORS = 20
#: best-conditioned anchor triples kept, and detections per anchor line tried
LINE_TRIPLES, LINE_CANDIDATES = 40, 5
#: with more lines than anchors: hypotheses kept after scoring on the anchors, scored on all K
LINE_SHORTLIST = 256


def register_lines(ref: Measurement, lines, f_px: float, max_angle_deg: float = 8.0, tol_px: float = 4.0):
    """Where the reference lines lie among the detected (oriented) lines.

    Model: the image is scaled by s and shifted by (tx, ty) (normalized coordinates), which maps
    a line (rho, theta) to (s rho + tx cos theta + ty sin theta, theta). Triples of reference
    lines with independent rows, paired with every triple of detections of similar angle and
    the same edge polarity, give (s, tx, ty); the one that brings the most reference lines
    within ``tol_px`` of a detection wins (ties: the smallest summed distance). Returns a
    prediction Measurement (the reference's rows with predicted rho) or None.

    Cost: the triples come from the first :data:`LINE_ANCHORS` reference lines with a
    candidate (the reference's order, longest first), the :data:`LINE_TRIPLES` best conditioned,
    each with up to :data:`LINE_CANDIDATES` ^ 3 detection triples, so at most
    H = 40 * 125 hypotheses whatever K, scored on the anchor lines; the best
    :data:`LINE_SHORTLIST` are scored on all K lines, each by a binary search among the line's
    compatible detections: O(K N) to set up, O(H log N + LINE_SHORTLIST K log N) to score —
    O(K^2) in all (it was O(K^3): every triple of the K lines). With more lines than anchors
    the winner is then refined by least squares on the lines it fits (kept while it fits no
    fewer). With K <= LINE_ANCHORS the hypotheses and the
    choice are those of the exhaustive search (the same to rounding: one solve per triple).
    """
    ok = np.flatnonzero(ref.valid)
    if len(ok) < 3 or len(lines) < 3:
        return None
    rr, rt = ref.values[ok, 0], ref.values[ok, 1]
    dr, dt = np.asarray(lines.rho, float), np.asarray(lines.theta, float)
    dang = np.abs(wrap_angle(dt[None, :] - rt[:, None]))  # (K, N)
    compat = dang < math.radians(max_angle_deg)
    C = LINE_CANDIDATES
    cand = np.full((len(ok), C), -1)
    for j in range(len(ok)):
        c = np.flatnonzero(compat[j])[:C]
        cand[j, : len(c)] = c
    rows = np.column_stack([rr, np.cos(rt), np.sin(rt)])
    # anchors: the first reference lines with a candidate (the reference's order: longest first)
    anchors = np.flatnonzero(cand[:, 0] >= 0)[:LINE_ANCHORS]
    tris = np.array(list(combinations(anchors, 3)), int).reshape(-1, 3)
    if not len(tris):
        return None
    sv = np.linalg.svd(rows[tris], compute_uv=False)  # (T, 3), batched
    cond = sv[:, -1] / sv[:, 0]
    # the best-conditioned first; ties: the later triple first (as sorted(..., reverse=True))
    order = np.lexsort((tris[:, 2], tris[:, 1], tris[:, 0], cond))[::-1]
    order = order[sv[order, -1] > 1e-3 * sv[order, 0]][:LINE_TRIPLES]
    if not len(order):
        return None
    # every detection triple of each reference triple (itertools.product's order), one batched solve
    combo = np.indices((C, C, C)).reshape(3, -1).T  # (C^3, 3)
    G = cand[tris[order]][:, np.arange(3)[None, :], combo]  # (T, C^3, 3) detection indices, -1: none
    try:
        X = np.linalg.solve(rows[tris[order]], dr[G].transpose(0, 2, 1)).transpose(0, 2, 1)  # (T, C^3, 3)
    except np.linalg.LinAlgError:
        return None
    x = X[(G >= 0).all(axis=2)]  # (M, 3): s, tx, ty
    good = (x[:, 0] > 0.3) & (x[:, 0] < 3.0)
    if not good.any():
        return None
    x = x[good]
    if len(ok) > len(anchors) and len(x) > LINE_SHORTLIST:
        # score on the anchor lines first, then only the best hypotheses on all K lines
        d_a = _nearest_compatible_px(x @ rows[anchors].T, dr, compat[anchors], f_px)
        h_a = (d_a < tol_px).sum(axis=1)
        r_a = np.where(d_a < tol_px, d_a, 0.0).sum(axis=1)
        x = x[np.sort(np.lexsort((r_a, -h_a))[:LINE_SHORTLIST])]
    pred = x @ rows.T  # (M, K) predicted rho
    d = _nearest_compatible_px(pred, dr, compat, f_px)  # (M, K) [px]
    hits = (d < tol_px).sum(axis=1)
    resid = np.where(d < tol_px, d, 0.0).sum(axis=1)
    best = int(np.lexsort((resid, -hits))[0])
    if hits[best] < 3:
        return None
    if len(ok) > len(anchors):
        pred = _refine_line_fit(x[best], rows, dr, compat, f_px, tol_px, int(hits[best]))[None]
        best = 0
    vals = ref.values.copy()
    vals[ok, 0] = pred[best]
    return Measurement(
        kind=ref.kind,
        ids=ref.ids,
        values=vals,
        uv_px=ref.uv_px,
        valid=ref.valid,
        match=np.arange(len(ref)),
        t=ref.t,
        association=ref.association,
        extra=dict(ref.extra),
    )


def _refine_line_fit(x, rows, dr, compat, f_px: float, tol_px: float, hits: int, rounds: int = 3) -> np.ndarray:
    """Least-squares (s, tx, ty) on the lines that ``x`` brings within ``tol_px`` of a detection
    (each paired with its nearest compatible one), repeated while it brings no fewer; returns
    the predicted rho (K,)."""
    pred = rows @ x
    for _ in range(rounds):
        D = np.where(compat, np.abs(pred[:, None] - dr[None, :]) * f_px, np.inf)  # (K, N)
        j = D.argmin(axis=1)
        inl = D[np.arange(len(pred)), j] < tol_px
        if inl.sum() < 3:
            break
        x_new, *_ = np.linalg.lstsq(rows[inl], dr[j[inl]], rcond=None)
        p_new = rows @ x_new
        h_new = int((_nearest_compatible_px(p_new[None], dr, compat, f_px)[0] < tol_px).sum())
        if h_new < hits:
            break
        pred, hits = p_new, h_new
    return pred


def _nearest_compatible_px(pred, dr, compat, f_px: float) -> np.ndarray:
    """Distance [px] from each predicted rho ``pred`` (M, K) to the nearest detection rho ``dr``
    (N,) among those compatible with line k (``compat`` (K, N)); inf where none. Binary search
    per line: O(M K log N)."""
    M, K = pred.shape
    out = np.full((M, K), np.inf)
    for k in range(K):
        r = np.sort(dr[compat[k]])
        if not len(r):
            continue
        i = np.searchsorted(r, pred[:, k])
        lo = r[np.clip(i - 1, 0, len(r) - 1)]
        hi = r[np.clip(i, 0, len(r) - 1)]
        out[:, k] = np.minimum(np.abs(pred[:, k] - lo), np.abs(pred[:, k] - hi)) * f_px
    return out


#: the planar two-fold (IPPE) ambiguity: the two solutions are taken as equally good when the
#: second's RMS reprojection error is within this factor of the best's (at the pixel noise of
#: detected corners, 0.05-0.3 px, a wrong "flipped" pose of a small or far target fits that well)
AMBIGUITY_RATIO = 2.0
#: floor of the best error in that test [px]: below it, both fit at noise level
AMBIGUITY_FLOOR_PX = 0.05


def pose_from_points(P_t, uv_px, camera, prior_cTt=None) -> PoseSolution | None:
    r"""``cTt`` from points ``P_t`` (N, 3) of a target frame and their pixels ``uv_px`` (N, 2).

    Coplanar points (``z_t = 0``) use IPPE (exact for planes, two solutions), others SQPnP.
    Solutions with the target behind the camera are dropped. **The one disambiguation rule:**
    when the two IPPE solutions fit about equally well (second error
    ``<= AMBIGUITY_RATIO * max(best, AMBIGUITY_FLOOR_PX)``) and a prior pose ``prior_cTt`` is
    given (the previous frame's pose, or the one predicted from odometry), the solution whose
    camera is nearer the prior's wins: distance = camera position difference [m] + 0.5 x
    optical-axis difference (unit vectors), both in the target frame. Otherwise the best fit.

    Returns the chosen :class:`PoseSolution`, or None (fewer than 4 points, solver failure, or
    no solution in front of the camera).
    """
    P = np.asarray(P_t, float).reshape(-1, 3)
    uv = np.asarray(uv_px, float).reshape(-1, 2)
    if len(P) < 4:
        return None
    planar = bool(np.all(np.abs(P[:, 2]) < 1e-6))
    try:
        res = solve_pnp(P, uv, camera, "ippe" if planar else "sqpnp")
    except (ValueError, RuntimeError, cv2.error):
        return None
    sols = [s for s in res.solutions if s.cTt[2, 3] > 0]
    if not sols:
        return None
    if (
        prior_cTt is not None
        and len(sols) > 1
        and sols[1].reproj_px <= AMBIGUITY_RATIO * max(sols[0].reproj_px, AMBIGUITY_FLOOR_PX)
    ):
        prior = np.asarray(prior_cTt, float)
        c0, a0 = -prior[:3, :3].T @ prior[:3, 3], prior[2, :3]

        def dist(sol):
            R, t = sol.cTt[:3, :3], sol.cTt[:3, 3]
            return float(np.linalg.norm(-R.T @ t - c0) + 0.5 * np.linalg.norm(R[2, :3] - a0))

        return min(sols[:2], key=dist)
    return sols[0]


#: gate of the prior-pose association [px]: odometry drift over a blind stretch moves the
#: projected pattern by tens of pixels; a dot pattern's spacing is larger
LOCALIZE_GATE_PX = 40.0
#: final association gate after the first pose [px] (detections are sub-pixel)
LOCALIZE_REFINE_GATE_PX = 3.0


def localize_points(P_t, det_uv, camera, prior_cTt=None, max_reproj_px: float = 1.0):
    """Pose of a known point target from unlabelled detections, without a permutation search.

    Parameters
    ----------
    P_t : array_like, (K, 3)
        The target's points in its frame (coplanar: ``z_t = 0``; x right, y up on the target).
    det_uv : array_like, (N, 2)
        Detected points [px] (blobs; may include clutter, may miss some).
    camera : Camera
    prior_cTt : ndarray (4, 4), optional
        Predicted pose (e.g. from odometry).
    max_reproj_px : float
        Accept only a pose whose RMS reprojection error is below this [px].

    Returns
    -------
    (PoseSolution, assignment (K,) int, -1 where unmatched) or (None, None)

    Notes
    -----
    Association, cheapest first: (1) with a prior, project the target and assign detections
    by optimal assignment within ``LOCALIZE_GATE_PX``; (2) otherwise (or if that fails), register
    the target's planar layout (seen head-on: x right, y down in the image) among the detections
    with :func:`register_points` (a similarity limited to ±45° of roll, refined as an affine
    map); then PnP on the associated points, one re-association within
    ``LOCALIZE_REFINE_GATE_PX`` of the reprojection, and PnP again. O(N² K) for step 2.
    """
    P = np.asarray(P_t, float).reshape(-1, 3)
    D = np.asarray(det_uv, float).reshape(-1, 2)
    K = len(P)
    if K < 4 or len(D) < 4:
        return None, None
    guesses = []
    if prior_cTt is not None:
        uv, Z = camera.project(P @ prior_cTt[:3, :3].T + prior_cTt[:3, 3])
        if (Z > 0).all():
            guesses.append((uv, LOCALIZE_GATE_PX))
    layout = np.column_stack([P[:, 0], -P[:, 1]])  # head-on view: image v grows downwards
    span = np.ptp(layout, axis=0).max()
    if span > 0:
        # express the layout in pixels of a similar size to the detections (scale is free anyway)
        scale = max(np.ptp(D, axis=0).max(), 1.0) / span
        pred = register_points(layout * scale, D, gate_px=max(6.0, 0.15 * np.ptp(D, axis=0).max() / max(K, 1)))
        if pred is not None:
            guesses.append((pred, 0.5 * _min_spacing(pred)))
    for uv_pred, gate in guesses:
        assign = _assign(uv_pred, D, gate)
        ok = assign >= 0
        if ok.sum() < 4:
            continue
        sol = pose_from_points(P[ok], D[assign[ok]], camera, prior_cTt)
        if sol is None:
            continue
        uv_sol, _ = camera.project(P @ sol.cTt[:3, :3].T + sol.cTt[:3, 3])
        assign = _assign(uv_sol, D, LOCALIZE_REFINE_GATE_PX)
        ok = assign >= 0
        if ok.sum() < 4:
            continue
        sol = pose_from_points(P[ok], D[assign[ok]], camera, sol.cTt)
        if sol is not None and sol.reproj_px < max_reproj_px:
            return sol, assign
    return None, None


def _min_spacing(uv) -> float:
    d = np.linalg.norm(uv[:, None] - uv[None], axis=2)
    d[np.diag_indices(len(uv))] = np.inf
    return float(d.min()) if len(uv) > 1 else np.inf


def _assign(uv_pred, det_uv, gate_px: float):
    """Optimal assignment of detections to predicted points within ``gate_px``; (K,) index or -1."""
    d = np.linalg.norm(uv_pred[:, None, :] - det_uv[None, :, :], axis=2)
    big = 1e6
    cost = np.where(d < gate_px, d, big)
    r, c = linear_sum_assignment(cost)
    out = np.full(len(uv_pred), -1)
    keep = cost[r, c] < big
    out[r[keep]] = c[keep]
    return out
