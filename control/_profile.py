r"""Time-optimal velocity profile along a path (turning-point method).

Path :math:`p(u)`, schedule :math:`u(t)`, speed :math:`v = v_p(u)\,\dot u`. Constraints:

.. math::

    \Big(\frac{a_t}{a_{t,max}}\Big)^2 + \Big(\frac{a_r}{a_{r,max}}\Big)^2 \le 1, \quad
    a_t = v_p'\dot u^2 + v_p \ddot u, \quad a_r = v^2 \kappa, \quad
    v \le v_{max}, \quad v \le \frac{r\,\omega_{w,max}}{1 + |\kappa| b/2}.

Method (Lepetič et al. 2003). Turning points (TPs) are the local maxima of :math:`|\kappa|`
(including flat maxima -- every node of a constant-curvature arc -- kinks at spline knots,
which are grid nodes, and maxima at the path ends); at a TP :math:`v = \min(\sqrt{a_{r,max}/|\kappa|},
v_{max}, v_{wheel})`. From each TP the maximum-acceleration curve is integrated forward and the
maximum-deceleration curve backward until the ellipse radicand turns negative; start and end
speeds are extra TPs; the profile is the minimum of all these curves.

Implementation. With :math:`w = v^2` and arc length :math:`ds = v_p\,du`, the SPEC's equation
for :math:`\ddot u` is :math:`dw/ds = 2 a_t` (since :math:`a_t = v\,dv/ds`). On a dense grid
each cell is crossed with the largest *constant* :math:`a_t` for which the ellipse holds at
both cell ends (a quadratic in :math:`a_t`), so the discrete profile satisfies the ellipse at
every node by construction. All forward curves are solutions of the same ODE, which cannot
cross; their minimum is therefore obtained in one sweep that restarts at each TP with
``w = min(w, w_TP)`` and marks a curve dead (``inf``) where its radicand turns negative; the
same backwards. The velocity-only limits (:math:`v_{max}`, wheels) clip the sweeps at every
node. Time :math:`t(u) = \int du/\dot u` is exact for constant acceleration per cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from numpy.typing import NDArray

from vservo.vision import Mat, Vec

from ._paths import Path
from ._robot import DiffDrive
from ._trajectory import Trajectory

__all__ = ["InfeasibleProfile", "Profile", "velocity_profile", "turning_points"]


class InfeasibleProfile(ValueError):
    """No velocity profile satisfies the request.

    Attributes
    ----------
    u : float
        Path parameter where the conflict is.
    reason : str
        Which constraint (``"v_start"``, ``"v_end"``, ...) and why.
    """

    def __init__(self, message: str, u: float | None = None, reason: str = ""):
        super().__init__(message)
        self.u = u
        self.reason = reason


def turning_points(abs_kappa: Vec, rtol: float = 1e-9) -> tuple[NDArray[np.bool_], list[tuple[int, int]]]:
    """Local maxima of :math:`|\\kappa|` on grid nodes, flat maxima included.

    Parameters
    ----------
    abs_kappa : ndarray, shape (N,)
        :math:`|\\kappa|` at the grid nodes [1/m].
    rtol : float
        Differences below ``rtol * max|kappa|`` count as flat.

    Returns
    -------
    mask : ndarray of bool, shape (N,)
        Nodes that belong to a maximum (every node of a plateau maximum).
    runs : list of (int, int)
        First and last node index of each maximum (equal for a strict maximum).
    """
    ak = np.asarray(abs_kappa, float)
    n = ak.size
    if n < 2:
        return np.ones(n, bool), [(0, n - 1)] if n else []
    tol = rtol * max(float(ak.max()), 1e-300)
    d = np.diff(ak)
    sgn = np.where(d > tol, 1, np.where(d < -tol, -1, 0))
    idx = np.arange(n - 1)
    # left slope of node i = last nonzero sgn[j], j < i (default +1: the start counts as rising)
    last = np.maximum.accumulate(np.where(sgn != 0, idx, -1))
    left = np.ones(n, int)
    left[1:] = np.where(last >= 0, sgn[np.maximum(last, 0)], 1)
    # right slope of node i = first nonzero sgn[j], j >= i (default -1: the end counts as falling)
    nxt = np.minimum.accumulate(np.where(sgn != 0, idx, n)[::-1])[::-1]
    right = -np.ones(n, int)
    right[:-1] = np.where(nxt < n, sgn[np.minimum(nxt, n - 2)], -1)
    mask = (left > 0) & (right < 0)
    runs = []
    if mask.any():
        edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
        runs = [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2])]
    return mask, runs


def _max_accel(a: float, w: float, h: float, b: float, inv_at2: float) -> float:
    """The largest constant ``a'' <= a`` keeping the ellipse at a point ``h`` into the cell with
    ``|kappa|/a_r = b``: ``(a''/a_t)^2 + ((w + 2 a'' h) b)^2 <= 1`` (``a`` itself if it holds)."""
    z = (w + 2.0 * a * h) * b
    if a * a * inv_at2 + z * z <= 1.0:
        return a
    b2 = b * b
    A = inv_at2 + 4.0 * b2 * h * h
    B = 4.0 * b2 * w * h
    C = (b * w) ** 2 - 1.0
    disc = B * B - 4.0 * A * C
    return min(a, (-B + math.sqrt(disc if disc > 0.0 else 0.0)) / (2.0 * A))


def _sweep(
    w0: float, ds: list, kap: list, flag: list, kin: list, hin: list, soft: list, wtp: list, at: float, ar: float
):
    """Maximum-acceleration sweep over nodes 0..N (see module docstring).

    ``ds[c]``: cell lengths (N); ``kap``, ``soft``, ``wtp``: per node (N+1): |kappa|, velocity-only
    limit on w, and the TP restart value (inf where no TP); ``kin[3c:3c+3]``, ``hin[3c:3c+3]``:
    |kappa|/a_r at the interior samples of cell c and their distance from its start, checked
    where ``flag[c]`` (see :func:`_inner_checks`). The constant acceleration of a cell holds
    the ellipse at both ends and at the samples. Returns
    (w, src): w per node (inf = no curve alive) and the node index where the curve through
    each node started.
    """
    n = len(ds)
    W = [0.0] * (n + 1)
    S = [0] * (n + 1)
    w = min(w0, soft[0])
    src = 0
    W[0] = w
    inv_at2 = 1.0 / (at * at)
    inf = math.inf
    inv_ar = 1.0 / ar
    for c in range(n):
        if w < inf:
            h = ds[c]
            z0 = w * kap[c] * inv_ar
            if z0 > 1.0 + 1e-9:
                w = inf
            else:
                b = kap[c + 1] * inv_ar
                C = (b * w) ** 2 - 1.0
                if C > 1e-12:
                    w = inf
                else:
                    a = at * math.sqrt(max(0.0, 1.0 - z0 * z0))
                    z = (w + 2.0 * a * h) * b
                    if a * a * inv_at2 + z * z > 1.0:  # the end binds (checked inline: the common case)
                        a = _max_accel(a, w, h, b, inv_at2)
                    if flag[c]:
                        for i in range(3 * c, 3 * c + 3):
                            bj = kin[i]
                            if bj > b:  # a sample below the end's |kappa| is implied by the end
                                hj = hin[i]
                                z = (w + 2.0 * a * hj) * bj
                                if a * a * inv_at2 + z * z > 1.0:
                                    a = _max_accel(a, w, hj, bj, inv_at2)
                    if a < 0.0:
                        a = 0.0
                    w = w + 2.0 * a * h
        k = c + 1
        sk = soft[k]
        if w > sk:
            w = sk
            src = k
        tk = wtp[k]
        if tk <= w:
            w = tk
            src = k
        W[k] = w
        S[k] = src
    return W, S


def _inner_checks(k_in: Mat, h_in: Mat, k_end: Vec, ar: float) -> tuple[list, list, list]:
    """The sweep's per-cell interior data (sweep order): ``flag`` (N,), ``|kappa|/a_r`` (3N,), distances (3N,).

    Within a cell the sweep's w is non-decreasing from the start (a >= 0), so a sample whose
    |kappa| is at most the cell end's is implied by the end's ellipse (smaller w times smaller
    |kappa|): ``flag[c]`` marks the cells with a sample above their end's |kappa|.
    """
    flag = cast(list, (k_in > k_end[:, None]).any(axis=1).tolist())
    return flag, (k_in / ar).ravel().tolist(), h_in.ravel().tolist()


@dataclass(frozen=True, eq=False)
class Profile:
    """A velocity profile on a grid of path parameters (nodes ``0..N``).

    Attributes
    ----------
    path : Path
    u : ndarray, shape (N+1,)
        Grid of path parameters (includes the path's breakpoints).
    s : ndarray, shape (N+1,)
        Arc length at the nodes [m].
    kappa : ndarray, shape (N+1,)
        Signed curvature [1/m].
    vp : ndarray, shape (N+1,)
        Parametric speed :math:`|p'(u)|` [m/u].
    v : ndarray, shape (N+1,)
        Speed [m/s].
    u_dot : ndarray, shape (N+1,)
        :math:`\\dot u(u) = v / v_p` [u/s].
    t : ndarray, shape (N+1,)
        Time at the nodes, :math:`t(u)` [s].
    a_t_cells : ndarray, shape (N,)
        Constant tangential acceleration in each cell [m/s²].
    at_max, ar_max, v_max : float
        Limits used [m/s², m/s², m/s].
    wheel : DiffDrive or None
    turning_points_u : list of float
        Parameters of the curvature maxima (for a flat maximum: its first and last node).
    """

    path: Path
    u: Vec
    s: Vec
    kappa: Vec
    vp: Vec
    v: Vec
    u_dot: Vec
    t: Vec
    a_t_cells: Vec
    at_max: float
    ar_max: float
    v_max: float
    wheel: DiffDrive | None
    turning_points_u: list
    v_start: float = 0.0
    v_end: float = 0.0
    kappa_samples: Mat | None = None
    s_samples: Mat | None = None
    extra: dict = field(default_factory=dict, compare=False)

    @property
    def traversal_time(self) -> float:
        """Total time [s]."""
        return float(self.t[-1])

    @property
    def max_speed(self) -> float:
        """Largest speed [m/s]."""
        return float(self.v.max())

    @property
    def a_r(self) -> Vec:
        """Radial acceleration :math:`v^2\\kappa` at the nodes [m/s²], shape (N+1,)."""
        return self.v**2 * self.kappa

    @property
    def a_t(self) -> Vec:
        """Tangential acceleration per node [m/s²] (the larger-magnitude adjacent cell), (N+1,)."""
        a = self.a_t_cells
        left = np.concatenate([[a[0]], a])
        right = np.concatenate([a, [a[-1]]])
        return np.where(np.abs(left) > np.abs(right), left, right)

    @property
    def ellipse_ratio(self) -> Vec:
        """:math:`(a_t/a_{t,max})^2 + (a_r/a_{r,max})^2` per node (worst adjacent cell), (N+1,)."""
        return (self.a_t / self.at_max) ** 2 + (self.a_r / self.ar_max) ** 2

    @property
    def max_ellipse_ratio(self) -> float:
        """Largest ellipse ratio at the nodes and inside the cells (<= 1 for a valid profile).

        Inside a cell ``w = v^2`` is linear in arc length (constant a_t); the ratio is evaluated
        there at the interior samples ``s_samples`` with |kappa| ``kappa_samples`` (``CELL_SAMPLES``
        per cell), the points where the solver holds it, besides :attr:`ellipse_ratio` at the nodes.
        """
        r = float(self.ellipse_ratio.max())
        if self.kappa_samples is not None and self.s_samples is not None:
            w = self.v[:-1, None] ** 2 + 2.0 * self.a_t_cells[:, None] * (self.s_samples - self.s[:-1, None])
            inner = (self.a_t_cells[:, None] / self.at_max) ** 2 + (w * self.kappa_samples / self.ar_max) ** 2
            r = max(r, float(inner.max()))
        return r

    @property
    def max_wheel_ratio(self) -> float:
        """Max of :math:`(|v| + |\\omega| b/2) / (r\\omega_{w,max})` (0 without wheel limits)."""
        if self.wheel is None:
            return 0.0
        return float(np.max(self.v * (1 + 0.5 * self.wheel.b * np.abs(self.kappa)) / self.wheel.v_wheel_max))

    # -- schedule --------------------------------------------------------------------
    def _locate(self, t):
        t = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, self.t[-1])
        c = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2)
        tau = t - self.t[c]
        a = self.a_t_cells[c]
        v = np.maximum(self.v[c] + a * tau, 0.0)
        s = np.minimum(self.s[c] + self.v[c] * tau + 0.5 * a * tau * tau, self.s[c + 1])
        ds = self.s[c + 1] - self.s[c]
        frac = np.where(ds > 0, (s - self.s[c]) / np.where(ds > 0, ds, 1.0), 0.0)
        u = self.u[c] + frac * (self.u[c + 1] - self.u[c])
        # one Newton step on s(u) = s (exact arc length of the path)
        vp = self.path.speed(u)
        u = np.clip(u + (s - self.path.arc_length(u)) / vp, self.path.u_min, self.path.u_max)
        return u, v, a

    def u_of_t(self, t) -> Vec:
        """Schedule :math:`u(t)`, shape like ``t`` (clipped to ``[0, traversal_time]``)."""
        return self._locate(t)[0]

    def speed_at(self, t) -> Vec:
        """Speed :math:`v(t)` [m/s]."""
        return self._locate(t)[1]

    def u_dot_of_u(self, u) -> Vec:
        """:math:`\\dot u(u)` by interpolation of ``w = v^2`` in arc length."""
        s = self.path.arc_length(u)
        w = np.interp(s, self.s, self.v**2)
        return np.sqrt(w) / self.path.speed(u)

    def trajectory(self, Ts: float) -> Trajectory:
        """Reference trajectory sampled every ``Ts`` [s].

        Samples ``t_k = k Ts`` for ``k = 0 .. ceil(T / Ts)``; samples after the end hold the
        end point. Fields x, y [m], phi [rad] (path tangent, unwrapped), v [m/s],
        omega = kappa v [rad/s], a [m/s²], alpha = (dkappa/ds) v² + kappa a [rad/s²].
        """
        if not Ts > 0:
            raise ValueError(f"Ts: expected > 0 s, got {Ts!r}")
        T = self.traversal_time
        K = int(math.ceil(T / Ts - 1e-9))
        tk = np.arange(K + 1) * Ts
        u, v, a = self._locate(tk)
        after = tk > T
        v = np.where(after, self.v[-1], v)
        a = np.where(after, 0.0, a)
        g = self.path.geometry(u)
        kappa = g["kappa"]
        dk_ds = g["dkappa_du"] / g["vp"]
        phi = np.unwrap(g["heading"])
        return Trajectory(
            t=np.asarray(tk, float),
            x=g["p"][:, 0],
            y=g["p"][:, 1],
            phi=phi,
            v=v,
            omega=kappa * v,
            a=a,
            alpha=dk_ds * v * v + kappa * a,
            Ts=float(Ts),
            name="profile",
            meta={"q0": (float(g["p"][0, 0]), float(g["p"][0, 1]), float(phi[0])), "u": u},
        )

    def to_columns(self) -> dict[str, Vec]:
        """Per-node columns for a CSV: u, s, x, y, kappa, v, u_dot, t, a_t, a_r, ellipse_ratio."""
        p = self.path.position(self.u)
        return {
            "u": self.u,
            "s": self.s,
            "x": p[:, 0],
            "y": p[:, 1],
            "kappa": self.kappa,
            "v": self.v,
            "u_dot": self.u_dot,
            "t": self.t,
            "a_t": self.a_t,
            "a_r": self.a_r,
            "ellipse_ratio": self.ellipse_ratio,
        }


#: Interior samples per cell where the sweeps also hold the ellipse (``_cell_curvature``): with
#: the nodes, 4 sub-intervals; between samples the ratio can exceed 1 by O((h/4)^2 kappa''),
#: under 1e-4 on the test paths (the profile must hold it to 1e-3).
CELL_SAMPLES = 3
#: A curvature maximum is reported as a turning point when it stands out from its surroundings
#: by this fraction of max|kappa| (its prominence): the speed limit sqrt(a_r/|kappa|) of a lower
#: bump differs by < 0.05 % from its neighbours', below what the profile resolves; the spline
#: wiggle of dense or rounded samples (1e-12 m on 1e-4 m spacing) is ~1e-4 of max|kappa|.
TP_PROMINENCE = 1e-3


#: ... and by this multiple of the curvature's knot-scale noise, the median |second difference|
#: of |kappa| over the grid: a smooth curvature has second differences ~kappa'' h^2 (tiny), an
#: interpolating spline through noisy samples (1e-11 m rounding at 0.16 mm spacing: 27,000
#: maxima) oscillates node to node with second differences 2-4x its amplitude, so 10x that
#: median lies above every oscillation and far below a real bump of the curvature.
TP_NOISE = 10.0


def _prominence_threshold(ak: Vec) -> float:
    """Smallest prominence of a reported turning point: ``TP_PROMINENCE``, ``TP_NOISE`` (see there)."""
    if ak.size < 3:
        return 0.0
    return max(TP_PROMINENCE * float(ak.max()), TP_NOISE * float(np.median(np.abs(np.diff(ak, 2)))))


def _cell_curvature(path: Path, u: Vec, ak: Vec, s: Vec) -> tuple[Vec, Mat, Mat]:
    """Per cell: the bound of |kappa| (N,) over the nodes and ``CELL_SAMPLES`` interior samples,
    |kappa| at those samples (N, CELL_SAMPLES) and their arc length (N, CELL_SAMPLES).

    The samples split each cell uniformly in ``u``; their arc length is taken proportional
    within the cell (the parametric speed varies by O(h) over a cell: the error is O(h^2),
    a shift of the check point, not of the constraint).
    """
    tau = np.arange(1, CELL_SAMPLES + 1) / (CELL_SAMPLES + 1)
    ui = u[:-1, None] + np.diff(u)[:, None] * tau[None, :]
    k_in = np.abs(path.curvature(ui.ravel())).reshape(ui.shape)
    si = s[:-1, None] + np.diff(s)[:, None] * tau[None, :]
    return np.maximum(np.maximum(ak[:-1], ak[1:]), k_in.max(axis=1)), k_in, si


def _prominent(ak: Vec, runs: list[tuple[int, int]], delta: float) -> list[tuple[int, int]]:
    """The maxima ``runs`` of ``ak`` that rise at least ``delta`` above the valleys around them.

    A hysteresis (zig-zag) pass over the maxima: a maximum is kept once the curvature has
    fallen ``delta`` below it before reaching a higher one; of maxima closer than ``delta``
    the highest is kept. The path ends count as rising / falling (as in :func:`turning_points`).
    """
    if len(runs) < 2 or delta <= 0:
        return runs
    starts = np.array([a for a, _ in runs])
    ends = np.array([b for _, b in runs])
    # lowest |kappa| between consecutive maxima
    trough = np.array([ak[b : a + 1].min() for b, a in zip(ends[:-1], starts[1:])])
    top = ak[starts]
    keep: list[int] = []
    up, cand, low = True, 0, math.inf
    for i in range(1, len(runs)):
        t = float(trough[i - 1])
        if up:
            low = min(low, t)
            if top[cand] - low >= delta:
                keep.append(cand)
                up = False
            elif top[i] > top[cand]:
                cand, low = i, math.inf
                continue
            else:
                continue
        else:
            low = min(low, t)
        if top[i] - low >= delta:
            up, cand, low = True, i, math.inf
    if up:
        keep.append(cand)
    return [runs[i] for i in keep]


def _grid(path: Path, ds: float, n_min: int, n_max: int) -> Vec:
    L = path.length
    n = int(np.clip(math.ceil(L / ds), n_min, n_max))
    u = np.linspace(path.u_min, path.u_max, n + 1)
    bp = np.asarray(path.breakpoints, float)
    bp = bp[(bp > path.u_min) & (bp < path.u_max)]
    if bp.size:
        bp = np.unique(bp)
        u = np.union1d(u, bp)
        # drop nodes closer than 1e-6 of a cell to a breakpoint (keep the breakpoint): the
        # nearest breakpoint of each node by bisection, O(n log n) time and O(n) memory
        du = (path.u_max - path.u_min) / n
        j = np.searchsorted(bp, u)
        near = np.minimum(np.abs(u - bp[np.maximum(j - 1, 0)]), np.abs(u - bp[np.minimum(j, bp.size - 1)]))
        u = u[~((near > 0) & (near < 1e-6 * du))]
    return u


def velocity_profile(
    path: Path,
    at_max: float,
    ar_max: float,
    v_max: float = np.inf,
    wheel: DiffDrive | tuple | None = None,
    v_start: float = 0.0,
    v_end: float = 0.0,
    ds: float = 0.01,
    n_min: int = 1000,
    n_max: int = 8000,
) -> Profile:
    """Time-optimal velocity profile along ``path`` (turning-point method).

    Parameters
    ----------
    path : Path
        The geometric path.
    at_max : float
        Tangential acceleration limit :math:`a_{t,max}` [m/s²] (> 0).
    ar_max : float
        Radial acceleration limit :math:`a_{r,max}` [m/s²] (> 0).
    v_max : float
        Speed limit [m/s] (default none).
    wheel : DiffDrive or (r, b, omega_wheel_max), optional
        Differential-drive wheel-speed limit: :math:`v (1 + |\\kappa| b/2) \\le r\\,\\omega_{w,max}`.
    v_start, v_end : float
        Speeds at the path ends [m/s] (default 0: start and stop at rest).
    ds : float
        Target grid spacing in arc length [m]; the grid has between ``n_min`` and ``n_max``
        cells uniform in ``u``, plus the path's breakpoints.

    Returns
    -------
    Profile

    Raises
    ------
    InfeasibleProfile
        A start or end speed above its local limit, or too fast to brake/accelerate to the
        speed required at a turning point; the message gives ``u`` and the reason.
    ValueError
        Non-positive limits or negative speeds.
    """
    for name, val in (("at_max", at_max), ("ar_max", ar_max)):
        if not (np.isfinite(val) and val > 0):
            raise ValueError(f"{name}: expected a positive finite acceleration [m/s^2], got {val!r}")
    if not v_max > 0:
        raise ValueError(f"v_max: expected > 0 m/s, got {v_max!r}")
    for name, val in (("v_start", v_start), ("v_end", v_end)):
        if not (np.isfinite(val) and val >= 0):
            raise ValueError(f"{name}: expected a finite speed >= 0 m/s, got {val!r}")
    if wheel is not None and not isinstance(wheel, DiffDrive):
        wheel = DiffDrive(*wheel)
    at, ar = float(at_max), float(ar_max)

    u = _grid(path, ds, n_min, n_max)
    g = path.geometry(u)
    kappa, vp = g["kappa"], g["vp"]
    cusps = path.cusps(u)  # the curvature is 0 at a reversal: it must be caught by itself
    if cusps.size:
        raise InfeasibleProfile(
            f"path reverses direction at u={cusps[0]:g} (a cusp: the robot must stop there); split the path at the cusp",
            u=float(cusps[0]),
            reason="cusp",
        )
    if np.any(vp <= 1e-12):
        i = int(np.argmin(vp))
        raise ValueError(f"path: parametric speed |p'(u)| vanishes at u={u[i]:g} (cusp); reparameterize the path")
    s = np.concatenate([[0.0], np.cumsum(path._cell_lengths(u))])
    dsc = np.diff(s)
    ak = np.abs(kappa)
    kc, k_in, s_in = _cell_curvature(path, u, ak, s)
    with np.errstate(divide="ignore"):
        w_ell = np.where(ak > 0, ar / ak, np.inf)
    w_soft = np.full(u.size, float(v_max) ** 2)
    if wheel is not None:
        w_soft = np.minimum(w_soft, wheel.v_limit(kappa) ** 2)
    w_lim = np.minimum(w_ell, w_soft)
    mask, runs = turning_points(ak)
    mask &= ak > 1e-9
    runs = [r for r in runs if ak[r[0]] > 1e-9]
    # every local maximum restarts the sweeps (a restart never raises the profile, and the curves
    # need one at each node where they meet the limit); only the real maxima are reported. The
    # restart speed also holds in the two adjacent cells (a maximum between the nodes), so that
    # the sweeps can leave the turning point at constant speed.
    akn = np.maximum(np.concatenate([[kc[0]], kc]), np.concatenate([kc, [kc[-1]]]))
    with np.errstate(divide="ignore"):
        w_tp = np.where(mask, np.minimum(np.where(akn > 0, ar / akn, np.inf), w_soft), np.inf)
    runs = _prominent(ak, runs, _prominence_threshold(ak))

    def _why(k: int) -> str:
        lim = {"v_max": float(v_max) ** 2, "ellipse": w_ell[k]}
        if wheel is not None:
            lim["wheel"] = wheel.v_limit(kappa[k]) ** 2
        name = min(lim, key=lambda n: lim[n])
        return {
            "v_max": "v_max",
            "ellipse": f"radial limit sqrt(ar_max/|kappa|) with |kappa|={ak[k]:.4g} 1/m",
            "wheel": f"wheel-speed limit with |kappa|={ak[k]:.4g} 1/m",
        }[name]

    tol = 1e-9
    for name, val, k in (("v_start", v_start, 0), ("v_end", v_end, u.size - 1)):
        if val**2 > w_lim[k] * (1 + tol) + 1e-15:
            raise InfeasibleProfile(
                f"{name}={val:g} m/s exceeds the limit {math.sqrt(w_lim[k]):.4g} m/s at u={u[k]:g} ({_why(k)})",
                u=float(u[k]),
                reason=name,
            )

    kl, dl = ak.tolist(), dsc.tolist()
    h_in = s_in - s[:-1, None]  # interior samples' distance from the cell start, forward (N, 3)
    inner_f = _inner_checks(k_in, h_in, ak[1:], ar)
    # backwards the cells are crossed from their end: samples reversed, distances from the end
    inner_b = _inner_checks(k_in[::-1, ::-1], (s[1:, None] - s_in)[::-1, ::-1], ak[:-1][::-1], ar)
    Wf, Sf = _sweep(float(v_start) ** 2, dl, kl, *inner_f, w_soft.tolist(), w_tp.tolist(), at, ar)
    Wb, Sb = _sweep(float(v_end) ** 2, dl[::-1], kl[::-1], *inner_b, w_soft[::-1].tolist(), w_tp[::-1].tolist(), at, ar)
    Wf = np.asarray(Wf)
    Wb = np.asarray(Wb)[::-1]
    Sb = (u.size - 1) - np.asarray(Sb)[::-1]
    Sf = np.asarray(Sf)

    if v_start**2 > Wb[0] * (1 + tol) + 1e-15:
        k = int(Sb[0])
        what = "the end speed" if k == u.size - 1 else f"{math.sqrt(Wb[k]):.4g} m/s required at u={u[k]:g} ({_why(k)})"
        raise InfeasibleProfile(
            f"v_start={v_start:g} m/s: cannot brake within a_t,max={at:g} m/s^2 to {what}; "
            f"at most {math.sqrt(Wb[0]):.4g} m/s possible at the start",
            u=float(u[k]),
            reason="v_start",
        )
    if v_end**2 > Wf[-1] * (1 + tol) + 1e-15:
        k = int(Sf[-1])
        what = "from the start speed" if k == 0 else f"from {math.sqrt(Wf[k]):.4g} m/s at u={u[k]:g} ({_why(k)})"
        raise InfeasibleProfile(
            f"v_end={v_end:g} m/s: cannot accelerate within a_t,max={at:g} m/s^2 {what}; "
            f"at most {math.sqrt(Wf[-1]):.4g} m/s possible at the end",
            u=float(u[k]),
            reason="v_end",
        )

    w = np.minimum(np.minimum(Wf, Wb), w_lim)
    if not np.all(np.isfinite(w)):
        k = int(np.flatnonzero(~np.isfinite(w))[0])
        raise InfeasibleProfile(
            f"no speed bound at u={u[k]:g}: the path is unbounded (give v_max)", u=float(u[k]), reason="unbounded"
        )
    w[0], w[-1] = v_start**2, v_end**2
    v = np.sqrt(np.maximum(w, 0.0))
    a_cells = np.diff(w) / (2.0 * dsc)
    vsum = v[:-1] + v[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        dt = np.where(vsum > 0, 2.0 * dsc / vsum, np.inf)
    if not np.all(np.isfinite(dt)):
        k = int(np.flatnonzero(~np.isfinite(dt))[0])
        raise InfeasibleProfile(
            f"speed is zero on the cell at u={u[k]:g}: the path cannot be traversed", u=float(u[k]), reason="stall"
        )
    t = np.concatenate([[0.0], np.cumsum(dt)])
    tps = []
    for a, b in runs:
        tps.append(float(u[a]))
        if b != a:
            tps.append(float(u[b]))
    return Profile(
        path=path,
        u=u,
        s=s,
        kappa=kappa,
        vp=vp,
        v=v,
        u_dot=v / vp,
        t=t,
        a_t_cells=a_cells,
        at_max=at,
        ar_max=ar,
        v_max=float(v_max),
        wheel=wheel,
        turning_points_u=tps,
        v_start=float(v_start),
        v_end=float(v_end),
        kappa_samples=k_in,
        s_samples=s_in,
    )
