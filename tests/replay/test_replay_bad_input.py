"""Bad input: one line and exit 2 before anything is written, or a per-frame status; never a traceback."""

from __future__ import annotations

import json

import cv2
import numpy as np
from _replaytools import read_rows, summary, vservo, write_pngs


def _run(tmp_path, input_path, sample, *extra, camera=True, config=True, reference=None):
    args = [
        "replay",
        input_path,
        "--reference",
        reference or sample / "reference.png",
        "--out",
        tmp_path / "out",
        "--no-video",
        "--no-plots",
        "--json",
    ]
    if camera:
        args += ["--camera", camera if camera is not True else sample / "camera.yaml"]
    if config:
        args += ["--config", sample / "config.toml"]
    return vservo(*args, *extra)


def _bad(tmp_path, *needles, **kw):
    rc, out, err = _run(tmp_path, **kw)
    assert rc == 2, err
    assert json.loads(out)["error"]["code"] == 2  # CLI.md: with --json, one error object on stdout
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("libpng")]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], lines[0]
    assert not (tmp_path / "out").exists()  # validated before anything is written
    return lines[0]


def test_missing_input(tmp_path, sample):
    _bad(tmp_path, "no-such.mp4", "no such file", input_path=tmp_path / "no-such.mp4", sample=sample)


def test_unreadable_video_file(tmp_path, sample):
    p = tmp_path / "broken.mp4"
    p.write_bytes(np.random.default_rng(1).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    _bad(tmp_path, "broken.mp4", input_path=p, sample=sample)
    q = tmp_path / "notes.txt"
    q.write_text("not a video\n")
    _bad(tmp_path, "notes.txt", input_path=q, sample=sample)


def test_unreadable_bag_file(tmp_path, sample):
    p = tmp_path / "broken.bag"
    p.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 100)
    _bad(tmp_path, "broken.bag", "ROS bag", input_path=p, sample=sample)


def test_folder_without_images(tmp_path, sample):
    d = tmp_path / "empty"
    d.mkdir()
    (d / "readme.txt").write_text("no images here")
    _bad(tmp_path, "no images", input_path=d, sample=sample)


def test_folder_of_only_corrupt_images(tmp_path, sample):
    d = tmp_path / "bad"
    d.mkdir()
    for j in range(3):
        (d / f"f{j}.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 20)
    _bad(tmp_path, "no frame could be decoded", input_path=d, sample=sample)


def test_calibration_size_differs_from_frames(tmp_path, sample, frames_dir):
    from vservo.vision import load_camera, save_camera

    small = load_camera(sample / "camera.yaml").scaled(320, 240)
    save_camera(small, tmp_path / "small.yaml")
    line = _bad(tmp_path, "320x240", "640x480", input_path=frames_dir, sample=sample, camera=tmp_path / "small.yaml")
    assert "calibration" in line
    # frames smaller than calibration and reference
    d = write_pngs(tmp_path / "half", [np.zeros((240, 320, 3), np.uint8)] * 2)
    _bad(tmp_path, "320x240", "640x480", input_path=d, sample=sample)


def test_reference_without_features(tmp_path, sample, frames_dir):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640, 3), 200, np.uint8))
    _bad(tmp_path, "--reference", "dots", input_path=frames_dir, sample=sample, reference=blank)
    _bad(tmp_path, "--reference", "--features", input_path=frames_dir, sample=sample, reference=blank, config=False)


def test_unreadable_reference_calibration_and_config(tmp_path, sample, frames_dir):
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not a png")
    _bad(tmp_path, "--reference", "junk.png", input_path=frames_dir, sample=sample, reference=junk)
    _bad(tmp_path, "nope.yaml", input_path=frames_dir, sample=sample, camera=tmp_path / "nope.yaml")
    bad_cam = tmp_path / "cam.yaml"
    bad_cam.write_text("image_width: 640\nimage_height: 480\n")
    _bad(tmp_path, "cam.yaml", "camera_matrix", input_path=frames_dir, sample=sample, camera=bad_cam)
    cfg = tmp_path / "config.toml"
    cfg.write_text("[servo\nscheme = 1\n")
    rc, _, err = vservo(
        "replay",
        frames_dir,
        "--reference",
        sample / "reference.png",
        "--camera",
        sample / "camera.yaml",
        "--config",
        cfg,
        "--out",
        tmp_path / "out",
        "--json",
    )
    assert rc == 2 and "config.toml" in err and "TOML" in err and "Traceback" not in err
    cfg.write_text("[servo]\nscheme = 'bogus'\n")
    rc, _, err = vservo(
        "replay",
        frames_dir,
        "--reference",
        sample / "reference.png",
        "--camera",
        sample / "camera.yaml",
        "--config",
        cfg,
        "--out",
        tmp_path / "out",
        "--json",
    )
    assert rc == 2 and "scheme" in err and "bogus" in err and "Traceback" not in err


