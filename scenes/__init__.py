"""scenes: scene files (TOML), targets with ground-truth geometry, the off-screen renderer,
and the robot (a :class:`vservo.control.DiffDrive` with its camera mount, ``scene.rig``).

Importing ``scenes`` sets ``PYOPENGL_PLATFORM=egl`` (unless already set) before pyrender loads.

>>> from scenes import load_scene, render
>>> scene = load_scene("default")
>>> out = render(scene, scene.rig.wTc(scene.goal))     # out.rgb, out.depth
>>> truth = scene.truth(out.wTc)                       # projected ground truth
"""

from typing import TYPE_CHECKING

from vservo.vision._lazy import attach

# The public names, one list: imported for type checkers here, and on first use at run time
# (PEP 562 __getattr__ below), so importing the package loads no submodule yet.
if TYPE_CHECKING:
    from ._gl import GLUnavailable, gl_available
    from ._render import RenderOutput, cTgl, render, warm_up
    from ._scene import (
        Scene,
        Wall,
        builtin_scenes,
        line_rho_theta,
        load_robot,
        load_scene,
        polygon_area_centroid,
        robot_from_fields,
        robot_from_text,
        scene_from_dict,
    )
    from ._spec import SceneError
    from ._targets import (
        TARGET_TYPES,
        Checker,
        Dots,
        Frame,
        Poster,
        Region,
        Tag,
        Tape,
        Target,
        TargetSet,
        load_targets,
        project_targets,
    )

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "GLUnavailable",
    "gl_available",
    "RenderOutput",
    "cTgl",
    "render",
    "warm_up",
    "Scene",
    "Wall",
    "builtin_scenes",
    "line_rho_theta",
    "load_robot",
    "load_scene",
    "polygon_area_centroid",
    "robot_from_fields",
    "robot_from_text",
    "scene_from_dict",
    "SceneError",
    "TARGET_TYPES",
    "Checker",
    "Dots",
    "Frame",
    "Poster",
    "Region",
    "Tag",
    "Tape",
    "Target",
    "TargetSet",
    "load_targets",
    "project_targets",
]
