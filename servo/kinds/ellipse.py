"""Ellipse: the image of a disk as (x_g, y_g, n20, n11, n02), from the segmented region's moments.

The same regions as :mod:`.regions` (segmentation, association, scene tie); the features are
the ellipse's centroid and normalized centred moments (:class:`EllipseFeature`) instead of the
normalized area set: five rows where the area set has three, so the shape (the disk seen
obliquely) also steers the robot.
"""

from __future__ import annotations

import numpy as np

from vservo.vision import Measurement

from .._features import FeatureSet, plane_inverse_depth
from .._features_more import EllipseFeature
from ._base import Depth, KindDefaults
from .regions import Regions

__all__ = ["ELLIPSE", "Ellipse"]

#: a placeholder for lost rows (never used: the row is invalid)
_UNIT_ELLIPSE = (0.0, 0.0, 1.0, 0.0, 1.0)


class Ellipse(Regions):
    name = "ellipse"
    #: scene target kinds this feature kind servos on (the disk is a "region" target)
    scene_targets = ("region",)
    measurement_kind = "regions"
    has_points = False
    defaults = KindDefaults(
        # the centroid of a disk's ellipse is ~0.02 px accurate on renders (tests/vision): 0.3 px
        # RMS (the centroid, as for regions) is reached and held
        stop_px=0.3,
        # one ellipse gives five features: enough for the 2 DOF of a unicycle
        min_features=1,
        # an ellipse cut by the border has wrong moments: steer it back in first
        border_px=15.0,
        # the ellipse's interaction matrix needs the disk's plane, known at the desired pose
        # only (from the scene or the model): L̂ = L(s*)
        L_from="desired",
        L_choices=("desired",),
        # no 3D points: no pose (PBVS, 2½D need one)
        schemes=("ibvs",),
        reference_min=1,
    )

    def features(self, meas: Measurement, depth: Depth, valid=None, weights=None, camera=None) -> FeatureSet:
        v = meas.valid if valid is None else valid
        assert depth.planes is not None
        regions = meas.extra.get("regions")
        feats = []
        for k in range(len(meas)):
            A, B, C = plane_inverse_depth(depth.planes[k])
            reg = regions[k] if regions is not None else None
            if reg is None or not v[k]:
                feats.append(EllipseFeature(*_UNIT_ELLIPSE, A, B, C))
            else:
                feats.append(EllipseFeature.from_moments(np.asarray(reg.m, float), (A, B, C)))
        return FeatureSet(tuple(feats), tuple(bool(x) for x in v))


ELLIPSE = Ellipse()
