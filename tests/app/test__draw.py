"""Overlay text of run videos: legible under the installed OpenCV (4 or 5), never overprinted."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vservo.servo.app._draw import BOX_KEEP, FONT, annotate, label

TEXTS = ["step 12  err 3.41 px  margin 0.82", "v +0.123 m/s  w -4.5 deg/s"]


def _glyphs(shape, text, org, scale, thickness):
    """The string's own pixels, drawn alone (white on black) by the installed OpenCV: a mask."""
    g = np.zeros(shape[:2], np.uint8)
    cv2.putText(g, text, org, FONT, scale, 255, thickness, cv2.LINE_AA)
    return g


@pytest.mark.parametrize("background", [0, 90, 200, 255])
def test_overlay_text_is_its_glyphs_on_a_plain_box(background):
    """In each text box: the glyph pixels are bright, everything else is the darkened background.

    This is what overprinting breaks: OpenCV 5 draws thick text wider than thin text, so the
    former dark outline (thickness 3 under thickness 1) put dark glyphs beside the white ones.
    """
    img = np.full((120, 420, 3), background, np.uint8)
    out = annotate(img, lines=TEXTS, status="partial")
    y = 18
    for text in TEXTS:
        org = (8, y)
        box = label(np.zeros_like(img), text, org, 0.5, (255, 255, 255))
        y = box[3] + cv2.getTextSize(text, FONT, 0.5, 1)[0][1] + 4
        x0, y0, x1, y1 = box
        g = _glyphs(img.shape, text, org, 0.5, 1)[y0:y1, x0:x1]
        roi = out[y0:y1, x0:x1].astype(float)
        core = g > 200
        assert core.sum() > 50 * len(text) / 10  # the text is there
        assert roi[core].min() >= 200, f"{text!r}: glyph pixels not bright under OpenCV {cv2.__version__}"
        halo = cv2.dilate((g > 0).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        rest = roi[~halo]
        # the rest of the box is exactly the darkened background: nothing else printed there
        assert set(np.unique(rest).astype(int)) == {int(background * BOX_KEEP)}, (text, np.unique(rest)[:10])


def test_label_box_holds_the_text_at_any_thickness():
    for thickness in (1, 2, 3):
        img = np.full((60, 300, 3), 128, np.uint8)
        x0, y0, x1, y1 = label(img, "PARTIAL 123", (10, 35), 0.6, (0, 215, 255), thickness)
        g = _glyphs(img.shape, "PARTIAL 123", (10, 35), 0.6, thickness)
        ys, xs = np.nonzero(g)
        assert xs.min() >= x0 and xs.max() < x1 and ys.min() >= y0 and ys.max() < y1
