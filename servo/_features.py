r"""Visual features: value ``s``, interaction matrix ``L`` (K x 6, camera twist), error ``s - s*``.

All image quantities are in **normalized coordinates** ``x = X/Z, y = Y/Z`` of the camera frame
``c`` (OpenCV: x right, y down, z along the optical axis). The camera twist is
``v_c = (vx, vy, vz, wx, wy, wz)`` [m/s, rad/s] expressed in ``c``: the camera moves by
``wTc <- wTc @ exp_twist(v_c dt)`` and the scene is fixed, so :math:`\dot s = L v_c`.

Error convention: ``e = s - s*`` and the laws use ``v = -lambda L^+ e``.

Every interaction matrix here is checked in ``tests/servo`` against central finite
differences of the real projection under ``exp(eps e_i)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from vservo.vision import SE3, Camera, Mat, Vec, line_from_points, skew, thetau, wrap_angle

__all__ = [
    "Feature",
    "PointFeature",
    "LineFeature",
    "MomentFeature",
    "PoseFeature",
    "Hybrid25DFeature",
    "FeatureSet",
    "point_interaction",
    "thetau_interaction",
    "polygon_moments",
    "point_set_moments",
    "plane_inverse_depth",
    "MOMENT_COMPONENTS",
]


class Feature(Protocol):
    """What every feature provides (``dim`` may be a class or instance attribute)."""

    dim: int

    def value(self) -> Vec: ...  # s, (dim,)

    def interaction(self) -> Mat: ...  # L, (dim, 6), camera twist

    def error(self, desired) -> Vec: ...  # s - s*, angles wrapped


# ============================================================================ points
def point_interaction(x, y, Z, out=None) -> Mat:
    r"""Stacked interaction matrices of N image points, (2N, 6).

    .. math::
        L = \begin{bmatrix} -1/Z & 0 & x/Z & xy & -(1+x^2) & y \\
                             0 & -1/Z & y/Z & 1+y^2 & -xy & -x \end{bmatrix}

    Parameters
    ----------
    x, y : array_like, (N,)
        Normalized coordinates [-].
    Z : array_like, (N,)
        Depths [m] in the camera frame, > 0.
    out : ndarray, (2N, 6), optional
        Preallocated output.
    """
    x = np.asarray(x, dtype=float).reshape(-1)
    y = np.asarray(y, dtype=float).reshape(-1)
    iz = 1.0 / np.asarray(Z, dtype=float).reshape(-1)
    L = np.empty((2 * x.size, 6)) if out is None else out
    Lx, Ly = L[0::2], L[1::2]
    Lx[:, 0] = -iz
    Lx[:, 1] = 0.0
    Lx[:, 2] = x * iz
    Lx[:, 3] = x * y
    Lx[:, 4] = -(1.0 + x * x)
    Lx[:, 5] = y
    Ly[:, 0] = 0.0
    Ly[:, 1] = -iz
    Ly[:, 2] = y * iz
    Ly[:, 3] = 1.0 + y * y
    Ly[:, 4] = -Lx[:, 3]
    Ly[:, 5] = -x
    return L


@dataclass(frozen=True, slots=True)
class PointFeature:
    """Image point ``s = (x, y)`` in normalized coordinates, at depth ``Z`` [m] (camera frame).

    ``Z`` only enters the interaction matrix; pick the depth source (true, pose estimate,
    constant Z*, online estimate) when building the feature.
    """

    x: float
    y: float
    Z: float
    dim: ClassVar[int] = 2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.x) and math.isfinite(self.y)):
            raise ValueError(f"PointFeature: x, y must be finite, got ({self.x!r}, {self.y!r})")
        if not self.Z > 0:
            raise ValueError(f"PointFeature: depth Z must be > 0 m, got {self.Z!r}")

    @classmethod
    def from_pixels(cls, uv_px, camera: Camera, Z: float) -> PointFeature:
        """From a pixel (2,) through ``camera`` (undistorted), at depth ``Z`` [m]."""
        xy = camera.pixel_to_normalized(np.asarray(uv_px, dtype=float).reshape(1, 2))[0]
        return cls(float(xy[0]), float(xy[1]), float(Z))

    @classmethod
    def from_camera_point(cls, P_c) -> PointFeature:
        """From a 3D point in the camera frame (3,) [m] (true depth)."""
        X, Y, Z = (float(v) for v in np.asarray(P_c, dtype=float).reshape(3))
        if not Z > 0:
            raise ValueError(f"P_c: point must be in front of the camera (Z > 0), got Z={Z!r}")
        return cls(X / Z, Y / Z, Z)

    def value(self) -> Vec:
        return np.array([self.x, self.y])

    def interaction(self) -> Mat:
        return point_interaction([self.x], [self.y], [self.Z])

    def error(self, desired: PointFeature) -> Vec:
        return np.array([self.x - desired.x, self.y - desired.y])


# ============================================================================ lines
@dataclass(frozen=True, slots=True)
class LineFeature:
    r"""Image line ``s = (rho, theta)``, ``x cos(theta) + y sin(theta) = rho`` (normalized).

    The 3D line lies on a plane ``A X + B Y + C Z + D = 0`` (camera frame, metres) that does not
    contain the optical centre (``D != 0``). With
    :math:`\lambda_\rho = (A\rho\cos\theta + B\rho\sin\theta + C)/D` and
    :math:`\lambda_\theta = (A\sin\theta - B\cos\theta)/D` (Espiau, Chaumette & Rives 1992):

    .. math::
        L_\rho = [\lambda_\rho c, \lambda_\rho s, -\lambda_\rho\rho, (1+\rho^2)s, -(1+\rho^2)c, 0]

        L_\theta = [\lambda_\theta c, \lambda_\theta s, -\lambda_\theta\rho, -\rho c, -\rho s, -1]

    (c = cos θ, s = sin θ). Checked against finite differences with this sign of D.
    The θ error is wrapped to [-π, π).
    """

    rho: float
    theta: float
    A: float
    B: float
    C: float
    D: float
    dim: ClassVar[int] = 2

    def __post_init__(self) -> None:
        vals = (self.rho, self.theta, self.A, self.B, self.C, self.D)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"LineFeature: expected finite rho, theta, A, B, C, D, got {vals}")
        if abs(self.D) < 1e-12:
            raise ValueError("LineFeature: plane A X + B Y + C Z + D = 0 passes through the optical centre (D = 0)")

    @classmethod
    def from_points_on_plane(cls, P1_c, P2_c, plane) -> LineFeature:
        """Line through two 3D points (camera frame, in front of the camera) lying on
        ``plane = (A, B, C, D)``; oriented by the point order (:func:`vservo.vision.line_from_points`)."""
        P = np.asarray([P1_c, P2_c], dtype=float).reshape(2, 3)
        if not (P[:, 2] > 1e-12).all():
            raise ValueError("LineFeature.from_points_on_plane: expected points in front of the camera (Z > 0)")
        xy = P[:, :2] / P[:, 2:3]
        if np.linalg.norm(xy[1] - xy[0]) < 1e-12:
            raise ValueError("LineFeature.from_points_on_plane: the line projects to a point")
        r, t = line_from_points(xy[0], xy[1])
        rho, theta = float(r[0]), float(t[0])
        A, B, C, D = (float(v) for v in np.asarray(plane, dtype=float).reshape(4))
        return cls(rho, theta, A, B, C, D)

    def value(self) -> Vec:
        return np.array([self.rho, self.theta])

    def interaction(self) -> Mat:
        c, s, r = math.cos(self.theta), math.sin(self.theta), self.rho
        lr = (self.A * r * c + self.B * r * s + self.C) / self.D
        lt = (self.A * s - self.B * c) / self.D
        return np.array(
            [
                [lr * c, lr * s, -lr * r, (1 + r * r) * s, -(1 + r * r) * c, 0.0],
                [lt * c, lt * s, -lt * r, -r * c, -r * s, -1.0],
            ]
        )

    def error(self, desired: LineFeature) -> Vec:
        return np.array([self.rho - desired.rho, wrap_angle(self.theta - desired.theta)])


# ============================================================================ moments
_ORDER = 3  # raw moments up to order 3 are stored (order-2 features need order-3 moments in L)


def _binom(n, k):
    return math.comb(n, k)


def polygon_moments(xy, order: int = _ORDER) -> Mat:
    r"""Raw moments ``m[i, j] = ∬ x^i y^j dx dy`` of a simple polygon, for i + j <= order.

    Green's theorem (Steger 1996). The vertex order may be either way round: the result is
    for the enclosed region (positive area).

    Parameters
    ----------
    xy : array_like, (N, 2)
        Vertices in normalized coordinates, N >= 3.

    Returns
    -------
    m : ndarray, (order + 1, order + 1)
        ``m[i, j]``, zero where ``i + j > order``.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) < 3:
        raise ValueError(f"xy: a polygon needs >= 3 vertices, got {len(xy)}")
    x1, y1 = xy[:, 0], xy[:, 1]
    x0, y0 = np.roll(x1, 1), np.roll(y1, 1)
    cross = x0 * y1 - x1 * y0
    m = np.zeros((order + 1, order + 1))
    for p in range(order + 1):
        for q in range(order + 1 - p):
            acc = np.zeros_like(x1)
            for k in range(p + 1):
                for l in range(q + 1):
                    acc += (
                        _binom(k + l, l) * _binom(p + q - k - l, q - l) * x1**k * x0 ** (p - k) * y1**l * y0 ** (q - l)
                    )
            m[p, q] = float(np.sum(cross * acc)) / ((p + q + 2) * (p + q + 1) * _binom(p + q, p))
    if m[0, 0] < 0:
        m = -m
    return m


