"""Import a benchmark script (``bench/NAME.py``) as a module, for the tests of the tools the docs
cite (a module name of its own: every test folder has a conftest)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "bench"


def load_bench(name: str):
    """``bench/<name>.py`` as a module, with its folder's ``_common`` found as when it is run."""
    path = BENCH / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    saved = list(sys.path)
    sys.path.insert(0, str(BENCH))  # as when run: its folder's _common on the path
    try:
        spec.loader.exec_module(mod)
    finally:  # _common also puts the repo root first: the rest of the suite sees neither
        sys.path[:] = saved
        sys.modules.pop("_common", None)
    return mod
