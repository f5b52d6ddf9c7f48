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

__all__ = ["KeypointMatcher", "KeypointMatches", "detect_keypoints"]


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


def detect_keypoints(image, method: str = "orb", n_features: int = 1000, mask=None):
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
    """

    ref_index: np.ndarray
    ref_uv_px: np.ndarray
    uv_px: np.ndarray
    distance: np.ndarray
    model: np.ndarray | None
    n_candidates: int

    def __len__(self) -> int:
        return len(self.ref_index)


class KeypointMatcher:
    """Reference keypoints computed once; :meth:`match` finds them in a current image.

    Parameters
    ----------
    reference : ndarray (H, W) or (H, W, 3|4), uint8
        Reference image.
    method : {"orb", "sift"}
        Detector/descriptor.
    n_features : int
        Keypoints per image.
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
        n_features: int = 1000,
        ratio: float = 0.8,
        model: str = "homography",
        ransac_px: float = 2.0,
        mask=None,
    ):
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
            Inliers (possibly none; never raises for a featureless image).
        """
        gray = as_gray(image)
        kps, desc = self._det.detectAndCompute(gray, mask)
        empty = KeypointMatches(np.zeros(0, int), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), None, 0)
        if desc is None or self.ref_desc is None or len(kps) < 2 or len(self.ref_desc) < 2:
            return empty
        uv = np.array([k.pt for k in kps], float)
        knn = self._bf.knnMatch(desc, self.ref_desc, k=2)  # query: current, train: reference
        q_l: list[int] = []
        t_l: list[int] = []
        d_l: list[float] = []
        for pair in knn:
            if len(pair) < 2:
                continue
            m0, m1 = pair
            if m0.distance < self.ratio * m1.distance:
                q_l.append(m0.queryIdx)
                t_l.append(m0.trainIdx)
                d_l.append(m0.distance)
        if not q_l:
            return empty
        q, t, dist = np.array(q_l), np.array(t_l), np.array(d_l, float)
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
                return KeypointMatches(np.zeros(0, int), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), None, n_cand)
            if self.model == "homography":
                model, inl = cv2.findHomography(
                    src, dst, cv2.USAC_MAGSAC, self.ransac_px, maxIters=2000, confidence=0.999
                )
            else:
                model, inl = cv2.findFundamentalMat(src, dst, cv2.USAC_MAGSAC, self.ransac_px, 0.999, 2000)
            if model is None or inl is None:
                return KeypointMatches(np.zeros(0, int), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), None, n_cand)
            model = np.asarray(model, float)[:3, :3]
            keep = inl.ravel().astype(bool)
            q, t, dist = q[keep], t[keep], dist[keep]
        order = np.argsort(t)
        return KeypointMatches(t[order], self.ref_uv_px[t[order]], uv[q[order]], dist[order], model, n_cand)
