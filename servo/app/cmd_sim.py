"""``vservo sim``: ideal-feature servoing simulation (exact projection, no rendering).

Exit codes: 0 converged, 1 ran but did not converge, 2 bad configuration (the message names
the key). With ``--json`` standard output is one JSON object with at least ``converged``,
``steps``, ``final_error_norm``, ``final_position_error_m``, ``final_rotation_error_rad``,
``history`` {``error_norm``, ``camera_position``}, plus ``seed``, ``reason``, ``min_margin``.
"""

from __future__ import annotations

import logging

from ._cliutil import (
    EXIT_FAILED,
    EXIT_OK,
    MAX_SEED,
    UserError,
    add_json_flag,
    check_camera,
    check_input_file,
    emit_json,
    seed_type,
)

HELP = "ideal-feature servoing simulation (exact projection, no rendering) from a TOML config"

log = logging.getLogger("vservo")

#: most simulation steps: the history keeps a few floats per step and point; a million steps
#: is minutes of computing and hundreds of MB of JSON
MAX_SIM_STEPS = 1_000_000


def add_arguments(parser) -> None:
    parser.add_argument("--config", required=True, metavar="TOML", help="simulation config (see CLI.md)")
    parser.add_argument("--seed", type=seed_type(), default=None, help="override the config's noise seed")
    add_json_flag(parser)


def run(args) -> int:
    import dataclasses

    from vservo.servo._sim import load_sim_config, simulate

    check_input_file(args.config, "--config", text=True, what="TOML file")
    cfg = load_sim_config(args.config)  # ValueError naming the key -> exit 2
    if cfg.max_steps > MAX_SIM_STEPS:
        raise UserError(
            f"--config {args.config}: max_steps = {cfg.max_steps} is above the limit {MAX_SIM_STEPS}", "max_steps"
        )
    if not 0 <= cfg.seed <= MAX_SEED:
        raise UserError(f"--config {args.config}: seed: expected an integer in [0, {MAX_SEED}], got {cfg.seed}", "seed")
    check_camera(cfg.camera, f"--config {args.config}")
    if args.seed is not None:
        cfg = dataclasses.replace(cfg, seed=args.seed)
    res = simulate(cfg)
    out = res.to_dict()
    out.update(features=cfg.features, robot=cfg.robot, interaction=cfg.interaction, units=cfg.units)
    if args.json:
        emit_json(out)
    else:
        log.info(
            "%s after %d steps (%s): |e| = %.3g, position error %.3g m, rotation error %.3g rad",
            "converged" if res.converged else "NOT converged",
            res.steps,
            res.reason,
            res.final_error_norm,
            res.final_position_error_m,
            res.final_rotation_error_rad,
        )
    return EXIT_OK if res.converged else EXIT_FAILED
