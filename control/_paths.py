r"""Planar paths :math:`p(u) = (x(u), y(u))` with exact derivatives.

Every path exposes ``derivatives(u, order)`` returning the position and its first ``order``
derivatives with respect to the path parameter ``u`` (not arc length), each of shape (N, 2)
[m, m/u, m/u², m/u³]. From those the base class derives, exactly (no finite differences):

.. math::

    v_p = \sqrt{x'^2 + y'^2}, \qquad
    \kappa = \frac{x' y'' - y' x''}{v_p^3}, \qquad
    s(u) = \int_{u_0}^{u} v_p \, du .

Concrete paths: :class:`SplinePath` (C² interpolating cubic spline), :class:`HermitePath`
(quintic Hermite between two poses, see :func:`path_between_poses`), :class:`ClothoidPath`
(piecewise-linear curvature in arc length: lines, arcs and clothoids) and
:class:`ParametricPath` (user callables).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from vservo.vision import Mat, Vec

from ._spline import CubicSpline  # scipy.interpolate costs 0.3-0.9 s of start-up: see _spline

__all__ = [
    "Path",
    "SplinePath",
    "HermitePath",
    "ClothoidPath",
    "ParametricPath",
    "path_between_poses",
]

# 5-point Gauss-Legendre nodes/weights on [0, 1]
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W

#: tangents of neighbouring samples more than this apart mark a reversal (a cusp): a real turn
#: that sharp between two samples Δs apart would have a radius under 2Δs/π, below the sampling
CUSP_TANGENT_TURN_RAD = math.pi / 2


class Path:
    """Base class of a planar path on ``u in [u_min, u_max]``.

    Subclasses implement :meth:`derivatives` and set ``u_min``, ``u_max`` and
    ``breakpoints`` (parameters where a derivative of order >= 2 may be discontinuous, e.g.
    spline knots; the velocity profile puts grid nodes there so curvature kinks are seen).
    """

    u_min: float
    u_max: float
    breakpoints: Vec

    # -- to implement ---------------------------------------------------------------
    def derivatives(self, u, order: int = 2) -> list[Mat]:
        """Position and derivatives w.r.t. ``u``.

        Parameters
        ----------
        u : array_like, shape (N,)
            Path parameters in ``[u_min, u_max]``.
        order : int
            Highest derivative (0..3).

        Returns
        -------
        list of ndarray, each shape (N, 2)
            ``[p, p', p'', p''']`` truncated to ``order + 1`` entries.
        """
        raise NotImplementedError

    # -- derived quantities -----------------------------------------------------------
    def _u(self, u) -> Vec:
        u = np.atleast_1d(np.asarray(u, dtype=float))
        tol = 1e-9 * max(1.0, abs(self.u_max - self.u_min))
        if np.any(u < self.u_min - tol) or np.any(u > self.u_max + tol) or not np.all(np.isfinite(u)):
            raise ValueError(
                f"u: expected values in [{self.u_min:g}, {self.u_max:g}], got range [{np.min(u):g}, {np.max(u):g}]"
            )
        return np.clip(u, self.u_min, self.u_max)

    def position(self, u) -> Mat:
        """Points ``p(u)``, shape (N, 2) [m]."""
        return self.derivatives(self._u(u), 0)[0]

    def speed(self, u) -> Vec:
        """Parametric speed :math:`v_p = |p'(u)|`, shape (N,) [m per unit u]."""
        d = self.derivatives(self._u(u), 1)[1]
        return np.hypot(d[:, 0], d[:, 1])

    def heading(self, u) -> Vec:
        """Tangent angle :math:`\\operatorname{atan2}(y', x')`, shape (N,) [rad], not unwrapped."""
        d = self.derivatives(self._u(u), 1)[1]
        return np.arctan2(d[:, 1], d[:, 0])

    def curvature(self, u) -> Vec:
        """Signed curvature :math:`\\kappa(u)`, shape (N,) [1/m] (positive turning left)."""
        _, d1, d2 = self.derivatives(self._u(u), 2)
        vp2 = d1[:, 0] ** 2 + d1[:, 1] ** 2
        return (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / vp2**1.5

    def geometry(self, u) -> dict[str, Vec]:
        """All first/second-order quantities at ``u`` in one evaluation.

        Returns
        -------
        dict
            ``p`` (N, 2) [m], ``vp`` (N,) [m/u], ``vp_du`` :math:`dv_p/du` (N,),
            ``heading`` (N,) [rad], ``kappa`` (N,) [1/m], and with a 3rd derivative
            ``dkappa_du`` (N,) [1/(m u)].
        """
        u = self._u(u)
        p, d1, d2, d3 = self.derivatives(u, 3)
        vp2 = d1[:, 0] ** 2 + d1[:, 1] ** 2
        vp = np.sqrt(vp2)
        cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
        dot = d1[:, 0] * d2[:, 0] + d1[:, 1] * d2[:, 1]
        kappa = cross / vp**3
        dcross = d1[:, 0] * d3[:, 1] - d1[:, 1] * d3[:, 0]
        dkappa = dcross / vp**3 - 3.0 * cross * dot / vp**5
        return {
            "p": p,
            "vp": vp,
            "vp_du": dot / vp,
            "heading": np.arctan2(d1[:, 1], d1[:, 0]),
            "kappa": kappa,
            "dkappa_du": dkappa,
        }

    def _cell_lengths(self, u_nodes: Vec) -> Vec:
        """Arc length of each cell ``[u_nodes[i], u_nodes[i+1]]`` by 5-point Gauss-Legendre."""
        du = np.diff(u_nodes)
        uq = u_nodes[:-1, None] + du[:, None] * _GL_X[None, :]
        d = self.derivatives(uq.ravel(), 1)[1]
        vp = np.hypot(d[:, 0], d[:, 1]).reshape(uq.shape)
        return du * (vp @ _GL_W)

    def _arc_table(self) -> tuple[Vec, Vec]:
        tab = getattr(self, "_arc_cache", None)
        if tab is None:
            nodes = np.union1d(np.linspace(self.u_min, self.u_max, 513), self.breakpoints)
            nodes = nodes[(nodes >= self.u_min) & (nodes <= self.u_max)]
            s = np.concatenate([[0.0], np.cumsum(self._cell_lengths(nodes))])
            tab = (nodes, s)
            self._arc_cache = tab
        return tab

    def arc_length(self, u=None) -> Vec | float:
        """Arc length :math:`s(u)` from ``u_min`` [m]; the total length when ``u`` is None.

        Gauss-Legendre quadrature on a fixed table plus the partial cell: accurate to ~1e-10
        relative for smooth paths.
        """
        nodes, s = self._arc_table()
        if u is None:
            return float(s[-1])
        u = self._u(u)
        i = np.clip(np.searchsorted(nodes, u, side="right") - 1, 0, len(nodes) - 2)
        uq = nodes[i, None] + (u - nodes[i])[:, None] * _GL_X[None, :]
        d = self.derivatives(uq.ravel(), 1)[1]
        vp = np.hypot(d[:, 0], d[:, 1]).reshape(uq.shape)
        return s[i] + (u - nodes[i]) * (vp @ _GL_W)

    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(self.arc_length())

    def cusps(self, u=None) -> Vec:
        r"""Parameters where the path reverses its direction of travel (cusps), shape (K,).

        At a cusp :math:`p'(u) = 0` and the tangent turns by 180°; the curvature formula gives 0
        there (both :math:`x'` and :math:`y'` vanish, and on a straight reversal
        :math:`x'y'' - y'x'' = 0` everywhere), so a speed limit from the curvature alone would
        let a robot pass a reversal at full speed. A unicycle must stop there.

        Parameters
        ----------
        u : array_like, shape (N,), optional
            Samples to check, increasing; default 4097 uniform in ``u`` plus the breakpoints.

        Returns
        -------
        ndarray, shape (K,)
            For each pair of neighbouring samples whose tangents point more than
            :data:`CUSP_TANGENT_TURN_RAD` apart, the parameter of minimum :math:`|p'(u)|` between
            them (bounded scalar search on :math:`|p'|^2`). Empty for a path without reversals.
        """
        if u is None:
            u = np.union1d(np.linspace(self.u_min, self.u_max, 4097), self.breakpoints)
        u = self._u(u)
        d1 = self.derivatives(u, 1)[1]
        vp = np.hypot(d1[:, 0], d1[:, 1])
        scale = float(vp.max()) if vp.size else 0.0
        moving = vp > 1e-12 * max(scale, 1e-300)
        # neighbouring samples that move, compared across standing ones (|p'| = 0 at a node)
        idx = np.flatnonzero(moving)
        if idx.size < 2:
            return np.zeros(0)
        t = d1[idx] / vp[idx, None]
        cos = np.sum(t[:-1] * t[1:], axis=1)
        out = []
        turns = np.flatnonzero(cos < math.cos(CUSP_TANGENT_TURN_RAD))
        if turns.size:
            # scipy.optimize costs ~0.3 s to import: only a path that has a cusp pays for it
            from scipy.optimize import minimize_scalar
        for j in turns:
            a, b = float(u[idx[j]]), float(u[idx[j + 1]])
            # |p'|^2 is smooth at the cusp (|p'| has a kink): Brent's search converges on it
            res = minimize_scalar(
                lambda x: float(self.speed([x])[0]) ** 2,
                bounds=(a, b),
                method="bounded",
                options={"xatol": 1e-12 * max(1.0, abs(self.u_max - self.u_min))},
            )
            out.append(float(res.x) if res.success else 0.5 * (a + b))
        return np.array(out)

    def sample(self, n: int = 200) -> Mat:
        """``n`` points uniformly spaced in ``u``, shape (n, 2) [m] (for plots)."""
        return self.position(np.linspace(self.u_min, self.u_max, n))


class SplinePath(Path):
    r"""C² interpolating cubic spline through points.

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Waypoints [m], N >= 2, consecutive points distinct.
    u : array_like, shape (N,), optional
        Strictly increasing parameters of the points; default the cumulative chord length
        (so ``u`` is approximately arc length, in metres).
    bc_type : str or tuple
        Boundary condition passed to :class:`scipy.interpolate.CubicSpline`
        (``"natural"``: zero second derivative, so zero curvature at both ends;
        ``"not-a-knot"``; ``"clamped"``; ``"periodic"`` for closed point lists).
    """

    def __init__(self, points, u=None, bc_type="natural"):
        P = np.asarray(points, dtype=float)
        if P.ndim != 2 or P.shape[1] != 2:
            raise ValueError(f"points: expected shape (N, 2), got {P.shape}")
        if P.shape[0] < 2:
            raise ValueError(f"points: expected at least 2 points, got {P.shape[0]}")
        if not np.all(np.isfinite(P)):
            raise ValueError("points: expected finite values")
        if u is None:
            chord = np.hypot(*np.diff(P, axis=0).T)
            bad = np.flatnonzero(chord <= 1e-12)
            if bad.size:
                raise ValueError(
                    f"points: consecutive points {bad[0]} and {bad[0] + 1} coincide "
                    f"(chord-length parameter needs distinct points)"
                )
            u = np.concatenate([[0.0], np.cumsum(chord)])
        else:
            u = np.asarray(u, dtype=float)
            if u.shape != (P.shape[0],):
                raise ValueError(f"u: expected shape ({P.shape[0]},), got {u.shape}")
            bad = np.flatnonzero(~(np.diff(u) > 0))
            if bad.size:
                raise ValueError(
                    f"u: expected strictly increasing values, got u[{bad[0]}]={u[bad[0]]!r} "
                    f">= u[{bad[0] + 1}]={u[bad[0] + 1]!r}"
                )
        self.points = P
        self.knots = u
        self._cs = CubicSpline(u, P, bc_type=bc_type, axis=0)
        self.u_min, self.u_max = float(u[0]), float(u[-1])
        self.breakpoints = u.copy()

    def derivatives(self, u, order: int = 2) -> list[Mat]:
        u = np.asarray(u, dtype=float)
        return self._cs.derivatives(u, order)


class HermitePath(Path):
    r"""Quintic Hermite curve on ``u in [0, 1]`` with given end positions and derivatives.

    .. math::

        p(u) = \sum_j H_j(u)\, c_j, \quad
        c = (p_0, p_0', p_0'', p_1, p_1', p_1'')

    with the quintic Hermite basis :math:`H_j`. Exact derivatives to order 3.

    Parameters
    ----------
    p0, d0, a0, p1, d1, a1 : array_like, shape (2,)
        Position [m], first [m/u] and second [m/u²] derivatives at ``u = 0`` and ``u = 1``.
    """

    # coefficient matrix: p(u) = [1, u, u^2, u^3, u^4, u^5] @ M @ c
    _M = np.array(
        [
            [1, 0, 0, 0, 0, 0],
            [0, 1, 0, 0, 0, 0],
            [0, 0, 0.5, 0, 0, 0],
            [-10, -6, -1.5, 10, -4, 0.5],
            [15, 8, 1.5, -15, 7, -1],
            [-6, -3, -0.5, 6, -3, 0.5],
        ],
        dtype=float,
    )

    def __init__(self, p0, d0, p1, d1, a0=(0.0, 0.0), a1=(0.0, 0.0)):
        c = np.array([p0, d0, a0, p1, d1, a1], dtype=float)
        if c.shape != (6, 2) or not np.all(np.isfinite(c)):
            raise ValueError("HermitePath: expected six finite 2-vectors (p0, d0, a0, p1, d1, a1)")
        if np.hypot(*c[1]) <= 0 or np.hypot(*c[4]) <= 0:
            raise ValueError("HermitePath: end tangents d0, d1 must be non-zero")
        self._coef = self._M @ c  # (6, 2) power-basis coefficients
        self.u_min, self.u_max = 0.0, 1.0
        self.breakpoints = np.array([0.0, 1.0])

    def derivatives(self, u, order: int = 2) -> list[Mat]:
        u = np.asarray(u, dtype=float)
        out = []
        coef = self._coef
        for _ in range(order + 1):
            out.append(np.polynomial.polynomial.polyval(u, coef).T.reshape(-1, 2))
            coef = coef[1:] * np.arange(1, coef.shape[0])[:, None]
            if coef.shape[0] == 0:
                coef = np.zeros((1, 2))
        return out


def path_between_poses(q_start, q_goal, tangent_length=None, kappa_start=0.0, kappa_end=0.0) -> HermitePath:
    r"""Smooth curve from pose ``q_start`` to pose ``q_goal`` (e.g. start -> pre-goal).

    A quintic Hermite curve with end tangents along the headings, of magnitude
    ``tangent_length``, and second derivatives giving the end curvatures (default 0: the
    robot leaves and arrives driving straight).

    Parameters
    ----------
    q_start, q_goal : array_like, shape (3,)
        Poses (x [m], y [m], phi [rad]) in the world frame.
    tangent_length : float, optional
        :math:`|p'(0)| = |p'(1)|` [m]; default the distance between the two positions
        (at least 1e-3 m). Larger values give wider, rounder curves.
    kappa_start, kappa_end : float
        Curvature [1/m] at the ends.

    Returns
    -------
    HermitePath
        Parameter ``u in [0, 1]``.
    """
    qs = np.asarray(q_start, dtype=float).reshape(-1)
    qg = np.asarray(q_goal, dtype=float).reshape(-1)
    if qs.shape != (3,) or qg.shape != (3,):
        raise ValueError(f"q_start, q_goal: expected shape (3,), got {qs.shape} and {qg.shape}")
    dist = float(np.hypot(*(qg[:2] - qs[:2])))
    L = max(dist, 1e-3) if tangent_length is None else float(tangent_length)
    if not L > 0:
        raise ValueError(f"tangent_length: expected > 0 m, got {tangent_length!r}")
    t0 = np.array([math.cos(qs[2]), math.sin(qs[2])])
    t1 = np.array([math.cos(qg[2]), math.sin(qg[2])])
    n0 = np.array([-t0[1], t0[0]])
    n1 = np.array([-t1[1], t1[0]])
    # p'' = kappa |p'|^2 n when p'' is normal to the tangent
    return HermitePath(qs[:2], L * t0, qg[:2], L * t1, a0=kappa_start * L * L * n0, a1=kappa_end * L * L * n1)


class ClothoidPath(Path):
    r"""Path with curvature piecewise linear in arc length (lines, arcs, clothoids).

    Parameterized by arc length ``u = s``. Derivatives are exact:
    :math:`p' = (\cos\phi, \sin\phi)`, :math:`p'' = \kappa (-\sin\phi, \cos\phi)`,
    :math:`\phi(s) = \phi_0 + \int_0^s \kappa`. Positions are integrated by Gauss-Legendre
    quadrature (~1e-12 m).

    Parameters
    ----------
    s_knots : array_like, shape (K,)
        Increasing arc lengths [m], starting at 0.
    kappa_knots : array_like, shape (K,)
        Curvature [1/m] at the knots; linear in between.
    start : array_like, shape (3,)
        Start pose (x, y, phi) [m, m, rad].
    """

    def __init__(self, s_knots, kappa_knots, start=(0.0, 0.0, 0.0)):
        s = np.asarray(s_knots, dtype=float)
        k = np.asarray(kappa_knots, dtype=float)
        if s.ndim != 1 or s.shape != k.shape or s.size < 2:
            raise ValueError(f"s_knots, kappa_knots: expected equal 1-D shapes (K>=2,), got {s.shape}, {k.shape}")
        if s[0] != 0 or not np.all(np.diff(s) > 0):
            raise ValueError("s_knots: expected strictly increasing values starting at 0")
        self._s, self._k = s, k
        self._q0 = np.asarray(start, dtype=float)
        # heading at knots (exact: integral of a linear function)
        self._phi = self._q0[2] + np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * np.diff(s))])
        self.u_min, self.u_max = 0.0, float(s[-1])
        self.breakpoints = s.copy()
        # position table on a fine grid
        nodes = np.union1d(np.linspace(0.0, s[-1], 2049), s)
        self._nodes = nodes
        ds = np.diff(nodes)
        sq = nodes[:-1, None] + ds[:, None] * _GL_X[None, :]
        ph = self._heading(sq.ravel()).reshape(sq.shape)
        dx = ds * (np.cos(ph) @ _GL_W)
        dy = ds * (np.sin(ph) @ _GL_W)
        self._xy = self._q0[:2] + np.column_stack(
            [np.concatenate([[0.0], np.cumsum(dx)]), np.concatenate([[0.0], np.cumsum(dy)])]
        )

    def _kappa(self, s):
        return np.interp(s, self._s, self._k)

    def _dkappa(self, s):
        i = np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._s) - 2)
        return (self._k[i + 1] - self._k[i]) / (self._s[i + 1] - self._s[i])

    def _heading(self, s):
        s = np.asarray(s, dtype=float)
        i = np.clip(np.searchsorted(self._s, s, side="right") - 1, 0, len(self._s) - 2)
        ds = s - self._s[i]
        slope = (self._k[i + 1] - self._k[i]) / (self._s[i + 1] - self._s[i])
        return self._phi[i] + self._k[i] * ds + 0.5 * slope * ds * ds

    def derivatives(self, u, order: int = 2) -> list[Mat]:
        s = np.asarray(u, dtype=float)
        out = []
        if order >= 0:
            j = np.clip(np.searchsorted(self._nodes, s, side="right") - 1, 0, len(self._nodes) - 2)
            h = s - self._nodes[j]
            sq = self._nodes[j, None] + h[:, None] * _GL_X[None, :]
            ph = self._heading(sq.ravel()).reshape(sq.shape)
            out.append(self._xy[j] + h[:, None] * np.column_stack([np.cos(ph) @ _GL_W, np.sin(ph) @ _GL_W]))
        ph = self._heading(s)
        c, sn = np.cos(ph), np.sin(ph)
        k = self._kappa(s)
        if order >= 1:
            out.append(np.column_stack([c, sn]))
        if order >= 2:
            out.append(np.column_stack([-k * sn, k * c]))
        if order >= 3:
            dk = self._dkappa(s)
            out.append(np.column_stack([-dk * sn - k * k * c, dk * c - k * k * sn]))
        return out


class ParametricPath(Path):
    """Path from a user callable.

    Parameters
    ----------
    fun : callable
        ``fun(u, order) -> [p, p', ...]``, ``u`` shape (N,), each output shape (N, 2),
        ``order + 1`` arrays (order up to 3).
    u_range : (float, float)
        Parameter interval.
    breakpoints : sequence of float
        Parameters with derivative discontinuities (optional).
    """

    def __init__(self, fun: Callable, u_range: Sequence[float], breakpoints: Sequence[float] = ()):
        self._fun = fun
        self.u_min, self.u_max = float(u_range[0]), float(u_range[1])
        if not self.u_max > self.u_min:
            raise ValueError(f"u_range: expected u_min < u_max, got {tuple(u_range)}")
        self.breakpoints = np.unique(np.concatenate([[self.u_min, self.u_max], np.asarray(breakpoints, float)]))

    def derivatives(self, u, order: int = 2) -> list[Mat]:
        out = self._fun(np.asarray(u, dtype=float), order)
        return [np.asarray(a, dtype=float).reshape(-1, 2) for a in out[: order + 1]]
