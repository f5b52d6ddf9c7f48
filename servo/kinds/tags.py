"""Tags: the four corners of each AprilTag / ArUco marker, associated by marker id."""

from __future__ import annotations

from dataclasses import replace

from vservo.vision import Camera, Measurement, measure_tags

from ._base import FeatureKind, KindDefaults, Reference, SceneTie

__all__ = ["TAGS", "Tags"]


class Tags(FeatureKind):
    name = "tags"
    #: scene target kinds this feature kind servos on (teach picks the first kind a scene has)
    scene_targets = ("tag",)
    measurement_kind = "points"
    defaults = KindDefaults(
        # edge-refined corners are ~0.05 px accurate on renders: 0.3 px RMS is reached and held
        stop_px=0.3,
        # 3 points fix the 3 DOF the image can show (a tag gives 4)
        min_features=3,
        # a corner near the border is about to be lost (a cut tag is not detected at all)
        border_px=15.0,
        # the mean of L(s) and L(s*) converges from farther than either (Malis 2004)
        L_from="mean",
        L_choices=("current", "desired", "mean", "mean_pinv"),
        # the corners are known 3D points: PnP for PBVS and 2½D
        schemes=("ibvs", "pbvs", "hybrid"),
        # one tag: 4 corners, the fewest a pose needs
        reference_min=4,
    )

    def reference(self, image, camera: Camera, with_model: bool):
        return measure_tags(image, camera), None

    def measure(self, image, camera: Camera, reference: Reference, previous: Measurement | None, t: float):
        return measure_tags(image, camera, reference.measurement, t=t)

    def from_scene(self, meas: Measurement, truth: dict, scene, wTcd) -> SceneTie:
        tie = SceneTie()
        cand = {p["id"]: p for p in truth["points"]}
        for i, fid in enumerate(meas.ids):
            if meas.valid[i] and fid in cand:
                tie.keep.append(i)
                tie.points_w.append(cand[fid]["P_w"])
        return replace(tie, found=len(tie.keep))


TAGS = Tags()
