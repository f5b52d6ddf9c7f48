r"""The report of a sweep, drawn from its ``results.csv``: rates with Wilson intervals, cells,
the region of >= 99 % convergence, the failure taxonomy, basin maps and error histograms.

Success rates count the runs whose start could be served (``failure != "not_in_view"``); the
others are counted apart. The Wilson score interval (95 %, z = 1.96) for k successes of n:

.. math::

    \frac{\hat p + z^2/2n \pm z \sqrt{\hat p (1-\hat p)/n + z^2/4n^2}}{1 + z^2/n},
    \quad \hat p = k/n

(with k = n the lower bound is n / (n + z²): 381 straight successes are needed for 0.99).

The **region** of a spec's ``[report] region = [keys...]`` is the box ``key <= bound`` for each
key (from the low end of its range): among the bounds on a grid of ``REGION_GRID`` steps per key,
those whose runs converge with a Wilson lower bound >= ``REGION_LEVEL`` and that no other such
box contains (the Pareto front); the one covering the largest fraction of the ranges is quoted.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from ._plots import _plt, _save
from ._sweep_spec import SweepSpec
from ._sweep_tasks import FAILURES

__all__ = ["wilson", "summarize", "write_report", "region"]

Z95 = 1.959963984540054
#: the documented region: converges in >= 99 % of runs, lower bound of the 95 % interval
REGION_LEVEL = 0.99
#: bounds tried per region key (10 % of the range apart)
REGION_GRID = 10
#: bins per varied key in the per-parameter tables (5: each holds ~20 % of the runs)
DEFAULT_BINS = 5

_COLOURS = {
    "converged": "tab:green",
    "diverged": "tab:red",
    "lost": "tab:orange",
    "local_minimum": "tab:purple",
    "timeout": "tab:brown",
    "singular": "tab:pink",
    "retreat": "tab:blue",
    "exception": "black",
    "not_in_view": "lightgrey",
}


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a success rate, k successes of n trials; (nan, nan) for n = 0."""
    if n <= 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1.0 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def _num(v: str) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _stats(conv: np.ndarray) -> dict:
    n, k = int(conv.size), int(conv.sum())
    lo, hi = wilson(k, n)
    return {"runs": n, "converged": k, "success_rate": k / n if n else math.nan, "success_rate_ci95": [lo, hi]}


def _columns(spec: SweepSpec, rows: list[dict]) -> dict:
    cols: dict = {}
    keys = rows[0].keys() if rows else []
    for c in keys:
        vals = [r[c] for r in rows]
        num = np.array([_num(v) for v in vals])
        cols[c] = num if np.isfinite(num).any() or c in ("steps",) else np.array(vals)
    cols["converged"] = np.array([r["converged"] in ("1", "True", "true") for r in rows])
    cols["failure"] = np.array([r.get("failure", "") for r in rows])
    return cols


def _bins(spec: SweepSpec, key: str, nb: int):
    p = next(p for p in spec.vary if p.name == key)
    if p.choices:
        return [("choice", c) for c in p.choices]
    edges = np.linspace(p.low, p.high, nb + 1)
    return [("range", (float(edges[i]), float(edges[i + 1]))) for i in range(nb)]


def _in_bin(col: np.ndarray, b) -> np.ndarray:
    kind, v = b
    if kind == "choice":
        return np.array([str(x) == str(v) for x in col]) if col.dtype.kind not in "fi" else col == float(v)
    lo, hi = v
    return (col >= lo) & ((col < hi) | np.isclose(col, hi))


