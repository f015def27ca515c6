"""What the work-cell renderer paints: the items' world geometry, their draw ops, markers, depth order.

An op is a pixel polygon with a colour and a label. The builders here (`flat_ops`, `box_ops`,
`object_ops`) project one polygon at a time with `project_polygon`; they make the label image and
the reference frame (`render.reference_render`) that the batched builders of ./frame_ops.py must
reproduce bit for bit. The item geometry and colours they share live here too, cached per item.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.layout import PALETTE, Box, Marker, SceneObject, WorkCell
from sim_backends.workcell.projection import NEAR, SCALE, SHIFT, project_polygon

CIRCLE_SAMPLES = 96
LIGHT = np.array([-0.3, -0.2, 1.0]) / math.sqrt(0.09 + 0.04 + 1.0)
"""Direction towards the light that shades side faces."""
SPHERE_LAYERS = ((1.0, 0.6), (0.85, 0.72), (0.68, 0.84), (0.5, 0.93), (0.3, 1.0))
"""(scale of the silhouette, brightness) of the concentric discs that shade a sphere."""
TOWARD_LIGHT = np.array([-1.0, -1.0]) / math.sqrt(2.0)
"""Image direction the highlight of a shaded sphere moves towards."""

Colour = tuple[int, int, int]


# --- geometry -----------------------------------------------------------------------------------------

def circle(centre: np.ndarray, e1: np.ndarray, e2: np.ndarray, radius: float, samples: int) -> np.ndarray:
    """`samples` points (samples, 3) of the 3-D circle around `centre` in the plane of e1, e2."""
    cos, sin = unit_circle(samples)
    return centre + radius * (cos * e1 + sin * e2)


@functools.lru_cache(maxsize=8)
def unit_circle(samples: int) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin (samples, 1) of `samples` angles evenly around the circle."""
    t = np.linspace(0.0, 2 * math.pi, samples, endpoint=False)
    return np.cos(t)[:, None], np.sin(t)[:, None]


def sphere_silhouette(pose: np.ndarray, obj: SceneObject, samples: int) -> np.ndarray:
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
    return circle(centre + (rr * rr / d) * w, e1, e2, rr * math.sqrt(1.0 - (rr / d) ** 2), samples)


def polygon_centroid(pts: np.ndarray) -> np.ndarray:
    """Area centroid (2,) of a simple polygon (N, 2)."""
    x, y = pts[:, 0], pts[:, 1]
    xn, yn = np.concatenate((x[1:], x[:1])), np.concatenate((y[1:], y[:1]))  # np.roll(., -1), cheaper
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    if abs(area) < 1e-12:
        return pts.mean(axis=0)
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * area)


@functools.lru_cache(maxsize=256)
def box_faces(box: Box) -> list[tuple[str, np.ndarray, np.ndarray]]:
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
def square_hole(box: Box) -> np.ndarray:
    """World outline (4, 3) of the square hole on the box's top."""
    s = box.square_hole_side / 2
    return box.to_world(np.array([[-s, -s, box.height], [s, -s, box.height], [s, s, box.height],
                                  [-s, s, box.height]]))


@functools.lru_cache(maxsize=256)
def round_hole(box: Box, samples: int) -> np.ndarray:
    """World outline (samples, 3) of the round hole on the box's inclined face."""
    down, across = box.round_hole_axes()
    return circle(box.round_hole_centre(), down, across, box.round_hole_radius, samples)


def cube_top(obj: SceneObject) -> np.ndarray:
    """World corners (4, 3) of a cube's top face."""
    h = obj.size / 2
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    local = np.array([[-h, -h], [h, -h], [h, h], [-h, h]]) @ np.array([[c, s], [-s, c]])
    x, y, z = obj.position
    return np.column_stack([local + np.array([x, y]), np.full(4, z + obj.size)])


@functools.lru_cache(maxsize=512)
def cube_sides(obj: SceneObject) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """A cube's top (4, 3) and its four sides as (world corners (4, 3), outward normal (3,))."""
    top = cube_top(obj)
    bottom = top - np.array([0.0, 0.0, obj.size])
    sides = []
    for i in range(4):
        j = (i + 1) % 4
        edge = top[j] - top[i]
        normal = np.array([edge[1], -edge[0], 0.0]) / np.linalg.norm(edge[:2])
        sides.append((np.array([bottom[i], bottom[j], top[j], top[i]]), normal))
    return top, sides


@functools.lru_cache(maxsize=256)
def box_centre(box: Box) -> np.ndarray:
    """The point (3,) of a box whose distance from the camera orders it among the objects."""
    return np.array([*box.footprint().mean(axis=0), box.height / 2])


@functools.lru_cache(maxsize=512)
def object_centre(obj: SceneObject) -> np.ndarray:
    """The point (3,) of an object whose distance from the camera orders it among the boxes."""
    return np.array(obj.position) + np.array([0.0, 0.0, obj.size / 2])


