"""The renderer's per-frame work in a few numpy passes: the static layer of a pose, the objects' ops.

A `StaticScene` holds everything of a cell that never moves (table, quiet zones, markers, cables,
clutter, targets, boxes and their holes) as one `PolygonBatch`, built once per static geometry.
`static_layer` projects it in one pass for a pose and paints the table layer and the boxes (in
depth order); `object_draws` does the same for the objects of a frame. The ops, their order and
their colours are those of ./painter.py's one-polygon-at-a-time builders, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.layout import Box, Marker, SceneObject, WorkCell
from sim_backends.workcell.painter import (
    CIRCLE_SAMPLES,
    LAYER_SCALES,
    LIGHT,
    TOWARD_LIGHT,
    Colour,
    bgr,
    box_centre,
    box_face_colour,
    box_faces,
    covers_image,
    fill_fixed,
    flat_polygons,
    floor_image,
    marker_corners,
    object_centre,
    on_image,
    plain_image,
    round_hole,
    sphere_colours,
    sphere_layers,
    square_hole,
    unit_circle,
    warp_marker,
)
from sim_backends.workcell.projection import SCALE, PolygonBatch, ProjectedBatch, project_batch

Bounds = tuple[float, float, float, float]
FixedOp = tuple[np.ndarray, Colour]
"""A fixed-point pixel polygon (N, 2) int32 and its colour."""


def row_dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a[i] . b[i] for every row (k, 3), as `a[i] @ b[i]` computes it (one BLAS dot per row: the same
    bits, where a sum of products in numpy would round differently)."""
    return np.matmul(a[:, None, :], b[:, :, None])[:, 0, 0]


def _grown(bounds: Sequence[Bounds | None]) -> Bounds | None:
    """`painter.bbox` of ops from their polygons' bounds: the union, grown by 1 px."""
    real = [b for b in bounds if b is not None]
    if not real:
        return None
    return (min(b[0] for b in real) - 1, min(b[1] for b in real) - 1,
            max(b[2] for b in real) + 1, max(b[3] for b in real) + 1)


def _facing(pose: np.ndarray, normals: np.ndarray, points: np.ndarray) -> list[bool]:
    """`painter.visible` of many faces at once."""
    if not len(normals):
        return []
    return (row_dots(normals, pose[:3, 3] - points) > 0.0).tolist()


def _distances(pose: np.ndarray, centres: np.ndarray) -> list[float]:
    """`painter.distance` of many points at once."""
    if not len(centres):
        return []
    d = centres - pose[:3, 3]
    return np.sqrt(row_dots(d, d)).tolist()


# --- the static scene ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class _BoxFace:
    polygon: int
    """Index of the face in the scene's batch."""
    hole: int | None
    """Index of the hole it carries (round on the slope, square on the top), if any."""
    colours: tuple[Colour, Colour]
    """Colour without and with shading."""


@dataclass(frozen=True)
class StaticScene:
    """A cell's static polygons in one batch, with what paints them: colours, markers, boxes' faces."""

    batch: PolygonBatch
    table_colour: Colour
    floor_colour: str
    quiet: range
    """Batch indices of the markers' quiet zones."""
    markers: tuple[Marker, ...]
    marker_rows: int
    """First vertex row of the markers' corners (4 per marker, after the polygons)."""
    flat: tuple[tuple[int, Colour], ...]
    faces: tuple[tuple[_BoxFace, ...], ...]
    normals: np.ndarray
    """(faces, 3) outward normals of every box face, box after box."""
    face_points: np.ndarray
    """(faces, 3) the point of each face that `painter.box_ops` tests visibility at."""
    centres: np.ndarray
    """(boxes, 3) the boxes' centres for the depth order."""
    named: tuple[int, ...]
    """Per box, the last box of its name (whose ops the reference paints for every box of that name)."""


