"""Start-up: what ``vservo --help`` and a small command import, and the lazy public names.

The start-up *time* is a benchmark (``bench/startup.py``); these tests check its cause, which
does not depend on the machine's load: the heavy libraries (numpy, scipy, OpenCV, pyrender,
matplotlib, dask, osqp) are imported by the commands that use them, not at start-up. Each run
is a fresh interpreter (``sys.modules`` of this test process already holds everything).
"""

from __future__ import annotations

import importlib
import json
import math
import subprocess
import sys

import pytest

from vservo.servo.app.cli import COMMANDS

#: what a start of the CLI must not import before a command needs it
HEAVY = ("numpy", "scipy", "cv2", "pyrender", "matplotlib", "dask", "distributed", "osqp", "numba", "llvmlite")
#: the renderer, plots, the cluster and the QP solver: no command's ``--help`` needs them
NEVER_FOR_HELP = ("pyrender", "matplotlib", "dask", "distributed", "osqp", "OpenGL", "trimesh")

_PROBE = r"""
import contextlib, io, json, sys
from vservo.servo.app.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
    rc = main(sys.argv[1:])
print(json.dumps({"rc": rc, "out": out.getvalue(), "modules": sorted({m.split(".")[0] for m in sys.modules})}))
"""


def _start(*args: str, cwd=None) -> dict:
    """Run ``vservo ARGS`` in a fresh interpreter: exit code, standard output, top-level modules."""
    r = subprocess.run(
        [sys.executable, "-c", _PROBE, *args], capture_output=True, text=True, timeout=300, cwd=cwd, check=False
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.splitlines()[-1])


def test_help_imports_no_heavy_module():
    got = _start("--help")
    assert got["rc"] == 0
    for name in COMMANDS:  # every command is listed, with its help line
        assert f"    {name} " in got["out"] or f"    {name}\n" in got["out"], name
    loaded = sorted(set(HEAVY) & set(got["modules"]))
    assert loaded == [], f"vservo --help imported {loaded}"


@pytest.mark.parametrize("command", COMMANDS)
def test_command_help_imports_no_renderer_plots_cluster_or_solver(command):
    got = _start(command, "--help")
    assert got["rc"] == 0 and "usage: vservo" in got["out"]
    loaded = sorted(set(NEVER_FOR_HELP) & set(got["modules"]))
    assert loaded == [], f"vservo {command} --help imported {loaded}"


def test_small_profile_imports_numpy_only(tmp_path):
    path = tmp_path / "quarter.csv"
    rows = ["x,y"] + [f"{math.cos(t):.9f},{math.sin(t):.9f}" for t in (k / 49 * math.pi / 2 for k in range(50))]
    path.write_text("\n".join(rows) + "\n")
    got = _start("profile", "--path", str(path), "--at-max", "0.5", "--ar-max", "0.5", "--json", cwd=tmp_path)
    assert got["rc"] == 0
    doc = json.loads(got["out"])
    # the quarter circle of radius 1 at a_r 0.5: v <= sqrt(a_r R) = 0.7071 m/s
    assert doc["feasible"] is True and doc["max_speed"] == pytest.approx(math.sqrt(0.5), rel=1e-3)
    loaded = sorted((set(HEAVY) - {"numpy"}) & set(got["modules"]))
    assert loaded == [], f"a small vservo profile imported {loaded}"


#: packages whose names pull in the renderer (pyrender on EGL) need GL: the render marker
PACKAGES = [
    "vservo.vision",
    "vservo.control",
    pytest.param("vservo.scenes", marks=pytest.mark.render),
    "vservo.servo",
    pytest.param("vservo.servo.app", marks=pytest.mark.render),
    "vservo.servo.kinds",
]


@pytest.mark.parametrize("package", PACKAGES)
def test_every_public_name_resolves(package):
    """The lazy ``__getattr__`` of each package serves every name of its ``__all__``, and
    ``dir()`` lists them; an unknown name is an ``AttributeError`` naming it."""
    mod = importlib.import_module(package)
    assert len(mod.__all__) == len(set(mod.__all__)), "duplicate names in __all__"
    for name in mod.__all__:
        assert getattr(mod, name) is not None, name
    assert set(mod.__all__) <= set(dir(mod))
    with pytest.raises(AttributeError, match="no_such_name"):
        _ = mod.no_such_name
