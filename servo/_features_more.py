r"""More visual features (the reference library's set): ellipse, segment, polar point, vanishing
point, 3D point and depth. Luminance is in :mod:`._luminance`.

Same conventions as :mod:`._features`: normalized coordinates of the camera frame ``c``
(OpenCV), camera twist ``v_c = (vx, vy, vz, wx, wy, wz)`` with ``wTc <- wTc @ exp(v_c dt)``,
:math:`\dot s = L v_c`, error ``e = s - s*`` with angles wrapped. Every interaction matrix here
is checked against central finite differences of the projection (``tests/servo/test_features_more_fd.py``),
for the free camera and through the unicycle (+ pan) Jacobian.

References: Chaumette (2004) "Image moments: a general and useful set of features for visual
servoing" (ellipse = moments of the image of a disk); Chaumette & Hutchinson (2006) Part I
(polar point, 3D point, log Z/Z*); ViSP ``vpFeatureSegment`` (segment and its normalized form),
``vpFeatureVanishingPoint``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from vservo.vision import Mat, Vec, skew, wrap_angle

from ._features import _region_moment_interaction, plane_inverse_depth, point_interaction

__all__ = [
    "EllipseFeature",
    "SegmentFeature",
    "PolarPointFeature",
    "VanishingPointFeature",
    "Point3DFeature",
    "DepthFeature",
    "circle_conic",
    "ellipse_from_conic",
    "ellipse_moments",
    "vanishing_point_of_lines",
]


# ============================================================================ ellipse
def circle_conic(C_c, n_c, radius: float) -> Mat:
    r"""Image conic (3, 3) of a 3D circle: ``p^T Q p = 0`` for ``p = (x, y, 1)`` on its image.

    The circle has centre ``C_c`` (3,) [m] and unit normal ``n_c`` (3,) in the camera frame and
    radius ``radius`` [m]. A ray ``t p`` meets the circle's plane at ``t = d / (n.p)``
    (``d = n.C``); on the circle ``|t p - C|^2 = R^2``, so

    .. math:: Q = d^2 I - d\,(C n^T + n C^T) + (|C|^2 - R^2)\, n n^T
    """
    C = np.asarray(C_c, dtype=float).reshape(3)
    n = np.asarray(n_c, dtype=float).reshape(3)
    n = n / np.linalg.norm(n)
    d = float(n @ C)
    if abs(d) < 1e-12:
        raise ValueError("circle_conic: the circle's plane passes through the optical centre")
    return d * d * np.eye(3) - d * (np.outer(C, n) + np.outer(n, C)) + (C @ C - radius * radius) * np.outer(n, n)


def ellipse_from_conic(Q) -> tuple[float, float, float, float, float]:
    r"""``(x_g, y_g, n20, n11, n02)`` of the filled ellipse ``p^T Q p <= 0`` (normalized coordinates).

    With ``Q = [[M, b], [b^T, c]]``: centre ``x_g = -M^{-1} b``; the ellipse is
    ``(x - x_g)^T (M/k) (x - x_g) <= 1`` with ``k = b^T M^{-1} b - c``, and the normalized
    second-order central moments of a uniform ellipse are
    ``[[n20, n11], [n11, n02]] = (M/k)^{-1} / 4`` (``n_ij = mu_ij / a``).

    Raises ``ValueError`` if ``Q`` is not a real ellipse.
    """
    Q = np.asarray(Q, dtype=float).reshape(3, 3)
    Q = 0.5 * (Q + Q.T)
    M, b, c = Q[:2, :2], Q[:2, 2], Q[2, 2]
    if np.linalg.det(M) < 0 or M[0, 0] * M[1, 1] <= 0:
        raise ValueError("ellipse_from_conic: the conic is not an ellipse (the circle is not entirely in front)")
    if M[0, 0] < 0:  # sign of the conic is arbitrary: make M positive definite
        M, b, c = -M, -b, -c
    centre = -np.linalg.solve(M, b)
    k = float(b @ np.linalg.solve(M, b) - c)
    if not k > 0:
        raise ValueError("ellipse_from_conic: empty ellipse")
    S = np.linalg.inv(M / k) / 4.0
    return float(centre[0]), float(centre[1]), float(S[0, 0]), float(S[0, 1]), float(S[1, 1])


def ellipse_moments(xg: float, yg: float, n20: float, n11: float, n02: float, a: float = 1.0) -> Mat:
    r"""Raw moments ``m[i, j]`` (4, 4), i + j <= 3, of a filled ellipse of area ``a``.

    An ellipse is centrally symmetric, so its odd central moments vanish; the raw moments follow
    from the centre and ``mu_ij = a n_ij`` by the binomial expansion.
    """
    mu = np.zeros((4, 4))
    mu[0, 0] = a
    mu[2, 0], mu[1, 1], mu[0, 2] = a * n20, a * n11, a * n02
    m = np.zeros((4, 4))
    for i in range(4):
        for j in range(4 - i):
            m[i, j] = sum(
                math.comb(i, k) * math.comb(j, l) * xg ** (i - k) * yg ** (j - l) * mu[k, l]
                for k in range(i + 1)
                for l in range(j + 1)
            )
    return m


@dataclass(frozen=True, slots=True)
class EllipseFeature:
    r"""Ellipse ``s = (x_g, y_g, n20, n11, n02)``, the image of a planar circle or disk.

    ``n_ij = mu_ij / a`` are the normalized centred moments of the image region (area ``a``).
    The plane of the circle is ``1/Z = A x + B y + C``. The rows are the region-moment
    interaction of Chaumette (2004, eq. 22) carried through ``x_g = m10/a`` and
    ``n_ij = mu_ij / a`` by the exact chain rule, evaluated with the moments of an ideal ellipse
    (odd central moments zero), so the result does not depend on ``a``. Five
    features for 6 DOF: the rotation about the circle's normal is not observed.
    """

    xg: float
    yg: float
    n20: float
    n11: float
    n02: float
    A: float
    B: float
    C: float
    dim: ClassVar[int] = 5

    def __post_init__(self) -> None:
        vals = (self.xg, self.yg, self.n20, self.n11, self.n02, self.A, self.B, self.C)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"EllipseFeature: expected finite values, got {vals}")
        if not (self.n20 > 0 and self.n02 > 0 and self.n20 * self.n02 - self.n11**2 > 0):
            raise ValueError(
                f"EllipseFeature: (n20, n11, n02) must be positive definite, got {(self.n20, self.n11, self.n02)}"
            )

    @classmethod
    def from_circle(cls, C_c, n_c, radius: float) -> EllipseFeature:
        """Exact image of the circle (centre ``C_c``, normal ``n_c``, camera frame, radius [m])."""
        C = np.asarray(C_c, dtype=float).reshape(3)
        n = np.asarray(n_c, dtype=float).reshape(3)
        n = n / np.linalg.norm(n)
        return cls(*ellipse_from_conic(circle_conic(C, n, radius)), *plane_inverse_depth(np.append(n, -float(n @ C))))

    @classmethod
    def from_moments(cls, m, plane_ABC) -> EllipseFeature:
        """From the raw moments ``m[i, j]`` (i + j <= 2) of the region (e.g. ``Region.m``)."""
        m = np.asarray(m, dtype=float)
        a = m[0, 0]
        if not a > 0:
            raise ValueError(f"m: area m00 must be > 0, got {a!r}")
        xg, yg = m[1, 0] / a, m[0, 1] / a
        n20 = m[2, 0] / a - xg * xg
        n11 = m[1, 1] / a - xg * yg
        n02 = m[0, 2] / a - yg * yg
        A, B, C = (float(v) for v in np.asarray(plane_ABC, dtype=float).reshape(3))
        return cls(float(xg), float(yg), float(n20), float(n11), float(n02), A, B, C)

    def value(self) -> Vec:
        return np.array([self.xg, self.yg, self.n20, self.n11, self.n02])

    def interaction(self) -> Mat:
        m = ellipse_moments(self.xg, self.yg, self.n20, self.n11, self.n02)
        Lm = _region_moment_interaction(m, self.A, self.B, self.C)
        xg, yg = self.xg, self.yg
        La = Lm[(0, 0)]  # a = 1 here: every row below is divided by a = 1
        Lxg = Lm[(1, 0)] - xg * La
        Lyg = Lm[(0, 1)] - yg * La
        # n_ij = m_ij / a - (centroid products):  d(m_ij/a) = L_mij - (m_ij) L_a  for a = 1
        L20 = Lm[(2, 0)] - m[2, 0] * La - 2 * xg * Lxg
        L11 = Lm[(1, 1)] - m[1, 1] * La - yg * Lxg - xg * Lyg
        L02 = Lm[(0, 2)] - m[0, 2] * La - 2 * yg * Lyg
        return np.array([Lxg, Lyg, L20, L11, L02])

    def error(self, desired: EllipseFeature) -> Vec:
        return self.value() - desired.value()


# ============================================================================ segment
@dataclass(frozen=True, slots=True)
class SegmentFeature:
    r"""Segment of two image points: ``s = (x_c, y_c, l, α)`` or, normalized, ``(x_c/l, y_c/l, 1/l, α)``.

    ``(x_c, y_c)`` is the midpoint, ``l`` the length and ``α = atan2(y2 - y1, x2 - x1)`` the
    direction (normalized coordinates); the end points are at depths ``Z1``, ``Z2`` [m]. The rows
    follow from the two point interactions by the chain rule
    (:math:`\dot l = (\Delta x\,\Delta\dot x + \Delta y\,\Delta\dot y)/l`,
    :math:`\dot\alpha = (\Delta x\,\Delta\dot y - \Delta y\,\Delta\dot x)/l^2`).

    ``normalized=True`` is the decoupled form (ViSP ``vpFeatureSegment(normalized=true)``): for a
    segment of 3D length L parallel to the image at depth Z, ``1/l = Z/L`` is linear in the depth
    and ``x_c/l, y_c/l`` are the midpoint's metric coordinates scaled by 1/L, so the translation
    rows decouple from the rotation ones near a frontal pose. α is wrapped to [-π, π).
    """

    x1: float
    y1: float
    Z1: float
    x2: float
    y2: float
    Z2: float
    normalized: bool = False
    dim: ClassVar[int] = 4

    def __post_init__(self) -> None:
        if not (self.Z1 > 0 and self.Z2 > 0):
            raise ValueError(f"SegmentFeature: depths must be > 0 m, got {self.Z1!r}, {self.Z2!r}")
        if not math.hypot(self.x2 - self.x1, self.y2 - self.y1) > 1e-12:
            raise ValueError("SegmentFeature: the two end points coincide (zero length)")

    @classmethod
    def from_camera_points(cls, P1_c, P2_c, normalized: bool = False) -> SegmentFeature:
        """From the end points in the camera frame (3,) each [m] (true depths)."""
        P1 = np.asarray(P1_c, dtype=float).reshape(3)
        P2 = np.asarray(P2_c, dtype=float).reshape(3)
        if not (P1[2] > 0 and P2[2] > 0):
            raise ValueError(f"P1_c, P2_c: expected points in front of the camera, got Z = {P1[2]!r}, {P2[2]!r}")
        return cls(P1[0] / P1[2], P1[1] / P1[2], P1[2], P2[0] / P2[2], P2[1] / P2[2], P2[2], normalized)

    def _raw(self):
        dx, dy = self.x2 - self.x1, self.y2 - self.y1
        xc, yc = 0.5 * (self.x1 + self.x2), 0.5 * (self.y1 + self.y2)
        return xc, yc, math.hypot(dx, dy), math.atan2(dy, dx), dx, dy

    def value(self) -> Vec:
        xc, yc, l, al, _, _ = self._raw()
        if self.normalized:
            return np.array([xc / l, yc / l, 1.0 / l, al])
        return np.array([xc, yc, l, al])

    def interaction(self) -> Mat:
        xc, yc, l, _, dx, dy = self._raw()
        Lp = point_interaction([self.x1, self.x2], [self.y1, self.y2], [self.Z1, self.Z2])
        Lx1, Ly1, Lx2, Ly2 = Lp
        Lxc, Lyc = 0.5 * (Lx1 + Lx2), 0.5 * (Ly1 + Ly2)
        Ldx, Ldy = Lx2 - Lx1, Ly2 - Ly1
        Ll = (dx * Ldx + dy * Ldy) / l
        Lal = (dx * Ldy - dy * Ldx) / (l * l)
        if self.normalized:
            return np.array([(Lxc - xc / l * Ll) / l, (Lyc - yc / l * Ll) / l, -Ll / (l * l), Lal])
        return np.array([Lxc, Lyc, Ll, Lal])

    def error(self, desired: SegmentFeature) -> Vec:
        e = self.value() - desired.value()
        e[3] = wrap_angle(e[3])
        return e


# ============================================================================ polar point
@dataclass(frozen=True, slots=True)
class PolarPointFeature:
    r"""Image point in polar coordinates ``s = (ρ, θ)``, ``x = ρ cos θ``, ``y = ρ sin θ``, depth ``Z``.

    .. math::
        L_\rho = [-c/Z, -s/Z, \rho/Z, (1+\rho^2)s, -(1+\rho^2)c, 0]

        L_\theta = [s/(\rho Z), -c/(\rho Z), 0, c/\rho, s/\rho, -1]

    (c = cos θ, s = sin θ; Chaumette & Hutchinson 2006 use the same rows). Undefined at the
    principal point (ρ = 0). θ error wrapped to [-π, π).
    """

    rho: float
    theta: float
    Z: float
    dim: ClassVar[int] = 2

    def __post_init__(self) -> None:
        if not self.Z > 0:
            raise ValueError(f"PolarPointFeature: depth Z must be > 0 m, got {self.Z!r}")
        if not self.rho > 1e-9:
            raise ValueError(f"PolarPointFeature: rho must be > 0 (undefined at the principal point), got {self.rho!r}")

    @classmethod
    def from_xy(cls, x: float, y: float, Z: float) -> PolarPointFeature:
        return cls(math.hypot(x, y), math.atan2(y, x), float(Z))

    @classmethod
    def from_camera_point(cls, P_c) -> PolarPointFeature:
        X, Y, Z = (float(v) for v in np.asarray(P_c, dtype=float).reshape(3))
        if not Z > 0:
            raise ValueError(f"P_c: point must be in front of the camera (Z > 0), got Z={Z!r}")
        return cls.from_xy(X / Z, Y / Z, Z)

    def value(self) -> Vec:
        return np.array([self.rho, self.theta])

    def interaction(self) -> Mat:
        r, Z = self.rho, self.Z
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array(
            [
                [-c / Z, -s / Z, r / Z, (1 + r * r) * s, -(1 + r * r) * c, 0.0],
                [s / (r * Z), -c / (r * Z), 0.0, c / r, s / r, -1.0],
            ]
        )

    def error(self, desired: PolarPointFeature) -> Vec:
        return np.array([self.rho - desired.rho, wrap_angle(self.theta - desired.theta)])


# ============================================================================ vanishing point
def vanishing_point_of_lines(l1, l2) -> tuple[float, float]:
    r"""Intersection ``(x, y)`` of two image lines ``x cos θ + y sin θ = ρ`` given as ``(ρ, θ)``.

    Homogeneous lines ``(cos θ, sin θ, -ρ)``; their cross product is the point. Raises
    ``ValueError`` when the lines are parallel in the image (vanishing point at infinity).
    """
    (r1, t1), (r2, t2) = l1, l2
    p = np.cross([math.cos(t1), math.sin(t1), -r1], [math.cos(t2), math.sin(t2), -r2])
    if abs(p[2]) < 1e-12 * max(1.0, abs(p[0]), abs(p[1])):
        raise ValueError("vanishing_point_of_lines: the image lines are parallel (vanishing point at infinity)")
    return float(p[0] / p[2]), float(p[1] / p[2])


@dataclass(frozen=True, slots=True)
class VanishingPointFeature:
    r"""Vanishing point ``s = (x, y)`` of parallel 3D lines with direction ``u`` (camera frame).

    ``x = u_x/u_z``, ``y = u_y/u_z``: a point at infinity, so only the rotation moves it
    (:math:`\dot u = -\omega \times u`):

    .. math::
        L = \begin{bmatrix} 0 & 0 & 0 & xy & -(1+x^2) & y \\
                            0 & 0 & 0 & 1+y^2 & -xy & -x \end{bmatrix}
    """

    x: float
    y: float
    dim: ClassVar[int] = 2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.x) and math.isfinite(self.y)):
            raise ValueError(f"VanishingPointFeature: x, y must be finite, got ({self.x!r}, {self.y!r})")

    @classmethod
    def from_direction(cls, u_c) -> VanishingPointFeature:
        """From the lines' 3D direction (3,) in the camera frame (u_z != 0)."""
        u = np.asarray(u_c, dtype=float).reshape(3)
        if abs(u[2]) < 1e-12 * np.linalg.norm(u):
            raise ValueError("u_c: the lines are parallel to the image plane (vanishing point at infinity)")
        return cls(float(u[0] / u[2]), float(u[1] / u[2]))

    @classmethod
    def from_lines(cls, l1, l2) -> VanishingPointFeature:
        """From two image lines ``(ρ, θ)`` (the images of the parallel 3D lines)."""
        return cls(*vanishing_point_of_lines(l1, l2))

    def value(self) -> Vec:
        return np.array([self.x, self.y])

    def interaction(self) -> Mat:
        L = point_interaction([self.x], [self.y], [1.0])
        L[:, :3] = 0.0
        return L

    def error(self, desired: VanishingPointFeature) -> Vec:
        return self.value() - desired.value()