def point_set_moments(xy, order: int = _ORDER) -> Mat:
    """Discrete moments ``m[i, j] = sum_k x_k^i y_k^j`` of a point set (N, 2), i + j <= order."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    m = np.zeros((order + 1, order + 1))
    for i in range(order + 1):
        for j in range(order + 1 - i):
            m[i, j] = float(np.sum(xy[:, 0] ** i * xy[:, 1] ** j))
    return m


def plane_inverse_depth(plane) -> tuple[float, float, float]:
    r"""(A', B', C') with :math:`1/Z = A' x + B' y + C'` for ``plane``.

    ``plane`` (4,) is THE plane convention of vservo: ``(A, B, C, D)`` with
    :math:`A X + B Y + C Z + D = 0` for the points on it (camera frame, metres; ``D != 0``:
    the plane does not contain the optical centre). Then :math:`1/Z = -(A x + B y + C)/D`.
    """
    A, B, C, D = (float(v) for v in np.asarray(plane, dtype=float).reshape(4))
    if abs(D) < 1e-12:
        raise ValueError("plane_inverse_depth: plane passes through the optical centre (D = 0)")
    return -A / D, -B / D, -C / D


def _region_moment_interaction(m: Mat, A: float, B: float, C: float) -> dict:
    r"""Interaction rows (6,) of raw region moments m_ij, i + j <= 2 (Chaumette 2004, eq. 22)."""

    def g(i, j):
        return m[i, j] if i >= 0 and j >= 0 else 0.0

    out = {}
    for i in range(3):
        for j in range(3 - i):
            k = i + j + 3
            out[(i, j)] = np.array(
                [
                    -i * (A * g(i, j) + B * g(i - 1, j + 1) + C * g(i - 1, j)) - A * g(i, j),
                    -j * (A * g(i + 1, j - 1) + B * g(i, j) + C * g(i, j - 1)) - B * g(i, j),
                    k * (A * g(i + 1, j) + B * g(i, j + 1) + C * g(i, j)) - C * g(i, j),
                    k * g(i, j + 1) + j * g(i, j - 1),
                    -k * g(i + 1, j) - i * g(i - 1, j),
                    i * g(i - 1, j + 1) - j * g(i + 1, j - 1),
                ]
            )
    return out


def _point_set_moment_interaction(xy: Mat, Z) -> dict:
    """Interaction rows (6,) of discrete moments m_ij (i + j <= 2), chain rule on the points."""
    x, y = xy[:, 0], xy[:, 1]
    Lp = point_interaction(x, y, Z)
    Lx, Ly = Lp[0::2], Lp[1::2]
    out = {}
    for i in range(3):
        for j in range(3 - i):
            dx = i * x ** max(i - 1, 0) * y**j if i else np.zeros_like(x)
            dy = j * x**i * y ** max(j - 1, 0) if j else np.zeros_like(x)
            out[(i, j)] = dx @ Lx + dy @ Ly
    return out


MOMENT_COMPONENTS = ("a", "xg", "yg", "alpha", "an", "xn", "yn")


@dataclass(frozen=True, eq=False)
class MomentFeature:
    r"""Image-moment features of a region (or point set): any of ``MOMENT_COMPONENTS``.

    ``a`` area (m00), ``xg, yg`` centroid, ``alpha = ½ atan2(2 μ11, μ20 − μ02)`` orientation,
    and the normalized set ``an = Z* sqrt(a*/a)``, ``xn = an xg``, ``yn = an yg``
    (Tahri & Chaumette 2005), where ``a*`` is the desired area and ``Z*`` the desired depth.
    The raw-moment interaction rows follow Chaumette (2004) for a planar region with
    :math:`1/Z = A x + B y + C`; for a point set they are the sum of point interactions.
    Derived features use the exact chain rule. The α error is wrapped modulo π to [-π/2, π/2).

    Build with :meth:`from_polygon` or :meth:`from_points`.

    Attributes
    ----------
    m : ndarray, (4, 4)
        Raw moments ``m[i, j]`` (i + j <= 3).
    L_m : dict
        ``(i, j) -> (6,)`` interaction row of ``m_ij`` for i + j <= 2.
    components : tuple of str
        Which features, in order.
    a_star, Z_star : float
        Desired area [-] and depth [m] (only used by an, xn, yn).
    """

    m: Mat
    L_m: dict
    components: tuple[str, ...] = ("xn", "yn", "an", "alpha")
    a_star: float = 1.0
    Z_star: float = 1.0
    discrete: bool = False

    def __post_init__(self) -> None:
        bad = [c for c in self.components if c not in MOMENT_COMPONENTS]
        if bad or not self.components:
            raise ValueError(f"components: expected a non-empty subset of {MOMENT_COMPONENTS}, got {self.components!r}")
        if not self.m[0, 0] > 0:
            raise ValueError(f"MomentFeature: area m00 must be > 0, got {self.m[0, 0]!r}")
        if not (self.a_star > 0 and self.Z_star > 0):
            raise ValueError(f"MomentFeature: a_star and Z_star must be > 0, got {self.a_star!r}, {self.Z_star!r}")

    @property
    def dim(self) -> int:
        return len(self.components)

    @classmethod
    def from_polygon(
        cls, xy, plane_ABC, components=("xn", "yn", "an", "alpha"), a_star: float = 1.0, Z_star: float = 1.0
    ) -> MomentFeature:
        """Region bounded by the polygon ``xy`` (N, 2) on the plane ``1/Z = A x + B y + C``."""
        A, B, C = (float(v) for v in np.asarray(plane_ABC, dtype=float).reshape(3))
        m = polygon_moments(xy)
        return cls(m, _region_moment_interaction(m, A, B, C), tuple(components), float(a_star), float(Z_star))

    @classmethod
    def from_points(
        cls, xy, Z, components=("xn", "yn", "an", "alpha"), a_star: float = 1.0, Z_star: float = 1.0
    ) -> MomentFeature:
        """Discrete moments of a point set ``xy`` (N, 2) with depths ``Z`` (N,) [m]."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        m = point_set_moments(xy)
        return cls(m, _point_set_moment_interaction(xy, Z), tuple(components), float(a_star), float(Z_star), True)

    # --- all base quantities and their rows, in one pass
    def _all(self) -> dict:
        m, Lm = self.m, self.L_m
        a = m[0, 0]
        xg, yg = m[1, 0] / a, m[0, 1] / a
        La = Lm[(0, 0)]
        Lxg = (Lm[(1, 0)] - xg * La) / a
        Lyg = (Lm[(0, 1)] - yg * La) / a
        mu20 = m[2, 0] - a * xg * xg
        mu02 = m[0, 2] - a * yg * yg
        mu11 = m[1, 1] - a * xg * yg
        Lmu20 = Lm[(2, 0)] - 2 * xg * Lm[(1, 0)] + xg * xg * La
        Lmu02 = Lm[(0, 2)] - 2 * yg * Lm[(0, 1)] + yg * yg * La
        Lmu11 = Lm[(1, 1)] - yg * Lm[(1, 0)] - xg * Lm[(0, 1)] + xg * yg * La
        u, w = mu20 - mu02, 2 * mu11
        den = u * u + w * w
        alpha = 0.5 * math.atan2(w, u)
        Lalpha = 0.5 * (u * 2 * Lmu11 - w * (Lmu20 - Lmu02)) / den if den > 0 else np.full(6, np.nan)
        if self.discrete:  # a point set: m00 = N is constant, the "area" is mu20 + mu02
            a, La = mu20 / m[0, 0] + mu02 / m[0, 0], (Lmu20 + Lmu02) / m[0, 0]
        an = self.Z_star * math.sqrt(self.a_star / a)
        Lan = -an / (2 * a) * La
        return {
            "a": (a, La),
            "xg": (xg, Lxg),
            "yg": (yg, Lyg),
            "alpha": (alpha, Lalpha),
            "an": (an, Lan),
            "xn": (an * xg, xg * Lan + an * Lxg),
            "yn": (an * yg, yg * Lan + an * Lyg),
        }

    def value(self) -> Vec:
        q = self._all()
        return np.array([q[c][0] for c in self.components])

    def interaction(self) -> Mat:
        q = self._all()
        return np.array([q[c][1] for c in self.components])

    def error(self, desired: MomentFeature) -> Vec:
        if desired.components != self.components:
            raise ValueError(f"desired: components {desired.components} differ from {self.components}")
        e = self.value() - desired.value()
        for k, c in enumerate(self.components):
            if c == "alpha":
                e[k] = 0.5 * wrap_angle(2.0 * e[k])
        return e


# ============================================================================ 3D features
def thetau_interaction(tu) -> Mat:
    r"""Interaction (3, 3) of θu of ``cdRc`` w.r.t. the camera angular velocity (camera frame).

    .. math:: L_{\theta u} = I + \frac{\theta}{2}[u]_\times
              + \left(1 - \frac{\mathrm{sinc}\,\theta}{\mathrm{sinc}^2(\theta/2)}\right)[u]_\times^2

    (the inverse right Jacobian of SO(3)). The camera rotates by ``cdRc <- cdRc exp([w]x dt)``
    (body angular velocity), hence **+** θ/2: the often-quoted ``I - θ/2 [u]x`` is for the other
    composition side; finite differences decide (``tests/servo``). ``L_θu θu = θu`` either way.
    """
    tu = np.asarray(tu, dtype=float).reshape(3)
    th = float(np.linalg.norm(tu))
    if th < 1e-12:
        return np.eye(3)
    U = skew(tu / th)
    sinc = math.sin(th) / th
    sinc2 = math.sin(th / 2) / (th / 2)
    return np.eye(3) + 0.5 * th * U + (1.0 - sinc / (sinc2 * sinc2)) * (U @ U)


@dataclass(frozen=True, eq=False)
class PoseFeature:
    r"""3D features for PBVS: ``s = (t, θu)`` (6,), from an estimated pose.

    ``kind = "cdTc"``: ``t = cd_t_c`` (current camera origin in the desired camera frame),
    ``θu`` of ``cdRc``; desired ``s* = 0``.

    .. math:: L = \begin{bmatrix} {}^{c^*}R_c & 0 \\ 0 & L_{\theta u}\end{bmatrix}

    ``kind = "cTt"``: ``t = c_t_t`` (target origin in the current camera frame), ``θu`` of
    ``cdRc``; desired ``(cd_t_t, 0)``.

    .. math:: L = \begin{bmatrix} -I & [{}^c t_t]_\times \\ 0 & L_{\theta u}\end{bmatrix}

    Attributes
    ----------
    t : ndarray, (3,)  [m]
    tu : ndarray, (3,)  [rad], θ in [0, π]
    R : ndarray, (3, 3)
        ``cdRc`` (needed by the ``cdTc`` interaction).
    kind : {"cdTc", "cTt"}
    """

    t: Vec
    tu: Vec
    R: Mat
    kind: str = "cdTc"
    dim: ClassVar[int] = 6

    def __post_init__(self) -> None:
        if self.kind not in ("cdTc", "cTt"):
            raise ValueError(f"kind: expected 'cdTc' or 'cTt', got {self.kind!r}")
        object.__setattr__(self, "t", np.asarray(self.t, dtype=float).reshape(3))
        object.__setattr__(self, "tu", np.asarray(self.tu, dtype=float).reshape(3))
        object.__setattr__(self, "R", np.asarray(self.R, dtype=float).reshape(3, 3))

    @classmethod
    def from_cdTc(cls, cdTc: SE3) -> PoseFeature:
        """From the current camera pose in the desired camera frame (4, 4)."""
        cdTc = np.asarray(cdTc, dtype=float)
        return cls(cdTc[:3, 3].copy(), thetau(cdTc[:3, :3]), cdTc[:3, :3].copy(), "cdTc")

    @classmethod
    def from_cTt(cls, cTt: SE3, cdTt: SE3) -> PoseFeature:
        """From the target pose in the current (``cTt``) and desired (``cdTt``) camera frames."""
        cTt = np.asarray(cTt, dtype=float)
        cdTt = np.asarray(cdTt, dtype=float)
        cdRc = cdTt[:3, :3] @ cTt[:3, :3].T
        return cls(cTt[:3, 3].copy(), thetau(cdRc), cdRc, "cTt")

    @classmethod
    def desired(cls, kind: str = "cdTc", cdTt: SE3 | None = None) -> PoseFeature:
        """The goal feature: zeros for ``cdTc``; ``(cd_t_t, 0)`` for ``cTt``."""
        if kind == "cdTc":
            return cls(np.zeros(3), np.zeros(3), np.eye(3), "cdTc")
        if cdTt is None:
            raise ValueError("cdTt: required for kind='cTt'")
        return cls(np.asarray(cdTt, dtype=float)[:3, 3].copy(), np.zeros(3), np.eye(3), "cTt")

    def value(self) -> Vec:
        return np.concatenate([self.t, self.tu])

    def interaction(self) -> Mat:
        L = np.zeros((6, 6))
        if self.kind == "cdTc":
            L[:3, :3] = self.R
        else:
            L[:3, :3] = -np.eye(3)
            L[:3, 3:] = skew(self.t)
        L[3:, 3:] = thetau_interaction(self.tu)
        return L

    def error(self, desired: PoseFeature) -> Vec:
        if desired.kind != self.kind:
            raise ValueError(f"desired: kind {desired.kind!r} differs from {self.kind!r}")
        return self.value() - desired.value()


@dataclass(frozen=True, eq=False)
class Hybrid25DFeature:
    r"""2½-D features (Malis, Chaumette & Boudet 1999): ``s = (x, y, log(Z/Z*), θu)`` (6,).

    ``(x, y)`` one image point (normalized), ``Z_ratio = Z/Z*`` and ``θu`` of ``cdRc`` from the
    homography decomposition; ``Z`` [m] is the depth estimate used only in ``L``. Desired:
    ``(x*, y*, 0, 0)``.

    .. math::
        L = \begin{bmatrix} L_v & L_{v\omega} \\ 0 & L_{\theta u}\end{bmatrix},\quad
        L_v = \frac{1}{Z}\begin{bmatrix}-1&0&x\\0&-1&y\\0&0&-1\end{bmatrix},\quad
        L_{v\omega} = \begin{bmatrix} xy & -(1+x^2) & y\\ 1+y^2 & -xy & -x\\ -y & x & 0\end{bmatrix}
    """

    x: float
    y: float
    Z_ratio: float
    tu: Vec
    Z: float
    dim: ClassVar[int] = 6

    def __post_init__(self) -> None:
        if not (self.Z_ratio > 0 and self.Z > 0):
            raise ValueError(f"Hybrid25DFeature: Z_ratio and Z must be > 0, got {self.Z_ratio!r}, {self.Z!r}")
        object.__setattr__(self, "tu", np.asarray(self.tu, dtype=float).reshape(3))

    @classmethod
    def from_homography(cls, x: float, y: float, cdRc: Mat, Z_ratio: float, Z: float) -> Hybrid25DFeature:
        """From the rotation ``cdRc`` and ``Z/Z*`` given by a homography decomposition."""
        return cls(float(x), float(y), float(Z_ratio), thetau(cdRc), float(Z))

    @classmethod
    def desired(cls, x_star: float, y_star: float, Z_star: float) -> Hybrid25DFeature:
        return cls(float(x_star), float(y_star), 1.0, np.zeros(3), float(Z_star))

    def value(self) -> Vec:
        return np.concatenate([[self.x, self.y, math.log(self.Z_ratio)], self.tu])

    def interaction(self) -> Mat:
        x, y, iz = self.x, self.y, 1.0 / self.Z
        L = np.zeros((6, 6))
        L[:2] = point_interaction([x], [y], [self.Z])
        L[2] = [0.0, 0.0, -iz, -y, x, 0.0]
        L[3:, 3:] = thetau_interaction(self.tu)
        return L

    def error(self, desired: Hybrid25DFeature) -> Vec:
        return self.value() - desired.value()


# ============================================================================ feature set
@dataclass(frozen=True, eq=False)
class FeatureSet:
    """A stack of features with a validity mask and weights.

    Parameters
    ----------
    features : tuple of Feature
        Any mix of the features above.
    valid : tuple of bool, optional
        Per feature; invalid features are left out of ``value``/``interaction``/``error``
        (a feature counts if valid in both ``s`` and ``s*``). Default: all valid.
    weights : tuple of float or array, optional
        Per feature, a scalar or a (dim,) row scale applied to both the error and ``L``
        (e.g. ``(fx, fy)`` to work in pixels). Default: 1.
    """

    features: tuple
    # None means "all valid" / "unit weights"; __post_init__ replaces it with the tuple
    valid: tuple = None  # type: ignore[assignment]
    weights: tuple = None  # type: ignore[assignment]
    # the all-points fast path (set in __post_init__): (x, y, Z) per point and the row weights
    _pts: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    _wrows: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        feats = tuple(self.features)
        object.__setattr__(self, "features", feats)
        n = len(feats)
        valid = (True,) * n if self.valid is None else tuple(bool(v) for v in self.valid)
        if len(valid) != n:
            raise ValueError(f"valid: expected {n} flags, got {len(valid)}")
        object.__setattr__(self, "valid", valid)
        all_points = bool(feats) and all(type(f) is PointFeature for f in feats)
        wrows = None
        if self.weights is None:
            w = tuple(np.ones(f.dim) for f in feats)
        else:
            if len(self.weights) != n:
                raise ValueError(f"weights: expected {n} entries, got {len(self.weights)}")
            if all_points and all(type(wi) in (float, int) for wi in self.weights):
                # points with scalar weights (every point kind, each frame; 1000 keypoints): one
                # (N, 2) array, read-only, whose rows are the per-feature weights (same values)
                W = np.repeat(np.array(self.weights, dtype=float)[:, None], 2, axis=1)
                W.flags.writeable = False
                w, wrows = tuple(W), W.reshape(-1)
            else:
                w = tuple(
                    np.array(wi, dtype=float)
                    if np.shape(wi) == (f.dim,)
                    else np.broadcast_to(np.asarray(wi, dtype=float), (f.dim,)).copy()
                    for wi, f in zip(self.weights, feats)
                )
        object.__setattr__(self, "weights", w)
        # All points (the common case): (x, y, Z) and the row weights as arrays, so that the
        # stacked value/L/error are built in one vectorised step (same arithmetic, same bits).
        pts = None
        if all_points:
            pts = np.array([(f.x, f.y, f.Z) for f in feats])
            if wrows is None:
                wrows = np.concatenate(w)
        object.__setattr__(self, "_pts", pts)
        object.__setattr__(self, "_wrows", wrows)

    def _rows(self, mask) -> np.ndarray | None:
        """Row selector (2N,) for the point path, None when every feature is kept."""
        if all(mask):
            return None
        return np.repeat(np.asarray(mask, dtype=bool), 2)

    # ---------------------------------------------------------------- builders
    @classmethod
    def from_points(cls, xy, Z, valid=None, weights=None) -> FeatureSet:
        """Points from normalized coordinates ``xy`` (N, 2) and depths ``Z`` (N,) or scalar [m]."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        Z = np.broadcast_to(np.asarray(Z, dtype=float), (len(xy),))
        # tolist(): Python floats without a numpy scalar per element (the same doubles)
        return cls(tuple(PointFeature(a, b, z) for (a, b), z in zip(xy.tolist(), Z.tolist())), valid, weights)

    @classmethod
    def from_lines(cls, rho_theta, planes, valid=None, weights=None) -> FeatureSet:
        """Lines from ``rho_theta`` (N, 2) and their planes ``(A, B, C, D)`` (N, 4), camera frame."""
        rt = np.asarray(rho_theta, dtype=float).reshape(-1, 2)
        pl = np.asarray(planes, dtype=float).reshape(-1, 4)
        if len(pl) != len(rt):
            raise ValueError(f"planes: expected {len(rt)} rows, got {len(pl)}")
        return cls(tuple(LineFeature(r, t, *p) for (r, t), p in zip(rt, pl)), valid, weights)

    @classmethod
    def from_moments(
        cls,
        xy,
        plane_ABC=None,
        Z=None,
        components=("xn", "yn", "an", "alpha"),
        a_star: float = 1.0,
        Z_star: float = 1.0,
    ) -> FeatureSet:
        """Moment features of a polygon (``plane_ABC`` given) or point set (``Z`` given)."""
        if (plane_ABC is None) == (Z is None):
            raise ValueError("from_moments: give exactly one of plane_ABC (polygon) or Z (point set)")
        if plane_ABC is not None:
            f = MomentFeature.from_polygon(xy, plane_ABC, components, a_star, Z_star)
        else:
            f = MomentFeature.from_points(xy, Z, components, a_star, Z_star)
        return cls((f,))

    def __add__(self, other: FeatureSet) -> FeatureSet:
        return FeatureSet(self.features + other.features, self.valid + other.valid, self.weights + other.weights)

    def with_valid(self, valid) -> FeatureSet:
        return FeatureSet(self.features, tuple(valid), self.weights)

    def with_weights(self, weights) -> FeatureSet:
        return FeatureSet(self.features, self.valid, tuple(weights))

    # ---------------------------------------------------------------- stacking
    def __len__(self) -> int:
        return len(self.features)

    @property
    def dim(self) -> int:
        """Rows over the valid features."""
        return sum(f.dim for f, ok in zip(self.features, self.valid) if ok)

    def _mask(self, other=None) -> tuple:
        if other is None:
            return self.valid
        if len(other) != len(self):
            raise ValueError(f"desired: expected {len(self)} features, got {len(other)}")
        return tuple(a and b for a, b in zip(self.valid, other.valid))

    def value(self, mask=None) -> Vec:
        """Stacked weighted ``s`` (K,) over valid features (or over ``mask``)."""
        mask = self.valid if mask is None else mask
        if self._pts is not None:
            v = self._wrows * self._pts[:, :2].reshape(-1)
            rows = self._rows(mask)
            return v if rows is None else v[rows]
        parts = [w * f.value() for f, w, ok in zip(self.features, self.weights, mask) if ok]
        return np.concatenate(parts) if parts else np.zeros(0)

    def interaction(self, mask=None) -> Mat:
        """Stacked weighted ``L`` (K, 6)."""
        mask = self.valid if mask is None else mask
        P, wr = self._pts, self._wrows
        if P is not None and wr is not None:
            L = wr[:, None] * point_interaction(P[:, 0], P[:, 1], P[:, 2])
            rows = self._rows(mask)
            return L if rows is None else L[rows]
        parts = [w[:, None] * f.interaction() for f, w, ok in zip(self.features, self.weights, mask) if ok]
        return np.vstack(parts) if parts else np.zeros((0, 6))

    def error(self, desired: FeatureSet, mask=None) -> Vec:
        """Stacked weighted ``s - s*`` (K,), angles wrapped, over features valid in both."""
        mask = self._mask(desired) if mask is None else mask
        if self._pts is not None and desired._pts is not None and len(desired) == len(self):
            e = self._wrows * (self._pts[:, :2] - desired._pts[:, :2]).reshape(-1)
            rows = self._rows(mask)
            return e if rows is None else e[rows]
        parts = [w * f.error(d) for f, d, w, ok in zip(self.features, desired.features, self.weights, mask) if ok]
        return np.concatenate(parts) if parts else np.zeros(0)

    def joint_mask(self, desired: FeatureSet) -> tuple:
        """Features valid in both ``self`` and ``desired``."""
        return self._mask(desired)
