"""Median milliseconds per 640x480 frame for each feature extractor.

    .venv/bin/python bench/vision.py [--repeat N] [--json]

Frames are rendered from the built-in scenes when GL is available (default scene for dots,
tags, lines, regions; poster scene for ORB+match and KLT), else drawn synthetically.
Targets (issue 3): dots <= 2, tags <= 5, lines <= 10, ORB+match <= 15, KLT <= 2 ms.

``--real`` adds the figures on the real third-party files of data/real (issue 12): line
re-acquisition (``register_lines``) at 8, 32 and 64 reference lines of a real photo, ours vs the
former exhaustive search (alternating rounds, medians; target <= 20 ms at 64), line replay
frames/s on the real static-camera clip, and ORB keypoints detected + matched per frame at
704x576 (crops of that clip).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import vservo.vision as V  # noqa: E402

TARGETS_MS = {"dots": 2.0, "tags": 5.0, "lines": 10.0, "regions": None, "orb+match": 15.0, "klt": 2.0, "pnp_tag": None}


def _frames():
    try:
        from vservo.scenes import gl_available, load_scene, render

        ok, why = gl_available()
        if not ok:
            raise RuntimeError(why)
        sc = load_scene("default")
        wTc = sc.rig.wTc((sc.goal[0] - 0.6, 0.05, np.radians(5.0)))
        img = render(sc, wTc, depth=False).rgb
        ps = load_scene("poster")
        w0 = ps.rig.wTc(ps.goal)
        w1 = ps.rig.wTc((ps.goal[0] - 0.3, 0.08, np.radians(6.0)))
        w2 = ps.rig.wTc((ps.goal[0] - 0.305, 0.082, np.radians(6.2)))
        ref, cur, nxt = (render(ps, w, depth=False).rgb for w in (w0, w1, w2))
        return "rendered", sc.camera, img, ref, cur, nxt
    except Exception as exc:  # no GL: synthetic frames
        print(f"(no rendering: {exc}; synthetic frames)", file=sys.stderr)
        import cv2

        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "vision"))
        from _synth import CAM, ellipses, tag_image, texture

        img = np.minimum(
            ellipses([[100, 100], [200, 100], [200, 200], [100, 200]], (6, 6)),
            tag_image(np.array([[350, 120], [520, 130], [515, 300], [345, 290]], float)),
        )
        img = np.dstack([img] * 3)
        ref = texture(np.random.default_rng(0))
        G = np.array([[0.97, 0.03, 8], [-0.02, 0.98, 4], [0, 0, 1.0]])
        cur = cv2.warpPerspective(ref, G, (640, 480))
        nxt = cv2.warpAffine(cur, np.float32([[1, 0, 1.5], [0, 1, -0.7]]), (640, 480))
        return "synthetic", CAM, img, ref, cur, nxt


def _median_ms(fn, repeat: int) -> float:
    fn()  # warm-up
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1000.0)
    return float(np.median(ts))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--real", action="store_true", help="also the figures on data/real (issue 12)")
    args = ap.parse_args(argv)
    source, cam, img, ref, cur, nxt = _frames()
    km = V.KeypointMatcher(ref)
    tags = V.detect_tags(img)
    corners = tags.corners_px[0] if len(tags) else None
    tr = V.KLTTracker()
    seeds = V.KLTTracker.good_features(cur, 100)

    def klt():
        tr.start(cur, seeds)
        tr.track(nxt)

    # KLT timing excludes start() (a copy): measured as start+track minus start
    benches = {
        "dots": lambda: V.detect_dots(img),
        "tags": lambda: V.detect_tags(img),
        "lines": lambda: V.detect_lines(img, cam),
        "regions": lambda: V.segment_regions(img, cam),
        "orb+match": lambda: km.match(cur),
        "klt": klt,
    }
    if corners is not None:
        benches["pnp_tag"] = lambda: V.solve_pnp_tag(corners, 0.12, cam)
    rows = []
    for name, fn in benches.items():
        ms = _median_ms(fn, args.repeat)
        tgt = TARGETS_MS.get(name)
        rows.append(
            {"extractor": name, "median_ms": ms, "target_ms": tgt, "ok": None if tgt is None else bool(ms <= tgt)}
        )
    n_klt = len(seeds)
    out = {
        "source": source,
        "width": int(img.shape[1]),
        "height": int(img.shape[0]),
        "repeat": args.repeat,
        "klt_points": n_klt,
        "orb_reference_keypoints": len(km),
        "results": rows,
    }
    if args.real:
        out["real"] = real_figures(max(5, args.repeat // 5))
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"vision extractors, {out['width']}x{out['height']} {source} frames, median of {args.repeat}")
        print(f"{'extractor':<12} {'median ms':>10} {'target':>8}  ok")
        for r in rows:
            tgt = "-" if r["target_ms"] is None else f"{r['target_ms']:.0f}"
            ok = "-" if r["ok"] is None else ("yes" if r["ok"] else "NO")
            print(f"{r['extractor']:<12} {r['median_ms']:>10.2f} {tgt:>8}  {ok}")
        print(f"(KLT: {n_klt} points; ORB: {len(km)} reference keypoints)")
        if args.real:
            r = out["real"]
            print("\nreal data (data/real):")
            for row in r["register_lines"]:
                print(
                    f"  register_lines K={row['K']:>2}: {row['ours_ms']:8.2f} ms  exhaustive {row['exhaustive_ms']:8.2f} ms"
                    f"  ratio {row['ratio']:6.1f}x  median error vs the true shift: ours {row['ours_err_px']:.2f} px,"
                    f" exhaustive {row['exhaustive_err_px']:.2f} px"
                )
            print(f"  line replay, real static clip {r['line_replay']['size']}: {r['line_replay']['fps']:.1f} frames/s")
            kp = r["keypoints_704x576"]
            print(
                f"  ORB keypoints 704x576: {kp['keypoints_per_frame']:.0f} keypoints/frame, detect+match "
                f"{kp['match_ms']:.1f} ms/frame, {kp['inliers_median']:.0f} inliers (budget {kp['budget']})"
            )
    return 0


def real_figures(repeat: int) -> dict:
    """Issue 12's figures on data/real: line registration, line replay rate, keypoints at 704x576."""
    import tempfile

    import cv2

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.vision.test_registration_lines import _exhaustive

    real = Path(__file__).resolve().parents[1] / "data" / "real"
    photo = cv2.cvtColor(cv2.imread(str(real / "building.jpg")), cv2.COLOR_BGR2RGB)
    cam = V.Camera.from_fov(photo.shape[1], photo.shape[0], 60.0)
    # the same photo scaled by 1.04 about a point and shifted: a real line set seen again
    moved = cv2.warpAffine(photo, np.float32([[1.04, 0, -12], [0, 1.04, -9]]), photo.shape[1::-1])
    det = V.detect_lines(moved, cam)
    f_px = 0.5 * (cam.fx + cam.fy)
    rows = []
    for K in (8, 32, 64):
        ref = V.measure_lines(photo, cam, max_lines=K)
        t_ours, t_ex = [], []
        for _ in range(repeat):  # alternating rounds: the machine's load hits both alike
            t0 = time.perf_counter()
            a = V.register_lines(ref, det, f_px)
            t_ours.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            b = _exhaustive(ref, det, f_px)
            t_ex.append(time.perf_counter() - t0)
        # error against the known transform (x' = 1.04 x + shift, in normalized coordinates)
        tx, ty = (0.04 * cam.cx - 12) / f_px, (0.04 * cam.cy - 9) / f_px
        r_, t_ = ref.values[:, 0], ref.values[:, 1]
        true = 1.04 * r_ + tx * np.cos(t_) + ty * np.sin(t_)
        err_o = float(np.median(np.abs(a.values[:, 0] - true)) * f_px) if a is not None else float("inf")
        err_e = float(np.median(np.abs(b - true)) * f_px) if b is not None else float("inf")
        o, e = float(np.median(t_ours)) * 1e3, float(np.median(t_ex)) * 1e3
        rows.append(
            {
                "K": len(ref),
                "ours_ms": o,
                "exhaustive_ms": e,
                "ratio": e / o,
                "ours_err_px": err_o,
                "exhaustive_err_px": err_e,
            }
        )
    # line replay on the real static clip (decode + lines + servo step, no video, no plots)
    from vservo.servo.app import run_replay

    clip = real / "static_camera.mp4"
    cap = cv2.VideoCapture(str(clip))
    ok, first = cap.read()
    frames = [first]
    while True:
        ok, fr = cap.read()
        if not ok:
            break
        frames.append(fr)
    cap.release()
    with tempfile.TemporaryDirectory() as d:
        dp = Path(d)
        cv2.imwrite(str(dp / "ref.png"), first)
        V.save_camera(V.Camera.from_fov(first.shape[1], first.shape[0], 60.0), dp / "cam.yml")
        summ = run_replay(
            input=clip, reference=dp / "ref.png", out=dp / "out", camera=dp / "cam.yml", features="lines",
            video=False, plots=False, progress=False,
        ).to_dict()  # fmt: skip
    line_replay = {"size": f"{first.shape[1]}x{first.shape[0]}", "frames": summ["frames"], "fps": summ["fps"]}
    # keypoints per frame at 704x576: centre crops of the clip, matched to the first
    x0 = (first.shape[1] - 704) // 2
    crops = [cv2.cvtColor(f[:, x0 : x0 + 704], cv2.COLOR_BGR2RGB) for f in frames[:20]]
    km = V.KeypointMatcher(crops[0])
    n_kp, t_m, n_in = [], [], []
    for c in crops[1:]:
        n_kp.append(len(V.detect_keypoints(c)[0]))
        t0 = time.perf_counter()
        m = km.match(c)
        t_m.append(time.perf_counter() - t0)
        n_in.append(len(m))
    kp = {
        "size": "704x576",
        "budget": V.KEYPOINT_BUDGET,
        "keypoints_per_frame": float(np.median(n_kp)),
        "match_ms": float(np.median(t_m)) * 1e3,
        "inliers_median": float(np.median(n_in)),
    }
    return {"register_lines": rows, "line_replay": line_replay, "keypoints_704x576": kp}


if __name__ == "__main__":
    sys.exit(main())
