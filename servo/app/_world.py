r"""The World a run loop talks to: frames in (with time stamps), commands out, a clock.

The run loop (:mod:`vservo.servo.app._loop`) does not know where frames come from or where
commands go. Implementations:

- :class:`SimWorld`: the rendered simulation (a scene, the renderer, the simulated robot
  integrated exactly, odometry with seeded multiplicative noise);
- :class:`RecordedWorld`: recorded input (video, image folder, ROS bag): frames in stream
  order, commands only recorded (they cannot move the recording);
- a live camera with a command sink (``vservo live``) is a third implementation of the same
  protocol: ``frame()`` grabs, ``send()`` writes the command, ``clock()`` is the wall clock,
  ``odometry()`` the robot's, ``truth()`` None.

A robot with a pan joint: ``send(v, omega, pan_rate)`` also turns the pan, and the world reads
the joint back (``pan_angle()`` [rad], an encoder on a real robot); a world without
``pan_angle`` cannot run a pan-joint robot, and the run loop refuses it (a recording cannot
turn its camera: :class:`RecordedWorld` refuses a pan rate other than 0).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from typing import Protocol

import numpy as np

from vservo.control import unicycle_step
from vservo.vision import Camera, Frame, wrap_angle

from ._safety import check_motion, check_route

__all__ = ["PanWorld", "RecordedWorld", "SimWorld", "World"]


class World(Protocol):
    """What a run loop needs from the world (see the module docstring)."""

    camera: Camera
    #: control period [s]: a command holds for this long
    dt: float

    def frame(self) -> Frame | None:
        """The next camera frame (``Frame.image`` RGB uint8, ``Frame.t`` [s]); None: no more frames."""
        ...

    def send(self, v: float, omega: float) -> None:
        """Apply the command ``(v, omega)`` [m/s, rad/s] for one period."""
        ...

    def clock(self) -> float:
        """Current time [s] (of the world: simulated, recorded or wall clock)."""
        ...

    def odometry(self) -> tuple[float, float] | None:
        """The robot's measured ``(v, omega)`` over the last period (None: no odometry)."""
        ...

    def truth(self) -> np.ndarray | None:
        """The true robot pose ``(x, y, phi)`` when known (simulation), else None."""
        ...

    def close(self) -> None: ...


class PanWorld(World, Protocol):
    """A world that can run a robot with a pan joint: it turns the joint and reads it back."""

    def send(self, v: float, omega: float, pan_rate: float = 0.0) -> None:
        """Apply ``(v, omega)`` [m/s, rad/s] and the pan rate [rad/s] for one period."""
        ...

    def pan_angle(self) -> float:
        """The pan joint's angle [rad]."""
        ...


def _unicycle(q, v, w, dt):
    """Exact arc integration of the unicycle over ``dt`` (heading wrapped)."""
    out = np.array(unicycle_step(q, v, w, dt, "exact"), float)
    out[2] = wrap_angle(out[2])
    return out


class SimWorld:
    """The rendered simulation: ``scene`` rendered at the true robot pose, exact kinematics.

    Parameters
    ----------
    scene : vservo.scenes.Scene
    start : (x, y, phi)
        True start pose [m, m, rad].
    dt : float
        Control period [s].
    odometry_noise : float
        Relative std of the measured ``v`` and ``omega`` (multiplicative, per period).
    rng : numpy.random.Generator
        Seeded generator for the odometry noise.
    render : callable, optional
        ``render(scene, wTc, camera, depth=False)`` -> an output with ``.rgb``; default
        :func:`vservo.scenes.render` (a sweep passes one that adds image noise).
    robot : vservo.control.DiffDrive, optional
        The robot (default the scene's). With a pan joint the camera is rendered at the pan angle
        (:attr:`pan`, from 0 [rad]), which :meth:`send` integrates within the joint's range.
    """

    def __init__(
        self, scene, start, dt: float, odometry_noise: float, rng: np.random.Generator, render=None, robot=None
    ):
        if render is None:
            from vservo.scenes import render  # lazy: only the simulation needs GL

        self._render = render
        self.scene = scene
        self.camera = scene.camera
        self.dt = float(dt)
        self.q = np.array(start, float)
        self.t = 0.0
        self.k = 0
        self.noise = float(odometry_noise)
        self.rng = rng
        self._odo: tuple[float, float] | None = None
        self.robot = scene.robot if robot is None else robot
        #: the pan joint's angle [rad] (0 without a pan joint)
        self.pan = 0.0

    def wTc(self) -> np.ndarray:
        """The true camera pose ``wTc`` (4, 4): the robot's pose and the pan angle."""
        return self.robot.mount.wTc(self.q, self.pan)

    def frame(self) -> Frame:
        out = self._render(self.scene, self.wTc(), self.camera, depth=False)
        return Frame(self.k, f"{self.t:.6f}", self.t, out.rgb)

    def pan_angle(self) -> float:
        """The pan joint's angle [rad] (its encoder)."""
        return self.pan

    def send(self, v: float, omega: float, pan_rate: float = 0.0) -> None:
        check_motion(self.scene, self.q, v, omega, self.dt)  # walls and map: Collision before moving
        if pan_rate:
            if not self.robot.pan_joint:
                raise ValueError(f"pan rate {pan_rate!r}: the robot has no pan joint")
            lim = self.robot.pan_limit  # the joint's hard stops
            self.pan = min(max(self.pan + pan_rate * self.dt, -lim), lim)
        self.q = _unicycle(self.q, v, omega, self.dt)
        nv = 1 + self.noise * self.rng.standard_normal(2)
        self._odo = (v * nv[0], omega * nv[1])
        self.t += self.dt
        self.k += 1

    def clock(self) -> float:
        return self.t

    def check_route(self, points_xy) -> None:
        """A planned path, checked against the walls and the map before it is driven (Collision)."""
        check_route(self.scene, points_xy, "planned approach path")

    def odometry(self) -> tuple[float, float] | None:
        return self._odo

    def truth(self) -> np.ndarray:
        return self.q.copy()

    def close(self) -> None:
        pass


class RecordedWorld:
    """Recorded frames (a :class:`vservo.vision.FrameSource` or any iterable of frames).

    Commands are recorded in :attr:`commands` and do not move the recording; the clock is the
    time of the last frame.
    """

    def __init__(self, frames: Iterable[Frame], camera: Camera, dt: float):
        self._it: Iterator[Frame] = iter(frames)
        self.camera = camera
        self.dt = float(dt)
        self.t = math.nan
        self.commands: list[tuple[float, float, float]] = []

    def frame(self) -> Frame | None:
        fr = next(self._it, None)
        if fr is not None:
            self.t = fr.t
        return fr

    def send(self, v: float, omega: float, pan_rate: float = 0.0) -> None:
        if pan_rate:
            raise ValueError("a recording cannot turn a pan joint (recorded frames: commands (v, omega) only)")
        self.commands.append((self.t, v, omega))

    def clock(self) -> float:
        return self.t

    def odometry(self) -> None:
        return None

    def truth(self) -> None:
        return None

    def close(self) -> None:
        pass
