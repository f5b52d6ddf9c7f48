"""``vservo scenes``: list the built-in scenes."""

from __future__ import annotations

import math
import sys
from typing import Any

from ._cliutil import add_json_flag, emit_json

HELP = "list the built-in scenes"


def add_arguments(p) -> None:
    add_json_flag(p)


def run(args) -> int:
    from vservo.scenes import builtin_scenes, load_scene

    rows: list[dict[str, Any]] = []
    for name in builtin_scenes():
        s = load_scene(name)
        rows.append(
            {
                "name": s.name,
                "description": s.description,
                "goal": list(s.goal),
                "start": list(s.start),
                "targets": [{"name": t.name, "kind": t.kind} for t in s.targets],
            }
        )
    if args.json:
        emit_json({"scenes": rows})
    else:
        for r in rows:
            g, st = r["goal"], r["start"]
            print(f"{r['name']:10s} {r['description']}", file=sys.stdout)
            print(
                f"{'':10s} goal {g[0]:.2f},{g[1]:.2f},{math.degrees(g[2]):.0f}  "
                f"start {st[0]:.2f},{st[1]:.2f},{math.degrees(st[2]):.0f}",
                file=sys.stdout,
            )
    return 0
