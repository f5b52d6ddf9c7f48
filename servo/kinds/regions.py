"""Regions: uniformly coloured blobs described by their image moments (xn, yn, an)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from vservo.vision import Camera, Measurement, inv_T, measure_regions, predict_uv

from .._features import FeatureSet, MomentFeature, _region_moment_interaction, plane_inverse_depth
from ._base import Depth, FeatureKind, FeatureModel, KindDefaults, Reference, SceneTie, fronto_parallel_planes

__all__ = ["REGIONS", "Regions"]

#: association gate while tracking [px] (a region moves less than this between frames) ...
TRACK_REGION_GATE_PX = 80.0
#: ... and while (re-)acquiring (anywhere near where the reference had it)
ACQUIRE_REGION_GATE_PX = 250.0
#: a reference region is tied to a scene region within this centroid distance [px] and area ratio
SCENE_TIE_PX, SCENE_TIE_AREA = 3.0, 0.05
#: the normalized moments servoed on (Tahri & Chaumette 2005): centroid and area; the
#: orientation alpha is undefined for the symmetric blobs of the scenes
COMPONENTS = ("xn", "yn", "an")


class Regions(FeatureKind):
    name = "regions"
    #: scene target kinds this feature kind servos on (teach picks the first kind a scene has)
    scene_targets = ("region",)
    measurement_kind = "regions"
    has_points = False
    defaults = KindDefaults(
        # moment centroids of large blobs are ~0.05 px accurate: 0.3 px RMS holds
        stop_px=0.3,
        # one region gives (xn, yn, an): enough for the 2 DOF of a unicycle
        min_features=1,
        # a region touching the border has wrong moments: steer it back in first
        border_px=15.0,
        # the moment interaction matrix needs the plane of each region; only the desired
        # planes are known, so L̂ = L(s*)
        L_from="desired",
        L_choices=("desired",),
        # no 3D points: no pose (PBVS, 2½D need one)
        schemes=("ibvs",),
        reference_min=1,
    )

    def reference(self, image, camera: Camera, with_model: bool):
        return measure_regions(image, camera), None

    def default_model(self, model: FeatureModel, K: int) -> FeatureModel:
        return fronto_parallel_planes(model, K)

    def measure(self, image, camera: Camera, reference: Reference, previous: Measurement | None, t: float):
        rm = reference.measurement
        tracking = previous is not None and previous.n_valid == rm.n_valid
        gate = TRACK_REGION_GATE_PX if tracking else ACQUIRE_REGION_GATE_PX
        return measure_regions(image, camera, rm, predicted_uv_px=predict_uv(rm, previous), max_dist_px=gate, t=t)

    def geometry(self, reference: Reference, cTt=None, desired: bool = False) -> Depth:
        ref = reference.measurement
        planes = reference.model.planes_cd
        assert planes is not None  # default_model gives every region a plane
        Zs = np.array([1.0 / max(plane_inverse_depth(p)[2], 1e-6) for p in planes])
        a_star = np.where(ref.valid, ref.values[:, 0], 1.0)
        return Depth(planes=planes, a_star=a_star, Z_star=Zs)

    def features(self, meas: Measurement, depth: Depth, valid=None, weights=None, camera=None) -> FeatureSet:
        v = meas.valid if valid is None else valid
        assert depth.planes is not None and depth.a_star is not None and depth.Z_star is not None
        feats = []
        regions = meas.extra.get("regions")
        for k in range(len(meas)):
            reg = regions[k] if regions is not None else None
            A, B, C = plane_inverse_depth(depth.planes[k])
            if reg is None or not v[k]:
                m = np.zeros((4, 4))
                m[0, 0] = 1.0
            else:
                m = np.asarray(reg.m, float)
            feats.append(
                MomentFeature(
                    m,
                    _region_moment_interaction(m, A, B, C),
                    COMPONENTS,
                    float(depth.a_star[k]),
                    float(depth.Z_star[k]),
                )
            )
        return FeatureSet(tuple(feats), tuple(bool(x) for x in v))

    def from_scene(self, meas: Measurement, truth: dict, scene, wTcd) -> SceneTie:
        tie = SceneTie()
        region_targets = {t.name for t in scene.targets if t.kind == "region"}
        regs = [r for r in truth["regions"] if r["target"] in region_targets]
        cdTw = inv_T(wTcd)
        for i in range(len(meas)):
            if not meas.valid[i] or not regs:
                continue
            d = [(np.linalg.norm(r["centroid_px"] - meas.uv_px[i]), r) for r in regs]
            dist, r = min(d, key=lambda x: x[0])
            if dist < SCENE_TIE_PX and abs(r["area_px"] - meas.extra["area_px"][i]) < SCENE_TIE_AREA * r["area_px"]:
                t = scene.target(r["target"])
                tie.keep.append(i)
                n_c = cdTw[:3, :3] @ t.plane_w[:3]
                tie.planes_cd.append(np.append(n_c, t.plane_w[:3] @ wTcd[:3, 3] + t.plane_w[3]))
        return replace(tie, found=len(tie.keep))


REGIONS = Regions()
