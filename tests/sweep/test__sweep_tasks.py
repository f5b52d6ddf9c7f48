"""The failure taxonomy of sim runs (servo/app/_sweep_tasks.py: classify_sim)."""

from __future__ import annotations

import numpy as np
import pytest

from vservo.servo.app._results import STALL_PROGRESS
from vservo.servo.app._sweep_tasks import DIVERGE_FACTOR, classify_sim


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


def _servo_timeout(errors, monkeypatch):
    """servo_phase over len(errors) recorded frames whose steps report ``errors`` (servo_step
    stubbed), max_steps = len(errors): it runs out of steps."""
    from types import SimpleNamespace

    from vservo.servo.app import RecordedWorld, ServoConfig, _loop, servo_phase
    from vservo.vision import Camera, Frame

    cam = Camera(500.0, 500.0, 32.0, 24.0, 64, 48)
    it = iter(errors)

    def fake_step(img, t, reference, cfg, state, camera):
        e = next(it)
        return SimpleNamespace(feature_error_px=e, status="ok", converged=False, stop_rule="", v=0.0, omega=0.0), state

    monkeypatch.setattr(_loop, "servo_step", fake_step)
    frames = [Frame(i, str(i), 0.05 * i, np.zeros((48, 64, 3), np.uint8)) for i in range(len(errors))]
    world = RecordedWorld(frames, cam, 0.05)
    return servo_phase(world, None, ServoConfig(), lambda *a: None, max_steps=len(errors))


def test_a_teach_time_out_at_a_stalled_error_is_a_local_minimum(monkeypatch):
    """The servo phase (teach, live) applies THE stall rule of sim runs to its feature error: the
    phase says so (``stalled``, the reason) and the sweep's teach rows name it local_minimum;
    one still converging stays a time-out."""
    from vservo.servo.app._sweep_tasks import _servo_stalled, _teach_failure

    stuck = _servo_timeout(np.concatenate([4.0 * 0.95 ** np.arange(100), np.full(200, 1.21)]), monkeypatch)
    assert stuck.stop_rule == "timeout" and stuck.extra == {"stalled": True}
    assert "local minimum" in stuck.reason and "1.21 px" in stuck.reason
    slow = _servo_timeout(4.0 * 0.99 ** np.arange(300), monkeypatch)  # 1 % a step: ~26 % a window
    assert slow.stop_rule == "timeout" and slow.extra == {"stalled": False} and slow.reason == "time-out"
    for phase, want in ((stuck, "local_minimum"), (slow, "timeout")):
        summary = {"phases": [{"name": "approach"}, phase.to_dict()]}
        assert _teach_failure(phase.reason, phase.stop_rule, _servo_stalled(summary)) == want
    assert _teach_failure("lost", "lost", True) == "lost"
