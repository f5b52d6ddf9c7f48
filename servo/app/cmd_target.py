"""``vservo target print``: a target file drawn to scale, to print and stick on the wall."""

from __future__ import annotations

import sys

from ._cliutil import EXIT_OK, UserError, add_json_flag, check_input_file, check_output_file, emit_json, number

HELP = "target files: 'vservo target print TARGET.toml --out tag.png' draws the targets to scale for printing"

#: metres per inch (the DPI written into the PNG)
INCH_M = 0.0254


def add_arguments(p) -> None:
    p.add_argument("action", choices=["print"], help="print: draw the target file to scale as a PNG")
    p.add_argument("target", metavar="TARGET", help="target file ([[targets]] tables in the target's frame)")
    p.add_argument("--out", required=True, metavar="PNG", help="image to write (never overwritten without --force)")
    p.add_argument(
        "--dpi",
        type=number(30.0, 2400.0, what="a resolution [dpi]"),
        default=300.0,
        help="print resolution, dots per inch (default 300)",
    )
    p.add_argument(
        "--margin",
        type=number(0.0, 1.0, what="a margin [m]"),
        default=0.01,
        help="white margin around the targets [m] (default 0.01)",
    )
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    add_json_flag(p)


def run(args) -> int:
    from PIL import Image

    from vservo.scenes import SceneError, load_targets

    if not 30 <= args.dpi <= 2400:
        raise UserError(f"--dpi: expected 30 to 2400 dots per inch, got {args.dpi}")
    if not 0 <= args.margin <= 1:
        raise UserError(f"--margin: expected 0 to 1 m, got {args.margin}")
    check_input_file(args.target, "TARGET", text=True, what="TOML file")
    out = check_output_file(args.out, "--out", (".png",), {"TARGET": args.target})
    if out.exists() and not args.force:
        raise UserError(f"--out: {out} exists (use --force to overwrite)")
    if out.suffix.lower() != ".png":
        raise UserError(f"--out: expected a .png file, got {out}")
    try:
        targets = load_targets(args.target)
    except SceneError as exc:
        raise UserError(str(exc)) from None
    px_per_m = args.dpi / INCH_M
    img, _ = targets.drawing(px_per_m, args.margin)
    Image.fromarray(img).save(out, dpi=(args.dpi, args.dpi))
    h, w = img.shape[:2]
    d = {
        "image": str(out),
        "width_px": w,
        "height_px": h,
        "dpi": args.dpi,
        "width_m": w / px_per_m,
        "height_m": h / px_per_m,
        "targets": [{"name": t.name, "kind": t.kind} for t in targets.targets],
    }
    if args.json:
        emit_json(d)
    else:
        print(
            f"target: {out} ({w}x{h} px = {100 * w / px_per_m:.1f} x {100 * h / px_per_m:.1f} cm at {args.dpi:g} dpi); "
            "print at 100 % scale and check the tag size with a ruler",
            file=sys.stderr,
        )
    return EXIT_OK
