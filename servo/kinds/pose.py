r"""The pose kinds: the schemes that servo on a pose built from the image (PBVS, 2½D), and IBVS.

A scheme turns a frame's measurement (of any feature kind) into a law step. IBVS servos on the
kind's own features; PBVS on the pose ``cdTc`` estimated by PnP (:class:`PoseFeature`); 2½D on
one image point, the depth ratio and the rotation from the plane homography
(:class:`Hybrid25DFeature`). Each is one object of the same small protocol (``name``,
``min_features``, ``needs_pose``, ``stop_px_bound``, :meth:`Scheme.step`), registered in
``vservo.servo.kinds.SCHEMES``.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np

from vservo.vision import Camera, Measurement, decompose_homography, estimate_homography, inv_T

from .._features import FeatureSet, Hybrid25DFeature, PoseFeature
from .._laws import IBVS, PBVS, Hybrid25D, PosturePBVS, ServoStep, robot_pose_error
from ._base import FeatureKind, Reference, point_depths

__all__ = ["HYBRID", "IBVS_SCHEME", "PBVS_SCHEME", "LawStep", "Scheme", "hybrid_geometry"]

#: the laws' own stop test is unused: the run's stop rules are decided on pixels and pose
_NEVER = 1e-300
#: |H - I| below which the current and reference views are taken as equal (2½D)
NEAR_IDENTITY_H = 2e-3
#: homography RANSAC threshold [px] (2½D): detected points are sub-pixel
HOMOGRAPHY_RANSAC_PX = 2.0


@dataclass(frozen=True, eq=False)
class LawStep:
    """A scheme's step: the law's :class:`ServoStep` (None: no step possible — hold) and, for
    PBVS, the estimated pose error of the robot ``(x, y, phi)`` [m, m, rad] (else None)."""

    step: ServoStep | None
    pose_error: tuple[float, float, float] | None = None


class Scheme:
    """Base of the schemes."""

    name: str = ""
    #: fewest features the scheme needs (PnP / homography need 4 points)
    min_features: int = 0
    #: the run ends on the pose test (PBVS), not on pixels
    needs_pose: bool = False
    #: pixel stop threshold imposed by the scheme (None: the kind's)
    stop_px_bound: float | None = None

    def step(self, kind: FeatureKind, meas, reference: Reference, cfg, cJq, valid, weights, cTt) -> LawStep:
        raise NotImplementedError


#: s* per reference: the desired features are a function of the reference alone, so each
#: frame reuses them (1000 keypoints: ~1 ms a frame); entries go with their reference
_DESIRED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _desired_features(kind: FeatureKind, reference: Reference) -> FeatureSet:
    got = _DESIRED.get(reference)
    if got is None or got[0] is not kind:
        got = (kind, kind.features(reference.measurement, kind.geometry(reference, desired=True)))
        _DESIRED[reference] = got
    return got[1]


class _IBVS(Scheme):
    name = "ibvs"

    def step(self, kind, meas, reference, cfg, cJq, valid, weights, cTt) -> LawStep:
        law = IBVS(gain=cfg.law_gain, L_from=cfg.L_from, stop_error=_NEVER, warn_margin=False)
        s = kind.features(meas, kind.geometry(reference, cTt), valid, weights)
        return LawStep(law(s, _desired_features(kind, reference), cJq))


class _PBVS(Scheme):
    name = "pbvs"
    min_features = 4
    needs_pose = True
    # PBVS stops on its pose test; pixels are only a sanity bound
    stop_px_bound = 1.0

    def step(self, kind, meas, reference, cfg, cJq, valid, weights, cTt) -> LawStep:
        model = reference.model
        if cTt is None or model.cdTt is None:
            return LawStep(None)
        cdTc = model.cdTt @ inv_T(cTt)
        x_r, y_r, phi_r = robot_pose_error(cdTc, cfg.rTc)
        s_pose = FeatureSet((PoseFeature.from_cdTc(cdTc),))
        if math.hypot(x_r, y_r) > cfg.pbvs_near_m:
            # far: the posture law corrects the lateral offset with a curved path
            g, k_, h = cfg.posture_gains
            law = PosturePBVS(rTc=cfg.rTc, gamma=g, k=k_, h=h, stop_error=_NEVER)
            return LawStep(law(s_pose, None, cJq), (x_r, y_r, phi_r))
        # near: the polar angles of the posture law are singular at the goal (pose noise swings
        # them by pi); the (t, theta u) law projected on (v, omega) is not
        pbvs = PBVS(gain=cfg.law_gain, L_from="current", stop_error=_NEVER, warn_margin=False)
        return LawStep(pbvs(s_pose, FeatureSet((PoseFeature.desired("cdTc"),)), cJq), (x_r, y_r, phi_r))


class _Hybrid(Scheme):
    name = "hybrid"
    min_features = 4

    def step(self, kind, meas, reference, cfg, cJq, valid, weights, cTt) -> LawStep:
        ref = reference.measurement
        cdR, ratio, j = hybrid_geometry(reference, meas, reference.camera, cTt, valid)
        if cdR is None:
            return LawStep(None)
        Zs = point_depths(reference.model, None, len(ref))
        Zj = float(Zs[j] * ratio)
        x, y = (float(v) for v in meas.values[j])
        xs, ys = (float(v) for v in ref.values[j])
        s = FeatureSet((Hybrid25DFeature.from_homography(x, y, cdR, ratio, Zj),))
        s_star = FeatureSet((Hybrid25DFeature.desired(xs, ys, float(Zs[j])),))
        law = Hybrid25D(gain=cfg.law_gain, L_from="current", stop_error=_NEVER, warn_margin=False)
        return LawStep(law(s, s_star, cJq))


def hybrid_geometry(reference: Reference, meas: Measurement, camera: Camera, cTt, valid):
    """(cdRc, Z/Z*, index of the servoed point) from the homography between reference and current points.

    The point is the valid one nearest to the centroid of the reference points. The rotation
    and the depth ratio come from the plane homography (normal from the model when known).
    """
    model, ref = reference.model, reference.measurement
    ok = valid.copy()
    if ok.sum() < 4:
        return None, None, None
    G, inl = estimate_homography(ref.uv_px[ok], meas.uv_px[ok], HOMOGRAPHY_RANSAC_PX)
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


IBVS_SCHEME = _IBVS()
PBVS_SCHEME = _PBVS()
HYBRID = _Hybrid()
