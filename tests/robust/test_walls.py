"""The robot never drives through a wall or off the map: planned paths, goals and motions are
checked (footprint radius); a collision ends the run with ``stop_rule = "collision"`` and exit 1."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _robust import DEFAULT_SCENE, vservo

from vservo.scenes import load_scene

pytestmark = pytest.mark.render


def _summary(out):
    return json.loads((out / "summary.json").read_text())


def _only_the_stop_row(out):
    from vservo.servo.app._runfolder import read_log

    log = read_log(out / "log.csv")
    assert list(log["phase"]) == ["stop"] and log["v"][0] == 0.0 and log["omega"][0] == 0.0


def test_start_behind_the_wall_plans_through_it_and_stops(tmp_path):
    out = tmp_path / "behind"
    rc, doc, err = vservo("teach", "--start", "3.8,0.3,180", "--out", out, "--no-video", "--json")
    s = json.loads(doc)
    assert rc == 1 and s["stop_rule"] == "collision" and s["converged"] is False, err
    assert "planned approach path" in s["reason"] and "wall 0" in s["reason"]
    assert _summary(out)["stop_rule"] == "collision" and _summary(out)["status"] == "done"
    _only_the_stop_row(out)  # it never moved
    assert s["final_pose"][0] == pytest.approx(3.8)


@pytest.fixture(scope="module")
def default_reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("walls")
    rc, _, err = vservo("snapshot", "--scene", "default", "--out", d / "ref.png")
    assert rc == 0, err
    return d / "ref.png"


def test_goal_from_a_reference_that_puts_it_in_a_wall(tmp_path, default_reference):
    """The reference was taken where this scene has a wall: the estimated goal is refused."""
    text = DEFAULT_SCENE.read_text().replace("goal = [2.3, 0.0, 0.0]", "goal = [1.5, 0.0, 0.0]")
    text += "\n[[walls]]\nfrom = [2.2, 0.1]\nto = [2.4, 0.1]\nheight = 0.05\nthickness = 0.1\n"
    scene = tmp_path / "walled.toml"
    scene.write_text(text)
    out = tmp_path / "o"
    rc, doc, err = vservo("teach", "--scene", scene, "--reference", default_reference, "--out", out, "--json")
    s = json.loads(doc)
    assert rc == 1 and s["stop_rule"] == "collision", err
    assert "goal estimated from the reference" in s["reason"] and "inside wall 1" in s["reason"]


def test_pre_goal_off_the_map_with_a_user_reference(tmp_path, default_reference):
    out = tmp_path / "far"
    rc, doc, err = vservo("teach", "--reference", default_reference, "--standoff", "6.5", "--out", out, "--json")
    s = json.loads(doc)
    assert rc == 1 and s["stop_rule"] == "collision" and "pre-goal" in s["reason"] and "off the map" in s["reason"]


def test_the_simulated_world_refuses_a_motion_into_the_wall():
    from vservo.servo.app._safety import Collision
    from vservo.servo.app._world import SimWorld

    scene = load_scene("default")
    w = SimWorld(scene, (2.7, 0.0, 0.0), 0.05, 0.0, np.random.default_rng(0))
    w.send(0.5, 0.0)  # 2.5 cm: clear (the footprint reaches 2.925 of the wall face at 3.0)
    q = w.truth()
    with pytest.raises(Collision, match="inside wall 0"):
        for _ in range(10):
            w.send(0.5, 0.0)
            q = w.truth()
    assert w.truth()[0] == q[0] and w.truth()[0] + 0.2 <= 3.0  # stopped before touching
