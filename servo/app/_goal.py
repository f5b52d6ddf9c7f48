r"""Goal folders: teach without a scene (a real photo, a target file, a calibration).

``vservo teach --reference PHOTO --target TARGET.toml --camera CAM --out GOAL_DIR`` measures
the photo, finds the target's pose in it by PnP and ties the reference features to the
target's geometry (:func:`._teach.reference_from_targets`, the path ``teach --scene`` takes
too). The goal folder holds what ``replay --config`` and ``live --goal`` need:

- ``reference.png`` — the photo (lossless);
- ``camera.yaml`` — the calibration (OpenCV FileStorage YAML);
- ``target.toml`` — the target file (poster images copied beside it);
- ``config.toml`` — ``[run]``, ``[camera]``, ``[servo]`` (robot, mount, scheme, features, gains),
  ``[model]`` (the feature model) and ``[goal]``: ``tTcd`` (4x4, the desired camera pose in the
  target's frame), the robot limits the approach needs and how the pose was found.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from vservo.control import DiffDrive
from vservo.scenes import Poster, TargetSet, load_targets
from vservo.vision import Camera, InputError, inv_T, load_camera, read_image, save_camera

from ._pipeline import Reference, ServoConfig, build_reference
from ._runfolder import RunFolder

__all__ = ["Goal", "GoalResult", "goal_frame_pose", "load_goal", "make_goal"]

GOAL_FILES = ("reference.png", "camera.yaml", "target.toml", "config.toml")


@dataclass(frozen=True, eq=False)
class GoalResult:
    """What ``teach`` without a scene made (``to_dict()`` is its ``--json`` output)."""

    goal_dir: Path
    features: str
    scheme: str
    n_features: int
    cTt: np.ndarray  # (4, 4) target pose in the desired camera frame
    goal_from: str
    outputs: dict

    def to_dict(self) -> dict:
        return {
            "goal_dir": str(self.goal_dir),
            "features": self.features,
            "scheme": self.scheme,
            "n_features": self.n_features,
            "target_pose_in_camera": self.cTt.tolist(),
            "goal_from": self.goal_from,
            "converged": True,  # a goal was made (the contract's exit code 0)
            "outputs": self.outputs,
        }


def _target_tables(targets: TargetSet, out: Path) -> list[dict]:
    """The targets' tables as read, poster images copied into ``out`` (names kept)."""
    tables = []
    for t in targets.targets:
        tab = dict(t.source_table)
        if isinstance(t, Poster) and t.image_path is not None:
            dst = out / t.image_path.name
            if t.image_path.resolve() != dst.resolve():
                shutil.copyfile(t.image_path, dst)
            tab["image"] = dst.name
        tables.append(tab)
    return tables


def make_goal(
    reference_rgb: np.ndarray,
    camera: Camera,
    targets: TargetSet,
    cfg: ServoConfig,
    out,
    *,
    robot: DiffDrive | None = None,
) -> GoalResult:
    """Build the reference from ``reference_rgb`` + ``targets`` + ``camera`` and write the goal folder.

    Raises ``ValueError`` (naming the input) when the photo does not show the target or too few
    features; nothing is written then.
    """
    from ._teach import reference_from_targets

    if reference_rgb.shape[:2] != (camera.height, camera.width):
        raise InputError(
            f"--reference: the photo is {reference_rgb.shape[1]}x{reference_rgb.shape[0]} but the calibration "
            f"is {camera.width}x{camera.height}"
        )
    reference, tTcd, how = reference_from_targets(reference_rgb, camera, targets, cfg)
    robot = robot or cfg.robot
    run = RunFolder(out)
    cv2.imwrite(str(run.file("reference.png", "reference")), cv2.cvtColor(reference_rgb, cv2.COLOR_RGB2BGR))
    save_camera(camera, run.file("camera.yaml", "camera"))
    run.write_toml(
        "target.toml",
        {"name": targets.name, "description": targets.description, "targets": _target_tables(targets, run.path)},
        "target",
    )
    config = {
        "run": {
            "mode": "goal",
            "reference": "reference.png",
            "camera": "camera.yaml",
            "target": "target.toml",
            "target_source": targets.source,
            "scheme": cfg.scheme,
            "features": cfg.features,
            "seed": 0,
            "goal_from": how,
        },
        "camera": camera.to_dict(),
        "servo": cfg.to_dict(),
        "model": reference.model.to_dict(),
        "goal": {
            "tTcd": np.asarray(tTcd, float).tolist(),
            "a_max": robot.a_max,
            "ar_max": robot.ar_max,
            "radius": robot.radius,
        },
    }
    run.write_toml("config.toml", config, "config")
    return GoalResult(
        goal_dir=run.path,
        features=cfg.features,
        scheme=cfg.scheme,
        n_features=len(reference.measurement),
        cTt=inv_T(np.asarray(tTcd, float)),
        goal_from=how,
        outputs=dict(run.outputs),
    )


