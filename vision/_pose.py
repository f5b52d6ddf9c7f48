r"""Pose from image features: PnP on known target geometry, and plane homographies.

PnP returns ``cTt`` (target in camera, OpenCV camera frame) with every solution the solver
offers and its RMS reprojection error: IPPE (planar, incl. the square-tag variant) has a
two-fold ambiguity that matters for small or fronto-parallel tags; the caller can keep the
best one, compare the ratio of errors, or disambiguate over time.

Homography between the reference (desired) image and the current image, pixels
:math:`p \sim G\,p^*` and, in normalized coordinates,

.. math:: H = K^{-1} G K = R + \frac{t}{d^*} n^{*T}

with :math:`R, t` the pose of the reference camera in the current camera (``cTcd``: a point
:math:`X = R X^* + t`), :math:`n^*` the plane's unit normal in the reference camera frame and
:math:`d^* > 0` its distance, :math:`n^{*T} X^* = d^*` for points of the plane (so
:math:`n^*` points from the camera towards the plane; the target's front-face normal is
:math:`-n^*`). ``cv2.decomposeHomographyMat`` gives up to four (R, t/d*, n*) solutions; the
physical ones put the plane's points in front of both cameras; a known normal picks the one.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "PoseSolution",
    "PnPResult",
    "solve_pnp",
    "solve_pnp_tag",
    "tag_object_points",
    "HomographySolution",
    "estimate_homography",
    "decompose_homography",
]


@dataclass(frozen=True, eq=False)
class PoseSolution:
    """One PnP solution: ``cTt`` (4, 4) and its RMS reprojection error ``reproj_px`` [px]."""

    cTt: np.ndarray
    reproj_px: float


@dataclass(frozen=True)
class PnPResult:
    """PnP solutions sorted by reprojection error (best first).

    Attributes
    ----------
    solutions : tuple of PoseSolution
        All solutions (IPPE: 2; EPnP/iterative: 1).
    """

    solutions: tuple

    @property
    def cTt(self) -> np.ndarray:
        """Best pose (4, 4)."""
        return self.solutions[0].cTt

    @property
    def reproj_px(self) -> float:
        return self.solutions[0].reproj_px

    @property
    def ambiguity(self) -> float:
        """Ratio best / second-best reprojection error (near 1: ambiguous), 0 with one solution."""
        if len(self.solutions) < 2:
            return 0.0
        return float(self.solutions[0].reproj_px / max(self.solutions[1].reproj_px, 1e-12))


def tag_object_points(size_m: float) -> np.ndarray:
    """Tag corners in the tag frame (4, 3) [m]: TL, TR, BR, BL, x right, y up, z out of the face."""
    s = size_m / 2.0
    return np.array([[-s, s, 0.0], [s, s, 0.0], [s, -s, 0.0], [-s, -s, 0.0]])


def _to_T(rvec, tvec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, float).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, float).reshape(3)
    return T


def _rms(P_t, uv, rvec, tvec, camera) -> float:
    proj, _ = cv2.projectPoints(P_t, rvec, tvec, camera.K, np.array(camera.dist or (0.0,) * 4))
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - uv) ** 2, axis=1))))


_METHODS = {
    "epnp": cv2.SOLVEPNP_EPNP,
    "iterative": cv2.SOLVEPNP_ITERATIVE,
    "sqpnp": cv2.SOLVEPNP_SQPNP,
    "ippe": cv2.SOLVEPNP_IPPE,
    "ippe_square": cv2.SOLVEPNP_IPPE_SQUARE,
}


def solve_pnp(P_t, uv_px, camera, method: str = "epnp", refine: bool = True) -> PnPResult:
    """Pose of a target with known geometry from its image points.

    Parameters
    ----------
    P_t : ndarray (N, 3)
        Points in the target frame [m] (N >= 4; N >= 6 for non-planar EPnP robustness).
    uv_px : ndarray (N, 2)
        Their image positions [px].
    camera : Camera
        Intrinsics (and distortion).
    method : {"epnp", "iterative", "sqpnp", "ippe", "ippe_square"}
        Solver; ``ippe*`` need planar points (z_t = 0) and return two solutions.
    refine : bool
        Levenberg–Marquardt refinement of each solution (reprojection error).

    Returns
    -------
    PnPResult
    """
    P = np.asarray(P_t, float).reshape(-1, 3)
    uv = np.asarray(uv_px, float).reshape(-1, 2)
    if len(P) != len(uv):
        raise ValueError(f"P_t, uv_px: expected the same number of points, got {len(P)} and {len(uv)}")
    if len(P) < 4:
        raise ValueError(f"P_t: expected at least 4 points, got {len(P)}")
    if not (np.isfinite(P).all() and np.isfinite(uv).all()):
        raise ValueError("P_t, uv_px: expected finite values (drop invalid features first)")
    if method not in _METHODS:
        raise ValueError(f"method: expected one of {sorted(_METHODS)}, got {method!r}")
    dist = np.array(camera.dist or (0.0,) * 4)
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(P, uv, camera.K, dist, flags=_METHODS[method])
    sols = []
    for r, t in zip(rvecs, tvecs):
        r, t = np.asarray(r, float).copy(), np.asarray(t, float).copy()
        if refine and method not in ("iterative",):
            r, t = cv2.solvePnPRefineLM(P, uv, camera.K, dist, r, t)
        sols.append(PoseSolution(_to_T(r, t), _rms(P, uv, r, t, camera)))
    if not sols:
        raise ValueError("solve_pnp: no solution (degenerate points)")
    sols.sort(key=lambda s: s.reproj_px)
    return PnPResult(tuple(sols))


def solve_pnp_tag(corners_px, size_m: float, camera, refine: bool = True) -> PnPResult:
    """Pose ``cTt`` of a square tag from its 4 corners (TL, TR, BR, BL) with IPPE_SQUARE.

    Both IPPE solutions are returned with their reprojection errors; ``size_m`` is the side of
    the black square [m]. The tag frame: origin at the centre, x right, y up, z out of the face.
    """
    if not size_m > 0:
        raise ValueError(f"size_m: expected a tag size > 0 m, got {size_m!r}")
    c = np.asarray(corners_px, float)
    if c.shape not in ((4, 2), (1, 4, 2)):
        raise ValueError(f"corners_px: expected shape (4, 2), got {c.shape}")
    return solve_pnp(tag_object_points(size_m), c.reshape(4, 2), camera, "ippe_square", refine)


#: ECC iterations at most: from a keypoint homography (corners within ~1 px) the rendered poster
#: views of the approach converge in 10-40
ECC_ITERATIONS = 60
#: ECC stops when the warp's update is below this (its own parameter units, ~px for the translation)
ECC_EPS = 1e-6
#: lowest correlation accepted: a true alignment of the rendered poster measured 0.986-0.995 (lit,
#: 0.15-1 m before the goal); a warp that slid onto other texture correlates far lower
ECC_MIN_CORRELATION = 0.9
#: template border left out of the alignment [px of the reduced template]: along the target's
#: edges the image mixes in its surroundings (bilinear), which biased the warp inwards (measured
#: on an exact synthetic warp: corners 0.12-0.22 px off with the border, 0.002-0.014 px without 3 px)
ECC_BORDER_PX = 3
#: largest move of a template corner from the initial homography [px]: the keypoint homography is
#: within ~2 px there (measured up to 1.9 px), so a larger move is a slide, not a refinement
ECC_MAX_MOVE_PX = 4.0


def refine_homography(template, image, H0, *, iterations: int = ECC_ITERATIONS, eps: float = ECC_EPS):
    r"""Sub-pixel homography of a planar textured target by image alignment (ECC).

    Starts from ``H0`` (``uv ~ H0 @ template_uv``, e.g. the RANSAC homography of matched
    keypoints) and maximizes the enhanced correlation coefficient between the template and the
    image warped onto it (Evangelidis & Psarakis 2008, ``cv2.findTransformECC``): every pixel of
    the target's texture counts, not only keypoints, and the correlation is invariant to the
    target's gain and offset (lighting). The template is first reduced (area average) to about
    the size it has in the image, so that both carry the same detail, and its border
    (:data:`ECC_BORDER_PX`) is left out, where the image mixes in the target's surroundings. Parts
    of the template outside the image are left out too.

    Measured on the rendered poster (12 views 0.15-1 m before the goal): the ORB keypoints'
    homography has its corners 0.64 px off the truth (median; 1.9 px worst), this one 0.03 px
    (0.08 px); the camera pose from it is 10x more accurate across the line of sight.

    Parameters
    ----------
    template : ndarray (h, w) or (h, w, 3|4), uint8
        The target's texture (pixels ``template_uv``).
    image : ndarray (H, W) or (H, W, 3|4), uint8
        The current image.
    H0 : ndarray (3, 3)
        Initial homography template px -> image px.

    Returns
    -------
    (H, rho) : (ndarray (3, 3) or None, float)
        The refined homography (normalized ``H[2, 2] = 1``) and the correlation; ``H`` is None
        when ECC fails, correlates below :data:`ECC_MIN_CORRELATION` or moves a template corner
        more than :data:`ECC_MAX_MOVE_PX` from ``H0``.
    """
    from ._image import as_gray

    T = as_gray(template, "template").astype(np.float32)
    img = as_gray(image).astype(np.float32)
    H0 = np.asarray(H0, float)
    if H0.shape != (3, 3) or not np.isfinite(H0).all():
        raise ValueError(f"H0: expected a finite (3, 3) homography, got shape {H0.shape}")
    h, w = T.shape
    # scale of H0 at the template's centre (its Jacobian's determinant) -> the template's size
    c = np.array([w / 2.0, h / 2.0, 1.0])
    p = H0 @ c
    J = np.empty((2, 2))
    for k in range(2):
        q = H0 @ (c + np.eye(3)[k])
        J[:, k] = q[:2] / q[2] - p[:2] / p[2]
    s = min(float(np.sqrt(abs(np.linalg.det(J)))), 1.0)
    ws, hs = max(round(w * s), 16), max(round(h * s), 16)
    sx, sy = ws / w, hs / h
    # template px -> reduced px, pixel centres kept (cv2.resize's convention)
    S = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    Ts = T if (ws, hs) == (w, h) else cv2.resize(T, (ws, hs), interpolation=cv2.INTER_AREA)
    b = ECC_BORDER_PX
    Ts = np.ascontiguousarray(Ts[b : hs - b, b : ws - b])
    S = np.array([[1.0, 0.0, -b], [0.0, 1.0, -b], [0.0, 0.0, 1.0]]) @ S  # template px -> cropped px
    Hs = H0 @ np.linalg.inv(S)
    Hs = (Hs / Hs[2, 2]).astype(np.float32)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, int(iterations), float(eps))
    try:
        rho, Hs = cv2.findTransformECC(Ts, img, Hs, cv2.MOTION_HOMOGRAPHY, crit, None, 1)
    except cv2.error:  # did not converge, or no overlap left
        return None, 0.0
    H = Hs.astype(float) @ S
    H /= H[2, 2]
    corners = np.array([[[0.0, 0.0], [w - 1.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]]])
    move = np.hypot(*(cv2.perspectiveTransform(corners, H) - cv2.perspectiveTransform(corners, H0))[0].T).max()
    if not (rho >= ECC_MIN_CORRELATION and move <= ECC_MAX_MOVE_PX):
        return None, float(rho)
    return H, float(rho)


def estimate_homography(ref_uv_px, uv_px, ransac_px: float = 2.0):
    """Homography ``G`` (3, 3) with ``uv ~ G ref_uv`` (pixels) by RANSAC.

    Returns ``(G, inliers (N,) bool)``; ``G`` is None with fewer than 4 consistent points.
    """
    a = np.asarray(ref_uv_px, float).reshape(-1, 2)
    b = np.asarray(uv_px, float).reshape(-1, 2)
    if len(a) != len(b):
        raise ValueError(f"ref_uv_px, uv_px: expected the same number of points, got {len(a)} and {len(b)}")
    if len(a) < 4:
        return None, np.zeros(len(a), bool)
    G, inl = cv2.findHomography(a, b, cv2.RANSAC if len(a) > 4 else 0, ransac_px)
    if G is None:
        return None, np.zeros(len(a), bool)
    return G, inl.ravel().astype(bool)


@dataclass(frozen=True, eq=False)
class HomographySolution:
    """One decomposition of a plane homography.

    Attributes
    ----------
    R : ndarray (3, 3)
        Rotation of the reference camera in the current one (``cRcd``).
    t_over_d : ndarray (3,)
        Translation ``ctcd / d*`` (unitless).
    n_ref : ndarray (3,)
        Plane unit normal in the reference camera frame, pointing from the camera to the plane.
    score : float
        Fraction of points in front of both cameras.
    """

    R: np.ndarray
    t_over_d: np.ndarray
    n_ref: np.ndarray
    score: float

    def cTcd(self, d_star: float = 1.0) -> np.ndarray:
        """Pose (4, 4) of the reference camera in the current camera, scaled by ``d_star`` [m]."""
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.t_over_d * d_star
        return T


def decompose_homography(G, camera, ref_uv_px=None, n_ref_hint=None) -> list[HomographySolution]:
    """Physical solutions of a plane homography, best first.

    Parameters
    ----------
    G : ndarray (3, 3)
        Pixel homography, ``uv ~ G ref_uv``.
    camera : Camera
        Intrinsics (both images taken by the same camera).
    ref_uv_px : ndarray (N, 2), optional
        Reference-image points of the plane: solutions that put them behind either camera are
        removed (the remaining ambiguity is two-fold in general).
    n_ref_hint : ndarray (3,), optional
        Known plane normal in the reference camera frame (either sign): the solutions are sorted
        by ``|n_ref . hint|``, so the first one is the physical solution.

    Returns
    -------
    list of HomographySolution
        Best first; without points or hint the order is OpenCV's, of all four.
    """
    G = np.asarray(G, float)
    if G.shape != (3, 3) or not np.isfinite(G).all():
        raise ValueError(f"G: expected a finite (3, 3) homography, got shape {G.shape}")
    K = camera.K
    _, Rs, ts, ns = cv2.decomposeHomographyMat(G, K)
    sols = []
    m = None
    if ref_uv_px is not None and len(ref_uv_px):
        xy = camera.pixel_to_normalized(ref_uv_px)
        m = np.column_stack([xy, np.ones(len(xy))])
    for R, t, n in zip(Rs, ts, ns):
        R, t, n = np.asarray(R, float), np.asarray(t, float).ravel(), np.asarray(n, float).ravel()
        score = 1.0
        if m is not None:
            in_ref = m @ n > 0  # Z* = d* / (n . m) > 0
            Hn = R + np.outer(t, n)
            in_cur = (m @ Hn.T)[:, 2] > 0  # Z / Z* = (H m)_z > 0
            score = float(np.mean(in_ref & in_cur))
        sols.append(HomographySolution(R, t, n, score))
    if m is not None:
        best = max(s.score for s in sols)
        sols = [s for s in sols if s.score >= best - 1e-9 and s.score > 0.5]
    if n_ref_hint is not None:
        h = np.asarray(n_ref_hint, float).ravel()
        h = h / np.linalg.norm(h)
        sols.sort(key=lambda s: -abs(float(s.n_ref @ h)))
    return sols
