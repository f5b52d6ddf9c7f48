"""bench/atlas_pairs.py: where same-input runs of two atlas rows end, in the goal's frame.

docs/atlas.md says, from it, how far apart the failures of a row and the same-input IBVS runs
stand. Its goal-frame transform is checked against homogeneous transforms written here, and one
re-run's final pose against the distance and heading its own sweep row reports.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _benchtools import load_bench


@pytest.fixture(scope="module")
def ap():
    return load_bench("atlas_pairs")


def _se2(x, y, phi) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("seed", range(5))
def test_goal_frame_is_the_pose_seen_from_the_goal(ap, seed):
    rng = np.random.default_rng(seed)
    goal = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi))
    pose = (goal[0] + rng.uniform(-0.1, 0.1), goal[1] + rng.uniform(-0.1, 0.1), goal[2] + rng.uniform(-3, 3))
    rel = np.linalg.inv(_se2(*goal)) @ _se2(*pose)
    fwd, left, dphi = ap.goal_frame(pose, goal)
    assert fwd == pytest.approx(rel[0, 2], abs=1e-12)
    assert left == pytest.approx(rel[1, 2], abs=1e-12)
    assert dphi == pytest.approx(math.atan2(rel[1, 0], rel[0, 0]), abs=1e-12)


def test_goal_frame_signs(ap):
    # facing +y at (1, 1): a pose at (1, 1.003) is 3 mm ahead, one at (0.998, 1) 2 mm to the left
    goal = (1.0, 1.0, math.pi / 2)
    assert ap.goal_frame((1.0, 1.003, math.pi / 2), goal) == pytest.approx((0.003, 0.0, 0.0), abs=1e-12)
    assert ap.goal_frame((0.998, 1.0, math.pi / 2 + 0.01), goal) == pytest.approx((0.0, 0.002, 0.01), abs=1e-12)


@pytest.mark.render
def test_a_re_run_reports_the_pose_its_row_measures(ap):
    from vservo.servo.app import _teach

    run_teach = _teach.run_teach
    row, pose, goal = ap.final_pose_run("ibvs-dots", 0)
    assert _teach.run_teach is run_teach  # the observer is removed again
    fwd, left, dphi = ap.goal_frame(pose, goal)
    assert math.hypot(fwd, left) == pytest.approx(float(row["final_position_error_m"]), abs=1e-9)
    assert abs(math.degrees(dphi)) == pytest.approx(float(row["final_heading_error_deg"]), abs=1e-6)
    assert row["converged"], row["reason"]
