"""Helpers shared by the command-line tests of several folders (a module name of its own: every
test folder has a conftest): run ``vservo`` in-process, read a log."""

from __future__ import annotations

import contextlib
import csv
import io


def vservo(*args) -> tuple[int, str, str]:
    """Run ``vservo ARGS`` in-process: (exit code, stdout, stderr)."""
    from vservo.servo.app.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def read_rows(path) -> list[dict]:
    """A CSV log (log.csv) as a list of rows of strings (exact: the floats as written)."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
