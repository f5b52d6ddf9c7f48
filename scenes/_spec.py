"""Reading scene TOML with messages that name the file and the field.

A ``Fields`` wraps one TOML table and knows where it came from (``file: targets[2].radius``),
so that every bad value is reported as ``<file>: <field>: expected ..., got ...``.
"""

from __future__ import annotations

import math
from typing import Any, NoReturn

import numpy as np

__all__ = ["Fields", "SceneError", "read_toml"]


class SceneError(ValueError):
    """A scene file is malformed: the message names the file and the field."""


_MISSING = object()


def read_toml(p) -> dict:
    """The TOML document of the file ``p`` (an existing file); ``SceneError`` naming the file when
    it is not valid TOML or not text. THE reader of scene, robot and target files."""
    try:
        text = p.read_text()
    except UnicodeDecodeError:
        raise SceneError(f"{p}: not a text file") from None
    return parse_toml(text, str(p))


def parse_toml(text: str, source: str) -> dict:
    """:func:`read_toml` of a file's text (``source`` names it in the error)."""
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{source}: not valid TOML ({exc})") from None


class Fields:
    """Typed access to one TOML table, tracking the unread keys."""

    def __init__(self, table: Any, source: str, where: str = ""):
        self.source = source
        self.where = where
        if not isinstance(table, dict):
            raise SceneError(f"{source}: {where or 'top level'}: expected a table, got {type(table).__name__}")
        self.table = table
        self.read: set[str] = set()

    def _name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str, msg: str) -> NoReturn:
        raise SceneError(f"{self.source}: {self._name(key)}: {msg}")

    def has(self, key: str) -> bool:
        return key in self.table

    def raw(self, key: str, default=_MISSING):
        self.read.add(key)
        if key not in self.table:
            if default is _MISSING:
                self.fail(key, "missing field")
            return default
        return self.table[key]

    def text(self, key: str, default=_MISSING, choices=None) -> str:
        val = self.raw(key, default)
        if not isinstance(val, str):
            self.fail(key, f"expected a string, got {val!r}")
        if choices is not None and val not in choices:
            self.fail(key, f"expected one of {', '.join(map(repr, choices))}, got {val!r}")
        return val

    def num(self, key: str, default=_MISSING, lo=None, hi=None, positive=False) -> float:
        val = self.raw(key, default)
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
            self.fail(key, f"expected a finite number, got {val!r}")
        if positive and not val > 0:
            self.fail(key, f"expected a number > 0, got {val!r}")
        if lo is not None and val < lo:
            self.fail(key, f"expected a number >= {lo}, got {val!r}")
        if hi is not None and val > hi:
            self.fail(key, f"expected a number <= {hi}, got {val!r}")
        return float(val)

    def integer(self, key: str, default=_MISSING, lo=None) -> int:
        val = self.raw(key, default)
        if isinstance(val, bool) or not isinstance(val, int):
            self.fail(key, f"expected an integer, got {val!r}")
        if lo is not None and val < lo:
            self.fail(key, f"expected an integer >= {lo}, got {val!r}")
        return int(val)

    def bool(self, key: str, default=_MISSING) -> bool:
        val = self.raw(key, default)
        if not isinstance(val, bool):
            self.fail(key, f"expected true or false, got {val!r}")
        return val

    def vec(self, key: str, n: int | None = None, default=_MISSING) -> Any:  # ndarray, or the default
        val = self.raw(key, default)
        if val is None and default is None:
            return None
        try:
            arr = np.asarray(val, dtype=float)
        except (TypeError, ValueError):
            self.fail(key, f"expected a list of numbers, got {val!r}")
        if arr.ndim != 1 or (n is not None and arr.size != n):
            self.fail(key, f"expected a list of {n if n else 'some'} numbers, got {val!r}")
        if not np.all(np.isfinite(arr)):
            self.fail(key, f"expected finite numbers, got {val!r}")
        return arr

    def array(self, key: str, cols: int, default=_MISSING, min_rows: int = 1) -> np.ndarray:
        val = self.raw(key, default)
        try:
            arr = np.asarray(val, dtype=float)
        except (TypeError, ValueError):
            self.fail(key, f"expected a list of [{cols} numbers], got {val!r}")
        if arr.ndim != 2 or arr.shape[1] != cols or arr.shape[0] < min_rows:
            self.fail(key, f"expected at least {min_rows} rows of {cols} numbers, got {val!r}")
        if not np.all(np.isfinite(arr)):
            self.fail(key, f"expected finite numbers, got {val!r}")
        return arr

    def color(self, key: str, default=_MISSING) -> np.ndarray:
        """RGB colour, floats in [0, 1] or integers 0-255."""
        val = self.raw(key, default)
        arr = np.asarray(val, dtype=float) if isinstance(val, (list, tuple)) else None
        if arr is None or arr.shape not in ((3,), (4,)) or not np.all(np.isfinite(arr)):
            self.fail(key, f"expected [r, g, b] (0-1 floats or 0-255 integers), got {val!r}")
        if all(isinstance(v, int) and not isinstance(v, bool) for v in val) and arr.max() > 1:
            arr = arr / 255.0
        if arr.min() < 0 or arr.max() > 1:
            self.fail(key, f"expected colour components in [0, 1] or 0-255, got {val!r}")
        return arr[:3]

    def table_(self, key: str, default=_MISSING) -> Fields:
        val = self.raw(key, default)
        return Fields(val if val is not None else {}, self.source, self._name(key))

    def tables(self, key: str) -> list[Fields]:
        val = self.raw(key, [])
        if not isinstance(val, list):
            self.fail(key, f"expected an array of tables ([[{key}]]), got {type(val).__name__}")
        return [Fields(v, self.source, f"{self._name(key)}[{i}]") for i, v in enumerate(val)]

    def pose(self, key: str, default=_MISSING) -> tuple[float, float, float]:
        """A planar robot pose ``[x, y, phi_deg]`` -> (x, y, phi_rad)."""
        val = self.raw(key, default)
        try:
            arr = np.asarray(val, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
            self.fail(key, f"expected a pose [x, y, phi_deg], got {val!r}")
        return float(arr[0]), float(arr[1]), math.radians(float(arr[2]))

    def check_unknown(self) -> None:
        extra = sorted(set(self.table) - self.read)
        if extra:
            self.fail(extra[0], "unknown field")
