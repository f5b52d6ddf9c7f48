r"""Cubic interpolating spline in plain numpy: the part of ``scipy.interpolate.CubicSpline`` the paths use.

Why not scipy's: importing ``scipy.interpolate`` takes 0.3-0.9 s here (it pulls in
``scipy.optimize``, ``scipy.special``, ``scipy.sparse``), more than the whole of a small
``vservo profile`` run. This module solves the same tridiagonal system for the knot slopes
(scipy's formulation, so the result is the same to rounding: tests compare them) and
evaluates the piecewise cubic and its derivatives. Boundary conditions ``"natural"``,
``"not-a-knot"`` and ``"clamped"``; any other ``bc_type`` (``"periodic"``, explicit
``((order, value), ...)`` pairs) is handed to scipy's ``CubicSpline``, imported then.

On interval :math:`[x_i, x_{i+1}]`, :math:`t = x - x_i`, :math:`h = x_{i+1} - x_i`,
:math:`m = (y_{i+1} - y_i)/h`, slopes :math:`s_i`:

.. math:: y(t) = y_i + s_i t + \frac{3m - 2s_i - s_{i+1}}{h} t^2 + \frac{s_i + s_{i+1} - 2m}{h^2} t^3
"""

from __future__ import annotations

import numpy as np

from vservo.vision import Mat, Vec

__all__ = ["CubicSpline"]


def _thomas(sub: list, diag: list, sup: list, rhs: list) -> list:
    """Solve a tridiagonal system (Python floats: no per-row numpy overhead); row i reads
    ``sub[i] x[i-1] + diag[i] x[i] + sup[i] x[i+1] = rhs[i]``."""
    n = len(diag)
    c = [0.0] * n
    d = [0.0] * n
    beta = diag[0]
    c[0] = sup[0] / beta
    d[0] = rhs[0] / beta
    for i in range(1, n):
        beta = diag[i] - sub[i] * c[i - 1]
        c[i] = sup[i] / beta if i < n - 1 else 0.0
        d[i] = (rhs[i] - sub[i] * d[i - 1]) / beta
    for i in range(n - 2, -1, -1):
        d[i] -= c[i] * d[i + 1]
    return d


