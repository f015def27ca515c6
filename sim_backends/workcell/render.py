"""Synthetic camera images of the work cell, drawn with OpenCV at sub-pixel accuracy.

Everything is a polygon projected through the pinhole model of ../pinhole.py (radial distortion
included: edges are subdivided before distorting) and filled with `cv2.fillPoly(..., LINE_AA,
shift=8)`, i.e. with 1/256-pixel fixed-point vertices, so that blob centroids and edge angles
follow the geometry to well under a pixel. Circles (sphere silhouettes, the round holes, circle
targets) are 3-D circles sampled densely: a sphere's silhouette is the circle of its tangent
points, so its outline is the exact projected conic. Pixel convention: OpenCV's (integer
coordinates at pixel centres), as in `PinholeCamera.project`.

Painter's order: the flat things on the table (table, markers, cable, clutter, targets) first,
then boxes and objects from the farthest to the nearest (distance from the camera to each item's
centre; correct for cameras above the boxes' tops). The table layer and the boxes are cached per
camera pose (a fixed overhead camera re-uses them); a cached box is redrawn only where an object
drawn before it overlaps it. Then lighting gain/offset, blur and Gaussian sensor noise (drawn
from a seeded bank of noise frames at a random offset per frame, which keeps a frame cheap).
"""

from __future__ import annotations

import functools
import itertools
import math
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.layout import PALETTE, Box, Marker, SceneObject, WorkCell

SHIFT = 8
"""Fractional bits of the fixed-point vertices handed to OpenCV."""
_SCALE = float(1 << SHIFT)
_NEAR = 1e-3
_GUARD_PX = 64.0
"""Clip band [px] around the image when the camera distorts (the radial model is valid near the image)."""
_FAR_GUARD_PX = 20000.0
"""Clip band [px] without distortion: only keeps fixed-point vertices in range; OpenCV clips the rest."""
_CIRCLE_SAMPLES = 96
_LIGHT = np.array([-0.3, -0.2, 1.0]) / math.sqrt(0.09 + 0.04 + 1.0)
_SPHERE_LAYERS = ((1.0, 0.6), (0.85, 0.72), (0.68, 0.84), (0.5, 0.93), (0.3, 1.0))
"""(scale of the silhouette, brightness) of the concentric discs that shade a sphere."""


@dataclass(frozen=True)
class RenderParams:
    """Image effects: `shading` (off: flat silhouettes), Gaussian `noise_sigma` [grey levels], odd
    `blur_ksize` (0: none), lighting `gain` and `offset` (out = gain * in + offset), `seed` of the
    noise bank."""

    shading: bool = True
    noise_sigma: float = 0.0
    blur_ksize: int = 0
    gain: float = 1.0
    offset: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.blur_ksize < 0 or (self.blur_ksize > 1 and self.blur_ksize % 2 == 0):
            raise ValueError(f"RenderParams.blur_ksize must be 0, 1 or odd, got {self.blur_ksize}")
        if not self.noise_sigma >= 0.0:
            raise ValueError(f"RenderParams.noise_sigma must be >= 0, got {self.noise_sigma}")

    @classmethod
    def randomised(cls, seed: int, *, max_noise: float = 3.0, gain: tuple[float, float] = (0.85, 1.15),
                   offset: tuple[float, float] = (-15.0, 15.0), blurs: tuple[int, ...] = (0, 3)) -> RenderParams:
        """Seeded random lighting, blur and noise within the given ranges."""
        rng = np.random.default_rng(seed)
        return cls(True, float(rng.uniform(0.0, max_noise)), int(rng.choice(blurs)), float(rng.uniform(*gain)),
                   float(rng.uniform(*offset)), seed)


def overhead_camera_pose(height: float = 1.0, above: tuple[float, float] = (0.25, 0.0)) -> np.ndarray:
    """World pose (4x4) of a camera `height` [m] above the table point `above`, looking straight down;
    image right = world +y, image down = world +x (as the gripper camera at tool yaw 0)."""
    pose = np.eye(4)
    pose[:3, :3] = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    pose[:3, 3] = (above[0], above[1], height)
    return pose


# --- projection -----------------------------------------------------------------------------------

def _clip_near(pc: np.ndarray) -> np.ndarray:
    inside = pc[:, 2] >= _NEAR
    if inside.all():
        return pc
    out = []
    n = len(pc)
    for i in range(n):
        a, b = pc[i], pc[(i + 1) % n]
        if a[2] >= _NEAR:
            out.append(a)
        if (a[2] >= _NEAR) != (b[2] >= _NEAR):
            t = (_NEAR - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 3)


