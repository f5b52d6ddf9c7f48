r"""The feature-kind protocol, the reference it builds, and what the kinds share.

A feature kind (dots, tags, lines, regions, keypoints, ...) is one object with

- ``name`` and ``defaults`` (:class:`KindDefaults`: stop threshold, minimum features, border
  weighting, L̂ choice, supported schemes — each written next to the kind with a line saying why);
- :meth:`FeatureKind.reference`: measure the reference image (the desired features);
- :meth:`FeatureKind.measure`: measure a frame, given the previous frame's measurement;
- :meth:`FeatureKind.geometry` + :meth:`FeatureKind.features`: THE Measurement → FeatureSet
  builder (the simulator and the pipeline both call it);
- :meth:`FeatureKind.from_scene`: tie the reference features to a rendered scene's ground truth
  (3D points or planes), for teach.

The registry (``vservo.servo.kinds``) is the only place that maps a name to a kind.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from vservo.vision import Camera, KeypointMatcher, Measurement, pose_from_points

from .._features import FeatureSet, plane_inverse_depth

__all__ = [
    "Depth",
    "FeatureKind",
    "FeatureModel",
    "KindDefaults",
    "Reference",
    "SceneTie",
    "border_weights",
    "point_depths",
    "pnp_pose",
]


@dataclass(frozen=True)
class KindDefaults:
    """A kind's defaults and capabilities (the values a :class:`ServoConfig` takes when not given).

    Attributes
    ----------
    stop_px : float
        RMS feature error [px] below which the run has converged (``feature_threshold``).
    min_features : int
        Fewest matched features to servo on (fewer: ``lost``, hold still).
    border_px : float
        Width of the border band where features are down-weighted [px] (0: none).
    L_from : str
        Default L̂ choice (one of ``vservo.servo.L_CHOICES``).
    L_choices : tuple of str
        L̂ choices the kind supports; any other is refused when the config is loaded.
    schemes : tuple of str
        Schemes the kind supports (``ibvs``, ``pbvs``, ``hybrid``).
    reference_min : int
        Fewest features a reference image must show.
    ok_count : int or None
        Matched features that count as a full view (``ok``) even when fewer than the reference's
        (keypoints: only a fraction is ever matched); None: all of the reference's.
    """

    stop_px: float
    min_features: int
    border_px: float
    L_from: str
    L_choices: tuple[str, ...]
    schemes: tuple[str, ...]
    reference_min: int = 1
    ok_count: int | None = None


@dataclass(frozen=True, eq=False)
class FeatureModel:
    """Known geometry of the reference features (optional; written to ``config.toml``).

    ``points_t`` (K, 3): 3D position of each point feature in a common planar target frame
    (z_t = 0), NaN rows where unknown — enables PnP (pose, depths) each frame. ``planes_cd``
    (K, 4): plane (A, B, C, D), ``A X + B Y + C Z + D = 0``, through each line or region in the
    desired camera frame. ``Z_star`` (K,): depth of each point at the desired pose [m].
    ``cdTt``: target pose in the desired camera frame.
    """

    ids: tuple = ()
    points_t: np.ndarray | None = None
    planes_cd: np.ndarray | None = None
    Z_star: np.ndarray | None = None
    cdTt: np.ndarray | None = None
    Z_default: float = 1.0

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"ids": list(self.ids), "Z_default": self.Z_default}
        for k in ("points_t", "planes_cd", "Z_star", "cdTt"):
            v = getattr(self, k)
            if v is not None:
                d[k] = np.nan_to_num(np.asarray(v, float), nan=1e300).tolist()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> FeatureModel:
        def arr(k):
            if k not in d:
                return None
            a = np.asarray(d[k], float)
            a[a > 1e299] = np.nan
            return a

        return cls(
            ids=tuple(d.get("ids", ())),
            points_t=arr("points_t"),
            planes_cd=arr("planes_cd"),
            Z_star=arr("Z_star"),
            cdTt=arr("cdTt"),
            Z_default=float(d.get("Z_default", 1.0)),
        )


@dataclass(frozen=True, eq=False)
class Reference:
    """The desired features: the reference image's measurement, the model behind it, its kind."""

    measurement: Measurement
    model: FeatureModel
    camera: Camera
    matcher: KeypointMatcher | None = None
    kind: str = ""

    @property
    def ids(self) -> tuple:
        return self.measurement.ids


