"""Peer benchmark: IBVS against Peter Corke's machinevision-toolbox-python (``IBVS``).

Cases, same input for both, alternating rounds in one process:

- ``simulate/corke-default``: the whole servo loop on Corke's own default example (RVC3
  Sec. 15.2.2 and the ``IBVS`` docstring): CentralCamera.Default (f = 800 px, 1000x1000,
  pp 500, 500) at ``Trans(1, 1, -3) * Rz(0.6)``, a 0.5 m square of 4 points at z = 3 m, desired
  image points 200 px around the principal point (the camera 1 m in front of the square),
  gain 0.08, dt = 1 (Corke's per-step update), true depth, stop at ``|e| < 0.5 px``.
  Ours: ``vservo.servo.simulate`` with ``units = "pixels"``; Corke: ``IBVS.run``
  (graphics off). Both must converge to the same pose (checked, and the steps printed).
- ``law/4 points``: one control step on the same 4 points: our ``FastPointIBVS`` against
  Corke's ``visjac_p`` + ``pinv`` (the lines of ``IBVS.step`` that compute the velocity).
"""

from __future__ import annotations

import contextlib
import io
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _peers  # noqa: E402


def main(argv=None) -> int:
    args = _peers.parser(__doc__).parse_args(argv)
    tree = _peers.use_tree(args.tree)
    import numpy as np
    from machinevisiontoolbox import IBVS as CorkeIBVS
    from machinevisiontoolbox import CentralCamera, mkgrid
    from spatialmath import SE3

    from vservo.servo import FastPointIBVS, SimConfig, simulate
    from vservo.vision import Camera

    pose0 = SE3.Trans(1, 1, -3) * SE3.Rz(0.6)
    P = mkgrid(2, side=0.5, pose=SE3.Tz(3))  # (3, 4)
    ccam = CentralCamera.Default(pose=pose0)
    pd = 200 * np.array([[-1, -1, 1, 1], [-1, 1, 1, -1]]) + np.c_[ccam.pp]
    goal = np.eye(4)
    goal[2, 3] = 2.0  # 1 m in front of the square: its 0.5 m side spans 400 px at f = 800 px
    cam = Camera.from_K(ccam.K, int(ccam.imagesize[0]), int(ccam.imagesize[1]))
    uv_goal, _ = cam.project_world(goal, P.T)
    np.testing.assert_allclose(uv_goal, pd.T, atol=1e-9)  # the same desired image

    cfg = SimConfig(
        camera=cam,
        points_w=np.ascontiguousarray(P.T),
        start=np.asarray(pose0.A, float),
        goal=goal,
        dt=1.0,
        gain=0.08,
        depth="true",
        units="pixels",
        stop_error=0.5,
        max_steps=500,
    )

    corke_state = {}

    def corke():
        ibvs = CorkeIBVS(CentralCamera.Default(pose=pose0), P=P, p_d=pd, graphics=False)
        with contextlib.redirect_stdout(io.StringIO()):  # it prints "completed on error tolerance"
            ibvs.run(500)
        corke_state["ibvs"] = ibvs

    ours_state = {}

    def ours():
        ours_state["res"] = simulate(cfg, record=True)

    t = _peers.alternate({"ours": ours, "peer": corke}, args.rounds)
    res, ibvs = ours_state["res"], corke_state["ibvs"]
    T_corke = np.asarray(ibvs.camera.pose.A)
    steps_corke = len(ibvs.history)
    same = bool(res.converged and np.linalg.norm(T_corke[:3, 3] - goal[:3, 3]) < 2e-3)
    pos_err = float(res.final_position_error_m)
    rows = [
        _peers.row(
            "ibvs",
            "simulate/corke-default",
            t["ours"],
            t["peer"],
            "mvtb IBVS.run",
            f"steps {res.steps} vs {steps_corke}; final position error {pos_err * 1e3:.2f} vs "
            f"{np.linalg.norm(T_corke[:3, 3] - goal[:3, 3]) * 1e3:.2f} mm",
            same_result=same,
        )
    ]

    # one control step on the start image
    uv0, Z0 = cam.project_world(cfg.start, cfg.points_w)
    xy0 = cam.pixel_to_normalized(uv0)
    xys = cam.pixel_to_normalized(pd.T)
    fast = FastPointIBVS(4, 0.08)
    uvT = uv0.T.copy()

    def law_ours():
        return fast(xy0, Z0, xys)

    def law_peer():
        J = ccam.visjac_p(uvT, Z0)
        e = (uvT - pd).flatten(order="F")
        return -0.08 * np.linalg.pinv(J) @ e

    t = _peers.alternate({"ours": law_ours, "peer": law_peer}, args.rounds, inner=200)
    rows.append(_peers.row("ibvs", "law/4 points (one step)", t["ours"], t["peer"], "mvtb visjac_p + pinv"))
    _peers.emit(rows, args.json, tree)
    return 0


if __name__ == "__main__":
    sys.exit(main())