def _clip_rect(xy: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    for axis in (0, 1):
        for bound, sign in ((lo[axis], 1.0), (hi[axis], -1.0)):
            if len(xy) == 0:
                return xy
            d = sign * (xy[:, axis] - bound)
            if (d >= 0).all():
                continue
            out = []
            n = len(xy)
            for i in range(n):
                j = (i + 1) % n
                if d[i] >= 0:
                    out.append(xy[i])
                if (d[i] >= 0) != (d[j] >= 0):
                    out.append(xy[i] + d[i] / (d[i] - d[j]) * (xy[j] - xy[i]))
            xy = np.array(out).reshape(-1, 2)
    return xy


def _subdivide(xy: np.ndarray, step: float) -> np.ndarray:
    nxt = np.roll(xy, -1, axis=0)
    counts = np.maximum(1, np.ceil(np.linalg.norm(nxt - xy, axis=1) / step).astype(int))
    if counts.max() == 1:
        return xy
    parts = [a + np.linspace(0.0, 1.0, k, endpoint=False)[:, None] * (b - a) for a, b, k in zip(xy, nxt, counts,
                                                                                                 strict=True)]
    return np.concatenate(parts)


def project_polygon(pose: np.ndarray, camera: PinholeCamera, points: np.ndarray, step_px: float = 6.0) -> np.ndarray:
    """Pixel outline (N, 2) of a planar world polygon (M, 3), clipped to the near plane and a guard band
    around the image; straight edges are subdivided every `step_px` when the camera distorts."""
    pc = (np.asarray(points, dtype=float) - pose[:3, 3]) @ pose[:3, :3]
    pc = _clip_near(pc)
    if len(pc) < 3:
        return np.empty((0, 2))
    xy = pc[:, :2] / pc[:, 2:3]
    f = np.array([camera.fx, camera.fy])
    c = np.array([camera.cx, camera.cy])
    guard = _GUARD_PX if camera.distorted else _FAR_GUARD_PX
    lo = (-guard - c) / f
    hi = (np.array([camera.width, camera.height]) + guard - c) / f
    if (xy < lo).any() or (xy > hi).any():
        xy = _clip_rect(xy, lo, hi)
        if len(xy) < 3:
            return np.empty((0, 2))
    if camera.distorted:
        xy = _subdivide(xy, step_px / camera.fx)
    return camera.normalised_to_pixels(xy)


def _circle(centre: np.ndarray, e1: np.ndarray, e2: np.ndarray, radius: float, samples: int) -> np.ndarray:
    t = np.linspace(0.0, 2 * math.pi, samples, endpoint=False)
    return centre + radius * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2)


def _sphere_silhouette(pose: np.ndarray, obj: SceneObject, samples: int) -> np.ndarray:
    """The circle (samples, 3) of the sphere's points tangent to rays from the camera centre."""
    r = obj.size / 2
    centre = np.array(obj.position, dtype=float) + np.array([0.0, 0.0, r])
    to_cam = pose[:3, 3] - centre
    d = float(np.linalg.norm(to_cam))
    w = to_cam / d
    e1 = np.array([0.0, w[2], -w[1]]) if abs(w[0]) < 0.9 else np.array([-w[2], 0.0, w[0]])  # w x (x or y axis)
    e1 /= math.sqrt(float(e1 @ e1))
    e2 = np.array([w[1] * e1[2] - w[2] * e1[1], w[2] * e1[0] - w[0] * e1[2], w[0] * e1[1] - w[1] * e1[0]])
    rr = min(r, 0.999 * d)
    return _circle(centre + (rr * rr / d) * w, e1, e2, rr * math.sqrt(1.0 - (rr / d) ** 2), samples)


def polygon_centroid(pts: np.ndarray) -> np.ndarray:
    """Area centroid (2,) of a simple polygon (N, 2)."""
    x, y = pts[:, 0], pts[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    if abs(area) < 1e-12:
        return pts.mean(axis=0)
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * area)


# --- what to draw ------------------------------------------------------------------------------------

@dataclass
class _Op:
    pts: np.ndarray
    colour: tuple[int, int, int]
    label: str


def _bgr(name: str, factor: float = 1.0) -> tuple[int, int, int]:
    b, g, r = PALETTE[name]
    return (round(b * factor), round(g * factor), round(r * factor))


def _side_factor(normal: np.ndarray, shading: bool) -> float:
    return 0.35 + 0.4 * max(0.0, float(normal @ _LIGHT)) if shading else 1.0


