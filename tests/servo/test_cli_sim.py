"""`vservo sim --config TOML --json`: the CLI.md contract (keys, exit codes, messages)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vservo.servo.app.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "data" / "sim" / "ibvs_4points.toml"


def test_example_config_converges_json(capsys):
    rc = main(["sim", "--config", str(EXAMPLE), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["converged"] is True
    for key in ("converged", "steps", "final_error_norm", "final_position_error_m", "final_rotation_error_rad", "seed"):
        assert key in out
    h = out["history"]
    assert len(h["error_norm"]) == len(h["camera_position"]) == out["steps"] + 1
    assert all(len(p) == 3 for p in h["camera_position"])
    assert out["final_error_norm"] < 1e-4 and out["final_position_error_m"] < 1e-3


def test_not_converged_exits_1(tmp_path, capsys):
    cfg = tmp_path / "short.toml"
    cfg.write_text(EXAMPLE.read_text().replace("max_steps = 500", "max_steps = 5"))
    rc = main(["sim", "--config", str(cfg), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and out["converged"] is False and out["reason"] == "max_steps"


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("gain = 0.5 ", "gain = -1 ", "gain"),
        ('interaction = "current"', 'interaction = "best"', "interaction"),
        ('features = "points"', 'features = "blobs"', "features"),
        ("fx = 800.0", "fx = 'a'", "camera.fx"),
        ('robot = "camera"', 'robot = "drone"', "robot"),
        ('depth = "true"', "depth = -2.0", "depth"),
        ("max_steps = 500", "max_steps = 0", "max_steps"),
        ("seed = 0", "sed = 0", "sed"),
    ],
)
def test_bad_config_exits_2_naming_the_key(tmp_path, capsys, old, new, key):
    text = EXAMPLE.read_text()
    assert old in text
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text.replace(old, new, 1))
    rc = main(["sim", "--config", str(cfg), "--json"])
    err = capsys.readouterr().err
    assert rc == 2
    assert f"'{key}'" in err and len(err.strip().splitlines()) == 1


def test_missing_file_exits_2(capsys):
    assert main(["sim", "--config", "/nonexistent.toml"]) == 2
    assert "--config" in capsys.readouterr().err


def test_servo_import_does_not_pull_cli():
    import subprocess
    import sys

    code = "import sys, servo; print('servo.app.cli' in sys.modules, 'servo.app' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
