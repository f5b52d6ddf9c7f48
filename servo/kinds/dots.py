"""Dots: the centres of dark blobs (a dot target), tracked by nearest-neighbour association."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from vservo.vision import Camera, Measurement, detect_dots, measure_dots, predict_uv, register_points

from ._base import FeatureKind, KindDefaults, Reference, SceneTie

__all__ = ["DOTS", "Dots"]

#: reference dots without a model: blob areas within this factor of the median are the target's
#: (tag cells and disks in the same view are blobs of another size)
DOT_AREA_RATIO = 1.8
#: (re-)acquisition gate of the pattern registration [px]: sub-pixel blobs, a few px of perspective
ACQUIRE_GATE_PX = 6.0
#: a reference dot is tied to the scene's dot within this distance [px] (render vs. detector)
SCENE_TIE_PX = 4.0


class Dots(FeatureKind):
    name = "dots"
    #: scene target kinds this feature kind servos on (teach picks the first kind a scene has)
    scene_targets = ("dots",)
    measurement_kind = "points"
    defaults = KindDefaults(
        # blob centres are ~0.05 px accurate on renders: 0.3 px RMS is reached and held
        stop_px=0.3,
        # 3 points fix the 3 DOF the image can show; fewer: hold still
        min_features=3,
        # a point near the border is about to be lost: the law steers it back in first
        border_px=15.0,
        # the mean of L(s) and L(s*) converges from farther than either (Malis 2004)
        L_from="mean",
        L_choices=("current", "desired", "mean", "mean_pinv"),
        # known 3D points: PnP gives the pose for PBVS and the rotation for 2½D
        schemes=("ibvs", "pbvs", "hybrid"),
        # a pose needs 4 coplanar points
        reference_min=4,
    )

    def reference(self, image, camera: Camera, with_model: bool):
        meas = measure_dots(image, camera)
        if not with_model and len(meas) > 1:
            area = np.asarray(meas.extra["area_px"], float)
            med = np.median(area)
            keep = np.flatnonzero((area > med / DOT_AREA_RATIO) & (area < med * DOT_AREA_RATIO))
            meas = meas.subset(keep)
        return meas, None

    def measure(self, image, camera: Camera, reference: Reference, previous: Measurement | None, t: float):
        rm = reference.measurement
        if previous is not None and previous.n_valid == len(rm):
            return measure_dots(image, camera, rm, predicted_uv_px=predict_uv(rm, previous), t=t)
        # (re-)acquisition: where is the dot pattern? fit a similarity to the detections
        dots = detect_dots(image)
        pred = register_points(rm.uv_px[rm.valid], dots.uv_px, gate_px=ACQUIRE_GATE_PX)
        if pred is None and (previous is None or previous.n_valid == 0):
            # no pattern and nothing tracked: associate nothing rather than guess
            pred = np.full((len(rm), 2), np.nan)
        elif pred is None:
            pred = predict_uv(rm, previous)
        else:
            full = np.full((len(rm), 2), np.nan)
            full[rm.valid] = pred
            pred = full
        return measure_dots(image, camera, rm, predicted_uv_px=pred, t=t)

    def from_scene(self, meas: Measurement, truth: dict, scene, wTcd) -> SceneTie:
        tie = SceneTie()
        cand = [p for p in truth["points"] if p["id"].startswith("dot")]
        for i in range(len(meas)):
            if not meas.valid[i] or not cand:
                continue
            d = [np.linalg.norm(p["uv_px"] - meas.uv_px[i]) for p in cand]
            j = int(np.argmin(d))
            if d[j] <= SCENE_TIE_PX:
                tie.keep.append(i)
                tie.points_w.append(cand[j]["P_w"])
        return replace(tie, found=len(tie.keep))


DOTS = Dots()
