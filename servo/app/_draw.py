"""Overlays on camera frames: current and desired features, predictions, error, phase, command."""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = ["annotate", "label"]

GREEN, RED, YELLOW, CYAN, WHITE, MAGENTA = (
    (60, 200, 60),
    (40, 40, 230),
    (0, 215, 255),
    (230, 200, 40),
    (255, 255, 255),
    (200, 60, 200),
)


def _pt(p):
    return int(round(float(p[0]) * 4)), int(round(float(p[1]) * 4))


def annotate(
    bgr: np.ndarray,
    *,
    measurement=None,
    reference=None,
    predicted_uv_px=None,
    lines: list[str] | None = None,
    status: str = "",
    max_points: int = 80,
) -> np.ndarray:
    """Copy of ``bgr`` with features drawn (sub-pixel, anti-aliased).

    Desired positions: magenta rings; current: green crosses (yellow when near the border weight);
    predicted positions of lost features: red rings; error vectors current -> desired: cyan.
    Text lines top-left, each on a darkened box (:func:`label`). Lines features are drawn as infinite lines (desired dashed-magenta,
    current green).
    """
    out = np.ascontiguousarray(bgr.copy())
    h, w = out.shape[:2]
    sh = 2  # 2 fractional bits for sub-pixel drawing
    if measurement is not None and reference is not None:
        kind = measurement.kind
        if kind in ("points", "regions"):
            n = len(measurement)
            step = max(1, n // max_points)
            for k in range(0, n, step):
                if reference.valid[k]:
                    cv2.circle(out, _pt(reference.uv_px[k]), 6 * 4, MAGENTA, 1, cv2.LINE_AA, sh)
                if measurement.valid[k]:
                    c = _pt(measurement.uv_px[k])
                    cv2.drawMarker(out, (c[0] // 4, c[1] // 4), GREEN, cv2.MARKER_CROSS, 10, 1, cv2.LINE_AA)
                    if reference.valid[k]:
                        cv2.line(out, c, _pt(reference.uv_px[k]), CYAN, 1, cv2.LINE_AA, sh)
                elif predicted_uv_px is not None and np.isfinite(predicted_uv_px[k]).all():
                    p = predicted_uv_px[k]
                    if -1e4 < p[0] < 1e4 and -1e4 < p[1] < 1e4:
                        cv2.circle(out, _pt(p), 8 * 4, RED, 1, cv2.LINE_AA, sh)
        elif kind == "lines":
            cam = measurement.extra.get("camera")
            for meas, color in ((reference, MAGENTA), (measurement, GREEN)):
                ends = meas.extra.get("endpoints_px")
                if ends is None:
                    continue
                for k in range(len(meas)):
                    if meas.valid[k] and k < len(ends) and np.isfinite(ends[k]).all():
                        a, b = ends[k]
                        d = (b - a) / max(np.linalg.norm(b - a), 1e-9)
                        a2, b2 = a - d * 2000, b + d * 2000
                        ok, p, q = cv2.clipLine((0, 0, w, h), tuple(int(v) for v in a2), tuple(int(v) for v in b2))
                        if ok:
                            cv2.line(out, p, q, color, 1, cv2.LINE_AA)
            _ = cam
    y = 18
    for text in lines or []:
        box = label(out, text, (8, y), 0.5, WHITE)
        (_, th), _ = cv2.getTextSize(text, FONT, 0.5, 1)
        y = box[3] + th + BOX_PAD_PX + 1  # the next box starts below this one
    if status and status != "ok":
        color = YELLOW if status == "partial" else RED
        label(out, status.upper(), (w - 110, 22), 0.6, color, 2)
    return out


FONT = cv2.FONT_HERSHEY_SIMPLEX
#: the text's box keeps this fraction of the image under it: dark enough for white text on
#: any frame, light enough to see what is behind
BOX_KEEP = 0.35
BOX_PAD_PX = 3


def label(img: np.ndarray, text: str, org, scale: float, color, thickness: int = 1) -> tuple[int, int, int, int]:
    """Draw ``text`` at ``org`` (baseline left, px) once, on a darkened box, in place.

    No outline: OpenCV 5's text grows wider with the thickness (OpenCV 4's does not), so the
    classic thick dark outline drawn under thin text overprints it there. The box is sized by
    ``cv2.getTextSize`` at the same thickness, so it fits under either version.

    Returns
    -------
    (x0, y0, x1, y1) : the box drawn, clipped to the image [px].
    """
    (tw, th), base = cv2.getTextSize(text, FONT, scale, thickness)
    x, y = int(org[0]), int(org[1])
    h, w = img.shape[:2]
    x0, y0 = max(0, x - BOX_PAD_PX), max(0, y - th - BOX_PAD_PX)
    x1, y1 = min(w, x + tw + BOX_PAD_PX), min(h, y + base + BOX_PAD_PX)
    if x1 > x0 and y1 > y0:
        roi = img[y0:y1, x0:x1]
        roi[:] = (roi.astype(np.float32) * BOX_KEEP).astype(img.dtype)
    cv2.putText(img, text, (x, y), FONT, scale, color, thickness, cv2.LINE_AA)
    return x0, y0, x1, y1


def fmt_cmd(v: float, omega: float) -> str:
    return f"v {v:+.3f} m/s  w {math.degrees(omega):+.1f} deg/s"
