r"""Off-screen rendering of a scene at a camera pose: RGB and metric depth.

The OpenCV camera pose ``wTc`` becomes pyrender's (OpenGL: y up, looking down -z) by
``wTgl = wTc @ cTgl`` with ``cTgl = diag(1, -1, -1, 1)``. The principal point is shifted by
+0.5 px because OpenCV puts pixel centres at integers and OpenGL at half-integers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from vservo.vision import Camera

from . import _gl
from ._gl import get_renderer, pyrender, render_color
from ._scene import Scene
from ._targets import Part

__all__ = ["RenderOutput", "render", "cTgl"]

cTgl = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV -> OpenGL camera axes, self-inverse
ZNEAR, ZFAR = 0.05, 40.0
#: Where pyrender's depth is sampled, relative to the pixel centre (u right, v down) [px]:
#: the multisample depth buffer is resolved by taking sample 0 of Mesa's 4x MSAA pattern.
#: Measured: oblique planes at 5 m are off by up to 1.7 mm without the correction, 0.11 mm with it.
DEPTH_SAMPLE_OFFSET = (-0.125, 0.375)
_maps: dict = {}


def _recentre_depth(depth: np.ndarray) -> np.ndarray:
    """Resample the depth image at the pixel centres (bilinear), except near discontinuities."""
    h, w = depth.shape
    if (w, h) not in _maps:
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        _maps[(w, h)] = (uu - DEPTH_SAMPLE_OFFSET[0], vv - DEPTH_SAMPLE_OFFSET[1])
    mx, my = _maps[(w, h)]
    out = cv2.remap(depth, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    k = np.ones((3, 3), np.uint8)
    lo, hi = cv2.erode(depth, k), cv2.dilate(depth, k)
    keep = (lo <= 0) | (hi - lo > 0.02 * hi)
    out[keep] = depth[keep]
    return out


@dataclass(frozen=True, eq=False)
class RenderOutput:
    """One rendered frame: ``rgb`` (H, W, 3) uint8 (contiguous), ``depth`` (H, W) float32 z-depth
    in metres at the pixel centres (0 where nothing was hit), the camera pose ``wTc`` and the camera."""

    rgb: np.ndarray
    depth: np.ndarray
    wTc: np.ndarray
    camera: Camera

    @property
    def bgr(self) -> np.ndarray:
        """The image in OpenCV's channel order."""
        return np.ascontiguousarray(self.rgb[:, :, ::-1])


def _material(part: Part):
    if part.texture is not None:
        tex = pyrender.Texture(
            source=part.texture,
            source_channels="RGB",
            sampler=pyrender.Sampler(
                magFilter=pyrender.constants.GLTF.LINEAR,
                minFilter=pyrender.constants.GLTF.LINEAR_MIPMAP_LINEAR,
                wrapS=pyrender.constants.GLTF.CLAMP_TO_EDGE,
                wrapT=pyrender.constants.GLTF.CLAMP_TO_EDGE,
            ),
        )
        return pyrender.MetallicRoughnessMaterial(
            baseColorTexture=tex, baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0, roughnessFactor=1.0
        )
    c = [float(v) for v in part.color] + [1.0]
    return pyrender.MetallicRoughnessMaterial(baseColorFactor=c, metallicFactor=0.0, roughnessFactor=1.0)


def _primitive(part: Part, wTt: np.ndarray):
    v = part.vertices @ wTt[:3, :3].T + wTt[:3, 3]
    f = np.asarray(part.faces, dtype=np.uint32)
    normals = np.tile(wTt[:3, 2], (len(v), 1))
    return pyrender.Primitive(
        positions=v.astype(np.float32),
        normals=normals.astype(np.float32),
        # pyrender samples textures with GL's origin (bottom-left row of the image): flip v
        texcoord_0=None
        if part.uv is None
        else np.column_stack([part.uv[:, 0], 1.0 - part.uv[:, 1]]).astype(np.float32),
        indices=f,
        material=_material(part),
    )


def _box(center, size, yaw, color):
    import trimesh

    box = trimesh.creation.box(extents=size)
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = center
    box.apply_transform(T)
    mat = pyrender.MetallicRoughnessMaterial(
        baseColorFactor=[*map(float, color), 1.0], metallicFactor=0.0, roughnessFactor=1.0
    )
    return pyrender.Mesh.from_trimesh(box, material=mat, smooth=False)


