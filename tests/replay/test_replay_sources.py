"""Frame sources: kinds, order, channel order (RGB out), times."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vservo.vision import FolderSource, InputError, VideoSource, open_source


def _color_image(h=48, w=64):
    img = np.zeros((h, w, 3), np.uint8)  # RGB: red left half, blue right half
    img[:, : w // 2] = (220, 10, 10)
    img[:, w // 2 :] = (10, 10, 220)
    return img


def test_folder_sorted_by_name_images_only_rgb_out(tmp_path):
    rgb = _color_image()
    for name in ("b.png", "a.jpg", "c.bmp"):
        cv2.imwrite(str(tmp_path / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "sub.png").mkdir()  # a folder named like an image is not a frame
    src = open_source(tmp_path, dt=0.1)
    assert isinstance(src, FolderSource) and src.length == 3
    frames = list(src)
    assert [f.source for f in frames] == ["a.jpg", "b.png", "c.bmp"]
    np.testing.assert_allclose([f.t for f in frames], [0.0, 0.1, 0.2], atol=1e-12)
    assert np.array_equal(frames[1].image, rgb)  # lossless PNG: exact, and in RGB order
    for img in (frames[0].image, frames[2].image):  # JPEG (lossy, away from the colour edge) and BMP: RGB order
        assert np.abs(img[24, [8, 56]].astype(int) - rgb[24, [8, 56]]).max() < 20


def test_video_rgb_order_and_index_times(tmp_path):
    rgb = _color_image()
    path = tmp_path / "v.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (64, 48))
    for _ in range(5):
        vw.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    vw.release()
    src = open_source(path)
    assert isinstance(src, VideoSource) and src.fps == pytest.approx(25.0)
    frames = list(src)
    src.close()
    assert len(frames) == 5
    np.testing.assert_allclose([f.t for f in frames], np.arange(5) / 25.0, atol=1e-12)
    assert frames[2].source == "0.080000"
    assert np.abs(frames[0].image[24, [8, 56]].astype(int) - rgb[24, [8, 56]]).max() < 20


def test_open_source_rejects_clearly(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        open_source(tmp_path / "missing.mkv")
    with pytest.raises(InputError, match="no images"):
        open_source(tmp_path)
    (tmp_path / "x.txt").write_text("x")
    with pytest.raises(InputError, match="cannot open as a video"):
        open_source(tmp_path / "x.txt")
    with pytest.raises(InputError, match="--topic"):
        cv2.imwrite(str(tmp_path / "a.png"), _color_image())
        open_source(tmp_path, topic="/camera/image")


def test_corrupt_video_frame_in_the_middle_is_unreadable(tmp_path):
    path = tmp_path / "c.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, (64, 48))
    for j in range(10):
        vw.write(np.full((48, 64, 3), j * 20, np.uint8))
    vw.release()
    data = bytearray(path.read_bytes())
    soi = [i for i in range(len(data) - 1) if data[i] == 0xFF and data[i + 1] == 0xD8]  # JPEG starts
    assert len(soi) == 10
    data[soi[5] : soi[5] + 200] = bytes(200)  # wipe frame 5's JPEG header
    path.write_bytes(bytes(data))
    frames = list(open_source(path))
    assert [f.index for f in frames] == list(range(10))
    assert [f.image is None for f in frames] == [False] * 5 + [True] + [False] * 4
    assert "decode" in frames[5].error
    assert [round(int(f.image[0, 0, 0]) / 20) for f in frames if f.image is not None] == [0, 1, 2, 3, 4, 6, 7, 8, 9]
