r"""Targets and their ground-truth geometry in the world frame.

A planar target has a frame ``t``: x to the right and y up as seen by a viewer facing it, z out
of its front face (towards the viewer). Its features lie exactly in the plane z_t = 0; backing
plates sit 1 mm behind (z_t = -1 mm), so that the ground truth is the rendered geometry.

Every target offers

- ``points``: ``[(id, P_w (3,))]`` (dot centres, tag corners TL, TR, BR, BL, checker corners);
- ``lines``: ``[(id, P0_w, P1_w, plane_w (4,))]`` with ``plane_w`` = (A, B, C, D) of a plane
  through the line, A X + B Y + C Z + D = 0 in the world frame;
- ``regions``: ``[(id, polygon_w (N, 3))]`` (the rendered polygon itself);
- ``parts``: what the renderer draws, ``Part(vertices_t (N, 3), faces (M, 3), color, uv, texture)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vservo.vision import (
    Camera,
    InputError,
    inv_T,
    line_from_points,
    make_T,
    read_image,
    tag_corner_ids,
    tag_object_points,
    wrap_angle,
)

from ._spec import Fields, SceneError, read_toml

__all__ = [
    "Part",
    "Target",
    "TargetSet",
    "TARGET_TYPES",
    "load_targets",
    "line_rho_theta",
    "plane_pose",
    "polygon_area_centroid",
    "project_targets",
    "target_from_fields",
    "targets_from_fields",
]

PLATE_OFFSET = -1e-3  # backing plates 1 mm behind the feature plane

# names as in vision.TAG_FAMILIES: (dictionary, cells across the marker incl. its black border)
TAG_FAMILIES = {
    "apriltag_36h11": (cv2.aruco.DICT_APRILTAG_36h11, 8),
    "apriltag_25h9": (cv2.aruco.DICT_APRILTAG_25h9, 7),
    "apriltag_16h5": (cv2.aruco.DICT_APRILTAG_16h5, 6),
    "aruco_4x4_50": (cv2.aruco.DICT_4X4_50, 6),
    "aruco_5x5_100": (cv2.aruco.DICT_5X5_100, 7),
    "aruco_6x6_250": (cv2.aruco.DICT_6X6_250, 8),
}


@dataclass(eq=False)
class Part:
    """A flat-coloured or textured triangle mesh in the target frame."""

    vertices: np.ndarray  # (N, 3) [m], target frame
    faces: np.ndarray  # (M, 3) int
    color: np.ndarray = field(default_factory=lambda: np.ones(3))  # RGB in [0, 1]
    uv: np.ndarray | None = None  # (N, 2) texture coordinates, (0, 0) = image top-left
    texture: np.ndarray | None = None  # (H, W, 3) uint8 RGB


def quad(
    w: float, h: float, z: float = 0.0, cx: float = 0.0, cy: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rectangle w x h centred at (cx, cy) in the plane z: vertices TL, TR, BR, BL, faces, uv."""
    v = np.array(
        [
            [cx - w / 2, cy + h / 2, z],
            [cx + w / 2, cy + h / 2, z],
            [cx + w / 2, cy - h / 2, z],
            [cx - w / 2, cy - h / 2, z],
        ]
    )
    faces = np.array([[0, 3, 2], [0, 2, 1]])  # counter-clockwise seen from +z
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    return v, faces, uv


def disk_polygon(radius: float, n: int = 96, cx: float = 0.0, cy: float = 0.0) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.column_stack([cx + radius * np.cos(a), cy + radius * np.sin(a)])


def polygon_part(poly2: np.ndarray, color, z: float = 0.0) -> Part:
    """A convex or star-shaped (around its mean) polygon as a triangle fan."""
    n = len(poly2)
    centre = poly2.mean(axis=0)
    v = np.vstack([np.append(centre, z), np.column_stack([poly2, np.full(n, z)])])
    faces = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)])
    # orient counter-clockwise seen from +z
    if _signed_area(poly2) < 0:
        faces = faces[:, [0, 2, 1]]
    return Part(v, faces, np.asarray(color, float))


