"""Runs of the rendered teach atlas (``data/sweeps/atlas-teach-*.toml``) that failed inside the
start box and are fixed: kept by spec, run index and seed, each recomputed from the spec alone.

The IBVS-tags atlas (500 runs) ended three runs in an exception: a replan from the corrected pose,
once the tags were seen again, bent too sharply near its start for the speed the robot had
(``InfeasibleProfile``: 0.45 m/s against at most 0.39-0.43 m/s possible). The approach now keeps
its current plan then (``servo.app._loop``); all three converge.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from vservo.servo.app import load_sweep_spec, run_sweep_batch

pytestmark = pytest.mark.render

SPECS = Path(__file__).resolve().parents[2] / "data" / "sweeps"

#: (spec, run index, its seed): the atlas rows that raised InfeasibleProfile in the replan
REPLAN_INFEASIBLE = [
    ("atlas-teach-ibvs-tags.toml", 175, 1942918669),
    ("atlas-teach-ibvs-tags.toml", 205, 254544805),
    ("atlas-teach-ibvs-tags.toml", 319, 709127802),
]


@pytest.mark.parametrize("spec, index, seed", REPLAN_INFEASIBLE)
def test_an_infeasible_replan_keeps_the_current_plan(spec, index, seed):
    [row] = run_sweep_batch(load_sweep_spec(SPECS / spec), [index])
    assert row["seed"] == seed
    assert row["converged"], f"{spec} run {index}: {row['failure']}: {row['reason']}"
    # measured 1.9-2.8 mm; the row's matrix limit is 5 mm
    assert row["final_position_error_m"] < 0.005
