r"""The per-frame servo step shared by ``teach`` and ``replay``: image in, command out.

One function, :func:`servo_step`, turns a camera image into a measurement, the feature error,
the interaction-matrix margin and the wheel command, with all state passed in and returned
(:class:`StepState`). It uses the image, the reference and the configuration only — never the
renderer or the simulated robot — so that replaying a teach run's frames with its
``config.toml`` reproduces its commands exactly.

Field-of-view policy (stated, and logged per step as ``status``):

- features within ``border_px`` of the image border are down-weighted (weight falls linearly
  to 0 at the border), so the law steers them back in before they are lost;
- lost features keep their row; their image position is predicted from the others (the
  homography fitted to the features still seen, :func:`vision.predict_uv`) and used to
  re-associate them when they come back;
- ``partial`` (some lost, at least ``min_features`` seen): servo on what is seen, slowed by the
  fraction seen; ``lost`` (fewer): hold still for up to ``hold_steps`` steps waiting to
  re-acquire, then ``stop`` — the robot never drives blind.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from vservo.control import CameraMount, DiffDrive
from vservo.servo import (
    IBVS,
    PBVS,
    AdaptiveGain,
    FeatureSet,
    Hybrid25D,
    Hybrid25DFeature,
    MomentFeature,
    PoseFeature,
    PosturePBVS,
    ServoError,
    camera_jacobian,
    plane_inverse_depth,
    robot_pose_error,
)
from vservo.servo._features import _region_moment_interaction
from vservo.vision import (
    Camera,
    KeypointMatcher,
    Measurement,
    detect_dots,
    detect_lines,
    inv_T,
    keypoint_reference,
    measure_dots,
    measure_keypoints,
    measure_lines,
    measure_regions,
    measure_tags,
    predict_uv,
    solve_pnp,
    wrap_angle,
)

__all__ = [
    "FEATURE_KINDS",
    "SCHEMES",
    "FeatureModel",
    "Reference",
    "ServoConfig",
    "StepResult",
    "StepState",
    "build_reference",
    "servo_step",
]

FEATURE_KINDS = ("dots", "tags", "lines", "regions", "keypoints")
SCHEMES = ("ibvs", "pbvs", "hybrid")
#: which schemes work with which features (PBVS and hybrid need 4+ coplanar points)
SUPPORTED = {
    "ibvs": FEATURE_KINDS,
    "pbvs": ("dots", "tags", "keypoints"),
    "hybrid": ("dots", "tags", "keypoints"),
}


def _default_robot() -> DiffDrive:
    """The robot without a scene or config (replay): the default scene's wheels and limits, a
    level forward-looking camera at the robot origin (so that (v, omega) mean something)."""
    return DiffDrive(r=0.05, b=0.3, omega_wheel_max=20.0, v_max=0.5, omega_max=1.5, mount=CameraMount())


@dataclass(frozen=True)
class ServoConfig:
    """Everything the servo step needs besides the images (written to ``config.toml``).

    Gains: ``gain`` is λ [1/s] or ``(l0, linf, slope)`` for the adaptive gain. ``stop_px`` is
    the convergence threshold on the RMS feature error [px], held for ``settle_steps`` steps.
    """

    scheme: str = "ibvs"
    features: str = "dots"
    gain: float | tuple = (2.0, 0.6, 30.0)
    L_from: str = "mean"
    dt: float = 0.05
    stop_px: float = 0.3
    settle_steps: int = 3
    settle_px: float = 1.0  # ... or below this while the command has died out:
    still_v: float = 5e-4  # |v| [m/s] and
    still_omega: float = 2e-3  # |omega| [rad/s] below these
    max_steps: int = 600
    min_features: int = 3
    hold_steps: int = 10
    border_px: float = 15.0
    posture_gains: tuple = (0.6, 1.5, 1.0)  # PosturePBVS gamma, k, h
    pbvs_near_m: float = 0.08  # PBVS: posture law beyond this distance to the goal, (t, theta u) law within
    stop_pose_m: float = 0.002  # PBVS stop: estimated position error [m] ...
    stop_pose_rad: float = 0.003  # ... and heading error [rad]
    robot: DiffDrive = field(default_factory=_default_robot)  # THE robot model, with its camera mount
    ransac_seed: int = 0  # OpenCV RNG seed, set before every step

    def __post_init__(self) -> None:
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme: expected one of {', '.join(SCHEMES)}, got {self.scheme!r}")
        if self.features not in FEATURE_KINDS:
            raise ValueError(f"features: expected one of {', '.join(FEATURE_KINDS)}, got {self.features!r}")
        if self.features not in SUPPORTED[self.scheme]:
            raise ValueError(
                f"features: scheme {self.scheme!r} works with {', '.join(SUPPORTED[self.scheme])}, got {self.features!r}"
            )
        if not self.dt > 0:
            raise ValueError(f"dt: expected > 0 s, got {self.dt!r}")

    @classmethod
    def defaults_for(cls, scheme: str = "ibvs", features: str = "dots", **kw) -> ServoConfig:
        """The configuration for a scheme and feature kind, with the defaults that kind needs
        (lines and regions: L* with the desired planes; keypoints: no border weighting, a looser
        stop (ORB keypoints are ~0.8 px noisy); PBVS: pixels only as a sanity bound). ``kw``
        override any field."""
        over: dict = {}
        if features in ("lines", "regions"):
            over.update(L_from="desired", min_features=2 if features == "lines" else 1)
        elif features == "keypoints":
            over.update(border_px=0.0, stop_px=0.8, min_features=8)
        if scheme == "pbvs":
            over.update(stop_px=1.0)
        return cls(scheme=scheme, features=features, **{**over, **kw})

    @property
    def rTc(self) -> np.ndarray:
        """The camera mount ``rTc`` (4, 4) of the robot."""
        return self.robot.mount.rTc

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["gain"] = list(self.gain) if isinstance(self.gain, (tuple, list)) else self.gain
        d["posture_gains"] = list(self.posture_gains)
        rb = self.robot
        d["robot"] = {
            "wheel_radius": rb.r,
            "wheel_base": rb.b,
            "wheel_speed_max": rb.omega_wheel_max,
            "v_max": rb.v_max,
            "omega_max": rb.omega_max,
            "mount": rb.mount.to_dict(),
        }
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> ServoConfig:
        known = set(cls.__dataclass_fields__)
        extra = sorted(set(d) - known)
        if extra:
            raise ValueError(f"{source}: [servo].{extra[0]}: unknown key")
        d = dict(d)
        if "gain" in d and isinstance(d["gain"], list):
            d["gain"] = tuple(d["gain"])
        if "posture_gains" in d:
            d["posture_gains"] = tuple(d["posture_gains"])
        try:
            if "robot" in d:
                rb = dict(d["robot"])
                extra = sorted(
                    set(rb) - {"wheel_radius", "wheel_base", "wheel_speed_max", "v_max", "omega_max", "mount"}
                )
                if extra:
                    raise ValueError(f"[servo.robot].{extra[0]}: unknown key")
                d["robot"] = DiffDrive(
                    r=float(rb.get("wheel_radius", 0.05)),
                    b=float(rb.get("wheel_base", 0.3)),
                    omega_wheel_max=float(rb.get("wheel_speed_max", 20.0)),
                    v_max=float(rb.get("v_max", 0.5)),
                    omega_max=float(rb.get("omega_max", 1.5)),
                    mount=CameraMount.from_dict(rb.get("mount", {})),
                )
            return cls(**d)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{source}: [servo]: {exc}") from None


@dataclass(frozen=True, eq=False)
class FeatureModel:
    """Known geometry of the reference features (optional; written to ``config.toml``).

    ``points_t`` (K, 3): 3D position of each point feature in a common planar target frame
    (z_t = 0), NaN rows where unknown — enables PnP (pose, depths) each frame. ``planes_cd``
    (K, 4): plane (A, B, C, D) through each line or region in the desired camera frame.
    ``Z_star`` (K,): depth of each point at the desired pose [m]. ``cdTt``: target pose in the
    desired camera frame.
    """

    ids: tuple = ()
    points_t: np.ndarray | None = None
    planes_cd: np.ndarray | None = None
    Z_star: np.ndarray | None = None
    cdTt: np.ndarray | None = None
    Z_default: float = 1.0

    def to_dict(self) -> dict:
        d = {"ids": list(self.ids), "Z_default": self.Z_default}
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
            tuple(d.get("ids", ())),
            arr("points_t"),
            arr("planes_cd"),
            arr("Z_star"),
            arr("cdTt"),
            float(d.get("Z_default", 1.0)),
        )


@dataclass(frozen=True)
class Reference:
    """The desired features: the reference image's measurement and the model behind it."""

    measurement: Measurement
    model: FeatureModel
    camera: Camera
    matcher: KeypointMatcher | None = None

    @property
    def ids(self) -> tuple:
        return self.measurement.ids


