"""Teach by showing in rendered scenes: the scenario matrix, the run folder, bad input, SIGINT."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from vservo.servo.app import ACCEPT, MATRIX, XFAIL, row_robot, row_starts, servo_config_for

pytestmark = pytest.mark.render

DATA = Path(__file__).resolve().parents[2] / "data"


def _xfail(name, k):
    why = XFAIL.get((name, k))
    return [pytest.mark.xfail(strict=True, reason=why)] if why else []


#: the pixel threshold of each stop rule, from the run's configuration
def _rule_threshold_px(rule, cfg):
    return {"feature_threshold": cfg.stop_px, "settled": cfg.settle_px, "pose_threshold": cfg.stop_px}[rule]


#: every (row, start) of the matrix; a start from which a row fails is xfail(strict=True) on it
CASES = [
    pytest.param(name, scene, scheme, features, k, id=f"{name}-{k}", marks=_xfail(name, k))
    for (name, scene, scheme, features) in MATRIX
    for k in range(3)
]


def _vservo(*args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "vservo.servo.app.cli", *map(str, args)], capture_output=True, text=True, timeout=timeout
    )


def _run(scene, scheme, features, start, out, robot=None):
    from vservo.scenes import load_scene
    from vservo.servo.app import TeachOptions, run_teach

    opt = TeachOptions(
        scene=load_scene(scene),
        robot=robot,
        out=out,
        start=(start[0], start[1], math.radians(start[2])),
        scheme=scheme,
        features=features,
        video=False,
        plots=False,
        progress=False,
    )
    return run_teach(opt)


def _record_row(name, k, s):
    """With VSERVO_MATRIX_OUT=FILE, append this run's figures (JSON lines) for the README table."""
    import os

    path = os.environ.get("VSERVO_MATRIX_OUT")
    if path:
        row = {
            "row": name,
            "start": k,
            "converged": s.converged,
            "stop_rule": s.stop_rule,
            "steps": s.steps,
            "position_mm": s.final_position_error_m * 1e3,
            "heading_deg": s.final_heading_error_deg,
            "feature_px": s.final_feature_error_px,
            "min_border_px": s.min_border_px,
        }
        if s.pan is not None:
            row.update(
                final_pan_deg=math.degrees(s.pan["final_rad"]), max_abs_pan_deg=math.degrees(s.pan["max_abs_rad"])
            )
        with open(path, "a") as f:
            f.write(json.dumps(row) + "\n")


@pytest.mark.parametrize("name, scene, scheme, features, k", CASES)
def test_scenario_converges(tmp_path, name, scene, scheme, features, k):
    from vservo.scenes import load_scene

    sc = load_scene(scene)
    robot = row_robot(name, sc)
    start = row_starts(name, scene)[k]
    s = _run(scene, scheme, features, start, tmp_path, robot)
    _record_row(name, k, s)
    assert s.converged, s.reason
    limits = ACCEPT[name]
    assert s.stop_rule in limits["stop_rules"], f"ended by {s.stop_rule}; row expects {limits['stop_rules']}"
    # the summary's final error is the one the rule that ended the run checked (a run stops at the
    # first step under the threshold, so no tighter pixel limit holds for every draw: ACCEPT)
    assert s.final_feature_error_px < _rule_threshold_px(
        s.stop_rule, servo_config_for(sc, scheme, features, 0.05, robot=robot)
    )
    assert s.final_position_error_m <= limits["position_m"]
    assert s.final_heading_error_deg <= limits["heading_deg"]
    # the handoff happened on the stated criterion, and the summary says what was checked
    h = s.handoff
    assert h["ready"] and h["status"] == "ok" and h["past_pregoal"] and (h["lined_up"] or h["at_path_end"])
    m = h["margin"]
    assert m > 0 if scheme != "pbvs" else (m > 0 or math.isnan(m))  # posture PBVS has no margin
    if scheme == "pbvs":
        assert s.stop_rule == "pose_threshold"  # PBVS converges only through its pose test
    if robot.pan_joint:
        _check_pan_run(s, robot, tmp_path)


