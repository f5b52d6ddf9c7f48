"""Peer benchmark: AprilTag 36h11 corners against raw ``cv2.aruco`` and pupil-apriltags.

Frames: the built-in ``tags`` scene (5 tags) rendered at 640x480 from 8 seeded poses on the
robot's approach (0.4-1.6 m before the goal, lateral and heading offsets). Per image, same
grey image for all, alternating rounds in one process:

- ours: ``detect_tags(gray)`` (OpenCV detection + sub-pixel edge refinement, the default);
- ``cv2.aruco``: ``ArucoDetector`` with the same dictionary and default parameters (no
  corner refinement): the detection that ours adds its refinement to;
- pupil-apriltags: ``Detector(families="tag36h11")`` with its defaults (quad_decimate 2,
  its own edge refinement), a compiled C detector.

Accuracy: corner error against the renderer's projected truth, each detected corner matched
to the nearest true corner of its tag: mean, RMS, and RMS after removing the method's mean
offset (pupil-apriltags reports corners with another pixel-centre convention; the bias-free
RMS compares the noise). The ``ratio`` is peer time / our time (>= 0.5 is the target against
raw ``cv2.aruco``: ours may cost up to 2x the detection it refines).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _peers  # noqa: E402


def _errors(found: dict, truth: dict):
    import numpy as np

    errs = []
    for tid, corners in found.items():
        T = truth.get(tid)
        if T is None:
            continue
        for c in np.asarray(corners, float).reshape(-1, 2):
            d = T - c
            errs.append(d[np.argmin(np.hypot(d[:, 0], d[:, 1]))])
    return np.array(errs).reshape(-1, 2)


def _stats(e):
    import numpy as np

    if len(e) == 0:
        return "no corners"
    n = np.hypot(e[:, 0], e[:, 1])
    b = e - e.mean(axis=0)
    return (
        f"{len(e)} corners, mean {n.mean():.3f} px, RMS {np.sqrt((n**2).mean()):.3f}, "
        f"bias-free RMS {np.sqrt((b**2).sum(axis=1).mean()):.3f}"
    )


def main(argv=None) -> int:
    args = _peers.parser(__doc__).parse_args(argv)
    tree = _peers.use_tree(args.tree)
    import cv2
    import numpy as np
    import pupil_apriltags

    from vservo.scenes import load_scene, render
    from vservo.vision import as_gray, detect_tags

    scene = load_scene("tags")
    g = np.asarray(scene.goal, float)
    rng = np.random.default_rng(5)
    frames = []
    for k in range(8):
        back = 0.4 + 1.2 * k / 7
        q = g + np.array([-back, rng.uniform(-0.1, 0.1), np.radians(rng.uniform(-8, 8))])
        wTc = scene.rig.wTc(q)
        gray = as_gray(render(scene, wTc, depth=False).rgb)
        pts = scene.truth(wTc)["points"]
        truth: dict = {}
        for p in pts:
            if p["id"].startswith("tag") and ":" in p["id"]:
                tid = int(p["id"][3:].split(":")[0])
                truth.setdefault(tid, []).append(p["uv_px"])
        frames.append((gray, {t: np.array(v) for t, v in truth.items()}))

    aruco = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), cv2.aruco.DetectorParameters()
    )
    pupil = pupil_apriltags.Detector(families="tag36h11")

    def run_ours(img):
        ts = detect_tags(img)
        return {int(i): c for i, c in zip(ts.ids, ts.corners_px)}

    def run_aruco(img):
        corners, ids, _ = aruco.detectMarkers(img)
        return {} if ids is None else {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners)}

    def run_pupil(img):
        return {int(d.tag_id): d.corners for d in pupil.detect(img)}

    acc = {}
    for name, fn in (("ours", run_ours), ("aruco", run_aruco), ("pupil", run_pupil)):
        acc[name] = np.vstack([_errors(fn(img), truth) for img, truth in frames])

    def all_frames(fn):
        return lambda: [fn(img) for img, _ in frames]

    t = _peers.alternate(
        {"ours": all_frames(run_ours), "aruco": all_frames(run_aruco), "pupil": all_frames(run_pupil)}, args.rounds
    )
    n = len(frames)
    rows = [
        _peers.row(
            "tags",
            "5-tag scene, per image (vs raw detection)",
            t["ours"] / n,
            t["aruco"] / n,
            "cv2.aruco (no refine)",
            f"ours: {_stats(acc['ours'])}; cv2.aruco: {_stats(acc['aruco'])}",
        ),
        _peers.row(
            "tags",
            "5-tag scene, per image (vs pupil-apriltags)",
            t["ours"] / n,
            t["pupil"] / n,
            "pupil-apriltags (C)",
            f"pupil: {_stats(acc['pupil'])}",
        ),
    ]
    _peers.emit(rows, args.json, tree)
    return 0


if __name__ == "__main__":
    sys.exit(main())