def _signed_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def plane_pose(f: Fields) -> np.ndarray:
    """``wTt`` of a planar target from ``position`` and ``facing_deg`` (wall) or ``floor = true``.

    - ``facing_deg = psi``: vertical target whose front faces the world direction
      (cos psi, sin psi, 0); its y axis is world up.
    - ``floor = true`` (+ optional ``yaw_deg``): lying on the ground facing up; its y axis points
      along world yaw ``yaw_deg`` (default 90, i.e. world +y).
    - ``rpy_deg = [r, p, y]``: any orientation (extrinsic xyz Euler angles of the target frame).
    """
    from scipy.spatial.transform import Rotation

    p = f.vec("position", 3)
    if f.has("rpy_deg"):
        R = Rotation.from_euler("xyz", f.vec("rpy_deg", 3), degrees=True).as_matrix()
    elif f.bool("floor", False):
        yaw = math.radians(f.num("yaw_deg", 90.0))
        y_t = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        z_t = np.array([0.0, 0.0, 1.0])
        R = np.column_stack([np.cross(y_t, z_t), y_t, z_t])
    else:
        psi = math.radians(f.num("facing_deg"))
        z_t = np.array([math.cos(psi), math.sin(psi), 0.0])
        y_t = np.array([0.0, 0.0, 1.0])
        R = np.column_stack([np.cross(y_t, z_t), y_t, z_t])
    return make_T(R, p)


class Target:
    """Base class: a named planar target with a pose ``wTt`` and parts drawn in its frame."""

    kind = "target"

    def __init__(self, name: str, wTt: np.ndarray):
        self.name = name
        self.wTt = np.asarray(wTt, float)
        self.parts: list[Part] = []
        self._points: list[tuple[str, np.ndarray]] = []  # target frame
        self._lines: list[tuple[str, np.ndarray, np.ndarray]] = []  # target frame, in plane z=0
        self._regions: list[tuple[str, np.ndarray]] = []  # target frame polygons (N, 3)
        self.source_table: dict = {}  # the [[targets]] table it was read from (empty: built in code)

    def _to_w(self, P_t) -> np.ndarray:
        P = np.atleast_2d(np.asarray(P_t, float))
        return P @ self.wTt[:3, :3].T + self.wTt[:3, 3]

    @property
    def plane_w(self) -> np.ndarray:
        """(A, B, C, D) of the target plane z_t = 0 in the world frame (unit normal = z_t)."""
        n = self.wTt[:3, 2]
        return np.append(n, -float(n @ self.wTt[:3, 3]))

    @property
    def points(self):
        return [(i, self._to_w(P)[0]) for i, P in self._points]

    @property
    def points_t(self):
        """Feature points in the target frame: ``[(id, P_t (3,))]``."""
        return list(self._points)

    @property
    def lines(self):
        return [(i, self._to_w(a)[0], self._to_w(b)[0], self.plane_w) for i, a, b in self._lines]

    @property
    def regions(self):
        return [(i, self._to_w(poly)) for i, poly in self._regions]

    def describe(self) -> dict:
        return {"name": self.name, "kind": self.kind, "wTt": self.wTt.tolist()}


class Dots(Target):
    """Dark disks on a white plate; ``points`` are the disk centres ("dot0", ...)."""

    kind = "dots"

    def __init__(self, name, wTt, centres, radius, color, plate, plate_color, id_prefix="dot", segments=96):
        super().__init__(name, wTt)
        self.radius = radius
        self.centres = np.asarray(centres, float)
        if plate is not None:
            v, f, _ = quad(plate[0], plate[1], PLATE_OFFSET)
            self.parts.append(Part(v, f, plate_color))
        for k, c in enumerate(self.centres):
            poly = disk_polygon(radius, segments, c[0], c[1])
            self.parts.append(polygon_part(poly, color))
            self._points.append((f"{id_prefix}{k}", np.array([c[0], c[1], 0.0])))
            self._regions.append((f"{id_prefix}{k}", np.column_stack([poly, np.zeros(len(poly))])))


