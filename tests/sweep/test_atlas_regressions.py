"""Runs of the free-camera atlas that fail inside the documented region of >= 99 % convergence.

Each is a documented limit (README "Robustness atlas", docs/atlas.md): kept here by its spec,
run index and seed, so a change that fixes it (the xfail turns into a pass: strict) or changes
its failure is seen. Every run is recomputed from the spec alone (a few ms each).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from vservo.servo.app import load_sweep_spec, run_sweep_batch

SPECS = Path(__file__).resolve().parents[2] / "data" / "sweeps"

#: (spec, run index, its seed, the failure recorded in the atlas)
EDGE_OF_VIEW = [
    ("atlas-camera-ibvs-desired.toml", 224, 1426518175, "lost"),
    ("atlas-camera-ibvs-desired.toml", 362, 516278396, "lost"),
    ("atlas-camera-ibvs-desired.toml", 826, 1141190834, "lost"),
    ("atlas-camera-ibvs-desired.toml", 1802, 1924912403, "lost"),
    ("atlas-camera-ibvs-mean.toml", 590, 626009257, "lost"),
    ("atlas-camera-ibvs-mean.toml", 1169, 1004705482, "lost"),
]


@pytest.mark.parametrize("spec, index, seed, failure", EDGE_OF_VIEW)
@pytest.mark.xfail(
    strict=True,
    reason="limit: the start sees the target with a point 2-40 px from the image border, and the "
    "first one or two steps (10 % of a large error each) move it out: the law has no field-of-view "
    "constraint (stop_on_lost, border_px = 0)",
)
def test_atlas_run_inside_the_region(spec, index, seed, failure):
    [row] = run_sweep_batch(load_sweep_spec(SPECS / spec), [index])
    assert row["seed"] == seed
    assert row["converged"], f"{spec} run {index}: {row['failure']} after {row['steps']} steps"


@pytest.mark.parametrize("spec, index, seed, failure", EDGE_OF_VIEW)
def test_atlas_failure_is_the_recorded_one(spec, index, seed, failure):
    [row] = run_sweep_batch(load_sweep_spec(SPECS / spec), [index])
    assert row["seed"] == seed and row["failure"] == failure and row["steps"] <= 2
