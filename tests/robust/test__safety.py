"""servo.app._safety: planned paths, goals and motions checked against the walls and the map."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vservo.scenes import load_scene
from vservo.servo.app._safety import ROUTE_STEP_M, Collision, check_goal, check_motion, check_route


@pytest.fixture(scope="module")
def scene():
    s = load_scene("default")  # a wall along x = 3.05 (0.1 m thick), map x in [-3.5, 4.5], robot radius 0.2
    assert s.walls and math.isclose(s.walls[0].p0[0], 3.05) and s.robot.radius == 0.2
    return s


def test_a_clear_path_passes(scene):
    x = np.linspace(0.2, 2.3, 200)
    check_route(scene, np.column_stack([x, 0.3 * np.sin(x)]))


def test_a_path_through_the_wall_is_a_collision_where_it_touches(scene):
    with pytest.raises(Collision, match="inside wall 0") as e:
        check_route(scene, [[2.0, 0.0], [4.0, 0.0]])  # two points: the check densifies
    # the footprint touches the wall face at x = 3.0 - 0.2
    assert 2.8 < e.value.xy[0] <= 2.8 + 1.5 * ROUTE_STEP_M and e.value.stop_rule == "collision"


def test_a_path_off_the_map_is_a_collision(scene):
    with pytest.raises(Collision, match="off the map"):
        check_route(scene, [[0.0, 0.0], [-107.0, 0.0]], "approach path")


@pytest.mark.parametrize("q, msg", [((3.05, 0.0, 0.0), "inside wall"), ((9.0, 9.0, 0.0), "off the map")])
def test_goals_in_the_wall_or_off_the_map(scene, q, msg):
    with pytest.raises(Collision, match=msg):
        check_goal(scene, q, "goal estimated from the reference")


def test_a_motion_is_checked_along_its_arc_before_the_robot_moves(scene):
    check_motion(scene, (2.0, 0.0, 0.0), 0.5, 0.0, 0.05)  # 2.5 cm, clear
    # 10 s at 0.5 m/s would end beyond the wall: every sample on the way is checked
    with pytest.raises(Collision, match="inside wall 0") as e:
        check_motion(scene, (2.0, 0.0, 0.0), 0.5, 0.0, 10.0)
    assert 2.8 < e.value.xy[0] <= 2.8 + 1.5 * ROUTE_STEP_M
    # an arc that leaves the map sideways
    with pytest.raises(Collision, match="off the map"):
        check_motion(scene, (0.0, 3.5, 0.0), 0.5, 1.0, 2.0)
