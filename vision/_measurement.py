r"""One measurement per frame, aligned to the reference's feature list.

A :class:`Measurement` holds K features in the order of the reference (ids), each with its
value, pixel position and a validity flag. A feature that is not found in a frame keeps its
row, with ``valid = False`` and NaN values: features are never dropped or reordered, so
``s - s*`` can be formed row by row on ``valid``.

Values per kind (normalized coordinates):

- ``"points"``: (x, y), ``uv_px`` the point;
- ``"lines"``: (ρ, θ) with θ wrapped near the reference's θ, ``uv_px`` the foot of the
  perpendicular from the principal point (a point of the line itself: the detected segments,
  ``extra["endpoints_px"]``, are for display only);
- ``"regions"``: (a, x_g, y_g, α), ``uv_px`` the centroid.

Correspondence (``association``): ``"id"`` (tags), ``"nearest"`` (dots, regions: optimal
assignment to predicted positions with a gate), ``"assignment"`` (lines: angle/offset cost),
``"descriptor"`` (keypoints), ``"reference"`` (the reference itself), ``"given"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
from scipy.optimize import linear_sum_assignment

from ._dots import detect_dots
from ._keypoints import KeypointMatcher
from ._lines import detect_lines, line_error_px, line_px_scales, match_lines
from ._regions import match_regions, segment_regions
from ._tags import detect_tags

__all__ = [
    "Measurement",
    "measure_dots",
    "measure_tags",
    "measure_lines",
    "measure_regions",
    "measure_keypoints",
    "predict_uv",
    "associate_nearest",
    "KINDS",
]

KINDS = {"points": 2, "lines": 2, "regions": 4}


def _ro(a, dtype=float):
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False, kw_only=True)
class Measurement:
    """Features of one frame, aligned to a reference list (frozen; arrays are read-only).

    Attributes
    ----------
    kind : {"points", "lines", "regions"}
    ids : tuple of str, (K,)
        Feature ids, in the reference's order.
    values : ndarray (K, d)
        Feature values (see module doc); NaN rows where invalid. d = 2, 2, 4.
    uv_px : ndarray (K, 2)
        Pixel positions [px]; NaN where invalid.
    valid : ndarray (K,) bool
        Found in this frame.
    match : ndarray (K,) int
        Index into this frame's detections, -1 where lost.
    t : float
        Time stamp [s].
    association : str
        How rows were matched to the reference.
    extra : mapping
        Kind-specific details (tag corners, line endpoints, region moments, keypoint model).
    """

    kind: str
    ids: tuple
    values: np.ndarray
    uv_px: np.ndarray
    valid: np.ndarray
    match: np.ndarray
    t: float = 0.0
    association: str = "given"
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind: expected one of {sorted(KINDS)}, got {self.kind!r}")
        ids = tuple(str(i) for i in self.ids)
        K, d = len(ids), KINDS[self.kind]
        vals = np.asarray(self.values, float).reshape(K, d) if K else np.zeros((0, d))
        uv = np.asarray(self.uv_px, float).reshape(K, 2) if K else np.zeros((0, 2))
        valid = np.asarray(self.valid, bool).reshape(K)
        match = np.asarray(self.match, int).reshape(K)
        if len(set(ids)) != K:
            raise ValueError("ids: expected unique feature ids")
        vals = np.where(valid[:, None], vals, np.nan)
        uv = np.where(valid[:, None], uv, np.nan)
        if not np.isfinite(vals[valid]).all():
            raise ValueError("values: valid rows must be finite")
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "values", _ro(vals))
        object.__setattr__(self, "uv_px", _ro(uv))
        object.__setattr__(self, "valid", _ro(valid, bool))
        object.__setattr__(self, "match", _ro(match, int))
        object.__setattr__(self, "t", float(self.t))
        object.__setattr__(self, "extra", MappingProxyType(dict(self.extra)))

    # ------------------------------------------------------------------ views
    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, keep) -> Measurement:
        """The rows ``keep`` (indices, in that order) as a new measurement.

        Per-row extras (arrays or tuples of length K) are sliced too; ``match`` is renumbered
        ``0..len(keep)-1`` (the subset is its own detection list).
        """
        keep = np.asarray(keep, int).reshape(-1)
        K = len(self)
        extra = {}
        for k, v in self.extra.items():
            if isinstance(v, np.ndarray) and v.shape[:1] == (K,):
                extra[k] = v[keep]
            elif isinstance(v, tuple) and len(v) == K:
                extra[k] = tuple(v[i] for i in keep)
            else:
                extra[k] = v
        return Measurement(
            kind=self.kind,
            ids=tuple(self.ids[i] for i in keep),
            values=self.values[keep],
            uv_px=self.uv_px[keep],
            valid=self.valid[keep],
            match=np.arange(len(keep)),
            t=self.t,
            association=self.association,
            extra=extra,
        )

    @property
    def n_valid(self) -> int:
        return int(self.valid.sum())

    @property
    def dim(self) -> int:
        """Values per feature."""
        return KINDS[self.kind]

    def index(self, feature_id: str) -> int:
        """Row of a feature id."""
        try:
            return self.ids.index(feature_id)
        except ValueError:
            raise KeyError(f"feature id {feature_id!r} not in this measurement") from None

    def both_valid(self, other: Measurement) -> np.ndarray:
        """Rows valid in both ``self`` and ``other`` (same ids required), (K,) bool."""
        if other.ids != self.ids:
            raise ValueError("other: expected a measurement with the same ids (aligned to the same reference)")
        return self.valid & other.valid

    def error_px(self, reference: Measurement) -> float:
        """RMS pixel error to ``reference`` over rows valid in both (NaN if none).

        Points and regions: the distance of ``uv_px``. Lines: the pixel equivalent of
        (Δρ, Δθ) (:func:`line_error_px`, scales in ``extra["px_per_rho"]`` and
        ``extra["px_per_rad"]`` of either measurement), never the detected segments.
        """
        ok = self.both_valid(reference)
        if not ok.any():
            return float("nan")
        if self.kind == "lines":
            return _lines_error_px(self, reference, ok)
        d = self.uv_px[ok] - reference.uv_px[ok]
        return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))

    def to_dict(self) -> dict:
        """Plain-JSON view: ``{"kind", "t", "association", "features": [{"id", "valid", "uv_px", "values"}]}``."""
        feats = []
        for k, fid in enumerate(self.ids):
            feats.append(
                {
                    "id": fid,
                    "valid": bool(self.valid[k]),
                    "uv_px": self.uv_px[k].tolist() if self.valid[k] else None,
                    "values": self.values[k].tolist() if self.valid[k] else None,
                }
            )
        return {"kind": self.kind, "t": self.t, "association": self.association, "features": feats}

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_points(
        cls, ids, uv_px, camera, valid=None, t: float = 0.0, association: str = "given", **extra
    ) -> Measurement:
        """Point measurement from pixels (K, 2) (NaN rows or ``valid`` = False are lost)."""
        uv = np.asarray(uv_px, float).reshape(-1, 2)
        ok = np.isfinite(uv).all(axis=1) if valid is None else np.asarray(valid, bool) & np.isfinite(uv).all(axis=1)
        xy = camera.pixel_to_normalized(np.nan_to_num(uv))
        return cls(
            kind="points",
            ids=tuple(ids),
            values=xy,
            uv_px=uv,
            valid=ok,
            match=np.where(ok, np.arange(len(uv)), -1),
            t=t,
            association=association,
            extra=extra,
        )

    @classmethod
    def from_lines(
        cls, ids, rho, theta, camera=None, valid=None, t: float = 0.0, association: str = "given", uv_px=None, **extra
    ) -> Measurement:
        """Line measurement from (ρ, θ) (K,) each; ``uv_px`` defaults to the foot of the perpendicular from the principal point."""
        rho = np.asarray(rho, float).ravel()
        th = np.asarray(theta, float).ravel()
        ok = np.isfinite(rho) & np.isfinite(th)
        if valid is not None:
            ok &= np.asarray(valid, bool)
        if uv_px is None:
            foot = np.column_stack([rho * np.cos(th), rho * np.sin(th)])
            uv_px = (
                camera.normalized_to_pixel(np.nan_to_num(foot))
                if camera is not None
                else np.full((len(rho), 2), np.nan)
            )
            uv_px = np.where(ok[:, None], uv_px, np.nan)
            if camera is None:
                uv_px = np.zeros((len(rho), 2))
        if camera is not None and "px_per_rho" not in extra:
            extra["px_per_rho"], extra["px_per_rad"] = line_px_scales(camera)
        return cls(
            kind="lines",
            ids=tuple(ids),
            values=np.column_stack([rho, th]),
            uv_px=uv_px,
            valid=ok,
            match=np.where(ok, np.arange(len(rho)), -1),
            t=t,
            association=association,
            extra=extra,
        )


# ---------------------------------------------------------------------- association helpers
def associate_nearest(det_uv_px, pred_uv_px, max_dist_px: float) -> np.ndarray:
    """Optimal one-to-one assignment of detections to predicted positions.

    Parameters
    ----------
    det_uv_px : ndarray (N, 2)
        Detections [px].
    pred_uv_px : ndarray (K, 2)
        Predicted positions of the K reference features [px] (NaN rows: no prediction).
    max_dist_px : float
        Gate [px].

    Returns
    -------
    ndarray (K,) int
        Detection index per reference feature, -1 where none within the gate.
    """
    det = np.asarray(det_uv_px, float).reshape(-1, 2)
    pred = np.asarray(pred_uv_px, float).reshape(-1, 2)
    out = np.full(len(pred), -1)
    have = np.isfinite(pred).all(axis=1)
    if not len(det) or not have.any():
        return out
    D = np.linalg.norm(pred[have][:, None] - det[None], axis=2)
    Dg = np.where(max_dist_px >= D, D, 1e9)
    ri, ci = linear_sum_assignment(Dg)
    rows = np.nonzero(have)[0]
    for r, c in zip(ri, ci):
        if D[r, c] <= max_dist_px:
            out[rows[r]] = c
    return out


def predict_uv(reference: Measurement, previous: Measurement | None = None) -> np.ndarray:
    """Predicted pixel positions (K, 2) of the reference's features in the next frame.

    Valid rows of ``previous`` are kept; lost rows are mapped from the reference through the
    homography fitted on rows valid in both (>= 4), else through the mean shift, else taken
    from the reference.
    """
    ref = np.asarray(reference.uv_px, float)
    if previous is None or previous.n_valid == 0:
        return ref.copy()
    pred = np.where(previous.valid[:, None], previous.uv_px, np.nan)
    lost = ~previous.valid & reference.valid
    if lost.any():
        both = previous.valid & reference.valid
        if both.sum() >= 4:
            import cv2

            G, _ = cv2.findHomography(ref[both], previous.uv_px[both], 0)
            if G is not None:
                p = np.column_stack([ref[lost], np.ones(lost.sum())]) @ G.T
                pred[lost] = p[:, :2] / p[:, 2:3]
        elif both.any():
            pred[lost] = ref[lost] + np.mean(previous.uv_px[both] - ref[both], axis=0)
        else:
            pred[lost] = ref[lost]
    return pred


# ---------------------------------------------------------------------- extractors
def measure_dots(
    image,
    camera,
    reference: Measurement | None = None,
    *,
    predicted_uv_px=None,
    max_dist_px: float = 30.0,
    t: float = 0.0,
    **detect_kwargs,
) -> Measurement:
    """Dot centres as point features.

    Parameters
    ----------
    image : ndarray (H, W) or (H, W, 3|4), uint8
    camera : Camera
    reference : Measurement, optional
        Without it, the result *is* a reference: all dots, ids ``"dot<k>"`` in detection order
        (top to bottom, then left to right). With it, the result is aligned to its ids.
    predicted_uv_px : ndarray (K, 2), optional
        Where the reference's dots are expected (e.g. :func:`predict_uv` of the previous
        frame); default the reference positions.
    max_dist_px : float
        Association gate [px].
    t : float
        Time stamp [s].
    **detect_kwargs
        Passed to :func:`detect_dots`.
    """
    dots = detect_dots(image, **detect_kwargs)
    extra = {"cov_px": dots.cov_px, "area_px": dots.area_px}
    if reference is None:
        n = len(dots)
        return Measurement(
            kind="points",
            ids=tuple(f"dot{k}" for k in range(n)),
            values=camera.pixel_to_normalized(dots.uv_px),
            uv_px=dots.uv_px,
            valid=np.ones(n, bool),
            match=np.arange(n),
            t=t,
            association="reference",
            extra=extra,
        )
    _check_ref(reference, "points")
    pred = reference.uv_px if predicted_uv_px is None else np.asarray(predicted_uv_px, float)
    idx = associate_nearest(dots.uv_px, pred, max_dist_px)
    return _points_from_index(reference.ids, dots.uv_px, idx, camera, t, "nearest", extra)


def _points_from_index(ids, det_uv, idx, camera, t, association, extra) -> Measurement:
    K = len(ids)
    ok = idx >= 0
    uv = np.full((K, 2), np.nan)
    uv[ok] = det_uv[idx[ok]]
    xy = np.full((K, 2), np.nan)
    if ok.any():
        xy[ok] = camera.pixel_to_normalized(uv[ok])
    return Measurement(
        kind="points",
        ids=tuple(ids),
        values=xy,
        uv_px=uv,
        valid=ok,
        match=idx,
        t=t,
        association=association,
        extra=extra,
    )


def _check_ref(reference, kind):
    if not isinstance(reference, Measurement):
        raise TypeError(f"reference: expected a Measurement, got {type(reference).__name__}")
    if reference.kind != kind:
        raise ValueError(f"reference: expected a '{kind}' measurement, got '{reference.kind}'")


def measure_tags(
    image,
    camera,
    reference: Measurement | None = None,
    *,
    tag_ids=None,
    family: str = "apriltag_36h11",
    t: float = 0.0,
    **detect_kwargs,
) -> Measurement:
    """Tag corners as point features, ids ``"tag<ID>:<k>"`` (k = 0..3, TL, TR, BR, BL).

    The feature list is the reference's ids, else ``tag_ids``' corners, else every tag found.
    Association is by tag id. ``extra["tags"]`` is the :class:`TagSet` of the frame.
    """
    tags = detect_tags(image, family, **detect_kwargs)
    det_ids = tags.corner_ids()
    det_uv = tags.uv_px
    if reference is not None:
        _check_ref(reference, "points")
        ids = reference.ids
    elif tag_ids is not None:
        ids = tuple(f"tag{int(i)}:{k}" for i in tag_ids for k in range(4))
    else:
        ids = tuple(det_ids)
    pos = {fid: j for j, fid in enumerate(det_ids)}
    idx = np.array([pos.get(fid, -1) for fid in ids], int)
    assoc = "reference" if reference is None and tag_ids is None else "id"
    return _points_from_index(ids, det_uv, idx, camera, t, assoc, {"tags": tags})


def measure_lines(
    image,
    camera,
    reference: Measurement | None = None,
    *,
    oriented: bool | None = None,
    t: float = 0.0,
    match_kwargs=None,
    **detect_kwargs,
) -> Measurement:
    """Lines (ρ, θ) aligned to the reference lines by optimal assignment.

    Without ``reference`` every detected line is returned, ids ``"line<k>"`` (longest first),
    with ``extra["oriented"] = True``. With it, θ is wrapped near each reference θ; edge
    polarity must agree when ``oriented`` (default: the reference's ``extra["oriented"]``).
    ``extra["lines"]`` is the :class:`LineSet`, ``extra["endpoints_px"]`` (K, 2, 2) the
    detected supports (display only), ``extra["px_per_rho"]``, ``extra["px_per_rad"]`` the
    scales of the error's pixel equivalent (:func:`line_px_scales`); ``uv_px`` is the foot of
    the perpendicular from the principal point.
    """
    lines = detect_lines(image, camera, **detect_kwargs)
    px_per_rho, px_per_rad = line_px_scales(camera)
    scales = {"px_per_rho": px_per_rho, "px_per_rad": px_per_rad}
    if reference is None:
        foot = _line_foot_px(camera, lines.rho, lines.theta)
        n = len(lines)
        return Measurement(
            kind="lines",
            ids=tuple(f"line{k}" for k in range(n)),
            values=np.column_stack([lines.rho, lines.theta]),
            uv_px=foot,
            valid=np.ones(n, bool),
            match=np.arange(n),
            t=t,
            association="reference",
            extra={"lines": lines, "endpoints_px": lines.endpoints_px, "oriented": True, **scales},
        )
    _check_ref(reference, "lines")
    if oriented is None:
        oriented = bool(reference.extra.get("oriented", False))
    K = len(reference)
    rr = np.where(reference.valid, reference.values[:, 0], np.nan)
    rt = np.where(reference.valid, reference.values[:, 1], np.nan)
    okr = reference.valid
    m = match_lines(
        lines, rr[okr], rt[okr], oriented=oriented, focal_px=0.5 * (camera.fx + camera.fy), **(match_kwargs or {})
    )
    idx = np.full(K, -1)
    idx[okr] = m.index
    vals = np.full((K, 2), np.nan)
    vals[okr, 0], vals[okr, 1] = m.rho, m.theta
    ok = idx >= 0
    uv = np.full((K, 2), np.nan)
    if ok.any():
        uv[ok] = _line_foot_px(camera, vals[ok, 0], vals[ok, 1])
    ends = np.full((K, 2, 2), np.nan)
    ends[ok] = lines.endpoints_px[idx[ok]]
    return Measurement(
        kind="lines",
        ids=reference.ids,
        values=vals,
        uv_px=uv,
        valid=ok,
        match=idx,
        t=t,
        association="assignment",
        extra={"lines": lines, "endpoints_px": ends, "oriented": oriented, **scales},
    )


def _line_foot_px(camera, rho, theta) -> np.ndarray:
    """Foot of the perpendicular from the principal point on each line (ρ, θ), (N, 2) [px]."""
    rho, theta = np.asarray(rho, float), np.asarray(theta, float)
    if len(rho) == 0:
        return np.zeros((0, 2))
    return camera.normalized_to_pixel(np.column_stack([rho * np.cos(theta), rho * np.sin(theta)]))


def _lines_error_px(meas: Measurement, reference: Measurement, ok) -> float:
    """RMS over rows ``ok`` of :func:`line_error_px` (the scales of either measurement)."""
    sc = meas.extra if "px_per_rho" in meas.extra else reference.extra
    if "px_per_rho" not in sc:
        raise ValueError("lines: expected 'px_per_rho' and 'px_per_rad' in extra (from measure_lines)")
    e = line_error_px(
        meas.values[ok, 0],
        meas.values[ok, 1],
        reference.values[ok, 0],
        reference.values[ok, 1],
        float(sc["px_per_rho"]),
        float(sc["px_per_rad"]),
    )
    return float(np.sqrt(np.mean(e * e)))


def measure_regions(
    image,
    camera,
    reference: Measurement | None = None,
    *,
    predicted_uv_px=None,
    max_dist_px: float = 80.0,
    t: float = 0.0,
    **segment_kwargs,
) -> Measurement:
    """Regions as (a, x_g, y_g, α) features (normalized coordinates).

    Without ``reference``: all segmented regions, ids ``"region<k>"`` (largest first). With it:
    assignment by centroid distance and area ratio. Regions touching the image border are
    flagged invalid (truncated moments). ``extra["regions"]`` is the list of :class:`Region`
    per row (None where lost); ``extra["area_px"]`` (K,).
    """
    regs = segment_regions(image, camera, **segment_kwargs)
    vals_all = np.array([r.values() for r in regs]).reshape(-1, 4)
    c_all = np.array([r.centroid_px for r in regs]).reshape(-1, 2)
    border = np.array([r.touches_border for r in regs], bool)
    if reference is None:
        n = len(regs)
        return Measurement(
            kind="regions",
            ids=tuple(f"region{k}" for k in range(n)),
            values=vals_all,
            uv_px=c_all,
            valid=~border,
            match=np.arange(n),
            t=t,
            association="reference",
            extra={"regions": tuple(regs), "area_px": np.array([r.area_px for r in regs])},
        )
    _check_ref(reference, "regions")
    K = len(reference)
    ref_area = reference.extra.get("area_px")
    if ref_area is None:
        ref_area = reference.values[:, 0] * camera.fx * camera.fy
    pred = reference.uv_px if predicted_uv_px is None else np.asarray(predicted_uv_px, float)
    ok_ref = np.isfinite(pred).all(axis=1) & np.isfinite(np.asarray(ref_area, float))
    idx = np.full(K, -1)
    if ok_ref.any():
        sub = match_regions(regs, pred[ok_ref], np.asarray(ref_area, float)[ok_ref], max_dist_px=max_dist_px)
        idx[ok_ref] = sub
    ok = idx >= 0
    ok[ok] &= ~border[idx[ok]]
    idx = np.where(ok, idx, -1)
    vals = np.full((K, 4), np.nan)
    uv = np.full((K, 2), np.nan)
    vals[ok] = vals_all[idx[ok]]
    uv[ok] = c_all[idx[ok]]
    per = tuple(regs[i] if i >= 0 else None for i in idx)
    area = np.array([r.area_px if r is not None else np.nan for r in per])
    return Measurement(
        kind="regions",
        ids=reference.ids,
        values=vals,
        uv_px=uv,
        valid=ok,
        match=idx,
        t=t,
        association="nearest",
        extra={"regions": per, "area_px": area},
    )


def measure_keypoints(image, camera, matcher: KeypointMatcher, *, t: float = 0.0, mask=None) -> Measurement:
    """Reference keypoints found in ``image`` (descriptor matching + RANSAC inliers).

    Rows are all reference keypoints of ``matcher`` (ids ``"kp<k>"``); matched inliers are
    valid. ``extra["model"]`` is the RANSAC homography/fundamental matrix (or None),
    ``extra["matches"]`` the :class:`KeypointMatches`.
    """
    if not isinstance(matcher, KeypointMatcher):
        raise TypeError(f"matcher: expected a KeypointMatcher, got {type(matcher).__name__}")
    mt = matcher.match(image, mask)
    K = len(matcher)
    idx = np.full(K, -1)
    uv_all = np.full((K, 2), np.nan)
    idx[mt.ref_index] = np.arange(len(mt))
    uv_all[mt.ref_index] = mt.uv_px
    ok = idx >= 0
    xy = np.full((K, 2), np.nan)
    if ok.any():
        xy[ok] = camera.pixel_to_normalized(uv_all[ok])
    return Measurement(
        kind="points",
        ids=tuple(matcher.ids()),
        values=xy,
        uv_px=uv_all,
        valid=ok,
        match=idx,
        t=t,
        association="descriptor",
        extra={"model": mt.model, "matches": mt},
    )


def keypoint_reference(camera, matcher: KeypointMatcher) -> Measurement:
    """The reference measurement of a :class:`KeypointMatcher` (all its keypoints, valid)."""
    K = len(matcher)
    return Measurement(
        kind="points",
        ids=tuple(matcher.ids()),
        values=camera.pixel_to_normalized(matcher.ref_uv_px),
        uv_px=matcher.ref_uv_px,
        valid=np.ones(K, bool),
        match=np.arange(K),
        t=0.0,
        association="reference",
    )


__all__.append("keypoint_reference")
