r"""Photometric visual servoing: the image itself as the feature (Collewet & Marchand 2011).

``s = I(x)`` at every (sub-sampled) pixel ``x`` of a region of interest (ROI) fixed in the
image; the desired ``s* = I*(x)`` at the same pixels of the reference image. With the
brightness-constancy assumption (Lambertian scene, constant lighting),
:math:`I(x(t), t) = \mathrm{const}` along a scene point's image, so

.. math:: L_I = -(\nabla I_x\, L_x + \nabla I_y\, L_y)

per pixel, with ``L_x, L_y`` the two rows of the point interaction at that pixel (depth from the
target plane, :math:`1/Z = A x + B y + C`) and :math:`\nabla I` the image gradient in normalized
coordinates (``dI/dx = f_x dI/du``).

What makes it practical (measured in ``tests/servo/test_luminance.py`` and the README):

- the ROI: the pixels inside the target at the desired pose, shrunk by a margin, sub-sampled
  by ``step_px`` (thousands of rows, not the whole image);
- the Levenberg-Marquardt-like law of Collewet & Marchand,
  :math:`v = -\lambda (H + \mu\,\mathrm{diag}(H))^{-1} L^{*T} e`, ``H = L^{*T} L^*`` at the
  desired image (constant, computed once);
- coarse-to-fine: the images are blurred (Gaussian, ``sigma_px``) so the cost is smoother and
  its basin wider; the law starts on the most blurred level and moves to the next when the
  error stops decreasing.

A planar textured target is imaged exactly, without GL, by warping its texture with the plane
homography (:func:`texture_homography`, :func:`warp_texture`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vservo.vision import SE3, Camera, Mat, Vec

from ._features import point_interaction

__all__ = [
    "LuminanceFeature",
    "luminance_feature",
    "image_gradients",
    "roi_pixels",
    "texture_homography",
    "warp_texture",
    "PhotometricLaw",
    "PhotometricState",
]


@dataclass(frozen=True, eq=False)
class LuminanceFeature:
    r"""Luminance at K pixels: ``s = I`` (K,) [grey levels], ``L_I = -(I_x L_x + I_y L_y)`` (K, 6).

    Attributes
    ----------
    I : ndarray, (K,)
        Intensities at the ROI pixels.
    Ix, Iy : ndarray, (K,)
        Gradients :math:`\partial I/\partial x`, :math:`\partial I/\partial y` in normalized
        coordinates [grey levels per unit of x].
    x, y : ndarray, (K,)
        Normalized coordinates of the pixels.
    Z : ndarray, (K,)
        Depths [m] of the scene at those pixels.
    """

    I: Vec
    Ix: Vec
    Iy: Vec
    x: Vec
    y: Vec
    Z: Vec

    def __post_init__(self) -> None:
        arrs = [np.asarray(getattr(self, k), dtype=float).reshape(-1) for k in ("I", "Ix", "Iy", "x", "y", "Z")]
        K = arrs[0].size
        for k, a in zip(("I", "Ix", "Iy", "x", "y", "Z"), arrs):
            if a.size != K:
                raise ValueError(f"LuminanceFeature.{k}: expected {K} values, got {a.size}")
            object.__setattr__(self, k, a)
        if K == 0:
            raise ValueError("LuminanceFeature: empty region of interest")
        if not np.all(arrs[5] > 0):
            raise ValueError("LuminanceFeature.Z: depths must be > 0 m")

    @property
    def dim(self) -> int:
        return int(self.I.size)

    def value(self) -> Vec:
        return self.I

    def interaction(self) -> Mat:
        Lp = point_interaction(self.x, self.y, self.Z)
        return -(self.Ix[:, None] * Lp[0::2] + self.Iy[:, None] * Lp[1::2])

    def error(self, desired: LuminanceFeature) -> Vec:
        if desired.I.size != self.I.size:
            raise ValueError(f"desired: expected {self.I.size} pixels, got {desired.I.size}")
        return self.I - desired.I


def image_gradients(gray, sigma_px: float = 0.0) -> tuple[Mat, Mat, Mat]:
    """Smoothed image and its pixel gradients ``dI/du``, ``dI/dv`` (central differences).

    Parameters
    ----------
    gray : ndarray, (H, W)
        Grey image (any numeric type; used as float).
    sigma_px : float
        Gaussian blur [px] applied first (0: none).

    Returns
    -------
    I, Iu, Iv : ndarray, (H, W) float64
    """
    g = np.asarray(gray, dtype=np.float64)
    if g.ndim != 2:
        raise ValueError(f"gray: expected a 2D image, got shape {g.shape}")
    if sigma_px > 0:
        g = np.asarray(cv2.GaussianBlur(g, (0, 0), sigma_px, borderType=cv2.BORDER_REPLICATE), dtype=np.float64)
    Iu = np.empty_like(g)
    Iv = np.empty_like(g)
    Iu[:, 1:-1] = 0.5 * (g[:, 2:] - g[:, :-2])
    Iu[:, 0] = g[:, 1] - g[:, 0]
    Iu[:, -1] = g[:, -1] - g[:, -2]
    Iv[1:-1] = 0.5 * (g[2:] - g[:-2])
    Iv[0] = g[1] - g[0]
    Iv[-1] = g[-1] - g[-2]
    return g, Iu, Iv


def roi_pixels(mask, step_px: int = 1, margin_px: int = 0) -> Mat:
    """Pixel coordinates ``uv_px`` (K, 2) of a ROI mask, shrunk by ``margin_px``, every ``step_px``."""
    m = np.asarray(mask).astype(np.uint8)
    if m.ndim != 2:
        raise ValueError(f"mask: expected a 2D mask, got shape {m.shape}")
    if margin_px > 0:
        m = np.asarray(cv2.erode(m, np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8)), dtype=np.uint8)
    sub = np.zeros_like(m)
    sub[::step_px, ::step_px] = m[::step_px, ::step_px]
    v, u = np.nonzero(sub)
    return np.column_stack([u, v]).astype(float)


def luminance_feature(
    gray, camera: Camera, uv_px, plane_ABC=None, Z=None, sigma_px: float = 0.0, grads=None
) -> LuminanceFeature:
    r"""Luminance feature at the integer pixels ``uv_px`` (K, 2) of ``gray`` (H, W).

    Depth from the target plane ``plane_ABC`` (:math:`1/Z = A x + B y + C`, camera frame) or a
    constant / per-pixel ``Z`` [m]. ``grads`` = ``image_gradients(gray, sigma_px)`` if already
    computed.
    """
    if (plane_ABC is None) == (Z is None):
        raise ValueError("luminance_feature: give exactly one of plane_ABC or Z")
    I, Iu, Iv = image_gradients(gray, sigma_px) if grads is None else grads
    uv = np.asarray(uv_px, dtype=float).reshape(-1, 2)
    ui, vi = uv[:, 0].astype(int), uv[:, 1].astype(int)
    xy = camera.pixel_to_normalized(uv)
    if plane_ABC is not None:
        A, B, C = (float(v) for v in np.asarray(plane_ABC, dtype=float).reshape(3))
        inv_z = A * xy[:, 0] + B * xy[:, 1] + C
        Zs = 1.0 / np.where(inv_z > 1e-9, inv_z, 1e-9)
    else:
        Zs = np.broadcast_to(np.asarray(Z, dtype=float), (len(uv),))
    return LuminanceFeature(
        I[vi, ui], Iu[vi, ui] * camera.fx, Iv[vi, ui] * camera.fy, xy[:, 0], xy[:, 1], np.array(Zs, dtype=float)
    )


def texture_homography(camera: Camera, cTt: SE3, texture_shape, width: float, height: float) -> Mat:
    r"""Homography (3, 3) from texture pixels to image pixels for a planar textured target.

    The texture (``texture_shape`` = (h, w)) covers ``width`` x ``height`` [m] of the target
    plane ``z_t = 0`` centred on the target origin, x right, y up, texture row 0 at the top
    (as ``scenes.Poster``: pixel centre ``(u + ½, v + ½)``). ``H = K [r1 r2 t] S``.
    """
    h, w = int(texture_shape[0]), int(texture_shape[1])
    S = np.array(
        [[width / w, 0.0, width / (2 * w) - width / 2], [0.0, -height / h, height / 2 - height / (2 * h)], [0, 0, 1]]
    )
    cTt = np.asarray(cTt, dtype=float)
    M = np.column_stack([cTt[:3, 0], cTt[:3, 1], cTt[:3, 3]])
    return camera.K @ M @ S


def warp_texture(texture, H, size, background: float = 128.0) -> Mat:
    """The exact image (float, (height, width)) of a planar texture through the homography ``H``.

    Bilinear resampling of the texture (grey, float); pixels outside it get ``background``.
    ``size`` = (width, height) of the image [px].
    """
    tex = np.asarray(texture, dtype=np.float32)
    if tex.ndim == 3:
        tex = np.asarray(cv2.cvtColor(tex, cv2.COLOR_RGB2GRAY), dtype=np.float32)
    return cv2.warpPerspective(
        tex,
        np.asarray(H, dtype=np.float64),
        (int(size[0]), int(size[1])),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=float(background),
    ).astype(np.float64)


@dataclass(frozen=True)
class PhotometricState:
    """What :class:`PhotometricLaw` carries from one step to the next.

    ``level`` index into ``sigmas_px``; ``mu`` the current damping; ``history`` the RMS errors
    of the current level (grey levels per pixel).
    """

    level: int = 0
    mu: float = math.nan
    history: tuple[float, ...] = ()


@dataclass(frozen=True)
class PhotometricLaw:
    r"""Photometric law (Collewet & Marchand 2011) with coarse-to-fine levels and adaptive damping.

    .. math:: \dot q = -\lambda\,(H + \mu\,\mathrm{diag}(H))^{-1} J^T e,\qquad H = J^T J,\quad
              J = \hat L_I\,{}^cJ_q

    ``L_from="mean"`` uses :math:`\hat L_I = 	frac12(L_I + L_I^*)` (the ESM-like choice of
    Collewet & Marchand's follow-ups; it measured 8/8 convergences from 10 cm / 10° on the poster
    against 5/8 for ``"desired"``, see the README). ``mu`` adapts as in Levenberg-Marquardt:
    ×``mu_down`` after a step that lowered the error, ×``mu_up`` after one that raised it, so
    the law is a damped gradient far away and Gauss-Newton close in (a fixed small μ diverged
    on 3/8 starts, a fixed large one crawled along the tx/ry valley).

    Coarse to fine: both images are blurred by ``sigmas_px[level]``; the law moves to the next
    level when the level's RMS error is below ``level_rms`` or has fallen by less than
    ``stall_ratio`` over ``stall_steps`` steps. The stop test belongs to the caller and is made
    on the last level only (:meth:`on_last_level`).
    """

    gain: float = 1.0
    L_from: str = "mean"
    mu0: float = 0.1
    mu_down: float = 0.6
    mu_up: float = 4.0
    mu_max: float = 1.0
    sigmas_px: tuple[float, ...] = (24.0, 12.0, 6.0, 3.0, 1.0)
    level_rms: float = 0.02
    stall_ratio: float = 0.1
    stall_steps: int = 5

    def __post_init__(self) -> None:
        if not self.gain > 0 or self.mu0 < 0 or not self.sigmas_px:
            raise ValueError(
                f"PhotometricLaw: expected gain > 0, mu0 >= 0, >= 1 level, got {self.gain}, {self.mu0}, {self.sigmas_px}"
            )
        if self.L_from not in ("mean", "desired", "current"):
            raise ValueError(f"L_from: expected 'mean', 'desired' or 'current', got {self.L_from!r}")

    def sigma(self, state: PhotometricState) -> float:
        """Blur [px] of the state's level."""
        return float(self.sigmas_px[state.level])

    def on_last_level(self, state: PhotometricState) -> bool:
        return state.level == len(self.sigmas_px) - 1

    def __call__(
        self, s: LuminanceFeature, s_star: LuminanceFeature, cJq=None, state: PhotometricState | None = None
    ) -> tuple[Vec, float, float, PhotometricState]:
        """One step: ``(q_dot (M,), rms, margin, next_state)``.

        ``s`` and ``s_star`` must be measured at ``self.sigma(state)``. ``rms`` = |e|/sqrt(K)
        [grey levels]; ``margin`` the smallest eigenvalue of sym(Ĵ⁺ J) (J with the current L).
        """
        st = PhotometricState(0, self.mu0) if state is None else state
        mu = self.mu0 if math.isnan(st.mu) else st.mu
        e = s.error(s_star)
        rms = float(np.linalg.norm(e) / math.sqrt(e.size))
        if st.history:
            mu = mu * self.mu_down if rms < st.history[-1] else min(mu * self.mu_up + 1e-3, self.mu_max)
        L = s.interaction()
        if self.L_from == "mean":
            Lh = 0.5 * (L + s_star.interaction())
        elif self.L_from == "desired":
            Lh = s_star.interaction()
        else:
            Lh = L
        Jq = np.eye(6) if cJq is None else np.asarray(cJq, dtype=float)
        J, Jh = L @ Jq, Lh @ Jq
        H = Jh.T @ Jh
        G = np.linalg.solve(H + mu * np.diag(np.diag(H)), Jh.T)
        q = -self.gain * (G @ e)
        P = G @ J
        margin = float(np.linalg.eigvalsh(0.5 * (P + P.T))[0])
        hist = st.history + (rms,)
        n = self.stall_steps
        stalled = len(hist) > n and hist[-1] > (1.0 - self.stall_ratio) * hist[-1 - n]
        if not self.on_last_level(st) and (rms < self.level_rms or stalled):
            nxt = PhotometricState(st.level + 1, mu, ())
        else:
            nxt = PhotometricState(st.level, mu, hist)
        return q, rms, margin, nxt
