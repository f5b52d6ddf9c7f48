"""Wilson intervals and the region of >= 99 % convergence (servo/app/_sweep_report.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binomtest

from vservo.servo.app import Param, SweepSpec, wilson
from vservo.servo.app._sweep_report import REGION_LEVEL, summarize


@pytest.mark.parametrize("k, n", [(0, 10), (81, 263), (10, 10), (381, 381), (990, 1000), (1, 2)])
def test_wilson_matches_scipy(k, n):
    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    lo, hi = wilson(k, n)
    assert lo == pytest.approx(float(ref.low), abs=1e-12)
    assert hi == pytest.approx(float(ref.high), abs=1e-12)


def test_wilson_lower_bound_of_straight_successes():
    # n / (n + z^2): 380 straight successes are not enough for a lower bound of 0.99, 381 are
    assert wilson(380, 380)[0] < REGION_LEVEL <= wilson(381, 381)[0]
    assert all(math.isnan(v) for v in wilson(0, 0))  # no runs, no rate


def _spec():
    vary = (Param("a", 0.0, 1.0), Param("b", 0.0, 1.0))
    return SweepSpec(
        path=Path("synthetic.toml"),
        text="",
        runs=0,
        seed=0,
        task="python",
        base="",
        vary=vary,
        report={"region": ["a", "b"], "bins": 2},
    )


def test_region_is_the_box_that_converges():
    rng = np.random.default_rng(0)
    a, b = rng.random(20000), rng.random(20000)
    conv = ~((a > 0.6) & (b > 0.3))  # fails only where a > 0.6 and b > 0.3
    rows = [
        {
            "run": str(i),
            "a": repr(float(x)),
            "b": repr(float(y)),
            "converged": "1" if c else "0",
            "failure": "" if c else "lost",
        }
        for i, (x, y, c) in enumerate(zip(a, b, conv))
    ]
    rep = summarize(_spec(), rows)
    assert rep["success_rate"] == pytest.approx(conv.mean(), abs=1e-12)
    front = {tuple(f["bounds"].values()) for f in rep["region_99"]["front"]}
    # the Pareto front of the grid (0.1 steps): a <= 0.6 with any b, or any a with b <= 0.3
    assert front == {(0.6, 1.0), (1.0, 0.3)}
    best = rep["region_99"]["best"]
    assert best["bounds"] == {"a": 0.6, "b": 1.0} and best["converged"] == best["runs"]
    out = rep["region_99"]["outside"]
    assert out["failures"] == {"lost": int((~conv).sum())}
    assert rep["region_99"]["failing_inside"] == []
    # per-parameter bins: b <= 0.5 fails only for b in (0.3, 0.5]
    bins_a = rep["per_parameter"]["a"]
    assert bins_a[0]["converged"] == bins_a[0]["runs"]
    assert bins_a[1]["failures"] == {"lost": int((~conv).sum())}
