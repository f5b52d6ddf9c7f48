"""Replay throughput: frames per second on 640x480 frames of the default scene, for dots and tags,
with and without the video.

Frames are rendered once (EGL) along the final approach (robot 0.35 m to 0.02 m before the goal,
with a little heading wobble), then replayed:

- ``memory``: frames already decoded (RGB arrays): THE loop's servo phase on a recorded world
  (``servo_step`` + a CSV row), optionally writing the raw frames to an mp4v video;
- ``mp4``: end to end with ``run_replay`` from an mp4v file (decoding, log, summary; no plots).

Also per-frame medians of the stages: ``servo_step``, the feature measurement alone
(the kind's ``measure``), the mp4v write, and the mp4 decode.

Usage: ``.venv/bin/python bench/replay.py [--frames N] [--repeat R] [--json FILE]``.
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from pathlib import Path

import _common  # noqa: F401  (puts the repo on sys.path)
import cv2
from _common import parser, report

#: the scene each feature kind is replayed on (keypoints need the textured poster)
SCENES = {"dots": "default", "tags": "default", "keypoints": "poster"}


def render_frames(n: int, scene_name: str = "default"):
    from vservo.scenes import load_scene, render

    scene = load_scene(scene_name)
    gx, gy, gphi = scene.goal
    frames = []
    for j in range(n):
        s = j / max(n - 1, 1)
        d = 0.35 - 0.33 * s
        phi = gphi + math.radians(3.0) * math.sin(2 * math.pi * s)
        q = (gx - d * math.cos(gphi), gy - d * math.sin(gphi) + 0.02 * math.sin(math.pi * s), phi)
        frames.append(render(scene, scene.rig.wTc(q), scene.camera, depth=False).rgb)
    ref = render(scene, scene.rig.wTc(scene.goal), scene.camera, depth=False).rgb
    return scene, ref, frames


def case_setup(scene, ref_rgb, features):
    from vservo.servo.app import reference_from_scene, servo_config_for

    cfg = servo_config_for(scene, "ibvs", features, 0.05)
    reference, _, _ = reference_from_scene(ref_rgb, scene.camera, scene, cfg)
    return cfg, reference


def loop(frames, reference, cfg, camera, video_path=None, log_path=None):
    """THE loop's servo phase on decoded frames (a recorded world), one CSV row per frame and
    optionally the (raw) frames to an mp4v video; returns (wall time [s], statuses)."""
    import csv

    from vservo.servo.app import RecordedWorld, servo_phase
    from vservo.vision import Frame

    fr = [Frame(i, f"{i}", i * cfg.dt, img) for i, img in enumerate(frames)]
    cols = ["frame", "t", "status", "v", "omega", "feature_error_px", "margin", "n_features", "stop_rule"]
    f = open(log_path, "w", newline="")  # noqa: SIM115
    w = csv.writer(f)
    w.writerow(cols)
    vw = None
    if video_path:
        vw = cv2.VideoWriter(str(video_path), cv2.VideoWriter_fourcc(*"mp4v"), 20.0, (camera.width, camera.height))
    statuses = []

    def record(frame, status, res, detail):
        r = (
            frame.index,
            frame.t,
            status,
            res.v,
            res.omega,
            res.feature_error_px,
            res.margin,
            res.n_features,
            res.stop_rule,
        )
        w.writerow([repr(x) if isinstance(x, float) else x for x in r])
        f.flush()
        if vw is not None:
            vw.write(cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR))
        statuses.append(status)

    t0 = time.perf_counter()
    servo_phase(RecordedWorld(fr, camera, cfg.dt), reference, cfg, record, until_stop_rule=False)
    if vw is not None:
        vw.release()
    f.close()
    return time.perf_counter() - t0, statuses


def stage_times(frames, reference, cfg, camera, tmp: Path):
    """Per-frame medians [ms] of the stages."""
    from vservo.servo.app import StepState, servo_step
    from vservo.servo.kinds import KINDS

    step, meas, enc = [], [], []
    state = StepState()
    results = []
    for img in frames:
        t0 = time.perf_counter()
        res, new = servo_step(img, 0.0, reference, cfg, state, camera)
        step.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        KINDS[cfg.features].measure(img, camera, reference, state.previous, 0.0)
        meas.append(time.perf_counter() - t0)
        state = new
        results.append(res)
    vw = cv2.VideoWriter(str(tmp / "stage.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 20.0, (camera.width, camera.height))
    for img in frames:
        out = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        t0 = time.perf_counter()
        vw.write(out)
        enc.append(time.perf_counter() - t0)
    vw.release()
    med = lambda xs: 1e3 * statistics.median(xs)  # noqa: E731
    return {"step_ms": med(step), "measure_ms": med(meas), "video_write_ms": med(enc)}


def decode_ms(path: Path) -> float:
    cap = cv2.VideoCapture(str(path))
    ts = []
    while True:
        t0 = time.perf_counter()
        ok, bgr = cap.read()
        if not ok:
            break
        cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        ts.append(time.perf_counter() - t0)
    cap.release()
    return 1e3 * statistics.median(ts)


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=60, help="rendered frames per case (default 60)")
    p.add_argument("--features", default=",".join(SCENES), help=f"comma-separated kinds (default {','.join(SCENES)})")
    args = p.parse_args()
    repeat = args.repeat or 5
    from vservo.servo.app import ReplayOptions, run_replay
    from vservo.vision import save_camera

    kinds = args.features.split(",")
    rendered = {name: render_frames(args.frames, name) for name in {SCENES[k] for k in kinds}}
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-replay-") as tmpd:
        tmp = Path(tmpd)
        dec = {}
        for name, (scene, ref_rgb, frames) in rendered.items():
            camera = scene.camera
            cv2.imwrite(str(tmp / f"reference_{name}.png"), cv2.cvtColor(ref_rgb, cv2.COLOR_RGB2BGR))
            save_camera(camera, tmp / "camera.yaml")  # one camera for every scene (640x480, 60 deg)
            vw = cv2.VideoWriter(
                str(tmp / f"in_{name}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 20.0, (camera.width, camera.height)
            )
            for f in frames:
                vw.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
            vw.release()
            dec[name] = decode_ms(tmp / f"in_{name}.mp4")
        for features in kinds:
            name = SCENES[features]
            scene, ref_rgb, frames = rendered[name]
            camera = scene.camera
            cfg, reference = case_setup(scene, ref_rgb, features)
            stages = stage_times(frames, reference, cfg, camera, tmp)
            # a config.toml for the end-to-end replay
            import tomli_w

            doc = {"servo": cfg.to_dict(), "model": reference.model.to_dict()}
            (tmp / f"config_{features}.toml").write_text(tomli_w.dumps(doc))
            for with_video in (False, True):
                times, statuses = [], []
                for r in range(repeat + 1):
                    dt, statuses = loop(
                        frames, reference, cfg, camera, tmp / "v.mp4" if with_video else None, tmp / "log.csv"
                    )
                    if r:  # the first is a warm-up
                        times.append(dt)
                t = statistics.median(times)
                ok = sum(s == "ok" for s in statuses)
                rows.append(
                    {
                        "features": features,
                        "input": "memory",
                        "video": "yes" if with_video else "no",
                        "fps": len(frames) / t,
                        "ms_per_frame": 1e3 * t / len(frames),
                        "ok": f"{ok}/{len(frames)}",
                        **stages,
                        "decode_ms": None,
                    }
                )
                e2e = []
                for r in range(max(2, repeat // 2) + 1):
                    s = run_replay(
                        ReplayOptions(
                            tmp / f"in_{name}.mp4",
                            tmp / f"reference_{name}.png",
                            tmp / f"out{r}",
                            tmp / "camera.yaml",
                            tmp / f"config_{features}.toml",
                            video=with_video,
                            plots=False,
                            progress=False,
                        )
                    )
                    if r:
                        e2e.append(s.to_dict())
                fps = statistics.median(s["fps"] for s in e2e)
                rows.append(
                    {
                        "features": features,
                        "input": "mp4",
                        "video": "yes" if with_video else "no",
                        "fps": fps,
                        "ms_per_frame": 1e3 / fps,
                        "ok": f"{e2e[0]['frames_ok']}/{e2e[0]['frames']}",
                        **stages,
                        "decode_ms": dec[name],
                    }
                )
    cols = [
        ("features", "features"),
        ("input", "input"),
        ("video", "video"),
        ("fps", "frames/s"),
        ("ms_per_frame", "ms/frame"),
        ("ok", "ok"),
        ("step_ms", "servo_step ms"),
        ("measure_ms", "measure ms"),
        ("video_write_ms", "mp4v write ms"),
        ("decode_ms", "mp4 decode ms"),
    ]
    report(
        f"replay throughput, 640x480, {args.frames} frames, median of {repeat} (targets: dots >= 200 frames/s "
        "without video, keypoints >= 30)",
        rows,
        cols,
        args.json,
        {"frames": args.frames, "repeat": repeat},
    )


if __name__ == "__main__":
    main()
