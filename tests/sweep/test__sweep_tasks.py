"""The failure taxonomy of sim runs (servo/app/_sweep_tasks.py: classify_sim)."""

from __future__ import annotations

import numpy as np
import pytest

from vservo.servo.app._sweep_tasks import DIVERGE_FACTOR, STALL_PROGRESS, classify_sim


@pytest.mark.parametrize(
    "reason, expected", [("lost", "lost"), ("retreat", "retreat"), ("singular", "singular"), ("degenerate", "singular")]
)
def test_direct_reasons(reason, expected):
    assert classify_sim(reason, np.array([1.0, 0.5])) == expected


def test_time_out_still_decreasing_is_timeout():
    e = 0.5 * 0.97 ** np.arange(300)  # 3 % a step: far from stalled
    assert classify_sim("max_steps", e) == "timeout"


def test_time_out_with_a_stalled_error_is_a_local_minimum():
    e = np.concatenate([0.5 * 0.9 ** np.arange(100), np.full(200, 0.5 * 0.9**100 + 0.02)])
    assert classify_sim("max_steps", e) == "local_minimum"
    # just above the stall limit over the last window: still converging slowly
    w = 30
    slow = np.concatenate([np.ones(240), (1 - 2 * STALL_PROGRESS) * np.ones(w), (1 - 4 * STALL_PROGRESS) * np.ones(w)])
    assert classify_sim("max_steps", slow) == "timeout"


def test_growth_or_non_finite_is_diverged():
    assert classify_sim("max_steps", np.array([0.1, 0.5, 1.2 * DIVERGE_FACTOR * 0.1])) == "diverged"
    assert classify_sim("diverged", np.array([0.1, np.nan])) == "diverged"