def region(spec: SweepSpec, cols: dict, keys: list[str], served: np.ndarray) -> dict:
    """The boxes ``key <= bound`` converging with Wilson lower bound >= ``REGION_LEVEL`` (module doc)."""
    params = {p.name: p for p in spec.vary}
    grids = []
    for k in keys:
        p = params[k]
        grids.append(np.round(np.linspace(p.low, p.high, REGION_GRID + 1)[1:], 12))
    conv = cols["converged"]
    ok = []
    for bounds in itertools.product(*grids):
        m = served.copy()
        for k, b in zip(keys, bounds):
            m &= cols[k] <= b + 1e-12
        n, c = int(m.sum()), int(conv[m].sum())
        lo = wilson(c, n)[0]
        if n and lo >= REGION_LEVEL:
            ok.append((bounds, n, c, lo))
    front = [
        o for o in ok if not any(q is not o and all(a >= b for a, b in zip(q[0], o[0])) and q[0] != o[0] for q in ok)
    ]

    def frac(b):
        return float(
            np.prod([(bb - params[k].low) / max(params[k].high - params[k].low, 1e-12) for k, bb in zip(keys, b)])
        )

    front.sort(key=lambda o: -frac(o[0]))
    out: dict = {"keys": keys, "level": REGION_LEVEL, "front": []}
    for bounds, n, c, lo in front:
        out["front"].append(
            {
                "bounds": dict(zip(keys, map(float, bounds))),
                "runs": n,
                "converged": c,
                "ci95_low": lo,
                "fraction": frac(bounds),
            }
        )
    if front:
        best = front[0][0]
        inside = served.copy()
        for k, b in zip(keys, best):
            inside &= cols[k] <= b + 1e-12
        outside = served & ~inside
        out["best"] = out["front"][0]
        out["outside"] = {**_stats(conv[outside]), "failures": _failures(cols["failure"][outside & ~conv])}
        fail_in = inside & ~conv
        out["failing_inside"] = [int(r) for r in cols["run"][fail_in]][:50]
    else:
        out["best"] = None
    return out


def _failures(f: np.ndarray) -> dict:
    return {k: int((f == k).sum()) for k in FAILURES if (f == k).any()}


def summarize(spec: SweepSpec, rows: list[dict]) -> dict:
    """Success rate and interval (overall, per parameter bin, per cell), failures, the region."""
    cols = _columns(spec, rows)
    served = cols["failure"] != "not_in_view"
    conv = cols["converged"]
    st = _stats(conv[served])
    rep: dict = {
        "converged": st["converged"],
        "runs_served": st["runs"],
        "not_in_view": int((~served).sum()),
        "success_rate": st["success_rate"],
        "success_rate_ci95": st["success_rate_ci95"],
        "failures": _failures(cols["failure"][~conv]),
    }
    nb = int(spec.report.get("bins", DEFAULT_BINS))
    per: dict[str, list] = {}
    for key in spec.varied:
        per[key] = []
        for b in _bins(spec, key, nb):
            m = served & _in_bin(cols[key], b)
            per[key].append({b[0]: b[1], **_stats(conv[m]), "failures": _failures(cols["failure"][m & ~conv])})
    rep["per_parameter"] = per
    cell_keys = [k for k in spec.report.get("cells", spec.varied[:2]) if k in spec.varied]
    cells = []
    for combo in itertools.product(*[_bins(spec, k, nb) for k in cell_keys]):
        m = served.copy()
        for k, b in zip(cell_keys, combo):
            m &= _in_bin(cols[k], b)
        cells.append({"cell": {k: b[1] for k, b in zip(cell_keys, combo)}, **_stats(conv[m])})
    rep["cells"] = {"keys": cell_keys, "cells": cells}
    reg_keys = [k for k in spec.report.get("region", []) if k in spec.varied]
    if reg_keys:
        rep["region_99"] = region(spec, cols, reg_keys, served)
    fe = cols.get("final_error")
    if isinstance(fe, np.ndarray) and fe.dtype.kind == "f" and conv.any():
        rep["final_error_converged"] = {
            "median": float(np.nanmedian(fe[conv])),
            "p95": float(np.nanpercentile(fe[conv], 95)),
            "max": float(np.nanmax(fe[conv])),
        }
    return rep


def write_report(spec: SweepSpec, rows: list[dict], out: Path) -> tuple[dict, dict]:
    """The summary's report keys and the plots (``basin.png``, ``errors.png``, ``failures.png``)."""
    rep = summarize(spec, rows)
    plots: dict = {}
    try:
        cols = _columns(spec, rows)
        plots.update(_plots(spec, cols, Path(out)))
    except Exception as exc:  # plots must not hide the sweep's result
        rep["plot_error"] = f"{type(exc).__name__}: {exc}"
    return rep, plots


def _outcome(cols: dict) -> np.ndarray:
    return np.where(cols["converged"], "converged", cols["failure"])


def _scatter(ax, x, y, outcome, arrows=None):
    for name, colour in _COLOURS.items():
        m = outcome == name
        if not m.any():
            continue
        ax.scatter(x[m], y[m], s=6 if len(x) > 2000 else 14, c=colour, label=f"{name} ({int(m.sum())})", lw=0)
        if arrows is not None:
            ax.quiver(x[m], y[m], np.cos(arrows[m]), np.sin(arrows[m]), color=colour, width=0.003, scale=40, alpha=0.7)


