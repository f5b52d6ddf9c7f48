"""The scenario table: every acceptance limit is strictly tighter than the stop rule it is for."""

from __future__ import annotations

import math

import pytest

from vservo.scenes import load_scene
from vservo.servo.app import ACCEPT, MATRIX, XFAIL, servo_config_for


@pytest.mark.parametrize("name, scene, scheme, features", MATRIX, ids=[r[0] for r in MATRIX])
def test_limits_are_tighter_than_the_rules(name, scene, scheme, features):
    cfg = servo_config_for(load_scene(scene), scheme, features, 0.05)
    threshold = {"feature_threshold": cfg.stop_px, "settled": cfg.settle_px, "pose_threshold": cfg.stop_px}
    limits = ACCEPT[name]
    assert limits["feature_px"], "a row lists the stop rules its runs may end by"
    for rule, px in limits["feature_px"].items():
        assert 0 < px < threshold[rule], (rule, px, threshold[rule])
    if scheme == "pbvs":
        assert set(limits["feature_px"]) == {"pose_threshold"}  # PBVS converges through its pose test only
        assert limits["heading_deg"] < math.degrees(cfg.stop_pose_rad)  # tighter than its heading test


def test_every_row_has_limits_and_xfails_name_real_starts():
    assert {r[0] for r in MATRIX} == set(ACCEPT)
    names = {r[0] for r in MATRIX}
    for (name, k), why in XFAIL.items():
        assert name in names and k in (0, 1, 2) and why
