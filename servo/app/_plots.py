"""Plots of a run, drawn from its folder (``log.csv``, ``features.csv``): they can be redrawn later."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from ._runfolder import read_log, write_atomic

__all__ = ["teach_plots", "replay_plots"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path, out: dict, key: str) -> None:
    """Save atomically (a temporary file renamed): an interrupt never leaves a truncated image."""
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110, format=Path(path).suffix.lstrip(".") or "png")
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    out[key] = str(path)


def _phase_spans(ax, t, phase):
    """Shade the servo phase."""
    servo = phase == "servo"
    if servo.any():
        ax.axvspan(t[servo][0], t[servo][-1], color="tab:green", alpha=0.08, lw=0)


def teach_plots(run_dir, reference=None, planned=None, scene=None) -> dict:
    """Write path.png, error.png, commands.png, features.png into ``run_dir``; returns their paths."""
    plt = _plt()
    run_dir = Path(run_dir)
    log = read_log(run_dir / "log.csv")
    out: dict[str, str] = {}
    if not log or len(log.get("t", [])) == 0:
        return out
    t, phase = log["t"], log["phase"]
    # -------------------------------------------------- path seen from above
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    if planned is not None and len(planned):
        ax.plot(planned[:, 0], planned[:, 1], "--", color="0.5", lw=1, label="planned path")
    for name, color in (("approach", "tab:blue"), ("servo", "tab:green")):
        m = phase == name
        if m.any():
            ax.plot(log["x"][m], log["y"][m], color=color, lw=1.8, label=f"robot ({name})")
    if "x_est" in log:
        m = phase == "approach"
        ax.plot(log["x_est"][m], log["y_est"][m], ":", color="tab:orange", lw=1, label="estimate (odometry + PnP)")
    ax.plot(log["x"][0], log["y"][0], "o", color="k", label="start")
    if scene is not None:
        g = scene.goal
        ax.plot(g[0], g[1], "*", color="tab:red", ms=12, label="goal")
        ax.arrow(g[0], g[1], 0.15 * math.cos(g[2]), 0.15 * math.sin(g[2]), color="tab:red", width=0.004)
        for w in scene.walls:
            ax.plot([w.p0[0], w.p1[0]], [w.p0[1], w.p1[1]], color="0.3", lw=4, alpha=0.5)
        for tg in scene.targets:
            p = tg.wTt[:3, 3]
            ax.plot(p[0], p[1], "s", color="tab:purple", ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("robot path (top view)")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    _save(plt, fig, run_dir / "path.png", out, "plot_path")
    # -------------------------------------------------- error and margin
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 5.2), sharex=True)
    err = log["feature_error_px"]
    ok = np.isfinite(err) & (err > 0)
    a1.semilogy(t[ok], err[ok], color="tab:blue")
    a1.set_ylabel("feature error [px RMS]")
    a1.grid(alpha=0.3, which="both")
    _phase_spans(a1, t, phase)
    mg = log["margin"]
    a2.plot(t, mg, color="tab:purple")
    a2.axhline(0, color="k", lw=0.8)
    a2.set_ylabel("stability margin")
    a2.set_xlabel("t [s]")
    a2.grid(alpha=0.3)
    _phase_spans(a2, t, phase)
    a1.set_title("servo error (log scale) and margin λmin(sym(L L̂⁺)); servo phase shaded")
    _save(plt, fig, run_dir / "error.png", out, "plot_error")
    # -------------------------------------------------- commands
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 4.6), sharex=True)
    a1.plot(t, log["v"], color="tab:blue")
    a1.set_ylabel("v [m/s]")
    a2.plot(t, np.degrees(log["omega"]), color="tab:red")
    a2.set_ylabel("ω [deg/s]")
    a2.set_xlabel("t [s]")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        _phase_spans(a, t, phase)
    a1.set_title("commands")
    _save(plt, fig, run_dir / "commands.png", out, "plot_commands")
    # -------------------------------------------------- image-plane trajectories
    fpath = run_dir / "features.csv"
    if fpath.is_file():
        f = read_log(fpath)
        if f and len(f.get("u", [])):
            fig, ax = plt.subplots(figsize=(6.4, 5.0))
            ids = f["id"]
            uniq = list(dict.fromkeys(ids.tolist()))[:60]
            for fid in uniq:
                m = (ids == fid) & (f["valid"] > 0)
                if m.any():
                    ax.plot(f["u"][m], f["v"][m], lw=1)
                    ax.plot(f["u"][m][0], f["v"][m][0], "o", color="tab:blue", ms=4)
                mr = ids == fid
                ax.plot(f["u_ref"][mr][0], f["v_ref"][mr][0], "x", color="tab:red", ms=7, mew=2)
            if reference is not None:
                cam = reference.camera
                ax.set_xlim(0, cam.width)
                ax.set_ylim(cam.height, 0)
            ax.set_aspect("equal")
            ax.set_xlabel("u [px]")
            ax.set_ylabel("v [px]")
            ax.set_title("image-plane trajectories (o start, x desired)")
            ax.grid(alpha=0.3)
            _save(plt, fig, run_dir / "features.png", out, "plot_features")
    return out


def replay_plots(run_dir) -> dict:
    """Error and commands over the frames of a replay (``log.csv``)."""
    plt = _plt()
    run_dir = Path(run_dir)
    log = read_log(run_dir / "log.csv")
    if not log or len(log.get("frame", [])) == 0:
        return {}
    fr = log["frame"]
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 6.4), sharex=True)
    err = log["feature_error_px"]
    ok = np.isfinite(err) & (err > 0)
    axes[0].semilogy(fr[ok], err[ok], color="tab:blue")
    axes[0].set_ylabel("feature error [px]")
    axes[1].plot(fr, log["v"], color="tab:blue", label="v [m/s]")
    axes[1].plot(fr, log["omega"], color="tab:red", label="ω [rad/s]")
    axes[1].legend(fontsize=8)
    axes[1].set_ylabel("command")
    axes[2].plot(fr, log["margin"], color="tab:purple")
    axes[2].axhline(0, color="k", lw=0.8)
    axes[2].set_ylabel("margin")
    axes[2].set_xlabel("frame")
    status = log.get("status")
    if status is not None:
        bad = np.isin(status, ["lost", "unreadable", "stop"])
        for a in axes:
            for x in fr[bad]:
                a.axvline(x, color="tab:red", alpha=0.15, lw=1)
    for a in axes:
        a.grid(alpha=0.3)
    axes[0].set_title("replay: error, command and margin per frame (red: lost/unreadable)")
    out: dict[str, str] = {}
    _save(plt, fig, run_dir / "replay.png", out, "plot")
    return out
