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

#: (spec, run index, its seed, the failure recorded in the atlas): every run of the 10^4-run
#: atlases (docs/atlas.md) that fails inside its scheme's region (bench/atlas.py --publish lists them)
EDGE_OF_VIEW = [
    ("atlas-camera-ibvs-desired.toml", 224, 1426518175, "lost"),
    ("atlas-camera-ibvs-desired.toml", 362, 516278396, "lost"),
    ("atlas-camera-ibvs-desired.toml", 826, 1141190834, "lost"),
    ("atlas-camera-ibvs-desired.toml", 1802, 1924912403, "lost"),
    ("atlas-camera-ibvs-desired.toml", 5729, 307164022, "lost"),
    ("atlas-camera-ibvs-desired.toml", 5999, 1111565627, "lost"),
    ("atlas-camera-ibvs-desired.toml", 6172, 1093234345, "lost"),
    ("atlas-camera-ibvs-desired.toml", 6685, 1106383291, "lost"),
    ("atlas-camera-ibvs-desired.toml", 7559, 906058074, "lost"),
    ("atlas-camera-ibvs-desired.toml", 7968, 951839239, "lost"),
    ("atlas-camera-ibvs-desired.toml", 8941, 375537964, "lost"),
    ("atlas-camera-ibvs-desired.toml", 8973, 425335099, "lost"),
    ("atlas-camera-ibvs-mean.toml", 382, 2072453299, "lost"),
    ("atlas-camera-ibvs-mean.toml", 660, 1424826704, "lost"),
    ("atlas-camera-ibvs-mean.toml", 686, 1561748426, "lost"),
    ("atlas-camera-ibvs-mean.toml", 1261, 1514841064, "lost"),
    ("atlas-camera-ibvs-mean.toml", 1896, 1942998042, "lost"),
    ("atlas-camera-ibvs-mean.toml", 1945, 768370998, "lost"),
    ("atlas-camera-ibvs-mean.toml", 2074, 1756283576, "lost"),
    ("atlas-camera-ibvs-mean.toml", 2572, 225218629, "lost"),
    ("atlas-camera-ibvs-mean.toml", 2883, 1260734452, "lost"),
    ("atlas-camera-ibvs-mean.toml", 3015, 885736485, "lost"),
    ("atlas-camera-ibvs-mean.toml", 3523, 599249102, "lost"),
    ("atlas-camera-ibvs-mean.toml", 5427, 1686667479, "lost"),
    ("atlas-camera-ibvs-mean.toml", 6072, 1200791746, "lost"),
    ("atlas-camera-ibvs-mean.toml", 7102, 897734963, "lost"),
    ("atlas-camera-ibvs-mean.toml", 7407, 1383641789, "lost"),
    ("atlas-camera-ibvs-mean.toml", 7564, 1270881958, "lost"),
    ("atlas-camera-ibvs-mean.toml", 7805, 2031203533, "lost"),
    ("atlas-camera-ibvs-mean.toml", 7968, 951839239, "lost"),
    ("atlas-camera-ibvs-mean.toml", 9419, 1143160322, "lost"),
    ("atlas-camera-ibvs-mean.toml", 9469, 1093620786, "lost"),
    ("atlas-camera-ibvs-mean.toml", 9546, 555356616, "lost"),
    ("atlas-camera-ibvs-mean.toml", 9851, 919345415, "lost"),
    ("atlas-camera-pbvs.toml", 692, 1533086495, "lost"),
    ("atlas-camera-pbvs.toml", 2462, 733880227, "lost"),
    ("atlas-camera-pbvs.toml", 3015, 885736485, "lost"),
    ("atlas-camera-pbvs.toml", 4515, 164009825, "lost"),
    ("atlas-camera-pbvs.toml", 4932, 1303884615, "lost"),
    ("atlas-camera-pbvs.toml", 4963, 1273344583, "lost"),
    ("atlas-camera-pbvs.toml", 5028, 1204533882, "lost"),
    ("atlas-camera-pbvs.toml", 7781, 862872727, "lost"),
    ("atlas-camera-pbvs.toml", 8575, 406469530, "lost"),
    ("atlas-camera-pbvs.toml", 9469, 1093620786, "lost"),
    ("atlas-camera-pbvs.toml", 9637, 1642376371, "lost"),
    ("atlas-camera-hybrid.toml", 8622, 1590093269, "lost"),
    ("atlas-camera-hybrid.toml", 9194, 1104897851, "lost"),
]


@pytest.mark.parametrize("spec, index, seed, failure", EDGE_OF_VIEW)
@pytest.mark.xfail(
    strict=True,
    reason="limit: the start sees every point of the target, and within the first one to three "
    "steps (10 % of a large error each) a point leaves the image (the ones measured started 2-40 px "
    "from the border): the law has no field-of-view constraint (stop_on_lost, border_px = 0)",
)
def test_atlas_run_inside_the_region(spec, index, seed, failure):
    [row] = run_sweep_batch(load_sweep_spec(SPECS / spec), [index])
    assert row["seed"] == seed
    assert row["converged"], f"{spec} run {index}: {row['failure']} after {row['steps']} steps"


@pytest.mark.parametrize("spec, index, seed, failure", EDGE_OF_VIEW)
def test_atlas_failure_is_the_recorded_one(spec, index, seed, failure):
    [row] = run_sweep_batch(load_sweep_spec(SPECS / spec), [index])
    assert row["seed"] == seed and row["failure"] == failure and row["steps"] <= 3
