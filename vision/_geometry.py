r"""SE(3) geometry: poses ``aTb``, twists, exponential/logarithm maps, twist transforms.

Conventions (see README, "Conventions"):

- ``aTb`` is the 4x4 pose of frame b in frame a: ``p_a = aTb @ p_b``.
- A twist is ``(vx, vy, vz, wx, wy, wz)``: linear velocity first, expressed in the moving
  frame (body twist). Moving a frame by a body twist ``v`` for ``dt`` gives
  ``aTb_new = aTb @ exp_twist(v * dt)``.
- ``aVb`` (6x6) maps a twist expressed in b to the same motion expressed in a.
- Angles in radians; ``wrap_angle`` maps to ``[-pi, pi)``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]
Mat = NDArray[np.float64]
SE3 = NDArray[np.float64]

__all__ = [
    "SE3",
    "Mat",
    "Vec",
    "as_pose",
    "exp_twist",
    "inv_T",
    "log_T",
    "make_T",
    "rot_x",
    "rot_y",
    "rot_z",
    "skew",
    "thetau",
    "thetau_to_R",
    "twist_transform",
    "wrap_angle",
]


def wrap_angle(a):
    """Map angle(s) in radians to ``[-pi, pi)``. Scalars give a float, arrays an array."""
    out = np.mod(np.asarray(a, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    return float(out) if np.ndim(out) == 0 else out


def as_pose(aTb, name: str = "pose") -> SE3:
    """Validate a 4x4 homogeneous pose and return it as a float array.

    Raises ``ValueError`` naming ``name`` if the shape is wrong, the values are not finite,
    the last row is not ``[0, 0, 0, 1]`` or the rotation block is not orthonormal (1e-6).
    """
    T = np.asarray(aTb, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected shape (4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name}: expected finite values, got {T.tolist()}")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ValueError(f"{name}: expected last row [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: rotation block is not a proper rotation matrix")
    return T


def make_T(R=None, t=None) -> SE3:
    """Build ``aTb`` from a rotation ``aRb`` (3, 3) and a translation ``atb`` (3,)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = np.asarray(R, dtype=float)
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def inv_T(aTb) -> SE3:
    """Inverse of a homogeneous pose: returns ``bTa``."""
    aTb = np.asarray(aTb, dtype=float)
    R = aTb[:3, :3]
    t = aTb[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def skew(w) -> Mat:
    """Skew-symmetric matrix ``[w]x`` (3, 3) with ``[w]x @ p == cross(w, p)``."""
    wx, wy, wz = np.asarray(w, dtype=float).reshape(3)
    return np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])


def rot_x(a: float) -> Mat:
    """Rotation matrix about x by ``a`` rad."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> Mat:
    """Rotation matrix about y by ``a`` rad."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> Mat:
    """Rotation matrix about z by ``a`` rad."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: Below this rotation angle [rad] the Rodrigues coefficients use their Taylor series: at
#: 1e-4 the dropped terms are below 1e-17 relative, and the closed forms still lose no digits
#: above it (their cancellation error is ~eps / theta^2 = 2e-8 relative on a term of size theta^2).
_SMALL_ANGLE = 1e-4
#: Above pi minus this angle the axis comes from the symmetric part of R (the antisymmetric
#: part, sin(theta) u, has lost its digits there): 1e-3 keeps either branch at <= 1e-12 rad.
_NEAR_PI = 1e-3


def _rodrigues(th: float) -> tuple[float, float, float]:
    """``sin(th)/th``, ``(1-cos th)/th^2``, ``(th - sin th)/th^3`` (series below ``_SMALL_ANGLE``)."""
    if th < _SMALL_ANGLE:
        t2 = th * th
        return 1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
    s, c = math.sin(th), math.cos(th)
    return s / th, (1.0 - c) / (th * th), (th - s) / (th * th * th)


def thetau(R) -> Vec:
    """Axis-angle vector ``theta * u`` (3,) of a rotation matrix, theta in [0, pi] (closed form).

    Equal to scipy's ``Rotation.from_matrix(R).as_rotvec()`` (checked in the tests) without
    building a scipy object per call. At theta = pi exactly, ``u`` and ``-u`` are the same
    rotation; the sign is then that of the largest component's column of ``R + R^T``.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).reshape(3, 3).tolist()
    ax, ay, az = r21 - r12, r02 - r20, r10 - r01  # 2 sin(theta) u
    s2 = math.sqrt(ax * ax + ay * ay + az * az)
    c = 0.5 * (r00 + r11 + r22 - 1.0)
    th = math.atan2(0.5 * s2, c)
    if th < math.pi - _NEAR_PI:
        # theta / (2 sin theta), series near 0 (sin theta = s2 / 2)
        f = 0.5 + th * th / 12.0 if th < _SMALL_ANGLE else 0.5 * th / (0.5 * s2)
        return np.array([f * ax, f * ay, f * az])
    # near pi: (R + R^T)/2 - cos(theta) I = (1 - cos theta) u u^T
    one_c = 1.0 - c
    d = (r00 - c, r11 - c, r22 - c)
    i = max(range(3), key=lambda k: d[k])
    sym = ((r00 - c, 0.5 * (r01 + r10), 0.5 * (r02 + r20)), (0.0, r11 - c, 0.5 * (r12 + r21)), (0.0, 0.0, r22 - c))
    col = [sym[min(i, j)][max(i, j)] for j in range(3)]
    ui = math.sqrt(max(d[i], 0.0) / one_c)
    u = [col[j] / (one_c * ui) for j in range(3)]
    u[i] = ui
    if u[0] * ax + u[1] * ay + u[2] * az < 0.0:
        u = [-x for x in u]
    return np.array([th * u[0], th * u[1], th * u[2]])


