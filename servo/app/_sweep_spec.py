r"""The sweep spec (TOML, shared/CLI.md ``sweep``): what is varied, how each run's inputs are drawn.

A spec names a task (``sim``: ideal features from a ``vservo sim`` TOML; ``teach``: a rendered
teach run on a scene; ``python``: a function of the user's), a number of runs, a seed and the
varied inputs, each ``[low, high]`` (uniform) or ``{choices = [...]}``. Run ``i`` draws its
inputs and its own seed from ``SeedSequence([spec.seed, i])`` only, so a run's row does not
depend on which worker ran it, in which order, or how many runs came before it.

Varied keys, by task (degrees only as ``*_deg``):

``sim``
    ``start_translation_m`` (random direction, this distance from the base start),
    ``start_rotation_deg`` (random axis, or ``start_rotation_axis`` in the camera frame, this
    angle, about the camera centre), ``start_rotation_z_deg`` (about the optical axis, random
    sign), ``start_orbit_deg`` (the camera orbits the target centroid by this angle about a
    random axis perpendicular to its line of sight, so the target stays in view),
    ``pixel_noise_px`` (the sim's ``noise_px``), ``focal_error``, and any top-level numeric or
    string key of the sim TOML by its name (``gain``, ``interaction``, ``mu``, ...).
``teach``
    ``start_x``, ``start_y`` [m], ``start_phi_deg``, ``odometry_noise``, ``image_noise_std``
    (std of Gaussian noise added to every rendered 8-bit image, grey levels), ``focal_error``
    (the controller believes ``f = (1 + focal_error) f_true``). Its ``[teach]`` table sets the
    options of every run (:data:`TEACH_OPTIONS`); ``robot = "file.toml"`` (relative to the spec)
    replaces the scene's robot, as ``vservo teach --robot`` does (e.g. a pan joint).
``python``
    any key; ``function = "file.py:name"`` (relative to the spec) is called as
    ``name(inputs: dict, seed: int) -> dict`` with at least ``converged``.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Param", "SweepSpec", "load_sweep_spec", "draw_run", "TASKS"]

TASKS = ("sim", "teach", "python")

#: keys with a meaning of their own per task (besides the sim TOML's own keys for ``sim``)
SIM_KEYS = (
    "start_translation_m",
    "start_rotation_deg",
    "start_rotation_z_deg",
    "start_orbit_deg",
    "pixel_noise_px",
    "focal_error",
)
TEACH_KEYS = ("start_x", "start_y", "start_phi_deg", "odometry_noise", "image_noise_std", "focal_error")
#: sim TOML keys that may be varied by name (tables such as camera/start/goal may not)
SIM_TOML_SCALARS = (
    "dt",
    "gain",
    "interaction",
    "depth",
    "max_steps",
    "stop_error",
    "features",
    "mu",
    "max_linear",
    "max_angular",
    "border_px",
    "retreat_factor",
)
#: teach options set by the spec's [teach] table
TEACH_OPTIONS = (
    "scheme",
    "features",
    "dt",
    "standoff",
    "max_servo_steps",
    "max_handoff_wait",
    "odometry_noise",
    "robot",
)


@dataclass(frozen=True)
class Param:
    """One varied input: uniform on ``[low, high]`` or one of ``choices`` (equally likely)."""

    name: str
    low: float = math.nan
    high: float = math.nan
    choices: tuple = ()

    def draw(self, rng: np.random.Generator):
        if self.choices:
            return self.choices[int(rng.integers(len(self.choices)))]
        if self.low == self.high:
            rng.random()  # keep the stream's position independent of the range
            return float(self.low)
        return float(self.low + (self.high - self.low) * rng.random())

    @property
    def numeric(self) -> bool:
        return not self.choices or all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in self.choices)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (see the module docstring)."""

    path: Path
    text: str
    runs: int
    seed: int
    task: str
    base: str  # sim: resolved path of the sim TOML; teach: scene name or path; python: "file.py:name"
    vary: tuple[Param, ...]
    fixed: dict = field(default_factory=dict)  # sim: rotation axis; python: nothing
    teach: dict = field(default_factory=dict)
    batch_size: int = 0  # 0: chosen from the number of runs and workers
    report: dict = field(default_factory=dict)

    @property
    def digest(self) -> str:
        """sha256 of the spec's text: a results folder belongs to one spec."""
        return hashlib.sha256(self.text.encode()).hexdigest()[:16]

    @property
    def varied(self) -> list[str]:
        return [p.name for p in self.vary]

    def payload(self) -> dict:
        """What a worker needs (plain, small, picklable; the spec file need not be readable there)."""
        return {
            "digest": self.digest,
            "task": self.task,
            "base": self.base,
            "base_text": Path(self.base).read_text() if self.task == "sim" else "",
            "seed": self.seed,
            "vary": self.vary,
            "fixed": self.fixed,
            "teach": self.teach,
            # the robot file's text: a worker need not read the file either
            "robot_text": Path(self.teach["robot"]).read_text() if "robot" in self.teach else "",
        }


