"""Regenerate the replay sample in this folder (needs an off-screen GL context: EGL).

Runs ``vservo teach --scene default --save-frames`` into a temporary folder and keeps:

- ``servo.mp4``: the servo-phase camera frames (mp4v, at 1/dt frames per second, no overlay);
- ``reference.png``: the reference image (rendered at the goal);
- ``camera.yaml``: the scene camera's calibration (OpenCV FileStorage YAML, ``vision.save_camera``);
- ``config.toml``: the teach run's configuration (robot, mount, scheme, features, gains, feature
  model), with the machine-specific ``scene_source`` path removed.

Replay it with::

    .venv/bin/vservo replay data/sample/servo.mp4 --reference data/sample/reference.png \\
        --camera data/sample/camera.yaml --config data/sample/config.toml --out runs/replay-sample

Usage: ``.venv/bin/python data/sample/make_sample.py [--max-steps N] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

MAX_BYTES = 2 * 1024 * 1024


def make_sample(out: Path, max_steps: int = 600) -> dict:
    import contextlib
    import io

    import cv2
    import tomli_w

    from vservo.scenes import load_scene
    from vservo.servo.app.cli import main
    from vservo.vision import save_camera

    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="vservo-sample-") as tmp:
        run = Path(tmp) / "teach"
        with contextlib.redirect_stdout(io.StringIO()):
            rc = main(
                [
                    "teach",
                    "--scene",
                    "default",
                    "--out",
                    str(run),
                    "--save-frames",
                    "--no-video",
                    "--max-steps",
                    str(max_steps),
                    "--json",
                ]
            )
        if rc not in (0, 1):
            raise SystemExit(f"teach failed with exit code {rc}")
        doc = tomllib.loads((run / "config.toml").read_text())
        dt = float(doc["servo"]["dt"])
        frames = sorted((run / "frames").glob("frame_*.png"))
        first = cv2.imread(str(frames[0]))
        h, w = first.shape[:2]
        vw = cv2.VideoWriter(str(out / "servo.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 1.0 / dt, (w, h))
        for f in frames:
            vw.write(cv2.imread(str(f)))
        vw.release()
        shutil.copyfile(run / "reference.png", out / "reference.png")
        save_camera(load_scene("default").camera, out / "camera.yaml")
        doc.get("run", {}).pop("scene_source", None)
        (out / "config.toml").write_text(tomli_w.dumps(doc))
    files = {p.name: p.stat().st_size for p in sorted(out.iterdir()) if p.is_file()}
    total = sum(files.values())
    if total > MAX_BYTES:
        raise SystemExit(f"sample is {total / 1e6:.2f} MB (> 2 MB): use a smaller --max-steps")
    return {"frames": len(frames), "files": files, "total_bytes": total}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--max-steps",
        type=int,
        default=600,
        help="servo-phase step limit (default 600; the default scene converges in under 100)",
    )
    ap.add_argument("--out", default=str(HERE), help="output folder (default: this folder)")
    a = ap.parse_args()
    info = make_sample(Path(a.out), a.max_steps)
    print(f"{info['frames']} frames, {info['total_bytes'] / 1e6:.2f} MB: {info['files']}")
