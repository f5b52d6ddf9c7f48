"""The smallest image error a unicycle can reach when it stands a lateral offset off the goal.

A differential-drive robot near its goal moves forward and turns; it cannot move sideways. When
the approach hands off with the camera a few millimetres off the goal's line, the best the
servo phase can do is the forward offset and heading that minimise the image error: this script
finds that minimum (Nelder-Mead over forward offset and heading, true camera, no rendering) for
a scene's feature points, as the RMS pixel distance of the points to their goal image (the
feature error the teach loop stops on for point kinds). Used in docs/atlas.md to explain which
atlas rows stand still above their stop threshold at the offsets the approach leaves.

    .venv/bin/python bench/atlas_residual.py                  # default scene: dots, frame corners
    .venv/bin/python bench/atlas_residual.py --scene tags --offsets-mm 2,5,10,20
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import write_json
from scipy.optimize import minimize

from vservo.scenes import load_scene

#: Nelder-Mead tolerances: 1e-4 mm and 1e-9 px^2 are far below what the table prints
_XATOL = 1e-7
_FATOL = 1e-9


def feature_points(scene) -> dict[str, np.ndarray]:
    """World points (N, 3) per point-feature target of the scene: dots, tag corners, frame corners."""
    out: dict[str, np.ndarray] = {}
    for t in scene.targets:
        if t.kind in ("dots", "tag"):
            out[f"{t.name} ({t.kind})"] = np.array([p for _, p in t.points])
        elif t.kind == "frame":
            ends = np.array([p for _, a, b, _ in t.lines for p in (a, b)])
            out[f"{t.name} (frame corners)"] = np.unique(np.round(ends, 9), axis=0)
    return out


def _pixels(scene, P_w: np.ndarray, q) -> np.ndarray:
    """Pixels of ``P_w`` seen by the scene's camera with the robot at ``q = (x, y, phi)``."""
    return scene.camera.project_world(scene.robot.camera_pose(np.asarray(q, float)), P_w)[0]


def residual(scene, P_w: np.ndarray, lateral_m: float) -> tuple[float, float, float]:
    """(RMS px, forward offset m, heading rad) of the best unicycle pose ``lateral_m`` off the goal."""
    gx, gy, gphi = scene.goal
    c, s = np.cos(gphi), np.sin(gphi)
    ref = _pixels(scene, P_w, (gx, gy, gphi))

    def rms(z) -> float:
        q = (gx + c * z[0] - s * lateral_m, gy + s * z[0] + c * lateral_m, gphi + z[1])
        return float(np.sqrt(np.mean(np.sum((_pixels(scene, P_w, q) - ref) ** 2, axis=1))))

    res = minimize(rms, [0.0, 0.0], method="Nelder-Mead", options={"xatol": _XATOL, "fatol": _FATOL, "maxiter": 4000})
    return float(res.fun), float(res.x[0]), float(res.x[1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="default")
    ap.add_argument("--offsets-mm", default="2,5,8,10,12,15,20", help="lateral offsets [mm], comma-separated")
    ap.add_argument("--json", metavar="FILE", help="also write the table as JSON ('-' for stdout)")
    a = ap.parse_args(argv)
    scene = load_scene(a.scene)
    offsets = [float(v) for v in a.offsets_mm.split(",")]
    rows = []
    for name, P in feature_points(scene).items():
        span = np.ptp(_pixels(scene, P, scene.goal), axis=0)
        print(f"{name}: {len(P)} points, goal image span {span[0]:.0f} x {span[1]:.0f} px")
        for d in offsets:
            e, dx, psi = residual(scene, P, d / 1000)
            print(
                f"  lateral {d:5.1f} mm: min RMS {e:6.3f} px  (forward {1000 * dx:+6.2f} mm, heading {np.degrees(psi):+5.2f} deg)"
            )
            rows.append({"scene": a.scene, "target": name, "lateral_mm": d, "rms_px": e, "forward_mm": 1000 * dx,
                         "heading_deg": float(np.degrees(psi))})  # fmt: skip
    if a.json:
        write_json(rows, a.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
