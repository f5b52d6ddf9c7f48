r"""KLT point tracking (pyramidal Lucas–Kanade) with a forward–backward check.

Each tracked point keeps its slot (id) for the life of the tracker: a point that fails the
forward–backward check, leaves the image or has a poor match is flagged invalid and stays
lost until :meth:`KLTTracker.reseed` gives it a new position (e.g. from a re-detection).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ._image import as_gray

__all__ = ["KLTTracker", "TrackState"]

_SUBPIX_CRIT = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)


@dataclass(frozen=True, eq=False)
class TrackState:
    """Tracked points after one frame.

    Attributes
    ----------
    uv_px : ndarray (N, 2)
        Positions [px]; NaN where lost.
    valid : ndarray (N,) bool
    fb_error_px : ndarray (N,)
        Forward–backward error [px] (NaN where not tracked).
    """

    uv_px: np.ndarray
    valid: np.ndarray
    fb_error_px: np.ndarray

    @property
    def n_valid(self) -> int:
        return int(self.valid.sum())


class KLTTracker:
    """Track a fixed list of points from frame to frame.

    Parameters
    ----------
    win_px : int
        LK window size [px].
    levels : int
        Pyramid levels above the base.
    fb_max_px : float
        Maximum forward–backward error [px] for a point to stay valid.
    min_eig : float
        LK minimum eigenvalue threshold (texture gate).
    margin_px : float
        Points closer than this to the border are lost.
    redetect_fraction : float
        :attr:`needs_redetect` is True once fewer than this fraction of points are valid.
    """

    def __init__(
        self,
        *,
        win_px: int = 21,
        levels: int = 3,
        fb_max_px: float = 0.5,
        min_eig: float = 1e-3,
        margin_px: float = 3.0,
        redetect_fraction: float = 0.5,
    ):
        self.win = (int(win_px), int(win_px))
        self.levels = int(levels)
        self.fb_max = float(fb_max_px)
        self.min_eig = float(min_eig)
        self.margin = float(margin_px)
        self.redetect_fraction = float(redetect_fraction)
        self._crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        self._prev: np.ndarray | None = None
        self._uv = np.zeros((0, 2))
        self._valid = np.zeros(0, bool)

    def start(self, image, uv_px) -> TrackState:
        """Start tracking ``uv_px`` (N, 2) [px] in ``image`` (NaN rows start lost)."""
        self._prev = as_gray(image)
        uv = np.asarray(uv_px, float).reshape(-1, 2).copy()
        self._valid = np.isfinite(uv).all(axis=1)
        self._uv = uv
        return TrackState(uv.copy(), self._valid.copy(), np.where(self._valid, 0.0, np.nan))

    @staticmethod
    def good_features(image, max_points: int = 200, quality: float = 0.01, min_dist_px: float = 8.0, mask=None):
        """Shi–Tomasi corners (N, 2) [px], sub-pixel refined: seeds for tracking."""
        gray = as_gray(image)
        pts = cv2.goodFeaturesToTrack(gray, max_points, quality, min_dist_px, mask=mask)
        if pts is None:
            return np.zeros((0, 2))
        pts = cv2.cornerSubPix(gray, pts.astype(np.float32), (5, 5), (-1, -1), _SUBPIX_CRIT)
        return pts.reshape(-1, 2).astype(float)

    @property
    def needs_redetect(self) -> bool:
        """True when fewer than ``redetect_fraction`` of the points are valid."""
        n = len(self._valid)
        return n == 0 or self._valid.sum() < self.redetect_fraction * n

    def reseed(self, uv_px, which=None) -> None:
        """Give lost points new positions (from a re-detection) for the *current* frame.

        Parameters
        ----------
        uv_px : ndarray (N, 2) or (len(which), 2)
            Positions [px] (NaN = still lost).
        which : ndarray of int or bool (N,), optional
            Slots to overwrite (default: all currently lost slots take ``uv_px[slot]``).
        """
        uv = np.asarray(uv_px, float).reshape(-1, 2)
        if which is None:
            if len(uv) != len(self._uv):
                raise ValueError(f"uv_px: expected {len(self._uv)} rows, got {len(uv)}")
            slots = np.nonzero(~self._valid)[0]
            new = uv[slots]
        else:
            slots = np.arange(len(self._uv))[np.asarray(which)]
            new = uv if len(uv) == len(slots) else uv[slots]
        ok = np.isfinite(new).all(axis=1)
        self._uv[slots[ok]] = new[ok]
        self._valid[slots[ok]] = True

    def track(self, image) -> TrackState:
        """Track all valid points into ``image``; lost points are flagged, never dropped."""
        if self._prev is None:
            raise ValueError("KLTTracker.track: call start(image, uv_px) first")
        gray = as_gray(image)
        if gray.shape != self._prev.shape:
            raise ValueError(f"image: expected shape {self._prev.shape}, got {gray.shape}")
        n = len(self._uv)
        fb = np.full(n, np.nan)
        idx = np.nonzero(self._valid)[0]
        if len(idx):
            p0 = self._uv[idx].astype(np.float32).reshape(-1, 1, 2)
            p1, st1, _ = cv2.calcOpticalFlowPyrLK(
                self._prev,
                gray,
                p0,
                None,
                winSize=self.win,
                maxLevel=self.levels,
                criteria=self._crit,
                minEigThreshold=self.min_eig,
            )
            p0b, st2, _ = cv2.calcOpticalFlowPyrLK(
                gray,
                self._prev,
                p1,
                None,
                winSize=self.win,
                maxLevel=self.levels,
                criteria=self._crit,
                minEigThreshold=self.min_eig,
            )
            p1 = p1.reshape(-1, 2).astype(float)
            e = np.linalg.norm(p0b.reshape(-1, 2) - p0.reshape(-1, 2), axis=1)
            H, W = gray.shape
            ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (e <= self.fb_max)
            ok &= (p1[:, 0] >= self.margin) & (p1[:, 1] >= self.margin)
            ok &= (p1[:, 0] <= W - 1 - self.margin) & (p1[:, 1] <= H - 1 - self.margin)
            fb[idx] = e
            self._uv[idx[ok]] = p1[ok]
            self._uv[idx[~ok]] = np.nan
            self._valid[idx[~ok]] = False
        self._prev = gray
        return TrackState(self._uv.copy(), self._valid.copy(), fb)