class Tag(Target):
    """An AprilTag / ArUco marker with a white quiet zone; corners "tag<ID>:0..3" (TL, TR, BR, BL)."""

    kind = "tag"

    def __init__(self, name, wTt, family, marker_id, size, quiet_cells=1.5, px_per_cell=24):
        super().__init__(name, wTt)
        if family not in TAG_FAMILIES:
            raise ValueError(f"tag family: expected one of {sorted(TAG_FAMILIES)}, got {family!r}")
        dict_id, cells = TAG_FAMILIES[family]
        dictionary = cv2.aruco.getPredefinedDictionary(dict_id)
        self.family, self.marker_id, self.size = family, int(marker_id), float(size)
        side = cells * px_per_cell
        marker = cv2.aruco.generateImageMarker(dictionary, self.marker_id, side, borderBits=1)
        q = int(round(quiet_cells * px_per_cell))
        img = cv2.copyMakeBorder(marker, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
        total = size * img.shape[0] / side
        v, f, uv = quad(total, total, 0.0)
        self.parts.append(Part(v, f, np.ones(3), uv, cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)))
        corners = tag_object_points(size)  # the one tag-corner model (vision), TL, TR, BR, BL
        for cid, P in zip(tag_corner_ids([self.marker_id]), corners):
            self._points.append((cid, P))
        self._regions.append((f"tag{self.marker_id}", corners))

    @property
    def object_points(self) -> np.ndarray:
        """Corner coordinates in the target frame (4, 3), TL, TR, BR, BL (IPPE_SQUARE order)."""
        return np.array([P for _, P in self._points])


class Frame(Target):
    """A dark rectangular frame (door frame): its 4 outer and 4 inner edges are lines."""

    kind = "frame"

    def __init__(self, name, wTt, width, height, bar, color):
        super().__init__(name, wTt)
        W, H, b = width / 2, height / 2, bar
        for cx, cy, w, h in [
            (0, H - b / 2, 2 * W, b),
            (0, -H + b / 2, 2 * W, b),
            (-W + b / 2, 0, b, 2 * H - 2 * b),
            (W - b / 2, 0, b, 2 * H - 2 * b),
        ]:
            v, f, _ = quad(w, h, 0.0, cx, cy)
            self.parts.append(Part(v, f, color))
        for tag, (w, h) in (("outer", (W, H)), ("inner", (W - b, H - b))):
            c = {"tl": (-w, h), "tr": (w, h), "br": (w, -h), "bl": (-w, -h)}
            for side, (a, bb) in {
                "top": ("tl", "tr"),
                "right": ("tr", "br"),
                "bottom": ("br", "bl"),
                "left": ("bl", "tl"),
            }.items():
                self._lines.append((f"{name}:{tag}_{side}", np.array([*c[a], 0.0]), np.array([*c[bb], 0.0])))


class Tape(Target):
    """Straight tape strips lying in the target plane; each strip's two long edges are lines."""

    kind = "tape"

    def __init__(self, name, wTt, segments, width, color):
        super().__init__(name, wTt)
        for k, (p0, p1) in enumerate(segments):
            p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
            d = (p1 - p0) / np.linalg.norm(p1 - p0)
            n = np.array([-d[1], d[0]]) * width / 2
            poly = np.array([p0 + n, p1 + n, p1 - n, p0 - n])
            self.parts.append(polygon_part(poly, color))
            self._lines.append((f"{name}:{k}:left", np.append(p0 + n, 0.0), np.append(p1 + n, 0.0)))
            self._lines.append((f"{name}:{k}:right", np.append(p0 - n, 0.0), np.append(p1 - n, 0.0)))


class Region(Target):
    """A flat-coloured disk or polygon (an area target); ``regions`` is the rendered polygon."""

    kind = "region"

    def __init__(self, name, wTt, polygon2, color, plate=None, plate_color=(1, 1, 1)):
        super().__init__(name, wTt)
        poly = np.asarray(polygon2, float)
        if plate is not None:
            v, f, _ = quad(plate[0], plate[1], PLATE_OFFSET)
            self.parts.append(Part(v, f, np.asarray(plate_color, float)))
        self.parts.append(polygon_part(poly, color))
        self._regions.append((name, np.column_stack([poly, np.zeros(len(poly))])))
        self._points.append((f"{name}:centre", np.array([*poly.mean(axis=0), 0.0])))


