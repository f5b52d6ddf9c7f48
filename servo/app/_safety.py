r"""The robot stays on the map and out of the walls: planned paths, goals and simulated motion.

One rule, :meth:`vservo.scenes.Scene.check_pose` (the footprint circle of radius
``robot.radius`` inside the map and clear of every wall), applied

- to a planned path, sampled every :data:`ROUTE_STEP_M` (:func:`check_route`), before driving;
- to a goal or pre-goal pose (:func:`check_goal`);
- to each simulated motion, the exact unicycle arc over one control period sampled every
  :data:`ROUTE_STEP_M` (:func:`check_motion`), before the world moves.

A violation raises :class:`Collision`: the run stops with ``stop_rule = "collision"`` and exit
code 1 (the task failed; the robot did not move into the wall).
"""

from __future__ import annotations

import math

import numpy as np

from vservo.control import unicycle_step

__all__ = ["ROUTE_STEP_M", "Collision", "check_goal", "check_motion", "check_route"]

#: spacing of the samples checked along a path or a motion [m]: a quarter of the thinnest wall
#: the scene format defaults to (0.1 m) is 2.5 cm; 1 cm keeps even a 2 cm wall from being jumped
ROUTE_STEP_M = 0.01


class Collision(RuntimeError):
    """The robot would leave the map or touch a wall; ``xy`` is where, ``what`` the checked thing."""

    stop_rule = "collision"

    def __init__(self, message: str, xy=(math.nan, math.nan), what: str = ""):
        super().__init__(message)
        self.xy = (float(xy[0]), float(xy[1]))
        self.what = what


def _check(scene, q, what: str) -> None:
    try:
        scene.check_pose(q, what)
    except ValueError as exc:
        raise Collision(str(exc), (q[0], q[1]), what) from None


def check_goal(scene, q, what: str = "goal") -> None:
    """A goal (or pre-goal) pose the robot can stand at; else :class:`Collision`."""
    _check(scene, q, what)


def check_route(scene, points_xy, what: str = "planned path") -> None:
    """Every point of a planned path, densified to :data:`ROUTE_STEP_M`, is clear; else :class:`Collision`.

    Parameters
    ----------
    points_xy : array_like, shape (N, 2)
        The path's points [m] in the world frame, in order (e.g. a trajectory's samples).
    """
    P = np.asarray(points_xy, float).reshape(-1, 2)
    if P.shape[0] == 0:
        return
    seg = np.hypot(*np.diff(P, axis=0).T) if P.shape[0] > 1 else np.zeros(0)
    pts = [P[:1]]
    for i, d in enumerate(seg):
        n = max(1, math.ceil(d / ROUTE_STEP_M))
        a = np.arange(1, n + 1)[:, None] / n
        pts.append(P[i] + a * (P[i + 1] - P[i]))
    Q = np.vstack(pts)
    for x, y in Q:
        _check(scene, (x, y, 0.0), what)


def check_motion(scene, q, v: float, omega: float, dt: float, what: str = "motion") -> None:
    """The exact unicycle arc from ``q`` under ``(v, omega)`` for ``dt`` is clear; else :class:`Collision`.

    Checked before the simulated world moves: a robot stopped by it stands where it was.
    """
    n = max(1, math.ceil(abs(v) * dt / ROUTE_STEP_M))
    for j in range(1, n + 1):
        qj = unicycle_step(q, v, omega, dt * j / n, "exact")
        _check(scene, qj, what)