def _bad(path, key: str, expected: str, got) -> ValueError:
    return ValueError(f"{path}: key '{key}': expected {expected}, got {got!r}")


def _param(path, name: str, v) -> Param:
    key = f"vary.{name}"
    if isinstance(v, dict):
        ch = v.get("choices")
        if set(v) != {"choices"} or not isinstance(ch, list) or not ch:
            raise _bad(path, key, "[low, high] or {choices = [...]} (a non-empty list)", v)
        return Param(name, choices=tuple(ch))
    if (
        not isinstance(v, list)
        or len(v) != 2
        or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
        or v[0] > v[1]
    ):
        raise _bad(path, key, "[low, high] with finite numbers, low <= high (or {choices = [...]})", v)
    return Param(name, float(v[0]), float(v[1]))


def _check_range(path, p: Param, lo: float, hi: float, what: str) -> None:
    vals = list(p.choices) if p.choices else [p.low, p.high]
    for x in vals:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not lo <= x <= hi:
            raise _bad(path, f"vary.{p.name}", f"{what} in [{lo}, {hi}]", x)


def load_sweep_spec(path) -> SweepSpec:
    """Read and validate a sweep spec; ``ValueError`` names the file and the key at fault."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"SPEC: file not found: {path}")
    text = path.read_text()
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"SPEC: {path}: not valid TOML ({exc})") from None
    known = {"runs", "seed", "task", "base", "function", "teach", "vary", "start_rotation_axis", "batch_size", "report"}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise ValueError(f"{path}: key '{unknown[0]}': unknown (known: {', '.join(sorted(known))})")
    runs = doc.get("runs")
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise _bad(path, "runs", "an integer >= 1", runs)
    seed = doc.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _bad(path, "seed", "an integer >= 0", seed)
    task = doc.get("task", "sim")
    if task not in TASKS:
        raise _bad(path, "task", " or ".join(repr(t) for t in TASKS), task)
    batch = doc.get("batch_size", 0)
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 0:
        raise _bad(path, "batch_size", "an integer >= 0 (0: automatic)", batch)
    vary_doc = doc.get("vary", {})
    if not isinstance(vary_doc, dict):
        raise _bad(path, "vary", "a table", vary_doc)
    vary_doc = dict(vary_doc)
    if "start_rotation_axis" in vary_doc:  # CLI.md writes the fixed axis among the varied keys
        if "start_rotation_axis" in doc:
            raise _bad(path, "vary.start_rotation_axis", "one start_rotation_axis (also given at the top)", "both")
        doc = {**doc, "start_rotation_axis": vary_doc.pop("start_rotation_axis")}
    vary = tuple(_param(path, k, v) for k, v in vary_doc.items())
    fixed: dict[str, Any] = {}
    teach: dict[str, Any] = {}
    base = doc.get("base")
    if task == "sim":
        if not isinstance(base, str):
            raise _bad(path, "base", "the path of a sim TOML (relative to the spec)", base)
        bpath = (path.parent / base).resolve()
        if not bpath.is_file():
            raise ValueError(f"{path}: key 'base': file not found: {bpath}")
        from vservo.servo import load_sim_config

        try:
            cfg = load_sim_config(bpath)
        except ValueError as exc:
            raise ValueError(f"{path}: key 'base' ({bpath}): {exc}") from None
        base = str(bpath)
        for p in vary:
            if p.name not in SIM_KEYS and p.name not in SIM_TOML_SCALARS:
                raise _bad(path, f"vary.{p.name}", "a sim key (" + ", ".join(SIM_KEYS + SIM_TOML_SCALARS) + ")", p.name)
        _sim_ranges(path, vary, cfg)
        if "start_rotation_axis" in doc:
            ax = doc["start_rotation_axis"]
            a = np.asarray(ax, float) if isinstance(ax, list) and len(ax) == 3 else None
            if a is None or not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0:
                raise _bad(path, "start_rotation_axis", "a non-zero [x, y, z] (camera frame)", ax)
            fixed["start_rotation_axis"] = (a / np.linalg.norm(a)).tolist()
        # each varied sim TOML key is checked by the sim's own loader, at both ends / every choice
        base_doc = tomllib.loads(Path(base).read_text())
        for p in vary:
            if p.name in SIM_TOML_SCALARS:
                for val in p.choices or (p.low, p.high):
                    v = int(val) if p.name == "max_steps" and isinstance(val, float) else val
                    try:
                        load_sim_config({**base_doc, p.name: v})
                    except ValueError as exc:
                        raise ValueError(f"{path}: key 'vary.{p.name}': {exc}") from None
    elif task == "teach":
        if not isinstance(base, str):
            raise _bad(path, "base", "a built-in scene name or a scene file", base)
        from vservo.scenes import load_scene

        spath = path.parent / base
        src = str(spath.resolve()) if spath.is_file() else base
        try:
            scene = load_scene(src)
        except (ValueError, KeyError, FileNotFoundError) as exc:
            raise ValueError(f"{path}: key 'base': {exc}") from None
        base = src
        tdoc = doc.get("teach", {})
        if not isinstance(tdoc, dict):
            raise _bad(path, "teach", "a table", tdoc)
        for k in tdoc:
            if k not in TEACH_OPTIONS:
                raise _bad(path, f"teach.{k}", "one of " + ", ".join(TEACH_OPTIONS), k)
        teach = dict(tdoc)
        if "robot" in teach:
            teach["robot"] = _teach_robot(path, teach, scene)
        for p in vary:
            if p.name not in TEACH_KEYS:
                raise _bad(path, f"vary.{p.name}", "a teach key (" + ", ".join(TEACH_KEYS) + ")", p.name)
            if p.name == "focal_error":
                _check_range(path, p, -0.5, 0.5, "a relative error")
            if p.name in ("odometry_noise", "image_noise_std"):
                _check_range(path, p, 0.0, math.inf, "a std")
        _teach_starts(path, vary, scene)
    else:
        fn = doc.get("function")
        if not isinstance(fn, str) or ":" not in fn:
            raise _bad(path, "function", "'file.py:name' (relative to the spec)", fn)
        file, name = fn.rsplit(":", 1)
        fpath = (path.parent / file).resolve()
        if not fpath.is_file():
            raise ValueError(f"{path}: key 'function': file not found: {fpath}")
        base = f"{fpath}:{name}"
    report = doc.get("report", {})
    if not isinstance(report, dict):
        raise _bad(path, "report", "a table", report)
    return SweepSpec(path, text, runs, seed, task, base, vary, fixed, teach, batch, report)


def _sim_ranges(path, vary, cfg) -> None:
    for p in vary:
        if p.name in ("pixel_noise_px", "start_translation_m"):
            _check_range(path, p, 0.0, math.inf, "a number >= 0")
        elif p.name == "focal_error":
            _check_range(path, p, -0.9, 10.0, "a relative error")
        elif p.name in ("start_rotation_deg", "start_rotation_z_deg", "start_orbit_deg"):
            _check_range(path, p, -360.0, 360.0, "an angle [deg]")
    names = {p.name for p in vary}
    if cfg.robot != "camera" and names & {
        "start_translation_m",
        "start_rotation_deg",
        "start_rotation_z_deg",
        "start_orbit_deg",
    }:
        raise ValueError(f"{path}: the start_* keys of task 'sim' move a free camera; base has robot = {cfg.robot!r}")


def _teach_robot(path, teach: dict, scene) -> str:
    """The resolved path of ``teach.robot``, checked: a robot file the row's scheme and features
    can drive (as ``vservo teach --robot``)."""
    from vservo.scenes import SceneError, load_robot

    from ._teach import default_features, servo_config_for

    name = teach["robot"]
    if not isinstance(name, str):
        raise _bad(path, "teach.robot", "a robot file (TOML with a [robot] table, relative to the spec)", name)
    rpath = (path.parent / name).resolve()
    try:
        robot = load_robot(rpath)
        servo_config_for(
            scene,
            teach.get("scheme", "ibvs"),
            teach.get("features") or default_features(scene),
            float(teach.get("dt", 0.05)),
            robot=robot,
        )
    except (SceneError, ValueError) as exc:
        raise ValueError(f"{path}: key 'teach.robot': {exc}") from None
    return str(rpath)


def _teach_starts(path, vary, scene) -> None:
    """Every corner of the start box must be a valid start in the scene (on the map, off walls)."""
    box = {p.name: p for p in vary}
    xs = [box["start_x"].low, box["start_x"].high] if "start_x" in box and not box["start_x"].choices else None
    ys = [box["start_y"].low, box["start_y"].high] if "start_y" in box and not box["start_y"].choices else None
    for x in xs or [scene.start[0]]:
        for y in ys or [scene.start[1]]:
            try:
                scene.check_pose((x, y, 0.0), "start box corner")
            except ValueError as exc:
                raise ValueError(f"{path}: key 'vary.start_x/start_y': {exc}") from None


def draw_run(seed: int, vary, index: int) -> tuple[int, dict]:
    """Inputs and seed of run ``index``: from ``SeedSequence([seed, index])`` only.

    Returns ``(run_seed, inputs)``; the run seed seeds everything random inside the run (noise,
    random axes), so re-running one row needs only the spec and its index (or its seed).
    """
    ss = np.random.SeedSequence([int(seed), int(index)])
    run_seed = int(ss.generate_state(1, np.uint32)[0] & 0x7FFFFFFF)
    rng = np.random.default_rng(ss.spawn(1)[0])
    return run_seed, {p.name: p.draw(rng) for p in vary}
