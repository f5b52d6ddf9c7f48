"""Tag corners of this tree against another checkout's, bit for bit, and both timed against raw ``cv2.aruco``.

    .venv/bin/python bench/tags_identity.py --base DIR [--poses N] [--rounds R] [--json FILE]

Views: the ``tags`` (5 tags) and ``default`` scenes rendered at 640x480 from ``N`` seeded poses
each on the robot's approach (0.4-1.75 m before the goal, lateral and heading offsets, drawn as
``bench/peers/tags.py`` draws them: seed 5 for ``tags``, as there, 6 for ``default``), each
clean, with Gaussian noise (sigma 4 grey levels, seed 11) and blurred (sigma 1.2 px):
``2 * 3 * N`` grey images, and the real photo ``data/real/charuco_board.jpg`` (17 ArUco 6x6
markers). ``detect_tags`` of this tree and of ``DIR`` (its ``vision/_tags.py``
loaded beside ours as ``vservo.vision._tags_base``; the images are grey already, so only the tag
code differs) run on each; the ids must be equal and the corners identical (maximum difference
exactly 0.0), and so the corners ``refine_quad_edges`` gives from each image's first two tags
shifted by 0.4 px: exit status 1 otherwise.

Timing: the first 8 ``tags`` views (as ``bench/peers/tags.py``), per image, alternating rounds of
this tree's ``detect_tags``, the base's, and ``cv2.aruco.ArucoDetector`` with the same dictionary
and default parameters (no refinement), medians; ``ratio`` = aruco time / ours (target >= 0.5:
ours at most 2x the raw detection), with the load average.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def approach_views(poses: int):
    """Yield ``(scene name, k, scene, wTc, clean, noisy, blurred)`` grey images for the seeded
    approach poses: ``poses`` per scene (seed 5 for ``tags``, 6 for ``default``), the noise
    (sigma 4) from one generator of seed 11 in this order. ``bench/tags_accuracy.py`` renders
    the same views."""
    import cv2
    import numpy as np

    from vservo.scenes import load_scene, render
    from vservo.vision import as_gray

    noise = np.random.default_rng(11)
    for name, seed in (("tags", 5), ("default", 6)):
        scene = load_scene(name)
        g = np.asarray(scene.goal, float)
        rng = np.random.default_rng(seed)
        for k in range(poses):
            back = 0.4 + 1.2 * (k % 8) / 7 + 0.05 * (k // 8)
            q = g + np.array([-back, rng.uniform(-0.1, 0.1), np.radians(rng.uniform(-8, 8))])
            wTc = scene.rig.wTc(q)
            gray = as_gray(render(scene, wTc, depth=False).rgb)
            noisy = np.clip(gray + noise.normal(0, 4, gray.shape), 0, 255).astype(np.uint8)
            yield name, k, scene, wTc, gray, noisy, cv2.GaussianBlur(gray, (0, 0), 1.2)


def _views(poses: int):
    """(name, grey image) for the seeded views; the first 8 of ``tags`` are the timing frames."""
    import cv2

    from vservo.vision import as_gray

    out = []
    for name, k, _, _, gray, noisy, blurred in approach_views(poses):
        out.append((f"{name}/{k}", gray))
        out.append((f"{name}/{k}/noise", noisy))
        out.append((f"{name}/{k}/blur", blurred))
    photo = Path(__file__).resolve().parents[1] / "data" / "real" / "charuco_board.jpg"
    if photo.is_file():  # a real photo with 17 markers of another family
        out.append(("real/charuco_board", as_gray(cv2.imread(str(photo))[..., ::-1])))
    return out


def _load_base(tree: Path):
    import vservo.vision  # noqa: F401  (the package the base module's relative imports resolve to)

    path = tree / "vision" / "_tags.py"
    if not path.is_file():
        raise SystemExit(f"--base: {tree} is not a vservo source tree (no vision/_tags.py)")
    spec = importlib.util.spec_from_file_location("vservo.vision._tags_base", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument("--base", required=True, help="the other vservo checkout (e.g. main's)")
    p.add_argument("--poses", type=int, default=30, help="poses per scene (default 30: 180 views)")
    p.add_argument("--rounds", type=int, default=30, help="alternating timing rounds (default 30; 0: none)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON to FILE")
    args = p.parse_args(argv)
    import cv2
    import numpy as np

    from vservo.vision import _tags as ours

    base = _load_base(Path(args.base).resolve())
    views = _views(args.poses)
    n_tags, maxdiff, bad = 0, 0.0, []
    for name, gray in views:
        family = "aruco_6x6_250" if name.startswith("real/") else "apriltag_36h11"
        a, b = ours.detect_tags(gray, family), base.detect_tags(gray, family)
        if not np.array_equal(a.ids, b.ids):
            bad.append(f"{name}: ids {a.ids.tolist()} vs base {b.ids.tolist()}")
            continue
        n_tags += len(a.ids)
        if len(a.ids):
            maxdiff = max(maxdiff, float(np.abs(a.corners_px - b.corners_px).max()))
        for quad in b.corners_px[:2]:  # the public one-quad refinement, from a shifted start
            qa = ours.refine_quad_edges(gray, quad + 0.4)
            qb = base.refine_quad_edges(gray, quad + 0.4)
            maxdiff = max(maxdiff, float(np.abs(qa - qb).max()))
    same = not bad and maxdiff == 0.0
    print(
        f"identity (seeds 5, 6 poses, 11 noise): {len(views)} views, {n_tags} tags, ids equal: {not bad}, "
        f"max |corner difference| {maxdiff!r} px"
    )
    for line in bad:
        print("  " + line)
    doc: dict = {
        "seeds": {"poses": [5, 6], "noise": 11},
        "views": len(views),
        "tags": n_tags,
        "ids_equal": not bad,
        "max_corner_diff_px": maxdiff,
    }
    if args.rounds > 0:
        frames = [g for name, g in views if name.startswith("tags/") and name.count("/") == 1][:8]
        aruco = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), cv2.aruco.DetectorParameters()
        )
        fns = {"ours": ours.detect_tags, "base": base.detect_tags, "aruco": aruco.detectMarkers}
        times: dict[str, list[float]] = {k: [] for k in fns}
        names = list(fns)
        for r in range(args.rounds + 2):  # 2 warm-up rounds
            for k in names[r % 3 :] + names[: r % 3]:
                f = fns[k]
                t0 = time.perf_counter()
                for g in frames:
                    f(g)
                if r >= 2:
                    times[k].append((time.perf_counter() - t0) / len(frames))
        med = {k: statistics.median(v) for k, v in times.items()}
        load = Path("/proc/loadavg").read_text().split()[:3] if Path("/proc/loadavg").exists() else []
        print(
            f"per image, medians of {args.rounds} alternating rounds (load average {' '.join(load)}): "
            f"ours {med['ours'] * 1e3:.3f} ms, base {med['base'] * 1e3:.3f} ms, raw cv2.aruco {med['aruco'] * 1e3:.3f} ms; "
            f"ratio aruco/ours {med['aruco'] / med['ours']:.3f}, aruco/base {med['aruco'] / med['base']:.3f}"
        )
        doc.update(
            rounds=args.rounds,
            load_average=load,
            ours_s=med["ours"],
            base_s=med["base"],
            aruco_s=med["aruco"],
            ratio=med["aruco"] / med["ours"],
            ratio_base=med["aruco"] / med["base"],
        )
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
