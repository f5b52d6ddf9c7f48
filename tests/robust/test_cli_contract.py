"""The exit-code and error contract of shared/CLI.md beyond bad input: negative numbers in poses,
internal errors (3, one line, ``--debug`` shows the traceback), interrupts (130 / 143), path errors."""

from __future__ import annotations

import json
import math

import pytest
from _robust import vservo


def test_negative_numbers_in_a_pose_are_values():
    rc, out, err = vservo("track", "--trajectory", "circle", "--start", "-0.3,0.5,29", "--json")
    assert rc == 0, err
    x, y, phi = json.loads(out)["start"]
    assert (x, y) == (-0.3, 0.5) and math.isclose(phi, math.radians(29), abs_tol=1e-12)


def test_a_negative_value_reaches_its_check():
    """``--v-start -0.5`` is a value (refused by its range check), not "expected one argument"."""
    rc, _, err = vservo("profile", "--path", "x.csv", "--at-max", "1", "--ar-max", "1", "--v-start", "-0.5")
    assert rc == 2 and "--v-start" in err and ">= 0" in err and "expected one argument" not in err


@pytest.mark.render
def test_snapshot_at_a_negative_pose(files):
    out = f"{files['tmp']}/../neg.png"
    rc, doc, err = vservo("snapshot", "--pose", "-1,-0.5,-20", "--out", out, "--size", "160x120", "--json")
    assert rc == 0, err
    x, y, phi = json.loads(doc)["pose"]
    assert (x, y) == (-1.0, -0.5) and math.isclose(phi, math.radians(-20), abs_tol=1e-12)


@pytest.fixture
def failing_scenes(monkeypatch):
    """``vservo scenes`` made to raise the exception put in ``box[0]``."""
    from vservo.servo.app import cmd_scenes

    box: list[BaseException] = []

    def run(args):
        raise box[0]

    monkeypatch.setattr(cmd_scenes, "run", run)
    return box


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


def test_internal_error_is_exit_3_one_line(failing_scenes):
    failing_scenes.append(RuntimeError("boom"))
    rc, out, err = vservo("scenes")
    line = _one_line(err)
    assert rc == 3 and out == "" and "internal error: RuntimeError: boom" in line and "--debug" in line
    rc, out, err = vservo("scenes", "--json")
    assert rc == 3 and json.loads(out)["error"]["code"] == 3 and "Traceback" not in err


def test_debug_shows_the_traceback(failing_scenes):
    failing_scenes.append(RuntimeError("boom"))
    for argv in (("--debug", "scenes"), ("scenes", "--debug")):
        rc, _, err = vservo(*argv)
        assert rc == 3 and "Traceback (most recent call last)" in err and "RuntimeError: boom" in err


@pytest.mark.parametrize(
    "exc, code, needle",
    [
        (KeyboardInterrupt(), 130, "SIGINT"),
        (PermissionError(13, "Permission denied", "/some/where.png"), 2, "/some/where.png"),
        (FileNotFoundError(2, "No such file or directory", "/no/file"), 2, "/no/file"),
        (MemoryError(), 3, "out of memory"),
        (UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte"), 2, "binary"),
    ],
    ids=["sigint", "permission", "missing", "memory", "binary"],
)
def test_exceptions_map_to_the_contract(failing_scenes, exc, code, needle):
    failing_scenes.append(exc)
    rc, out, err = vservo("scenes", "--json")
    assert rc == code and needle in _one_line(err) and "Traceback" not in err
    doc = json.loads(out)
    assert doc["error"]["code"] == code and needle in doc["error"]["message"]


def test_sigterm_interrupt_is_143(failing_scenes):
    class Term(KeyboardInterrupt):
        signum = 15

    failing_scenes.append(Term())
    rc, _, err = vservo("scenes")
    assert rc == 143 and "SIGTERM" in err


def test_no_command_is_bad_input():
    rc, _, err = vservo()
    assert rc == 2 and "usage" in err


def test_help_exits_0(capsys):
    from vservo.servo.app.cli import main

    assert main(["teach", "--help"]) == 0
    assert "--out" in capsys.readouterr().out
