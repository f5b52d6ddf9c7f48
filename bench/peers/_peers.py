"""Shared helpers of the peer benchmarks: which vservo tree to import, alternating timing, output.

Each ``bench/peers/<stage>.py`` compares one stage of vservo with a peer library on the same
input, in one process, alternating rounds (ours, peer, ours, peer, ...) so that the load of a
shared machine hits both alike; it prints one row per case with the medians and the ratio
``peer time / our time`` (> 1: we are faster). ``bench/peers/run.py`` runs them all, for this
tree and optionally for a baseline checkout (``--base DIR``), and prints the table side by side.

``--tree DIR`` chooses the vservo source tree: the environment of the peers (``.venv-peers``)
does not install vservo; its four packages are imported from ``DIR`` through a staging folder
of links ``build/peers-tree/<name>/vservo/{vision,control,scenes,servo}`` (the same mapping as
the pyproject's ``package-dir``), so one environment times any checkout.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
PACKAGES = ("vision", "control", "scenes", "servo")


def use_tree(tree: str | os.PathLike) -> Path:
    """Make ``import vservo.*`` load the packages of source tree ``tree``; returns its path."""
    tree = Path(tree).resolve()
    sys.path.insert(0, str(stage_tree(tree)))
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    return tree


def stage_tree(tree: str | os.PathLike) -> Path:
    """The staging folder whose ``vservo`` package links to the four packages of ``tree``
    (created when missing): put it first on ``sys.path`` to import that tree's vservo."""
    tree = Path(tree).resolve()
    for name in PACKAGES:
        if not (tree / name / "__init__.py").is_file():
            raise SystemExit(f"--tree: {tree} is not a vservo source tree (no {name}/__init__.py)")
    tag = hashlib.sha1(str(tree).encode()).hexdigest()[:10]
    stage = ROOT / "build" / "peers-tree" / f"{tree.name}-{tag}"
    pkg = stage / "vservo"
    pkg.mkdir(parents=True, exist_ok=True)
    (pkg / "__init__.py").touch()
    for name in PACKAGES:
        link = pkg / name
        if not link.is_symlink():
            link.symlink_to(tree / name)
    return stage


def parser(doc: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
    p.add_argument("--tree", default=str(ROOT), help="vservo source tree to time (default: this checkout)")
    p.add_argument("--rounds", type=int, default=15, help="alternating rounds per case (default 15)")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON to FILE")
    return p


def alternate(fns: dict[str, Callable[[], object]], rounds: int, inner: int = 1, warmup: int = 1) -> dict[str, float]:
    """Median time [s] per call of each function, timed in alternating rounds.

    Round r times ``inner`` calls of every function in turn (the order rotates each round),
    after ``warmup`` untimed rounds.
    """
    names = list(fns)
    times: dict[str, list[float]] = {n: [] for n in names}
    for r in range(warmup + rounds):
        order = names[r % len(names) :] + names[: r % len(names)]
        for n in order:
            f = fns[n]
            t0 = time.perf_counter()
            for _ in range(inner):
                f()
            dt = (time.perf_counter() - t0) / inner
            if r >= warmup:
                times[n].append(dt)
    return {n: statistics.median(v) for n, v in times.items()}


def row(stage: str, case: str, ours: float, peer: float, peer_name: str, note: str = "", **extra) -> dict:
    """One result row: times in seconds, ratio = peer / ours."""
    return {
        "stage": stage,
        "case": case,
        "peer": peer_name,
        "ours_s": ours,
        "peer_s": peer,
        "ratio": peer / ours if ours > 0 else float("nan"),
        "note": note,
        **extra,
    }


def _t(s: float) -> str:
    return f"{s * 1e6:.1f} µs" if s < 1e-3 else f"{s * 1e3:.2f} ms"


def emit(rows: list[dict], json_path: str | None, tree: Path) -> None:
    """Print the rows (case, ours, peer, ratio) and write them as JSON when asked."""
    print(f"# tree {tree}")
    for r in rows:
        print(
            f"{r['stage']:<8} {r['case']:<44} ours {_t(r['ours_s']):>10}  {r['peer']:<22} {_t(r['peer_s']):>10}"
            f"  ratio {r['ratio']:6.2f}  {r['note']}"
        )
    if json_path:
        Path(json_path).write_text(json.dumps({"tree": str(tree), "rows": rows}, indent=2))
