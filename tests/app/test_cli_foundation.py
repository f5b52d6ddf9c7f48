"""`vservo scenes` and `vservo snapshot` per CLI.md."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from vservo.vision import load_camera


def _vservo(*args):
    return subprocess.run(
        [sys.executable, "-m", "vservo.servo.app.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_scenes_json():
    r = _vservo("scenes", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    names = {s["name"] for s in doc["scenes"]}
    assert {"default", "tags", "lines", "poster"} <= names
    for s in doc["scenes"]:
        assert len(s["goal"]) == 3 and len(s["start"]) == 3 and s["description"]


@pytest.mark.render
def test_snapshot_json_truth_and_camera(tmp_path):
    out = tmp_path / "img.png"
    cam = tmp_path / "cam.yaml"
    r = _vservo(
        "snapshot",
        "--scene",
        "default",
        "--pose",
        "2.0,0.05,3",
        "--out",
        str(out),
        "--size",
        "320x240",
        "--camera-out",
        str(cam),
        "--json",
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)  # stdout is exactly one JSON object
    assert (doc["width"], doc["height"]) == (320, 240)
    img = cv2.imread(str(out))
    assert img.shape == (240, 320, 3)
    K = np.array(doc["K"])
    np.testing.assert_allclose(load_camera(cam).K, K, atol=1e-9)
    ids = {p["id"] for p in doc["truth"]["points"]}
    assert {"tag0:0", "tag0:1", "tag0:2", "tag0:3", "dot0"} <= ids
    # the truth is where the picture is: dot pixels are dark
    for p in doc["truth"]["points"]:
        if p["id"].startswith("dot"):
            u, v = np.round(p["uv_px"]).astype(int)
            assert img[v, u].mean() < 60
    wTc = np.array(doc["wTc"])
    assert wTc.shape == (4, 4)
