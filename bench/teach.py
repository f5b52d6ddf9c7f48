"""Closed-loop rate of the servo phase: render + features + law + robot, 640x480.

For dots and tags on the default scene and tags on the ``tags`` scene (5 tags), from 0.3 m
behind the goal, steps timed one by one (no video, no files). Prints medians and the implied
loop rates: ``loop Hz`` including the render, ``steps/s w/o render`` the servo step and the
robot step alone (what a camera-driven loop costs); target >= 30 Hz on 2 cores (with render).
"""

from __future__ import annotations

import statistics
import time

from _common import parser, report, use_tree


def main() -> None:
    args = parser(__doc__).parse_args()
    use_tree(args.tree)
    import numpy as np

    from vservo.scenes import load_scene, render
    from vservo.servo.app import StepState, reference_from_scene, servo_config_for, servo_step

    n = args.repeat or 120
    rows = []
    for scene_name, features in (("default", "dots"), ("default", "tags"), ("tags", "tags")):
        scene = load_scene(scene_name)
        cfg = servo_config_for(scene, "ibvs", features, 0.05)
        ref, _, _ = reference_from_scene(render(scene, scene.rig.wTc(scene.goal)).rgb, scene.camera, scene, cfg)
        g = scene.goal
        q = np.array([g[0] - 0.3, g[1] + 0.002, g[2] + 0.01])
        state = StepState()
        t_render, t_step, t_total = [], [], []
        for k in range(n):
            t0 = time.perf_counter()
            frame = render(scene, scene.rig.wTc(q), depth=False)
            t1 = time.perf_counter()
            res, state = servo_step(frame.rgb, k * cfg.dt, ref, cfg, state)
            t2 = time.perf_counter()
            q = scene.robot.step(q, (res.v, res.omega), cfg.dt)
            t3 = time.perf_counter()
            if k >= 5:  # first frames: acquisition, shader warm-up
                t_render.append(t1 - t0)
                t_step.append(t2 - t1)
                t_total.append(t3 - t0)
        med = statistics.median(t_total)
        rows.append(
            {
                "scene": scene_name,
                "features": features,
                "render_ms": statistics.median(t_render) * 1e3,
                "servo_step_ms": statistics.median(t_step) * 1e3,
                "loop_ms": med * 1e3,
                "loop_hz": 1.0 / med,
                "steps_per_s_no_render": 1.0 / statistics.median(np.subtract(t_total, t_render)),
                "steps": len(t_total),
            }
        )
    report(
        "teach closed loop, servo phase, 640x480 (medians)",
        rows,
        [
            ("scene", "scene"),
            ("features", "features"),
            ("render_ms", "render ms"),
            ("servo_step_ms", "servo_step ms"),
            ("loop_ms", "loop ms"),
            ("loop_hz", "loop Hz"),
            ("steps_per_s_no_render", "steps/s w/o render"),
            ("steps", "steps"),
        ],
        args.json,
        {"target_hz": 30},
    )


if __name__ == "__main__":
    main()
