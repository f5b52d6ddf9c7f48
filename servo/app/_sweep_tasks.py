r"""What a sweep worker runs: one batch of runs, each turned into one row (never an exception).

Runs on dask workers (separate processes: one renderer per worker process for ``teach``; the
client renders nothing). A worker keeps its parsed base config / scene between batches (keyed
by the spec digest) and nothing else, so its memory does not grow with the number of runs.

Failure taxonomy (column ``failure``; empty when the run converged):

- ``diverged``: the error became non-finite, or grew past ``DIVERGE_FACTOR`` times its start;
- ``lost``: features left the image (or went behind the camera) during the run;
- ``local_minimum``: time-out with the error stalled (:func:`._results.stalled_at`: less
  than ``STALL_PROGRESS`` relative decrease over the last ``STALL_WINDOW`` of the steps) above
  the stop threshold; for teach runs, the servo phase's feature error (its ``stalled``);
- ``timeout``: time-out while the error was still decreasing;
- ``singular``: L̂ (or a feature) became singular/degenerate;
- ``retreat``: the camera went farther from the target than the sim's ``retreat_factor``
  times its start/goal distance (beyond the workspace);
- ``exception``: the run raised (the message is the row's ``reason``);
- ``not_in_view``: (sim) the drawn start does not see every feature: no scheme can start
  there; counted apart, and left out of the success rate (the report says how many).

Sim runs with pixel noise stop at ``max(stop_error, noise floor)``: the noise floor is the
``NOISE_FLOOR_QUANTILE`` quantile of the error norm measured at the goal itself over
``NOISE_FLOOR_DRAWS`` noise draws (same features, same noise level, same wrong intrinsics), so
the stop rule of a noisy run is reachable and means "at the goal, within the noise".
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import math
import os
import sys
import time
import tomllib
import traceback
from pathlib import Path

import numpy as np

from ._results import stalled_at
from ._sweep_spec import SIM_TOML_SCALARS, draw_run

__all__ = ["run_batch", "FAILURES", "SIM_COLUMNS", "TEACH_COLUMNS"]

FAILURES = ("diverged", "lost", "local_minimum", "timeout", "singular", "retreat", "exception", "not_in_view")

#: an error 10x its start value is not a slow convergence
DIVERGE_FACTOR = 10.0
#: 16 draws (one 16-step simulation, ~15 % of a typical run) give the 0.9 quantile to ~ +-10 %:
#: at the goal a noisy measurement is below the threshold 9 times in 10
NOISE_FLOOR_DRAWS, NOISE_FLOOR_QUANTILE = 16, 0.9

SIM_COLUMNS = [
    "converged",
    "stop_rule",
    "failure",
    "reason",
    "steps",
    "final_error",
    "final_position_error_m",
    "final_rotation_error_rad",
    "stop_error",
    "start_angle_deg",
    "start_offset_m",
]
TEACH_COLUMNS = [
    "converged",
    "stop_rule",
    "failure",
    "reason",
    "steps",
    "final_error",
    "final_position_error_m",
    "final_heading_error_deg",
    "time_s",
]
PYTHON_COLUMNS = ["converged", "stop_rule", "failure", "reason", "steps", "final_error"]
COLUMNS = {"sim": SIM_COLUMNS, "teach": TEACH_COLUMNS, "python": PYTHON_COLUMNS}

_SIM_STOP_RULE = {
    "converged": "feature_threshold",
    "max_steps": "timeout",
    "lost": "lost",
    "retreat": "retreat",
    "singular": "singular",
    "degenerate": "singular",
    "diverged": "diverged",
}

_cache: dict = {}  # per worker process: {"digest": ..., "state": ...}; one spec at a time


def _worker_stdout_to_stderr() -> None:
    """In a dask worker process, send file descriptor 1 to stderr: what the libraries print there
    (PyOpenGL's dump at exit when a renderer outlives its thread) must not reach the client's
    stdout, which is the sweep's JSON."""
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):  # not in a worker: leave this process alone
        return
    sys.stdout.flush()
    os.dup2(sys.stderr.fileno(), 1)