def test_no_calibration_at_all_and_conflicting_options(tmp_path, sample, frames_dir):
    _bad(tmp_path, "--camera", input_path=frames_dir, sample=sample, camera=False, config=False)
    rc, _, err = _run(tmp_path, frames_dir, sample, "--features", "tags")
    assert rc == 2 and "--features" in err
    rc, _, err = _run(tmp_path, frames_dir, sample, "--depth", "2")
    assert rc == 2 and "--depth" in err
    rc, _, err = _run(tmp_path, frames_dir, sample, "--depth", "-1", config=False)
    assert rc == 2 and "--depth" in err
    rc, _, err = _run(tmp_path, frames_dir, sample, "--topic", "/x")
    assert rc == 2 and "--topic" in err


def test_frames_of_changing_size_are_unreadable_and_do_not_advance_the_state(
    tmp_path, sample, sample_frames, folder_replay
):
    frames = list(sample_frames[:8])
    odd = cv2.resize(frames[3], (320, 240), interpolation=cv2.INTER_AREA)
    d = write_pngs(tmp_path / "mixed", frames[:3] + [odd] + frames[3:])
    rc, _, err = _run(tmp_path, d, sample)
    assert rc == 0, err
    rows = read_rows(tmp_path / "out" / "log.csv")
    assert [r["frame"] for r in rows] == [str(i) for i in range(9)]
    assert [r["status"] for r in rows] == ["ok"] * 3 + ["unreadable"] + ["ok"] * 5
    assert "320x240" in rows[3]["detail"] and rows[3]["v"] == "nan"
    base = read_rows(folder_replay / "log.csv")[:8]
    # the frames after the odd one continue exactly as if it were not there (state not advanced)
    assert [r["v"] for r in rows[:3] + rows[4:]] == [r["v"] for r in base]
    assert [r["omega"] for r in rows[:3] + rows[4:]] == [r["omega"] for r in base]
    s = summary(tmp_path / "out")
    assert (s["frames"], s["frames_ok"], s["frames_unreadable"]) == (9, 8, 1)
    assert s["unreadable_frames"][0]["source"] == "frame_000003.png"


def test_truncated_png_in_the_middle(tmp_path, sample, sample_frames):
    d = write_pngs(tmp_path / "trunc", sample_frames[:7])
    p = d / "frame_000004.png"
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    (d / "frame_000005.png").write_bytes(b"")  # and an empty file
    rc, _, err = _run(tmp_path, d, sample)
    assert rc == 0, err
    assert "Traceback" not in err
    rows = read_rows(tmp_path / "out" / "log.csv")
    assert [r["source"] for r in rows] == [f"frame_{j:06d}.png" for j in range(7)]
    assert [r["status"] for r in rows] == ["ok"] * 4 + ["unreadable"] * 2 + ["ok"]
    assert "truncated" in rows[4]["detail"] and "empty" in rows[5]["detail"]


def test_first_frame_corrupt_is_unreadable_not_fatal(tmp_path, sample, sample_frames):
    d = write_pngs(tmp_path / "first", sample_frames[:3])
    (d / "frame_000000.png").write_bytes(b"garbage")
    rc, _, err = _run(tmp_path, d, sample)
    assert rc == 0, err
    rows = read_rows(tmp_path / "out" / "log.csv")
    assert [r["status"] for r in rows] == ["unreadable", "ok", "ok"]


def test_target_out_of_view_is_lost_not_a_crash(tmp_path, sample, sample_frames):
    grey = np.full_like(sample_frames[0], 128)
    d = write_pngs(tmp_path / "lost", list(sample_frames[:3]) + [grey] * 2 + list(sample_frames[3:5]))
    rc, _, err = _run(tmp_path, d, sample)
    assert rc == 0, err
    rows = read_rows(tmp_path / "out" / "log.csv")
    assert [r["status"] for r in rows] == ["ok"] * 3 + ["lost"] * 2 + ["ok"] * 2
    assert rows[3]["v"] == rows[3]["omega"] == "0.0"  # the robot holds still
    assert summary(tmp_path / "out")["frames_lost"] == 2