def build_gl_scene(scene: Scene) -> tuple[Any, Any]:
    """The pyrender Scene of a vservo Scene, and its camera node (cached on the scene)."""
    if scene._gl_scene is not None:
        return scene._gl_scene
    gl = pyrender.Scene(bg_color=[*map(float, scene.background), 1.0], ambient_light=[scene.ambient] * 3)
    # ground: a quad at z = 0, facing up
    gx, gy = scene.ground_size
    cx, cy = scene.ground_center
    ground = Part(
        np.array(
            [
                [cx - gx / 2, cy - gy / 2, 0],
                [cx + gx / 2, cy - gy / 2, 0],
                [cx + gx / 2, cy + gy / 2, 0],
                [cx - gx / 2, cy + gy / 2, 0],
            ]
        ),
        np.array([[0, 1, 2], [0, 2, 3]]),
        scene.ground_color,
    )
    gl.add(pyrender.Mesh([_primitive(ground, np.eye(4))]))
    for w in scene.walls:
        p0, p1 = np.asarray(w.p0), np.asarray(w.p1)
        d = p1 - p0
        yaw = float(np.arctan2(d[1], d[0]))
        mid = (p0 + p1) / 2
        gl.add(_box([mid[0], mid[1], w.height / 2], [float(np.linalg.norm(d)), w.thickness, w.height], yaw, w.color))
    for t in scene.targets:
        gl.add(pyrender.Mesh([_primitive(p, t.wTt) for p in t.parts]))
    for light in scene.lights:
        color = [float(v) for v in light.color]
        if light.kind == "directional":
            node = pyrender.DirectionalLight(color=color, intensity=light.intensity)
            pose = _look_along(np.zeros(3), light.direction)
        elif light.kind == "point":
            node = pyrender.PointLight(color=color, intensity=light.intensity)
            pose = _look_along(light.position, light.direction)
        else:
            node = pyrender.SpotLight(color=color, intensity=light.intensity, outerConeAngle=np.pi / 4)
            pose = _look_along(light.position, light.direction)
        gl.add(node, pose=pose)
    cam = pyrender.IntrinsicsCamera(fx=1.0, fy=1.0, cx=0.0, cy=0.0, znear=ZNEAR, zfar=ZFAR)
    cam_node = gl.add(cam, pose=np.eye(4))
    scene._gl_scene = (gl, cam_node)
    return scene._gl_scene


def _look_along(position, direction) -> np.ndarray:
    """Pose whose -z axis points along ``direction`` (pyrender lights shine along -z)."""
    z = -np.asarray(direction, float) / np.linalg.norm(direction)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = position
    return T


def render(scene: Scene, wTc, camera: Camera | None = None, depth: bool = True) -> RenderOutput:
    """Render ``scene`` seen from the OpenCV camera pose ``wTc`` (4, 4) with ``camera``'s intrinsics.

    Distortion coefficients of ``camera`` are not rendered (the image is the ideal pinhole one).
    Raises ``GLUnavailable`` without an off-screen GL context.
    """
    camera = camera or scene.camera
    wTc = np.asarray(wTc, dtype=float)
    if wTc.shape != (4, 4) or not np.all(np.isfinite(wTc)):
        raise ValueError(f"wTc: expected a finite (4, 4) pose, got shape {wTc.shape}")
    gl, cam_node = build_gl_scene(scene)
    cam = cam_node.camera
    cam.fx, cam.fy = camera.fx, camera.fy
    cam.cx, cam.cy = camera.cx + 0.5, camera.cy + 0.5
    gl.set_pose(cam_node, wTc @ cTgl)
    r = get_renderer(camera.width, camera.height)
    flags = pyrender.RenderFlags.FLAT if scene.shading == "flat" else pyrender.RenderFlags.NONE
    if depth:
        rgb, d = r.render(gl, flags=flags)
        d = _recentre_depth(d)
    else:  # no depth readback, linearization or re-centring
        rgb, d = render_color(r, gl, flags), None
    return RenderOutput(np.ascontiguousarray(rgb), d, wTc, camera)


def warm_up(scene: Scene) -> None:
    """Render once (compiles the shaders: ~250 ms on first use)."""
    render(scene, scene.rig.wTc(scene.start))


_ = _gl  # the import sets PYOPENGL_PLATFORM before pyrender loads