def _state(payload: dict):
    """The parsed base of the spec (loaded once per worker process and spec)."""
    if _cache.get("digest") != payload["digest"]:
        if "digest" not in _cache:
            _worker_stdout_to_stderr()
        _cache.clear()
        task = payload["task"]
        if task == "sim":
            from vservo.servo import load_sim_config

            doc = tomllib.loads(payload["base_text"])
            state = {"doc": doc, "cfg": load_sim_config(doc)}
        elif task == "teach":
            from vservo.scenes import load_scene, robot_from_text

            state = {"scene": load_scene(payload["base"])}
            if payload.get("robot_text"):  # teach.robot: the file's text, parsed here
                state["robot"] = robot_from_text(payload["robot_text"], payload["teach"]["robot"])
        else:
            file, name = payload["base"].rsplit(":", 1)
            spec = importlib.util.spec_from_file_location(f"vservo_sweep_user_{payload['digest']}", file)
            if spec is None or spec.loader is None:
                raise ValueError(f"function: cannot import {file}")
            mod = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(mod)
            state = {"fn": getattr(mod, name)}
        _cache.update(digest=payload["digest"], state=state)
    return _cache["state"]


def _rss_mb() -> float:
    try:
        import psutil

        return psutil.Process().memory_info().rss / 2**20
    except Exception:  # psutil comes with distributed; without it, no memory figure
        return math.nan


def run_batch(payload: dict, indices: list[int]) -> dict:
    """Run the runs ``indices`` of a spec; returns ``{"rows": [...], "pid", "rss_mb"}``.

    Each row has ``run``, ``seed``, the drawn inputs, the task's columns and ``wall_time_s``.
    A run that raises becomes a row with ``failure = "exception"`` and the message as reason.
    """
    state = _state(payload)
    rows = []
    for i in indices:
        seed, inputs = draw_run(payload["seed"], payload["vary"], i)
        t0 = time.perf_counter()
        try:
            if payload["task"] == "sim":
                out = sim_run(state, inputs, payload["fixed"], seed)
            elif payload["task"] == "teach":
                out = teach_run(state, payload["teach"], inputs, seed)
            else:
                out = _python_run(state, inputs, seed)
        except Exception as exc:  # one run that raises is a row, never the end of the sweep
            msg = f"{type(exc).__name__}: {exc}".replace("\n", " ")
            tb = traceback.extract_tb(exc.__traceback__)
            where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
            out = {"converged": False, "stop_rule": "exception", "failure": "exception", "reason": msg + where}
        rows.append({"run": i, "seed": seed, **inputs, **out, "wall_time_s": time.perf_counter() - t0})
    return {"rows": rows, "pid": os.getpid(), "rss_mb": _rss_mb()}


# ---------------------------------------------------------------------------- sim
def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def start_pose(cfg, inputs: dict, fixed: dict, rng: np.random.Generator) -> np.ndarray:
    """The drawn start ``wTc`` of a free camera: base start, rotated, orbited, translated.

    The random directions are drawn whatever keys are varied (a fixed order), so adding a key
    to a spec changes no other key's meaning.
    """
    from vservo.vision import make_T, rot_z, thetau_to_R

    sign_z = 1.0 if rng.random() < 0.5 else -1.0
    axis = np.asarray(fixed["start_rotation_axis"]) if "start_rotation_axis" in fixed else None
    axis_r = _unit(rng)
    orbit_v = _unit(rng)
    direction = _unit(rng)
    wTc = np.array(cfg.start, float)
    R = np.eye(3)
    if "start_rotation_z_deg" in inputs:
        R = R @ rot_z(sign_z * math.radians(inputs["start_rotation_z_deg"]))
    if "start_rotation_deg" in inputs:
        R = R @ thetau_to_R((axis if axis is not None else axis_r) * math.radians(inputs["start_rotation_deg"]))
    wTc = wTc @ make_T(R, np.zeros(3))
    if "start_orbit_deg" in inputs:
        c = cfg.points_w.mean(axis=0)
        sight = c - wTc[:3, 3]
        sight /= max(np.linalg.norm(sight), 1e-12)
        u = orbit_v - (orbit_v @ sight) * sight
        u /= max(np.linalg.norm(u), 1e-12)
        Q = thetau_to_R(u * math.radians(inputs["start_orbit_deg"]))
        wTc = make_T(Q, c - Q @ c) @ wTc
    if "start_translation_m" in inputs:
        wTc[:3, 3] += direction * inputs["start_translation_m"]
    return wTc


