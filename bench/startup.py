"""Start-up time of the ``vservo`` console script against a bare Python start.

Each round starts, as fresh subprocesses in turn (the order rotates every round): ``python -c
pass`` (bare), ``vservo --help`` and ``vservo profile`` on a small path (a quarter circle of 50
samples, ``--json``), for this tree and, with ``--base DIR``, for another checkout. ``vservo``
is started as the console script does (``from vservo.servo.app.cli import main``) through a
staging folder of links first on ``sys.path`` (``bench/peers/_peers.stage_tree``), so one
interpreter times any checkout. Printed: the median wall time of each start and the median over
rounds of (start - bare start in the same round): the issue's target is that difference
<= 0.3 s for ``--help`` and the small profile.

Bytecode: Python caches compiled modules (``__pycache__``) on the first start of any install;
this machine's environment sets ``PYTHONDONTWRITEBYTECODE=1``, which makes every start compile
vservo's sources again (+30-50 ms). By default the children run without it, after one untimed
warm-up start that writes the caches, as a user's install would; ``--no-bytecode`` keeps the
variable.

Usage: ``.venv/bin/python bench/startup.py [--rounds N] [--base DIR] [--json FILE]``.
"""

from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _common  # noqa: F401  (puts the repo on sys.path)
from _common import report

sys.path.insert(0, str(Path(__file__).resolve().parent / "peers"))
from _peers import ROOT, stage_tree  # noqa: E402


def _launcher(stage: Path) -> str:
    return f"import sys; sys.path.insert(0, {str(stage)!r}); from vservo.servo.app.cli import main; sys.exit(main())"


def _small_path(folder: Path) -> Path:
    p = folder / "quarter.csv"
    rows = ["x,y"] + [f"{math.cos(t):.9f},{math.sin(t):.9f}" for t in (k / 49 * math.pi / 2 for k in range(50))]
    p.write_text("\n".join(rows) + "\n")
    return p


def _run(cmd: list[str], env: dict, cwd: str) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[:3])}...: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    return dt


def main(argv=None) -> int:
    p = _common.parser(__doc__.strip().splitlines()[0])
    p.add_argument("--rounds", type=int, default=15, help="alternating rounds (default 15)")
    p.add_argument("--base", default=None, help="another vservo checkout, timed in the same rounds ('before')")
    p.add_argument("--no-bytecode", action="store_true", help="keep PYTHONDONTWRITEBYTECODE (compile every start)")
    args = p.parse_args(argv)
    env = dict(os.environ)
    if not args.no_bytecode:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    trees = {"this": ROOT} | ({"base": Path(args.base).resolve()} if args.base else {})
    with tempfile.TemporaryDirectory() as tmp:
        path = _small_path(Path(tmp))
        prof = ["profile", "--path", str(path), "--at-max", "0.5", "--ar-max", "0.5", "--json"]
        cases: dict[str, list[str]] = {"bare": [sys.executable, "-c", "pass"]}
        for label, tree in trees.items():
            launch = [sys.executable, "-c", _launcher(stage_tree(tree))]
            cases[f"{label}: vservo --help"] = [*launch, "--help"]
            cases[f"{label}: vservo profile (50 samples)"] = [*launch, *prof]
        for cmd in cases.values():  # warm-up: bytecode caches, file system caches
            _run(cmd, env, tmp)
        names = list(cases)
        times: dict[str, list[float]] = {n: [] for n in names}
        over: dict[str, list[float]] = {n: [] for n in names}
        for r in range(args.rounds):
            k = r % len(names)
            got = {n: _run(cases[n], env, tmp) for n in names[k:] + names[:k]}
            for n in names:
                times[n].append(got[n])
                over[n].append(got[n] - got["bare"])
    rows = [
        {
            "case": n,
            "median_ms": 1e3 * statistics.median(times[n]),
            "over_bare_ms": 1e3 * statistics.median(over[n]),
            "target": "" if n == "bare" else "over bare <= 300 ms",
        }
        for n in names
    ]
    report(
        f"start-up, {args.rounds} alternating rounds, bytecode {'not cached' if args.no_bytecode else 'cached'}",
        rows,
        [
            ("case", "case"),
            ("median_ms", "median [ms]"),
            ("over_bare_ms", "minus bare, median [ms]"),
            ("target", "target"),
        ],
        args.json,
        {"trees": {k: str(v) for k, v in trees.items()}},
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