@dataclass(frozen=True, eq=False)
class StepState:
    """What one step hands to the next."""

    k: int = 0
    previous: Measurement | None = None
    lost_steps: int = 0
    settled: int = 0
    q_dot0: np.ndarray | None = None
    cTt: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class StepResult:
    """The outcome of one frame."""

    k: int
    t: float
    status: str  # "ok", "partial", "lost", "stop"
    measurement: Measurement
    predicted_uv_px: np.ndarray
    v: float
    omega: float
    twist: np.ndarray  # camera twist (6,) of the command, camera frame
    feature_error_px: float
    error_norm: float
    margin: float
    n_features: int
    converged: bool
    cTt: np.ndarray | None = None
    mode: str = ""
    saturation: float = 1.0


# --------------------------------------------------------------------------- helpers
_NEVER = 1e-300  # the laws' own stop test is unused: convergence is decided on pixels (and pose)
MIN_KEYPOINTS_OK = 30
DOT_AREA_RATIO = 1.8  # reference dots without a model: areas within this factor of the median
NEAR_IDENTITY_H = 2e-3  # |H - I| below which the current and reference views are taken as equal
ACQUIRE_LINE_OFFSET_PX = 4.0  # sigma of the line offset cost around the predicted pattern [px]
TRACK_LINE_OFFSET_PX, TRACK_LINE_ANGLE_DEG = 3.0, 2.0  # ... and from frame to frame
ACQUIRE_REGION_GATE_PX = 250.0


