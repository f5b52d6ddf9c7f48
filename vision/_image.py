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
            raise ValueError(
                f"{name}: expected 1, 3 or 4 channels, got {image.shape[2]} (shape {image.shape})"
            )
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
