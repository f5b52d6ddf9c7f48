"""``vservo snapshot``: render the robot camera's image at a pose, with the ground truth."""

from __future__ import annotations

import sys
from pathlib import Path

from ._cliutil import UserError, add_json_flag, emit_json, parse_pose, parse_size

HELP = "render the robot camera's image at a pose, with the projected ground truth"


def add_arguments(p) -> None:
    p.add_argument("--scene", default="default", help="built-in scene name or scene TOML (default: default)")
    p.add_argument("--pose", help="robot pose x,y,phi_deg (default: the scene's goal)")
    p.add_argument("--out", required=True, help="output image (PNG recommended)")
    p.add_argument("--size", help="image size WxH (default: the scene camera's)")
    p.add_argument(
        "--camera-out", help="also write the camera calibration (OpenCV YAML; .ros.yaml or --ros for camera_info)"
    )
    p.add_argument("--ros", action="store_true", help="write --camera-out as ROS camera_info YAML")
    p.add_argument("--truth-out", help="also write the ground truth as JSON")
    add_json_flag(p)


def truth_json(truth: dict) -> dict:
    return {
        "points": [{"id": p["id"], "uv_px": p["uv_px"], "Z": p["Z"]} for p in truth["points"]],
        "lines": [{"id": ln["id"], "rho": ln["rho"], "theta": ln["theta"]} for ln in truth["lines"]],
        "regions": [
            {"id": r["id"], "area_px": r["area_px"], "centroid_px": r["centroid_px"]} for r in truth["regions"]
        ],
    }


def run(args) -> int:
    import cv2  # here, not at start-up

    from vservo.scenes import load_scene, render
    from vservo.vision import save_camera

    scene = load_scene(args.scene)
    q = parse_pose(args.pose) if args.pose else scene.goal
    scene.check_pose(q, "--pose")
    camera = scene.camera if not args.size else scene.camera.scaled(*parse_size(args.size))
    out_path = Path(args.out)
    if out_path.suffix.lower() not in (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"):
        raise UserError(f"--out: expected an image file name (.png, .jpg, ...), got {args.out!r}")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    wTc = scene.rig.wTc(q)
    frame = render(scene, wTc, camera)
    if not cv2.imwrite(str(out_path), frame.bgr):
        raise UserError(f"--out: cannot write {args.out!r}")
    truth = truth_json(scene.truth(wTc, camera))
    result = {
        "image": str(out_path),
        "width": camera.width,
        "height": camera.height,
        "K": camera.K,
        "wTc": wTc,
        "pose": list(q),
        "scene": scene.name,
        "truth": truth,
    }
    if args.camera_out:
        fmt = "ros" if args.ros or args.camera_out.endswith(".ros.yaml") else "opencv"
        result["camera"] = str(save_camera(camera, args.camera_out, fmt))
    if args.truth_out:
        import json

        from ._cliutil import to_jsonable

        Path(args.truth_out).write_text(json.dumps(to_jsonable(truth), indent=1))
    if args.json:
        emit_json(result)
    else:
        print(
            f"wrote {out_path} ({camera.width}x{camera.height}); {len(truth['points'])} points, "
            f"{len(truth['lines'])} lines, {len(truth['regions'])} regions in view",
            file=sys.stderr,
        )
    return 0
