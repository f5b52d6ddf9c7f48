"""``vservo track``: track a reference trajectory with a unicycle model (see CLI.md)."""

from __future__ import annotations

import csv
import logging
from pathlib import Path

from ._cliutil import (
    EXIT_FAILED,
    EXIT_OK,
    UserError,
    add_json_flag,
    check_input_file,
    check_output_dir,
    emit_json,
    fmt_value,
    integer,
    number,
    parse_pose,
    seed_type,
)

HELP = "track a reference trajectory (figure8, circle or CSV t,x,y) with MPC, PSO-MPC or a QP-MPC"
log = logging.getLogger("vservo")

#: longest prediction horizon [steps]: the reference error decays by Ar = 0.65 per step, so
#: terms beyond 60 steps weigh under 1e-11; the closed-form gains take 512 x 6 h^2 doubles per
#: chunk (h = 10000 would be 2.2 TiB), 88 MB at h = 60
MAX_HORIZON = 60
#: most trajectory samples (steps of the closed loop): a million steps of a few hundred bytes
MAX_TRACK_STEPS = 1_000_000
#: fewest trajectory samples for a meaningful tracking run (and a half-time steady state)
MIN_TRACK_STEPS = 10


def add_arguments(p) -> None:
    from vservo.control import BUILTIN_TRAJECTORIES  # numpy and the library load with the command only

    p.add_argument(
        "--trajectory",
        required=True,
        help=f"built-in ({', '.join(sorted(BUILTIN_TRAJECTORIES))}) or a CSV with columns t,x,y",
    )
    p.add_argument(
        "--controller",
        choices=["mpc", "pso", "qp"],
        default="mpc",
        help="closed-form MPC, PSO-MPC or constrained MPC (OSQP)",
    )
    p.add_argument(
        "--horizon",
        type=integer(1, MAX_HORIZON, "terms beyond it weigh nothing; memory grows as h^2"),
        default=4,
        help=f"prediction horizon h (default 4, at most {MAX_HORIZON})",
    )
    p.add_argument(
        "--ts",
        type=number(0.0, lo_open=True, what="a sampling period [s]"),
        default=None,
        help="sampling period [s] (default 0.033 for built-ins, the CSV spacing otherwise)",
    )
    p.add_argument("--start", default=None, help="start pose 'x,y,phi_deg' (default: the trajectory's suggested start)")
    p.add_argument(
        "--plant", choices=["exact", "euler"], default="exact", help="unicycle integration (default exact arcs)"
    )
    p.add_argument(
        "--v-max", type=number(0.0, lo_open=True, what="a speed [m/s]"), default=1.0, help="|v| limit [m/s] (default 1)"
    )
    p.add_argument(
        "--omega-max",
        type=number(0.0, lo_open=True, what="a turn rate [rad/s]"),
        default=15.0,
        help="|omega| limit [rad/s] (default 15)",
    )
    p.add_argument("--seed", type=seed_type(), default=0, help="PSO seed (default 0)")
    p.add_argument("--out", default=None, help="directory for log.csv and tracking.png")
    add_json_flag(p)


def _plot(res, file) -> None:
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 8), constrained_layout=True)
    ax[0, 0].plot(res.q_ref[:, 0], res.q_ref[:, 1], "k--", lw=1, label="reference")
    ax[0, 0].plot(res.q[:, 0], res.q[:, 1], "b", lw=1.2, label="robot")
    ax[0, 0].set_aspect("equal", adjustable="datalim")
    ax[0, 0].set_xlabel("x [m]")
    ax[0, 0].set_ylabel("y [m]")
    ax[0, 0].legend(loc="best")
    ax[0, 0].set_title(f"{res.controller}: path vs reference")
    ax[0, 1].semilogy(res.t, np.maximum(res.position_error, 1e-9), "b", lw=1)
    ax[0, 1].set_xlabel("t [s]")
    ax[0, 1].set_ylabel("position error [m]")
    ax[0, 1].set_title("tracking error")
    ax[1, 0].plot(res.t, res.e[:, 0], label="e1 [m]")
    ax[1, 0].plot(res.t, res.e[:, 1], label="e2 [m]")
    ax[1, 0].plot(res.t, res.e[:, 2], label="e3 [rad]")
    ax[1, 0].set_xlabel("t [s]")
    ax[1, 0].legend(loc="best")
    ax[1, 0].set_title("error in robot coordinates")
    tt = res.t[:-1]
    ax[1, 1].plot(tt, res.u[:, 0], label="v [m/s]")
    ax[1, 1].plot(tt, res.u[:, 1], label="omega [rad/s]")
    ax[1, 1].set_xlabel("t [s]")
    ax[1, 1].legend(loc="best")
    ax[1, 1].set_title("applied commands")
    fig.savefig(file, dpi=90)
    plt.close(fig)


