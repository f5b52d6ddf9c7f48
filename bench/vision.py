"""Median milliseconds per 640x480 frame for each feature extractor.

    .venv/bin/python bench/vision.py [--repeat N] [--json]

Frames are rendered from the built-in scenes when GL is available (default scene for dots,
tags, lines, regions; poster scene for ORB+match and KLT), else drawn synthetically.
Targets (issue 3): dots <= 2, tags <= 5, lines <= 10, ORB+match <= 15, KLT <= 2 ms.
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
