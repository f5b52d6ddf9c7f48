"""``vservo features IMG --camera CAM --kind ... [--reference REF] [--json] [--annotate OUT.png]``."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from ._cliutil import UserError, add_json_flag, check_output_file, emit_json, load_camera_arg, read_image_arg

if TYPE_CHECKING:
    import numpy as np

HELP = "extract image features (dots, tags, lines, regions, keypoints), optionally matched to a reference image"
log = logging.getLogger("vservo")


def add_arguments(p) -> None:
    p.add_argument("image", metavar="IMG", help="image file (PNG, JPEG, ...)")
    p.add_argument("--camera", metavar="CAM", required=True, help="calibration file (OpenCV or ROS YAML)")
    p.add_argument("--kind", choices=tuple(EXTRACTORS), default="tags", help="feature kind (default: tags)")
    p.add_argument("--reference", metavar="REF", help="reference image: match the features to it")
    p.add_argument("--family", default="apriltag_36h11", help="tag family (default: apriltag_36h11)")
    p.add_argument(
        "--detector", choices=("orb", "sift"), default="orb", help="keypoints: detector/descriptor (default: orb)"
    )
    p.add_argument(
        "--polarity",
        choices=("dark", "light"),
        default="dark",
        help="dots/regions darker or lighter than the background",
    )
    p.add_argument("--color", metavar="R,G,B", help="regions: segment this RGB colour (0-255) instead of a threshold")
    p.add_argument("--annotate", metavar="OUT.png", help="write the image with what was found drawn on it")
    add_json_flag(p)


def _read_image(path: str, name: str) -> np.ndarray:
    return read_image_arg(path, name)


def _parse_color(text):
    if text is None:
        return None
    try:
        c = [float(v) for v in text.split(",")]
        if len(c) != 3 or not all(0 <= v <= 255 for v in c):
            raise ValueError
    except ValueError:
        raise UserError(f"--color: expected R,G,B with values in 0..255, got {text!r}") from None
    return c


class _Extractor:
    """One ``--kind`` of ``vservo features``: how it measures an image with the command's options,
    and what it adds to the output. The base is a plain extractor measured against the reference
    measurement in the same image frame; the subclasses add what differs."""

    #: a reference image of another size can be matched (keypoints: by descriptors)
    any_size_reference = False

    def __init__(self, name: str, measure):
        self.name = name
        self._measure = measure

    def measure(self, img, camera, ref_img, args):
        """``(measurement, reference measurement or None, context)``."""
        ref_meas = self._measure(ref_img, camera, None, args) if ref_img is not None else None
        return self._measure(img, camera, ref_meas, args), ref_meas, None

    def add_output(self, out: dict, meas, img, ref_img, args, ctx) -> None:
        """Kind-specific keys of the JSON document."""

    def warn(self, args, out: dict) -> None:
        """Say on stderr what the JSON alone would leave a user to guess."""

    def found(self, meas, out: dict) -> str:
        return f"{meas.n_valid} {self.name}"


class _Tags(_Extractor):
    def add_output(self, out, meas, img, ref_img, args, ctx) -> None:
        import vservo.vision as V

        tags = meas.extra["tags"]
        out["tags"] = [{"id": int(i), "corners_px": c} for i, c in zip(tags.ids, tags.corners_px)]
        out["n_tags"] = len(tags)
        if len(tags) == 0:
            out["families_found"] = V.tag_families_in(img, skip=args.family)

    def warn(self, args, out) -> None:
        if out["n_tags"]:
            return
        fams = out["families_found"]
        if fams:
            listed = ", ".join(f"{f} ({n} tag{'s' if n > 1 else ''})" for f, n in fams.items())
            log.warning(
                "%s: no %s tag found; the image contains %s: try --family %s",
                args.image,
                args.family,
                listed,
                next(iter(fams)),
            )
        else:
            log.warning("%s: no %s tag found, nor a tag of any other family", args.image, args.family)

    def found(self, meas, out) -> str:
        return f"{out['n_tags']} tags ({meas.n_valid} corners)"


class _Keypoints(_Extractor):
    any_size_reference = True

    def measure(self, img, camera, ref_img, args):
        import vservo.vision as V

        matcher = V.KeypointMatcher(ref_img if ref_img is not None else img, method=args.detector)
        if ref_img is None:
            return V.keypoint_reference(camera, matcher), None, matcher
        ref_cam = camera if ref_img.shape[:2] == img.shape[:2] else camera.scaled(ref_img.shape[1], ref_img.shape[0])
        return V.measure_keypoints(img, camera, matcher), V.keypoint_reference(ref_cam, matcher), matcher

    def add_output(self, out, meas, img, ref_img, args, ctx) -> None:
        import vservo.vision as V

        kp = {"detector": args.detector, "budget": V.KEYPOINT_BUDGET, "n_reference": len(ctx)}
        if ref_img is not None:
            kp.update(meas.extra["matches"].summary())
        out["keypoints"] = kp

    def warn(self, args, out) -> None:
        kp = out["keypoints"]
        if "accepted" in kp and not kp["accepted"]:
            log.warning(
                "%s: keypoint matches refused (%s): %d candidates, %d inliers; the views may not overlap",
                args.image,
                kp["reason"],
                kp["candidates"],
                kp["inliers"],
            )


def _dots(img, camera, ref, args):
    import vservo.vision as V

    return V.measure_dots(img, camera, ref, polarity=args.polarity)


def _tags(img, camera, ref, args):
    import vservo.vision as V

    return V.measure_tags(img, camera, ref, family=args.family)


def _lines(img, camera, ref, args):
    import vservo.vision as V

    return V.measure_lines(img, camera, ref)


def _regions(img, camera, ref, args):
    import vservo.vision as V

    col = _parse_color(args.color)
    kw = {"color": col} if col is not None else {"polarity": args.polarity}
    return V.measure_regions(img, camera, ref, **kw)


#: THE table of ``--kind``: the extractors of vservo.vision with this command's options
EXTRACTORS: dict[str, _Extractor] = {
    "dots": _Extractor("dots", _dots),
    "tags": _Tags("tags", _tags),
    "lines": _Extractor("lines", _lines),
    "regions": _Extractor("regions", _regions),
    "keypoints": _Keypoints("keypoints", None),
}


def run(args) -> int:
    import numpy as np

    import vservo.vision as V

    if args.family not in V.TAG_FAMILIES:
        raise UserError(f"--family: expected one of {sorted(V.TAG_FAMILIES)}, got {args.family!r}")
    _parse_color(args.color)
    if args.annotate:
        inputs = {"IMG": args.image, "--reference": args.reference, "--camera": args.camera}
        check_output_file(args.annotate, "--annotate", (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"), inputs)
    camera = load_camera_arg(args.camera, "--camera")
    img = _read_image(args.image, "IMG")
    if img.shape[:2] != (camera.height, camera.width):
        log.warning(
            "IMG is %dx%d but the calibration is %dx%d: intrinsics are scaled",
            img.shape[1],
            img.shape[0],
            camera.width,
            camera.height,
        )
        camera = camera.scaled(img.shape[1], img.shape[0])
    ref_img = _read_image(args.reference, "--reference") if args.reference else None
    kind = args.kind
    ex = EXTRACTORS[kind]
    if ref_img is not None and ref_img.shape[:2] != img.shape[:2] and not ex.any_size_reference:
        raise UserError(
            f"--reference {args.reference}: size {ref_img.shape[1]}x{ref_img.shape[0]} differs from IMG's "
            f"{img.shape[1]}x{img.shape[0]}; only --kind keypoints matches a reference of another size "
            f"(--kind {kind} compares positions in one image frame)"
        )
    meas, ref_meas, ctx = ex.measure(img, camera, ref_img, args)

    out = {
        "image": args.image,
        "kind": kind,
        "width": img.shape[1],
        "height": img.shape[0],
        "points": [],
        "lines": [],
        "regions": [],
    }
    ok = meas.valid
    if meas.kind == "points":
        out["points"] = [{"id": fid, "uv_px": meas.uv_px[k]} for k, fid in enumerate(meas.ids) if ok[k]]
    elif meas.kind == "lines":
        out["lines"] = [
            {
                "id": fid,
                "rho": meas.values[k, 0],
                "theta": meas.values[k, 1],
                "uv_px": meas.uv_px[k],
                "endpoints_px": meas.extra["endpoints_px"][k],
            }
            for k, fid in enumerate(meas.ids)
            if ok[k]
        ]
    else:
        area = meas.extra["area_px"]
        out["regions"] = [
            {
                "id": fid,
                "area_px": area[k],
                "centroid_px": meas.uv_px[k],
                "a": meas.values[k, 0],
                "xg": meas.values[k, 1],
                "yg": meas.values[k, 2],
                "alpha": meas.values[k, 3],
            }
            for k, fid in enumerate(meas.ids)
            if ok[k]
        ]
    out["n_features"] = len(meas)
    out["n_valid"] = meas.n_valid
    ex.add_output(out, meas, img, ref_img, args, ctx)
    if ref_meas is not None:
        both = meas.valid & ref_meas.valid
        m = []
        for k in np.nonzero(both)[0]:
            d = {"id": meas.ids[k], "ref_uv_px": ref_meas.uv_px[k], "uv_px": meas.uv_px[k]}
            if meas.kind == "lines":
                d.update(
                    ref_rho=ref_meas.values[k, 0],
                    ref_theta=ref_meas.values[k, 1],
                    rho=meas.values[k, 0],
                    theta=meas.values[k, 1],
                )
            m.append(d)
        out["matches"] = m
        out["n_reference"] = int(ref_meas.n_valid)
        if meas.kind == "points":
            out["error_px"] = meas.error_px(ref_meas)
    if args.annotate:
        _annotate(img, meas, ref_meas, args.annotate)
        out["annotated"] = args.annotate
    ex.warn(args, out)
    if args.json:
        emit_json(out)
    else:
        what = ex.found(meas, out)
        log.info("%s: %s found (%s)", args.image, what, "matched to the reference" if ref_meas else "no reference")
        for p in out["points"]:
            log.info("  %-12s u=%8.2f v=%8.2f", p["id"], *p["uv_px"])
        for ln in out["lines"]:
            log.info("  %-12s rho=%+.5f theta=%+.5f rad", ln["id"], ln["rho"], ln["theta"])
        for r in out["regions"]:
            log.info("  %-12s area=%.1f px^2 centroid=(%.2f, %.2f)", r["id"], r["area_px"], *r["centroid_px"])
        if ref_meas is not None:
            log.info("  %d matches to the reference", len(out["matches"]))
    return 0


def _annotation_scale(shape) -> float:
    """Marker and text size factor: 1 at 640x480, growing with the image diagonal."""
    import numpy as np

    return max(1.0, float(np.hypot(shape[0], shape[1])) / 800.0)


def _annotate(img, meas, ref_meas, path) -> None:
    import cv2  # here, not at start-up
    import numpy as np

    if img.ndim == 2:
        vis = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        vis = cv2.cvtColor(img, cv2.COLOR_RGBA2BGR)
    else:
        vis = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    green, red, blue = (0, 200, 0), (0, 0, 255), (255, 128, 0)
    k_s = _annotation_scale(vis.shape)
    thin, mark = max(1, round(k_s)), round(8 * k_s)

    def P(uv):
        return int(round(uv[0] * 16)), int(round(uv[1] * 16))

    for k in np.nonzero(meas.valid)[0]:
        uv = meas.uv_px[k]
        if ref_meas is not None and ref_meas.valid[k] and meas.kind == "points":
            cv2.line(vis, P(ref_meas.uv_px[k]), P(uv), blue, thin, cv2.LINE_AA, 4)
        if meas.kind == "lines":
            e = meas.extra["endpoints_px"][k]
            cv2.line(vis, P(e[0]), P(e[1]), red, 2 * thin, cv2.LINE_AA, 4)
        elif meas.kind == "regions":
            r = meas.extra["regions"][k]
            if r is not None and len(r.contour_px):
                cv2.polylines(vis, [r.contour_px.astype(np.int32).reshape(-1, 1, 2)], True, red, thin, cv2.LINE_AA)
        cv2.drawMarker(vis, (int(round(uv[0])), int(round(uv[1]))), green, cv2.MARKER_CROSS, mark, thin, cv2.LINE_AA)
        if len(meas) <= 64:
            cv2.putText(
                vis,
                meas.ids[k],
                (int(uv[0]) + round(4 * k_s), int(uv[1]) - round(4 * k_s)),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.35 * k_s,
                green,
                thin,
                cv2.LINE_AA,
            )
    if not cv2.imwrite(str(path), vis):
        raise OSError(f"--annotate {path}: OpenCV could not write the image")
