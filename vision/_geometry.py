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

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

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


def thetau(R) -> Vec:
    """Axis-angle vector ``theta * u`` (3,) of a rotation matrix (scipy's rotvec), theta in [0, pi]."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_rotvec()


def thetau_to_R(tu) -> Mat:
    """Rotation matrix (3, 3) of an axis-angle vector ``theta * u``."""
    return Rotation.from_rotvec(np.asarray(tu, dtype=float).reshape(3)).as_matrix()


def _left_jacobian(w: Vec) -> Mat:
    """SO(3) left Jacobian V(w), so that exp([v, w]) has translation V(w) @ v."""
    th = float(np.linalg.norm(w))
    W = skew(w)
    if th < 1e-8:
        return np.eye(3) + 0.5 * W + W @ W / 6.0
    return np.eye(3) + (1.0 - np.cos(th)) / th**2 * W + (th - np.sin(th)) / th**3 * (W @ W)


def exp_twist(v) -> SE3:
    """Exponential map of a twist ``(vx, vy, vz, wx, wy, wz)`` (already multiplied by time).

    The result is the pose reached after moving with the constant body twist for unit time.
    """
    v = np.asarray(v, dtype=float).reshape(6)
    w = v[3:]
    T = np.eye(4)
    T[:3, :3] = thetau_to_R(w)
    T[:3, 3] = _left_jacobian(w) @ v[:3]
    return T


def log_T(aTb) -> Vec:
    """Logarithm of a pose: the twist (6,) with ``exp_twist(log_T(T)) == T``."""
    aTb = np.asarray(aTb, dtype=float)
    w = thetau(aTb[:3, :3])
    v = np.linalg.solve(_left_jacobian(w), aTb[:3, 3])
    return np.concatenate([v, w])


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
