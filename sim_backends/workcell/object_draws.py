"""The objects' part of a frame in a few numpy passes: each object's draw (distance, ops, bounds).

A cube's world polygons and colours depend on the cube alone (`cube_shape`, made once per object);
a sphere's silhouette and everything projected depend on the pose. `object_polygons` gives the world
polygons of a frame's objects, to project on their own (`object_draws`) or behind the static
scene's in one batch (./frame_ops.py's `static_layer`); `draws_of` reads the draws off the
projection. The ops, their order and their colours are those of ./painter.py's `object_ops`, bit for bit.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.item_tests import (
    Bounds,
    FixedOp,
    LazyBounds,
    distances,
    facing,
    grown,
    row_dots,
    shown,
    spread,
    surely_off,
)
from sim_backends.workcell.layout import SceneObject
from sim_backends.workcell.painter import (
    CIRCLE_SAMPLES,
    LAYER_SCALES,
    LIGHT,
    TOWARD_LIGHT,
    Colour,
    bgr,
    object_centre,
    on_image,
    sphere_colours,
    sphere_layers,
    unit_circle,
)
from sim_backends.workcell.projection import PolygonBatch, ProjectedBatch, project_batch, to_fixed


@dataclass
class ObjectDraw:
    """An object's part of a frame: its distance from the camera, its ops, their `painter.bbox`."""

    distance: float
    ops: list[FixedOp]
    bbox: Bounds | LazyBounds | None


# --- world geometry ------------------------------------------------------------------------------------

def silhouettes(pose: np.ndarray, spheres: Sequence[SceneObject], samples: int,
                centres: np.ndarray | None = None) -> np.ndarray:
    """`painter.sphere_silhouette` of many spheres at once (spheres, samples, 3), operation for operation:
    the dot products in numpy (one BLAS dot per sphere), the rest on Python floats (the same IEEE
    operations; Python's float power, which numpy's squaring does not always match). `centres`: the
    spheres' `painter.object_centre`s (spheres, 3), when known."""
    if centres is None:
        centres = np.array([object_centre(o) for o in spheres])
    to_cam = pose[:3, 3] - centres
    lengths = np.sqrt(row_dots(to_cam, to_cam)).tolist()
    ws = [(x / d, y / d, z / d) for (x, y, z), d in zip(to_cam.tolist(), lengths, strict=True)]
    e1 = np.array([[0.0, w2, -w1] if abs(w0) < 0.9 else [-w2, 0.0, w0] for w0, w1, w2 in ws])
    e1 = e1 / np.sqrt(row_dots(e1, e1))[:, None]
    middles, radii, e2 = [], [], []
    for o, (x, y, z), d, (w0, w1, w2), (a, b, c) in zip(spheres, centres.tolist(), lengths, ws, e1.tolist(),
                                                        strict=True):
        e2.append([w1 * c - w2 * b, w2 * a - w0 * c, w0 * b - w1 * a])
        rr = min(o.size / 2, 0.999 * d)
        step = rr * rr / d
        middles.append([x + step * w0, y + step * w1, z + step * w2])
        radii.append(rr * math.sqrt(1.0 - (rr / d) ** 2))
    cos, sin = unit_circle(samples)
    # middle + radius * (cos * e1 + sin * e2) with the samples along the last axis (a long inner loop),
    # then as (spheres, samples, 3)
    rim = e1[:, :, None] * cos[:, 0] + np.array(e2)[:, :, None] * sin[:, 0]
    return (np.array(middles)[:, :, None] + np.array(radii)[:, None, None] * rim).transpose(0, 2, 1)


_CORNER_SIGNS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
_NEXT = [1, 2, 3, 0]