def _write_log(res, file) -> None:
    with open(file, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "step",
                "t",
                "x",
                "y",
                "phi",
                "x_ref",
                "y_ref",
                "phi_ref",
                "e1",
                "e2",
                "e3",
                "position_error",
                "v_cmd",
                "omega_cmd",
                "v",
                "omega",
                "step_time_us",
            ]
        )
        n = len(res.t)
        for k in range(n):
            if k < n - 1:
                cmd = [*res.u_cmd[k], *res.u[k], res.step_time_s[k] * 1e6]
            else:
                cmd = [""] * 5
            w.writerow(
                [
                    k,
                    f"{res.t[k]:.6f}",
                    *(f"{x:.9g}" for x in res.q[k]),
                    *(f"{x:.9g}" for x in res.q_ref[k]),
                    *(f"{x:.9g}" for x in res.e[k]),
                    f"{res.position_error[k]:.9g}",
                    *(f"{x:.9g}" if x != "" else "" for x in cmd),
                ]
            )
            f.flush() if k % 200 == 0 else None


def _check_steps(duration: float, Ts: float, horizon: int, source: str) -> None:
    """The number of samples a period ``Ts`` gives over ``duration``, within the limits."""
    n = duration / Ts + 1
    if n > MAX_TRACK_STEPS:
        raise UserError(
            f"--ts: {fmt_value(Ts)} s over the {duration:g} s of {source} gives {n:.3g} steps, above the limit "
            f"{MAX_TRACK_STEPS}",
            "--ts",
        )
    need = max(MIN_TRACK_STEPS, horizon + 1)
    if n < need:
        raise UserError(
            f"--ts: {fmt_value(Ts)} s over the {duration:g} s of {source} gives {int(n)} samples, expected at least "
            f"{need} (--ts at most {duration / (need - 1):.4g} s)",
            "--ts",
        )


def run(args) -> int:
    import numpy as np

    from vservo.control import (
        BUILTIN_TRAJECTORIES,
        builtin_trajectory,
        load_trajectory_csv,
        make_tracker,
        read_csv_columns,
        track,
    )

    out_dir = check_output_dir(args.out, "--out", {"--trajectory": args.trajectory}) if args.out else None
    q_start = parse_pose(args.start, "--start") if args.start is not None else None
    if args.trajectory in BUILTIN_TRAJECTORIES:
        Ts = args.ts or 0.033
        duration = float(builtin_trajectory(args.trajectory)[0].t[-1])
        _check_steps(duration, Ts, args.horizon, f"trajectory {args.trajectory}")
        traj, q0 = builtin_trajectory(args.trajectory, Ts=Ts)
    else:
        if not Path(args.trajectory).exists():
            raise UserError(
                f"--trajectory: expected {' or '.join(sorted(BUILTIN_TRAJECTORIES))} or an existing CSV file, "
                f"got {args.trajectory!r}",
                "--trajectory",
            )
        check_input_file(args.trajectory, "--trajectory", text=True, what="CSV file")
        t = read_csv_columns(args.trajectory, ("t", "x", "y"), min_rows=4)["t"]
        duration = float(t[-1] - t[0])
        Ts = args.ts if args.ts is not None else float(np.median(np.diff(t)))
        if duration > 0 and Ts > 0:  # else the loader says what is wrong with the times
            _check_steps(duration, Ts, args.horizon, args.trajectory)
        traj = load_trajectory_csv(args.trajectory, Ts=args.ts)
        q0 = traj.meta["q0"]
    if q_start is not None:
        q0 = q_start
    kw = dict(horizon=args.horizon, v_max=args.v_max, omega_max=args.omega_max)
    if args.controller == "pso":
        kw["seed"] = args.seed
    ctl = make_tracker(args.controller, traj, **kw)
    res = track(traj, ctl, q0, plant=args.plant, v_max=args.v_max, omega_max=args.omega_max)
    half = traj.t[-1] / 2
    out = {
        **res.summary(),
        "steady_state_max_position_error_m": res.max_position_error_after(half),
        "controller": args.controller,
        "horizon": args.horizon,
        "steps": len(res.t) - 1,
        "Ts": traj.Ts,
        "trajectory": traj.name,
        "start": list(q0),
        "outputs": {},
    }
    if out_dir is not None:
        d = out_dir
        d.mkdir(parents=True, exist_ok=True)
        _write_log(res, d / "log.csv")
        _plot(res, d / "tracking.png")
        out["outputs"] = {"log": str(d / "log.csv"), "plot": str(d / "tracking.png")}
    ok = bool(np.all(np.isfinite(res.q)))
    if args.json:
        emit_json(out)
    else:
        print(
            f"{args.controller} h={args.horizon} on {traj.name}: rms position error {res.rms_position_error_m * 1e3:.3f} mm, "
            f"max {res.max_position_error_m * 1e3:.3f} mm, steady state (t >= {half:.1f} s) "
            f"{out['steady_state_max_position_error_m'] * 1e3:.3f} mm, rms heading {res.rms_heading_error_rad:.4f} rad, "
            f"median step {res.step_time_us_median:.1f} us"
        )
        for k, v in out["outputs"].items():
            print(f"{k}: {v}")
    return EXIT_OK if ok else EXIT_FAILED