def _so3(wx: float, wy: float, wz: float, A: float, B: float) -> list[list[float]]:
    """``I + A [w]x + B [w]x^2`` as nested lists."""
    xx, yy, zz, xy, xz, yz = wx * wx, wy * wy, wz * wz, wx * wy, wx * wz, wy * wz
    return [
        [1.0 - B * (yy + zz), B * xy - A * wz, B * xz + A * wy],
        [B * xy + A * wz, 1.0 - B * (xx + zz), B * yz - A * wx],
        [B * xz - A * wy, B * yz + A * wx, 1.0 - B * (xx + yy)],
    ]


def thetau_to_R(tu) -> Mat:
    """Rotation matrix (3, 3) of an axis-angle vector ``theta * u`` (Rodrigues, closed form)."""
    wx, wy, wz = np.asarray(tu, dtype=float).reshape(3).tolist()
    A, B, _ = _rodrigues(math.sqrt(wx * wx + wy * wy + wz * wz))
    return np.array(_so3(wx, wy, wz, A, B))


def _left_jacobian(w: Vec) -> Mat:
    """SO(3) left Jacobian V(w), so that exp([v, w]) has translation V(w) @ v."""
    wx, wy, wz = np.asarray(w, dtype=float).reshape(3).tolist()
    _, B, C = _rodrigues(math.sqrt(wx * wx + wy * wy + wz * wz))
    return np.array(_so3(wx, wy, wz, B, C))


def exp_twist(v) -> SE3:
    """Exponential map of a twist ``(vx, vy, vz, wx, wy, wz)`` (already multiplied by time).

    The result is the pose reached after moving with the constant body twist for unit time.
    Closed form: ``R = I + A W + B W^2``, ``t = (I + B W + C W^2) v`` with ``W = [w]x``.
    """
    vx, vy, vz, wx, wy, wz = np.asarray(v, dtype=float).reshape(6).tolist()
    A, B, C = _rodrigues(math.sqrt(wx * wx + wy * wy + wz * wz))
    R = _so3(wx, wy, wz, A, B)
    V = _so3(wx, wy, wz, B, C)
    t = [V[i][0] * vx + V[i][1] * vy + V[i][2] * vz for i in range(3)]
    return np.array([[*R[0], t[0]], [*R[1], t[1]], [*R[2], t[2]], [0.0, 0.0, 0.0, 1.0]])


def log_T(aTb) -> Vec:
    """Logarithm of a pose: the twist (6,) with ``exp_twist(log_T(T)) == T``.

    ``v = V^-1 t`` with ``V^-1 = I - W/2 + D W^2``, ``D = 1/theta^2 - cot(theta/2) / (2 theta)``.
    """
    aTb = np.asarray(aTb, dtype=float)
    wx, wy, wz = thetau(aTb[:3, :3]).tolist()
    tx, ty, tz = aTb[:3, 3].tolist()
    th = math.sqrt(wx * wx + wy * wy + wz * wz)
    if th < _SMALL_ANGLE:
        D = 1.0 / 12.0 + th * th / 720.0
    else:
        D = 1.0 / (th * th) - 0.5 / (th * math.tan(0.5 * th))
    Vi = _so3(wx, wy, wz, -0.5, D)  # I - W/2 + D W^2
    v = [Vi[i][0] * tx + Vi[i][1] * ty + Vi[i][2] * tz for i in range(3)]
    return np.array([v[0], v[1], v[2], wx, wy, wz])


def twist_transform(aTb) -> Mat:
    """Twist transform ``aVb`` (6, 6): ``v_a = aVb @ v_b`` for the same rigid motion.

    .. math:: {}^aV_b = \\begin{bmatrix} {}^aR_b & [{}^at_b]_\\times {}^aR_b \\\\ 0 & {}^aR_b \\end{bmatrix}
    """
    aTb = np.asarray(aTb, dtype=float)
    R = aTb[:3, :3]
    V = np.zeros((6, 6))
    V[:3, :3] = R
    V[:3, 3:] = skew(aTb[:3, 3]) @ R
    V[3:, 3:] = R
    return V
