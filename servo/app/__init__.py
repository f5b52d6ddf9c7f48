"""servo.app: the application layer (teach, replay, sweep, the CLI)."""

from ._sweep import SweepResult, read_results, run_sweep, run_sweep_batch
from ._sweep_report import wilson
from ._sweep_spec import Param, SweepSpec, load_sweep_spec

__all__ = [
    # sweeps (issue 13)
    "Param",
    "SweepSpec",
    "SweepResult",
    "load_sweep_spec",
    "run_sweep",
    "run_sweep_batch",
    "read_results",
    "wilson",
]
