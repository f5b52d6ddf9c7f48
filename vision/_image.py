r"""Image validation at the boundary of every extractor.

Images are numpy arrays: ``(H, W)`` grey or ``(H, W, 3)`` colour (RGB order, as the renderer
gives; the CLI converts OpenCV's BGR to RGB on reading) or ``(H, W, 4)`` RGBA, dtype ``uint8``.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["as_gray", "check_image"]


def check_image(image, name: str = "image") -> np.ndarray:
    """Validate an image and return it as a C-contiguous ``uint8`` array.

    Parameters
    ----------
    image : ndarray, (H, W), (H, W, 1), (H, W, 3) or (H, W, 4), uint8
        Grey, RGB or RGBA image.
    name : str
        Argument name used in error messages.

    Returns
    -------
    ndarray, uint8
        The same pixels, C-contiguous ((H, W, 1) is squeezed to (H, W)).

    Raises
    ------
    TypeError
        ``image`` is not a numpy array.
    ValueError
        Empty image, dtype other than uint8, wrong number of dimensions or channels.
    """
    if not isinstance(image, np.ndarray):
        raise TypeError(f"{name}: expected a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise ValueError(f"{name}: empty image (shape {image.shape})")
    if image.dtype != np.uint8:
        raise ValueError(f"{name}: expected dtype uint8, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 2:
        pass
    elif image.ndim == 3:
        if image.shape[2] not in (3, 4):
            raise ValueError(f"{name}: expected 1, 3 or 4 channels, got {image.shape[2]} (shape {image.shape})")
    else:
        raise ValueError(f"{name}: expected shape (H, W) or (H, W, C), got {image.shape}")
    return np.ascontiguousarray(image)


def as_gray(image, name: str = "image") -> np.ndarray:
    """Validated grey-level ``uint8`` image (H, W) from grey, RGB or RGBA input.

    Colour images are taken as RGB(A) (Rec. 601 luma weights).
    """
    img = check_image(image, name)
    if img.ndim == 2:
        return img
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_RGBA2GRAY)
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def edge_offsets(
    gray: np.ndarray, P_px, nrm, half_px: float, step_px: float = 0.25, min_step: float = 15.0
) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel position of a dark-to-light step edge along profiles across it.

    For each point ``P_px[i]`` the grey level is sampled (bilinear) along ``nrm`` (pointing
    from the dark to the light side) over ``[-half_px, half_px]``; the edge is where the
    profile crosses the mid-level between its dark and light ends (unbiased for a symmetric
    blur and for area-sampled pixels), the crossing nearest the point.

    Parameters
    ----------
    gray : ndarray (H, W) uint8
    P_px : ndarray (n, 2)
        Points near the edge [px].
    nrm : ndarray (2,) or (n, 2)
        Unit normal(s), dark -> light.
    half_px : float
        Profile half-length [px] (must stay within the dark and light bands).
    step_px : float
        Sampling step along the profile [px].
    min_step : float
        Minimum light-minus-dark difference [grey levels] for a valid profile.

    Returns
    -------
    offset : ndarray (n,)
        Signed offset of the edge along ``nrm`` from each point [px] (NaN where invalid).
    ok : ndarray (n,) bool
    """
    P = np.asarray(P_px, float).reshape(-1, 2)
    n = np.broadcast_to(np.asarray(nrm, float).reshape(-1, 2), P.shape)
    s = np.arange(-half_px, half_px + 1e-9, step_px)
    pts = P[:, None, :] + s[None, :, None] * n[:, None, :]
    prof = cv2.remap(
        gray,
        pts[..., 0].astype(np.float32),
        pts[..., 1].astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(float)
    k = max(1, min(3, len(s) // 4))
    lo = prof[:, :k].mean(axis=1)
    hi = prof[:, -k:].mean(axis=1)
    mid = 0.5 * (lo + hi)
    above = prof > mid[:, None]
    ch = above[:, 1:] != above[:, :-1]
    score = np.where(ch, np.abs(s[:-1] + 0.5 * step_px)[None], np.inf)
    j = np.argmin(score, axis=1)
    rows = np.arange(len(P))
    p0, p1 = prof[rows, j] - mid, prof[rows, j + 1] - mid
    with np.errstate(divide="ignore", invalid="ignore"):
        off = s[j] + step_px * p0 / (p0 - p1)
    ok = ((hi - lo) > min_step) & ch.any(axis=1) & np.isfinite(off) & (np.abs(off) < half_px)
    off[~ok] = np.nan
    return off, ok


def fit_line_tls(E, w=None) -> tuple[np.ndarray, np.ndarray]:
    """Total-least-squares line through points ``E`` (n, 2): returns (centre (2,), unit normal (2,))."""
    E = np.asarray(E, float)
    w = np.ones(len(E)) if w is None else np.asarray(w, float)
    c = (w[:, None] * E).sum(axis=0) / w.sum()
    D = E - c
    S = (w[:, None, None] * D[:, :, None] * D[:, None, :]).sum(axis=0)
    _, vec = np.linalg.eigh(S)
    return c, vec[:, 0]