@dataclass(frozen=True, eq=False)
class Depth:
    """The geometry a FeatureSet needs besides the image measurement.

    ``Z`` (K,) point depths [m]; ``planes`` (K, 4) plane per line/region (camera frame);
    ``a_star``, ``Z_star`` (K,) the desired area and depth of each region (normalized moments).
    """

    Z: np.ndarray | None = None
    planes: np.ndarray | None = None
    a_star: np.ndarray | None = None
    Z_star: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class SceneTie:
    """What a kind found of a reference measurement in a scene's ground truth (teach).

    ``keep``: rows of the measurement that are on the scene's targets; ``points_w`` (len(keep), 3)
    their world points (NaN rows: no 3D point), or ``planes_cd`` (len(keep), 4) their planes in
    the desired camera frame; ``found``: how many count towards the reference's minimum.
    """

    keep: list = field(default_factory=list)
    points_w: list = field(default_factory=list)
    planes_cd: list = field(default_factory=list)
    found: int = 0


class FeatureKind:
    """Base of the feature kinds (the protocol; subclasses override what they do differently)."""

    name: str = ""
    #: scene target kinds this feature kind servos on (``vservo.scenes`` target ``kind``)
    scene_targets: tuple[str, ...] = ()
    #: the Measurement kind the detector produces ("points", "lines", "regions")
    measurement_kind: str = "points"
    defaults: KindDefaults
    #: the kind's features have 3D points (PnP gives the pose and the depths every frame)
    has_points: bool = True

    # ------------------------------------------------------------------ reference
    def reference(self, image, camera: Camera, with_model: bool) -> tuple[Measurement, KeypointMatcher | None]:
        """Measure the reference image: ``(measurement, matcher or None)``.

        ``with_model``: a feature model will be attached (from a config or a scene), so no
        heuristic filtering of the detections is needed.
        """
        raise NotImplementedError

    def from_scene(self, meas: Measurement, truth: dict, scene, wTcd: np.ndarray) -> SceneTie:
        """Tie the reference's features to the scene's ground truth at the desired pose ``wTcd``."""
        raise NotImplementedError

    def default_model(self, model: FeatureModel, K: int) -> FeatureModel:
        """Fill what the kind needs and the model lacks (lines, regions: a fronto-parallel plane)."""
        return model

    # ------------------------------------------------------------------ per frame
    def measure(
        self, image, camera: Camera, reference: Reference, previous: Measurement | None, t: float
    ) -> Measurement:
        """Measure one frame, aligned to the reference (rows in its order, ``valid`` flags)."""
        raise NotImplementedError

    def pose(self, reference: Reference, meas: Measurement, camera: Camera, previous_cTt=None):
        """``cTt`` of the target from this frame's features (None without 3D points)."""
        return pnp_pose(reference.model, meas, camera, previous_cTt) if self.has_points else None

    def geometry(self, reference: Reference, cTt=None, desired: bool = False) -> Depth:
        """The depths/planes for :meth:`features`: at the current pose ``cTt`` or the desired one."""
        model = reference.model
        K = len(reference.measurement)
        return Depth(Z=point_depths(model, None if desired else cTt, K))

    def features(self, meas: Measurement, depth: Depth, valid=None, weights=None, camera=None) -> FeatureSet:
        """THE Measurement → FeatureSet builder (points: ``FeatureSet.from_points``)."""
        v = meas.valid if valid is None else valid
        w = np.ones(len(meas)) if weights is None else weights
        if isinstance(w, np.ndarray) and w.ndim == 1:  # one scalar per point: Python floats, at once
            wl = np.asarray(w, dtype=float).tolist()
        else:
            wl = [wk if np.ndim(wk) else float(wk) for wk in w]
        return FeatureSet.from_points(
            np.nan_to_num(meas.values), depth.Z, valid=tuple(np.asarray(v, dtype=bool).tolist()), weights=wl
        )

    def ok_fraction(self, n_valid: int, n_reference: int) -> float:
        """Fraction of the reference seen (1: ``ok``, below: ``partial`` and slowed down by it)."""
        if self.defaults.ok_count is not None and n_valid >= self.defaults.ok_count:
            return 1.0
        return float(n_valid) / max(n_reference, 1)


