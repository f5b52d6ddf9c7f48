"""Segments: the sides of a frame as (x_c, y_c, l, α), between corners found as line intersections.

The rows of the measurement are the frame's corners (points): each is the intersection of two
detected straight edges whose supports end there (``vision.line_intersections``, ~0.1 px on
renders). The edges are tracked with the :mod:`.lines` kind's matcher (registration at
acquisition, the previous frame's lines while tracking), so a corner is as stable as its two
lines. Two corners that share an edge make a segment (:class:`SegmentFeature`), with the depths
of its end points from PnP on the corners (known 3D points: the frame's corners in the scene).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from vservo.vision import Camera, Measurement, line_intersections, measure_lines

from .._features import FeatureSet
from .._features_more import SegmentFeature
from ._base import FeatureKind, FeatureModel, KindDefaults, Reference, SceneTie
from .lines import LINES

__all__ = ["SEGMENTS", "Segments", "frame_corners"]

#: two edges make a corner when they cross at more than this angle ...
MIN_CORNER_ANGLE_DEG = 30.0
#: ... and their intersection is within this of an end of both detected supports [px]
CORNER_GATE_PX = 4.0
#: a reference corner is tied to the end point of a scene line within this distance [px]
SCENE_TIE_PX = 2.0
#: placeholder of a lost segment's row (never used: the row is invalid)
_UNIT_SEGMENT = (0.0, 0.0, 1.0, 1.0, 0.0, 1.0)


def frame_corners(lines: Measurement, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Corners of a line measurement: ``(uv_px (P, 2), line_index (P, 2))``.

    A corner is the intersection of two lines crossing at more than ``MIN_CORNER_ANGLE_DEG``
    whose detected supports (``extra["endpoints_px"]``) both end within ``CORNER_GATE_PX`` of it.
    """
    ends = np.asarray(lines.extra["endpoints_px"], float)
    uv, idx = [], []
    ok = np.flatnonzero(lines.valid)
    smin = math.sin(math.radians(MIN_CORNER_ANGLE_DEG))
    for a in range(len(ok)):
        for b in range(a + 1, len(ok)):
            i, j = ok[a], ok[b]
            if abs(math.sin(lines.values[i, 1] - lines.values[j, 1])) < smin:
                continue
            xy = line_intersections(lines.values[[i, j], 0], lines.values[[i, j], 1], [(0, 1)])
            p = camera.normalized_to_pixel(xy)[0]
            if (
                np.min(np.linalg.norm(ends[i] - p, axis=1)) < CORNER_GATE_PX
                and np.min(np.linalg.norm(ends[j] - p, axis=1)) < CORNER_GATE_PX
            ):
                uv.append(p)
                idx.append((i, j))
    return np.array(uv, float).reshape(-1, 2), np.array(idx, int).reshape(-1, 2)


class Segments(FeatureKind):
    name = "segments"
    #: scene target kinds this feature kind servos on (teach picks the first kind a scene has)
    scene_targets = ("frame",)
    measurement_kind = "points"
    has_points = True
    defaults = KindDefaults(
        # corners from two fitted edges are ~0.1 px accurate on renders (tests/vision): 0.3 px RMS holds
        stop_px=0.3,
        # PnP on the corners gives the depths: 4 corners (two segments at least)
        min_features=4,
        # a corner near the border: its edges are about to be cut
        border_px=15.0,
        # depths known every frame (PnP): the mean of L(s) and L(s*) (as for dots)
        L_from="mean",
        L_choices=("current", "desired", "mean", "mean_pinv"),
        schemes=("ibvs",),
        reference_min=4,
    )

    def reference(self, image, camera: Camera, with_model: bool):
        lines = measure_lines(image, camera)
        uv, idx = frame_corners(lines, camera)
        meas = Measurement.from_points(
            tuple(f"corner{k}" for k in range(len(uv))),
            uv,
            camera,
            association="reference",
            line_index=idx,
            lines_ref={"lines": lines},
        )
        return meas, None

    def measure(self, image, camera: Camera, reference: Reference, previous: Measurement | None, t: float):
        rm = reference.measurement
        idx = np.asarray(rm.extra["line_index"], int).reshape(-1, 2)
        used = np.unique(idx)
        pos = {int(u): k for k, u in enumerate(used)}
        line_ref = Reference(rm.extra["lines_ref"]["lines"].subset(used), FeatureModel(), camera, None, LINES.name)
        prev_lines = None if previous is None else previous.extra.get("lines_now")
        lm = LINES.measure(image, camera, line_ref, prev_lines, t)
        uv = np.full((len(rm), 2), np.nan)
        for k, (i, j) in enumerate(idx):
            a, b = pos[int(i)], pos[int(j)]
            if rm.valid[k] and lm.valid[a] and lm.valid[b]:
                xy = line_intersections(lm.values[[a, b], 0], lm.values[[a, b], 1], [(0, 1)])
                uv[k] = camera.normalized_to_pixel(xy)[0]
        return Measurement.from_points(
            rm.ids,
            uv,
            camera,
            t=t,
            association="lines",
            line_index=idx,
            lines_ref=rm.extra["lines_ref"],
            lines_now=lm,
        )

    @staticmethod
    def pairs(meas: Measurement) -> list[tuple[int, int]]:
        """Rows (a, b), a < b, of corners that share an edge: the segments."""
        idx = np.asarray(meas.extra["line_index"], int).reshape(-1, 2)
        return [(a, b) for a in range(len(idx)) for b in range(a + 1, len(idx)) if set(idx[a]) & set(idx[b])]

    def features(self, meas: Measurement, depth, valid=None, weights=None, camera=None) -> FeatureSet:
        v = meas.valid if valid is None else np.asarray(valid, bool)
        w = np.ones(len(meas)) if weights is None else np.asarray(weights, float)
        Z = np.asarray(depth.Z, float)
        xy = np.nan_to_num(meas.values)
        feats, ok, wts = [], [], []
        for a, b in self.pairs(meas):
            good = bool(v[a] and v[b] and Z[a] > 0 and Z[b] > 0 and np.hypot(*(xy[b] - xy[a])) > 1e-9)
            feats.append(
                SegmentFeature(xy[a, 0], xy[a, 1], Z[a], xy[b, 0], xy[b, 1], Z[b])
                if good
                else SegmentFeature(*_UNIT_SEGMENT)
            )
            ok.append(good)
            wts.append(float(min(w[a], w[b])))
        return FeatureSet(tuple(feats), tuple(ok), tuple(wts))

    def from_scene(self, meas: Measurement, truth: dict, scene, wTcd) -> SceneTie:
        tie = SceneTie()
        frames = {t.name for t in scene.targets if t.kind in self.scene_targets}
        ends_w = [P for ln in truth["lines"] if ln["target"] in frames for P in (ln["P0_w"], ln["P1_w"])]
        if not ends_w:
            return tie
        P = np.unique(np.round(np.array(ends_w, float), 9), axis=0)
        uv, Z = scene.camera.project_world(wTcd, P)
        taken: set[int] = set()
        for i in range(len(meas)):
            if not meas.valid[i]:
                continue
            d = np.linalg.norm(uv - meas.uv_px[i], axis=1)
            d[~(Z > 0)] = np.inf
            j = int(np.argmin(d))
            if d[j] < SCENE_TIE_PX and j not in taken:
                taken.add(j)
                tie.keep.append(i)
                tie.points_w.append(P[j])
        return replace(tie, found=len(tie.keep))


SEGMENTS = Segments()
