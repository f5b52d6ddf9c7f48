"""``vservo profile``: time-optimal velocity profile along a path (see CLI.md)."""

from __future__ import annotations

import csv
import logging
import math
import time

from ._cliutil import (
    EXIT_FAILED,
    EXIT_OK,
    UserError,
    add_json_flag,
    check_input_file,
    check_output_file,
    emit_json,
    fmt_value,
    number,
)

HELP = "time-optimal velocity profile along a path (CSV x,y[,u] samples or TOML waypoints)"
log = logging.getLogger("vservo")


def add_arguments(p) -> None:
    p.add_argument("--path", required=True, help="CSV with columns x,y (optional u), or TOML with waypoints")
    accel = number(0.0, lo_open=True, what="an acceleration [m/s^2]")
    speed = number(0.0, what="a speed [m/s]")
    p.add_argument("--at-max", type=accel, required=True, help="tangential acceleration limit [m/s^2]")
    p.add_argument("--ar-max", type=accel, required=True, help="radial acceleration limit [m/s^2]")
    p.add_argument(
        "--v-max",
        type=number(0.0, lo_open=True, allow_inf=True, what="a speed [m/s]"),
        default=math.inf,
        help="speed limit [m/s] (default none)",
    )
    p.add_argument("--v-start", type=speed, default=0.0, help="speed at the start [m/s] (default 0)")
    p.add_argument("--v-end", type=speed, default=0.0, help="speed at the end [m/s] (default 0)")
    p.add_argument("--wheel", default=None, help="differential-drive limit 'r,b,omega_wheel_max' [m, m, rad/s]")
    p.add_argument(
        "--ds",
        type=number(0.0, lo_open=True, what="a grid spacing [m]"),
        default=0.01,
        help="grid spacing in arc length [m] (default 0.01; at most the path length)",
    )
    p.add_argument("--out", default=None, help="write the profile (one row per grid node) to this CSV")
    p.add_argument("--plot", default=None, help="write a PNG: v(u) with turning points, ellipse usage")
    add_json_flag(p)


def _parse_wheel(text):
    from vservo.control import DiffDrive  # the library loads when a command runs, not at start-up

    if text is None:
        return None
    try:
        r, b, w = (float(x) for x in text.split(","))
        if not all(math.isfinite(v) and v > 0 for v in (r, b, w)):
            raise ValueError
    except ValueError:
        raise UserError(f"--wheel: expected 'r,b,omega_wheel_max' (three finite numbers > 0), got {text!r}") from None
    try:
        return DiffDrive(r, b, w)
    except ValueError as exc:
        raise UserError(f"--wheel: {exc}") from None


def write_profile_csv(profile, file) -> None:
    cols = profile.to_columns()
    names = list(cols)
    with open(file, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for row in zip(*(cols[n] for n in names)):
            w.writerow([f"{x:.9g}" for x in row])


def plot_profile(profile, file) -> None:
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(8, 9), constrained_layout=True)
    p = profile.path.position(profile.u)
    ax[0].plot(p[:, 0], p[:, 1], "-", lw=1.5)
    if profile.turning_points_u:
        tp = profile.path.position(profile.turning_points_u)
        ax[0].plot(tp[:, 0], tp[:, 1], "rv", label="turning points")
        ax[0].legend(loc="best")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[0].set_xlabel("x [m]")
    ax[0].set_ylabel("y [m]")
    ax[0].set_title(f"path, length {profile.s[-1]:.3f} m")
    ak = np.abs(profile.kappa)
    with np.errstate(divide="ignore"):
        vlim = np.minimum(np.sqrt(np.where(ak > 0, profile.ar_max / ak, np.inf)), profile.v_max)
    if profile.wheel is not None:
        vlim = np.minimum(vlim, profile.wheel.v_limit(profile.kappa))
    top = 1.3 * profile.max_speed if profile.max_speed > 0 else 1.0
    ax[1].plot(profile.u, np.minimum(vlim, top), "0.6", lw=1, label="speed limit")
    ax[1].plot(profile.u, profile.v, "b", lw=1.5, label="v(u)")
    for u in profile.turning_points_u:
        ax[1].axvline(u, color="r", lw=0.6, ls=":")
    ax[1].set_ylim(0, top)
    ax[1].set_xlabel("u")
    ax[1].set_ylabel("v [m/s]")
    ax[1].set_title(f"time-optimal profile, T = {profile.traversal_time:.3f} s (dotted: turning points)")
    ax[1].legend(loc="best")
    ax[2].plot(profile.u, profile.ellipse_ratio, "g", lw=1)
    ax[2].axhline(1.0, color="k", lw=0.6, ls="--")
    ax[2].set_xlabel("u")
    ax[2].set_ylabel("(a_t/a_t,max)^2 + (a_r/a_r,max)^2")
    ax[2].set_title("friction-ellipse usage")
    fig.savefig(file, dpi=90)
    plt.close(fig)


def run(args) -> int:
    from vservo.control import InfeasibleProfile, load_path, velocity_profile

    wheel = _parse_wheel(args.wheel)
    check_input_file(args.path, "--path", text=True, what="CSV or TOML file")
    written = {"--path": args.path}
    for name, out in (("--out", args.out), ("--plot", args.plot)):
        if out is not None:
            check_output_file(out, name, (".csv",) if name == "--out" else (".png", ".pdf", ".svg"), written)
            written[name] = out
    path = load_path(args.path)  # ValueError names file, column, row -> exit 2
    if args.ds > path.length:
        raise UserError(
            f"--ds: expected a grid spacing at most the path length {path.length:.6g} m, got {fmt_value(args.ds)}"
        )
    t0 = time.perf_counter()
    try:
        prof = velocity_profile(
            path,
            args.at_max,
            args.ar_max,
            v_max=args.v_max,
            wheel=wheel,
            v_start=args.v_start,
            v_end=args.v_end,
            ds=args.ds,
        )
    except InfeasibleProfile as exc:
        dt = time.perf_counter() - t0
        if args.json:
            emit_json(
                {
                    "feasible": False,
                    "reason": str(exc),
                    "u": exc.u,
                    "traversal_time_s": None,
                    "turning_points_u": [],
                    "max_ellipse_ratio": None,
                    "max_speed": None,
                    "compute_time_s": dt,
                }
            )
        log.error("vservo profile: infeasible: %s", exc)
        return EXIT_FAILED
    dt = time.perf_counter() - t0
    outputs = {}
    if args.out:
        write_profile_csv(prof, args.out)
        outputs["csv"] = args.out
    if args.plot:
        plot_profile(prof, args.plot)
        outputs["plot"] = args.plot
    result = {
        "feasible": True,
        "traversal_time_s": prof.traversal_time,
        "turning_points_u": prof.turning_points_u,
        "max_ellipse_ratio": prof.max_ellipse_ratio,
        "max_speed": prof.max_speed,
        "compute_time_s": dt,
        "path_length_m": float(prof.s[-1]),
        "grid_nodes": int(prof.u.size),
        "max_wheel_ratio": prof.max_wheel_ratio,
        "outputs": outputs,
    }
    if args.json:
        emit_json(result)
    else:
        print(
            f"feasible: traversal time {prof.traversal_time:.4f} s over {prof.s[-1]:.3f} m, "
            f"max speed {prof.max_speed:.4f} m/s, max ellipse ratio {prof.max_ellipse_ratio:.6f}, "
            f"{len(prof.turning_points_u)} turning points, computed in {dt * 1e3:.1f} ms"
        )
        for k, v in outputs.items():
            print(f"{k}: {v}")
    return EXIT_OK
