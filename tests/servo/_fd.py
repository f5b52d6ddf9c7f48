"""The finite-difference harness shared by the interaction-matrix tests of tests/servo.

The camera moves by ``wTc @ exp_twist(±eps e_i)`` (a body twist, as in the laws);
``(s+ - s-) / (2 eps)`` is column i of L; angle rows are wrapped.
"""

from __future__ import annotations

import numpy as np

from vservo.vision import exp_twist, inv_T, wrap_angle

EPS = 1e-6
REL = 1e-6


def fd_jacobian(fun, wTc, angle_rows=(), eps=EPS):
    """Central differences (K, 6) of ``fun(wTc)`` under body motions of the camera."""
    cols = []
    for i in range(6):
        d = np.zeros(6)
        d[i] = eps
        diff = fun(wTc @ exp_twist(d)) - fun(wTc @ exp_twist(-d))
        for r in angle_rows:
            diff[r] = wrap_angle(diff[r])
        cols.append(diff / (2 * eps))
    return np.array(cols).T


def assert_rel(L, L_fd, rel=REL):
    """``max|L - L_fd| / max(1, max|L_fd|) <= rel``."""
    err = np.max(np.abs(L - L_fd)) / max(1.0, np.max(np.abs(L_fd)))
    assert err <= rel, f"relative error {err:.3g} > {rel}\nL=\n{L}\nfd=\n{L_fd}"


def to_cam(wTc, P_w):
    """World points (N, 3) in the camera frame of ``wTc``."""
    cTw = inv_T(wTc)
    return np.atleast_2d(np.asarray(P_w, float)) @ cTw[:3, :3].T + cTw[:3, 3]
