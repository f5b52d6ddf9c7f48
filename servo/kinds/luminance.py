r"""Luminance: photometric servoing (Collewet & Marchand 2011) on a textured planar target.

The features are the image itself: the intensity at every ``ROI_STEP_PX``-th pixel of a region
of interest fixed in the image (the target's pixels at the goal), with
:math:`L_I = -(\nabla I_x L_x + \nabla I_y L_y)` (:class:`LuminanceFeature`), the depth from the
target's plane at the desired pose.

The rows of the measurement are a grid of points over the target at the reference; each frame
their positions are carried by the homography that aligns the reference image to the current
one (``cv2.findTransformECC``, itself photometric), so that the pipeline's pixel error — the
stop rule, the log, the video — is the image misalignment in pixels. The law never uses those
positions: it servos on the intensities.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from vservo.vision import Camera, Measurement, as_gray, inv_T

from .._features import FeatureSet, plane_inverse_depth
from .._luminance import luminance_feature, roi_pixels
from ._base import Depth, FeatureKind, KindDefaults, Reference, SceneTie
from .lines import Lines

__all__ = ["LUMINANCE", "Luminance"]

#: grid of rows over the image (columns x rows) and its margin to the border [px]
GRID, GRID_MARGIN_PX = (16, 12), 16.0
#: a grid point is on the target when it is this far inside its outline at the goal [px]
TARGET_MARGIN_PX = 12.0
#: every this many pixels of the ROI in u and v (a few thousand rows at 640x480: enough, and cheap)
ROI_STEP_PX = 4
#: blur of the images before the gradients [px]: the servo starts 0.3 m out (the handoff), where a
#: sharp image linearizes badly; measured from that handoff: 95 steps at 8 px, 157 at 4 px
BLUR_PX = 8.0
#: ECC alignment (the rows' positions): half resolution, this many iterations / this increment
ECC_SCALE, ECC_ITERATIONS, ECC_EPS = 0.5, 50, 1e-6


def _roi_uv(meas: Measurement, camera: Camera) -> np.ndarray:
    """ROI pixels (K, 2): inside the convex hull of the reference rows, sub-sampled."""
    pts = meas.uv_px[meas.valid]
    mask = np.zeros((camera.height, camera.width), np.uint8)
    if len(pts) >= 3:
        hull = cv2.convexHull(np.round(pts).astype(np.int32))
        cv2.fillConvexPoly(mask, hull, 1)
    return roi_pixels(mask, ROI_STEP_PX, 0)


def _ecc(ref_gray, gray, H0):
    """Homography (3, 3) with ``uv_now ~ H uv_ref`` (full-resolution pixels), or None."""
    s = ECC_SCALE
    S = np.diag([s, s, 1.0])
    a = cv2.resize(ref_gray, None, fx=s, fy=s, interpolation=cv2.INTER_AREA).astype(np.float32)
    b = cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_AREA).astype(np.float32)
    W = (S @ H0 @ np.linalg.inv(S)).astype(np.float32)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, ECC_ITERATIONS, ECC_EPS)
    try:
        _, W = cv2.findTransformECC(a, b, W, cv2.MOTION_HOMOGRAPHY, crit, None, 5)
    except cv2.error:
        return None
    return np.linalg.inv(S) @ W.astype(float) @ S


class Luminance(FeatureKind):
    name = "luminance"
    #: scene target kinds this feature kind servos on (a textured poster)
    scene_targets = ("poster",)
    measurement_kind = "points"
    has_points = False
    defaults = KindDefaults(
        # the rows' positions come from a homography fitted to the whole ROI: ~0.05 px on renders;
        # 0.3 px RMS of misalignment is reached and held
        stop_px=0.3,
        # the homography needs 4 rows on the target
        min_features=4,
        # the rows are virtual: no border weighting (the ROI is fixed in the image)
        border_px=0.0,
        # ½(L(I) + L(I*)) converges from farther than L(I*) alone (README: 18/20 vs 15/20 starts)
        L_from="mean",
        L_choices=("mean", "desired", "current"),
        schemes=("ibvs",),
        reference_min=4,
    )

    def reference(self, image, camera: Camera, with_model: bool):
        gx = np.linspace(GRID_MARGIN_PX, camera.width - 1 - GRID_MARGIN_PX, GRID[0])
        gy = np.linspace(GRID_MARGIN_PX, camera.height - 1 - GRID_MARGIN_PX, GRID[1])
        uv = np.array([(u, v) for v in gy for u in gx])
        gray = as_gray(image)
        meas = Measurement.from_points(
            tuple(f"px{k}" for k in range(len(uv))),
            uv,
            camera,
            association="reference",
            photo={"reference": gray, "now": gray, "H": np.eye(3), "camera": camera},
        )
        return meas, None

    #: no geometry: a fronto-parallel plane at Z_default (as for lines and regions)
    default_model = Lines.default_model

    def measure(self, image, camera: Camera, reference: Reference, previous: Measurement | None, t: float):
        rm = reference.measurement
        gray = as_gray(image)
        ref_gray = rm.extra["photo"]["reference"]
        H0 = np.eye(3) if previous is None else np.asarray(previous.extra["photo"]["H"], float)
        H = _ecc(ref_gray, gray, H0)
        if H is None and previous is not None:
            H = _ecc(ref_gray, gray, np.eye(3))
        if H is None:
            uv = np.full((len(rm), 2), np.nan)
            H = np.eye(3)
        else:
            p = np.column_stack([rm.uv_px, np.ones(len(rm))]) @ H.T
            uv = p[:, :2] / p[:, 2:]
            inside = (
                (uv[:, 0] >= 0) & (uv[:, 0] <= camera.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= camera.height - 1)
            )
            uv[~(inside & rm.valid)] = np.nan
        return Measurement.from_points(
            rm.ids,
            uv,
            camera,
            t=t,
            association="photometric",
            photo={"reference": ref_gray, "now": gray, "roi": _roi_uv(rm, camera), "H": H, "camera": camera},
        )

    def geometry(self, reference: Reference, cTt=None, desired: bool = False) -> Depth:
        return Depth(planes=reference.model.planes_cd)

    def features(self, meas: Measurement, depth: Depth, valid=None, weights=None, camera=None) -> FeatureSet:
        imgs = meas.extra["photo"]
        cam = camera if camera is not None else imgs["camera"]
        roi = imgs.get("roi")
        if roi is None:  # the reference itself: the ROI is its own rows' hull
            roi = _roi_uv(meas, cam)
        assert depth.planes is not None
        plane = depth.planes[int(np.flatnonzero(np.isfinite(depth.planes).all(axis=1))[0])]
        f = luminance_feature(imgs["now"], cam, roi, plane_ABC=plane_inverse_depth(plane), sigma_px=BLUR_PX)
        # |e| in units of the full scale per pixel (the RMS error / 255): the size of the numbers the
        # pipeline's adaptive gain is tuned for (normalized coordinates); L̂⁺e is unchanged by it
        return FeatureSet((f,), weights=(1.0 / (255.0 * np.sqrt(f.dim)),))

    def from_scene(self, meas: Measurement, truth: dict, scene, wTcd) -> SceneTie:
        tie = SceneTie()
        names = {t.name for t in scene.targets if t.kind in self.scene_targets}
        regs = [r for r in truth["regions"] if r["target"] in names]
        if not regs:
            return tie
        r = regs[0]
        poly = np.asarray(r["polygon_px"], np.float32).reshape(-1, 1, 2)
        t = scene.target(r["target"])
        cdTw = inv_T(wTcd)
        plane = np.append(cdTw[:3, :3] @ t.plane_w[:3], t.plane_w[:3] @ wTcd[:3, 3] + t.plane_w[3])
        for i in range(len(meas)):
            if meas.valid[i] and cv2.pointPolygonTest(poly, tuple(map(float, meas.uv_px[i])), True) > TARGET_MARGIN_PX:
                tie.keep.append(i)
                tie.planes_cd.append(plane)
        return replace(tie, found=len(tie.keep))


LUMINANCE = Luminance()
