"""End-to-end ``vservo replay --features keypoints`` frames/s, this tree against another checkout.

The inputs, made once at the start in a temporary folder:

- ``poster``: 60 frames at 640x480 rendered (EGL) along the final approach of the ``poster``
  scene (``bench/replay.py``'s path), mp4v, with the reference rendered at the goal;
- ``real``: the real static-camera clip of ``data/real`` (40 frames, 768x576, people walking),
  resized to 640x480 (``INTER_AREA``), its first frame as the reference;
- ``real-moving``: the real hand-held clip (45 frames, 640x272) as it is, first frame as the
  reference (the replay goes ok, partial, lost as the camera moves away).

Each round runs, as fresh processes in turn (the order rotating every round), ``vservo replay``
of each input with and without the annotated video (``--no-plots``) for every tree; the
summary's ``fps`` (frames over the loop's wall time: decoding, the servo step, log, video) is
collected and the medians printed. The trees are imported through staging folders of links
(``bench/peers/_peers.stage_tree``), so ``--base DIR`` times any checkout, e.g. main before a
change: ``git archive <commit> | tar -x -C DIR``.

Usage: ``.venv/bin/python bench/replay_trees.py [--base DIR] [--rounds N] [--json FILE]``.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import _common  # noqa: F401  (puts the repo on sys.path)
import cv2
from _common import report
from replay import render_frames

sys.path.insert(0, str(Path(__file__).resolve().parent / "peers"))
from _peers import ROOT, stage_tree  # noqa: E402

REAL = ROOT / "data" / "real"


def _write_mp4(path: Path, frames_bgr, fps: float) -> None:
    h, w = frames_bgr[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    for f in frames_bgr:
        vw.write(f)
    vw.release()


def _camera_file(path: Path, w: int, h: int) -> None:
    from vservo.vision import Camera, save_camera

    f = 0.9 * w  # a 58-degree horizontal field of view: the clips' calibrations are unknown
    save_camera(Camera(fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2, width=w, height=h), path)


def make_inputs(tmp: Path) -> dict[str, tuple[Path, Path, Path]]:
    """name -> (video, reference image, camera file)."""
    out = {}
    scene, ref_rgb, frames = render_frames(60, "poster")
    d = tmp / "poster"
    d.mkdir()
    _write_mp4(d / "in.mp4", [cv2.cvtColor(f, cv2.COLOR_RGB2BGR) for f in frames], 20.0)
    cv2.imwrite(str(d / "ref.png"), cv2.cvtColor(ref_rgb, cv2.COLOR_RGB2BGR))
    from vservo.vision import save_camera

    save_camera(scene.camera, d / "cam.yaml")
    out["poster"] = (d / "in.mp4", d / "ref.png", d / "cam.yaml")
    for name, clip, size in (("real", "static_camera.mp4", (640, 480)), ("real-moving", "moving_camera.mp4", None)):
        cap = cv2.VideoCapture(str(REAL / clip))
        fps = cap.get(cv2.CAP_PROP_FPS) or 10.0
        frames = []
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            frames.append(cv2.resize(bgr, size, interpolation=cv2.INTER_AREA) if size else bgr)
        cap.release()
        d = tmp / name
        d.mkdir()
        _write_mp4(d / "in.mp4", frames, fps)
        cv2.imwrite(str(d / "ref.png"), frames[0])
        _camera_file(d / "cam.yaml", frames[0].shape[1], frames[0].shape[0])
        out[name] = (d / "in.mp4", d / "ref.png", d / "cam.yaml")
    return out


def _replay(stage: Path, inp: tuple[Path, Path, Path], video: bool, out: Path, env: dict) -> dict:
    launch = f"import sys; sys.path.insert(0, {str(stage)!r}); from vservo.servo.app.cli import main; sys.exit(main())"
    cmd = [sys.executable, "-c", launch, "replay", str(inp[0]), "--reference", str(inp[1]), "--camera", str(inp[2])]
    cmd += ["--features", "keypoints", "--out", str(out), "--no-plots", "--json", "--force"]
    cmd += [] if video else ["--no-video"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=out.parent)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"replay {inp[0]} ({stage}): exit {proc.returncode}\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout)


def main(argv=None) -> int:
    p = _common.parser(__doc__.strip().splitlines()[0])
    p.add_argument("--rounds", type=int, default=5, help="alternating rounds (default 5)")
    p.add_argument("--base", default=None, help="another vservo checkout ('before'), timed in the same rounds")
    p.add_argument("--inputs", default="poster,real,real-moving", help="comma-separated inputs (default all)")
    args = p.parse_args(argv)
    trees = {"this": ROOT} | ({"base": Path(args.base).resolve()} if args.base else {})
    stages = {k: stage_tree(v) for k, v in trees.items()}
    env = {**os.environ, "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM", "egl")}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    with tempfile.TemporaryDirectory(prefix="bench-replay-trees-") as tmpd:
        tmp = Path(tmpd)
        inputs = {k: v for k, v in make_inputs(tmp).items() if k in args.inputs.split(",")}
        cases = [(t, n, v) for n in inputs for v in (False, True) for t in trees]
        fps: dict[tuple, list[float]] = {c: [] for c in cases}
        ok: dict[tuple, str] = {}
        for r in range(args.rounds + 1):  # round 0: warm-up (bytecode, file caches)
            k = r % len(cases)
            for c in cases[k:] + cases[:k]:
                t, n, v = c
                d = _replay(stages[t], inputs[n], v, tmp / f"out-{t}-{n}-{int(v)}", env)
                if r:
                    fps[c].append(d["fps"])
                ok[c] = f"{d['frames_ok']}+{d['frames_partial']}/{d['frames']}"
    rows = [
        {
            "input": n,
            "video": "yes" if v else "no",
            "tree": t,
            "fps": statistics.median(fps[(t, n, v)]),
            "ok": ok[(t, n, v)],
        }
        for (t, n, v) in cases
    ]
    report(
        f"vservo replay --features keypoints, frames/s, median of {args.rounds} alternating rounds (target >= 30 at 640x480)",
        rows,
        [("input", "input"), ("video", "video"), ("tree", "tree"), ("fps", "frames/s"), ("ok", "ok+partial/frames")],
        args.json,
        {"trees": {k: str(v) for k, v in trees.items()}, "rounds": args.rounds},
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
