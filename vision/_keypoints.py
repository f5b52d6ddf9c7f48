r"""Natural keypoints (ORB, or SIFT) matched to a reference image, with ratio test and RANSAC.

This is what teach-by-showing uses on an arbitrary textured target: the reference image's
keypoints are computed once (:class:`KeypointMatcher`), every current frame is matched to them
(k = 2 nearest neighbours, Lowe's ratio test, mutual-best check), and a RANSAC model —
homography for a planar scene, fundamental matrix otherwise — keeps the geometrically
consistent inliers.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ._image import as_gray

__all__ = [
    "KeypointMatcher",
    "KeypointMatches",
    "detect_keypoints",
    "gate_reason",
    "KEYPOINT_BUDGET",
    "KEYPOINT_METHODS",
    "GATE_MIN_INLIERS",
    "GATE_MIN_RATIO",
]

#: keypoints per image, for every command (features, teach, replay): ORB's matches on real
#: pairs stop improving past ~1000 (more keypoints add weaker corners), and time grows with it.
KEYPOINT_BUDGET = 1000
KEYPOINT_METHODS = ("orb", "sift")

# The gate on a RANSAC result, below which the frame has no valid keypoints (status ``lost``).
# On two real, non-overlapping views RANSAC still returned 4-7 "inliers" out of 30-100 ratio-
# test candidates (ratio < 0.15); on overlapping real pairs we saw >= 40 inliers, ratio >= 0.3.
#: fewest RANSAC inliers accepted: a homography from 4 points fits any 4-7 random matches
GATE_MIN_INLIERS = 15
#: lowest inliers / candidates accepted
GATE_MIN_RATIO = 0.15
#: largest RMS transfer residual of the inliers, as a fraction of the RANSAC threshold: random
#: inliers spread uniformly inside the threshold disc (RMS ~0.71 of it), true ones concentrate
#: (MAGSAC++ inliers of true matches: RMS 0.5-1.0 px at a 2 px threshold on the real pairs)
GATE_MAX_RESIDUAL = 0.75
#: a homography must keep orientation and scale the image by at most this factor (either way)
GATE_MAX_SCALE = 6.0


def _make_detector(method: str, n_features: int):
    if method == "orb":
        return cv2.ORB_create(  # type: ignore[attr-defined]
            nfeatures=n_features, scaleFactor=1.2, nlevels=8, fastThreshold=10
        ), cv2.NORM_HAMMING
    if method == "sift":
        if not hasattr(cv2, "SIFT_create"):
            raise ValueError("method: 'sift' is not available in this OpenCV build")
        return cv2.SIFT_create(nfeatures=n_features), cv2.NORM_L2
    raise ValueError(f"method: expected 'orb' or 'sift', got {method!r}")


def detect_keypoints(image, method: str = "orb", n_features: int = KEYPOINT_BUDGET, mask=None):
    """Keypoints and descriptors: ``(uv_px (N, 2), descriptors (N, D), size_px (N,))``."""
    det, _ = _make_detector(method, n_features)
    gray = as_gray(image)
    kps, desc = det.detectAndCompute(gray, mask)
    if desc is None or not kps:
        D = 32 if method == "orb" else 128
        return np.zeros((0, 2)), np.zeros((0, D), np.uint8 if method == "orb" else np.float32), np.zeros(0)
    return np.array([k.pt for k in kps], float), desc, np.array([k.size for k in kps], float)


@dataclass(frozen=True, eq=False)
class KeypointMatches:
    """Inlier correspondences between the reference and the current image.

    Attributes
    ----------
    ref_index : ndarray (M,) int
        Index of the reference keypoint (into ``KeypointMatcher.ref_uv_px``).
    ref_uv_px : ndarray (M, 2)
        Reference image positions [px].
    uv_px : ndarray (M, 2)
        Current image positions [px].
    distance : ndarray (M,)
        Descriptor distance.
    model : ndarray (3, 3) or None
        RANSAC model: homography (``uv ~ H @ ref_uv``) or fundamental matrix
        (``uv^T F ref_uv = 0``); None when too few matches.
    n_candidates : int
        Matches that passed the ratio test (before RANSAC).
    n_inliers : int
        RANSAC inliers before the gate (= ``len(self)`` when accepted).
    residual_px : float
        RMS transfer (homography) or Sampson (fundamental) residual of the inliers [px], NaN
        without a model.
    accepted : bool
        The result passed the gate (:data:`GATE_MIN_INLIERS`, :data:`GATE_MIN_RATIO`,
        :data:`GATE_MAX_RESIDUAL`, a plausible model); when not, no correspondences are kept.
    reason : str
        Why the gate refused ("" when accepted).
    model_type : str
        "homography", "fundamental" or "none".
    """

    ref_index: np.ndarray
    ref_uv_px: np.ndarray
    uv_px: np.ndarray
    distance: np.ndarray
    model: np.ndarray | None
    n_candidates: int
    n_inliers: int = 0
    residual_px: float = float("nan")
    accepted: bool = True
    reason: str = ""
    model_type: str = "homography"

    def __len__(self) -> int:
        return len(self.ref_index)

    @property
    def inlier_ratio(self) -> float:
        """RANSAC inliers / ratio-test candidates (NaN without candidates)."""
        return self.n_inliers / self.n_candidates if self.n_candidates else float("nan")

    def summary(self) -> dict:
        """Plain-JSON view: candidates, inliers, ratio, residual, model, gate decision."""
        return {
            "candidates": int(self.n_candidates),
            "inliers": int(self.n_inliers),
            "inlier_ratio": float(self.inlier_ratio),
            "residual_px": float(self.residual_px),
            "model": None if self.model is None else {"type": self.model_type, "matrix": self.model.tolist()},
            "accepted": bool(self.accepted),
            "reason": self.reason,
        }


def _residual_px(model_type: str, model, src, dst) -> np.ndarray:
    """Per-match residual [px]: transfer error ``|dst - H src|`` or the Sampson distance."""
    if model is None or len(src) == 0:
        return np.zeros(0)
    P = np.column_stack([src, np.ones(len(src))])
    if model_type == "homography":
        q = P @ model.T
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.linalg.norm(q[:, :2] / q[:, 2:3] - dst, axis=1)
    Q = np.column_stack([dst, np.ones(len(dst))])
    Fx, Ftx = P @ model.T, Q @ model
    num = np.sum(Q * Fx, axis=1) ** 2
    den = Fx[:, 0] ** 2 + Fx[:, 1] ** 2 + Ftx[:, 0] ** 2 + Ftx[:, 1] ** 2
    return np.sqrt(num / np.maximum(den, 1e-300))


def gate_reason(model_type: str, model, n_candidates: int, n_inliers: int, residual_px: float, ransac_px: float) -> str:
    """Why a RANSAC result is refused ("" if it passes the gate). See the ``GATE_*`` constants."""
    if model_type != "none" and model is None:
        return "no model fitted"
    if n_inliers < GATE_MIN_INLIERS:
        return f"{n_inliers} inliers < {GATE_MIN_INLIERS}"
    ratio = n_inliers / max(n_candidates, 1)
    if ratio < GATE_MIN_RATIO:
        return f"inlier ratio {ratio:.2f} < {GATE_MIN_RATIO} ({n_inliers} of {n_candidates})"
    if model_type != "none" and not residual_px <= GATE_MAX_RESIDUAL * ransac_px:
        return f"inlier residual {residual_px:.2f} px > {GATE_MAX_RESIDUAL * ransac_px:.2f} px"
    if model_type == "homography":
        A = np.asarray(model, float)[:2, :2] / model[2, 2] if abs(model[2, 2]) > 1e-12 else None
        det = float(np.linalg.det(A)) if A is not None else float("nan")
        if not det > 0:
            return "homography flips or is degenerate (det <= 0)"
        if not 1.0 / GATE_MAX_SCALE**2 <= det <= GATE_MAX_SCALE**2:
            return f"homography scales the image by {np.sqrt(det):.2f} (beyond {GATE_MAX_SCALE}x)"
    return ""


class KeypointMatcher:
    """Reference keypoints computed once; :meth:`match` finds them in a current image.

    Parameters
    ----------
    reference : ndarray (H, W) or (H, W, 3|4), uint8
        Reference image.
    method : {"orb", "sift"}
        Detector/descriptor.
    n_features : int
        Keypoints per image (:data:`KEYPOINT_BUDGET`).
    ratio : float
        Lowe's ratio test threshold (best / second best distance).
    model : {"homography", "fundamental", "none"}
        RANSAC model.
    ransac_px : float
        RANSAC inlier threshold [px].
    mask : ndarray (H, W) uint8, optional
        Where to detect reference keypoints (non-zero), e.g. the target's region.
    """

    def __init__(
        self,
        reference,
        *,
        method: str = "orb",
        n_features: int = KEYPOINT_BUDGET,
        ratio: float = 0.8,
        model: str = "homography",
        ransac_px: float = 2.0,
        mask=None,
    ):
        if method not in KEYPOINT_METHODS:
            raise ValueError(f"method: expected one of {', '.join(KEYPOINT_METHODS)}, got {method!r}")
        if model not in ("homography", "fundamental", "none"):
            raise ValueError(f"model: expected 'homography', 'fundamental' or 'none', got {model!r}")
        if not 0 < ratio <= 1:
            raise ValueError(f"ratio: expected a value in (0, 1], got {ratio!r}")
        self.method, self.ratio, self.model, self.ransac_px = method, float(ratio), model, float(ransac_px)
        self._det, norm = _make_detector(method, n_features)
        self._bf = cv2.BFMatcher(norm, crossCheck=False)
        gray = as_gray(reference, "reference")
        kps, desc = self._det.detectAndCompute(gray, mask)
        self.ref_uv_px = np.array([k.pt for k in kps], float).reshape(-1, 2)
        self.ref_desc = desc
        self.ref_shape = gray.shape

    def __len__(self) -> int:
        return len(self.ref_uv_px)

    def ids(self) -> list[str]:
        """Feature ids ``"kp<k>"`` of the reference keypoints, (N_ref,)."""
        return [f"kp{k}" for k in range(len(self.ref_uv_px))]

    def match(self, image, mask=None) -> KeypointMatches:
        """Match a current image to the reference.

        Parameters
        ----------
        image : ndarray (H, W) or (H, W, 3|4), uint8
        mask : ndarray (H, W) uint8, optional
            Where to detect keypoints in the current image.

        Returns
        -------
        KeypointMatches
            Inliers (possibly none; never raises for a featureless image). A result that fails
        the gate (:func:`gate_reason`) has no correspondences, ``accepted = False`` and the
        reason; its candidate and inlier counts are kept.
        """
        gray = as_gray(image)
        kps, desc = self._det.detectAndCompute(gray, mask)
        if desc is None or self.ref_desc is None or len(kps) < 2 or len(self.ref_desc) < 2:
            return self._refused(
                0, 0, None, "no keypoints in the image" if desc is None or len(kps) < 2 else "no reference keypoints"
            )
        uv = np.array([k.pt for k in kps], float)
        knn = self._bf.knnMatch(desc, self.ref_desc, k=2)  # query: current, train: reference
        # the pairs' fields in one pass, then Lowe's ratio test on arrays (float64: the same
        # comparison as on the Python floats of the DMatch objects)
        pairs = [(a.queryIdx, a.trainIdx, a.distance, b.distance) for a, b in (p for p in knn if len(p) == 2)]
        if not pairs:
            return self._refused(0, 0, None, "no match passed the ratio test")
        cols = np.array(pairs, dtype=float)
        passed = cols[:, 2] < self.ratio * cols[:, 3]
        if not passed.any():
            return self._refused(0, 0, None, "no match passed the ratio test")
        q, t, dist = cols[passed, 0].astype(int), cols[passed, 1].astype(int), cols[passed, 2]
        # one current keypoint per reference keypoint: keep the best distance
        order = np.lexsort((dist, t))
        t_s = t[order]
        first = np.ones(len(order), bool)
        first[1:] = t_s[1:] != t_s[:-1]
        sel = order[first]
        q, t, dist = q[sel], t[sel], dist[sel]
        n_cand = len(q)
        src, dst = self.ref_uv_px[t], uv[q]
        model = None
        if self.model != "none":
            need = 4 if self.model == "homography" else 8
            if len(q) < need + 2:
                return self._refused(n_cand, 0, None, f"{n_cand} candidate matches, too few for a {self.model}")
            if self.model == "homography":
                model, inl = cv2.findHomography(
                    src, dst, cv2.USAC_MAGSAC, self.ransac_px, maxIters=2000, confidence=0.999
                )
            else:
                model, inl = cv2.findFundamentalMat(src, dst, cv2.USAC_MAGSAC, self.ransac_px, 0.999, 2000)
            if model is None or inl is None:
                return self._refused(n_cand, 0, None, "RANSAC found no model")
            model = np.asarray(model, float)[:3, :3]
            keep = inl.ravel().astype(bool)
            q, t, dist = q[keep], t[keep], dist[keep]
        res = _residual_px(self.model, model, self.ref_uv_px[t], uv[q])
        rms = float(np.sqrt(np.mean(res * res))) if len(res) else float("nan")
        why = gate_reason(self.model, model, n_cand, len(q), rms, self.ransac_px)
        if why:
            return self._refused(n_cand, len(q), model, why, rms)
        order = np.argsort(t)
        return KeypointMatches(
            t[order],
            self.ref_uv_px[t[order]],
            uv[q[order]],
            dist[order],
            model,
            n_cand,
            len(q),
            rms,
            True,
            "",
            self.model,
        )

    def _refused(self, n_cand: int, n_inl: int, model, reason: str, rms: float = float("nan")) -> KeypointMatches:
        """A result refused by the gate: no correspondences, the figures and the reason kept."""
        return KeypointMatches(
            np.zeros(0, int),
            np.zeros((0, 2)),
            np.zeros((0, 2)),
            np.zeros(0),
            model,
            n_cand,
            n_inl,
            rms,
            False,
            reason,
            self.model,
        )