class Poster(Target):
    """A textured photograph; its 4 corners are points "<name>:0..3" (TL, TR, BR, BL)."""

    kind = "poster"

    def __init__(self, name, wTt, image_rgb, width):
        super().__init__(name, wTt)
        self.image = image_rgb
        self.image_path: Path | None = None  # the file it was read from (target files)
        h_px, w_px = image_rgb.shape[:2]
        self.width, self.height = float(width), float(width) * h_px / w_px
        v, f, uv = quad(self.width, self.height, 0.0)
        self.parts.append(Part(v, f, np.ones(3), uv, image_rgb))
        for k in range(4):
            self._points.append((f"{name}:{k}", v[k].copy()))
        self._regions.append((name, v.copy()))

    def image_to_target(self, uv_img) -> np.ndarray:
        """Texture pixel coordinates (N, 2) -> target-frame points (N, 3) on the poster."""
        uv_img = np.atleast_2d(np.asarray(uv_img, float))
        h_px, w_px = self.image.shape[:2]
        x = (uv_img[:, 0] + 0.5) / w_px * self.width - self.width / 2
        y = self.height / 2 - (uv_img[:, 1] + 0.5) / h_px * self.height
        return np.column_stack([x, y, np.zeros(len(x))])


class Checker(Target):
    """A checkerboard; inner corners are points "<name>:r,c" (row from the top, column from the left)."""

    kind = "checker"

    def __init__(self, name, wTt, rows, cols, square, color=(0, 0, 0), plate_color=(1, 1, 1)):
        super().__init__(name, wTt)
        W, H = cols * square, rows * square
        v, f, _ = quad(W + 2 * square, H + 2 * square, PLATE_OFFSET)
        self.parts.append(Part(v, f, np.asarray(plate_color, float)))
        for r in range(rows):
            for c in range(cols):
                if (r + c) % 2 == 0:
                    v, f, _ = quad(square, square, 0.0, -W / 2 + (c + 0.5) * square, H / 2 - (r + 0.5) * square)
                    self.parts.append(Part(v, f, np.asarray(color, float)))
        for r in range(1, rows):
            for c in range(1, cols):
                self._points.append((f"{name}:{r},{c}", np.array([-W / 2 + c * square, H / 2 - r * square, 0.0])))


TARGET_TYPES = ("dots", "tag", "frame", "tape", "disk", "polygon", "poster", "checker")


def _load_image(f: Fields, key: str, base: Path) -> tuple[np.ndarray, Path]:
    rel = f.text(key)
    candidates = [base / rel, Path(__file__).parent / "assets" / rel]
    for p in candidates:
        if p.is_file():
            try:
                return read_image(p), p  # the one image reader (EXIF orientation, 8-bit RGB)
            except InputError as exc:
                f.fail(key, f"cannot read image {str(p)!r} ({exc})")
    f.fail(key, f"image not found: {rel!r} (looked in {base} and the built-in assets)")


