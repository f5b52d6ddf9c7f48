"""Run every peer benchmark (bench/peers/<stage>.py) and print one ratio table.

    .venv-peers/bin/python bench/peers/run.py [--base DIR] [--rounds N] [--only ibvs,tags,...]

Each stage runs in its own process (one process per comparison: ours and the peer alternate
inside it). With ``--base DIR`` (a checkout of an older vservo, e.g. main before a change)
each stage runs for that tree too, right after this one, and the table shows both ratios
side by side: ``before`` (DIR) and ``after`` (this tree). Ratio = peer time / our time: > 1
means vservo is faster. ``make bench-peers [BASE=DIR]`` creates the environment and runs this.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
STAGES = ["ibvs", "tags", "profile", "mpc", "pso"]


def _run(stage: str, tree: Path, rounds: int | None) -> tuple[list[dict], str]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "rows.json"
        cmd = [sys.executable, str(HERE / f"{stage}.py"), "--tree", str(tree), "--json", str(out)]
        if rounds:
            cmd += ["--rounds", str(rounds)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0 or not out.is_file():
            return [], f"{stage} on {tree}: failed (exit {proc.returncode})\n{proc.stderr[-2000:]}"
        return json.loads(out.read_text())["rows"], proc.stdout


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--base", default=None, help="baseline vservo checkout for the 'before' column")
    ap.add_argument("--rounds", type=int, default=None, help="alternating rounds per case (default: each script's)")
    ap.add_argument("--only", default=None, help="comma-separated stages (default: all)")
    ap.add_argument("--json", default=None, help="write all rows as JSON to this file")
    args = ap.parse_args(argv)
    stages = args.only.split(",") if args.only else STAGES
    table, logs = [], []
    for stage in stages:
        after, log_a = _run(stage, ROOT, args.rounds)
        logs.append(log_a)
        before: list[dict] = []
        if args.base:
            before, log_b = _run(stage, Path(args.base).resolve(), args.rounds)
            logs.append(log_b)
        by_case = {r["case"]: r for r in before}
        for r in after:
            b = by_case.get(r["case"])
            table.append({**r, "ratio_before": None if b is None else b["ratio"]})
    for log in logs:
        print(log.rstrip())
    print("\n# peer time / our time (> 1: vservo faster), medians of alternating rounds")
    head = f"{'stage':<8} {'case':<46} {'peer':<26}"
    print(head + (f" {'before':>7}" if args.base else "") + f" {'after':>7}")
    for r in table:
        line = f"{r['stage']:<8} {r['case']:<46} {r['peer']:<26}"
        if args.base:
            line += f" {r['ratio_before']:7.2f}" if r["ratio_before"] is not None else f" {'-':>7}"
        print(line + f" {r['ratio']:7.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(table, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
