"""Lines: straight edges (ρ, θ), matched by angle and offset to the reference's lines."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from vservo.vision import Camera, Measurement, detect_lines, measure_lines, register_lines, wrap_angle

from .._features import FeatureSet
from ._base import (
    Depth,
    FeatureKind,
    FeatureModel,
    KindDefaults,
    Reference,
    SceneTie,
    as_prediction,
    fronto_parallel_planes,
)

__all__ = ["LINES", "Lines"]

ACQUIRE_LINE_OFFSET_PX = 4.0  # sigma of the line offset cost around the registered pattern [px]
#: ... and from frame to frame (the previous frame's lines are the prediction)
TRACK_LINE_OFFSET_PX, TRACK_LINE_ANGLE_DEG = 3.0, 2.0
#: a reference line is tied to a scene line when 50 (|dθ| [rad] + |dρ|) is below this
SCENE_TIE_COST = 0.5


class Lines(FeatureKind):
    name = "lines"
    #: scene target kinds this feature kind servos on (teach picks the first kind a scene has)
    scene_targets = ("frame", "tape")
    measurement_kind = "lines"
    has_points = False
    defaults = KindDefaults(
        # edge fits are ~0.1 px accurate: 0.3 px RMS of the (rho, theta) error's pixel equivalent
        # (vision.line_error_px; the rendered lines scene converges to 0.22 px) holds
        stop_px=0.3,
        # two non-parallel lines fix the 2 DOF of a unicycle seen from a level camera
        min_features=2,
        # a line's midpoint near the border: the edge is about to be cut
        border_px=15.0,
        # the line interaction matrix needs the plane through each line; only the desired
        # planes are known (from the scene or the model), so L̂ = L(s*)
        L_from="desired",
        L_choices=("desired",),
        # no 3D points: no pose (PBVS, 2½D need one)
        schemes=("ibvs",),
        reference_min=1,
    )

    def reference(self, image, camera: Camera, with_model: bool):
        return measure_lines(image, camera), None

    def default_model(self, model: FeatureModel, K: int) -> FeatureModel:
        return fronto_parallel_planes(model, K)

    def measure(self, image, camera: Camera, reference: Reference, previous: Measurement | None, t: float):
        rm = reference.measurement
        if previous is None or previous.n_valid < max(2, rm.n_valid // 2):
            # acquisition: where is the reference's line pattern? (scale + shift of the image)
            pred = register_lines(rm, detect_lines(image, camera), 0.5 * (camera.fx + camera.fy))
            if pred is not None:
                m = measure_lines(image, camera, pred, t=t, match_kwargs={"offset_scale_px": ACQUIRE_LINE_OFFSET_PX})
                return replace(m, extra={**m.extra, "oriented": rm.extra.get("oriented", True)})
            return measure_lines(image, camera, rm, t=t, match_kwargs={"offset_scale_px": ACQUIRE_LINE_OFFSET_PX})
        # tracking: the previous frame's lines are the prediction, the ids stay the reference's
        m = measure_lines(
            image,
            camera,
            as_prediction(rm, previous),
            t=t,
            match_kwargs={"offset_scale_px": TRACK_LINE_OFFSET_PX, "angle_scale_deg": TRACK_LINE_ANGLE_DEG},
        )
        return replace(m, extra={**m.extra, "oriented": rm.extra.get("oriented", True)})

    def geometry(self, reference: Reference, cTt=None, desired: bool = False) -> Depth:
        return Depth(planes=reference.model.planes_cd)

    def features(self, meas: Measurement, depth: Depth, valid=None, weights=None, camera=None) -> FeatureSet:
        v = meas.valid if valid is None else valid
        return FeatureSet.from_lines(
            np.nan_to_num(meas.values),
            depth.planes,
            valid=tuple(map(bool, v)),
            weights=None if weights is None else tuple(map(float, weights)),
        )

    def from_scene(self, meas: Measurement, truth: dict, scene, wTcd) -> SceneTie:
        tie = SceneTie()
        for i in range(len(meas)):
            if not meas.valid[i]:
                continue
            rho, th = meas.values[i]
            best, bd = None, 1e9
            for ln in truth["lines"]:
                dth = abs(wrap_angle(th - ln["theta"]))
                r = ln["rho"]
                if dth > math.pi / 2:  # the same line, the other orientation
                    dth, r = math.pi - dth, -r
                d = dth * 50 + abs(rho - r) * 50
                if d < bd:
                    best, bd = ln, d
            if best is not None and bd < SCENE_TIE_COST:
                tie.keep.append(i)
                tie.planes_cd.append(best["plane_c"])
        return replace(tie, found=len(tie.keep))


LINES = Lines()
