"""The preallocated point law inside ``simulate`` (``servo._sim._fast_law``) runs the same loop as the general law."""

import dataclasses

import numpy as np
import pytest

import vservo.servo._sim as sim_module
from vservo.servo import SimConfig, simulate
from vservo.vision import Camera, make_T, rot_z


def _corke_default(**kw) -> SimConfig:
    """Corke's default IBVS example (RVC3 15.2.2): 0.5 m square at z = 3 m, f = 800 px, gain 0.08, dt 1."""
    goal = np.eye(4)
    goal[2, 3] = 2.0
    P = np.array([[-0.25, -0.25, 3], [-0.25, 0.25, 3], [0.25, 0.25, 3], [0.25, -0.25, 3.0]])
    base = dict(
        camera=Camera(800, 800, 500, 500, 1000, 1000),
        points_w=P,
        start=make_T(rot_z(0.6), [1, 1, -3]),
        goal=goal,
        dt=1.0,
        gain=0.08,
        depth="true",
        units="pixels",
        stop_error=0.5,
    )
    base.update(kw)
    return SimConfig(**base)


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"units": "normalized", "stop_error": 1e-3},
        {"depth": 3.0},
        {"noise_px": 0.3, "seed": 4},
        {"max_linear": 0.05, "max_angular": 0.02},
    ],
)
def test_fast_point_loop_equals_general_law(monkeypatch, kw):
    cfg = _corke_default(**kw)
    assert sim_module._fast_law(cfg, sim_module._Measurer(cfg, np.random.default_rng(0)), _desired(cfg)) is not None
    fast = simulate(cfg)
    monkeypatch.setattr(sim_module, "_fast_law", lambda *a: None)
    general = simulate(cfg)
    assert fast.steps == general.steps and fast.reason == general.reason and fast.converged
    np.testing.assert_allclose(fast.history["error_norm"], general.history["error_norm"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fast.history["camera_position"], general.history["camera_position"], atol=1e-12)
    np.testing.assert_allclose(fast.history["margin"], general.history["margin"], atol=1e-9)
    assert fast.final_position_error_m == pytest.approx(general.final_position_error_m, abs=1e-12)


def _desired(cfg):
    return sim_module._desired(sim_module._Measurer(cfg, np.random.default_rng(0)), cfg.goal)


def test_fast_law_only_where_it_is_the_same_law():
    for kw in ({"interaction": "mean"}, {"interaction": "desired"}, {"mu": 0.5}):
        cfg = _corke_default(**kw)
        assert sim_module._fast_law(cfg, sim_module._Measurer(cfg, np.random.default_rng(0)), _desired(cfg)) is None
    cfg = dataclasses.replace(_corke_default(), features="lines")
    assert sim_module._fast_law(cfg, sim_module._Measurer(cfg, np.random.default_rng(0)), _desired(cfg)) is None