def _check_pan_run(s, robot, out):
    """A pan row: the pan within its limits over the whole run (the log), the dots in view from
    start to end (true pose), the pan back at 0 at the handoff and at the stop."""
    from vservo.servo.app import HANDOFF_PAN_RAD, STOP_PAN_RAD, read_log

    log = read_log(out / "log.csv")
    pan, rate = log["pan"], log["pan_rate"]
    assert np.all(np.abs(pan) <= robot.pan_limit + 1e-12) and np.all(np.abs(rate) <= robot.pan_rate_max + 1e-9)
    assert s.pan["max_abs_rad"] == pytest.approx(np.max(np.abs(pan)), abs=robot.pan_rate_max * 0.05)
    assert s.pan["max_abs_rad"] > math.radians(15.0)  # the pan did turn
    assert s.min_border_px > 0, "a feature left the image"
    assert abs(s.handoff["pan_rad"]) < HANDOFF_PAN_RAD and abs(s.pan["final_rad"]) < STOP_PAN_RAD


@pytest.mark.parametrize("k", range(3))
def test_pan_starts_lose_the_features_without_the_pan(tmp_path, k):
    """The pan row's starts, on the scene's robot (no pan joint): the approach turns the camera
    away and the dots leave the image (the pan row keeps them at least 60 px inside)."""
    from vservo.scenes import load_scene

    sc = load_scene("default")
    start = row_starts("ibvs-dots-pan", "default")[k]
    s = _run("default", "ibvs", "dots", start, None, sc.robot)
    assert s.pan is None and s.min_border_px < 0


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("teach") / "run"
    r = _vservo("teach", "--scene", "default", "--out", out, "--save-frames", "--json")
    return r, out


def test_teach_cli_json_and_run_folder(demo_run):
    r, out = demo_run
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)  # exactly one JSON object on stdout
    for key in (
        "converged",
        "steps",
        "time_s",
        "final_feature_error_px",
        "final_position_error_m",
        "final_heading_error_deg",
        "scheme",
        "features",
        "seed",
        "phases",
        "outputs",
    ):
        assert key in s, key
    assert [p["name"] for p in s["phases"]] == ["approach", "servo"]
    assert sum(p["steps"] for p in s["phases"]) == s["steps"]
    for key in (
        "log",
        "summary",
        "config",
        "video",
        "plot_path",
        "plot_error",
        "plot_commands",
        "plot_features",
        "frames",
        "reference",
    ):
        assert key in s["outputs"], key
    # log.csv: a row per step, with the contract's columns
    from vservo.servo.app import read_log

    log = read_log(out / "log.csv")
    for col in ("step", "t", "phase", "x", "y", "phi", "v", "omega", "feature_error_px", "margin", "n_features"):
        assert col in log, col
    assert len(log["step"]) == s["steps"]
    np.testing.assert_array_equal(log["step"], np.arange(s["steps"]))
    # config.toml has everything to replay
    cfg = tomllib.loads((out / "config.toml").read_text())
    assert {"run", "camera", "servo", "model"} <= set(cfg)
    assert cfg["run"]["seed"] == s["seed"] == 0
    # frames: one lossless PNG per servo step; the video has every step
    n_servo = int(np.sum(log["phase"] == "servo"))
    assert len(list((out / "frames").glob("frame_*.png"))) == n_servo
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == s["steps"]
    cap.release()
    for k in ("plot_path", "plot_error", "plot_commands", "plot_features"):
        img = cv2.imread(s["outputs"][k])
        assert img is not None and img.shape[0] > 200


def test_user_reference_from_another_pose(tmp_path):
    """A reference photo taken at some other pose: the goal is estimated from it (PnP on the tag)."""
    from vservo.scenes import load_scene, render
    from vservo.servo.app import TeachOptions, run_teach

    scene = load_scene("default")
    goal = (2.2, 0.05, math.radians(3.0))
    ref = render(scene, scene.rig.wTc(goal)).rgb
    s = run_teach(
        TeachOptions(scene=scene, out=tmp_path, reference_image=ref, video=False, plots=False, progress=False)
    )
    est = s.goal_estimated
    assert abs(est[0] - goal[0]) < 0.005 and abs(est[1] - goal[1]) < 0.005 and abs(est[2] - goal[2]) < math.radians(0.5)
    assert s.converged
    # errors are reported against the estimated goal (the true one is unknown for a user's photo)
    assert math.hypot(s.final_pose[0] - goal[0], s.final_pose[1] - goal[1]) < 0.01


def test_reference_without_the_target_is_bad_input(tmp_path):
    from vservo.scenes import load_scene, render

    scene = load_scene("default")
    away = render(scene, scene.rig.wTc((1.0, 0.0, math.pi))).rgb  # looking away from the wall
    p = tmp_path / "away.png"
    cv2.imwrite(str(p), cv2.cvtColor(away, cv2.COLOR_RGB2BGR))
    r = _vservo("teach", "--scene", "default", "--reference", p, "--out", tmp_path / "o")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "reference image: no known target" in r.stderr


