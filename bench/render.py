"""Render time per frame for the default scene: median ms at 320x240, 640x480, 1280x720.

Target (issue 2): <= 15 ms at 640x480 on a 2-core CPU (Mesa llvmpipe through EGL).
"""

from __future__ import annotations

from _common import median_time, parser, report


def main() -> None:
    args = parser(__doc__).parse_args()
    from vservo.scenes import load_scene, render

    scene = load_scene("default")
    wTc = scene.rig.wTc((1.2, 0.3, -0.1))
    rows = []
    for w, h in [(320, 240), (640, 480), (1280, 720)]:
        cam = scene.camera.scaled(w, h)
        render(scene, wTc, cam)  # warm up at this size
        rgbd, _ = median_time(lambda cam=cam: render(scene, wTc, cam), args.repeat or 40)
        rgb, _ = median_time(lambda cam=cam: render(scene, wTc, cam, depth=False), args.repeat or 40)
        rows.append({"resolution": f"{w}x{h}", "rgb_depth_ms": rgbd * 1e3, "rgb_only_ms": rgb * 1e3})
    report(
        "render: default scene, median ms per frame",
        rows,
        [("resolution", "resolution"), ("rgb_depth_ms", "RGB+depth ms"), ("rgb_only_ms", "RGB ms")],
        args.json,
        {"target": "<= 15 ms at 640x480"},
    )


if __name__ == "__main__":
    main()
