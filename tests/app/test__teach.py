"""The approach's localization from the scene's known targets (``servo.app._teach``): a tag alone
against the tag with the dots seen beside it, the poster's keypoints against its aligned
homography, all against the renderer's true pose."""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pytest

pytestmark = pytest.mark.render


def _errors(scene, poses, targets_scene):
    from vservo.scenes import render
    from vservo.servo.app._teach import estimate_camera_pose
    from vservo.vision import inv_T

    out = []
    for q in poses:
        wTc = scene.rig.wTc(q)
        image = render(scene, wTc, scene.camera, depth=False).rgb
        est, how, reproj = estimate_camera_pose(image, scene.camera, targets_scene, {}, wTc)
        assert est is not None, f"no pose at q={q}"
        wTr = est @ inv_T(scene.rig.rTc)
        lateral_mm = abs(wTr[1, 3] - q[1]) * 1e3
        heading_deg = abs(math.degrees(math.atan2(wTr[1, 0], wTr[0, 0]) - q[2]))
        out.append((how, lateral_mm, heading_deg, reproj))
    return out


def test_dots_beside_the_tag_sharpen_the_pose():
    """Default scene, 16 poses of the final approach (0.75-1.5 m from the wall, ±6 cm, ±4°).

    Measured: the tag alone 5.9 mm median lateral error (34 mm worst), 0.33° median heading
    (1.9° worst); with the dots 1.3 mm (6.5 mm), 0.09° (0.30°), every pose fused."""
    from vservo.scenes import Dots, load_scene

    scene = load_scene("default")
    tag_only = replace(scene, targets=[t for t in scene.targets if not isinstance(t, Dots)])
    rng = np.random.default_rng(0)
    poses = [
        np.array([rng.uniform(1.5, 2.25), rng.uniform(-0.06, 0.06), math.radians(rng.uniform(-4, 4))])
        for _ in range(16)
    ]
    fused = _errors(scene, poses, scene)
    alone = _errors(scene, poses, tag_only)
    assert all(f[0] == "tags+dots" for f in fused), [f[0] for f in fused]
    assert all(a[0] == "tags" for a in alone)
    lat_f, lat_a = np.median([f[1] for f in fused]), np.median([a[1] for a in alone])
    head_f, head_a = np.median([f[2] for f in fused]), np.median([a[2] for a in alone])
    assert lat_f < 2.5 and lat_f < 0.5 * lat_a, (lat_f, lat_a)
    assert head_f < 0.15 and head_f < 0.5 * head_a, (head_f, head_a)
    assert max(f[2] for f in fused) < 0.5
    # the joint fit is kept only below its reprojection limit
    from vservo.servo.app._teach import FUSED_MAX_REPROJ_PX

    assert max(f[3] for f in fused) < FUSED_MAX_REPROJ_PX


def test_the_aligned_poster_homography_sharpens_the_pose(monkeypatch):
    """Poster scene, 12 poses of the approach (0.15-1.2 m before the goal, ±5 cm, ±5°): the pose
    from the homography refined by image alignment against the keypoints' own PnP (the fallback,
    reached here by refusing the alignment).

    Measured: keypoints alone 15.6 mm median lateral error (106 mm worst), 0.50° median heading
    (3.1° worst); aligned 1.4 mm (7.8 mm), 0.05° (0.22°)."""
    from vservo.scenes import load_scene
    from vservo.servo.app import _teach

    scene = load_scene("poster")
    rng = np.random.default_rng(11)
    g = np.asarray(scene.goal, float)
    poses = [
        g + np.array([-rng.uniform(0.15, 1.2), rng.uniform(-0.05, 0.05), math.radians(rng.uniform(-5, 5))])
        for _ in range(12)
    ]
    aligned = _errors(scene, poses, scene)
    monkeypatch.setattr(_teach, "refine_homography", lambda *a, **k: (None, 0.0))
    keypoints = _errors(scene, poses, scene)
    assert all(a[0] == "poster" for a in aligned + keypoints)
    lat_a, lat_k = np.median([a[1] for a in aligned]), np.median([k[1] for k in keypoints])
    assert lat_a < 3.0 and lat_a < 0.25 * lat_k, (lat_a, lat_k)
    assert max(a[1] for a in aligned) < max(k[1] for k in keypoints)
    head_a, head_k = np.median([a[2] for a in aligned]), np.median([k[2] for k in keypoints])
    assert head_a < 0.1 and head_a < 0.25 * head_k, (head_a, head_k)


def test_a_wrong_dot_association_falls_back_to_the_tag():
    """Dots moved 5 cm on the wall (the map is wrong): the joint fit does not hold, the tag's
    pose is returned unchanged."""
    from vservo.scenes import Dots, load_scene, render
    from vservo.servo.app._teach import estimate_camera_pose

    scene = load_scene("default")
    q = np.array([2.0, 0.01, math.radians(1.0)])
    wTc = scene.rig.wTc(q)
    image = render(scene, wTc, scene.camera, depth=False).rgb
    tag_only = replace(scene, targets=[t for t in scene.targets if not isinstance(t, Dots)])
    moved = []
    for t in scene.targets:
        if isinstance(t, Dots):
            t = copy.copy(t)
            t.wTt = t.wTt.copy()
            t.wTt[1, 3] += 0.05
        moved.append(t)
    wrong_map = replace(scene, targets=moved)
    est_tag, how_tag, _ = estimate_camera_pose(image, scene.camera, tag_only, {}, wTc)
    est, how, _ = estimate_camera_pose(image, scene.camera, wrong_map, {}, wTc)
    assert how_tag == "tags"
    assert how == "tags", how
    assert np.array_equal(est, est_tag)


def test_a_signal_that_comes_out_wrapped_still_ends_the_run_as_interrupted(tmp_path, monkeypatch):
    """SIGINT raised inside a PyOpenGL call leaves it as ``ctypes.ArgumentError`` (ctypes wraps
    what an argument conversion raises): the run still ends ``interrupted``, with its exit code
    130 from the CLI, a valid log and summary (seen once in the SIGINT test under load)."""
    import ctypes
    import json
    import os
    import signal
    import time

    from vservo.servo.app import _teach
    from vservo.servo.app.cli import main

    real_render = _teach.render  # the teach run's world renders through this name
    calls = [0]

    def render(*args, **kwargs):
        calls[0] += 1
        if calls[0] == 6:
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(5.0)  # the handler raises here
            except BaseException as exc:
                raise ctypes.ArgumentError("argument 1: KeyboardInterrupt") from exc
        return real_render(*args, **kwargs)

    monkeypatch.setattr(_teach, "render", render)
    out = tmp_path / "run"
    rc = main(["teach", "--scene", "default", "--out", str(out), "--no-video", "--max-steps", "50", "--json"])
    assert rc == 128 + signal.SIGINT
    s = json.loads((out / "summary.json").read_text())
    assert s["stop_rule"] == "interrupted" and s["interrupted"] is True and s["status"] == "done", s
    rows = (out / "log.csv").read_text().splitlines()
    assert len(rows) >= 2 and all(r.count(",") == rows[0].count(",") for r in rows)
