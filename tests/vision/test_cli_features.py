"""``vservo features``: JSON keys per CLI.md, --reference matches, --annotate, exit 2 on bad files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

import vservo.vision as V
from tests.vision._synth import CAM, ellipses, tag_image
from vservo.servo.app.cli import main


@pytest.fixture()
def files(tmp_path):
    cam = V.save_camera(CAM, tmp_path / "cam.yaml")
    dst = np.array([[200, 150], [420, 170], [430, 360], [190, 340]], float)
    dots = ellipses([[80.2, 60.7], [560.5, 420.3]], (6, 6)).astype(float) / 210.0  # 1 off the dots
    img = np.round(tag_image(dst, marker_id=5) * dots).astype(np.uint8)  # product keeps edges linear
    ref = tag_image(dst + [6.0, -4.0], marker_id=5)
    p_img, p_ref = tmp_path / "img.png", tmp_path / "ref.png"
    cv2.imwrite(str(p_img), img)
    cv2.imwrite(str(p_ref), ref)
    return tmp_path, str(cam), str(p_img), str(p_ref), dst


def test_features_tags_json_with_reference_and_annotation(files, capsys):
    tmp, cam, img, ref, dst = files
    ann = tmp / "ann.png"
    rc = main(
        ["features", img, "--camera", cam, "--kind", "tags", "--reference", ref, "--json", "--annotate", str(ann)]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert {"points", "lines", "regions", "matches"} <= set(out)
    assert [p["id"] for p in out["points"]] == ["tag5:0", "tag5:1", "tag5:2", "tag5:3"]
    assert np.allclose([p["uv_px"] for p in out["points"]], dst, atol=0.1)
    assert len(out["matches"]) == 4
    m0 = out["matches"][0]
    assert np.allclose(np.subtract(m0["ref_uv_px"], m0["uv_px"]), [6.0, -4.0], atol=0.1)
    assert cv2.imread(str(ann)).shape == (480, 640, 3)


@pytest.mark.parametrize("kind", ["dots", "lines", "regions", "keypoints"])
def test_features_other_kinds(files, capsys, kind):
    tmp, cam, img, ref, dst = files
    assert main(["features", img, "--camera", cam, "--kind", kind, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    key = {"dots": "points", "lines": "lines", "regions": "regions", "keypoints": "points"}[kind]
    assert len(out[key]) > 0
    if kind == "dots":
        uv = np.array([p["uv_px"] for p in out["points"]])
        assert np.min(np.linalg.norm(uv - [80.2, 60.7], axis=1)) < 0.05
    if kind == "lines":
        assert all(-np.pi <= ln["theta"] < np.pi for ln in out["lines"])


def test_features_bad_files_exit_2(files, capsys, tmp_path):
    _, cam, img, ref, _ = files
    assert main(["features", str(tmp_path / "missing.png"), "--camera", cam]) == 2
    assert "missing.png" in capsys.readouterr().err
    (tmp_path / "junk.png").write_text("not an image")
    assert main(["features", str(tmp_path / "junk.png"), "--camera", cam]) == 2
    assert "not a readable image" in capsys.readouterr().err
    assert main(["features", img, "--camera", img]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "img.png" in err