def _box_polygons(box: Box, first: int) -> tuple[list[np.ndarray], list[_BoxFace]]:
    polygons: list[np.ndarray] = []
    faces: list[_BoxFace] = []
    for part, corners, normal in box_faces(box):
        hole = round_hole(box, CIRCLE_SAMPLES) if part == "slope" else square_hole(box) if part == "top" else None
        colours = (box_face_colour(box, part, normal, False), box_face_colour(box, part, normal, True))
        index = first + len(polygons)
        polygons.append(corners)
        if hole is not None:
            polygons.append(hole)
        faces.append(_BoxFace(index, index + 1 if hole is not None else None, colours))
    return polygons, faces


def _build_scene(cell: WorkCell) -> StaticScene:
    table, quiet, rest = flat_polygons(cell)
    polygons: list[np.ndarray] = [table, *quiet, *(world for world, _, _ in rest)]
    flat = tuple((1 + len(quiet) + k, colour) for k, (_, colour, _) in enumerate(rest))
    faces: list[tuple[_BoxFace, ...]] = []
    for box in cell.boxes:
        more, box_faces_ = _box_polygons(box, len(polygons))
        polygons += more
        faces.append(tuple(box_faces_))
    batch = PolygonBatch.of(polygons, [marker_corners(m) for m in cell.markers])
    all_faces = [f for box in cell.boxes for f in box_faces(box)]
    return StaticScene(
        batch, bgr(cell.table.colour), cell.table.floor_colour, range(1, 1 + len(quiet)),
        cell.markers, batch.edges[-1], flat, tuple(faces),
        np.array([n for _, _, n in all_faces]).reshape(-1, 3), np.array([c[0] for _, c, _ in all_faces]).reshape(-1, 3),
        np.array([box_centre(b) for b in cell.boxes]).reshape(-1, 3),
        tuple({b.name: k for k, b in enumerate(cell.boxes)}[b.name] for b in cell.boxes))


_SCENES: dict[tuple[object, ...], StaticScene] = {}
_SCENE_MEMORY = 16


def scene_of(cell: WorkCell) -> StaticScene:
    """The static scene of a cell, built once per static geometry (`WorkCell.static_key`)."""
    key = cell.static_key()
    scene = _SCENES.get(key)
    if scene is None:
        scene = _build_scene(cell)
        if len(_SCENES) >= _SCENE_MEMORY:
            _SCENES.clear()
        _SCENES[key] = scene
    return scene


# --- the static layer of a pose -----------------------------------------------------------------------

@dataclass
class ObjectDraw:
    """An object's part of a frame: its distance from the camera, its ops, their `painter.bbox`."""

    distance: float
    ops: list[FixedOp]
    bbox: Bounds | None


@dataclass
class StaticLayer:
    """The table layer and the boxes painted for one pose; each box's ops and bbox for redrawing it over
    an object; the objects' draws already made for this pose (objects that stood still re-use theirs)."""

    image: np.ndarray
    box_ops: list[list[FixedOp]]
    box_bbox: list[Bounds | None]
    box_distance: list[float]
    objects: dict[SceneObject, ObjectDraw] = field(default_factory=dict)


def _paint_markers(image: np.ndarray, camera: PinholeCamera, scene: StaticScene, projected: ProjectedBatch) -> None:
    """`painter.draw_marker` of each marker, skipping at once those behind the camera or off the image."""
    if not scene.markers:
        return
    rows = slice(scene.marker_rows, scene.marker_rows + 4 * len(scene.markers))
    front = projected.in_front[rows].reshape(-1, 4).all(axis=1).tolist()
    px = projected.pixels_of_vertices[rows].reshape(-1, 4, 2)
    with np.errstate(invalid="ignore"):  # markers behind the camera: nan, skipped
        low, high = np.floor(px.min(axis=1) - 2).tolist(), np.ceil(px.max(axis=1) + 2).tolist()
    for k, marker in enumerate(scene.markers):
        if front[k] and high[k][0] > 0 and high[k][1] > 0 and low[k][0] < camera.width and low[k][1] < camera.height:
            warp_marker(image, camera, marker, px[k])