def test_reference_showing_too_little_is_bad_input(tmp_path):
    """Only part of the dots in view: the message says how many were found."""
    from vservo.scenes import load_scene, render

    scene = load_scene("default")
    side = render(scene, scene.rig.wTc((2.3, 0.0, math.radians(-22.0)))).rgb  # tag in view, dots partly out
    p = tmp_path / "side.png"
    cv2.imwrite(str(p), cv2.cvtColor(side, cv2.COLOR_RGB2BGR))
    r = _vservo("teach", "--scene", "default", "--reference", p, "--features", "dots", "--out", tmp_path / "o")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "reference image: found" in r.stderr and "dots" in r.stderr


@pytest.mark.parametrize("start, msg", [("3.0,0,0", "inside wall"), ("9,9,0", "off the map"), ("1,2", "x,y,phi_deg")])
def test_bad_start_is_bad_input(tmp_path, start, msg):
    r = _vservo("teach", "--scene", "default", "--start", start, "--out", tmp_path / "o")
    assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr
    assert len([ln for ln in r.stderr.splitlines() if ln.strip()]) == 1


def test_wrong_size_reference_is_bad_input(tmp_path):
    p = tmp_path / "small.png"
    cv2.imwrite(str(p), np.full((120, 160, 3), 200, np.uint8))
    r = _vservo("teach", "--scene", "default", "--reference", p, "--out", tmp_path / "o")
    assert r.returncode == 2 and "expected a 640x480 image" in r.stderr


def test_sigint_leaves_a_valid_log_and_summary(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "vservo.servo.app.cli",
            "teach",
            "--scene",
            "default",
            "--out",
            str(out),
            "--no-video",
            "--dt",
            "0.01",
        ],  # small steps: a long run, certain to be cut
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    log = out / "log.csv"
    t0 = time.time()
    while time.time() - t0 < 120:
        if log.exists() and log.read_text().count("\n") > 41:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    from vservo.servo.app import read_log

    rows = read_log(log)
    n = len(rows["step"])
    assert n >= 40
    np.testing.assert_array_equal(rows["step"], np.arange(n))  # no half-written row
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and s["converged"] is False and s["steps"] == n
    assert "Traceback" not in err


def test_teach_cli_with_a_pan_robot(tmp_path):
    """``teach --scene S --robot FILE``: the scene's run with that robot (a pan joint); the pan's
    figures in the summary and the log; features it cannot keep in view, and a replay of the run's
    config (a recording has no pan angle), are bad input (exit 2, nothing written)."""
    robot = tmp_path / "pan.toml"
    robot.write_text(
        "[robot]\npan_joint = true\npan_limit_deg = 60.0\npan_rate_max_deg = 90.0\n[robot.mount]\nxyz = [0.1, 0.0, 0.3]\n"
    )
    out = tmp_path / "run"
    r = _vservo(
        "teach", "--scene", "default", "--robot", robot, "--start", "0.5,1.0,-15", "--out", out, "--json", "--no-video"
    )
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["converged"] and s["min_border_px"] > 0 and s["pan"]["max_abs_rad"] > math.radians(15.0)
    assert s["pan"]["limit_rad"] == pytest.approx(math.radians(60.0))
    from vservo.servo.app import read_log

    log = read_log(out / "log.csv")
    assert np.all(np.abs(log["pan"]) <= math.radians(60.0)) and len(log["pan"]) == s["steps"]
    bad = _vservo("teach", "--scene", "default", "--robot", robot, "--features", "lines", "--out", tmp_path / "o")
    assert bad.returncode == 2 and "pan joint needs point features" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "o").exists()
    rep = _vservo(
        "replay", out / "reference.png", "--reference", out / "reference.png", "--camera", DATA / "sample" / "camera.yaml",
        "--config", out / "config.toml", "--out", tmp_path / "rp",
    )  # fmt: skip
    assert rep.returncode == 2 and "has a pan joint" in rep.stderr and "Traceback" not in rep.stderr
    goal = _vservo(
        "teach", "--reference", DATA / "sample" / "reference.png", "--target", DATA / "targets" / "dock.toml",
        "--camera", DATA / "sample" / "camera.yaml", "--robot", robot, "--out", tmp_path / "goal",
    )  # fmt: skip
    assert goal.returncode == 2 and "pan joint" in goal.stderr and not (tmp_path / "goal").exists(), goal.stderr