def cube_geometry(cube: SceneObject) -> tuple[list[list[float]], list[list[list[float]]], list[list[float]]]:
    """`painter.cube_sides` of one cube, operation for operation: its top (4 corners), its sides (4 sides of
    4 corners) and their outward normals (4), as Python floats. The products whose rounding BLAS decides
    (the corners turned by the yaw, the edges' lengths) are numpy's as for a stack of cubes; the sums,
    differences and quotients are the same IEEE operations on Python floats, without numpy's cost per call
    for a few numbers."""
    turn = np.array([[[math.cos(cube.yaw), math.sin(cube.yaw)], [-math.sin(cube.yaw), math.cos(cube.yaw)]]])
    local = np.matmul(_CORNER_SIGNS * np.array([cube.size / 2])[:, None, None], turn)[0].tolist()  # one BLAS product
    x, y, _ = (float(v) for v in cube.position)
    z = cube.position[2] + cube.size
    top = [[u + x, v + y, z] for u, v in local]
    bottom = [[u - 0.0, v - 0.0, w - cube.size] for u, v, w in top]  # top - (0, 0, size)
    edge = [[top[j][0] - top[i][0], top[j][1] - top[i][1]] for i, j in enumerate(_NEXT)]
    length = np.sqrt(row_dots(np.array(edge), np.array(edge))).tolist()
    normals = [[ey / d, -ex / d, 0.0 / d] for (ex, ey), d in zip(edge, length, strict=True)]
    sides = [[bottom[i], bottom[j], top[j], top[i]] for i, j in enumerate(_NEXT)]
    return top, sides, normals


_TOWARD_LIGHT_ROWS = np.tile(LIGHT, (4, 1))
"""`LIGHT` once per side of a cube, for the sides' dot products."""


@dataclass(frozen=True)
class CubeShape:
    """A cube's world polygons, its four sides then its top (20, 3) (4 rows each); the sides' outward
    normals (4, 3) and the points `painter.object_ops` tests their visibility at (4, 3); the five
    polygons' colours without and with shading."""

    points: np.ndarray
    normals: np.ndarray
    face_points: np.ndarray
    colours: tuple[tuple[Colour, ...], tuple[Colour, ...]]


@functools.lru_cache(maxsize=1024)
def cube_shape(cube: SceneObject) -> CubeShape:
    """`cube_geometry` and the colours of one cube (`painter.side_factor`: 0.35 + 0.4 * max(0, n . light))."""
    top, sides, normals = cube_geometry(cube)
    outward = np.array(normals)
    lit = row_dots(outward, _TOWARD_LIGHT_ROWS).tolist()
    shaded = (*(bgr(cube.colour, 0.35 + 0.4 * max(0.0, dot)) for dot in lit), bgr(cube.colour))
    flat = (*(bgr(cube.colour, 1.0) for _ in lit), bgr(cube.colour))
    points = np.array([corner for side in sides for corner in side] + top)
    return CubeShape(points, outward, np.array(top), (flat, shaded))


@dataclass(frozen=True)
class ObjectSet:
    """What the draws of a set of objects need that no pose changes: the spheres, the cubes' shapes with
    their polygons, normals and test points stacked, the polygons' sizes, the objects' centres."""

    spheres: list[SceneObject]
    sphere_centres: np.ndarray
    shapes: list[CubeShape]
    cube_points: np.ndarray
    normals: np.ndarray
    face_points: np.ndarray
    sizes: tuple[int, ...]
    centres: np.ndarray
    """(objects, 3) `painter.object_centre` of each object, in order."""
    slots: tuple[int, ...]
    """Per object, its index among the spheres or among the cubes."""


