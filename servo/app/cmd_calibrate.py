"""``vservo calibrate INPUT... --board SPEC --out CAM [--format opencv|ros] [--plot PNG] [--force]``."""

from __future__ import annotations

import logging
from pathlib import Path

from ._cliutil import EXIT_FAILED, UserError, add_json_flag, check_output_file, emit_json

HELP = "camera calibration from chessboard or ChArUco views (image files, folders or a video)"
log = logging.getLogger("vservo")

#: views taken from a video, evenly spaced (neighbouring frames add little but time)
MAX_VIDEO_VIEWS = 40


def add_arguments(p) -> None:
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="board images, folders of images, or a video")
    p.add_argument(
        "--board",
        required=True,
        metavar="SPEC",
        help="chessboard:COLSxROWS:SQUARE_M (inner corners) or charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT (squares)",
    )
    p.add_argument("--out", required=True, metavar="CAM", help="calibration file to write (YAML)")
    p.add_argument("--format", choices=("opencv", "ros"), default="opencv", help="file format (default: opencv)")
    p.add_argument("--plot", metavar="PNG", help="plot of per-view errors and of where the corners fell")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out / --plot")
    add_json_flag(p)


def _views(inputs):
    """(name, RGB image or None) for every view, in the order given, through the one frame reader
    (``vision.open_source``: images with their EXIF orientation, folders sorted by name, videos,
    bags). A video or bag gives at most :data:`MAX_VIDEO_VIEWS` frames, evenly spaced."""
    import numpy as np

    from vservo.vision import InputError, open_source

    for text in inputs:
        p = Path(text)
        try:
            src = open_source(p)
        except InputError as exc:
            raise UserError(f"INPUT {exc}") from None
        try:
            frames = list(src)
        finally:
            src.close()
        if not frames:
            raise UserError(f"INPUT {text}: no images in it")
        if src.kind == "folder":
            names = [str(p / fr.source) if p.is_dir() else str(p) for fr in frames]
        else:
            pick = np.unique(np.linspace(0, len(frames) - 1, min(MAX_VIDEO_VIEWS, len(frames))).round().astype(int))
            frames = [frames[k] for k in pick]
            names = [f"{p}#{fr.index}" for fr in frames]
        for name, fr in zip(names, frames):
            yield name, fr.image


def run(args) -> int:
    import numpy as np

    import vservo.vision as V

    try:
        board = V.parse_board(args.board)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    inputs = {f"INPUT {k}": v for k, v in enumerate(args.inputs)}
    out = check_output_file(args.out, "--out", (".yaml", ".yml", ".xml", ".json"), inputs)
    if args.plot:
        check_output_file(args.plot, "--plot", (".png", ".pdf", ".svg"), {**inputs, "--out": args.out})
    if out.exists() and not args.force:
        raise UserError(f"--out {args.out}: exists (give --force to overwrite)")
    if out.is_dir():
        raise UserError(f"--out {args.out}: is a folder, expected a file name")
    if args.plot and Path(args.plot).exists() and not args.force:
        raise UserError(f"--plot {args.plot}: exists (give --force to overwrite)")
    try:
        res = V.calibrate_views(_views(args.inputs), board)
    except V.CalibrationFailed as exc:
        rejected = [{"file": f, "reason": r} for f, r in exc.rejected]
        msg = f"{exc}"
        log.error("vservo calibrate: %s", msg)
        for r in rejected:
            log.error("  left out %s: %s", r["file"], r["reason"])
        if args.json:
            emit_json(
                {"error": {"code": EXIT_FAILED, "message": msg, "input": args.inputs}, "views_rejected": rejected}
            )
        return EXIT_FAILED
    cam = res.camera
    V.save_camera(cam, out, args.format)
    outputs = {"camera": str(out)}
    if args.plot:
        plot_calibration(res, args.plot)
        outputs["plot"] = args.plot
    doc = {
        "rms_px": res.rms_px,
        "fx": cam.fx,
        "fy": cam.fy,
        "cx": cam.cx,
        "cy": cam.cy,
        "dist": list(cam.dist),
        "width": cam.width,
        "height": cam.height,
        "board": board.describe(),
        "views_used": res.views_used,
        "views_rejected": [{"file": f, "reason": r} for f, r in res.views_rejected],
        "per_view_rms_px": res.per_view_rms_px,
        "format": args.format,
        "outputs": outputs,
    }
    if args.json:
        emit_json(doc)
    else:
        log.info(
            "calibrated from %d views (%d left out): RMS %.3f px, fx %.2f fy %.2f cx %.2f cy %.2f, dist %s",
            len(res.views_used),
            len(res.views_rejected),
            res.rms_px,
            cam.fx,
            cam.fy,
            cam.cx,
            cam.cy,
            np.array2string(np.asarray(cam.dist), precision=4),
        )
        for f, r in res.views_rejected:
            log.info("  left out %s: %s", f, r)
        log.info("wrote %s (%s)", out, args.format)
    return 0


def plot_calibration(res, path) -> None:
    """Per-view RMS (bars) and the corners of every view in the image frame (coverage)."""
    from ._plots import _plt

    plt = _plt()
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.5))
    names = [Path(n).name for n in res.views_used]
    a0.bar(range(len(names)), res.per_view_rms_px, color="tab:blue")
    a0.axhline(res.rms_px, color="k", ls="--", lw=1, label=f"overall RMS {res.rms_px:.3f} px")
    a0.set_xticks(range(len(names)))
    a0.set_xticklabels(names, rotation=60, ha="right", fontsize=7)
    a0.set_ylabel("view RMS reprojection error [px]")
    a0.set_title(f"{len(names)} views used, {len(res.views_rejected)} left out")
    a0.legend(loc="upper right", fontsize=8)
    cmap = plt.get_cmap("viridis")
    for k, uv in enumerate(res.corners_px):
        a1.plot(uv[:, 0], uv[:, 1], ".", ms=3, color=cmap(k / max(len(res.corners_px) - 1, 1)))
    w, h = res.camera.width, res.camera.height
    a1.plot([0, w, w, 0, 0], [0, 0, h, h, 0], "k-", lw=1)
    a1.set_xlim(-0.02 * w, 1.02 * w)
    a1.set_ylim(1.02 * h, -0.02 * h)
    a1.set_aspect("equal")
    a1.set_title("corners of every view used (image frame)")
    a1.set_xlabel("u [px]")
    a1.set_ylabel("v [px]")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
