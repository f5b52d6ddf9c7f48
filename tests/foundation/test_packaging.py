"""Packaging: one installed top-level package, ``vservo``, that coexists with python-control.

python-control installs the import name ``control``; before vservo was one package, our
``control`` folder was installed under the same name and one of the two broke. These tests run
in a fresh interpreter started in an empty folder, as a user's script would be, so that the
repository's own folders on ``sys.path`` cannot hide a collision.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run(code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_python_control_and_vservo_import_and_work_together(tmp_path):
    pytest.importorskip("control", reason="python-control is in the test extra (pyproject)")
    code = r"""
import json
import control                       # python-control
import vservo.control as vc          # ours
import numpy as np
# python-control: a first-order lag's DC gain and step response
G = control.tf([2.0], [1.0, 1.0])
t, y = control.step_response(G, T=np.linspace(0, 10, 201))
# ours: a built-in trajectory and one closed-form MPC step on it
traj, q0 = vc.builtin_trajectory("figure8")
print(json.dumps({
    "control_file": control.__file__,
    "vservo_control_file": vc.__file__,
    "dcgain": float(control.dcgain(G)),
    "y_end": float(y[-1]),
    "traj_len": len(traj.t),
    "has_tracker": hasattr(vc, "MPCTracker"),
}))
"""
    proc = _run(code, tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "site-packages" in out["control_file"]
    assert not out["control_file"].startswith(str(ROOT / "control"))
    assert out["vservo_control_file"].startswith(str(ROOT / "control"))
    assert out["dcgain"] == pytest.approx(2.0, abs=1e-12)
    assert out["y_end"] == pytest.approx(2.0, abs=1e-3)  # e^-10 away from the DC gain
    assert out["traj_len"] > 100 and out["has_tracker"]


def test_only_vservo_is_a_top_level_import_name(tmp_path):
    """The installed distribution declares ``vservo`` as its only top-level name, and the old
    generic names are not importable from an unrelated folder."""
    code = r"""
import importlib.util, json
from importlib.metadata import distribution
d = distribution("vservo")
top = (d.read_text("top_level.txt") or "").split()
print(json.dumps({"top": top, "found": {n: importlib.util.find_spec(n) is not None
                                          for n in ("vision", "servo", "scenes", "vservo")}}))
"""
    proc = _run(code, tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["top"] == ["vservo"]
    assert out["found"] == {"vision": False, "servo": False, "scenes": False, "vservo": True}


@pytest.mark.slow
def test_wheel_holds_vservo_only(tmp_path):
    """A built wheel contains ``vservo/...`` files only (plus its metadata), scene assets included."""
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if proc.returncode != 0 and "No module named" in proc.stderr:
        pytest.skip(f"cannot build a wheel here: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    (whl,) = tmp_path.glob("vservo-*.whl")
    names = zipfile.ZipFile(whl).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"vservo", next(t for t in tops if t.endswith(".dist-info"))}
    assert "vservo/scenes/builtin/default.toml" in names
    assert "vservo/scenes/assets/grace_hopper.jpg" in names
    assert any(n.startswith("vservo/servo/app/cli.py") for n in names)