@dataclass(frozen=True, eq=False)
class Goal:
    """A goal folder, read back: what ``live`` servos to."""

    path: Path
    reference: Reference
    reference_rgb: np.ndarray
    camera: Camera
    targets: TargetSet
    cfg: ServoConfig
    robot: DiffDrive  # the servo's robot with the approach's limits
    tTcd: np.ndarray  # (4, 4) desired camera pose in the target's frame


def load_goal(path) -> Goal:
    """Read a goal folder written by :func:`make_goal` (or a teach run folder with a target).

    Raises :class:`vservo.vision.InputError` naming the folder and the file at fault.
    """
    from vservo.scenes import SceneError

    from ._replay import load_replay_config

    path = Path(path)
    if not path.is_dir():
        raise InputError(f"--goal: {path}: no such folder (expected a goal folder written by vservo teach)")
    missing = [f for f in GOAL_FILES if not (path / f).is_file()]
    if missing:
        raise InputError(f"--goal: {path}: not a goal folder (missing {', '.join(missing)})")
    cfg, model, doc = load_replay_config(path / "config.toml")
    g = doc.get("goal")
    if not isinstance(g, dict) or "tTcd" not in g:
        raise InputError(f"--goal: {path / 'config.toml'}: no [goal] table with tTcd")
    try:
        tTcd = np.asarray(g["tTcd"], float)
        if tTcd.shape != (4, 4) or not np.isfinite(tTcd).all():
            raise ValueError(f"expected a 4x4 matrix, got shape {tTcd.shape}")
        robot = replace(
            cfg.robot,
            a_max=float(g.get("a_max", cfg.robot.a_max)),
            ar_max=float(g.get("ar_max", cfg.robot.ar_max)),
            radius=float(g.get("radius", cfg.robot.radius)),
        )
    except (TypeError, ValueError) as exc:
        raise InputError(f"--goal: {path / 'config.toml'}: [goal]: {exc}") from None
    camera = load_camera(path / "camera.yaml")
    try:
        targets = load_targets(path / "target.toml")
    except SceneError as exc:
        raise InputError(f"--goal: {exc}") from None
    ref_rgb = read_image(path / "reference.png", "--goal reference.png")
    if ref_rgb.shape[:2] != (camera.height, camera.width):
        raise InputError(
            f"--goal: {path}: reference.png is {ref_rgb.shape[1]}x{ref_rgb.shape[0]} but camera.yaml is "
            f"{camera.width}x{camera.height}"
        )
    reference = build_reference(ref_rgb, camera, cfg, model)
    return Goal(path, reference, ref_rgb, camera, targets, replace(cfg, robot=robot), robot, tTcd)


def goal_frame_pose(goal: Goal) -> np.ndarray:
    """``wTt``: the target's pose in the live world frame, the robot's goal pose on the ground
    (origin under the robot at the goal, x forward, z up): ``wTt = wTr_goal rTc cdTt``. The
    goal robot pose is then (0, 0, 0), and a camera pose ``tTc`` from PnP is ``wTt tTc``."""
    rTc = goal.cfg.rTc
    wTcd = rTc  # the robot at the goal stands at the world origin
    return wTcd @ inv_T(goal.tTcd)