def _box_draws(scene: StaticScene, facing: list[bool], projected: ProjectedBatch, camera: PinholeCamera,
               shading: bool) -> tuple[list[list[FixedOp]], list[Bounds | None]]:
    """Each box's ops that touch the image, and the bbox of all its ops."""
    ops: list[list[FixedOp]] = []
    bounds: list[Bounds | None] = []
    faces_facing = iter(facing)
    for faces in scene.faces:
        box_ops: list[FixedOp] = []
        box_bounds: list[Bounds] = []
        for face in faces:
            if not next(faces_facing):
                continue
            for index, colour in ((face.polygon, face.colours[shading]), (face.hole, bgr("hole"))):
                found = projected.bounds[index] if index is not None else None
                if found is not None:
                    box_bounds.append(found)
                    if on_image(found, camera):
                        box_ops.append((projected.fixed(index), colour))
        ops.append(box_ops)
        bounds.append(_grown(box_bounds))
    return ops, bounds


def _table_layer(scene: StaticScene, projected: ProjectedBatch, camera: PinholeCamera) -> np.ndarray:
    """The floor and the table: the plain table colour when the table covers the image."""
    table = projected.bounds[0]
    if table is not None and covers_image(projected.pixels(0), camera):
        return plain_image(camera, scene.table_colour)
    image = floor_image(camera, scene.floor_colour)
    if table is not None and on_image(table, camera):
        fill_fixed(image, [(projected.fixed(0), scene.table_colour)])
    return image


def _visible_ops(projected: ProjectedBatch, ops: Iterable[tuple[int, Colour]], camera: PinholeCamera) -> list[FixedOp]:
    """The polygons (batch index, colour) that are left after clipping and touch the image."""
    return [(projected.fixed(i), colour) for i, colour in ops
            if (b := projected.bounds[i]) is not None and on_image(b, camera)]


def _wanted(scene: StaticScene, facing: list[bool]) -> list[bool]:
    """Which polygons of the scene the layer paints: all but the faces turned away and their holes."""
    wanted = [True] * len(scene.batch)
    for face, shown in zip((f for faces in scene.faces for f in faces), facing, strict=True):
        if not shown:
            wanted[face.polygon] = False
            if face.hole is not None:
                wanted[face.hole] = False
    return wanted


def static_layer(scene: StaticScene, pose: np.ndarray, camera: PinholeCamera, shading: bool) -> StaticLayer:
    """Paint the floor, the table layer (table, quiet zones, markers, flat items) and the boxes, farthest
    first, as the reference renderer does before any object."""
    facing = _facing(pose, scene.normals, scene.face_points)
    projected = project_batch(pose, camera, scene.batch, wanted=_wanted(scene, facing))
    image = _table_layer(scene, projected, camera)
    fill_fixed(image, _visible_ops(projected, ((i, bgr("white")) for i in scene.quiet), camera))
    _paint_markers(image, camera, scene, projected)
    fill_fixed(image, _visible_ops(projected, scene.flat, camera))
    ops, bounds = _box_draws(scene, facing, projected, camera, shading)
    ops, bounds = [ops[k] for k in scene.named], [bounds[k] for k in scene.named]
    distances = _distances(pose, scene.centres)
    for i in sorted(range(len(distances)), key=distances.__getitem__, reverse=True):
        fill_fixed(image, ops[i])
    return StaticLayer(image, ops, bounds, distances)


# --- the objects of a frame ----------------------------------------------------------------------------

def silhouettes(pose: np.ndarray, spheres: Sequence[SceneObject], samples: int) -> np.ndarray:
    """`painter.sphere_silhouette` of many spheres at once (spheres, samples, 3), operation for operation:
    the dot products in numpy (one BLAS dot per sphere), the rest on Python floats (the same IEEE
    operations; Python's float power, which numpy's squaring does not always match)."""
    centres = np.array([object_centre(o) for o in spheres])
    to_cam = pose[:3, 3] - centres
    distances = np.sqrt(row_dots(to_cam, to_cam)).tolist()
    ws = [[c / d for c in row] for row, d in zip(to_cam.tolist(), distances, strict=True)]
    e1 = np.array([[0.0, w[2], -w[1]] if abs(w[0]) < 0.9 else [-w[2], 0.0, w[0]] for w in ws])
    e1 = e1 / np.sqrt(row_dots(e1, e1))[:, None]
    middles, radii, e2 = [], [], []
    for o, centre, d, w, (a, b, c) in zip(spheres, centres.tolist(), distances, ws, e1.tolist(), strict=True):
        e2.append([w[1] * c - w[2] * b, w[2] * a - w[0] * c, w[0] * b - w[1] * a])
        rr = min(o.size / 2, 0.999 * d)
        step = rr * rr / d
        middles.append([p + step * q for p, q in zip(centre, w, strict=True)])
        radii.append(rr * math.sqrt(1.0 - (rr / d) ** 2))
    cos, sin = unit_circle(samples)
    return np.array(middles)[:, None, :] + np.array(radii)[:, None, None] * (cos * e1[:, None, :]
                                                                           + sin * np.array(e2)[:, None, :])


