r"""Scenes: ground, walls, lights, targets, the robot and its camera mount, goal and start.

A scene file is TOML (see ``scenes/builtin/*.toml`` and docs/scenes.md). Angles in the file are
degrees (``*_deg``); everything in Python is SI and radians.

The robot pose is q = (x, y, phi) on the ground plane; ``wTr`` puts the robot frame (x forward,
y left, z up) at (x, y, 0) rotated by phi about world z. The camera mount ``rTc`` is the camera
pose in the robot frame: a forward-looking OpenCV camera (z forward, x right, y down) at
``xyz``, pitched down by ``tilt_deg`` and panned left by ``pan_deg``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vservo.control import CameraMount, DiffDrive
from vservo.vision import Camera

from ._spec import Fields, SceneError, parse_toml, read_toml
from ._targets import (
    Target,
    TargetSet,
    line_rho_theta,
    polygon_area_centroid,
    project_targets,
    targets_from_fields,
)

__all__ = [
    "Scene",
    "Wall",
    "builtin_scenes",
    "line_rho_theta",
    "load_robot",
    "load_scene",
    "polygon_area_centroid",
    "robot_from_fields",
]

BUILTIN_DIR = Path(__file__).parent / "builtin"


@dataclass(frozen=True)
class Wall:
    """A vertical box from ``p0`` to ``p1`` (world xy) of given height and thickness."""

    p0: tuple[float, float]
    p1: tuple[float, float]
    height: float = 1.5
    thickness: float = 0.1
    color: tuple[float, float, float] = (0.85, 0.85, 0.8)

    def distance(self, xy) -> float:
        """Distance [m] from point ``xy`` to the wall's centre segment, minus half the thickness."""
        p0, p1, p = np.asarray(self.p0), np.asarray(self.p1), np.asarray(xy, float)
        d = p1 - p0
        s = np.clip(np.dot(p - p0, d) / np.dot(d, d), 0.0, 1.0)
        return float(np.linalg.norm(p - (p0 + s * d)) - self.thickness / 2)


@dataclass(eq=False)
class Light:
    kind: str  # "directional", "point", "spot"
    color: np.ndarray
    intensity: float
    position: np.ndarray | None = None
    direction: np.ndarray | None = None


@dataclass(eq=False)
class Scene:
    """A loaded scene. Build with :func:`load_scene`."""

    name: str
    description: str
    source: str
    camera: Camera
    robot: DiffDrive  # THE robot model (control); its ``mount`` is the camera rig
    goal: tuple[float, float, float]
    start: tuple[float, float, float]
    ground_size: tuple[float, float]
    ground_center: tuple[float, float]
    ground_color: np.ndarray
    background: np.ndarray
    shading: str
    ambient: float
    walls: list[Wall] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    targets: list[Target] = field(default_factory=list)
    _gl_scene: Any = field(default=None, repr=False)

    # ------------------------------------------------------------------ queries
    @property
    def rig(self) -> CameraMount:
        """The camera mount on the robot (``self.robot.mount``): ``rig.rTc``, ``rig.wTc(q)``."""
        return self.robot.mount

    def target(self, name: str) -> Target:
        for t in self.targets:
            if t.name == name:
                return t
        raise KeyError(f"scene {self.name!r} has no target named {name!r} (has {[t.name for t in self.targets]})")

    def targets_of(self, kind: str) -> list[Target]:
        return [t for t in self.targets if t.kind == kind]

    def check_pose(self, q, what: str = "pose") -> None:
        """Raise ``ValueError`` if the robot at q would be off the map or inside a wall."""
        x, y, phi = (float(v) for v in q)
        if not all(math.isfinite(v) for v in (x, y, phi)):
            raise ValueError(f"{what}: expected finite numbers, got {q!r}")
        cx, cy = self.ground_center
        hx, hy = self.ground_size[0] / 2, self.ground_size[1] / 2
        r = self.robot.radius
        if not (cx - hx + r <= x <= cx + hx - r and cy - hy + r <= y <= cy + hy - r):
            raise ValueError(
                f"{what}: ({x:.3f}, {y:.3f}) is off the map of scene {self.name!r} "
                f"(x in [{cx - hx + r:.2f}, {cx + hx - r:.2f}], y in [{cy - hy + r:.2f}, {cy + hy - r:.2f}] m)"
            )
        for k, w in enumerate(self.walls):
            if w.distance((x, y)) < r:
                raise ValueError(
                    f"{what}: ({x:.3f}, {y:.3f}) puts the robot (radius {r} m) inside wall {k} of scene {self.name!r}"
                )

    def truth(self, wTc, camera: Camera | None = None, margin: float = 0.0) -> dict:
        """Ground-truth features projected at camera pose ``wTc``: :func:`project_targets` of the
        scene's targets (the world frame is the targets' frame)."""
        return project_targets(self.targets, wTc, camera or self.camera, margin)

    def target_set(self) -> TargetSet:
        """The scene's targets as a :class:`TargetSet` whose frame is the world frame."""
        return TargetSet(self.targets, name=self.name, source=self.source, camera=self.camera)

    def describe(self) -> dict:
        return {
            "name": self.name,
            "description": self.description,
            "goal": list(self.goal),
            "start": list(self.start),
            "targets": [t.describe() for t in self.targets],
        }