def _plots(spec: SweepSpec, cols: dict, out: Path) -> dict:
    plt = _plt()
    res: dict = {}
    outcome = _outcome(cols)
    # basin map
    if "start_x" in cols and "start_y" in cols:
        # the start positions (headings as arrows) and, beside them, the outcome over the other
        # two varied inputs (noise, focal error: a failure may depend on those, not on the start)
        others = [k for k in spec.varied if not k.startswith("start_") and k in cols][:2]
        fig, axes = plt.subplots(1, 1 + bool(others), figsize=(6.5 + 4.5 * bool(others), 6), squeeze=False)
        ax = axes[0][0]
        phi = np.radians(cols["start_phi_deg"]) if "start_phi_deg" in cols else None
        _scatter(ax, cols["start_x"], cols["start_y"], outcome, phi)
        ax.set_xlabel("start x [m]")
        ax.set_ylabel("start y [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title("start positions, headings as arrows", fontsize=9)
        if others:
            kx, ky = others[0], others[1] if len(others) > 1 else "start_y"
            _scatter(axes[0][1], cols[kx], cols[ky], outcome)
            axes[0][1].set_xlabel(kx)
            axes[0][1].set_ylabel(ky)
            axes[0][1].set_title(f"{kx} x {ky}", fontsize=9)
        axes[0][-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        fig.suptitle(f"basin: outcome of each run ({spec.path.stem})")
        fig.tight_layout()
        _save(plt, fig, out / "basin.png", res, "basin")
    elif "start_angle_deg" in cols:
        pairs = [("start_angle_deg", "start_offset_m")]
        pairs += [(k, "start_translation_m") for k in ("start_rotation_z_deg", "start_orbit_deg") if k in cols]
        pairs = [p for p in pairs if p[1] in cols]
        fig, axes = plt.subplots(1, len(pairs), figsize=(5.5 * len(pairs), 4.6), squeeze=False)
        for ax, (kx, ky) in zip(axes[0], pairs):
            _scatter(ax, cols[kx], cols[ky], outcome)
            ax.set_xlabel(kx)
            ax.set_ylabel(ky)
        axes[0][0].legend(fontsize=7, loc="best")
        fig.suptitle(f"basin: start rotation x translation by outcome ({spec.path.stem})")
        _save(plt, fig, out / "basin.png", res, "basin")
    # histograms of final errors
    err_keys = [
        k
        for k in ("final_error", "final_position_error_m", "final_rotation_error_rad", "final_heading_error_deg")
        if k in cols and cols[k].dtype.kind == "f" and np.isfinite(cols[k]).any()
    ]
    if err_keys:
        fig, axes = plt.subplots(1, len(err_keys), figsize=(4.5 * len(err_keys), 3.6), squeeze=False)
        for ax, k in zip(axes[0], err_keys):
            v = cols[k]
            pos = np.isfinite(v) & (v > 0)
            lv = np.log10(v[pos])
            if lv.size:
                edges = np.linspace(lv.min(), lv.max() + 1e-9, 40)
                c = cols["converged"][pos]
                ax.hist(
                    [lv[c], lv[~c]],
                    bins=edges,
                    stacked=True,
                    color=["tab:green", "tab:red"],
                    label=["converged", "not"],
                )
            ax.set_xlabel(f"log10 {k}")
            ax.set_ylabel("runs")
        if axes[0][0].get_legend_handles_labels()[0]:  # no histogram there (no positive errors): no legend
            axes[0][0].legend(fontsize=7)
        _save(plt, fig, out / "errors.png", res, "errors")
    # taxonomy
    fig, ax = plt.subplots(figsize=(7, 3.4))
    names = ["converged", *FAILURES]
    counts = [int((outcome == n).sum()) for n in names]
    ax.bar(names, counts, color=[_COLOURS[n] for n in names])
    for i, c in enumerate(counts):
        ax.text(i, c, str(c), ha="center", va="bottom", fontsize=8)
    ax.set_ylabel("runs")
    ax.set_title(f"outcomes of {len(outcome)} runs ({spec.path.stem})")
    ax.tick_params(axis="x", labelrotation=30, labelsize=8)
    _save(plt, fig, out / "failures.png", res, "failures")
    return res
