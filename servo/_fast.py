r"""Fast path: IBVS on N image points for a free camera, preallocated, no per-step objects.

Same mathematics as ``IBVS(L_from=...)`` on ``FeatureSet.from_points`` (tests check equality):
:math:`v = -\lambda (\hat L^T \hat L)^{-1} \hat L^T e` with a Cholesky solve (LAPACK ``dposv``)
instead of an SVD pseudo-inverse; a failed factorization (rank-deficient L̂) raises
:class:`SingularInteraction`.

The point interaction matrices are built in one matrix product: the per-point monomials
``[1, x, y] ⊗ [1/Z, x, y, 1]`` (12 values) times a constant (12, 12) map give both rows.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from ._errors import SingularInteraction

__all__ = ["FastPointIBVS"]

# monomials per point, index i*4 + j of u_i * w_j with u = (1, x, y), w = (1/Z, x, y, 1):
#  0: 1/Z  1: x   2: y   3: 1
#  4: x/Z  5: x^2 6: xy  7: x
#  8: y/Z  9: xy 10: y^2 11: y
_B = np.zeros((12, 12))  # columns: row-x (6 values) then row-y (6 values)
_B[0, 0] = -1.0  # Lx vx = -1/Z
_B[4, 2] = 1.0  # Lx vz = x/Z
_B[6, 3] = 1.0  # Lx wx = xy
_B[3, 4] = -1.0  # Lx wy = -(1 + x^2)
_B[5, 4] = -1.0
_B[11, 5] = 1.0  # Lx wz = y
_B[0, 7] = -1.0  # Ly vy = -1/Z
_B[8, 8] = 1.0  # Ly vz = y/Z
_B[3, 9] = 1.0  # Ly wx = 1 + y^2
_B[10, 9] = 1.0
_B[6, 10] = -1.0  # Ly wy = -xy
_B[7, 11] = -1.0  # Ly wz = -x


class FastPointIBVS:
    r"""Preallocated IBVS step for ``n`` points, 6 DOF.

    Parameters
    ----------
    n : int
        Number of points (>= 3).
    gain : float
        λ [1/s].
    L_from : {"current", "desired", "mean"}
        L̂ choice; for ``"desired"``/``"mean"`` call :meth:`set_desired` first.
    weights : (float, float), optional
        Row scales ``(wx, wy)`` applied to the error and to L (``(fx, fy)``: the law in pixels,
        as ``FeatureSet.from_points(..., weights=[(fx, fy)] * n)``). Default ``(1, 1)``.

    Call
    ----
    ``v = fast(xy, Z, xy_star)``: ``xy``, ``xy_star`` (n, 2) normalized, ``Z`` (n,) [m];
    returns the camera twist (6,) [m/s, rad/s] (a fresh array). ``fast.e`` (2n,) and
    ``fast.L`` (2n, 6) hold the last error and L (views, overwritten next call).
    """

    def __init__(self, n: int, gain: float = 0.5, L_from: str = "current", weights=(1.0, 1.0)):
        if n < 3:
            raise ValueError(f"n: expected >= 3 points, got {n}")
        if L_from not in ("current", "desired", "mean"):
            raise ValueError(f"L_from: expected 'current', 'desired' or 'mean', got {L_from!r}")
        self.n, self.gain, self.L_from = n, float(gain), L_from
        self._u = np.ones((n, 3))
        self._w = np.ones((n, 4))
        self._M = np.empty((n, 3, 4))
        self._M2 = self._M.reshape(n, 12)
        self._L12 = np.empty((n, 12))
        self.L = self._L12.reshape(2 * n, 6)
        self._e2 = np.empty((n, 2))
        self.e = self._e2.reshape(2 * n)
        self._A = np.empty((6, 6))
        self._b = np.empty(6)
        self._Lstar: np.ndarray | None = None
        self._Pstar: np.ndarray | None = None
        self._Lmean = np.empty((2 * n, 6))
        wx, wy = (float(w) for w in weights)
        self._wxy = None if (wx, wy) == (1.0, 1.0) else np.array([wx, wy])
        self._wrow = None if self._wxy is None else np.repeat(self._wxy, 6)  # per column of _L12

    def _build(self, xy, Z) -> None:
        self._u[:, 1:] = xy
        np.divide(1.0, Z, out=self._w[:, 0])
        self._w[:, 1:3] = xy
        np.multiply(self._u[:, :, None], self._w[:, None, :], out=self._M)
        np.dot(self._M2, _B, out=self._L12)
        if self._wrow is not None:
            self._L12 *= self._wrow

    def set_desired(self, xy_star, Z_star) -> None:
        """Store L* (and its pseudo-inverse) from the desired points (n, 2) and depths (n,)."""
        self._build(np.asarray(xy_star, dtype=float), np.asarray(Z_star, dtype=float))
        Ls = self._Lstar = self.L.copy()
        c, x, info = lapack.dposv(Ls.T @ Ls, Ls.T)
        if info != 0:
            raise SingularInteraction("L* is rank deficient", np.zeros(0), 0, 6, self._Lstar)
        self._Pstar = x

    def __call__(self, xy, Z, xy_star):
        np.subtract(xy, xy_star, out=self._e2)
        if self._wxy is not None:
            self._e2 *= self._wxy
        if self.L_from == "desired":
            return (-self.gain) * (self._Pstar @ self.e)
        self._build(xy, Z)
        L = self.L
        if self.L_from == "mean":
            np.add(L, self._Lstar, out=self._Lmean)
            self._Lmean *= 0.5
            L = self._Lmean
        np.dot(L.T, L, out=self._A)
        np.dot(L.T, self.e, out=self._b)
        c, v, info = lapack.dposv(self._A, self._b, overwrite_a=1, overwrite_b=1)
        if info != 0:
            raise SingularInteraction(f"L̂ᵀL̂ not positive definite (LAPACK dposv info={info})", np.zeros(0), 0, 6, L)
        return v * (-self.gain)
