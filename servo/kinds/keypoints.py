"""Keypoints: ORB features of a textured reference (a poster), matched by descriptor."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from vservo.vision import Camera, KeypointMatcher, Measurement, inv_T, keypoint_reference, measure_keypoints

from ._base import FeatureKind, KindDefaults, Reference, SceneTie

__all__ = ["KEYPOINTS", "Keypoints"]


class Keypoints(FeatureKind):
    name = "keypoints"
    #: scene target kinds this feature kind servos on (teach picks the first kind a scene has)
    scene_targets = ("poster",)
    measurement_kind = "points"
    defaults = KindDefaults(
        # ORB keypoints are ~0.8 px noisy (FAST corners at pyramid levels): a tighter stop is not
        # reached reliably
        stop_px=0.8,
        # the homography-checked match needs 8 inliers to be trusted
        min_features=8,
        # matches near the border are as good as any (and there are many): no down-weighting
        border_px=0.0,
        # the mean of L(s) and L(s*) converges from farther than either (Malis 2004)
        L_from="mean",
        L_choices=("current", "desired", "mean", "mean_pinv"),
        # keypoints on the poster are known 3D points: PnP for PBVS and 2½D
        schemes=("ibvs", "pbvs", "hybrid"),
        # fewer than 20 reference keypoints on the target: too little texture to servo on
        reference_min=20,
        # only a fraction of the reference keypoints is ever matched: 30 inliers is a full view
        ok_count=30,
    )

    def reference(self, image, camera: Camera, with_model: bool):
        matcher = KeypointMatcher(image)  # vision.KEYPOINT_BUDGET: one budget for every command
        return keypoint_reference(camera, matcher), matcher

    def measure(self, image, camera: Camera, reference: Reference, previous: Measurement | None, t: float):
        assert reference.matcher is not None  # made with the reference
        return measure_keypoints(image, camera, reference.matcher, t=t)

    def from_scene(self, meas: Measurement, truth: dict, scene, wTcd) -> SceneTie:
        # every reference keypoint keeps its row (the matcher reports them all); those off the
        # poster get no 3D point (NaN) and are used with the default depth
        from vservo.scenes import Poster

        tie = SceneTie()
        posters = [t for t in scene.targets if isinstance(t, Poster)] or list(scene.targets)
        for i in range(len(meas)):
            ray = np.array([*meas.values[i], 1.0])
            P = None
            for t in posters:
                P = _ray_plane(wTcd, ray, t)
                if P is not None:
                    break
            tie.keep.append(i)
            tie.points_w.append(P if P is not None else np.full(3, np.nan))
        return replace(tie, found=int(np.isfinite(np.array(tie.points_w)).all(axis=1).sum()) if tie.points_w else 0)


def _ray_plane(wTcd, ray_c, target):
    """World point where the camera ray hits ``target``'s rectangle (None if it misses)."""
    from vservo.scenes import Poster

    n = target.wTt[:3, 2]
    o = wTcd[:3, 3]
    d = wTcd[:3, :3] @ ray_c
    den = n @ d
    if abs(den) < 1e-9:
        return None
    s = n @ (target.wTt[:3, 3] - o) / den
    if s <= 0:
        return None
    P = o + s * d
    P_t = inv_T(target.wTt)[:3, :3] @ P + inv_T(target.wTt)[:3, 3]
    if isinstance(target, Poster) and (abs(P_t[0]) > target.width / 2 - 1e-3 or abs(P_t[1]) > target.height / 2 - 1e-3):
        return None
    return P


KEYPOINTS = Keypoints()
