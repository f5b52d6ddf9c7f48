"""A JPEG cut short: libjpeg decodes what is there with a warning ("Premature end of JPEG file"),
and OpenCV builds with a tolerant decoder return the part (the issue saw one); THE image reader
checks the end marker itself, so every build refuses it with the same message."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vservo.vision import InputError, image_truncation, open_source, read_image


@pytest.fixture
def jpeg(tmp_path):
    img = np.random.default_rng(3).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    ok, enc = cv2.imencode(".jpg", img)
    assert ok
    return enc.tobytes()


@pytest.mark.parametrize("keep", [0.3, 0.5, 0.9, 0.999])
def test_cut_jpeg_is_refused_by_the_reader(tmp_path, jpeg, keep):
    p = tmp_path / "cut.jpg"
    p.write_bytes(jpeg[: int(len(jpeg) * keep)])
    assert image_truncation(p.read_bytes()).startswith("truncated JPEG")
    with pytest.raises(InputError, match="truncated JPEG"):
        read_image(p, "--reference")


def test_complete_images_pass_with_trailing_bytes(tmp_path, jpeg):
    assert image_truncation(jpeg) is None
    assert image_truncation(jpeg + b"\x00" * 16) is None  # padding after the end marker
    ok, png = cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))
    assert image_truncation(png.tobytes()) is None
    assert image_truncation(png.tobytes()[:-20]).startswith("truncated PNG")


def test_a_cut_frame_in_a_folder_is_unreadable_not_half_an_image(tmp_path, jpeg):
    d = tmp_path / "frames"
    d.mkdir()
    (d / "a.jpg").write_bytes(jpeg)
    (d / "b.jpg").write_bytes(jpeg[: len(jpeg) // 2])
    src = open_source(d, dt=0.1)
    frames = list(src)
    src.close()
    assert frames[0].image is not None and frames[1].image is None
    assert "truncated JPEG" in frames[1].error