def distance(centre: np.ndarray, pose: np.ndarray) -> float:
    """Distance [m] of a point from the camera centre (as `np.linalg.norm` computes it: the same bits)."""
    d = centre - pose[:3, 3]
    return math.sqrt(float(d.dot(d)))


def depth_order(cell: WorkCell, pose: np.ndarray) -> list[Box | SceneObject]:
    """Boxes and objects from the farthest to the nearest (ties keep the cell's order)."""
    items: list[Box | SceneObject] = [*cell.boxes, *cell.objects]
    return sorted(items, key=lambda item: distance(box_centre(item) if isinstance(item, Box) else object_centre(item),
                                                   pose), reverse=True)


# --- colours -----------------------------------------------------------------------------------------------

def bgr(name: str, factor: float = 1.0) -> Colour:
    """The palette colour `name` scaled by `factor`."""
    b, g, r = PALETTE[name]
    return (round(b * factor), round(g * factor), round(r * factor))


def side_factor(normal: np.ndarray, shading: bool) -> float:
    """Brightness of a side face lit by the fixed light (1 without shading)."""
    return 0.35 + 0.4 * max(0.0, float(normal @ LIGHT)) if shading else 1.0


def box_face_colour(box: Box, part: str, normal: np.ndarray, shading: bool) -> Colour:
    """Colour of a box face: the top full, the slope a little darker, sides lit by the light."""
    factor = {"top": 1.0, "slope": 0.85 if shading else 1.0}.get(part, side_factor(normal, shading))
    return bgr(box.colour, factor)


def visible(pose: np.ndarray, normal: np.ndarray, point: np.ndarray) -> bool:
    """True when the camera is on the outward side of the face through `point` with `normal`."""
    return float(normal @ (pose[:3, 3] - point)) > 0.0


# --- ops, one polygon at a time ---------------------------------------------------------------------------

@dataclass
class Op:
    """A pixel polygon (N, 2) to fill with `colour`; `label` names the item it belongs to."""

    pts: np.ndarray
    colour: Colour
    label: str


def _poly_op(pose: np.ndarray, camera: PinholeCamera, world: np.ndarray, colour: Colour, label: str) -> list[Op]:
    pts = project_polygon(pose, camera, world)
    return [Op(pts, colour, label)] if len(pts) >= 3 else []


def box_ops(pose: np.ndarray, camera: PinholeCamera, box: Box, shading: bool) -> list[Op]:
    """Ops of a box's visible faces, each followed by the hole it carries."""
    ops: list[Op] = []
    for part, corners, normal in box_faces(box):
        if not visible(pose, normal, corners[0]):
            continue
        ops += _poly_op(pose, camera, corners, box_face_colour(box, part, normal, shading), box.name)
        if part == "slope":
            ops += _poly_op(pose, camera, round_hole(box, CIRCLE_SAMPLES), bgr("hole"), f"{box.name}_round")
        elif part == "top":
            ops += _poly_op(pose, camera, square_hole(box), bgr("hole"), f"{box.name}_square")
    return ops


def sphere_layers(outline: np.ndarray) -> np.ndarray:
    """The shading discs (layers, N, 2) of a sphere's pixel outline, largest and darkest first."""
    centre = polygon_centroid(outline)
    d = outline - centre
    radius = math.sqrt(float((d * d).sum(axis=1).max()))  # np.linalg.norm(d, axis=1).max(), the same bits
    scale = LAYER_SCALES
    return centre + 0.3 * radius * (1 - scale) * TOWARD_LIGHT + scale * (outline - centre)


LAYER_SCALES = np.array([s for s, _ in SPHERE_LAYERS])[:, None, None]
"""The layers' scales (layers, 1, 1), to broadcast over outlines (N, 2)."""


@functools.lru_cache(maxsize=64)
def sphere_colours(colour: str, shading: bool) -> list[Colour]:
    """Colours of a sphere's ops: one flat colour, or one per shading layer."""
    return [bgr(colour, f) for _, f in SPHERE_LAYERS] if shading else [bgr(colour)]


def object_ops(pose: np.ndarray, camera: PinholeCamera, obj: SceneObject, shading: bool) -> list[Op]:
    """Ops of an object: a sphere's silhouette (shaded: concentric discs), a cube's visible sides and top."""
    if obj.kind == "sphere":
        outline = project_polygon(pose, camera, sphere_silhouette(pose, obj, CIRCLE_SAMPLES))
        if len(outline) < 3:
            return []
        if not shading:
            return [Op(outline, bgr(obj.colour), obj.name)]
        return [Op(layer, colour, obj.name)
                for layer, colour in zip(sphere_layers(outline), sphere_colours(obj.colour, True), strict=True)]
    top, sides = cube_sides(obj)
    ops: list[Op] = []
    for face, normal in sides:
        if visible(pose, normal, face[3]):
            ops += _poly_op(pose, camera, face, bgr(obj.colour, side_factor(normal, shading)), obj.name)
    return ops + _poly_op(pose, camera, top, bgr(obj.colour), obj.name)