def target_from_fields(f: Fields, index: int, base: Path) -> Target:
    """Build a target from its ``[[targets]]`` table."""
    kind = f.text("type", choices=TARGET_TYPES)
    name = f.text("name", f"{kind}{index}")
    wTt = plane_pose(f)
    t: Target
    if kind == "dots":
        if f.has("points"):
            centres = f.array("points", 2)
        else:
            sx, sy = f.vec("spacing", 2)
            centres = np.array([[-sx / 2, sy / 2], [sx / 2, sy / 2], [sx / 2, -sy / 2], [-sx / 2, -sy / 2]])
        plate = f.vec("plate", 2, None)
        t = Dots(
            name,
            wTt,
            centres,
            f.num("radius", positive=True),
            f.color("color", [0, 0, 0]),
            None if plate is None else tuple(plate),
            f.color("plate_color", [1.0, 1.0, 1.0]),
            f.text("id_prefix", "dot"),
        )
    elif kind == "tag":
        fam = f.text("family", "apriltag_36h11", choices=tuple(TAG_FAMILIES))
        t = Tag(name, wTt, fam, f.integer("id", lo=0), f.num("size", positive=True), f.num("quiet_cells", 1.5, lo=1.0))
    elif kind == "frame":
        t = Frame(
            name,
            wTt,
            f.num("width", positive=True),
            f.num("height", positive=True),
            f.num("bar", positive=True),
            f.color("color", [0.1, 0.1, 0.1]),
        )
    elif kind == "tape":
        segs = f.raw("segments")
        try:
            segs = np.asarray(segs, float)
            assert segs.ndim == 3 and segs.shape[1:] == (2, 2)
        except (AssertionError, TypeError, ValueError):
            f.fail("segments", f"expected a list of [[x0, y0], [x1, y1]] pairs, got {segs!r}")
        t = Tape(name, wTt, segs, f.num("width", positive=True), f.color("color", [0.1, 0.1, 0.1]))
    elif kind == "disk":
        plate = f.vec("plate", 2, None)
        t = Region(
            name,
            wTt,
            disk_polygon(f.num("radius", positive=True), f.integer("segments", 96, lo=8)),
            f.color("color", [0.8, 0.1, 0.1]),
            None if plate is None else tuple(plate),
            f.color("plate_color", [1.0, 1.0, 1.0]),
        )
    elif kind == "polygon":
        plate = f.vec("plate", 2, None)
        t = Region(
            name,
            wTt,
            f.array("vertices", 2, min_rows=3),
            f.color("color", [0.1, 0.1, 0.8]),
            None if plate is None else tuple(plate),
            f.color("plate_color", [1.0, 1.0, 1.0]),
        )
    elif kind == "poster":
        img, img_path = _load_image(f, "image", base)
        t = Poster(name, wTt, img, f.num("width", positive=True))
        t.image_path = img_path
    else:  # checker
        t = Checker(name, wTt, f.integer("rows", lo=2), f.integer("cols", lo=2), f.num("square", positive=True))
    for key in ("position", "facing_deg", "floor", "yaw_deg", "rpy_deg"):
        f.read.add(key)
    f.check_unknown()
    t.source_table = dict(f.table)  # as written (a goal folder copies the target file)
    return t


def targets_from_fields(f: Fields, base: Path) -> list[Target]:
    """THE ``[[targets]]`` parser: every table of ``f["targets"]`` (scene files and target files)."""
    targets: list[Target] = []
    names: set[str] = set()
    for i, tf in enumerate(f.tables("targets")):
        t = target_from_fields(tf, i, base)
        if t.name in names:
            tf.fail("name", f"duplicate target name {t.name!r}")
        names.add(t.name)
        targets.append(t)
    return targets


