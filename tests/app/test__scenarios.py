"""The scenario table: each row's acceptance limits and the stop rules its runs may end by."""

from __future__ import annotations

import math

import pytest

from vservo.scenes import load_scene
from vservo.servo.app import ACCEPT, MATRIX, XFAIL, servo_config_for


@pytest.mark.parametrize("name, scene, scheme, features", MATRIX, ids=[r[0] for r in MATRIX])
def test_rows_list_their_stop_rules_and_pose_limits(name, scene, scheme, features):
    from vservo.servo.app._teach import CONVERGED_RULES

    cfg = servo_config_for(load_scene(scene), scheme, features, 0.05)
    limits = ACCEPT[name]
    assert limits["stop_rules"], "a row lists the stop rules its runs may end by"
    assert set(limits["stop_rules"]) <= set(CONVERGED_RULES)
    assert limits["position_m"] > 0 and limits["heading_deg"] > 0
    if scheme == "pbvs":
        assert set(limits["stop_rules"]) == {"pose_threshold"}  # PBVS converges through its pose test only
        assert limits["heading_deg"] < math.degrees(cfg.stop_pose_rad)  # tighter than its heading test
    else:
        assert "pose_threshold" not in limits["stop_rules"]


def test_every_row_has_limits_and_xfails_name_real_starts():
    assert {r[0] for r in MATRIX} == set(ACCEPT)
    names = {r[0] for r in MATRIX}
    for (name, k), why in XFAIL.items():
        assert name in names and k in (0, 1, 2) and why
