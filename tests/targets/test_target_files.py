"""Target files: the scene format's [[targets]] tables, read by the same parser; bad files and
bad ``teach --target`` input are exit 2 with a message naming the file and the field."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
from test_target_print import _vservo

from vservo.scenes import SceneError, load_scene, load_targets

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "data" / "sample"
DOCK = ROOT / "data" / "targets" / "dock.toml"


def test_target_file_and_scene_file_share_the_parser():
    """The dock file's tables, placed in the default scene's world, are the scene's targets."""
    dock = load_targets(DOCK)
    scene = load_scene("default")
    assert [t.name for t in dock.targets] == ["tag", "dots", "frame", "disk"]
    wTt = scene.target("tag").wTt  # the dock's frame is the tag's
    for t in dock.targets:
        s = scene.target(t.name)
        assert type(s) is type(t)
        P_file = np.array([wTt[:3, :3] @ P + wTt[:3, 3] for _, P in t.points]) if t.points else np.zeros((0, 3))
        np.testing.assert_allclose(P_file, np.array([P for _, P in s.points]).reshape(-1, 3), atol=1e-12)
        assert [ln[0] for ln in t.lines] == [ln[0] for ln in s.lines]
        for a, b in zip(t.lines, s.lines):
            np.testing.assert_allclose(wTt[:3, :3] @ a[1] + wTt[:3, 3], b[1], atol=1e-12)
            np.testing.assert_allclose(wTt[:3, :3] @ a[2] + wTt[:3, 3], b[2], atol=1e-12)
    assert dock.truth(np.eye(4), scene.camera)  # the same projection as Scene.truth


@pytest.mark.parametrize(
    "text, msg",
    [
        ('[[targets]]\ntype = "tag"\nid = 0\nsize = 0.1\nposition = [0, 0, 0]\nrpy_deg = [0, 0, 0]\ncolour = 1\n',
         "targets[0].colour: unknown field"),
        ('[[targets]]\ntype = "tag"\nid = 0\nsize = -0.1\nposition = [0, 0, 0]\nrpy_deg = [0, 0, 0]\n',
         "targets[0].size: expected a number > 0"),
        ('name = "x"\n', "expected at least one [[targets]] table"),
        ('goal = [0, 0, 0]\n[[targets]]\ntype = "disk"\nradius = 0.1\nposition = [0, 0, 0]\nrpy_deg = [0, 0, 0]\n',
         "goal: unknown field"),
        ("[[targets]\n", "not valid TOML"),
    ],
)  # fmt: skip
def test_bad_target_files_name_the_file_and_field(tmp_path, text, msg):
    p = tmp_path / "t.toml"
    p.write_text(text)
    with pytest.raises(SceneError, match=msg.replace("[", r"\[").replace("]", r"\]")) as e:
        load_targets(p)
    assert str(p) in str(e.value)


def test_teach_without_a_scene_writes_the_goal_folder(tmp_path):
    out = tmp_path / "goal"
    rc, stdout, err = _vservo(
        "teach", "--reference", SAMPLE / "reference.png", "--target", DOCK, "--camera", SAMPLE / "camera.yaml",
        "--features", "tags", "--out", out, "--json",
    )  # fmt: skip
    assert rc == 0, err
    import json

    d = json.loads(stdout)
    assert d["goal_dir"] == str(out) and d["features"] == "tags" and d["n_features"] == 4
    cTt = np.array(d["target_pose_in_camera"])
    # the tag faces the camera (z_t = -z_c) 0.6 m ahead, 12 cm to the right (the default scene)
    np.testing.assert_allclose(cTt[:3, 3], [0.12, -0.06, 0.6], atol=0.01)
    assert cTt[2, 2] < -0.999
    assert sorted(p.name for p in out.iterdir()) == ["camera.yaml", "config.toml", "reference.png", "target.toml"]
    doc = tomllib.loads((out / "config.toml").read_text())
    assert {"run", "camera", "servo", "model", "goal"} <= set(doc)
    assert [t.name for t in load_targets(out / "target.toml").targets] == ["tag", "dots", "frame", "disk"]


@pytest.mark.parametrize(
    "extra, msg",
    [
        (["--scene", "default"], "--scene: not with --target"),
        (["--camera", None], "needs --reference PHOTO and --camera"),
        (["--robot", "no_robot.toml"], "--robot no_robot.toml: no such file"),
    ],
)
def test_teach_target_bad_input_is_exit_2(tmp_path, extra, msg):
    args = {"--reference": SAMPLE / "reference.png", "--target": DOCK, "--camera": SAMPLE / "camera.yaml"}
    argv = []
    for k, v in args.items():
        if k in extra and extra[extra.index(k) + 1] is None:
            continue
        argv += [k, v]
    argv += [x for x in extra if x is not None and x not in args]
    rc, out, err = _vservo("teach", *argv, "--out", tmp_path / "g")
    assert rc == 2 and msg in err and "Traceback" not in err, err
    assert not (tmp_path / "g").exists()  # nothing written for bad input


def test_a_photo_without_the_target_is_exit_2(tmp_path):
    import cv2

    black = np.zeros((480, 640, 3), np.uint8)
    p = tmp_path / "black.png"
    cv2.imwrite(str(p), black)
    rc, _, err = _vservo(
        "teach", "--reference", p, "--target", DOCK, "--camera", SAMPLE / "camera.yaml", "--out", tmp_path / "g"
    )
    assert rc == 2 and "no known target of 'dock'" in err, err
    assert not (tmp_path / "g").exists()