_CORNER_SIGNS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
_NEXT = [1, 2, 3, 0]


def cube_geometry(cubes: Sequence[SceneObject]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`painter.cube_sides` of many cubes at once, operation for operation: tops (cubes, 4, 3), sides
    (cubes, 4, 4, 3) and their outward normals (cubes, 4, 3)."""
    half = np.array([o.size / 2 for o in cubes])
    turns = np.array([[[c, s], [-s, c]] for c, s in ((math.cos(o.yaw), math.sin(o.yaw)) for o in cubes)])
    local = np.matmul(_CORNER_SIGNS * half[:, None, None], turns)  # one BLAS product per cube
    top = np.empty((len(cubes), 4, 3))
    top[:, :, :2] = local + np.array([o.position[:2] for o in cubes], dtype=float)[:, None, :]
    top[:, :, 2] = np.array([o.position[2] + o.size for o in cubes])[:, None]
    drop = np.zeros((len(cubes), 1, 3))
    drop[:, 0, 2] = [o.size for o in cubes]
    bottom = top - drop
    edge = top[:, _NEXT] - top
    flat = np.ascontiguousarray(edge[:, :, :2]).reshape(-1, 2)
    length = np.sqrt(row_dots(flat, flat)).reshape(len(cubes), 4, 1)
    normals = np.stack([edge[:, :, 1], -edge[:, :, 0], np.zeros(edge.shape[:2])], axis=2) / length
    sides = np.stack([bottom, bottom[:, _NEXT], top[:, _NEXT], top], axis=2)
    return top, sides, normals


def _cube_polygons(pose: np.ndarray, cubes: Sequence[SceneObject],
                   shading: bool) -> list[list[tuple[np.ndarray, Colour]]]:
    """Per cube, its sides facing the camera and its top, with their colours."""
    if not cubes:
        return []
    top, sides, normals = cube_geometry(cubes)
    flat_normals = normals.reshape(-1, 3)
    facing = _facing(pose, flat_normals, sides[:, :, 3].reshape(-1, 3))
    lit = row_dots(flat_normals, np.tile(LIGHT, (len(flat_normals), 1))).tolist() if shading else []
    factors = [0.35 + 0.4 * max(0.0, dot) for dot in lit] if shading else [1.0] * len(facing)  # side_factor
    out = []
    for k, obj in enumerate(cubes):
        polygons = [(sides[k, i], bgr(obj.colour, factors[4 * k + i])) for i in range(4) if facing[4 * k + i]]
        out.append([*polygons, (top[k], bgr(obj.colour))])
    return out


_LAYER_GROWTH = LAYER_SCALES[None, None, :, :, 0]  # (1, 1, layers, 1)
_LAYER_SHIFT = 1 - LAYER_SCALES[None, :, :, 0]  # (1, layers, 1)
_LIGHT_SHIFT = TOWARD_LIGHT[None, :, None, None]  # (1, 2, 1, 1)


def _layers(outlines: np.ndarray) -> np.ndarray | None:
    """`painter.sphere_layers` of many unclipped outlines (spheres, N, 2) at once, x and y as planes:
    (spheres, 2, layers, N); None when an outline is degenerate (zero area: the per-sphere path decides)."""
    planes = outlines.transpose(0, 2, 1)  # (spheres, 2, N)
    following = np.concatenate((planes[:, :, 1:], planes[:, :, :1]), axis=2)  # np.roll(., -1)
    x, y, xn, yn = planes[:, 0], planes[:, 1], following[:, 0], following[:, 1]
    cross = x * yn - xn * y
    area = cross.sum(axis=1) / 2.0
    if (np.abs(area) < 1e-12).any():
        return None
    centre = ((planes + following) * cross[:, None, :]).sum(axis=2) / (6.0 * area)[:, None]  # polygon_centroid
    d = planes - centre[:, :, None]
    radius = np.sqrt((d * d).sum(axis=1).max(axis=1))
    shift = (0.3 * radius)[:, None, None] * _LAYER_SHIFT  # (spheres, layers, 1)
    return (centre[:, :, None, None] + shift[:, None] * _LIGHT_SHIFT) + _LAYER_GROWTH * d[:, :, None, :]


def _shaded_draws(layers: np.ndarray, colours: Sequence[list[Colour]]) -> list[tuple[list[FixedOp], Bounds | None]]:
    """Ops and bbox of spheres from their shading layers as planes (spheres, 2, layers, N)."""
    fixed = np.round(layers.transpose(0, 2, 3, 1) * SCALE).astype(np.int32, order="C")
    flat = layers.reshape(len(layers), 2, -1)
    bounds = np.concatenate([flat.min(axis=2) - 1, flat.max(axis=2) + 1], axis=1).tolist()
    return [([(fixed[k, j], c) for j, c in enumerate(cs)], (b[0], b[1], b[2], b[3]))
            for k, (cs, b) in enumerate(zip(colours, bounds, strict=True))]


def _sphere_draws(spheres: Sequence[SceneObject], projected: ProjectedBatch,
                  shading: bool) -> list[tuple[list[FixedOp], Bounds | None]]:
    """Ops and bbox of each sphere, whose outlines are the first polygons of `projected`."""
    colours = [sphere_colours(o.colour, shading) for o in spheres]
    if not shading:
        return [([(projected.fixed(i), cs[0])] if projected.bounds[i] is not None else [],
                 _grown([projected.bounds[i]])) for i, cs in enumerate(colours)]
    whole = projected.leading(len(spheres), CIRCLE_SAMPLES)
    layers = _layers(whole) if len(whole) else None
    out = _shaded_draws(layers, colours[:len(whole)]) if layers is not None else []
    for i in range(len(out), len(spheres)):
        if projected.bounds[i] is None:
            out.append(([], None))
        else:
            out += _shaded_draws(sphere_layers(projected.pixels(i)).transpose(2, 0, 1)[None], [colours[i]])
    return out


def object_draws(pose: np.ndarray, camera: PinholeCamera, objects: Sequence[SceneObject],
                 shading: bool) -> list[ObjectDraw]:
    """The draws of `objects` for a pose, as `painter.object_ops` makes them, in a few passes for all."""
    if not objects:
        return []
    spheres = [o for o in objects if o.kind == "sphere"]
    cubes = [o for o in objects if o.kind != "sphere"]
    cube_polys = _cube_polygons(pose, cubes, shading)
    worlds = [*(silhouettes(pose, spheres, CIRCLE_SAMPLES) if spheres else []),
              *(world for polys in cube_polys for world, _ in polys)]
    projected = project_batch(pose, camera, PolygonBatch.of(worlds))
    sphere_draws = iter(_sphere_draws(spheres, projected, shading))
    distances = iter(_distances(pose, np.array([object_centre(o) for o in objects])))
    cube_iter = iter(cube_polys)
    k = len(spheres)
    draws: list[ObjectDraw] = []
    for obj in objects:
        if obj.kind == "sphere":
            ops, bounds = next(sphere_draws)
        else:
            polys = next(cube_iter)
            found = range(k, k + len(polys))
            k += len(polys)
            ops = [(projected.fixed(i), colour) for i, (_, colour) in zip(found, polys, strict=True)
                   if (b := projected.bounds[i]) is not None and on_image(b, camera)]
            bounds = _grown([projected.bounds[i] for i in found])
        if bounds is not None and not on_image(bounds, camera):
            ops = []
        draws.append(ObjectDraw(next(distances), ops, bounds))
    return draws