# ---------------------------------------------------------------------- target sets and their truth
class TargetSet:
    """Targets placed in one frame (``wTt`` of each target is its pose in that frame).

    For a scene the frame is the world; for a target file (shared/CLI.md) it is the target's own
    frame (any frame fixed to the target, z out of its face). What a feature kind needs of "the
    scene" to tie reference features to geometry is exactly this: :attr:`targets`,
    :meth:`target` and :meth:`truth`.
    """

    def __init__(self, targets: list[Target], name: str = "", source: str = "", description: str = "", camera=None):
        self.targets = list(targets)
        self.name = name
        self.source = source
        self.description = description
        #: the camera the set is seen with (a kind tying features projects with it); None: unknown
        self.camera: Camera | None = camera

    def seen_with(self, camera: Camera) -> TargetSet:
        """The same targets, seen with ``camera`` (what a kind's ``from_scene`` projects with)."""
        return TargetSet(self.targets, self.name, self.source, self.description, camera)

    def target(self, name: str) -> Target:
        for t in self.targets:
            if t.name == name:
                return t
        raise KeyError(f"{self.name or 'targets'}: no target named {name!r} (has {[t.name for t in self.targets]})")

    def truth(self, wTc, camera: Camera, margin: float = 0.0) -> dict:
        """The targets' features projected at camera pose ``wTc`` (:func:`project_targets`)."""
        return project_targets(self.targets, wTc, camera, margin)

    def kinds(self) -> list[str]:
        return sorted({t.kind for t in self.targets})

    def drawing(self, px_per_m: float, margin: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
        """The targets drawn face-on, to print: ``(RGB uint8 image, tTimg)``.

        Only targets lying in the plane z = 0 of the set's frame can be drawn (a target file:
        its targets placed in the target's frame). Each part is filled at ``px_per_m`` pixels
        per metre (textures - tags, posters - warped with nearest-neighbour sampling, so the tag
        cells stay sharp) on white, with ``margin`` metres of white around. ``tTimg`` (3, 3)
        maps image pixels (u, v, 1) to target-frame (x, y, 1) [m].
        """
        polys = []
        for t in self.targets:
            if not (np.allclose(t.wTt[:3, 2], [0.0, 0.0, 1.0], atol=1e-9) and abs(t.wTt[2, 3]) < 1e-9):
                raise ValueError(f"{self.name}: target {t.name!r} is not in the plane z = 0 facing +z: cannot print it")
            for part in t.parts:
                polys.append((t, part, t._to_w(part.vertices)[:, :2]))
        allp = np.vstack([p for _, _, p in polys])
        lo, hi = allp.min(axis=0) - margin, allp.max(axis=0) + margin
        w, h = (int(math.ceil((hi - lo)[i] * px_per_m)) for i in (0, 1))
        img = np.full((h, w, 3), 255, np.uint8)

        def to_px(xy):
            return np.column_stack([(xy[:, 0] - lo[0]) * px_per_m - 0.5, (hi[1] - xy[:, 1]) * px_per_m - 0.5])

        for _, part, xy in polys:
            uv = to_px(xy)
            if part.texture is not None and part.uv is not None and len(uv) == 4:
                th, tw = part.texture.shape[:2]
                src = (part.uv * [tw, th] - 0.5).astype(np.float32)
                H = cv2.getPerspectiveTransform(src, uv.astype(np.float32))
                warped = cv2.warpPerspective(part.texture, H, (w, h), flags=cv2.INTER_NEAREST, borderValue=(0, 0, 0))
                mask = cv2.warpPerspective(np.full((th, tw), 255, np.uint8), H, (w, h), flags=cv2.INTER_NEAREST)
                img[mask > 0] = warped[mask > 0]
                continue
            color = tuple(int(round(255 * c)) for c in part.color)
            for f in part.faces:
                cv2.fillPoly(img, [np.round(uv[f] * 16).astype(np.int32)], color, lineType=cv2.LINE_AA, shift=4)
        tTimg = np.array(
            [[1 / px_per_m, 0.0, lo[0] + 0.5 / px_per_m], [0.0, -1 / px_per_m, hi[1] - 0.5 / px_per_m], [0, 0, 1]]
        )
        return img, tTimg


def load_targets(path) -> TargetSet:
    """Read a target file: TOML with ``[[targets]]`` tables of the scene format (and optional
    ``name``, ``description``). Raises :class:`SceneError` naming the file and field."""
    p = Path(str(path))
    if not p.is_file():
        raise SceneError(f"target file {str(path)!r}: no such file")
    doc = read_toml(p)
    f = Fields(doc, str(p))
    name = f.text("name", p.stem)
    description = f.text("description", "")
    targets = targets_from_fields(f, p.parent)
    f.check_unknown()
    if not targets:
        raise SceneError(f"{p}: targets: expected at least one [[targets]] table, got none")
    return TargetSet(targets, name=name, source=str(p), description=description)


def project_targets(targets, wTc, camera: Camera, margin: float = 0.0) -> dict:
    """Features of ``targets`` projected at camera pose ``wTc`` (both in the targets' frame ``w``).

    Returns ``{"points": [{"id", "uv_px", "Z", "P_w", "target"}], "lines": [{"id", "rho",
    "theta", "uv_px", "P0_w", "P1_w", "plane_c", "target"}], "regions": [{"id", "area_px",
    "centroid_px", "polygon_px", "target"}]}``: points in front of the camera and inside the
    image; lines whose segment crosses the image (rho, theta in normalized coordinates, theta in
    [-pi, pi) with rho >= 0, ``plane_c`` = (A, B, C, D) of the target plane in the camera frame);
    regions entirely in front and inside the image (area and centroid of the projected polygon).
    """
    wTc = np.asarray(wTc, float)
    cTw = inv_T(wTc)
    out: dict[str, list] = {"points": [], "lines": [], "regions": []}
    for t in targets:
        for pid, P_w in t.points:
            uv, Z = camera.project_world(wTc, P_w[None])
            if Z[0] > 0 and camera.in_view(uv, margin)[0]:
                out["points"].append({"id": pid, "uv_px": uv[0], "Z": float(Z[0]), "P_w": P_w, "target": t.name})
        for lid, P0, P1, plane_w in t.lines:
            seg = _line_truth(camera, wTc, cTw, P0, P1, plane_w)
            if seg is not None:
                seg.update({"id": lid, "P0_w": P0, "P1_w": P1, "target": t.name})
                out["lines"].append(seg)
        for rid, poly_w in t.regions:
            uv, Z = camera.project_world(wTc, poly_w)
            if np.all(Z > 0) and np.all(camera.in_view(uv, margin)):
                area, centroid = polygon_area_centroid(uv)
                out["regions"].append(
                    {"id": rid, "area_px": abs(area), "centroid_px": centroid, "polygon_px": uv, "target": t.name}
                )
    return out


def polygon_area_centroid(uv) -> tuple[float, np.ndarray]:
    """Signed area and centroid of a simple polygon (N, 2) (shoelace formula)."""
    x, y = uv[:, 0], uv[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = 0.5 * cross.sum()
    cx = ((x + xn) * cross).sum() / (6 * a)
    cy = ((y + yn) * cross).sum() / (6 * a)
    return float(a), np.array([cx, cy])


def _line_truth(camera: Camera, wTc, cTw, P0_w, P1_w, plane_w):
    P_c = (np.vstack([P0_w, P1_w]) - wTc[:3, 3]) @ wTc[:3, :3]
    near = 1e-3
    if P_c[0, 2] < near and P_c[1, 2] < near:
        return None
    if P_c[0, 2] < near or P_c[1, 2] < near:  # clip the segment at the near plane
        a, b = (P_c[0], P_c[1]) if P_c[0, 2] >= near else (P_c[1], P_c[0])
        s = (a[2] - near) / (a[2] - b[2])
        P_c = np.vstack([a, a + s * (b - a)])
    uv, _ = camera.project(P_c)
    ok, p0, p1 = cv2.clipLine(
        (0, 0, camera.width, camera.height), tuple(int(round(v)) for v in uv[0]), tuple(int(round(v)) for v in uv[1])
    )
    if not ok or np.hypot(p1[0] - p0[0], p1[1] - p0[1]) < 2:
        return None
    xy = P_c[:, :2] / P_c[:, 2:3]
    rho, theta = line_rho_theta(xy[0], xy[1])
    n = cTw[:3, :3] @ plane_w[:3]
    # plane in camera frame: n_c . X_c + D_c = 0 with X_w = wRc X_c + wtc
    D_c = float(plane_w[:3] @ wTc[:3, 3] + plane_w[3])
    return {"rho": rho, "theta": theta, "uv_px": uv, "plane_c": np.append(n, D_c)}


def line_rho_theta(xy0, xy1) -> tuple[float, float]:
    """(rho, theta) of the line through two normalized points, x cos(theta) + y sin(theta) = rho,
    as the unoriented representative (rho >= 0, theta in [-pi, pi)) of the one oriented line
    :func:`vservo.vision.line_from_points` (ground truth has no edge polarity)."""
    r, t = line_from_points(xy0, xy1)
    rho, theta = float(r[0]), float(t[0])
    if rho < 0:
        rho, theta = -rho, wrap_angle(theta + math.pi)
    return rho, theta
