"""PEP 562 lazy attributes for the package ``__init__`` modules of vservo.

Each package lists its public names once, as ordinary ``from ._module import name`` lines
under ``if TYPE_CHECKING:`` (what type checkers and readers see). :func:`attach` reads those
lines from the ``__init__`` source (the idea of scientific-python's ``lazy_loader`` stubs) and
returns the module ``__getattr__``/``__dir__`` that import a submodule on the first use of one
of its names. So ``from vservo.control import velocity_profile`` loads ``control._profile``
and what it needs, not OpenCV or the MPC solvers.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from pathlib import Path


def _names(init_file: str) -> dict[str, str]:
    """``{public name: relative submodule}`` from the TYPE_CHECKING block of ``init_file``."""
    import ast  # here: only when a name is first looked up

    tree = ast.parse(Path(init_file).read_text(encoding="utf-8"))
    out: dict[str, str] = {}
    for node in tree.body:
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for stmt in node.body:
                if isinstance(stmt, ast.ImportFrom) and stmt.level == 1 and stmt.module:
                    for alias in stmt.names:
                        out[alias.asname or alias.name] = "." + stmt.module
    return out


def attach(package: str, init_file: str) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for the package ``package`` whose ``__init__`` is ``init_file``.

    The ``__init__`` source is read on the first look-up, not at import: a start that uses no
    name of the package (``vservo --help``) does not parse it."""
    tables: list[dict[str, str]] = []

    def _table() -> dict[str, str]:
        if not tables:
            tables.append(_names(init_file))
        return tables[0]

    def __getattr__(name: str) -> object:
        if name.startswith("__"):  # dunder probes (copy, pickle, doctest): never a public name
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        sub = _table().get(name)
        if sub is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(sub, package), name)
        setattr(sys.modules[package], name, value)  # later look-ups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(_table()))

    return __getattr__, __dir__
