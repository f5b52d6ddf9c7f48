r"""Ideal-feature servoing simulation: exact projection of 3D target points, no rendering.

The configuration mirrors the ``vservo sim`` TOML (CLI.md; those keys are a contract) and adds
optional keys. :func:`load_sim_config` reads a TOML file or a dict and raises ``ValueError``
naming the key at fault; :func:`simulate` runs the loop and returns a :class:`SimResult`.

Extra keys (all optional):

- ``seed`` (int, 0): noise seed, echoed in the result.
- ``noise_px`` (float, 0): std of Gaussian pixel noise added to every measurement (not to s*).
- ``focal_error`` (float, 0): the controller believes ``f = (1 + focal_error) f_true``
  (both s and s* are measured through the wrong intrinsics).
- ``mu`` (float, 0): continuous-start rate [1/s].
- ``max_linear``, ``max_angular``: free-camera speed limits [m/s], [rad/s].
- ``border_px`` (float, 0): a point closer than this to the border counts as lost.
- ``stop_on_lost`` (bool, true): end the run (not converged) when a point is lost.
- ``retreat_factor`` (float, 10): end the run (``reason = "retreat"``) when the camera is
  farther from the target centroid than this times its start/goal distance.
- ``[target] plane_normal``: not needed (the plane is fitted to the points).
- ``[start]``/``[goal]``: ``wTc``, or ``position`` + ``rotvec`` (rad) / ``rotvec_deg``; for the
  unicycle ``x``, ``y``, ``phi_deg`` (and ``pan_deg``).
- ``[mount]`` (unicycle): ``offset`` [m] (robot frame), ``tilt_deg`` (down), ``yaw_deg``.
- ``features = "moments"`` controls (xn, yn, an, alpha): 4 of 6 DOF, and alpha is undefined
  for a target with 4-fold symmetry (a square): use an irregular polygon; convergence is then
  in feature space, the pose error is reported as is.
- ``[unicycle]``: ``wheel_radius``, ``wheel_base`` [m], ``max_wheel_speed`` [rad/s], ``pan``
  (bool), ``max_pan_rate`` [rad/s].
- ``features = "ellipse" | "segments" | "polar" | "vanishing" | "points3d" | "depth" |
  "luminance"``: see :mod:`._sim_more` (``target.radius``, ``segment_form``,
  ``target.texture`` and the ``[luminance]`` table). For ``luminance``, ``final_error_norm`` is
  the RMS intensity error [grey levels] and ``stop_error`` is replaced by ``luminance.stop_rms``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vservo.control import CameraMount, DiffDrive
from vservo.vision import (
    SE3,
    Camera,
    Measurement,
    as_pose,
    inv_T,
    line_from_points,
    make_T,
    pose_from_points,
    thetau,
    thetau_to_R,
)

from ._errors import ServoError, SingularInteraction
from ._fast import FastPointIBVS
from ._features import FeatureSet, Hybrid25DFeature, MomentFeature, PoseFeature
from ._laws import IBVS, PBVS, AdaptiveGain, Hybrid25D
from ._robots import FreeCamera, camera_jacobian
from ._sim_more import SIM_KINDS
from .kinds import DOTS, LINES, Depth

__all__ = ["SimConfig", "SimResult", "load_sim_config", "simulate", "FEATURE_KINDS"]

FEATURE_KINDS = ("points", "lines", "moments", "pbvs", "hybrid") + tuple(SIM_KINDS)


@dataclass(frozen=True, eq=False)
class SimConfig:
    """A validated simulation configuration (see the module docstring for the keys)."""

    camera: Camera
    points_w: np.ndarray
    start: np.ndarray  # wTc (4, 4) for "camera", q for "unicycle"
    goal: np.ndarray
    robot: str = "camera"
    dt: float = 1.0
    gain: float | AdaptiveGain = 0.08
    interaction: str = "current"
    depth: str | float = "true"
    max_steps: int = 500
    stop_error: float = 1e-3
    features: str = "points"
    units: str = "normalized"
    seed: int = 0
    noise_px: float = 0.0
    focal_error: float = 0.0
    mu: float = 0.0
    max_linear: float = math.inf
    max_angular: float = math.inf
    border_px: float = 0.0
    stop_on_lost: bool = True
    retreat_factor: float = 10.0
    unicycle: DiffDrive | None = None
    extra: dict | None = None  # what the kinds of _sim_more need (circle, texture, law, ...)


@dataclass(frozen=True, eq=False)
class SimResult:
    """Outcome of :func:`simulate`; ``to_dict()`` gives the ``vservo sim --json`` object."""

    converged: bool
    steps: int
    reason: str
    final_error_norm: float
    final_position_error_m: float
    final_rotation_error_rad: float
    seed: int
    history: dict
    min_margin: float
    max_wheel_speed: float
    points_always_in_view: bool

    def to_dict(self) -> dict:
        return {
            "converged": self.converged,
            "steps": self.steps,
            "reason": self.reason,
            "final_error_norm": self.final_error_norm,
            "final_position_error_m": self.final_position_error_m,
            "final_rotation_error_rad": self.final_rotation_error_rad,
            "seed": self.seed,
            "min_margin": self.min_margin,
            "max_wheel_speed": self.max_wheel_speed,
            "points_always_in_view": self.points_always_in_view,
            "history": self.history,
        }


# ------------------------------------------------------------------------ config loading
def _bad(key: str, expected: str, got) -> ValueError:
    return ValueError(f"config key '{key}': expected {expected}, got {got!r}")


def _num(doc, key, default=None, *, positive=False, nonneg=False, name=None):
    name = name or key
    if key not in doc:
        if default is None:
            raise ValueError(f"config key '{name}': missing")
        return default
    v = doc[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _bad(name, "a finite number", v)
    if positive and not v > 0:
        raise _bad(name, "a number > 0", v)
    if nonneg and v < 0:
        raise _bad(name, "a number >= 0", v)
    return float(v)


def _matrix(v, shape, name):
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise _bad(name, f"a numeric array of shape {shape}", v) from None
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise _bad(name, f"a finite array of shape {shape}", v)
    return a


def _camera_pose(doc, name) -> SE3:
    if not isinstance(doc, dict):
        raise _bad(name, "a table", doc)
    if "wTc" in doc:
        try:
            return as_pose(_matrix(doc["wTc"], (4, 4), f"{name}.wTc"), f"config key '{name}.wTc'")
        except ValueError as exc:
            raise ValueError(str(exc)) from None
    if "position" in doc:
        p = _matrix(doc["position"], (3,), f"{name}.position")
        if "rotvec" in doc:
            r = _matrix(doc["rotvec"], (3,), f"{name}.rotvec")
        elif "rotvec_deg" in doc:
            r = np.radians(_matrix(doc["rotvec_deg"], (3,), f"{name}.rotvec_deg"))
        else:
            r = np.zeros(3)
        return make_T(thetau_to_R(r), p)
    raise ValueError(f"config key '{name}.wTc': missing (or give '{name}.position' and '{name}.rotvec')")


def _robot_q(doc, name, pan: bool) -> np.ndarray:
    if not isinstance(doc, dict):
        raise _bad(name, "a table", doc)
    q = [
        _num(doc, "x", name=f"{name}.x"),
        _num(doc, "y", name=f"{name}.y"),
        math.radians(_num(doc, "phi_deg", 0.0, name=f"{name}.phi_deg")),
    ]
    if pan:
        q.append(math.radians(_num(doc, "pan_deg", 0.0, name=f"{name}.pan_deg")))
    return np.array(q)


def load_sim_config(source) -> SimConfig:
    """Read a ``vservo sim`` configuration from a TOML path or a dict.

    Raises ``ValueError`` whose message names the key: ``config key 'gain': expected ...``.
    """
    if isinstance(source, (str, Path)):
        path = Path(source)
        if not path.is_file():
            raise ValueError(f"--config: file not found: {path}")
        try:
            doc = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"--config: {path}: not valid TOML ({exc})") from None
    else:
        doc = dict(source)
    known = {
        "robot",
        "dt",
        "gain",
        "interaction",
        "depth",
        "max_steps",
        "stop_error",
        "features",
        "units",
        "camera",
        "target",
        "start",
        "goal",
        "seed",
        "noise_px",
        "focal_error",
        "mu",
        "max_linear",
        "max_angular",
        "border_px",
        "stop_on_lost",
        "retreat_factor",
        "mount",
        "unicycle",
        "segment_form",
        "luminance",
    }
    unknown = sorted(set(doc) - known)
    if unknown:
        raise ValueError(f"config key '{unknown[0]}': unknown key (known: {', '.join(sorted(known))})")
    robot = doc.get("robot", "camera")
    if robot not in ("camera", "unicycle"):
        raise _bad("robot", "'camera' or 'unicycle'", robot)
    g = doc.get("gain", 0.08)
    if isinstance(g, list):
        if len(g) != 3:
            raise _bad("gain", "a number or [l0, linf, slope]", g)
        try:
            gain = AdaptiveGain(*(float(v) for v in g))
        except (TypeError, ValueError):
            raise _bad("gain", "[l0, linf, slope] with l0 > linf > 0 and slope > 0", g) from None
    else:
        gain = _num(doc, "gain", 0.08, positive=True)
    interaction = doc.get("interaction", "current")
    if interaction not in ("current", "desired", "mean", "mean_pinv"):
        raise _bad("interaction", "'current', 'desired', 'mean' or 'mean_pinv'", interaction)
    depth = doc.get("depth", "true")
    if depth != "true":
        depth = _num(doc, "depth", positive=True)
    max_steps = doc.get("max_steps", 500)
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise _bad("max_steps", "an integer >= 1", max_steps)
    features = doc.get("features", "points")
    if features not in FEATURE_KINDS:
        raise _bad("features", "one of " + ", ".join(repr(k) for k in FEATURE_KINDS), features)
    units = doc.get("units", "normalized")
    if units not in ("normalized", "pixels"):
        raise _bad("units", "'normalized' or 'pixels'", units)
    if units == "pixels" and features != "points":
        raise _bad("units", "'normalized' (pixels are supported for features = 'points' only)", units)
    cam = doc.get("camera")
    if not isinstance(cam, dict):
        raise ValueError("config key 'camera': missing (a table with fx, fy, cx, cy, width, height)")
    try:
        camera = Camera(
            _num(cam, "fx", name="camera.fx"),
            _num(cam, "fy", name="camera.fy"),
            _num(cam, "cx", name="camera.cx"),
            _num(cam, "cy", name="camera.cy"),
            int(_num(cam, "width", name="camera.width")),
            int(_num(cam, "height", name="camera.height")),
        )
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith("config key") else f"config key 'camera': {msg}") from None
    tgt = doc.get("target")
    if not isinstance(tgt, dict) or "points" not in tgt:
        raise ValueError("config key 'target.points': missing (a list of [x, y, z] world points)")
    pts = np.asarray(tgt["points"], dtype=float) if isinstance(tgt["points"], list) else None
    if pts is None or pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1 or not np.all(np.isfinite(pts)):
        raise _bad("target.points", "a list of [x, y, z] (metres)", tgt["points"])
    need = {
        "points": 3,
        "lines": 3,
        "moments": 3,
        "pbvs": 4,
        "hybrid": 4,
        **{k.name: k.need for k in SIM_KINDS.values()},
    }[features]
    if len(pts) < need:
        raise _bad("target.points", f">= {need} points for features = {features!r}", tgt["points"])
    if features in ("lines", "moments", "hybrid", "pbvs") and len(pts) >= 3:
        c = pts.mean(axis=0)
        sv = np.linalg.svd(pts - c, compute_uv=False)
        if sv[-1] > 1e-9 * max(sv[0], 1e-12) and features in ("lines", "moments", "hybrid"):
            raise _bad("target.points", f"coplanar points for features = {features!r}", tgt["points"])
    sk = SIM_KINDS.get(features)
    base = path.parent if isinstance(source, (str, Path)) else None
    extra = sk.options(doc, tgt, pts, base) if sk is not None else {}
    unicycle = None
    if robot == "unicycle":
        mnt = doc.get("mount", {})
        if not isinstance(mnt, dict):
            raise _bad("mount", "a table", mnt)
        offset = _matrix(mnt.get("offset", [0.0, 0.0, 0.3]), (3,), "mount.offset")
        mount = CameraMount(
            tuple(offset),
            math.radians(_num(mnt, "tilt_deg", 0.0, name="mount.tilt_deg")),
            math.radians(_num(mnt, "yaw_deg", 0.0, name="mount.yaw_deg")),
        )
        uni = doc.get("unicycle", {})
        if not isinstance(uni, dict):
            raise _bad("unicycle", "a table", uni)
        pan = uni.get("pan", False)
        if not isinstance(pan, bool):
            raise _bad("unicycle.pan", "true or false", pan)
        unicycle = DiffDrive(
            r=_num(uni, "wheel_radius", 0.05, positive=True, name="unicycle.wheel_radius"),
            b=_num(uni, "wheel_base", 0.3, positive=True, name="unicycle.wheel_base"),
            omega_wheel_max=_num(uni, "max_wheel_speed", 10.0, positive=True, name="unicycle.max_wheel_speed"),
            mount=mount,
            pan_joint=pan,
            pan_rate_max=_num(uni, "max_pan_rate", 1.0, positive=True, name="unicycle.max_pan_rate"),
        )
        if "start" not in doc or "goal" not in doc:
            raise ValueError(f"config key '{'start' if 'start' not in doc else 'goal'}': missing")
        start, goal = _robot_q(doc["start"], "start", pan), _robot_q(doc["goal"], "goal", pan)
    else:
        for key in ("start", "goal"):
            if key not in doc:
                raise ValueError(f"config key '{key}': missing (a table with wTc)")
        start, goal = _camera_pose(doc["start"], "start"), _camera_pose(doc["goal"], "goal")
    seed = doc.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise _bad("seed", "an integer", seed)
    sol = doc.get("stop_on_lost", True)
    if not isinstance(sol, bool):
        raise _bad("stop_on_lost", "true or false", sol)
    return SimConfig(
        camera=camera,
        points_w=pts,
        start=start,
        goal=goal,
        robot=robot,
        dt=_num(doc, "dt", 1.0, positive=True),
        gain=gain,
        interaction=interaction,
        depth=depth,
        max_steps=max_steps,
        stop_error=_num(doc, "stop_error", 1e-3, positive=True),
        features=features,
        units=units,
        seed=seed,
        noise_px=_num(doc, "noise_px", 0.0, nonneg=True),
        focal_error=_num(doc, "focal_error", 0.0),
        mu=_num(doc, "mu", 0.0, nonneg=True),
        max_linear=_num(doc, "max_linear", math.inf, positive=True) if "max_linear" in doc else math.inf,
        max_angular=_num(doc, "max_angular", math.inf, positive=True) if "max_angular" in doc else math.inf,
        border_px=_num(doc, "border_px", 0.0, nonneg=True),
        stop_on_lost=sol,
        retreat_factor=_num(doc, "retreat_factor", 10.0, positive=True),
        unicycle=unicycle,
        extra=extra,
    )


# ------------------------------------------------------------------------ measurement
class _Measurer:
    """Turns a camera pose into a FeatureSet, as the real pipeline would (pixels -> features)."""

    def __init__(self, cfg: SimConfig, rng: np.random.Generator):
        self.cfg, self.rng = cfg, rng
        cam = cfg.camera
        k = 1.0 + cfg.focal_error
        self.assumed = Camera(cam.fx * k, cam.fy * k, cam.cx, cam.cy, cam.width, cam.height)
        P = cfg.points_w
        self.centroid_w = P.mean(axis=0)
        if len(P) >= 3:
            _, _, Vt = np.linalg.svd(P - self.centroid_w)
            self.normal_w = Vt[-1]
            sv = np.linalg.svd(P - self.centroid_w, compute_uv=False)
            self.coplanar = bool(sv[-1] <= 1e-9 * max(sv[0], 1e-12))
        else:
            self.coplanar = False
            self.normal_w = np.array([0.0, 0.0, 1.0])
        self.exact_pose = cfg.noise_px == 0 and cfg.focal_error == 0
        self.goal_wTc = None
        self.goal_cTt: np.ndarray | None = None
        self.goal_moments: tuple[float, float] = (1.0, 1.0)
        self._last_cTw: np.ndarray | None = None
        self.goal_depths: np.ndarray | None = None  # Z* per point (features = "depth")

    def pixels(self, wTc, noisy: bool):
        P_c = (self.cfg.points_w - wTc[:3, 3]) @ wTc[:3, :3]
        uv, Z = self.cfg.camera.project(P_c)
        if noisy and self.cfg.noise_px > 0:
            uv = uv + self.rng.normal(0.0, self.cfg.noise_px, uv.shape)
        return P_c, uv, Z

    def pose_cTt(self, wTc, uv):
        """Target (= world) pose in the camera: exact, or PnP on the measured pixels."""
        if self.exact_pose:
            return inv_T(wTc)
        # THE pose from points (vision.pose_from_points), in the target's own plane frame (z = 0
        # when coplanar); the previous pose, when there is one, resolves the planar ambiguity
        P = self.cfg.points_w
        c = P.mean(axis=0)
        _, _, Vt = np.linalg.svd(P - c)
        wTf = np.eye(4)
        wTf[:3, :3] = Vt.T if np.linalg.det(Vt.T) > 0 else Vt.T @ np.diag([1, 1, -1])
        wTf[:3, 3] = c
        P_f = (P - c) @ wTf[:3, :3]
        if self.coplanar:
            P_f[:, 2] = 0.0
        prior = None if self._last_cTw is None else self._last_cTw @ wTf
        sol = pose_from_points(P_f, uv, self.assumed, prior)
        if sol is None:
            raise ServoError("pose estimation (vision.pose_from_points) failed")
        cTw = sol.cTt @ inv_T(wTf)
        self._last_cTw = cTw
        return cTw

    def features(self, wTc, noisy=True, goal=None) -> FeatureSet:
        cfg = self.cfg
        P_c, uv, Ztrue = self.pixels(wTc, noisy)
        xy = self.assumed.pixel_to_normalized(uv)
        kind = cfg.features
        sk = SIM_KINDS.get(kind)
        if sk is not None and sk.features is not None:
            return sk.features(self, wTc, noisy)
        const = None if cfg.depth == "true" else float(cfg.depth)
        if kind == "points":
            # THE Measurement -> FeatureSet builder of the pipeline's point kinds
            Z = Ztrue if const is None else np.full(len(xy), const)
            w = None
            if cfg.units == "pixels":
                w = [np.array([self.assumed.fx, self.assumed.fy])] * len(xy)
            return DOTS.features(_measurement("points", xy, uv), Depth(Z=Z), weights=w)
        cTw_true = inv_T(wTc)
        # target plane n.P = d in the camera frame
        if const is None:
            n_c = cTw_true[:3, :3] @ self.normal_w
            d = float(n_c @ (cTw_true[:3, :3] @ self.centroid_w + cTw_true[:3, 3]))
        else:
            n_c, d = np.array([0.0, 0.0, 1.0]), const
        if kind == "lines":
            rho, theta = line_from_points(xy, np.roll(xy, -1, axis=0))  # the polygon's edges, in order
            planes = np.tile(np.append(n_c, -d), (len(xy), 1))
            meas = _measurement("lines", np.column_stack([rho, theta]), uv)
            return LINES.features(meas, Depth(planes=planes))
        if kind == "moments":
            ABC = n_c / d
            a_star, Z_star = (1.0, 1.0) if goal is None else goal
            return FeatureSet((MomentFeature.from_polygon(xy, ABC, ("xn", "yn", "an", "alpha"), a_star, Z_star),))
        cTt = self.pose_cTt(wTc, uv)
        cdTt = self.goal_cTt
        assert cdTt is not None  # set by _desired for the pose kinds
        if kind == "pbvs":
            return FeatureSet((PoseFeature.from_cdTc(cdTt @ inv_T(cTt)),))
        # hybrid: the target centroid (virtual point), Z/Z* and cdRc
        Pc = cTt[:3, :3] @ self.centroid_w + cTt[:3, 3]
        Pcd = cdTt[:3, :3] @ self.centroid_w + cdTt[:3, 3]
        x, y = Pc[0] / Pc[2], Pc[1] / Pc[2]
        if noisy and cfg.noise_px > 0:
            x += self.rng.normal(0.0, cfg.noise_px / self.assumed.fx)
            y += self.rng.normal(0.0, cfg.noise_px / self.assumed.fy)
        Zest = Pc[2] if const is None else const
        return FeatureSet((Hybrid25DFeature.from_homography(x, y, cdTt[:3, :3] @ cTt[:3, :3].T, Pc[2] / Pcd[2], Zest),))


def _measurement(kind: str, values, uv) -> Measurement:
    """The ideal measurement of every feature (all valid), as a detector would report it."""
    K = len(values)
    return Measurement(
        kind=kind,
        ids=tuple(f"f{i}" for i in range(K)),
        values=values,
        uv_px=uv,
        valid=np.ones(K, bool),
        match=np.arange(K),
    )


def _desired(meas: _Measurer, goal_wTc) -> FeatureSet:
    cfg = meas.cfg
    _, uv, _ = meas.pixels(goal_wTc, noisy=False)
    if cfg.features in ("pbvs", "hybrid"):
        meas.goal_cTt = meas.pose_cTt(goal_wTc, uv)
        meas._last_cTw = None  # the goal's pose is no prior for the start's
    sk = SIM_KINDS.get(cfg.features)
    if sk is not None and sk.goal is not None:
        sk.goal(meas, goal_wTc, uv)
    if cfg.features == "moments":
        xy = meas.assumed.pixel_to_normalized(uv)
        a_star = MomentFeature.from_polygon(xy, (0.0, 0.0, 1.0), ("a",)).value()[0]
        cTw = inv_T(goal_wTc)
        Z_star = float(cTw[2, :3] @ meas.centroid_w + cTw[2, 3]) if cfg.depth == "true" else float(cfg.depth)
        meas.goal_moments = (a_star, Z_star)
        return meas.features(goal_wTc, noisy=False, goal=(a_star, Z_star))
    if cfg.features == "pbvs":
        return FeatureSet((PoseFeature.desired("cdTc"),))
    if cfg.features == "hybrid":
        cdTt = meas.goal_cTt
        assert cdTt is not None
        Pcd = cdTt[:3, :3] @ meas.centroid_w + cdTt[:3, 3]
        Zs = Pcd[2] if cfg.depth == "true" else float(cfg.depth)
        return FeatureSet((Hybrid25DFeature.desired(Pcd[0] / Pcd[2], Pcd[1] / Pcd[2], Zs),))
    return meas.features(goal_wTc, noisy=False)


def _norm3(a) -> float:
    """Euclidean norm of a short vector (np.linalg.norm's call overhead dominates the loop)."""
    return math.sqrt(float(np.dot(a, a)))


def _fast_law(cfg: SimConfig, meas: _Measurer, s_star: FeatureSet) -> FastPointIBVS | None:
    """The preallocated point law for the configurations where it is the same law, else None.

    Points, free camera, L̂ = current L, constant gain, no continuous start: then the general
    ``IBVS`` computes ``-λ L⁺ e`` (SVD) and ``FastPointIBVS`` the same least-squares solution
    by a Cholesky solve (tests check both give the same run); the margin of L̂ = L of full
    rank is exactly 1 (``L⁺L = I``). A rank-deficient L fails the Cholesky factorization and
    raises ``SingularInteraction`` as the SVD rank check does.
    """
    if not (
        cfg.features == "points"
        and cfg.robot == "camera"
        and cfg.interaction == "current"
        and cfg.mu == 0
        and not callable(cfg.gain)
        and len(s_star.features) >= 3
    ):
        return None
    w = (meas.assumed.fx, meas.assumed.fy) if cfg.units == "pixels" else (1.0, 1.0)
    return FastPointIBVS(len(s_star.features), float(cfg.gain), "current", weights=w)


def simulate(cfg: SimConfig, record: bool = True) -> SimResult:
    """Run the ideal-feature servo loop described by ``cfg``.

    Each step: project the target at the current camera pose, measure (noise, wrong
    intrinsics), build the features, run the law, saturate, integrate exactly. The run stops
    when the law's stop criterion holds (converged), a feature is lost (``reason="lost"``),
    the camera retreats too far (``"retreat"``), L̂ is singular (``"singular"``) or after
    ``max_steps`` (``"max_steps"``). With ``record=False`` the history keeps only
    ``error_norm`` (the other histories, which cost a rotation log per step, stay empty).
    """
    sk = SIM_KINDS.get(cfg.features)
    if sk is not None and sk.loop is not None:
        return sk.loop(cfg, record)
    rng = np.random.default_rng(cfg.seed)
    meas = _Measurer(cfg, rng)
    uni = cfg.unicycle
    robot: FreeCamera | DiffDrive
    if cfg.robot == "camera":
        robot = FreeCamera(cfg.max_linear, cfg.max_angular)
        pose_of = lambda st: st  # noqa: E731
    else:
        assert uni is not None  # load_sim_config builds it for robot = "unicycle"
        robot = uni
        pose_of = uni.camera_pose
    goal_wTc = pose_of(cfg.goal)
    s_star = _desired(meas, goal_wTc)
    if cfg.features == "moments":
        meas_features = lambda T: meas.features(T, True, meas.goal_moments)  # noqa: E731
    else:
        meas_features = lambda T: meas.features(T, True)  # noqa: E731
    Law = {"pbvs": PBVS, "hybrid": Hybrid25D}.get(cfg.features, IBVS)
    L_from: Any = cfg.interaction  # one of L_CHOICES, checked at load
    law = Law(gain=cfg.gain, L_from=L_from, stop_error=cfg.stop_error, mu=cfg.mu, warn_margin=False)
    d_ref = max(
        np.linalg.norm(pose_of(cfg.start)[:3, 3] - meas.centroid_w), np.linalg.norm(goal_wTc[:3, 3] - meas.centroid_w)
    )
    fast = _fast_law(cfg, meas, s_star)
    if fast is not None:
        xy_star = np.array([[f.x, f.y] for f in s_star.features])
        Z_const = None if cfg.depth == "true" else np.full(len(xy_star), float(cfg.depth))
    state = np.array(cfg.start, dtype=float)
    hist_e, hist_p, hist_m, hist_pe, hist_re = [], [], [], [], []
    inv_goal = inv_T(goal_wTc)
    reason, converged, steps = "max_steps", False, cfg.max_steps
    q_dot0 = None
    min_margin = math.inf
    max_wheel = 0.0
    in_view_all = True
    err = math.nan
    for k in range(cfg.max_steps + 1):
        wTc = pose_of(state)
        P_c = (cfg.points_w - wTc[:3, 3]) @ wTc[:3, :3]
        uv, Z = cfg.camera.project(P_c)
        lost = ~(Z > 1e-9) | ~cfg.camera.in_view(uv, cfg.border_px)
        if lost.any():
            in_view_all = False
            if cfg.stop_on_lost or (~(Z > 1e-9)).any():
                reason, steps = "lost", k
                break
        if _norm3(wTc[:3, 3] - meas.centroid_w) > cfg.retreat_factor * d_ref:
            reason, steps = "retreat", k
            break
        try:
            if fast is not None:
                # without noise the measured pixels are the ones just projected
                uv_m, Z_m = (uv, Z) if cfg.noise_px == 0 else meas.pixels(wTc, True)[1:]
                q_law = fast(meas.assumed.pixel_to_normalized(uv_m), Z_m if Z_const is None else Z_const, xy_star)
                err = math.sqrt(float(np.dot(fast.e, fast.e)))
                margin, q_cmd, done = 1.0, q_law, err < cfg.stop_error  # margin: see _fast_law
            else:
                s = meas_features(wTc)
                cJq = None if isinstance(robot, FreeCamera) else camera_jacobian(robot, state)
                step = law(s, s_star, cJq, t=k * cfg.dt, q_dot0=q_dot0)
                err, margin, q_law, q_cmd, done = (
                    step.error_norm,
                    step.margin,
                    step.q_dot_law,
                    step.q_dot,
                    step.converged,
                )
        except SingularInteraction:
            reason, steps = "singular", k
            break
        except ValueError:  # a feature became degenerate (e.g. a line through the centre)
            reason, steps = "degenerate", k
            break
        hist_e.append(err)  # always: a float a step (sweeps classify failures from it)
        if record:
            hist_p.append(wTc[:3, 3].copy())
            hist_m.append(margin)
            cdTc_k = inv_goal @ wTc
            hist_pe.append(_norm3(cdTc_k[:3, 3]))
            hist_re.append(_norm3(thetau(cdTc_k[:3, :3])))
        min_margin = min(min_margin, margin)
        if not math.isfinite(err):
            reason, steps = "diverged", k
            break
        if done:
            reason, steps, converged = "converged", k, True
            break
        if k == cfg.max_steps:
            break
        if q_dot0 is None:
            q_dot0 = q_law
        q, _ = robot.saturate(q_cmd)
        if isinstance(robot, DiffDrive):
            max_wheel = max(max_wheel, float(np.max(np.abs(robot.wheel_matrix() @ q))))
        state = robot.step(state, q, cfg.dt)
    wTc = pose_of(state)
    cdTc = inv_T(goal_wTc) @ wTc
    return SimResult(
        converged=converged,
        steps=int(steps),
        reason=reason,
        final_error_norm=float(err),
        final_position_error_m=float(np.linalg.norm(cdTc[:3, 3])),
        final_rotation_error_rad=float(np.linalg.norm(thetau(cdTc[:3, :3]))),
        seed=cfg.seed,
        history={
            "error_norm": hist_e,
            "camera_position": [p.tolist() for p in hist_p],
            "margin": hist_m,
            "position_error_m": hist_pe,
            "rotation_error_rad": hist_re,
        },
        min_margin=float(min_margin),
        max_wheel_speed=max_wheel,
        points_always_in_view=in_view_all,
    )