def _visible(pose: np.ndarray, normal: np.ndarray, point: np.ndarray) -> bool:
    return float(normal @ (pose[:3, 3] - point)) > 0.0


def _poly_op(pose: np.ndarray, camera: PinholeCamera, world: np.ndarray, colour: tuple[int, int, int],
             label: str) -> list[_Op]:
    pts = project_polygon(pose, camera, world)
    return [_Op(pts, colour, label)] if len(pts) >= 3 else []


@functools.lru_cache(maxsize=256)
def _box_faces(box: Box) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(part, world corners, world normal) of the wedge's then the block's faces."""
    w, h, run = box.width / 2, box.height, box.wedge_run
    zh, zl = box.wedge_heights
    xo = w + run
    a = box.incline
    local = [
        ("slope", [[w, -w, zh], [xo, -w, zl], [xo, w, zl], [w, w, zh]], [math.sin(a), 0.0, math.cos(a)]),
        ("side", [[xo, -w, 0], [xo, w, 0], [xo, w, zl], [xo, -w, zl]], [1.0, 0.0, 0.0]),
        ("side", [[w, -w, 0], [xo, -w, 0], [xo, -w, zl], [w, -w, zh]], [0.0, -1.0, 0.0]),
        ("side", [[w, w, 0], [xo, w, 0], [xo, w, zl], [w, w, zh]], [0.0, 1.0, 0.0]),
        ("top", [[-w, -w, h], [w, -w, h], [w, w, h], [-w, w, h]], [0.0, 0.0, 1.0]),
        ("side", [[w, -w, 0], [w, w, 0], [w, w, h], [w, -w, h]], [1.0, 0.0, 0.0]),
        ("side", [[-w, -w, 0], [-w, w, 0], [-w, w, h], [-w, -w, h]], [-1.0, 0.0, 0.0]),
        ("side", [[-w, w, 0], [w, w, 0], [w, w, h], [-w, w, h]], [0.0, 1.0, 0.0]),
        ("side", [[-w, -w, 0], [w, -w, 0], [w, -w, h], [-w, -w, h]], [0.0, -1.0, 0.0]),
    ]
    origin = np.array([*box.position, 0.0])
    return [(part, box.to_world(np.array(c, dtype=float)), box.to_world(np.array([n]))[0] - origin)
            for part, c, n in local]


@functools.lru_cache(maxsize=256)
def _square_hole(box: Box) -> np.ndarray:
    s = box.square_hole_side / 2
    return box.to_world(np.array([[-s, -s, box.height], [s, -s, box.height], [s, s, box.height],
                                  [-s, s, box.height]]))


@functools.lru_cache(maxsize=256)
def _round_hole(box: Box, samples: int) -> np.ndarray:
    down, across = box.round_hole_axes()
    return _circle(box.round_hole_centre(), down, across, box.round_hole_radius, samples)


def _box_ops(pose: np.ndarray, camera: PinholeCamera, box: Box, shading: bool) -> list[_Op]:
    ops: list[_Op] = []
    for part, corners, normal in _box_faces(box):
        if not _visible(pose, normal, corners[0]):
            continue
        factor = {"top": 1.0, "slope": 0.85 if shading else 1.0}.get(part, _side_factor(normal, shading))
        ops += _poly_op(pose, camera, corners, _bgr(box.colour, factor), box.name)
        if part == "slope":
            ops += _poly_op(pose, camera, _round_hole(box, _CIRCLE_SAMPLES), _bgr("hole"), f"{box.name}_round")
        elif part == "top":
            ops += _poly_op(pose, camera, _square_hole(box), _bgr("hole"), f"{box.name}_square")
    return ops


def _cube_top(obj: SceneObject) -> np.ndarray:
    h = obj.size / 2
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    local = np.array([[-h, -h], [h, -h], [h, h], [-h, h]]) @ np.array([[c, s], [-s, c]])
    x, y, z = obj.position
    return np.column_stack([local + np.array([x, y]), np.full(4, z + obj.size)])


def _object_ops(pose: np.ndarray, camera: PinholeCamera, obj: SceneObject, shading: bool) -> list[_Op]:
    if obj.kind == "sphere":
        outline = project_polygon(pose, camera, _sphere_silhouette(pose, obj, _CIRCLE_SAMPLES))
        if len(outline) < 3:
            return []
        if not shading:
            return [_Op(outline, _bgr(obj.colour), obj.name)]
        centre = polygon_centroid(outline)
        radius = float(np.linalg.norm(outline - centre, axis=1).max())
        toward_light = np.array([-1.0, -1.0]) / math.sqrt(2.0)
        return [_Op(centre + 0.3 * radius * (1 - s) * toward_light + s * (outline - centre), _bgr(obj.colour, f),
                    obj.name) for s, f in _SPHERE_LAYERS]
    top = _cube_top(obj)
    bottom = top - np.array([0.0, 0.0, obj.size])
    ops: list[_Op] = []
    for i in range(4):
        j = (i + 1) % 4
        edge = top[j] - top[i]
        normal = np.array([edge[1], -edge[0], 0.0]) / np.linalg.norm(edge[:2])
        if _visible(pose, normal, top[i]):
            face = np.array([bottom[i], bottom[j], top[j], top[i]])
            ops += _poly_op(pose, camera, face, _bgr(obj.colour, _side_factor(normal, shading)), obj.name)
    return ops + _poly_op(pose, camera, top, _bgr(obj.colour), obj.name)


def _marker_image(marker_id: int, cell_px: int, pad_cells: float) -> np.ndarray:
    key = (marker_id, cell_px, pad_cells)
    image = _MARKER_IMAGES.get(key)
    if image is None:
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
        core = cv2.aruco.generateImageMarker(dictionary, marker_id, 6 * cell_px)
        pad = round(pad_cells * cell_px)
        image = cv2.cvtColor(cv2.copyMakeBorder(core, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255),
                             cv2.COLOR_GRAY2BGR)
        image[image == 255] = PALETTE["white"][0]
        _MARKER_IMAGES[key] = image
    return image


_MARKER_IMAGES: dict[tuple[int, int, float], np.ndarray] = {}


def _draw_marker(image: np.ndarray, pose: np.ndarray, camera: PinholeCamera, marker: Marker) -> None:
    corners = np.column_stack([marker.corners(), np.zeros(4)])
    pc = (corners - pose[:3, 3]) @ pose[:3, :3]
    if (pc[:, 2] < _NEAR).any():
        return
    px = camera.project_points(pose, corners)
    x0, y0 = np.floor(px.min(axis=0) - 2).astype(int)
    x1, y1 = np.ceil(px.max(axis=0) + 2).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, camera.width), min(y1, camera.height)
    if x1 <= x0 or y1 <= y0:
        return
    side_px = float(np.linalg.norm(px[1] - px[0]))
    cell_px = max(2, round(side_px / 6))
    pad_cells = round(6 * marker.margin / marker.side * 0.8, 2)
    src = _marker_image(marker.id, cell_px, pad_cells)
    pad = round(pad_cells * cell_px)
    s = 6 * cell_px
    src_corners = np.array([[pad, pad], [pad + s, pad], [pad + s, pad + s], [pad, pad + s]], np.float32) - 0.5
    homography = cv2.getPerspectiveTransform(src_corners, (px - (x0, y0)).astype(np.float32))
    roi = image[y0:y1, x0:x1].copy()
    cv2.warpPerspective(src, homography, (x1 - x0, y1 - y0), dst=roi, flags=cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_TRANSPARENT)
    image[y0:y1, x0:x1] = roi


def _flat_ops(cell: WorkCell, pose: np.ndarray, camera: PinholeCamera) -> tuple[list[_Op], list[_Op], list[_Op]]:
    """Ops of the table, the markers' quiet zones and everything else flat on the table."""
    table = _poly_op(pose, camera, cell.table.corners(), _bgr(cell.table.colour), "table")
    markers: list[_Op] = []
    for m in cell.markers:
        quad = np.column_stack([m.corners(m.margin), np.zeros(4)])
        markers += _poly_op(pose, camera, quad, _bgr("white"), f"marker{m.id}")
    ops: list[_Op] = []
    for k, cable in enumerate(cell.cables):
        pts = np.array(cable.points, dtype=float)
        h = cable.width / 2
        for a, b in itertools.pairwise(pts):
            d = (b - a) / max(np.linalg.norm(b - a), 1e-12)
            n = np.array([-d[1], d[0]]) * h
            quad = np.column_stack([[a + n, b + n, b - n, a - n], np.zeros(4)])
            ops += _poly_op(pose, camera, quad, _bgr(cable.colour), f"cable{k}")
        for p in pts[1:-1]:
            disc = _circle(np.array([*p, 0.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), h, 16)
            ops += _poly_op(pose, camera, disc, _bgr(cable.colour), f"cable{k}")
    for blob in cell.clutter:
        ops += _poly_op(pose, camera, np.column_stack([blob.points, np.zeros(len(blob.points))]),
                        _bgr(blob.colour), blob.name)
    for t in cell.targets:
        outline = t.outline(_CIRCLE_SAMPLES)
        ops += _poly_op(pose, camera, np.column_stack([outline, np.zeros(len(outline))]), _bgr(t.colour), t.name)
    return table, markers, ops


def _fill(image: np.ndarray, ops: Iterable[_Op], line_type: int = cv2.LINE_AA,
          colours: dict[str, int] | None = None) -> None:
    for op in ops:
        colour: tuple[int, ...] = op.colour if colours is None else (colours[op.label],)
        pts = np.round(op.pts * _SCALE).astype(np.int32)
        cv2.fillPoly(image, [pts], colour, line_type, SHIFT)


def _bbox(ops: list[_Op]) -> tuple[float, float, float, float] | None:
    if not ops:
        return None
    allpts = np.concatenate([op.pts for op in ops])
    (x0, y0), (x1, y1) = allpts.min(axis=0), allpts.max(axis=0)
    return (float(x0) - 1, float(y0) - 1, float(x1) + 1, float(y1) + 1)


def _overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> bool:
    return a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]


