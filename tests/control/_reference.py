"""An independent time-optimal profile solver for the tests.

Phase-plane forward/backward pass on w = v^2 over a *uniform arc-length* grid, with the
maximum-velocity curve (ellipse, v_max, wheels) clipped at every node and an explicit midpoint
(RK2) step; no turning points. Grid refinement (N, 2N, 4N) checks its own convergence.
Shares nothing with control._profile except the path's curvature.
"""

import numpy as np


def _pass(w0, h, kap_nodes, kap_mid, wlim, at, ar):
    n = len(kap_nodes) - 1
    w = np.empty(n + 1)
    w[0] = min(w0, wlim[0])
    for i in range(n):
        wi = w[i]
        f1 = at * np.sqrt(max(0.0, 1.0 - (wi * kap_nodes[i] / ar) ** 2))
        wm = wi + h * f1  # half step: dw = 2 a (h/2)
        f2 = at * np.sqrt(max(0.0, 1.0 - (wm * kap_mid[i] / ar) ** 2))
        w[i + 1] = min(wi + 2.0 * h * f2, wlim[i + 1])
    return w


def reference_profile(path, at_max, ar_max, v_max=np.inf, wheel=None, v_start=0.0, v_end=0.0, n=20000):
    """Return (traversal_time, s_grid, v) from the clipped forward/backward pass on n cells."""
    uu = np.linspace(path.u_min, path.u_max, 10 * n + 1)
    vp = path.speed(uu)
    s_u = np.concatenate([[0.0], np.cumsum(0.5 * (vp[1:] + vp[:-1]) * np.diff(uu))])
    L = s_u[-1]
    s = np.linspace(0.0, L, n + 1)
    h = s[1] - s[0]
    u_nodes = np.interp(s, s_u, uu)
    u_mid = np.interp(0.5 * (s[1:] + s[:-1]), s_u, uu)
    k_nodes = np.abs(path.curvature(u_nodes))
    k_mid = np.abs(path.curvature(u_mid))
    with np.errstate(divide="ignore"):
        wlim = np.where(k_nodes > 0, ar_max / k_nodes, np.inf)
    wlim = np.minimum(wlim, v_max**2)
    if wheel is not None:
        r, b, wmax = wheel
        wlim = np.minimum(wlim, (r * wmax / (1 + 0.5 * b * k_nodes)) ** 2)
    wf = _pass(v_start**2, h, k_nodes, k_mid, wlim, at_max, ar_max)
    wb = _pass(v_end**2, h, k_nodes[::-1], k_mid[::-1], wlim[::-1], at_max, ar_max)[::-1]
    w = np.minimum(wf, wb)
    v = np.sqrt(w)
    T = float(np.sum(2.0 * h / (v[1:] + v[:-1])))
    return T, s, v


def reference_time(path, *args, n0=10000, levels=3, **kw):
    """Traversal time at the finest of ``levels`` refinements and the last relative change."""
    Ts = [reference_profile(path, *args, n=n0 * 2**i, **kw)[0] for i in range(levels)]
    return Ts[-1], abs(Ts[-1] - Ts[-2]) / Ts[-1], Ts
