"""``vservo demo``: the main job on the built-in default scene, into a new run folder."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ._cliutil import add_json_flag, emit_json

HELP = "run the main job on the default scene (default start) into a new run folder"


def add_arguments(p) -> None:
    p.add_argument("--out", help="run folder (default: runs/demo-<date>-<time>)")
    add_json_flag(p)


def run(args) -> int:
    import cv2

    from scenes import load_scene, render

    from .cmd_snapshot import truth_json
    from ._cliutil import to_jsonable
    import json

    out = Path(args.out or f"runs/demo-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    scene = load_scene("default")
    outputs = {}
    for name, q in (("start", scene.start), ("goal", scene.goal)):
        wTc = scene.rig.wTc(q)
        frame = render(scene, wTc)
        cv2.imwrite(str(out / f"{name}.png"), frame.bgr)
        (out / f"{name}_truth.json").write_text(json.dumps(to_jsonable(truth_json(scene.truth(wTc))), indent=1))
        outputs[name] = str(out / f"{name}.png")
    if args.json:
        emit_json({"outputs": outputs, "scene": scene.name})
    print(f"demo: wrote {out}/ (start.png, goal.png and their ground truth)", file=sys.stderr)
    return 0