def _noise_floor(cfg, simulate, seed: int) -> float:
    """The ``NOISE_FLOOR_QUANTILE`` quantile of the error norm at the goal under the run's noise.

    One simulation that starts at the goal with a vanishing gain (the camera stays put) and never
    stops early: its ``NOISE_FLOOR_DRAWS`` error norms are those of independent noise draws.
    """
    at_goal = dataclasses.replace(
        cfg,
        start=cfg.goal,
        gain=1e-300,
        mu=0.0,
        max_steps=NOISE_FLOOR_DRAWS - 1,
        stop_error=1e-300,
        seed=int(np.random.SeedSequence([seed, 1]).generate_state(1, np.uint32)[0]),
    )
    e = simulate(at_goal, record=False).history["error_norm"]
    return float(np.quantile(e, NOISE_FLOOR_QUANTILE))


def sim_run(state: dict, inputs: dict, fixed: dict, seed: int) -> dict:
    """One ideal-feature run (free camera) from the drawn inputs; returns the task's columns."""
    from vservo.servo import load_sim_config, simulate
    from vservo.vision import inv_T, thetau

    over = {k: (int(v) if k == "max_steps" else v) for k, v in inputs.items() if k in SIM_TOML_SCALARS}
    cfg = load_sim_config({**state["doc"], **over}) if over else state["cfg"]
    rng = np.random.default_rng(seed)
    changes: dict = {"seed": seed}
    if "pixel_noise_px" in inputs:
        changes["noise_px"] = float(inputs["pixel_noise_px"])
    if "focal_error" in inputs:
        changes["focal_error"] = float(inputs["focal_error"])
    if cfg.robot == "camera":
        changes["start"] = start_pose(cfg, inputs, fixed, rng)
    cfg = dataclasses.replace(cfg, **changes)
    stop_error = cfg.stop_error
    if cfg.noise_px > 0:
        stop_error = max(stop_error, _noise_floor(cfg, simulate, seed))
        cfg = dataclasses.replace(cfg, stop_error=stop_error)
    out: dict = {"stop_error": stop_error}
    if cfg.robot == "camera":
        cdTc = inv_T(np.asarray(cfg.goal)) @ cfg.start
        out["start_angle_deg"] = math.degrees(float(np.linalg.norm(thetau(cdTc[:3, :3]))))
        out["start_offset_m"] = float(np.linalg.norm(cdTc[:3, 3]))
        P_c = (cfg.points_w - cfg.start[:3, 3]) @ cfg.start[:3, :3]
        uv, Z = cfg.camera.project(P_c)
        if not (np.all(Z > 1e-9) and np.all(cfg.camera.in_view(uv, cfg.border_px))):
            out.update(converged=False, stop_rule="lost", failure="not_in_view", reason="start does not see the target")
            out.update(steps=0)
            return out
    res = simulate(cfg, record=False)
    e_hist = np.asarray(res.history["error_norm"], float)
    failure = "" if res.converged else classify_sim(res.reason, e_hist)
    out.update(
        converged=bool(res.converged),
        stop_rule=_SIM_STOP_RULE.get(res.reason, res.reason),
        failure=failure,
        reason=res.reason,
        steps=res.steps,
        final_error=res.final_error_norm,
        final_position_error_m=res.final_position_error_m,
        final_rotation_error_rad=res.final_rotation_error_rad,
    )
    return out


def classify_sim(reason: str, e_hist: np.ndarray) -> str:
    """Failure category of a sim run that did not converge, from its reason and error history."""
    direct = {"lost": "lost", "retreat": "retreat", "singular": "singular", "degenerate": "singular"}
    if reason in direct:
        return direct[reason]
    if reason == "diverged" or (len(e_hist) and not np.all(np.isfinite(e_hist))):
        return "diverged"
    if len(e_hist) > 1 and e_hist[-1] > DIVERGE_FACTOR * e_hist[0]:
        return "diverged"
    return "local_minimum" if stalled_at(e_hist) is not None else "timeout"


# ---------------------------------------------------------------------------- teach
def _teach_failure(reason: str, stop_rule: str, stalled: bool = False) -> str:
    r = (stop_rule or reason or "").lower()
    if "lost" in r or "handoff" in r or "safe stop" in r:
        return "lost"
    if "time" in r:
        return "local_minimum" if stalled else "timeout"
    if "singular" in r:
        return "singular"
    if "collision" in r or "off the map" in r:
        return "retreat"
    return "exception" if r.startswith("exception") else "timeout"


