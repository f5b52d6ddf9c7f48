"""``vservo track``: track a reference trajectory with a unicycle model (see CLI.md)."""

from __future__ import annotations

import csv
import logging
from pathlib import Path

import numpy as np

from vservo.control import BUILTIN_TRAJECTORIES  # the library itself loads in run()

from ._cliutil import EXIT_FAILED, EXIT_OK, UserError, add_json_flag, emit_json, parse_pose

HELP = "track a reference trajectory (figure8, circle or CSV t,x,y) with MPC, PSO-MPC or a QP-MPC"
log = logging.getLogger("vservo")


def add_arguments(p) -> None:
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
    p.add_argument("--horizon", type=int, default=4, help="prediction horizon h (default 4)")
    p.add_argument(
        "--ts",
        type=float,
        default=None,
        help="sampling period [s] (default 0.033 for built-ins, the CSV spacing otherwise)",
    )
    p.add_argument("--start", default=None, help="start pose 'x,y,phi_deg' (default: the trajectory's suggested start)")
    p.add_argument(
        "--plant", choices=["exact", "euler"], default="exact", help="unicycle integration (default exact arcs)"
    )
    p.add_argument("--v-max", type=float, default=1.0, help="|v| limit [m/s] (default 1)")
    p.add_argument("--omega-max", type=float, default=15.0, help="|omega| limit [rad/s] (default 15)")
    p.add_argument("--seed", type=int, default=0, help="PSO seed (default 0)")
    p.add_argument("--out", default=None, help="directory for log.csv and tracking.png")
    add_json_flag(p)


def _plot(res, file) -> None:
    import matplotlib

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


def run(args) -> int:
    from vservo.control import builtin_trajectory, load_trajectory_csv, make_tracker, track

    if args.horizon < 1:
        raise UserError(f"--horizon: expected an integer >= 1, got {args.horizon}")
    if args.ts is not None and not args.ts > 0:
        raise UserError(f"--ts: expected > 0 s, got {args.ts}")
    if args.trajectory in BUILTIN_TRAJECTORIES:
        traj, q0 = builtin_trajectory(args.trajectory, Ts=args.ts or 0.033)
    else:
        if not Path(args.trajectory).is_file():
            raise UserError(
                f"--trajectory: expected {' or '.join(sorted(BUILTIN_TRAJECTORIES))} or an existing CSV file, got {args.trajectory!r}"
            )
        traj = load_trajectory_csv(args.trajectory, Ts=args.ts)
        q0 = traj.meta["q0"]
    if args.start is not None:
        q0 = parse_pose(args.start, "--start")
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
    if args.out:
        d = Path(args.out)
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