def flat_polygons(cell: WorkCell) -> tuple[np.ndarray, list[np.ndarray], list[tuple[np.ndarray, Colour, str]]]:
    """World polygons of the table, the markers' quiet zones and everything else flat on the table
    (with their colours and labels), in painting order."""
    quiet = [np.column_stack([m.corners(m.margin), np.zeros(4)]) for m in cell.markers]
    rest: list[tuple[np.ndarray, Colour, str]] = []
    for k, cable in enumerate(cell.cables):
        pts = np.array(cable.points, dtype=float)
        h = cable.width / 2
        for a, b in itertools.pairwise(pts):
            d = (b - a) / max(np.linalg.norm(b - a), 1e-12)
            n = np.array([-d[1], d[0]]) * h
            rest.append((np.column_stack([[a + n, b + n, b - n, a - n], np.zeros(4)]), bgr(cable.colour), f"cable{k}"))
        for p in pts[1:-1]:
            disc = circle(np.array([*p, 0.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), h, 16)
            rest.append((disc, bgr(cable.colour), f"cable{k}"))
    for blob in cell.clutter:
        rest.append((np.column_stack([blob.points, np.zeros(len(blob.points))]), bgr(blob.colour), blob.name))
    for t in cell.targets:
        outline = t.outline(CIRCLE_SAMPLES)
        rest.append((np.column_stack([outline, np.zeros(len(outline))]), bgr(t.colour), t.name))
    return cell.table.corners(), quiet, rest


def flat_ops(cell: WorkCell, pose: np.ndarray, camera: PinholeCamera) -> tuple[list[Op], list[Op], list[Op]]:
    """Ops of the table, the markers' quiet zones and everything else flat on the table."""
    table, quiet, rest = flat_polygons(cell)
    markers: list[Op] = []
    for m, quad in zip(cell.markers, quiet, strict=True):
        markers += _poly_op(pose, camera, quad, bgr("white"), f"marker{m.id}")
    ops: list[Op] = []
    for world, colour, label in rest:
        ops += _poly_op(pose, camera, world, colour, label)
    return _poly_op(pose, camera, table, bgr(cell.table.colour), "table"), markers, ops


# --- pixels ----------------------------------------------------------------------------------------------

def fill(image: np.ndarray, ops: Iterable[Op], line_type: int = cv2.LINE_AA,
         colours: dict[str, int] | None = None) -> None:
    """Fill each op's polygon, in order (anti-aliased, sub-pixel vertices)."""
    for op in ops:
        colour: tuple[int, ...] = op.colour if colours is None else (colours[op.label],)
        pts = np.round(op.pts * SCALE).astype(np.int32)
        cv2.fillPoly(image, [pts], colour, line_type, SHIFT)


def fill_fixed(image: np.ndarray, polygons: Sequence[tuple[np.ndarray, Colour]]) -> None:
    """Fill fixed-point polygons ((N, 2) int32, SHIFT fractional bits) with their colours, in order."""
    for pts, colour in polygons:
        cv2.fillPoly(image, [pts], colour, cv2.LINE_AA, SHIFT)


def bbox(ops: Sequence[Op]) -> tuple[float, float, float, float] | None:
    """Pixel bounds of all the ops' polygons grown by 1 px (None without ops)."""
    if not ops:
        return None
    allpts = np.concatenate([op.pts for op in ops])
    (x0, y0), (x1, y1) = allpts.min(axis=0), allpts.max(axis=0)
    return (float(x0) - 1, float(y0) - 1, float(x1) + 1, float(y1) + 1)


def overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> bool:
    """True when two pixel bounds intersect."""
    return a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]


def floor_image(camera: PinholeCamera, colour: str) -> np.ndarray:
    """A new image of the camera's size, all `colour`."""
    return plain_image(camera, PALETTE[colour])


@functools.lru_cache(maxsize=8)
def _plain_row(width: int, colour: Colour) -> np.ndarray:
    row = np.empty((1, width * 3), np.uint8)
    row.reshape(width, 3)[:] = colour
    row.flags.writeable = False
    return row


def plain_image(camera: PinholeCamera, colour: Colour) -> np.ndarray:
    """A new image of the camera's size, all `colour`: a cached row of pixels repeated down the image (one
    contiguous write per row; cheaper than painting it or copying a whole cached image)."""
    image = np.empty((camera.height, camera.width * 3), np.uint8)
    image[:] = _plain_row(camera.width, tuple(colour))
    return image.reshape(camera.height, camera.width, 3)