@contextlib.contextmanager
def _teach_world(true_camera, noise_std: float, rng: np.random.Generator):
    """Frames seen by the teach loop: rendered with the true camera, plus image noise.

    Thin adapter until the teach loop takes a World (issue 10): the loop renders with
    ``scene.camera`` (the believed one); here its ``render`` is swapped, in this worker process
    only, for one that renders with the true intrinsics and adds Gaussian noise (8-bit, clipped).
    """
    from vservo.scenes import render
    from vservo.scenes._render import RenderOutput

    from . import _teach

    def noisy_render(scene, wTc, camera=None, depth=True):
        out = render(scene, wTc, true_camera, depth=depth)
        if noise_std <= 0:
            return out
        rgb = out.rgb.astype(np.float32) + rng.normal(0.0, noise_std, out.rgb.shape).astype(np.float32)
        return RenderOutput(np.clip(np.rint(rgb), 0, 255).astype(np.uint8), out.depth, out.wTc, true_camera)

    old = _teach.render
    _teach.render = noisy_render
    try:
        yield
    finally:
        _teach.render = old


def teach_run(state: dict, teach_opts: dict, inputs: dict, seed: int) -> dict:
    """One rendered teach run from the drawn start, noise and calibration error."""
    from vservo.vision import Camera

    from ._teach import TeachOptions, run_teach

    scene = state["scene"]
    true_cam = scene.camera
    k = 1.0 + float(inputs.get("focal_error", 0.0))
    believed = Camera(true_cam.fx * k, true_cam.fy * k, true_cam.cx, true_cam.cy, true_cam.width, true_cam.height)
    start = (
        float(inputs.get("start_x", scene.start[0])),
        float(inputs.get("start_y", scene.start[1])),
        math.radians(float(inputs.get("start_phi_deg", math.degrees(scene.start[2])))),
    )
    run_scene = dataclasses.replace(scene, camera=believed)
    opts = dict(teach_opts)
    opts["robot"] = state.get("robot")  # teach.robot parsed (its path replaced); None: the scene's
    if "odometry_noise" in inputs:
        opts["odometry_noise"] = float(inputs["odometry_noise"])
    opt = TeachOptions(scene=run_scene, start=start, seed=seed, video=False, plots=False, progress=False, **opts)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 2]))
    try:
        with _teach_world(true_cam, float(inputs.get("image_noise_std", 0.0)), rng):
            result = run_teach(opt)  # no out: no files written
    finally:
        scene._gl_scene = run_scene._gl_scene  # the GL scene built for the copy is the same scene's
    s = result.to_dict()
    reason = str(s.get("reason", ""))
    stop_rule = str(s.get("stop_rule") or _teach_stop_rule(reason))
    conv = bool(s.get("converged"))
    return {
        "converged": conv,
        "stop_rule": stop_rule,
        "failure": "" if conv else _teach_failure(reason, stop_rule, _servo_stalled(s)),
        "reason": reason,
        "steps": int(s.get("steps", 0)),
        "final_error": float(s.get("final_feature_error_px", math.nan)),
        "final_position_error_m": float(s.get("final_position_error_m", math.nan)),
        "final_heading_error_deg": float(s.get("final_heading_error_deg", math.nan)),
        "time_s": float(s.get("time_s", math.nan)),
    }


def _servo_stalled(summary: dict) -> bool:
    """Whether the teach run's servo phase ran out of steps with its error stalled."""
    return any(p.get("name") == "servo" and p.get("stalled") for p in summary.get("phases") or ())


def _teach_stop_rule(reason: str) -> str:
    """The stop rule from a teach summary without ``stop_rule`` (before the teach result object)."""
    r = reason.lower()
    if r == "converged":
        return "feature_threshold"
    if "time" in r:
        return "timeout"
    if "lost" in r or "handoff" in r:
        return "lost"
    return r or "unknown"


# ---------------------------------------------------------------------------- python
def _python_run(state: dict, inputs: dict, seed: int) -> dict:
    res = state["fn"](dict(inputs), seed)
    if not isinstance(res, dict) or "converged" not in res:
        raise TypeError(f"function: expected a dict with 'converged', got {type(res).__name__}")
    conv = bool(res["converged"])
    return {
        "converged": conv,
        "stop_rule": str(res.get("stop_rule", "feature_threshold" if conv else "unknown")),
        "failure": "" if conv else str(res.get("failure", "timeout")),
        "reason": str(res.get("reason", "")),
        "steps": int(res.get("steps", 0)),
        "final_error": float(res.get("final_error", math.nan)),
    }