# ---------------------------------------------------------------------- loading
def builtin_scenes() -> list[str]:
    """Names of the scenes shipped with vservo."""
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


def load_scene(name_or_path) -> Scene:
    """Load a built-in scene by name or a scene TOML file by path.

    Raises ``SceneError`` (a ``ValueError``) naming the file and field for a malformed file.
    """
    p = Path(str(name_or_path))
    if not p.suffix and (BUILTIN_DIR / f"{p.name}.toml").is_file() and not p.is_file():
        p = BUILTIN_DIR / f"{p.name}.toml"
    if not p.is_file():
        raise SceneError(
            f"scene {str(name_or_path)!r}: not a built-in scene ({', '.join(builtin_scenes())}) nor a TOML file"
        )
    doc = read_toml(p)
    return scene_from_dict(doc, str(p), p.parent)


def robot_from_fields(rb: Fields) -> DiffDrive:
    """THE ``[robot]`` table (with ``[robot.mount]``) of a scene file, or of a robot file given to
    ``vservo teach --robot`` (the same keys; defaults in docs/scenes.md)."""
    wheel = (
        rb.num("wheel_radius", 0.05, positive=True),
        rb.num("wheel_base", 0.3, positive=True),
        rb.num("wheel_speed_max", 20.0, positive=True),
    )
    robot_limits: dict[str, Any] = dict(
        v_max=rb.num("v_max", 0.5, positive=True),
        omega_max=rb.num("omega_max", 1.5, positive=True),
        a_max=rb.num("a_max", 0.5, positive=True),
        ar_max=rb.num("ar_max", 0.5, positive=True),
        radius=rb.num("radius", 0.2, positive=True),
    )
    if rb.bool("pan_joint", False):  # a pan joint under the camera (the visibility task turns it)
        robot_limits.update(
            pan_joint=True,
            pan_rate_max=math.radians(rb.num("pan_rate_max_deg", 90.0, positive=True)),
            pan_limit=math.radians(rb.num("pan_limit_deg", 60.0, positive=True, hi=180)),
        )
    mt = rb.table_("mount", {})
    rig = CameraMount(
        tuple(mt.vec("xyz", 3, [0.1, 0.0, 0.3])),
        math.radians(mt.num("tilt_deg", 0.0, lo=-89, hi=89)),
        math.radians(mt.num("pan_deg", 0.0, lo=-180, hi=180)),
    )
    robot = DiffDrive(*wheel, mount=rig, **robot_limits)
    mt.check_unknown()
    rb.check_unknown()
    return robot


def load_robot(path=None) -> DiffDrive:
    """A robot file: TOML with a ``[robot]`` table (and ``[robot.mount]``) as in scene files;
    ``None``: the scene format's defaults (docs/scenes.md). Raises ``SceneError`` naming the file
    and field."""
    if path is None:
        return robot_from_fields(Fields({}, "<defaults>", "robot"))
    p = Path(str(path))
    if not p.is_file():
        raise SceneError(f"robot file {str(path)!r}: no such file")
    return _robot_from_doc(read_toml(p), str(p))