@functools.lru_cache(maxsize=256)
def _box_centre(box: Box) -> np.ndarray:
    return np.array([*box.footprint().mean(axis=0), box.height / 2])


def _depth_order(cell: WorkCell, pose: np.ndarray) -> list[Box | SceneObject]:
    def distance(item: Box | SceneObject) -> float:
        if isinstance(item, Box):
            centre = _box_centre(item)
        else:
            centre = np.array(item.position) + np.array([0.0, 0.0, item.size / 2])
        return float(np.linalg.norm(centre - pose[:3, 3]))

    items: list[Box | SceneObject] = [*cell.boxes, *cell.objects]
    return sorted(items, key=distance, reverse=True)


@dataclass
class _StaticLayer:
    image: np.ndarray
    box_ops: dict[str, list[_Op]]
    box_bbox: dict[str, tuple[float, float, float, float] | None]


_STATIC: OrderedDict[tuple[object, ...], _StaticLayer] = OrderedDict()
_STATIC_SIZE = 8


def _static_layer(cell: WorkCell, pose: np.ndarray, camera: PinholeCamera, shading: bool) -> _StaticLayer:
    key = (cell.static_key(), pose.tobytes(), camera, shading)
    layer = _STATIC.get(key)
    if layer is not None:
        _STATIC.move_to_end(key)
        return layer
    image = np.empty((camera.height, camera.width, 3), np.uint8)
    cv2.rectangle(image, (0, 0), (camera.width, camera.height), PALETTE[cell.table.floor_colour], -1)
    table, markers, flat = _flat_ops(cell, pose, camera)
    _fill(image, table)
    _fill(image, markers)
    for m in cell.markers:
        _draw_marker(image, pose, camera, m)
    _fill(image, flat)
    box_ops = {b.name: _box_ops(pose, camera, b, shading) for b in cell.boxes}
    for item in _depth_order(cell, pose):
        if isinstance(item, Box):
            _fill(image, box_ops[item.name])
    layer = _StaticLayer(image, box_ops, {name: _bbox(ops) for name, ops in box_ops.items()})
    _STATIC[key] = layer
    if len(_STATIC) > _STATIC_SIZE:
        _STATIC.popitem(last=False)
    return layer


