"""Run one benchmark script for this tree and another checkout in alternating processes.

    .venv/bin/python bench/trees.py teach.py --base DIR [--rounds N] [--key scene,features] [-- ARGS]

Round r runs ``bench/SCRIPT --tree <tree> --json FILE ARGS`` for both trees (the order
alternating every round), so the load of a shared machine hits both alike; then the median over
rounds of every numeric field of each row is printed per tree, rows matched by the ``--key``
fields. The script must take ``--tree`` (``_common.parser`` / ``_common.use_tree``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1 :]
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument("script", help="a script of bench/, e.g. teach.py")
    p.add_argument("--base", required=True, help="the other vservo checkout ('before')")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--key", default="features", help="comma-separated fields that name a row")
    args = p.parse_args(argv)
    trees = {"this": ROOT, "base": Path(args.base).resolve()}
    keys = args.key.split(",")
    got: dict[tuple, dict[str, list[float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for label in list(trees)[r % 2 :] + list(trees)[: r % 2]:
                out = Path(tmp) / f"{label}.json"
                cmd = [sys.executable, str(HERE / args.script), "--tree", str(trees[label]), "--json", str(out), *extra]
                proc = subprocess.run(cmd, capture_output=True, text=True)
                if proc.returncode != 0:
                    raise SystemExit(f"{' '.join(cmd)}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
                for row in json.loads(out.read_text())["rows"]:
                    k = (*(row.get(x) for x in keys), label)
                    for f, v in row.items():
                        if isinstance(v, (int, float)) and not isinstance(v, bool):
                            got.setdefault(k, {}).setdefault(f, []).append(float(v))
    print(f"# bench/{args.script}: medians of {args.rounds} alternating rounds per tree ({trees})")
    for k in sorted(got, key=lambda k: tuple(str(x) for x in k)):
        fields = "  ".join(f"{f} {statistics.median(v):.4g}" for f, v in got[k].items())
        print(f"{' / '.join(str(x) for x in k)}: {fields}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
