"""Small shared helpers for the benchmark scripts: timing medians, table printing, JSON output."""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON to FILE ('-' for stdout)")
    p.add_argument("--repeat", type=int, default=None, help="timed repetitions per case")
    p.add_argument(
        "--tree", default=None, help="vservo source tree to time (default: the installed one; bench/trees.py uses it)"
    )
    return p


def use_tree(tree: str | None) -> None:
    """With ``tree``: ``import vservo.*`` loads that checkout's packages (a staging folder of
    links first on ``sys.path``, as bench/peers does). Call before importing vservo."""
    if tree:
        sys.path.insert(0, str(Path(__file__).resolve().parent / "peers"))
        from _peers import stage_tree

        sys.path.insert(0, str(stage_tree(tree)))


def median_time(fn, repeat: int, warmup: int = 3) -> tuple[float, list[float]]:
    """Median wall time [s] of ``fn()`` over ``repeat`` calls (after ``warmup`` untimed calls)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def report(
    title: str, rows: list[dict], columns: list[tuple[str, str]], json_path: str | None, extra: dict | None = None
) -> None:
    """Print ``rows`` as a table (columns = [(key, header)]) and optionally write JSON."""
    print(f"\n{title}")
    widths = [max(len(h), *(len(_fmt(r.get(k))) for r in rows)) for k, h in columns]
    print("  ".join(h.ljust(w) for (_, h), w in zip(columns, widths)))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(_fmt(r.get(k)).ljust(w) for (k, _), w in zip(columns, widths)))
    if json_path:
        doc = {
            "benchmark": title,
            "machine": platform.platform(),
            "python": platform.python_version(),
            "rows": rows,
            **(extra or {}),
        }
        write_json(doc, json_path)


def write_json(doc, json_path: str) -> None:
    """Write ``doc`` as indented JSON to ``json_path`` (``"-"``: stdout)."""
    text = json.dumps(doc, indent=2)
    if json_path == "-":
        print(text)
    else:
        Path(json_path).write_text(text + "\n")


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
    return "" if v is None else str(v)
