r"""The ideal-feature simulator's further feature kinds (``vservo sim`` names, shared/CLI.md).

``ellipse``, ``segments``, ``polar``, ``vanishing``, ``points3d``, ``depth`` and ``luminance``.
Each is measured the way an image pipeline would (pixels, with the configured noise and focal
error, then the feature), from the configuration's ``[target] points`` (world, metres):

- ``ellipse``: the circle in the points' plane, centred on their centroid, of radius
  ``target.radius`` (default: the points' mean distance to the centroid, so points on a circle
  lie on it). Measured as 64 boundary points (pixels, noisy) through an algebraic conic fit,
  then (x_g, y_g, n20, n11, n02). Five features: the roll about the circle's normal is free.
- ``segments``: the segments between consecutive points (closed polygon), (x_c, y_c, l, α);
  ``segment_form = "normalized"`` gives (x_c/l, y_c/l, 1/l, α).
- ``polar``: each point as (ρ, θ).
- ``vanishing``: the vanishing point of the lines through points 0-1 and 2-3 (two parallel 3D
  lines, e.g. floor tape seen along its length): 2 rows that move with the rotation only;
  translation is not observed (the position error is reported as is).
- ``points3d``: each point in the camera frame (from the target pose: exact, or PnP when the
  pixels are noisy or the intrinsics wrong).
- ``depth``: each image point (x, y) and log(Z/Z*), Z from the pose estimate.
- ``luminance``: a planar textured target (``target.texture``, an image file found next to the
  config or among the scene assets), its 4 corners the 4 points (TL, TR, BR, BL seen from its
  front); each image is the exact warp of the texture by the plane homography (no GL), and the
  law is :class:`PhotometricLaw` (``[luminance]`` table: ``sigmas_px``, ``step_px``,
  ``roi_margin_px``, ``gain``, ``mu0``, ``L_from``, ``stop_rms``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from vservo.vision import inv_T, thetau

from ._features import FeatureSet, PointFeature, plane_inverse_depth
from ._features_more import (
    DepthFeature,
    EllipseFeature,
    Point3DFeature,
    PolarPointFeature,
    SegmentFeature,
    VanishingPointFeature,
    ellipse_from_conic,
)
from ._luminance import (
    PhotometricLaw,
    PhotometricState,
    luminance_feature,
    roi_pixels,
    texture_homography,
    warp_texture,
)

__all__ = ["SIM_KINDS", "SimKind", "simulate_luminance", "fit_conic"]

ELLIPSE_SAMPLES = 64  # boundary points of the simulated ellipse measurement (any >= 5 fits exactly without noise)


def _bad(key: str, expected: str, got) -> ValueError:
    return ValueError(f"config key '{key}': expected {expected}, got {got!r}")


def fit_conic(xy) -> np.ndarray:
    r"""Algebraic conic fit (3, 3) to points ``xy`` (N, 2), N >= 5: smallest singular vector of
    ``[x², xy, y², x, y, 1]`` (exact for points on a conic)."""
    x, y = np.asarray(xy, dtype=float).reshape(-1, 2).T
    D = np.column_stack([x * x, x * y, y * y, x, y, np.ones_like(x)])
    a, b, c, d, e, f = np.linalg.svd(D, full_matrices=False)[2][-1]
    return np.array([[a, b / 2, d / 2], [b / 2, c, e / 2], [d / 2, e / 2, f]])


def _check_coplanar(tgt, pts, name):
    c = pts.mean(axis=0)
    sv = np.linalg.svd(pts - c, compute_uv=False)
    if not (len(pts) >= 3 and sv[-1] <= 1e-9 * max(sv[0], 1e-12)):
        raise _bad("target.points", f"coplanar points for features = {name!r}", tgt["points"])


def _no_options(doc, tgt, pts, base) -> dict:
    return {}


def _ellipse_options(doc, tgt, pts, base) -> dict:
    _check_coplanar(tgt, pts, "ellipse")
    c = pts.mean(axis=0)
    Vt = np.linalg.svd(pts - c)[2]
    r = tgt.get("radius", float(np.mean(np.linalg.norm(pts - c, axis=1))))
    if isinstance(r, bool) or not isinstance(r, (int, float)) or not r > 0:
        raise _bad("target.radius", "a number > 0 (metres)", r)
    return {"circle_centre": c, "circle_normal": Vt[-1], "radius": float(r)}


def _segments_options(doc, tgt, pts, base) -> dict:
    form = doc.get("segment_form", "raw")
    if form not in ("raw", "normalized"):
        raise _bad("segment_form", "'raw' or 'normalized'", form)
    return {"normalized": form == "normalized"}


def _vanishing_options(doc, tgt, pts, base) -> dict:
    d1, d2 = pts[1] - pts[0], pts[3] - pts[2]
    if np.linalg.norm(np.cross(d1, d2)) > 1e-9 * np.linalg.norm(d1) * np.linalg.norm(d2):
        raise _bad(
            "target.points", "points 0-1 and 2-3 on two parallel lines for features = 'vanishing'", tgt["points"]
        )
    return {"direction_w": d1 / np.linalg.norm(d1)}


def _luminance_options(doc, tgt, pts, base) -> dict:
    _check_coplanar(tgt, pts, "luminance")
    if len(pts) != 4:
        raise _bad("target.points", "the 4 corners TL, TR, BR, BL of the textured target", tgt["points"])
    name = tgt.get("texture")
    if not isinstance(name, str):
        raise _bad("target.texture", "an image file name", name)
    here = Path(__file__).resolve().parents[1] / "scenes" / "assets"
    cands = ([base / name] if base is not None else []) + [Path(name), here / name]
    path = next((p for p in cands if p.is_file()), None)
    img = None if path is None else cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise _bad("target.texture", "a readable image (next to the config or among the scene assets)", name)
    lum = doc.get("luminance", {})
    if not isinstance(lum, dict):
        raise _bad("luminance", "a table", lum)
    unknown = sorted(set(lum) - {"sigmas_px", "step_px", "roi_margin_px", "gain", "mu0", "L_from", "stop_rms"})
    if unknown:
        raise ValueError(f"config key 'luminance.{unknown[0]}': unknown key")
    sig = lum.get("sigmas_px", [24.0, 12.0, 6.0, 3.0, 1.0])
    if not isinstance(sig, list) or not sig or not all(isinstance(v, (int, float)) and v >= 0 for v in sig):
        raise _bad("luminance.sigmas_px", "a non-empty list of blur sigmas >= 0 [px], coarse first", sig)
    step = lum.get("step_px", 4)
    margin = lum.get("roi_margin_px", 4)
    for key, v in (("step_px", step), ("roi_margin_px", margin)):
        if isinstance(v, bool) or not isinstance(v, int) or v < (1 if key == "step_px" else 0):
            raise _bad(f"luminance.{key}", "an integer >= 1" if key == "step_px" else "an integer >= 0", v)
    try:
        law = PhotometricLaw(
            gain=float(lum.get("gain", 1.0)),
            mu0=float(lum.get("mu0", 0.1)),
            L_from=str(lum.get("L_from", "mean")),
            sigmas_px=tuple(float(v) for v in sig),
        )
    except (TypeError, ValueError) as exc:
        raise ValueError(f"config key 'luminance': {exc}") from None
    stop_rms = lum.get("stop_rms", 0.05)
    if isinstance(stop_rms, bool) or not isinstance(stop_rms, (int, float)) or not stop_rms > 0:
        raise _bad("luminance.stop_rms", "a number > 0 [grey levels]", stop_rms)
    if doc.get("noise_px", 0.0) != 0.0:
        raise _bad("noise_px", "0 for features = 'luminance' (pixel-position noise does not apply)", doc["noise_px"])
    tl, tr, bl = pts[0], pts[1], pts[3]
    return {
        "texture": img.astype(np.float64),
        "law": law,
        "step_px": step,
        "roi_margin_px": margin,
        "stop_rms": float(stop_rms),
        "size_m": (float(np.linalg.norm(tr - tl)), float(np.linalg.norm(bl - tl))),
    }


def _plane_c(meas, wTc, const):
    """(n_c, d): the target plane n.P = d in the camera frame (true, or frontal at ``const``)."""
    if const is not None:
        return np.array([0.0, 0.0, 1.0]), const
    cTw = inv_T(wTc)
    n_c = cTw[:3, :3] @ meas.normal_w
    return n_c, float(n_c @ (cTw[:3, :3] @ meas.centroid_w + cTw[:3, 3]))


def _const_depth(cfg):
    return None if cfg.depth == "true" else float(cfg.depth)


def _ellipse_features(meas, wTc, noisy: bool) -> FeatureSet:
    cfg, opt = meas.cfg, meas.cfg.extra
    cTw = inv_T(wTc)
    a = np.linspace(0.0, 2.0 * math.pi, ELLIPSE_SAMPLES, endpoint=False)
    n = opt["circle_normal"]
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    B_w = opt["circle_centre"] + opt["radius"] * (np.outer(np.cos(a), e1) + np.outer(np.sin(a), e2))
    uvb, _ = cfg.camera.project(B_w @ cTw[:3, :3].T + cTw[:3, 3])
    if noisy and cfg.noise_px > 0:
        uvb = uvb + meas.rng.normal(0.0, cfg.noise_px, uvb.shape)
    n_c, d = _plane_c(meas, wTc, _const_depth(cfg))
    xg, yg, n20, n11, n02 = ellipse_from_conic(fit_conic(meas.assumed.pixel_to_normalized(uvb)))
    return FeatureSet((EllipseFeature(xg, yg, n20, n11, n02, *plane_inverse_depth(np.append(n_c, -d))),))


def _image_points(meas, wTc, noisy):
    """Normalized points (N, 2) as measured, and their depths (N,) (true or the constant)."""
    _, uv, Ztrue = meas.pixels(wTc, noisy)
    const = _const_depth(meas.cfg)
    return meas.assumed.pixel_to_normalized(uv), (Ztrue if const is None else np.full(len(uv), const)), uv


def _segments_features(meas, wTc, noisy: bool) -> FeatureSet:
    xy, Z, _ = _image_points(meas, wTc, noisy)
    N = len(xy)
    pairs = [(0, 1)] if N == 2 else [(i, (i + 1) % N) for i in range(N)]
    norm = meas.cfg.extra["normalized"]
    return FeatureSet(
        tuple(
            SegmentFeature(
                float(xy[i, 0]), float(xy[i, 1]), float(Z[i]), float(xy[j, 0]), float(xy[j, 1]), float(Z[j]), norm
            )
            for i, j in pairs
        )
    )


def _polar_features(meas, wTc, noisy: bool) -> FeatureSet:
    xy, Z, _ = _image_points(meas, wTc, noisy)
    return FeatureSet(tuple(PolarPointFeature.from_xy(x, y, z) for (x, y), z in zip(xy, Z)))


def _vanishing_features(meas, wTc, noisy: bool) -> FeatureSet:
    xy, _, _ = _image_points(meas, wTc, noisy)
    h = np.column_stack([xy, np.ones(len(xy))])
    l1, l2 = _rho_theta(np.cross(h[0], h[1])), _rho_theta(np.cross(h[2], h[3]))
    return FeatureSet((VanishingPointFeature.from_lines(l1, l2),))


def _estimated_points(meas, wTc, uv):
    cTt = meas.pose_cTt(wTc, uv)
    return meas.cfg.points_w @ cTt[:3, :3].T + cTt[:3, 3]


def _points3d_features(meas, wTc, noisy: bool) -> FeatureSet:
    _, _, uv = _image_points(meas, wTc, noisy)
    return FeatureSet(tuple(Point3DFeature.from_camera_point(P) for P in _estimated_points(meas, wTc, uv)))


def _depth_features(meas, wTc, noisy: bool) -> FeatureSet:
    """Image points + log(Z/Z*) from the pose estimate."""
    xy, Z, uv = _image_points(meas, wTc, noisy)
    P_est = _estimated_points(meas, wTc, uv)
    if _const_depth(meas.cfg) is None:
        Z = P_est[:, 2]
    Zs = meas.goal_depths if meas.goal_depths is not None else P_est[:, 2]
    feats: list = [PointFeature(float(x), float(y), float(z)) for (x, y), z in zip(xy, Z)]
    feats += [DepthFeature(float(x), float(y), float(z), float(zs)) for (x, y), z, zs in zip(xy, P_est[:, 2], Zs)]
    return FeatureSet(tuple(feats))


def _depth_goal(meas, goal_wTc, uv) -> None:
    cTt = meas.pose_cTt(goal_wTc, uv)
    meas.goal_depths = meas.cfg.points_w @ cTt[2, :3] + cTt[2, 3]


@dataclass(frozen=True)
class SimKind:
    """A feature name of the simulator: what it needs and how it measures.

    ``need``: fewest target points; ``options(doc, target, points, base_dir) -> dict`` checks
    its keys (``SimConfig.extra``); ``features(measurer, wTc, noisy) -> FeatureSet``;
    ``goal(measurer, goal_wTc, uv)``: what the desired features need first (Z*); ``loop``:
    a loop of its own (``loop(cfg, record) -> SimResult``) instead of the IBVS one.
    """

    name: str
    need: int
    options: Callable = _no_options
    features: Callable | None = None
    goal: Callable | None = None
    loop: Callable | None = None


def _rho_theta(l_h) -> tuple[float, float]:
    """(ρ, θ) of the homogeneous image line ``l_h`` (3,): ``a x + b y + c = 0``."""
    h = math.hypot(l_h[0], l_h[1])
    return -float(l_h[2]) / h, math.atan2(l_h[1], l_h[0])


def simulate_luminance(cfg, record: bool = True):
    """Photometric servoing on the exact image of the textured plane (see the module doc).

    The stop rule: on the last (finest) level, the RMS intensity error is below
    ``luminance.stop_rms`` [grey levels]; the run is ``"lost"`` when a target corner leaves
    the image (the ROI would see the background) only if ``stop_on_lost``.
    """
    from ._robots import FreeCamera, camera_jacobian
    from ._sim import SimResult

    opt = cfg.extra
    law: PhotometricLaw = opt["law"]
    cam = cfg.camera
    k = 1.0 + cfg.focal_error
    assumed = type(cam)(cam.fx * k, cam.fy * k, cam.cx, cam.cy, cam.width, cam.height)
    robot = FreeCamera(cfg.max_linear, cfg.max_angular) if cfg.robot == "camera" else cfg.unicycle
    pose_of = (lambda st: st) if cfg.robot == "camera" else cfg.unicycle.camera_pose
    w, h = opt["size_m"]
    tex = opt["texture"]
    P = cfg.points_w
    centre = P.mean(axis=0)
    n_w = np.cross(P[1] - P[0], P[3] - P[0])
    n_w /= np.linalg.norm(n_w)
    # target frame: origin at the centre, x along TL->TR, y along BL->TL, z = front normal
    x_t = (P[1] - P[0]) / np.linalg.norm(P[1] - P[0])
    y_t = (P[0] - P[3]) / np.linalg.norm(P[0] - P[3])
    wTt = np.eye(4)
    wTt[:3, :3] = np.column_stack([x_t, y_t, np.cross(x_t, y_t)])
    wTt[:3, 3] = centre

    def image(wTc):
        return warp_texture(tex, texture_homography(cam, inv_T(wTc) @ wTt, tex.shape, w, h), cam.size)

    def plane_abc(wTc):
        cTt = inv_T(wTc) @ wTt
        n_c = cTt[:3, 2]
        if cfg.depth != "true":
            return (0.0, 0.0, 1.0 / float(cfg.depth))
        return plane_inverse_depth(np.append(n_c, -float(n_c @ cTt[:3, 3])))

    goal_wTc = pose_of(cfg.goal)
    I_star = image(goal_wTc)
    uv_goal, _ = cam.project_world(goal_wTc, P)
    mask = np.zeros((cam.height, cam.width), np.uint8)
    cv2.fillConvexPoly(mask, np.round(uv_goal).astype(np.int32), 1)
    roi = roi_pixels(mask, opt["step_px"], opt["roi_margin_px"])
    s_star = [luminance_feature(I_star, assumed, roi, plane_ABC=plane_abc(goal_wTc), sigma_px=s) for s in law.sigmas_px]
    state = np.array(cfg.start, dtype=float)
    pst = PhotometricState(0, law.mu0)
    hist_e, hist_p, hist_m, hist_pe, hist_re, hist_l = [], [], [], [], [], []
    reason, converged, steps, rms, min_margin, in_view = "max_steps", False, cfg.max_steps, math.nan, math.inf, True
    inv_goal = inv_T(goal_wTc)
    for it in range(cfg.max_steps + 1):
        wTc = pose_of(state)
        uvc, Zc = cam.project_world(wTc, P)
        if (~(Zc > 1e-9)).any() or not cam.in_view(uvc, cfg.border_px).all():
            in_view = False
            if cfg.stop_on_lost or (~(Zc > 1e-9)).any():
                reason, steps = "lost", it
                break
        lvl = pst.level
        s = luminance_feature(image(wTc), assumed, roi, plane_ABC=plane_abc(wTc), sigma_px=law.sigmas_px[lvl])
        cJq = None if isinstance(robot, FreeCamera) else camera_jacobian(robot, state)
        q, rms, margin, pst = law(s, s_star[lvl], cJq, pst)
        min_margin = min(min_margin, margin)
        if record:
            cd = inv_goal @ wTc
            hist_e.append(rms)
            hist_p.append(wTc[:3, 3].tolist())
            hist_m.append(margin)
            hist_pe.append(float(np.linalg.norm(cd[:3, 3])))
            hist_re.append(float(np.linalg.norm(thetau(cd[:3, :3]))))
            hist_l.append(lvl)
        if not math.isfinite(rms):
            reason, steps = "diverged", it
            break
        if law.on_last_level(PhotometricState(lvl)) and rms < opt["stop_rms"]:
            reason, steps, converged = "converged", it, True
            break
        if it == cfg.max_steps:
            break
        qs, _ = robot.saturate(q)
        state = robot.step(state, qs, cfg.dt)
    cdTc = inv_goal @ pose_of(state)
    return SimResult(
        converged=converged,
        steps=int(steps),
        reason=reason,
        final_error_norm=float(rms),
        final_position_error_m=float(np.linalg.norm(cdTc[:3, 3])),
        final_rotation_error_rad=float(np.linalg.norm(thetau(cdTc[:3, :3]))),
        seed=cfg.seed,
        history={
            "error_norm": hist_e,
            "camera_position": hist_p,
            "margin": hist_m,
            "position_error_m": hist_pe,
            "rotation_error_rad": hist_re,
            "level": hist_l,
        },
        min_margin=float(min_margin),
        max_wheel_speed=0.0,
        points_always_in_view=in_view,
    )


#: the simulator's names beyond points, lines, moments, pbvs and hybrid (shared/CLI.md)
SIM_KINDS: dict[str, SimKind] = {
    k.name: k
    for k in (
        SimKind("ellipse", 3, _ellipse_options, _ellipse_features),
        SimKind("segments", 2, _segments_options, _segments_features),
        SimKind("polar", 1, features=_polar_features),
        SimKind("vanishing", 4, _vanishing_options, _vanishing_features),
        SimKind("points3d", 3, features=_points3d_features),
        SimKind("depth", 4, features=_depth_features, goal=_depth_goal),
        SimKind("luminance", 4, _luminance_options, loop=simulate_luminance),
    )
}
