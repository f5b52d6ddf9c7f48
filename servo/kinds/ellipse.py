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
from ._base import Depth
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
    # defaults: those of regions (same segmentation, same centroid accuracy, the desired plane only)
    defaults = Regions.defaults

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
