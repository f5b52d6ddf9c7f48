"""Tag corner accuracy against the renderer's truth, this tree beside another checkout's.

    .venv/bin/python bench/tags_accuracy.py [--base DIR] [--poses N] [--json FILE]

Views: the ``tags`` (5 tags) and ``default`` scenes rendered at 640x480 from ``N`` seeded poses
each on the robot's approach, drawn as ``bench/tags_identity.py`` draws them (0.4-1.75 m before
the goal, lateral and heading offsets; seeds 5 and 6), each clean, with Gaussian noise (sigma 4
grey levels, seed 11), blurred (sigma 1.2 px), and in shadow: the light cut to 45 % on one
side of a line through each tag's centre (a random direction, seed 3; the shadow's edge
blurred by 1 px), where a level taken over a whole side would fail. ``detect_tags`` of this
tree (and of
``DIR``, its ``vision/_tags.py`` loaded beside ours) runs on each; every detected corner is
compared with the projection of its tag's true corner. Printed per kind of view and overall:
tags found, corner error mean, RMS and 99th percentile [px], and the tags each found that the
other did not. Deterministic: the same tree gives the same numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def _views(poses: int):
    """(kind, grey image, {tag id: true corners (4, 2)}) for the seeded views."""
    import cv2
    import numpy as np
    from tags_identity import approach_views

    out = []
    shade = np.random.default_rng(3)
    for _, _, scene, wTc, gray, noisy, blurred in approach_views(poses):
        truth: dict[int, list] = {}
        for p in scene.truth(wTc)["points"]:
            pid = p["id"]
            if pid.startswith("tag") and ":" in pid:
                tid, corner = (int(v) for v in pid[3:].split(":"))
                truth.setdefault(tid, [None] * 4)[corner] = p["uv_px"]
        truth_a = {t: np.array(v, float) for t, v in truth.items()}
        out += [("clean", gray, truth_a), ("noise", noisy, truth_a), ("blur", blurred, truth_a)]
        light = np.ones(gray.shape)
        yy, xx = np.mgrid[: gray.shape[0], : gray.shape[1]]
        for T in truth_a.values():
            c = T.mean(axis=0)
            a = shade.uniform(0, np.pi)
            near = np.hypot(xx - c[0], yy - c[1]) < np.linalg.norm(T[0] - T[1])
            light[near & ((xx - c[0]) * np.cos(a) + (yy - c[1]) * np.sin(a) > 0)] = 0.45
        light = cv2.GaussianBlur(light, (0, 0), 1.0)
        out.append(("shadow", np.clip(gray * light, 0, 255).astype(np.uint8), truth_a))
    return out


def _errors(tagset, truth):
    """Corner error vectors (n, 2) [px], each corner against the nearest true corner of its tag."""
    import numpy as np

    e = []
    for tid, corners in zip(tagset.ids, tagset.corners_px):
        T = truth.get(int(tid))
        if T is None:
            continue
        for c in corners:
            d = T - c
            e.append(d[np.argmin(np.hypot(d[:, 0], d[:, 1]))])
    return np.array(e, float).reshape(-1, 2)


def _stats(e) -> dict:
    import numpy as np

    r = np.hypot(e[:, 0], e[:, 1])
    if not len(r):
        return {"corners": 0}
    return {
        "corners": len(r),
        "mean_px": float(r.mean()),
        "rms_px": float(np.sqrt((r**2).mean())),
        "p99_px": float(np.percentile(r, 99)),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument("--base", help="another vservo checkout to compare with (e.g. main's)")
    p.add_argument("--poses", type=int, default=16, help="poses per scene (default 16: 96 views)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON to FILE")
    args = p.parse_args(argv)
    import numpy as np

    from vservo.vision import _tags as ours

    trees = {"ours": ours}
    if args.base:
        from tags_identity import _load_base

        trees["base"] = _load_base(Path(args.base).resolve())
    views = _views(args.poses)
    errs: dict = {t: {} for t in trees}
    found: dict = {t: [] for t in trees}
    for i, (kind, gray, truth) in enumerate(views):
        for t, mod in trees.items():
            ts = mod.detect_tags(gray)
            errs[t].setdefault(kind, []).append(_errors(ts, truth))
            found[t].append({(i, int(k)) for k in ts.ids})
    doc: dict = {"views": len(views), "seeds": {"poses": [5, 6], "noise": 11}}
    for t in trees:
        rows = {k: _stats(np.vstack(v)) for k, v in errs[t].items()}
        rows["all"] = _stats(np.vstack([e for v in errs[t].values() for e in v]))
        doc[t] = rows
        print(f"{t}: tags {sum(len(f) for f in found[t])}")
        for k, s in rows.items():
            if s["corners"]:
                print(
                    f"  {k:6s} {s['corners']:5d} corners  mean {s['mean_px']:.4f}  RMS {s['rms_px']:.4f}  "
                    f"p99 {s['p99_px']:.4f} px"
                )
    if "base" in trees:
        a = set().union(*found["ours"])
        b = set().union(*found["base"])
        doc["only_ours"], doc["only_base"] = len(a - b), len(b - a)
        print(f"tags found only by ours: {len(a - b)}, only by base: {len(b - a)}")
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