# --- post-processing -----------------------------------------------------------------------------------

_NOISE_MARGIN = 32
_NOISE: dict[tuple[int, float, int, int], tuple[np.ndarray, np.ndarray]] = {}


def _noise_bank(seed: int, sigma: float, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    key = (seed, sigma, height, width)
    bank = _NOISE.get(key)
    if bank is None:
        rng = np.random.default_rng(seed)
        noise = np.rint(rng.normal(0.0, sigma, (height + _NOISE_MARGIN, width + _NOISE_MARGIN, 3)))
        noise = np.clip(noise, -255, 255)
        bank = (np.clip(noise, 0, 255).astype(np.uint8), np.clip(-noise, 0, 255).astype(np.uint8))
        if len(_NOISE) > 4:
            _NOISE.clear()
        _NOISE[key] = bank
    return bank


def _post(image: np.ndarray, params: RenderParams, rng: np.random.Generator | None) -> np.ndarray:
    if params.gain != 1.0 or params.offset != 0.0:
        image = cv2.addWeighted(image, params.gain, image, 0.0, params.offset)
    if params.blur_ksize > 1:
        image = cv2.GaussianBlur(image, (params.blur_ksize, params.blur_ksize), 0)
    if params.noise_sigma > 0.0:
        h, w = image.shape[:2]
        plus, minus = _noise_bank(params.seed, params.noise_sigma, h, w)
        dy, dx, flip = (0, 0, 0) if rng is None else (int(v) for v in rng.integers(0, _NOISE_MARGIN, 3))
        if flip % 2:
            plus, minus = minus, plus
        image = cv2.subtract(cv2.add(image, plus[dy:dy + h, dx:dx + w]), minus[dy:dy + h, dx:dx + w])
    return image


# --- public ----------------------------------------------------------------------------------------------

def render(workcell: WorkCell, world_from_camera: np.ndarray, camera: PinholeCamera | None = None, *,
           params: RenderParams | None = None, rng: np.random.Generator | None = None) -> np.ndarray:
    """The BGR image (H, W, 3) uint8 the camera at `world_from_camera` (4x4) sees of the cell.

    `rng` draws the per-frame noise (None: the same noise every frame); the same cell, pose,
    params and rng state give the same image.
    """
    camera = camera or PinholeCamera()
    params = params or RenderParams()
    pose = np.asarray(world_from_camera, dtype=float)
    layer = _static_layer(workcell, pose, camera, params.shading)
    image = layer.image.copy()
    drawn: list[tuple[float, float, float, float]] = []
    for item in _depth_order(workcell, pose):
        if isinstance(item, Box):
            bbox = layer.box_bbox[item.name]
            if bbox is not None and any(_overlap(bbox, d) for d in drawn):
                _fill(image, layer.box_ops[item.name])
        else:
            ops = _object_ops(pose, camera, item, params.shading)
            _fill(image, ops)
            bbox = _bbox(ops)
            if bbox is not None:
                drawn.append(bbox)
    return _post(image, params, rng)


def render_labels(workcell: WorkCell, world_from_camera: np.ndarray,
                  camera: PinholeCamera | None = None) -> tuple[np.ndarray, list[str]]:
    """Per-pixel labels (H, W) int32 and their names: label i > 0 is names[i]; 0 is the floor.

    Names: "table", "marker<id>", "cable<k>", clutter, target, box, "<box>_round", "<box>_square"
    and object names. Drawn without anti-aliasing (a pixel belongs to what covers its centre).
    """
    camera = camera or PinholeCamera()
    pose = np.asarray(world_from_camera, dtype=float)
    table, markers, flat = _flat_ops(workcell, pose, camera)
    ops = table + markers + flat
    for item in _depth_order(workcell, pose):
        ops += (_box_ops(pose, camera, item, False) if isinstance(item, Box)
                else _object_ops(pose, camera, item, False))
    names = ["floor", *dict.fromkeys(op.label for op in ops)]
    ids = {name: i for i, name in enumerate(names)}
    labels = np.zeros((camera.height, camera.width), np.int32)
    _fill(labels, ops, cv2.LINE_8, ids)
    return labels, names


def project_centroids(workcell: WorkCell, world_from_camera: np.ndarray,
                      camera: PinholeCamera | None = None) -> dict[str, tuple[float, float]]:
    """Ground truth: pixel centroid (u, v) of what the camera sees on top of each object (a cube's top
    face, a sphere's silhouette disc), of each hole (`<box>_round`, `<box>_square`, the projected hole
    area) and of each target, ignoring occlusion; only items in front of the camera."""
    camera = camera or PinholeCamera()
    pose = np.asarray(world_from_camera, dtype=float)
    n = 2048
    shapes: dict[str, np.ndarray] = {}
    for o in workcell.objects:
        shapes[o.name] = _sphere_silhouette(pose, o, n) if o.kind == "sphere" else _cube_top(o)
    for b in workcell.boxes:
        shapes[f"{b.name}_round"] = _round_hole(b, n)
        shapes[f"{b.name}_square"] = _square_hole(b)
    for t in workcell.targets:
        outline = t.outline(n)
        shapes[t.name] = np.column_stack([outline, np.zeros(len(outline))])
    out: dict[str, tuple[float, float]] = {}
    for name, world in shapes.items():
        pts = project_polygon(pose, camera, world, step_px=0.5)
        if len(pts) >= 3:
            u, v = polygon_centroid(pts)
            out[name] = (float(u), float(v))
    return out