MARGIN_PX = 2.0
"""How far outside the image [px] a polygon's edges must stay for its anti-aliased fill to leave the
image alone (outside) or plain (inside); OpenCV's anti-aliased edges reach about 1 px."""


def on_image(bounds: tuple[float, float, float, float], camera: PinholeCamera) -> bool:
    """False when a polygon's pixel bounds lie wholly outside the image: filling it changes no pixel."""
    x0, y0, x1, y1 = bounds
    m = MARGIN_PX
    return x1 >= -m and y1 >= -m and x0 <= camera.width - 1 + m and y0 <= camera.height - 1 + m


def covers_image(pts: np.ndarray, camera: PinholeCamera) -> bool:
    """True when the convex polygon `pts` (N, 2) contains the image, every edge at least 2 * MARGIN_PX
    from it: then its anti-aliased fill sets every pixel to the plain colour."""
    if len(pts) > 16:  # a curved (distorted) outline: not worth the test
        return False
    m = MARGIN_PX
    corners = ((-m, -m), (camera.width - 1 + m, -m), (camera.width - 1 + m, camera.height - 1 + m),
               (-m, camera.height - 1 + m))
    p = pts.tolist()
    n = len(p)
    ex = [b[0] - a[0] for a, b in zip(p, p[1:] + p[:1], strict=True)]  # edge i: from p[i] to p[i + 1]
    ey = [b[1] - a[1] for a, b in zip(p, p[1:] + p[:1], strict=True)]
    turns = [ex[i] * ey[i + 1 - n] - ey[i] * ex[i + 1 - n] for i in range(n)]
    sign = 1.0 if sum(turns) > 0 else -1.0
    if any(sign * t < 0 for t in turns):  # not convex
        return False
    for (ax, ay), dx, dy in zip(p, ex, ey, strict=True):
        length = math.hypot(dx, dy)
        if length == 0.0:
            continue
        limit = m * length
        for cx, cy in corners:
            if sign * (dx * (cy - ay) - dy * (cx - ax)) < limit:
                return False
    return True


# --- markers --------------------------------------------------------------------------------------------

_MARKER_IMAGES: dict[tuple[int, int, float], np.ndarray] = {}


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


def marker_corners(marker: Marker) -> np.ndarray:
    """World corners (4, 3) of the marker (black border included), in ArUco's order."""
    return np.column_stack([marker.corners(), np.zeros(4)])


def draw_marker(image: np.ndarray, pose: np.ndarray, camera: PinholeCamera, marker: Marker) -> None:
    """Warp the marker's image onto its corners, when all four lie in front of the camera."""
    corners = marker_corners(marker)
    pc = (corners - pose[:3, 3]) @ pose[:3, :3]
    if (pc[:, 2] < NEAR).any():
        return
    warp_marker(image, camera, marker, camera.project_points(pose, corners))


@functools.lru_cache(maxsize=64)
def _marker_source_corners(pad: int, side: int) -> np.ndarray:
    """The corners (4, 2) float32 of a marker image's black square (`pad` px in, `side` px wide), at pixel
    edges."""
    return np.array([[pad, pad], [pad + side, pad], [pad + side, pad + side], [pad, pad + side]], np.float32) - 0.5


def warp_marker(image: np.ndarray, camera: PinholeCamera, marker: Marker, px: np.ndarray) -> None:
    """Warp the marker's image onto its pixel corners `px` (4, 2) (the part inside the image), in place in
    the image's region (the transparent border leaves the rest of it alone)."""
    us, vs = px.T.tolist()
    x0, y0 = max(math.floor(min(us) - 2), 0), max(math.floor(min(vs) - 2), 0)
    x1, y1 = min(math.ceil(max(us) + 2), camera.width), min(math.ceil(max(vs) + 2), camera.height)
    if x1 <= x0 or y1 <= y0:
        return
    edge = px[1] - px[0]
    side_px = math.sqrt(float(edge.dot(edge)))  # np.linalg.norm(edge), the same bits
    cell_px = max(2, round(side_px / 6))
    pad_cells = round(6 * marker.margin / marker.side * 0.8, 2)
    src = _marker_image(marker.id, cell_px, pad_cells)
    homography = cv2.getPerspectiveTransform(_marker_source_corners(round(pad_cells * cell_px), 6 * cell_px),
                                             (px - (x0, y0)).astype(np.float32))
    roi = image[y0:y1, x0:x1]
    if cv2.warpPerspective(src, homography, (x1 - x0, y1 - y0), dst=roi, flags=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_TRANSPARENT) is not roi:  # OpenCV wrote to a new array instead:
        roi = roi.copy()                                                    # warp onto a copy of the region
        cv2.warpPerspective(src, homography, (x1 - x0, y1 - y0), dst=roi, flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_TRANSPARENT)
        image[y0:y1, x0:x1] = roi
