"""Scene files: built-ins load, targets expose their geometry, bad files are named precisely."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from vservo.control import mount_pose, wTr_of
from vservo.scenes import SceneError, builtin_scenes, line_rho_theta, load_scene
from vservo.vision import inv_T

MINIMAL = """
name = "t"
goal = [1.0, 0.0, 0.0]
start = [0.0, 0.0, 0.0]
[[targets]]
type = "dots"
position = [2.0, 0.0, 0.3]
facing_deg = 180.0
spacing = [0.1, 0.1]
radius = 0.01
"""


def test_builtins_load_with_their_targets():
    names = builtin_scenes()
    assert set(names) >= {"default", "tags", "lines", "poster"}
    kinds = {t.kind for t in load_scene("default").targets}
    assert kinds == {"dots", "tag", "frame", "region"}
    assert {t.kind for t in load_scene("poster").targets} == {"poster"}


def test_mount_axes():
    """A level forward camera: optical axis = robot x, image x = robot -y, image y = robot -z."""
    rTc = mount_pose([0.1, 0.0, 0.3])
    np.testing.assert_allclose(rTc[:3, 2], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rTc[:3, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(rTc[:3, 1], [0, 0, -1], atol=1e-12)
    tilted = mount_pose([0, 0, 0], tilt=math.radians(30))
    assert tilted[2, 2] < 0  # looks down
    panned = mount_pose([0, 0, 0], pan=math.radians(90))
    np.testing.assert_allclose(panned[:3, 2], [0, 1, 0], atol=1e-12)  # looks left


def test_goal_view_centres_the_default_target():
    s = load_scene("default")
    wTc = s.rig.wTc(s.goal)
    truth = s.truth(wTc)
    ids = {p["id"] for p in truth["points"]}
    assert {"dot0", "dot1", "dot2", "dot3", "tag0:0", "tag0:1", "tag0:2", "tag0:3"} <= ids
    assert {r["id"] for r in truth["regions"]} >= {"disk"}
    assert len([ln for ln in truth["lines"] if "outer" in ln["id"]]) == 4
    # tag corners TL, TR, BR, BL as seen in the image: TL has the smallest u+v
    uv = np.array([next(p["uv_px"] for p in truth["points"] if p["id"] == f"tag0:{k}") for k in range(4)])
    assert uv[0, 0] < uv[1, 0] and uv[0, 1] < uv[3, 1] and uv[2, 0] > uv[3, 0]
    for p in truth["points"]:
        np.testing.assert_allclose(p["Z"], 0.6 - 0.003, atol=1e-9)


def test_line_truth_matches_its_points():
    s = load_scene("default")
    wTc = s.rig.wTc((s.goal[0] - 0.3, 0.05, 0.1))
    cTw = inv_T(wTc)
    for ln in s.truth(wTc)["lines"]:
        for P_w in (ln["P0_w"], ln["P1_w"]):
            P_c = cTw[:3, :3] @ P_w + cTw[:3, 3]
            x, y = P_c[:2] / P_c[2]
            assert abs(x * math.cos(ln["theta"]) + y * math.sin(ln["theta"]) - ln["rho"]) < 1e-12
            A, B, C, D = ln["plane_c"]
            assert abs(A * P_c[0] + B * P_c[1] + C * P_c[2] + D) < 1e-12
        assert ln["rho"] >= 0 and -math.pi <= ln["theta"] < math.pi


def test_line_rho_theta_reference():
    rho, theta = line_rho_theta([0.0, 0.5], [1.0, 0.5])  # y = 0.5
    assert math.isclose(rho, 0.5) and math.isclose(theta, math.pi / 2)


def test_wTr():
    T = wTr_of((1.0, 2.0, math.pi / 2))
    np.testing.assert_allclose(T @ [1, 0, 0, 1], [1, 3, 0, 1], atol=1e-12)


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda s: s.replace('type = "dots"', 'type = "teapot"'),
            r"targets\[0\]\.type: expected one of .*got 'teapot'",
        ),
        (lambda s: s.replace("radius = 0.01\n", ""), r"targets\[0\]\.radius: missing field"),
        (lambda s: s.replace("radius = 0.01", "radius = -1"), r"targets\[0\]\.radius: expected a number > 0"),
        (
            lambda s: s.replace("goal = [1.0, 0.0, 0.0]", 'goal = [1.0, "x"]'),
            r"goal: expected a pose \[x, y, phi_deg\]",
        ),
        (lambda s: s.replace("goal = [1.0, 0.0, 0.0]", "goal = [99.0, 0.0, 0.0]"), r"goal: .* is off the map"),
        (lambda s: s + "\n[camera]\nhfov = 3\n", r"camera\.hfov: unknown field"),
        (
            lambda s: s.replace("spacing = [0.1, 0.1]", "spacing = 3"),
            r"targets\[0\]\.spacing: expected a list of 2 numbers",
        ),
        (lambda s: s + "\n[[walls]]\nfrom = [0.1, -1]\nto = [0.1, 1]\n", r"start: .* inside wall 0"),
        (lambda s: s + "\nstart2 = 1\n", r"start2: unknown field"),
        (lambda s: s.replace("[[targets]]", "[[targets]\n"), r"not valid TOML"),
    ],
)
def test_bad_scene_files_name_file_and_field(tmp_path, edit, message):
    p = tmp_path / "bad.toml"
    p.write_text(edit(MINIMAL))
    with pytest.raises(SceneError, match=message) as info:
        load_scene(p)
    assert str(p) in str(info.value)


def test_minimal_scene_loads(tmp_path):
    p = tmp_path / "ok.toml"
    p.write_text(MINIMAL)
    s = load_scene(p)
    assert [pid for pid, _ in s.targets[0].points] == ["dot0", "dot1", "dot2", "dot3"]


def _vservo(*args):
    return subprocess.run(
        [sys.executable, "-m", "vservo.servo.app.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_cli_bad_scene_prints_one_line_and_exits_2(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(MINIMAL.replace('type = "dots"', 'type = "teapot"'))
    r = _vservo("snapshot", "--scene", str(p), "--out", str(tmp_path / "x.png"))
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "targets[0].type" in lines[0] and "Traceback" not in r.stderr
    r = _vservo("snapshot", "--pose", "1,2", "--out", str(tmp_path / "x.png"))
    assert r.returncode == 2 and "--pose: expected 'x,y,phi_deg'" in r.stderr


def test_robot_file_with_a_pan_joint(tmp_path):
    from vservo.scenes import SceneError, load_robot

    p = tmp_path / "pan.toml"
    p.write_text("[robot]\npan_joint = true\npan_limit_deg = 45.0\npan_rate_max_deg = 60.0\n")
    rb = load_robot(p)
    assert rb.pan_joint and rb.dof == 3
    assert rb.pan_limit == pytest.approx(math.radians(45.0)) and rb.pan_rate_max == pytest.approx(math.radians(60.0))
    assert not load_robot(None).pan_joint
    p.write_text("[robot]\npan_limit_deg = 45.0\n")  # a limit without the joint
    with pytest.raises(SceneError, match="pan_limit_deg"):
        load_robot(p)
    p.write_text("[robot]\npan_joint = 1\n")
    with pytest.raises(SceneError, match="pan_joint.*true or false"):
        load_robot(p)