# ============================================================================ 3D point, depth
@dataclass(frozen=True, slots=True)
class Point3DFeature:
    r"""3D point ``s = P_c = (X, Y, Z)`` [m] in the camera frame (from a pose estimate).

    :math:`\dot P = -v - \omega \times P`, so :math:`L = [-I_3,\ [P]_\times]`.
    """

    X: float
    Y: float
    Z: float
    dim: ClassVar[int] = 3

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.X, self.Y, self.Z)):
            raise ValueError(f"Point3DFeature: expected finite X, Y, Z, got {(self.X, self.Y, self.Z)}")

    @classmethod
    def from_camera_point(cls, P_c) -> Point3DFeature:
        X, Y, Z = (float(v) for v in np.asarray(P_c, dtype=float).reshape(3))
        return cls(X, Y, Z)

    def value(self) -> Vec:
        return np.array([self.X, self.Y, self.Z])

    def interaction(self) -> Mat:
        L = np.zeros((3, 6))
        L[:, :3] = -np.eye(3)
        L[:, 3:] = skew([self.X, self.Y, self.Z])
        return L

    def error(self, desired: Point3DFeature) -> Vec:
        return self.value() - desired.value()


@dataclass(frozen=True, slots=True)
class DepthFeature:
    r"""Depth feature ``s = log(Z/Z*)`` of a point seen at ``(x, y)`` (normalized), depth ``Z`` [m].

    .. math:: L = [0, 0, -1/Z, -y, x, 0]

    ``Z_star`` is the desired depth, so ``s* = 0``; build the desired feature with ``Z = Z_star``.
    """

    x: float
    y: float
    Z: float
    Z_star: float
    dim: ClassVar[int] = 1

    def __post_init__(self) -> None:
        if not (self.Z > 0 and self.Z_star > 0):
            raise ValueError(f"DepthFeature: Z and Z_star must be > 0 m, got {self.Z!r}, {self.Z_star!r}")

    @classmethod
    def from_camera_point(cls, P_c, Z_star: float) -> DepthFeature:
        X, Y, Z = (float(v) for v in np.asarray(P_c, dtype=float).reshape(3))
        if not Z > 0:
            raise ValueError(f"P_c: point must be in front of the camera (Z > 0), got Z={Z!r}")
        return cls(X / Z, Y / Z, Z, float(Z_star))

    def value(self) -> Vec:
        return np.array([math.log(self.Z / self.Z_star)])

    def interaction(self) -> Mat:
        return np.array([[0.0, 0.0, -1.0 / self.Z, -self.y, self.x, 0.0]])

    def error(self, desired: DepthFeature) -> Vec:
        return self.value() - desired.value()
