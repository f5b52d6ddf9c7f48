"""vservo.servo.app: the application layer — THE run loop (approach -> handoff -> servo) against a
World, teach (rendered simulation), replay (recorded input), run folders, plots and the CLI.

Public API::

    from vservo.scenes import load_scene
    from vservo.servo.app import run_teach, TeachOptions

    result = run_teach(TeachOptions(scene=load_scene("default"), seed=0))   # no files written
    result.converged, result.stop_rule, result.final_position_error_m
    result.to_dict()                                                        # = summary.json

    from vservo.servo.app import run_replay
    run_replay(input="video.mp4", reference="ref.png", camera="cam.yaml", out="runs/replay")

    # one step of the pipeline on your own frames (the frame reader is vservo.vision.open_source)
    from vservo.servo.app import ServoConfig, StepState, build_reference, servo_step

    # Monte Carlo sweeps (docs/atlas.md): a spec, then all its runs on dask, or some in this process
    from vservo.servo.app import load_sweep_spec, run_sweep, run_sweep_batch
    rows = run_sweep_batch(load_sweep_spec("data/sweeps/atlas-camera-pbvs.toml"), [0, 1, 2])
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

#: public name -> private module: imported on first use, so that ``vservo <command>`` loads only
#: what its command needs (the CLI imports this package)
_EXPORTS = {
    "HANDOFF_CRITERION": "_loop",
    "approach_phase": "_loop",
    "handoff": "_loop",
    "servo_phase": "_loop",
    "STOP_RULES": "_pipeline",
    "FeatureModel": "_pipeline",
    "Reference": "_pipeline",
    "ServoConfig": "_pipeline",
    "StepResult": "_pipeline",
    "StepState": "_pipeline",
    "build_reference": "_pipeline",
    "servo_step": "_pipeline",
    "ReplayOptions": "_replay",
    "run_replay": "_replay",
    "ReplayResult": "_results",
    "TeachResult": "_results",
    "TeachOptions": "_teach",
    "reference_from_scene": "_teach",
    "reference_from_targets": "_teach",
    "run_teach": "_teach",
    "servo_config_for": "_teach",
    "Goal": "_goal",
    "GoalResult": "_goal",
    "load_goal": "_goal",
    "make_goal": "_goal",
    "LiveOptions": "_live",
    "LiveResult": "_live",
    "LiveWorld": "_live",
    "run_live": "_live",
    "RunBag": "_bag",
    "ACCEPT": "_scenarios",
    "MATRIX": "_scenarios",
    "STARTS": "_scenarios",
    "XFAIL": "_scenarios",
    "ROW_ROBOT": "_scenarios",
    "ROW_STARTS": "_scenarios",
    "row_robot": "_scenarios",
    "row_starts": "_scenarios",
    "HANDOFF_PAN_RAD": "_loop",
    "PanTarget": "_loop",
    "approach_pan_command": "_loop",
    "STOP_PAN_RAD": "_pipeline",
    "read_log": "_runfolder",
    "RecordedWorld": "_world",
    "SimWorld": "_world",
    "World": "_world",
    "SWEEP_WORKER_CONFIG": "_sweep",
    "SweepResult": "_sweep",
    "read_results": "_sweep",
    "run_sweep": "_sweep",
    "run_sweep_batch": "_sweep",
    "wilson": "_sweep_report",
    "Param": "_sweep_spec",
    "SweepSpec": "_sweep_spec",
    "load_sweep_spec": "_sweep_spec",
}

if TYPE_CHECKING:
    from ._bag import RunBag
    from ._goal import Goal, GoalResult, load_goal, make_goal
    from ._live import LiveOptions, LiveResult, LiveWorld, run_live
    from ._loop import (
        HANDOFF_CRITERION,
        HANDOFF_PAN_RAD,
        PanTarget,
        approach_pan_command,
        approach_phase,
        handoff,
        servo_phase,
    )
    from ._pipeline import (
        STOP_PAN_RAD,
        STOP_RULES,
        FeatureModel,
        Reference,
        ServoConfig,
        StepResult,
        StepState,
        build_reference,
        servo_step,
    )
    from ._replay import ReplayOptions, run_replay
    from ._results import ReplayResult, TeachResult
    from ._runfolder import read_log
    from ._scenarios import ACCEPT, MATRIX, ROW_ROBOT, ROW_STARTS, STARTS, XFAIL, row_robot, row_starts
    from ._sweep import SWEEP_WORKER_CONFIG, SweepResult, read_results, run_sweep, run_sweep_batch
    from ._sweep_report import wilson
    from ._sweep_spec import Param, SweepSpec, load_sweep_spec
    from ._teach import TeachOptions, reference_from_scene, reference_from_targets, run_teach, servo_config_for
    from ._world import RecordedWorld, SimWorld, World


def __getattr__(name: str):
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value


__all__ = [
    "ACCEPT",
    "MATRIX",
    "STARTS",
    "XFAIL",
    "ROW_ROBOT",
    "ROW_STARTS",
    "row_robot",
    "row_starts",
    "HANDOFF_PAN_RAD",
    "PanTarget",
    "approach_pan_command",
    "STOP_PAN_RAD",
    "read_log",
    "HANDOFF_CRITERION",
    "STOP_RULES",
    "FeatureModel",
    "Goal",
    "GoalResult",
    "LiveOptions",
    "LiveResult",
    "LiveWorld",
    "RecordedWorld",
    "Reference",
    "ReplayOptions",
    "ReplayResult",
    "RunBag",
    "ServoConfig",
    "SimWorld",
    "StepResult",
    "StepState",
    "TeachOptions",
    "TeachResult",
    "World",
    "approach_phase",
    "build_reference",
    "handoff",
    "load_goal",
    "make_goal",
    "reference_from_scene",
    "reference_from_targets",
    "run_live",
    "run_replay",
    "run_teach",
    "servo_config_for",
    "servo_phase",
    "servo_step",
    # sweeps (issue 13)
    "Param",
    "SweepSpec",
    "SweepResult",
    "SWEEP_WORKER_CONFIG",
    "load_sweep_spec",
    "run_sweep",
    "run_sweep_batch",
    "read_results",
    "wilson",
]