# ---------------------------------------------------------------------------- shared helpers
def border_weights(uv: np.ndarray, camera: Camera, border_px: float) -> np.ndarray:
    """Weights (K,) falling linearly from 1 to 0 over the last ``border_px`` to the border (NaN: 0)."""
    if border_px <= 0:
        return np.ones(len(uv))
    d = np.minimum.reduce(
        [uv[:, 0] + 0.5, camera.width - 0.5 - uv[:, 0], uv[:, 1] + 0.5, camera.height - 0.5 - uv[:, 1]]
    )
    return np.clip(np.nan_to_num(d, nan=0.0) / border_px, 0.0, 1.0)


def pnp_pose(model: FeatureModel, meas: Measurement, camera: Camera, previous_cTt=None):
    """cTt from the valid points with known 3D geometry (None if fewer than 4); the planar
    ambiguity is resolved by :func:`vservo.vision.pose_from_points` against the previous pose."""
    if model.points_t is None:
        return None
    ok = meas.valid & np.isfinite(model.points_t).all(axis=1)
    if ok.sum() < 4:
        return None
    sol = pose_from_points(model.points_t[ok], meas.uv_px[ok], camera, previous_cTt)
    return None if sol is None else sol.cTt


def point_depths(model: FeatureModel, cTt, K: int) -> np.ndarray:
    """Depth of each point (K,) [m]: from the pose when known, else Z*, else ``Z_default``."""
    if cTt is not None and model.points_t is not None:
        P = np.nan_to_num(model.points_t) @ cTt[:3, :3].T + cTt[:3, 3]
        Z = P[:, 2]
        if model.Z_star is not None:
            Z = np.where(np.isfinite(model.points_t).all(axis=1), Z, model.Z_star)
        return np.where(Z > 1e-3, Z, model.Z_default)
    if model.Z_star is not None:
        return np.where(np.isfinite(model.Z_star), model.Z_star, model.Z_default)
    return np.full(K, model.Z_default)


def plane_depths(meas: Measurement, planes) -> np.ndarray:
    """Depth (K,) [m] of each measured point on its plane (NaN where behind or invalid)."""
    out = np.empty(len(meas))
    for k in range(len(meas)):
        A, B, C = plane_inverse_depth(planes[k])
        x, y = meas.values[k] if meas.valid[k] else (0.0, 0.0)
        inv = A * x + B * y + C
        out[k] = 1.0 / inv if inv > 0 else np.nan
    return out


def as_prediction(ref: Measurement, previous: Measurement) -> Measurement:
    """The reference's rows with the previous frame's values where they were seen."""
    vals = np.where(previous.valid[:, None], previous.values, ref.values)
    uv = np.where(previous.valid[:, None], previous.uv_px, ref.uv_px)
    return Measurement(
        kind=ref.kind,
        ids=ref.ids,
        values=vals,
        uv_px=uv,
        valid=ref.valid,
        match=np.arange(len(ref)),
        t=ref.t,
        association=ref.association,
        extra=dict(ref.extra),
    )


def fronto_parallel_planes(model: FeatureModel, K: int) -> FeatureModel:
    """``model`` with a fronto-parallel plane at ``Z_default`` for each of the K features where it
    has no planes (the planar kinds' default when nothing is known of the geometry)."""
    if model.planes_cd is None:
        return replace(model, planes_cd=np.tile([0.0, 0.0, 1.0, -model.Z_default], (K, 1)))
    return model
