r"""THE robot model: a differential-drive (unicycle) robot carrying a camera.

State ``q = (x, y, phi)`` [m, m, rad] in the world frame (plus the pan angle [rad] with a pan
joint), command ``q_dot = (v, omega)`` [m/s, rad/s] (plus the pan rate [rad/s]):

.. math::

    \dot x = v \cos\phi, \quad \dot y = v \sin\phi, \quad \dot\phi = \omega .

Under a constant command over :math:`T_s` the robot moves on an arc (exact integration):

.. math::

    \Delta p = v T_s \,\mathrm{sinc}(\omega T_s / 2)
    \begin{pmatrix}\cos(\phi + \omega T_s/2)\\ \sin(\phi + \omega T_s/2)\end{pmatrix},
    \quad \Delta\phi = \omega T_s,

with :math:`\mathrm{sinc}(x) = \sin x / x` (no division by zero for straight motion).

Frames: world ``w`` (z up), robot ``r`` (x forward, y left, z up), camera ``c`` (OpenCV: z
forward, x right, y down). The camera mount ``rTc`` puts a forward-looking camera at ``xyz``,
pitched down by ``tilt`` and panned left by ``pan``. The robot body twist of a command is
``rJq @ q_dot`` (6,); ``servo`` composes the camera Jacobian ``cJq = cVr @ rJq``.

Limits: wheel speeds :math:`|\omega_{R,L}| \le \omega_{w,max}` with
:math:`\omega_{R,L} = (v \pm \omega b/2)/r`, and :math:`|v| \le v_{max}`,
:math:`|\omega| \le \omega_{max}` (and the pan rate). One saturation rule for every user
(teach, replay, the simulator, the trackers): the whole command is scaled by one factor so
every limit holds, which keeps its direction (the path's curvature).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vservo.vision import SE3, Mat, Vec, make_T, rot_x, rot_z

__all__ = ["CameraMount", "DiffDrive", "mount_pose", "saturate", "unicycle_rJq", "unicycle_step", "wTr_of"]

#: camera axes in the robot frame for a level forward-looking camera: columns x_c, y_c, z_c
#: (camera z = robot x, camera x = -robot y, camera y = -robot z)
rRc_LEVEL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def unicycle_step(q, v, omega, Ts: float, method: str = "exact"):
    """Integrate the unicycle over ``Ts`` under constant ``(v, omega)``.

    Parameters
    ----------
    q : array_like, shape (3,) or (N, 3)
        Pose(s) (x, y, phi) [m, m, rad].
    v, omega : float or array_like, shape (N,)
        Linear [m/s] and angular [rad/s] velocity.
    Ts : float
        Step [s].
    method : {"exact", "euler"}
        ``"exact"``: arc integration; ``"euler"``: one explicit Euler step.

    Returns
    -------
    ndarray, same shape as ``q``
        Pose after ``Ts``; the heading is not wrapped (continuous).
    """
    q = np.asarray(q, dtype=float)
    x, y, phi = q[..., 0], q[..., 1], q[..., 2]
    if method == "exact":
        half = 0.5 * omega * Ts
        d = v * Ts * np.sinc(half / np.pi)
        ang = phi + half
    elif method == "euler":
        d = v * Ts
        ang = phi
    else:
        raise ValueError(f"method: expected 'exact' or 'euler', got {method!r}")
    return np.stack([x + d * np.cos(ang), y + d * np.sin(ang), phi + omega * Ts], axis=-1)


def wTr_of(q) -> SE3:
    """Robot pose ``wTr`` (4, 4) of the planar pose ``q = (x, y, phi)`` [m, m, rad]."""
    x, y, phi = (float(v) for v in np.asarray(q, float).reshape(-1)[:3])
    return make_T(rot_z(phi), [x, y, 0.0])


def mount_pose(xyz=(0.0, 0.0, 0.0), tilt: float = 0.0, pan: float = 0.0) -> SE3:
    """``rTc`` (4, 4): camera at ``xyz`` [m] (robot frame), pitched down by ``tilt`` and panned
    left by ``pan`` [rad] about the vertical axis through the camera centre."""
    return make_T(rot_z(pan) @ rRc_LEVEL @ rot_x(-tilt), np.asarray(xyz, float).reshape(3))


def unicycle_rJq() -> Mat:
    """``rJq`` (6, 2): ``(v, omega)`` -> robot body twist (vx, vy, vz, wx, wy, wz), robot frame."""
    J = np.zeros((6, 2))
    J[0, 0] = 1.0
    J[5, 1] = 1.0
    return J


def saturate(q_dot, limits, W=None) -> tuple[Vec, float]:
    r"""Scale the whole velocity vector so that every limit holds (direction kept).

    Parameters
    ----------
    q_dot : array_like, (M,)
        Command.
    limits : array_like, (P,) or scalar
        Bounds on ``|W @ q_dot|`` (> 0; ``inf`` for none).
    W : array_like, (P, M), optional
        Map to the limited quantities (e.g. wheel speeds); identity by default.

    Returns
    -------
    q_dot : ndarray, (M,)
        ``q_dot / max(1, max_i |W q_dot|_i / limit_i)``.
    scale : float
        The factor applied (1 when no limit is hit).
    """
    q = np.asarray(q_dot, dtype=float).reshape(-1)
    y = q if W is None else np.asarray(W, dtype=float) @ q
    lim = np.broadcast_to(np.asarray(limits, dtype=float), y.shape)
    if np.any(~(lim > 0)):
        raise ValueError(f"limits: expected values > 0, got {np.asarray(limits).tolist()}")
    ratio = float(np.max(np.abs(y) / lim)) if y.size else 0.0
    if ratio > 1.0:
        return q / ratio, 1.0 / ratio
    return q.copy(), 1.0


@dataclass(frozen=True)
class CameraMount:
    """The camera on the robot: ``rTc`` (see :func:`mount_pose`).

    Attributes
    ----------
    xyz : tuple of float
        Camera centre in the robot frame [m] (x forward, y left, z up).
    tilt : float
        Downward pitch of the optical axis [rad] (positive looks down).
    pan : float
        Fixed pan offset [rad] (positive looks left); a pan joint adds its angle to it.
    """

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tilt: float = 0.0
    pan: float = 0.0

    def __post_init__(self) -> None:
        xyz = tuple(float(v) for v in np.asarray(self.xyz, float).reshape(-1))
        if len(xyz) != 3 or not all(map(math.isfinite, xyz)):
            raise ValueError(f"CameraMount.xyz: expected 3 finite numbers [m], got {self.xyz!r}")
        object.__setattr__(self, "xyz", xyz)
        for name in ("tilt", "pan"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"CameraMount.{name}: expected a finite angle [rad], got {getattr(self, name)!r}")

    @property
    def rTc(self) -> SE3:
        """``rTc`` (4, 4) with the pan joint at 0."""
        return mount_pose(self.xyz, self.tilt, self.pan)

    def rTc_at(self, pan: float = 0.0) -> SE3:
        """``rTc`` (4, 4) with the pan joint at ``pan`` [rad]."""
        return mount_pose(self.xyz, self.tilt, self.pan + pan)

    def wTc(self, q, pan: float = 0.0) -> SE3:
        """Camera pose in the world for robot pose ``q`` (and pan joint angle ``pan`` [rad])."""
        return wTr_of(q) @ self.rTc_at(pan)

    def to_dict(self) -> dict:
        """``{"xyz", "tilt", "pan"}`` [m, rad]: radians, so that a written config reads back bit for
        bit (a degree round trip can change the last bit, and with it every command)."""
        return {"xyz": list(self.xyz), "tilt": self.tilt, "pan": self.pan}

    @classmethod
    def from_dict(cls, d: dict) -> CameraMount:
        """Inverse of :meth:`to_dict`; raises ``ValueError`` naming an unknown key."""
        extra = sorted(set(d) - {"xyz", "tilt", "pan"})
        if extra:
            raise ValueError(f"mount.{extra[0]}: unknown key (known: xyz, tilt, pan)")
        return cls(tuple(d.get("xyz", (0.0, 0.0, 0.0))), float(d.get("tilt", 0.0)), float(d.get("pan", 0.0)))


@dataclass(frozen=True)
class DiffDrive:
    r"""Differential-drive robot: two wheels of radius ``r`` at distance ``b``, a camera mount.

    .. math::

        \omega_{R,L} = \frac{v \pm \omega b/2}{r}, \qquad
        |v| + |\omega| \tfrac{b}{2} \le r\, \omega_{w,max} .

    Attributes
    ----------
    r : float
        Wheel radius [m].
    b : float
        Track width, distance between the wheel contact points [m] (full base; b/2 each side).
    omega_wheel_max : float
        Wheel speed limit [rad/s] (``inf``: none).
    v_max, omega_max : float
        Body speed limits [m/s], [rad/s] (``inf``: none).
    a_max, ar_max : float
        Tangential and radial acceleration limits [m/s²] (used by the velocity profile).
    radius : float
        Footprint radius [m] (collisions).
    mount : CameraMount
        The camera on the robot.
    pan_joint : bool
        With a pan joint: state ``(x, y, phi, pan)``, command ``(v, omega, pan_rate)``.
    pan_rate_max : float
        [rad/s].
    pan_limit : float
        The pan joint's range is ``[-pan_limit, pan_limit]`` [rad] (its hard stops).
    method : {"exact", "euler"}
        Integration of :meth:`step`.
    """

    r: float = 0.033
    b: float = 0.16
    omega_wheel_max: float = 30.0
    v_max: float = math.inf
    omega_max: float = math.inf
    a_max: float = math.inf
    ar_max: float = math.inf
    radius: float = 0.2
    mount: CameraMount = field(default_factory=CameraMount)
    pan_joint: bool = False
    pan_rate_max: float = 1.0
    pan_limit: float = math.pi / 2
    method: str = "exact"

    def __post_init__(self):
        for name in ("r", "b", "omega_wheel_max", "v_max", "omega_max", "a_max", "ar_max", "radius", "pan_rate_max"):
            val = getattr(self, name)
            finite_only = name in ("r", "b", "radius")
            if not (val > 0) or (finite_only and not math.isfinite(val)) or math.isnan(val):
                raise ValueError(f"DiffDrive.{name}: expected a positive number, got {val!r}")
        if not 0 < self.pan_limit <= math.pi:
            raise ValueError(f"DiffDrive.pan_limit: expected an angle in (0, pi] [rad], got {self.pan_limit!r}")
        if self.method not in ("exact", "euler"):
            raise ValueError(f"DiffDrive.method: expected 'exact' or 'euler', got {self.method!r}")

    # ------------------------------------------------------------------ kinematics
    @property
    def dof(self) -> int:
        """Number of command inputs (2, or 3 with the pan joint)."""
        return 3 if self.pan_joint else 2

    @property
    def v_wheel_max(self) -> float:
        """Top straight-line speed :math:`r\\,\\omega_{w,max}` [m/s]."""
        return self.r * self.omega_wheel_max

    def wheel_speeds(self, v, omega):
        """Wheel angular speeds ``(omega_R, omega_L)`` [rad/s] for ``(v, omega)``."""
        return (v + 0.5 * self.b * omega) / self.r, (v - 0.5 * self.b * omega) / self.r

    def from_wheels(self, omega_R, omega_L):
        """``(v, omega)`` [m/s, rad/s] from wheel speeds [rad/s]."""
        return 0.5 * self.r * (omega_R + omega_L), self.r * (omega_R - omega_L) / self.b

    def v_limit(self, kappa):
        """Largest speed [m/s] on curvature ``kappa`` [1/m]: :math:`r\\omega_{w,max}/(1 + |\\kappa| b/2)`."""
        return self.v_wheel_max / (1.0 + 0.5 * self.b * np.abs(kappa))

    def wheel_matrix(self) -> Mat:
        """``W`` (2, dof): command -> (omega_R, omega_L) [rad/s]."""
        r, b = self.r, self.b
        W = np.zeros((2, self.dof))
        W[0, :2] = [1.0 / r, b / (2.0 * r)]
        W[1, :2] = [1.0 / r, -b / (2.0 * r)]
        return W

    def command_limits(self) -> tuple[Vec, Mat]:
        """``(limits, W)``: every limit is ``|W @ q_dot| <= limits`` (wheels, v, omega[, pan rate])."""
        return _limits(
            self.r, self.b, self.omega_wheel_max, self.v_max, self.omega_max, self.pan_joint, self.pan_rate_max
        )

    def saturate(self, q_dot) -> tuple[Vec, float]:
        """The one saturation rule: scale the whole command so every limit holds (curvature kept).

        Returns ``(q_dot (dof,), scale)``.
        """
        lim, W = self.command_limits()
        return saturate(q_dot, lim, W)

    def rJq(self) -> Mat:
        """``rJq`` (6, 2): ``(v, omega)`` -> robot body twist (robot frame)."""
        return unicycle_rJq()

    # ------------------------------------------------------------------ poses and motion
    def _q(self, q) -> Vec:
        q = np.asarray(q, dtype=float).reshape(-1)
        n = 4 if self.pan_joint else 3
        if q.shape != (n,):
            raise ValueError(f"q: expected shape ({n},) (x, y, phi{', pan' if self.pan_joint else ''}), got {q.shape}")
        return q

    def robot_pose(self, q) -> SE3:
        """``wTr`` (4, 4) of the state ``q``."""
        return wTr_of(self._q(q)[:3])

    def rTc(self, q=None) -> SE3:
        """``rTc`` (4, 4) at the state's pan angle (pan 0 without a pan joint or ``q``)."""
        if q is None or not self.pan_joint:
            return self.mount.rTc
        return self.mount.rTc_at(float(self._q(q)[3]))

    def camera_pose(self, q) -> SE3:
        """``wTc`` (4, 4) = ``wTr(q) @ rTc(pan)``."""
        return self.robot_pose(q) @ self.rTc(q)

    def step(self, q, q_dot, Ts: float) -> Vec:
        """Saturate the command, then integrate exactly over ``Ts`` [s] (an arc); the new state.

        The heading is not wrapped (continuous).
        """
        q = self._q(q)
        u, _ = self.saturate(q_dot)
        out = unicycle_step(q[:3], u[0], u[1], Ts, self.method)
        if self.pan_joint:  # the joint's hard stops hold whatever the command
            out = np.append(out, min(max(q[3] + u[2] * Ts, -self.pan_limit), self.pan_limit))
        return out


def _limits(r, b, wheel_max, v_max, omega_max, pan_joint, pan_rate_max):
    key = (r, b, wheel_max, v_max, omega_max, pan_joint, pan_rate_max)
    hit = _LIMITS_CACHE.get(key)
    if hit is not None:
        return hit
    n = 3 if pan_joint else 2
    W = np.zeros((4 + (1 if pan_joint else 0), n))
    W[0, :2] = [1 / r, b / (2 * r)]
    W[1, :2] = [1 / r, -b / (2 * r)]
    W[2, 0] = 1.0
    W[3, 1] = 1.0
    lim = [wheel_max, wheel_max, v_max, omega_max]
    if pan_joint:
        W[4, 2] = 1.0
        lim.append(pan_rate_max)
    out = (np.array(lim, float), W)
    for a in out:
        a.setflags(write=False)
    if len(_LIMITS_CACHE) > 32:
        _LIMITS_CACHE.clear()
    _LIMITS_CACHE[key] = out
    return out


#: (limits, W) per robot: constant, and the servo step asks for them every frame
_LIMITS_CACHE: dict = {}