def _as_prediction(ref: Measurement, previous: Measurement) -> Measurement:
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


def _measure(kind: str, image, camera: Camera, ref: Reference, previous: Measurement | None, t: float):
    rm = ref.measurement
    if kind == "dots":
        if previous is not None and previous.n_valid == len(rm):
            return measure_dots(image, camera, rm, predicted_uv_px=predict_uv(rm, previous), t=t)
        # (re-)acquisition: where is the dot pattern? fit a similarity to the detections
        dots = detect_dots(image)
        pred = _pattern_prediction(rm.uv_px[rm.valid], dots.uv_px, gate_px=6.0)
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
    if kind == "tags":
        return measure_tags(image, camera, rm, t=t)
    if kind == "lines":
        if previous is None or previous.n_valid < max(2, rm.n_valid // 2):
            # acquisition: where is the reference's line pattern? (scale + shift of the image)
            pred = _line_pattern_prediction(rm, detect_lines(image, camera), 0.5 * (camera.fx + camera.fy))
            if pred is not None:
                m = measure_lines(image, camera, pred, t=t, match_kwargs={"offset_scale_px": ACQUIRE_LINE_OFFSET_PX})
                return replace(m, extra={**m.extra, "oriented": rm.extra.get("oriented", True)})
            return measure_lines(image, camera, rm, t=t, match_kwargs={"offset_scale_px": ACQUIRE_LINE_OFFSET_PX})
        # tracking: the previous frame's lines are the prediction, the ids stay the reference's
        m = measure_lines(
            image,
            camera,
            _as_prediction(rm, previous),
            t=t,
            match_kwargs={"offset_scale_px": TRACK_LINE_OFFSET_PX, "angle_scale_deg": TRACK_LINE_ANGLE_DEG},
        )
        return replace(m, extra={**m.extra, "oriented": rm.extra.get("oriented", True)})
    if kind == "regions":
        gate = 80.0 if previous is not None and previous.n_valid == rm.n_valid else ACQUIRE_REGION_GATE_PX
        return measure_regions(image, camera, rm, predicted_uv_px=predict_uv(rm, previous), max_dist_px=gate, t=t)
    return measure_keypoints(image, camera, ref.matcher, t=t)


def _line_pattern_prediction(ref: Measurement, lines, f_px: float, max_angle_deg: float = 8.0, tol_px: float = 4.0):
    """Where the reference lines lie among the detected (oriented) lines.

    Model: the image is scaled by s and shifted by (tx, ty) (normalized coordinates), which maps
    a line (rho, theta) to (s rho + tx cos theta + ty sin theta, theta). Every triple of
    reference lines with independent rows, paired with every triple of detections of similar
    angle and the same edge polarity, gives (s, tx, ty); the one that brings the most reference
    lines within ``tol_px`` of a detection wins. Returns a prediction Measurement (the
    reference's rows with predicted rho) or None.
    """
    from itertools import combinations, product

    ok = np.flatnonzero(ref.valid)
    if len(ok) < 3 or len(lines) < 3:
        return None
    rr, rt = ref.values[ok, 0], ref.values[ok, 1]
    dr, dt = np.asarray(lines.rho, float), np.asarray(lines.theta, float)
    dang = np.abs(wrap_angle(dt[None, :] - rt[:, None]))  # (K, N)
    compat = dang < math.radians(max_angle_deg)
    cand = [np.flatnonzero(compat[j])[:5] for j in range(len(ok))]
    rows = np.column_stack([rr, np.cos(rt), np.sin(rt)])
    triples = []
    for tri in combinations(range(len(ok)), 3):
        if any(len(cand[j]) == 0 for j in tri):
            continue
        sv = np.linalg.svd(rows[list(tri)], compute_uv=False)
        if sv[-1] > 1e-3 * sv[0]:
            triples.append((sv[-1] / sv[0], tri))
    triples = [tri for _, tri in sorted(triples, reverse=True)[:40]]
    if not triples:
        return None
    A_list, b_list = [], []
    for tri in triples:
        for dets in product(*(cand[j] for j in tri)):
            A_list.append(rows[list(tri)])
            b_list.append(dr[list(dets)])
    A, b = np.array(A_list), np.array(b_list)
    try:
        x = np.linalg.solve(A, b[..., None])[..., 0]  # (M, 3): s, tx, ty
    except np.linalg.LinAlgError:
        return None
    good = (x[:, 0] > 0.3) & (x[:, 0] < 3.0)
    if not good.any():
        return None
    x = x[good]
    pred = x @ rows.T  # (M, K) predicted rho
    d = np.abs(pred[:, :, None] - dr[None, None, :]) * f_px  # (M, K, N) [px]
    d = np.where(compat[None], d, np.inf).min(axis=2)
    hits = (d < tol_px).sum(axis=1)
    resid = np.where(d < tol_px, d, 0.0).sum(axis=1)
    best = int(np.lexsort((resid, -hits))[0])
    if hits[best] < 3:
        return None
    vals = ref.values.copy()
    vals[ok, 0] = pred[best]
    return Measurement(
        kind=ref.kind,
        ids=ref.ids,
        values=vals,
        uv_px=ref.uv_px,
        valid=ref.valid,
        match=np.arange(len(ref)),
        t=ref.t,
        association=ref.association,
        extra=dict(ref.extra),
    )


def _pattern_prediction(ref_uv: np.ndarray, det_uv: np.ndarray, gate_px: float, max_rotation: float = math.pi / 4):
    """Where the reference point pattern lies among the detections: the similarity transform
    (from every pair of reference points to every pair of detections) that brings the most
    reference points within ``gate_px`` of a detection, refined as a least-squares affine map on
    those inliers. Returns the predicted positions (K, 2), or None."""
    K, N = len(ref_uv), len(det_uv)
    if K < 2 or N < 2 or N > 40:
        return None
    a0, a1 = 0, int(np.argmax(np.linalg.norm(ref_uv - ref_uv[0], axis=1)))
    ra, rb = ref_uv[a0], ref_uv[a1]
    dr = complex(*(rb - ra))
    if abs(dr) < 1e-9:
        return None
    best, best_n, best_err = None, 0, np.inf
    refc = ref_uv[:, 0] + 1j * ref_uv[:, 1]
    detc = det_uv[:, 0] + 1j * det_uv[:, 1]
    for i in range(N):
        for j in range(N):
            if i == j:
                continue
            z = (detc[j] - detc[i]) / dr  # rotation + scale
            # symmetric patterns (a square of dots) are ambiguous under rotation: a wheeled
            # robot's camera does not roll, so only small image rotations are considered
            if not 0.25 < abs(z) < 4.0 or abs(np.angle(z)) > max_rotation:
                continue
            proj = detc[i] + z * (refc - complex(*ra))
            d = np.abs(proj[:, None] - detc[None, :]).min(axis=1)
            inl = d < gate_px * max(1.0, abs(z))
            n, err = int(inl.sum()), float(d[inl].sum())
            if n > best_n or (n == best_n and err < best_err):
                best, best_n, best_err = proj, n, err
    if best is None or best_n < min(K, 3):
        return None
    pred = np.column_stack([best.real, best.imag])
    # refine with an affine fit on the inliers (captures mild perspective)
    d = np.linalg.norm(pred[:, None, :] - det_uv[None, :, :], axis=2)
    nn = d.argmin(axis=1)
    inl = d[np.arange(K), nn] < gate_px * 2
    if inl.sum() >= 3:
        A = np.column_stack([ref_uv[inl], np.ones(inl.sum())])
        M, *_ = np.linalg.lstsq(A, det_uv[nn[inl]], rcond=None)
        pred = np.column_stack([ref_uv, np.ones(K)]) @ M
    return pred


def _border_weights(uv: np.ndarray, camera: Camera, border_px: float) -> np.ndarray:
    if border_px <= 0:
        return np.ones(len(uv))
    d = np.minimum.reduce(
        [uv[:, 0] + 0.5, camera.width - 0.5 - uv[:, 0], uv[:, 1] + 0.5, camera.height - 0.5 - uv[:, 1]]
    )
    return np.clip(np.nan_to_num(d, nan=0.0) / border_px, 0.0, 1.0)


def _pnp(model: FeatureModel, meas: Measurement, camera: Camera, previous_cTt=None):
    """cTt from the valid points with known 3D geometry (None if fewer than 4)."""
    if model.points_t is None:
        return None
    ok = meas.valid & np.isfinite(model.points_t).all(axis=1)
    if ok.sum() < 4:
        return None
    P = model.points_t[ok]
    planar = bool(np.all(np.abs(P[:, 2]) < 1e-6))
    try:
        res = solve_pnp(P, meas.uv_px[ok], camera, "ippe" if planar else "sqpnp")
    except (ValueError, RuntimeError, cv2.error):
        return None
    sols = res.solutions
    if len(sols) > 1 and previous_cTt is not None and res.ambiguity > 0.5:
        # ambiguous planar pose: keep the solution closest to the previous one
        sols = sorted(sols, key=lambda s: np.linalg.norm(s.cTt[:3, 2] - previous_cTt[:3, 2]))
    cTt = sols[0].cTt
    return cTt if cTt[2, 3] > 0 else None


def _points_fs(xy, Z, valid, weights):
    return FeatureSet.from_points(
        np.nan_to_num(xy), Z, valid=tuple(bool(v) for v in valid), weights=tuple(float(w) for w in weights)
    )


def _depths(model: FeatureModel, cTt, K: int) -> np.ndarray:
    if cTt is not None and model.points_t is not None:
        P = np.nan_to_num(model.points_t) @ cTt[:3, :3].T + cTt[:3, 3]
        Z = P[:, 2]
        if model.Z_star is not None:
            Z = np.where(np.isfinite(model.points_t).all(axis=1), Z, model.Z_star)
        return np.where(Z > 1e-3, Z, model.Z_default)
    if model.Z_star is not None:
        return np.where(np.isfinite(model.Z_star), model.Z_star, model.Z_default)
    return np.full(K, model.Z_default)


def _region_fs(meas: Measurement, camera: Camera, planes, valid, a_star, Z_star, components):
    feats = []
    regions = meas.extra.get("regions")
    for k in range(len(meas)):
        reg = regions[k] if regions is not None else None
        A, B, C = plane_inverse_depth(planes[k])
        if reg is None or not valid[k]:
            m = np.zeros((4, 4))
            m[0, 0] = 1.0
        else:
            m = np.asarray(reg.m, float)
        feats.append(
            MomentFeature(m, _region_moment_interaction(m, A, B, C), components, float(a_star[k]), float(Z_star[k]))
        )
    return FeatureSet(tuple(feats), tuple(bool(v) for v in valid))


# --------------------------------------------------------------------------- reference
def build_reference(
    image,
    camera: Camera,
    cfg: ServoConfig,
    model: FeatureModel | None = None,
    object_points=None,
    planes_cd=None,
    min_features: int | None = None,
) -> Reference:
    """Measure the reference image and attach the feature model.

    ``object_points``: mapping id -> 3D point in a common target frame (for PnP); ``planes_cd``:
    mapping id -> plane in the desired camera frame, or one plane (4,) for all. Raises
    ``ValueError`` naming what was not found when the reference shows too little.
    """
    kind = cfg.features
    matcher = None
    if kind == "dots":
        meas = measure_dots(image, camera)
        if model is None and len(meas) > 1:
            # a dot target's dots look alike: drop blobs of another size (tag cells, disks)
            area = np.asarray(meas.extra["area_px"], float)
            med = np.median(area)
            keep = np.flatnonzero((area > med / DOT_AREA_RATIO) & (area < med * DOT_AREA_RATIO))
            meas = meas.subset(keep)
    elif kind == "tags":
        meas = measure_tags(image, camera)
    elif kind == "lines":
        meas = measure_lines(image, camera)
    elif kind == "regions":
        meas = measure_regions(image, camera)
    else:
        matcher = KeypointMatcher(image, n_features=600)
        meas = keypoint_reference(camera, matcher)
    need = max(min_features or cfg.min_features, 1)
    if kind == "keypoints":
        need = max(need, 20)
    if meas.n_valid < need:
        raise ValueError(
            f"reference image: found {meas.n_valid} {kind} (need at least {need}); does it show the target?"
        )
    K = len(meas)
    if model is None:
        points_t = None
        if object_points is not None:
            points_t = np.array([object_points.get(i, (np.nan,) * 3) for i in meas.ids], float)
            if not np.isfinite(points_t).all(axis=1).any():
                points_t = None
        pl = None
        if planes_cd is not None:
            if isinstance(planes_cd, dict):
                pl = np.array([planes_cd.get(i, (np.nan,) * 4) for i in meas.ids], float)
            else:
                pl = np.tile(np.asarray(planes_cd, float).reshape(1, 4), (K, 1))
        model = FeatureModel(meas.ids, points_t, pl)
        cdTt = _pnp(model, meas, camera)
        Z_star = _depths(model, cdTt, K) if cdTt is not None else None
        if Z_star is None and pl is not None and kind in ("dots", "tags", "keypoints"):
            Z_star = _plane_depths(meas, pl)
        model = replace(model, cdTt=cdTt, Z_star=Z_star)
    elif model.ids and tuple(model.ids) != meas.ids:
        pos = {fid: i for i, fid in enumerate(meas.ids)}
        missing = [fid for fid in model.ids if fid not in pos or not meas.valid[pos[fid]]]
        if missing:
            raise ValueError(
                f"reference image: {len(missing)} of the configuration's {len(model.ids)} {kind} not found "
                f"(e.g. {missing[0]!r}); was the config written for this reference?"
            )
        meas = meas.subset([pos[fid] for fid in model.ids])
    if kind in ("lines", "regions") and model.planes_cd is None:
        # no geometry: assume a fronto-parallel plane at Z_default
        model = replace(model, planes_cd=np.tile([0.0, 0.0, 1.0, -model.Z_default], (K, 1)))
    if cfg.scheme in ("pbvs",) and model.cdTt is None and kind != "keypoints":
        raise ValueError(
            f"reference image: PBVS needs the 3D geometry of the {kind} (4+ known points) "
            "to estimate the pose; none could be estimated"
        )
    return Reference(meas, model, camera, matcher)


def _plane_depths(meas: Measurement, planes) -> np.ndarray:
    out = np.empty(len(meas))
    for k in range(len(meas)):
        A, B, C = plane_inverse_depth(planes[k])
        x, y = meas.values[k] if meas.valid[k] else (0.0, 0.0)
        inv = A * x + B * y + C
        out[k] = 1.0 / inv if inv > 0 else np.nan
    return out


# --------------------------------------------------------------------------- the step
def servo_step(
    image, t: float, reference: Reference, cfg: ServoConfig, state: StepState, camera: Camera | None = None
) -> tuple[StepResult, StepState]:
    """One control step from one image. Pure in (image, t, reference, cfg, state)."""
    camera = camera or reference.camera
    # OpenCV's RANSAC draws from a process-wide RNG: reseed it so that a frame's result cannot
    # depend on what ran before (teach and replay call it in different orders). On the poster
    # scene's frames the inlier sets came out the same either way (checked); this makes it certain.
    cv2.setRNGSeed(cfg.ransac_seed)
    meas = _measure(cfg.features, image, camera, reference, state.previous, t)
    ref = reference.measurement
    model = reference.model
    K = len(meas)
    pred = predict_uv(ref, meas if meas.n_valid else state.previous)
    n_valid = meas.n_valid
    rTc = cfg.rTc
    cJq = camera_jacobian(cfg.robot)
    err_px = meas.error_px(ref)
    min_needed = min(cfg.min_features, K)
    if cfg.features == "keypoints":
        min_needed = max(min_needed, 8)
    elif cfg.scheme in ("pbvs", "hybrid"):
        min_needed = max(min_needed, 4)

    def finish(
        status,
        q_dot,
        step=None,
        margin=math.nan,
        norm=math.nan,
        cTt=None,
        converged=False,
        mode="",
        scale=1.0,
        new_state=None,
    ):
        v, w = float(q_dot[0]), float(q_dot[1])
        res = StepResult(
            state.k,
            t,
            status,
            meas,
            pred,
            v,
            w,
            cJq @ np.array([v, w]),
            err_px,
            norm,
            margin,
            n_valid,
            converged,
            cTt,
            mode,
            scale,
        )
        return res, new_state

    if n_valid < min_needed:
        lost = state.lost_steps + 1
        status = "lost" if lost <= cfg.hold_steps else "stop"
        return finish(status, np.zeros(2), new_state=replace(state, k=state.k + 1, lost_steps=lost, settled=0))

    valid = meas.valid & ref.valid
    weights = _border_weights(np.where(valid[:, None], meas.uv_px, np.nan), camera, cfg.border_px)
    cTt = _pnp(model, meas, camera, state.cTt) if cfg.features != "lines" and cfg.features != "regions" else None
    gain = AdaptiveGain(*cfg.gain) if isinstance(cfg.gain, (tuple, list)) else cfg.gain
    pose_ok = False
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the margin is logged; the law's warning would flood
            if cfg.scheme == "ibvs":
                law = IBVS(gain=gain, L_from=cfg.L_from, stop_error=_NEVER, warn_margin=False)
                if cfg.features in ("dots", "tags", "keypoints"):
                    Z = _depths(model, cTt, K)
                    Zs = _depths(model, None, K)
                    s = _points_fs(meas.values, Z, valid, weights)
                    s_star = _points_fs(ref.values, Zs, ref.valid, np.ones(K))
                elif cfg.features == "lines":
                    s = FeatureSet.from_lines(
                        np.nan_to_num(meas.values),
                        model.planes_cd,
                        valid=tuple(map(bool, valid)),
                        weights=tuple(map(float, weights)),
                    )
                    s_star = FeatureSet.from_lines(ref.values, model.planes_cd, valid=tuple(map(bool, ref.valid)))
                    law = replace(law, L_from="desired")
                else:
                    Zs = np.array([1.0 / max(plane_inverse_depth(p)[2], 1e-6) for p in model.planes_cd])
                    a_star = np.where(ref.valid, ref.values[:, 0], 1.0)
                    comps = ("xn", "yn", "an")
                    s = _region_fs(meas, camera, model.planes_cd, valid, a_star, Zs, comps)
                    s_star = _region_fs(ref, camera, model.planes_cd, ref.valid, a_star, Zs, comps)
                    law = replace(law, L_from="desired")
                step = law(s, s_star, cJq)
            elif cfg.scheme == "pbvs":
                if cTt is None or model.cdTt is None:
                    lost = state.lost_steps + 1
                    return finish(
                        "lost" if lost <= cfg.hold_steps else "stop",
                        np.zeros(2),
                        new_state=replace(state, k=state.k + 1, lost_steps=lost, settled=0),
                    )
                cdTc = model.cdTt @ inv_T(cTt)
                x_r, y_r, phi_r = robot_pose_error(cdTc, rTc)
                pose_ok = math.hypot(x_r, y_r) < cfg.stop_pose_m and abs(phi_r) < cfg.stop_pose_rad
                s_pose = FeatureSet((PoseFeature.from_cdTc(cdTc),))
                if math.hypot(x_r, y_r) > cfg.pbvs_near_m:
                    # far: the posture law corrects the lateral offset with a curved path
                    g, k_, h = cfg.posture_gains
                    law = PosturePBVS(rTc=rTc, gamma=g, k=k_, h=h, stop_error=_NEVER)
                    step = law(s_pose, None, cJq)
                else:
                    # near: the polar angles of the posture law are singular at the goal (pose
                    # noise swings them by pi); the (t, theta u) law projected on (v, omega) is not
                    law = PBVS(gain=gain, L_from="current", stop_error=_NEVER, warn_margin=False)
                    step = law(s_pose, FeatureSet((PoseFeature.desired("cdTc"),)), cJq)
            else:  # hybrid 2.5D: rotation and depth ratio from the pose/homography, one image point
                cdR, ratio, j = _hybrid_geometry(model, meas, ref, camera, cTt, valid)
                if cdR is None:
                    lost = state.lost_steps + 1
                    return finish(
                        "lost" if lost <= cfg.hold_steps else "stop",
                        np.zeros(2),
                        new_state=replace(state, k=state.k + 1, lost_steps=lost, settled=0),
                    )
                Zs = _depths(model, None, K)
                Zj = float(Zs[j] * ratio)
                s = FeatureSet((Hybrid25DFeature.from_homography(*meas.values[j], cdR, ratio, Zj),))
                s_star = FeatureSet((Hybrid25DFeature.desired(*ref.values[j], float(Zs[j])),))
                law = Hybrid25D(gain=gain, L_from="current", stop_error=_NEVER, warn_margin=False)
                step = law(s, s_star, cJq)
    except ServoError:
        lost = state.lost_steps + 1
        return finish(
            "lost" if lost <= cfg.hold_steps else "stop",
            np.zeros(2),
            new_state=replace(state, k=state.k + 1, lost_steps=lost, settled=0),
        )
    q = np.asarray(step.q_dot, float)
    frac = float(valid.sum()) / max(int(ref.valid.sum()), 1)
    if cfg.features == "keypoints":
        # only a fraction of the reference keypoints is ever matched: enough inliers is "ok"
        frac = 1.0 if valid.sum() >= MIN_KEYPOINTS_OK else frac
    status = "ok" if frac >= 1.0 else "partial"
    if status == "partial":
        q = q * frac  # slow down while features are missing
    q, scale = cfg.robot.saturate(q)
    small = err_px < cfg.stop_px
    if cfg.scheme == "pbvs":  # PBVS stops on its own (task-space) error; pixels are a sanity bound
        small = small and pose_ok
    # a 2-DOF robot cannot remove every image error (a lateral offset is a local minimum of the
    # law): stopped within settle_px counts as converged too
    still = abs(q[0]) < cfg.still_v and abs(q[1]) < cfg.still_omega
    small = small or (err_px < cfg.settle_px and still)
    settled = state.settled + 1 if (status == "ok" and small) else 0
    converged = settled >= cfg.settle_steps
    new_state = StepState(state.k + 1, meas, 0, settled, state.q_dot0 if state.q_dot0 is not None else q, cTt)
    return finish(
        status, q, step, float(step.margin), float(step.error_norm), cTt, converged, step.mode, scale, new_state
    )


def _hybrid_geometry(model: FeatureModel, meas: Measurement, ref: Measurement, camera: Camera, cTt, valid):
    """(cdRc, Z/Z*, index of the servoed point) from the homography between reference and current points.

    The point is the valid one nearest to the centroid of the reference points. The rotation
    and the depth ratio come from the plane homography (normal from the model when known).
    """
    from vservo.vision import decompose_homography, estimate_homography

    ok = valid.copy()
    if ok.sum() < 4:
        return None, None, None
    G, inl = estimate_homography(ref.uv_px[ok], meas.uv_px[ok], 2.0)
    if G is None:
        return None, None, None
    c = np.nanmean(ref.values[ok], axis=0)
    idx = np.flatnonzero(ok)
    j = int(idx[np.argmin(np.linalg.norm(ref.values[idx] - c, axis=1))])
    hint = None
    if model.cdTt is not None:
        hint = model.cdTt[:3, 2]
    # Z/Z* of point j: Hn p* = (Z/Z*) p with Hn = K^-1 G K normalized to unit middle singular value
    Kc = camera.K
    Hn = np.linalg.inv(Kc) @ G @ Kc
    Hn /= np.linalg.svd(Hn, compute_uv=False)[1]
    if np.linalg.norm(Hn * np.sign(Hn[2, 2]) - np.eye(3)) < NEAR_IDENTITY_H:
        cRcd = np.eye(3)  # at the goal the decomposition is degenerate; the rotation is ~0 there
    else:
        sols = decompose_homography(G, camera, ref.uv_px[ok], hint)
        if sols:
            cRcd = sols[0].R
        elif cTt is not None and model.cdTt is not None:
            cRcd = cTt[:3, :3] @ model.cdTt[:3, :3].T  # from the PnP poses
        else:
            return None, None, None
    ps = np.array([*ref.values[j], 1.0])
    hp = Hn @ ps
    if hp[2] < 0:
        hp = -hp
    ratio = float(hp[2])
    if not ratio > 0:
        return None, None, None
    return cRcd.T, ratio, j