class CubicSpline:
    """C² cubic interpolant of ``y`` (N, ...) at strictly increasing ``x`` (N,), along axis 0.

    ``spline(x_new, nu=0)``: the value (``nu = 0``) or the ``nu``-th derivative (``nu`` <= 3)
    at ``x_new`` (any shape), shape ``x_new.shape + y.shape[1:]``; outside ``[x[0], x[-1]]``
    the end polynomials are extended (as scipy does).
    """

    def __init__(self, x, y, bc_type="not-a-knot", axis: int = 0):
        if axis != 0:
            raise ValueError(f"axis: only 0 is supported, got {axis}")
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.ndim != 1 or x.size < 2 or y.shape[0] != x.size:
            raise ValueError(f"x, y: expected x (N >= 2,) and y (N, ...), got {x.shape} and {y.shape}")
        if not np.all(np.diff(x) > 0):
            raise ValueError("x: expected strictly increasing values")
        self.x = x
        self._tail = y.shape[1:]
        self._scipy = None
        Y = y.reshape(x.size, -1)
        if isinstance(bc_type, str) and bc_type in ("natural", "not-a-knot", "clamped"):
            s = np.column_stack([self._slopes(x, Y[:, j], bc_type) for j in range(Y.shape[1])])
            h = np.diff(x)[:, None]
            m = np.diff(Y, axis=0) / h
            s0, s1 = s[:-1], s[1:]
            # coefficients per interval, highest power first, one row per interval: (N-1, 4, D)
            self._c = np.ascontiguousarray(
                np.stack([(s0 + s1 - 2 * m) / h**2, (3 * m - 2 * s0 - s1) / h, s0, Y[:-1]], axis=1)
            )
        else:  # other boundary conditions: scipy's implementation
            from scipy.interpolate import CubicSpline as _Scipy

            self._scipy = _Scipy(x, y, bc_type=bc_type, axis=0)

    @staticmethod
    def _slopes(x: Vec, y: Vec, bc: str) -> Vec:
        n = x.size
        dx = np.diff(x)
        m = np.diff(y) / dx
        if n == 2 or (n == 3 and bc == "not-a-knot"):
            if n == 2:
                return np.zeros(2) if bc == "clamped" else np.array([m[0], m[0]])  # the chord
            # not-a-knot with 3 points: the parabola through them
            c = (m[1] - m[0]) / (x[2] - x[0])
            return np.array([m[0] - c * dx[0], m[0] + c * dx[0], m[1] + c * dx[1]])
        sub = [0.0] * n
        diag = [0.0] * n
        sup = [0.0] * n
        rhs = [0.0] * n
        dxl, ml = dx.tolist(), m.tolist()
        for i in range(1, n - 1):
            sub[i] = dxl[i]
            diag[i] = 2.0 * (dxl[i - 1] + dxl[i])
            sup[i] = dxl[i - 1]
            rhs[i] = 3.0 * (dxl[i] * ml[i - 1] + dxl[i - 1] * ml[i])
        if bc == "natural":  # zero second derivative at both ends
            diag[0], sup[0], rhs[0] = 2.0, 1.0, 3.0 * ml[0]
            sub[-1], diag[-1], rhs[-1] = 1.0, 2.0, 3.0 * ml[-1]
        elif bc == "clamped":  # zero first derivative at both ends
            diag[0], sup[0], rhs[0] = 1.0, 0.0, 0.0
            sub[-1], diag[-1], rhs[-1] = 0.0, 1.0, 0.0
        else:  # not-a-knot: the third derivative is continuous at x[1] and x[-2]
            d = x[2] - x[0]
            diag[0], sup[0] = dxl[1], d
            rhs[0] = ((dxl[0] + 2 * d) * dxl[1] * ml[0] + dxl[0] ** 2 * ml[1]) / d
            d = x[-1] - x[-3]
            sub[-1], diag[-1] = d, dxl[-2]
            rhs[-1] = (dxl[-1] ** 2 * ml[-2] + (2 * d + dxl[-1]) * dxl[-2] * ml[-1]) / d
        return np.asarray(_thomas(sub, diag, sup, rhs))

    def __call__(self, x_new, nu: int = 0) -> Mat:
        if nu not in (0, 1, 2, 3):
            raise ValueError(f"nu: expected a derivative order 0..3, got {nu!r}")
        if self._scipy is not None:
            return self._scipy(x_new, nu)
        return self.derivatives(x_new, nu)[nu]

    def derivatives(self, x_new, order: int = 2) -> list[Mat]:
        """``[y, y', ..., y^(order)]`` at ``x_new`` (one interval search for all orders)."""
        if order not in (0, 1, 2, 3):
            raise ValueError(f"order: expected 0..3, got {order!r}")
        if self._scipy is not None:
            return [self._scipy(x_new, nu) for nu in range(order + 1)]
        xq = np.asarray(x_new, dtype=float)
        flat = xq.reshape(-1)
        i = np.clip(np.searchsorted(self.x, flat, side="right") - 1, 0, self.x.size - 2)
        t = (flat - self.x[i])[:, None]
        C = self._c[i]  # one gather: (n, 4, D)
        a, b, c, d = C[:, 0], C[:, 1], C[:, 2], C[:, 3]
        out = [((a * t + b) * t + c) * t + d]
        if order >= 1:
            out.append((3.0 * a * t + 2.0 * b) * t + c)
        if order >= 2:
            out.append(6.0 * a * t + 2.0 * b)
        if order >= 3:
            out.append(6.0 * a + 0.0 * t)
        shape = xq.shape + self._tail
        return [o.reshape(shape) for o in out]