def _stacked(arrays: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(arrays) if arrays else np.empty((0, 3))


def _object_set(objects: Sequence[SceneObject]) -> ObjectSet:
    spheres = [o for o in objects if o.kind == "sphere"]
    shapes = [cube_shape(o) for o in objects if o.kind != "sphere"]
    centres = [object_centre(o) for o in objects]
    counts = {True: 0, False: 0}
    slots = []
    for o in objects:
        slots.append(counts[o.kind == "sphere"])
        counts[o.kind == "sphere"] += 1
    return ObjectSet(spheres, np.array([c for c, o in zip(centres, objects, strict=True) if o.kind == "sphere"]
                                       ).reshape(-1, 3), shapes,
                     _stacked([c.points for c in shapes]), _stacked([c.normals for c in shapes]),
                     _stacked([c.face_points for c in shapes]),
                     (CIRCLE_SAMPLES,) * len(spheres) + (4,) * (5 * len(shapes)), np.array(centres).reshape(-1, 3),
                     tuple(slots))


_MOVED_AT_MOST = 2
"""Objects that may differ from the last set's for the new set to be made from it (`_with_moved`)."""


def _with_moved(before: tuple[SceneObject, ...], found: ObjectSet,
                objects: tuple[SceneObject, ...]) -> ObjectSet | None:
    """The `ObjectSet` of `objects` made from `found`, the set of `before`, when at most `_MOVED_AT_MOST`
    objects differ and each is of the kind it replaces: the changed objects' rows replaced in copies of the
    arrays (the same values as `_object_set`'s, without re-stacking the objects that stayed); `found` itself
    when none differs (equal objects rebuilt); None otherwise."""
    if len(before) != len(objects):
        return None
    moved = [k for k, (a, b) in enumerate(zip(before, objects, strict=True)) if a is not b and a != b]
    if not moved:
        return found
    if len(moved) > _MOVED_AT_MOST or any((before[k].kind == "sphere") != (objects[k].kind == "sphere")
                                          for k in moved):
        return None
    spheres, shapes = list(found.spheres), list(found.shapes)
    sphere_centres, centres = found.sphere_centres, found.centres.copy()
    cube_points, normals, face_points = found.cube_points, found.normals, found.face_points
    if any(objects[k].kind == "sphere" for k in moved):
        sphere_centres = sphere_centres.copy()
    if any(objects[k].kind != "sphere" for k in moved):
        cube_points, normals, face_points = cube_points.copy(), normals.copy(), face_points.copy()
    for k in moved:
        obj, j = objects[k], found.slots[k]
        centres[k] = centre = object_centre(obj)
        if obj.kind == "sphere":
            spheres[j] = obj
            sphere_centres[j] = centre
        else:
            shapes[j] = shape = cube_shape(obj)
            cube_points[20 * j:20 * j + 20] = shape.points
            normals[4 * j:4 * j + 4] = shape.normals
            face_points[4 * j:4 * j + 4] = shape.face_points
    return ObjectSet(spheres, sphere_centres, shapes, cube_points, normals, face_points, found.sizes, centres,
                     found.slots)


_SETS: dict[tuple[SceneObject, ...], ObjectSet] = {}
_SETS_BY_ID: dict[tuple[int, ...], tuple[tuple[SceneObject, ...], ObjectSet]] = {}
_SET_MEMORY = 16
_last_set: tuple[tuple[SceneObject, ...], ObjectSet] | None = None


def object_set(objects: Sequence[SceneObject]) -> ObjectSet:
    """The `ObjectSet` of `objects`, made once per tuple of objects (the same tuple as last time known at
    once, a new tuple of the same objects by their ids, which the entry keeps alive, one in which a few
    objects moved from the last set, or else by content) and for any other sequence every time."""
    global _last_set
    if not isinstance(objects, tuple):
        return _object_set(objects)
    last = _last_set
    if last is not None and last[0] is objects:
        return last[1]
    ids = tuple(map(id, objects))
    known = _SETS_BY_ID.get(ids)
    if known is not None:
        found = known[1]
    else:
        moved = _with_moved(*last, objects) if last is not None else None
        found = moved if moved is not None else _SETS.get(objects)
        if found is None:
            found = _object_set(objects)
            if len(_SETS) >= _SET_MEMORY:
                _SETS.clear()
            _SETS[objects] = found
        if len(_SETS_BY_ID) >= _SET_MEMORY:
            _SETS_BY_ID.clear()
        _SETS_BY_ID[ids] = (objects, found)
    _last_set = (objects, found)
    return found


@dataclass
class ObjectPolygons:
    """A frame's objects as world polygons for a `PolygonBatch`: the spheres' silhouettes, then each
    cube's sides and top; which of them to project (`wanted`: not the sides turned away)."""

    objects: Sequence[SceneObject]
    set: ObjectSet
    parts: list[np.ndarray]
    """The polygons' rows, in order, in a few arrays."""
    wanted: np.ndarray
    sides_facing: list[bool]
    """Per cube, whether each of its four sides faces the camera."""


def object_polygons(pose: np.ndarray, objects: Sequence[SceneObject]) -> ObjectPolygons:
    """The world polygons of `objects` seen from `pose`."""
    found = object_set(objects)
    spheres = found.spheres
    parts = [silhouettes(pose, spheres, CIRCLE_SAMPLES, found.sphere_centres).reshape(-1, 3)] if spheres else []
    wanted = np.ones(len(found.sizes), bool)
    sides: list[bool] = []
    if found.shapes:
        parts.append(found.cube_points)
        sides_mask = facing(pose, found.normals, found.face_points)
        wanted[len(spheres):].reshape(-1, 5)[:, :4] = sides_mask.reshape(-1, 4)
        sides = sides_mask.tolist()
    return ObjectPolygons(objects, found, parts, wanted, sides)


# --- draws ---------------------------------------------------------------------------------------------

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
    fixed = to_fixed(layers.transpose(0, 2, 3, 1))
    flat = layers.reshape(len(layers), 2, -1)
    bounds = np.concatenate([flat.min(axis=2) - 1, flat.max(axis=2) + 1], axis=1).tolist()
    return [([(fixed[k, j], c) for j, c in enumerate(cs)], (b[0], b[1], b[2], b[3]))
            for k, (cs, b) in enumerate(zip(colours, bounds, strict=True))]


SphereDraw = tuple[list[FixedOp], Bounds | LazyBounds | None]


def _one_sphere_bbox(outline: np.ndarray) -> Bounds:
    """The bbox of a sphere's shading layers, from its pixel outline (`painter.sphere_layers`): the bounds
    `_shaded_draws` gives them, without their fixed-point ops."""
    points = sphere_layers(outline).reshape(-1, 2)
    (x0, y0), (x1, y1) = (points.min(axis=0) - 1).tolist(), (points.max(axis=0) + 1).tolist()
    return (x0, y0, x1, y1)


_LAYER_SPAN = 0.3 * (1 - float(LAYER_SCALES.min()))
_LAYER_REACH = tuple(_LAYER_SPAN * max(0.0, sign * float(t)) + 1e-9 for sign in (-1.0, 1.0) for t in TOWARD_LIGHT)
"""How far [in radii] a sphere's shading layers reach past its outline towards -u, -v, +u, +v."""


def _layers_outer(b: Bounds) -> Bounds:
    """Bounds holding the bbox of the shading layers of a sphere whose outline has bounds `b`. A layer point
    is (1 - s) c + s o + 0.3 r (1 - s) TOWARD_LIGHT (`painter.sphere_layers`: the centroid c, an outline
    point o, the radius r = max |o - c|); its first two terms lie within `b` (c and o do), its last one,
    r being at most the diagonal of `b`, reaches `_LAYER_REACH` diagonals past it; the bbox adds 1 px, the
    margin covers rounding (`_ROUNDING`)."""
    x0, y0, x1, y1 = b
    d = math.hypot(x1 - x0, y1 - y0)
    grow = [reach * d + 1.0 for reach in _LAYER_REACH]
    return (_below(x0 - grow[0]), _below(y0 - grow[1]), _above(x1 + grow[2]), _above(y1 + grow[3]))


def _layers_inner(b: Bounds) -> Bounds:
    """Bounds within the bbox of the shading layers of a sphere whose outline has bounds `b`: the largest
    layer is the outline itself, as c + 1 * (o - c) (within rounding of o), and the bbox adds 1 px."""
    x0, y0, x1, y1 = b
    return (_above(x0 - 1.0), _above(y0 - 1.0), _below(x1 + 1.0), _below(y1 + 1.0))


_ROUNDING = 1e-9
"""Relative margin [of a coordinate, at least 1 px] for the rounding of the layers' arithmetic (a few ulps)."""


def _below(v: float) -> float:
    return v - _ROUNDING * max(1.0, abs(v))


def _above(v: float) -> float:
    return v + _ROUNDING * max(1.0, abs(v))


def _sphere_draws(spheres: Sequence[SceneObject], projected: ProjectedBatch, first: int, shading: bool,
                  camera: PinholeCamera) -> list[SphereDraw]:
    """Ops and bbox of each sphere, whose outlines are the polygons of `projected` from `first` on. A
    shaded sphere whose layers surely lie off the image (they lie within its outline's bounds grown by
    0.3 of their diagonal, plus the bbox's 1 px) has no ops, and its bbox is made only if asked for."""
    colours = [sphere_colours(o.colour, shading) for o in spheres]
    bounds = projected.bounds[first:first + len(spheres)]
    if not shading:
        return [([(projected.fixed(first + i), cs[0])] if b is not None else [], grown([b]))
                for i, (cs, b) in enumerate(zip(colours, bounds, strict=True))]
    out: list[SphereDraw | None] = [None] * len(spheres)
    for i, b in enumerate(bounds):
        if b is None:
            out[i] = ([], None)
        elif surely_off(spread(b, 0.3, 2.0), camera):
            out[i] = ([], LazyBounds(_layers_outer(b), functools.partial(_one_sphere_bbox, projected.pixels(first + i)),
                                     solid=True, inner=_layers_inner(b)))
    whole, ids = projected.whole(len(spheres), CIRCLE_SAMPLES, first)  # the unclipped ones
    picks = [k for k, i in enumerate(ids) if out[i] is None]
    together = [ids[k] for k in picks]
    layers = _layers(whole if len(picks) == len(whole) else whole[picks]) if together else None
    if layers is not None:
        for i, draw in zip(together, _shaded_draws(layers, [colours[i] for i in together]), strict=True):
            out[i] = draw
    for i in range(len(spheres)):
        if out[i] is None:
            out[i] = _shaded_draws(sphere_layers(projected.pixels(first + i)).transpose(2, 0, 1)[None],
                                   [colours[i]])[0]
    return cast(list[SphereDraw], out)


def draws_of(polygons: ObjectPolygons, projected: ProjectedBatch, first: int, pose: np.ndarray,
             camera: PinholeCamera, shading: bool, shows: list[bool] | None = None) -> list[ObjectDraw]:
    """The objects' draws, in their order, from the projection of their polygons (batch index `first` on);
    `shows`: `item_tests.shown` of the whole batch, when made."""
    found = polygons.set
    spheres = iter(_sphere_draws(found.spheres, projected, first, shading, camera))
    if shows is None:
        shows = [False] * first + shown(projected.corners[first:], camera)
    bounds = projected.bounds
    ranges = iter(distances(pose, found.centres))
    cube = 0
    base = first + len(found.spheres)
    draws: list[ObjectDraw] = []
    for obj in polygons.objects:
        if obj.kind == "sphere":
            ops, bbox = next(spheres)
        else:
            sides = polygons.sides_facing[4 * cube:4 * cube + 4]
            kept = [j for j in range(4) if sides[j]] + [4]  # the sides facing the camera, then the top
            bbox = grown([bounds[base + j] for j in kept])
            if bbox is not None and on_image(bbox, camera):
                colours = found.shapes[cube].colours[shading]
                ops = [(projected.fixed(base + j), colours[j]) for j in kept if shows[base + j]]
            else:  # no bounds: nothing shows; bounds off the image: no op of it paints a pixel
                ops = []
            cube += 1
            base += 5
        if obj.kind == "sphere" and isinstance(bbox, tuple) and not on_image(bbox, camera):
            ops = []
        draws.append(ObjectDraw(next(ranges), ops, bbox))
    return draws


def object_draws(pose: np.ndarray, camera: PinholeCamera, objects: Sequence[SceneObject],
                 shading: bool) -> list[ObjectDraw]:
    """The draws of `objects` for a pose, as `painter.object_ops` makes them, in a few passes for all."""
    if not objects:
        return []
    polygons = object_polygons(pose, objects)
    batch = PolygonBatch.laid_out(np.concatenate(polygons.parts), polygons.set.sizes)
    return draws_of(polygons, project_batch(pose, camera, batch, wanted=polygons.wanted), 0, pose, camera, shading)
