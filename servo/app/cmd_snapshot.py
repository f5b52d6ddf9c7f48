"""``vservo snapshot``: render the robot camera's image at a pose, with the ground truth."""

from __future__ import annotations

import sys
from pathlib import Path

from ._cliutil import add_json_flag, check_camera, check_output_file, emit_json, parse_pose, parse_size

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
CAMERA_SUFFIXES = (".yaml", ".yml", ".xml", ".json")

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

    # every input and output checked before anything is rendered or written
    out_path = check_output_file(args.out, "--out", IMAGE_SUFFIXES)
    outputs = {"--out": args.out}
    if args.camera_out:
        check_output_file(args.camera_out, "--camera-out", CAMERA_SUFFIXES, inputs=outputs)
        outputs["--camera-out"] = args.camera_out
    if args.truth_out:
        check_output_file(args.truth_out, "--truth-out", (".json",), inputs=outputs)
    size = parse_size(args.size) if args.size else None
    q = parse_pose(args.pose) if args.pose else None
    scene = load_scene(args.scene)
    if q is None:
        q = scene.goal
    scene.check_pose(q, "--pose")
    check_camera(scene.camera, scene.source)
    camera = scene.camera if size is None else scene.camera.scaled(*size)
    wTc = scene.rig.wTc(q)
    frame = render(scene, wTc, camera)
    if not cv2.imwrite(str(out_path), frame.bgr):
        raise OSError(f"--out {args.out}: OpenCV could not write the image")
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