def robot_from_text(text: str, source: str) -> DiffDrive:
    """:func:`load_robot` of a robot file's text (``source`` names it in errors): a sweep's
    workers get the text, not the file."""
    return _robot_from_doc(parse_toml(text, source), source)


def _robot_from_doc(doc: dict, source: str) -> DiffDrive:
    f = Fields(doc, source)
    robot = robot_from_fields(f.table_("robot"))
    f.check_unknown()
    return robot


def scene_from_dict(doc: dict, source: str = "<dict>", base: Path | None = None) -> Scene:
    """Build a scene from a parsed TOML document (see :func:`load_scene`)."""
    base = base or Path.cwd()
    f = Fields(doc, source)
    name = f.text("name", Path(source).stem)
    description = f.text("description", "")

    cam = f.table_("camera", {})
    width, height = cam.integer("width", 640, lo=8), cam.integer("height", 480, lo=8)
    if cam.has("fx"):
        camera = Camera(
            cam.num("fx", positive=True),
            cam.num("fy", positive=True),
            cam.num("cx", (width - 1) / 2),
            cam.num("cy", (height - 1) / 2),
            width,
            height,
        )
    else:
        c = Camera.from_fov(width, height, cam.num("hfov_deg", 60.0, lo=5, hi=170))
        camera = c
    cam.check_unknown()

    robot = robot_from_fields(f.table_("robot", {}))

    g = f.table_("ground", {})
    ground_size = tuple(g.vec("size", 2, [10.0, 10.0]))
    if min(ground_size) <= 0:
        g.fail("size", f"expected two sizes > 0 m, got {list(ground_size)}")
    ground_center = tuple(g.vec("center", 2, [0.0, 0.0]))
    ground_color = g.color("color", [0.55, 0.55, 0.55])
    g.check_unknown()

    walls = []
    for w in f.tables("walls"):
        p0, p1 = w.vec("from", 2), w.vec("to", 2)
        if np.allclose(p0, p1):
            w.fail("to", "a wall needs two different end points")
        walls.append(
            Wall(
                tuple(p0),
                tuple(p1),
                w.num("height", 1.5, positive=True),
                w.num("thickness", 0.1, positive=True),
                tuple(w.color("color", [0.85, 0.85, 0.8])),
            )
        )
        w.check_unknown()

    lights = []
    for lf in f.tables("lights"):
        kind = lf.text("type", choices=("directional", "point", "spot"))
        light = Light(kind, lf.color("color", [1.0, 1.0, 1.0]), lf.num("intensity", 3.0, lo=0))
        if kind == "directional":
            light.direction = lf.vec("direction", 3)
            if np.linalg.norm(light.direction) == 0:
                lf.fail("direction", "expected a non-zero vector")
        else:
            light.position = lf.vec("position", 3)
            light.direction = lf.vec("direction", 3, [0.0, 0.0, -1.0])
        lights.append(light)
        lf.check_unknown()

    targets = targets_from_fields(f, base)  # THE [[targets]] parser (scene files and target files)

    shading = f.text("shading", "flat", choices=("flat", "lit"))
    ambient = f.num("ambient", 0.35, lo=0, hi=1)
    background = f.color("background", [0.75, 0.8, 0.85])
    scene = Scene(
        name=name,
        description=description,
        source=source,
        camera=camera,
        robot=robot,
        goal=f.pose("goal"),
        start=f.pose("start"),
        ground_size=ground_size,
        ground_center=ground_center,
        ground_color=ground_color,
        background=background,
        shading=shading,
        ambient=ambient,
        walls=walls,
        lights=lights,
        targets=targets,
    )
    f.check_unknown()
    for key in ("goal", "start"):
        try:
            scene.check_pose(getattr(scene, key), f"{source}: {key}")
        except ValueError as exc:
            raise SceneError(str(exc)) from None
    return scene
