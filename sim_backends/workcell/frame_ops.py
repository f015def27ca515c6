"""The renderer's static layer of a pose in a few numpy passes, with the objects' draws of that pose.

A `StaticScene` holds everything of a cell that never moves (table, quiet zones, markers, cables,
clutter, targets, boxes and their holes) as one `PolygonBatch`, built once per static geometry, with
what paints each polygon. `static_layer` projects it for a pose, together with the polygons of the
objects it is given (./object_draws.py) in the same pass, and paints the table layer and the boxes
(in depth order). The scene's items whose bounding sphere lies wholly off the image or behind the
camera (a marker with its quiet zone, a flat item, a box) are left out of that pass: they would paint
nothing, and a box that paints nothing is never redrawn (`plan`: the batch of the items kept). The
ops, their order and their colours are those of ./painter.py's one-polygon-at-a-time builders, bit for
bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.item_tests import (
    Bounds,
    FixedOp,
    LazyBounds,
    beyond,
    bounding_sphere,
    cull_limits,
    distances,
    facing,
    frustum,
    grown,
    overlaps_any,
    shown,
)
from sim_backends.workcell.layout import Box, Marker, SceneObject, WorkCell
from sim_backends.workcell.object_draws import ObjectDraw, draws_of, object_polygons
from sim_backends.workcell.painter import (
    CIRCLE_SAMPLES,
    MARGIN_PX,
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
    plain_image,
    round_hole,
    square_hole,
    warp_marker,
)
from sim_backends.workcell.projection import PolygonBatch, ProjectedBatch, layout_of, project_batch

__all__ = ["ObjectDraw", "StaticLayer", "StaticScene", "scene_of", "static_layer"]

# --- the static scene ---------------------------------------------------------------------------------

BoxPolygon = tuple[int, int, tuple[Colour, Colour]]
"""A box's polygon: its batch index, the face it belongs to (index among all the boxes' faces, box after
box) and its colour without and with shading."""


@dataclass(frozen=True)
class StaticScene:
    """A cell's static polygons in one batch, with what paints them: colours, markers, boxes' faces."""

    batch: PolygonBatch
    table_colour: Colour
    floor_colour: str
    quiet: range
    """Batch indices of the markers' quiet zones."""
    markers: tuple[Marker, ...]
    flat: tuple[tuple[int, Colour], ...]
    boxes: tuple[tuple[BoxPolygon, ...], ...]
    """Per box, its faces each followed by the hole it carries, in `painter.box_ops` order."""
    face_of: np.ndarray
    """(polygons,) the face each polygon belongs to; the number of faces for the polygons of no face."""
    normals: np.ndarray
    """(faces, 3) outward normals of every box face, box after box."""
    face_points: np.ndarray
    """(faces, 3) the point of each face that `painter.box_ops` tests visibility at."""
    centres: np.ndarray
    """(boxes, 3) the boxes' centres for the depth order."""
    named: tuple[int, ...]
    """Per box, the last box of its name (whose ops the reference paints for every box of that name)."""
    polygon_points: np.ndarray
    """The batch's polygons' rows (without the markers' corners)."""
    marker_points: np.ndarray
    """The markers' corners (4 per marker), the batch's loose rows."""
    sizes: tuple[int, ...]
    """Vertices per polygon of the batch."""
    deferrable: np.ndarray
    """(polygons,) bool: the boxes' polygons, whose clip can wait while they lie wholly off the image (only a
    box's bbox needs them, and only to redraw the box over an object)."""
    group_centres: np.ndarray
    """(groups, 3) centres of the bounding spheres of the items a frame leaves out when they lie wholly off
    the image: the table (never left out), each marker with its quiet zone, each flat item, each box."""
    group_limits: np.ndarray
    """(groups, 5) their `item_tests.cull_limits`."""
    group_polygons: tuple[tuple[int, ...], ...]
    """Per group, its polygons' batch indices."""
    plans: dict[bytes, _Plan] = field(default_factory=dict, compare=False, repr=False)
    """The batches of the groups a frame keeps, by the groups' mask (`plan`)."""


@dataclass(frozen=True)
class _Plan:
    """The scene's batch with only some groups' polygons (the others lie wholly off the image), and what
    paints them, by their index in that batch (as `StaticScene`'s fields)."""

    points: np.ndarray
    """The kept polygons' rows, then the kept markers' corners."""
    end: int
    """Rows of the kept polygons."""
    sizes: tuple[int, ...]
    polygons: int
    """Polygons kept (the table first, at index 0)."""
    quiet: tuple[int, ...]
    markers: tuple[Marker, ...]
    """The kept markers, whose corners are the batch's loose rows, 4 each."""
    flat: tuple[tuple[int, Colour], ...]
    boxes: tuple[tuple[BoxPolygon, ...], ...]
    """Per box of the scene, its kept polygons (none when it lies off the image)."""
    face_of: np.ndarray
    deferrable: np.ndarray
    white: Colour = field(default_factory=lambda: bgr("white"))
    """The quiet zones' colour."""
    layouts: dict[tuple[int, ...], tuple[tuple[np.ndarray, tuple[int, ...], np.ndarray], np.ndarray]] = field(
        default_factory=dict, compare=False, repr=False)

    def with_objects(self, sizes: tuple[int, ...]) -> tuple[tuple[np.ndarray, tuple[int, ...], np.ndarray], np.ndarray]:
        """The `PolygonBatch` layout (starts, edges, sizes) of the kept polygons followed by objects' polygons
        of `sizes` vertices, and which of them are `deferrable`; made once per `sizes`."""
        found = self.layouts.get(sizes)
        if found is None:
            if len(self.layouts) >= _PLAN_MEMORY:
                self.layouts.clear()
            found = self.layouts[sizes] = (layout_of(self.sizes + sizes),
                                           np.concatenate((self.deferrable, np.zeros(len(sizes), bool))))
        return found


_PLAN_MEMORY = 64
"""Plans a scene keeps (a camera sees a few dozen sets of items along a run), and layouts a plan keeps."""


def plan(scene: StaticScene, keep: np.ndarray) -> _Plan:
    """The scene's batch of the groups `keep` (bool, (groups,)), made once per mask."""
    key = keep.tobytes()
    found = scene.plans.get(key)
    if found is not None:
        return found
    kept = sorted(i for g in np.flatnonzero(keep).tolist() for i in scene.group_polygons[g])
    index = {old: new for new, old in enumerate(kept)}
    edges = scene.batch.edges
    markers = [k for k in range(len(scene.markers)) if scene.quiet[k] in index]
    rows = [scene.polygon_points[edges[i]:edges[i + 1]] for i in kept]
    rows += [scene.marker_points[4 * k:4 * k + 4] for k in markers]
    sizes = tuple(scene.sizes[i] for i in kept)
    found = _Plan(np.concatenate(rows), sum(sizes), sizes, len(kept),
                  tuple(index[scene.quiet[k]] for k in markers), tuple(scene.markers[k] for k in markers),
                  tuple((index[i], colour) for i, colour in scene.flat if i in index),
                  tuple(tuple((index[i], face, colours) for i, face, colours in entries if i in index)
                        for entries in scene.boxes),
                  scene.face_of[kept], scene.deferrable[kept])
    if len(scene.plans) >= _PLAN_MEMORY:
        scene.plans.clear()
    scene.plans[key] = found
    return found


def _box_polygons(box: Box, first: int, first_face: int) -> tuple[list[np.ndarray], list[BoxPolygon]]:
    polygons: list[np.ndarray] = []
    entries: list[BoxPolygon] = []
    hole_colour = (bgr("hole"), bgr("hole"))
    for face, (part, corners, normal) in enumerate(box_faces(box), first_face):
        hole = round_hole(box, CIRCLE_SAMPLES) if part == "slope" else square_hole(box) if part == "top" else None
        colours = (box_face_colour(box, part, normal, False), box_face_colour(box, part, normal, True))
        entries.append((first + len(polygons), face, colours))
        polygons.append(corners)
        if hole is not None:
            entries.append((first + len(polygons), face, hole_colour))
            polygons.append(hole)
    return polygons, entries


def _build_scene(cell: WorkCell) -> StaticScene:
    table, quiet, rest = flat_polygons(cell)
    polygons: list[np.ndarray] = [table, *quiet, *(world for world, _, _ in rest)]
    flat = tuple((1 + len(quiet) + k, colour) for k, (_, colour, _) in enumerate(rest))
    boxes: list[tuple[BoxPolygon, ...]] = []
    faces = 0
    for box in cell.boxes:
        more, entries = _box_polygons(box, len(polygons), faces)
        polygons += more
        faces += len(box_faces(box))
        boxes.append(tuple(entries))
    face_of = np.full(len(polygons), faces, np.intp)
    for entries in boxes:
        for index, face, _ in entries:
            face_of[index] = face
    batch = PolygonBatch.of(polygons, [marker_corners(m) for m in cell.markers])
    all_faces = [f for box in cell.boxes for f in box_faces(box)]
    end = batch.edges[-1]
    corners = batch.points[end:]
    groups: list[tuple[tuple[int, ...], np.ndarray]] = [((0,), polygons[0])]
    groups += [((1 + k,), np.concatenate((quad, corners[4 * k:4 * k + 4]))) for k, quad in enumerate(quiet)]
    groups += [((i,), polygons[i]) for i, _ in flat]
    groups += [(tuple(i for i, _, _ in entries), np.concatenate([polygons[i] for i, _, _ in entries]))
               for entries in boxes]
    spheres = [bounding_sphere(points) for _, points in groups]
    return StaticScene(
        batch, bgr(cell.table.colour), cell.table.floor_colour, range(1, 1 + len(quiet)),
        cell.markers, flat, tuple(boxes), face_of,
        np.array([n for _, _, n in all_faces]).reshape(-1, 3), np.array([c[0] for _, c, _ in all_faces]).reshape(-1, 3),
        np.array([box_centre(b) for b in cell.boxes]).reshape(-1, 3),
        tuple({b.name: k for k, b in enumerate(cell.boxes)}[b.name] for b in cell.boxes),
        batch.points[:end], corners, tuple(batch.sizes.tolist()), face_of < faces,
        np.array([c for c, _ in spheres]).reshape(-1, 3), cull_limits(np.array([r for _, r in spheres])),
        tuple(g for g, _ in groups))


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

_DEFER_MARGIN_PX = MARGIN_PX + 8.0
"""How far off the image [px] a box's polygon must lie for its clip to wait: beyond `painter.on_image`'s
margin, with room to spare for rounding."""


@dataclass
class BoxBounds:
    """Each box's `painter.bbox`, made when first needed: the union of its polygons' bounds known from the
    projection (`known`), and the polygons that were left unclipped, wholly off the image (`later`), whose
    bounds only their clip gives. A bbox that only grows can only overlap more: what the known part
    overlaps, the whole bbox overlaps."""

    parts: list[list[Bounds | None]]
    """Per box, the known bounds of its polygons."""
    known: list[Bounds | None]
    """Per box, `grown(parts)`."""
    later: list[list[int]]
    projected: ProjectedBatch | None
    whole: dict[int, Bounds | None] = field(default_factory=dict)

    def overlaps(self, box: int, drawn: Sequence[Bounds | LazyBounds]) -> bool:
        """Whether the box's bbox exists and overlaps any of `drawn`."""
        known = self.known[box]
        if known is not None and overlaps_any(known, drawn):
            return True
        if not self.later[box]:
            return False
        if box not in self.whole:
            assert self.projected is not None
            late = [self.projected.late_bounds(i) for i in self.later[box]]
            self.whole[box] = grown([*self.parts[box], *late])
        whole = self.whole[box]
        return whole is not None and overlaps_any(whole, drawn)


@dataclass
class StaticLayer:
    """The table layer and the boxes painted for one pose; each box's ops and bounds for redrawing it over
    an object; the objects' draws already made for this pose (objects that stood still re-use theirs)."""

    image: np.ndarray
    box_ops: list[list[FixedOp]]
    box_bounds: BoxBounds
    box_distance: list[float]
    objects: dict[SceneObject, ObjectDraw] = field(default_factory=dict)
    made: tuple[Sequence[SceneObject], list[ObjectDraw]] | None = None
    """The draws made with the layer, of the objects it was made with, in their order (not yet in `objects`,
    whose look-ups hash every object: a moving camera's layer serves one frame)."""


def _paint_markers(image: np.ndarray, camera: PinholeCamera, markers: Sequence[Marker], projected: ProjectedBatch,
                   first_row: int) -> None:
    """`painter.draw_marker` of each marker (corners from batch row `first_row` on), skipping at once
    those behind the camera or off the image."""
    if not markers:
        return
    rows = slice(first_row, first_row + 4 * len(markers))
    front = projected.in_front[rows].reshape(-1, 4).all(axis=1).tolist()
    px = projected.pixels_of_vertices[rows].reshape(-1, 4, 2)
    with np.errstate(invalid="ignore"):  # markers behind the camera: nan, skipped
        low, high = np.floor(px.min(axis=1) - 2).tolist(), np.ceil(px.max(axis=1) + 2).tolist()
    for k, marker in enumerate(markers):
        if front[k] and high[k][0] > 0 and high[k][1] > 0 and low[k][0] < camera.width and low[k][1] < camera.height:
            warp_marker(image, camera, marker, px[k])


def _box_draws(scene: StaticScene, boxes: Sequence[Sequence[BoxPolygon]], faces_facing: list[bool],
               projected: ProjectedBatch, shows: list[bool], shading: bool) -> tuple[list[list[FixedOp]], BoxBounds]:
    """Each box's ops that touch the image, and the bounds of all its ops (`boxes`: each box's polygons in
    the batch; none for a box that lies off the image: no ops, and bounds nobody asks for)."""
    ops: list[list[FixedOp]] = []
    parts: list[list[Bounds | None]] = []
    known: list[Bounds | None] = []
    later: list[list[int]] = []
    found, deferred = projected.bounds, projected.deferred
    for entries in boxes:
        turned = [(i, colours) for i, face, colours in entries if faces_facing[face]]
        box_ops = [(projected.fixed(i), colours[shading]) for i, colours in turned if shows[i]]
        ops.append(box_ops)
        if not box_ops:  # nothing to redraw: its bounds are never asked for
            parts.append([])
            known.append(None)
            later.append([])
            continue
        part = [found[i] for i, _ in turned]
        parts.append(part)
        known.append(grown(part))
        later.append([i for i, _ in turned if i in deferred] if deferred else [])
    named = scene.named
    return [ops[k] for k in named], BoxBounds([parts[k] for k in named], [known[k] for k in named],
                                              [later[k] for k in named], projected if deferred else None)


def _table_layer(scene: StaticScene, projected: ProjectedBatch, shows: list[bool], camera: PinholeCamera) -> np.ndarray:
    """The floor and the table: the plain table colour when the table covers the image."""
    if projected.bounds[0] is not None and covers_image(projected.pixels(0), camera):
        return plain_image(camera, scene.table_colour)
    image = floor_image(camera, scene.floor_colour)
    if shows[0]:
        fill_fixed(image, [(projected.fixed(0), scene.table_colour)])
    return image


def _kept(scene: StaticScene, pose: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    """(groups,) bool: the scene's groups that may show in the image (the table always)."""
    planes = frustum(camera)
    if planes is None:
        return np.ones(len(scene.group_polygons), bool)
    keep = ~beyond(pose, scene.group_centres, scene.group_limits, planes)
    keep[0] = True
    return keep


def static_layer(scene: StaticScene, pose: np.ndarray, camera: PinholeCamera, shading: bool,
                 objects: Sequence[SceneObject] = ()) -> StaticLayer:
    """Paint the floor, the table layer (table, quiet zones, markers, flat items) and the boxes, farthest
    first, as the reference renderer does before any object; the layer keeps the draws of `objects` at
    this pose, projected in the same pass as the scene. The groups of the scene that lie wholly off the
    image are not projected: they would paint nothing, and a box's bounds are asked for only when it has
    ops."""
    faces_facing = facing(pose, scene.normals, scene.face_points)
    kept = plan(scene, _kept(scene, pose, camera))
    wanted = np.append(faces_facing, True)[kept.face_of]  # not the faces turned away, nor their holes
    polygons = object_polygons(pose, objects) if objects else None
    if polygons is not None:
        points = np.concatenate((kept.points[:kept.end], *polygons.parts, kept.points[kept.end:]))
        layout, deferrable = kept.with_objects(polygons.set.sizes)
        batch = PolygonBatch(points, *layout)
        wanted = np.concatenate((wanted, polygons.wanted))
    else:
        batch = PolygonBatch.laid_out(kept.points, kept.sizes)
        deferrable = kept.deferrable
    projected = project_batch(pose, camera, batch, wanted=wanted, deferrable=deferrable, margin_px=_DEFER_MARGIN_PX)
    shows = shown(projected.corners, camera)
    image = _table_layer(scene, projected, shows, camera)
    white = kept.white
    fill_fixed(image, [(projected.fixed(i), white) for i in kept.quiet if shows[i]])
    _paint_markers(image, camera, kept.markers, projected, batch.edges[-1])
    fill_fixed(image, [(projected.fixed(i), colour) for i, colour in kept.flat if shows[i]])
    ops, bounds = _box_draws(scene, kept.boxes, faces_facing.tolist(), projected, shows, shading)
    box_distances = distances(pose, scene.centres)
    for i in sorted(range(len(box_distances)), key=box_distances.__getitem__, reverse=True):
        fill_fixed(image, ops[i])
    layer = StaticLayer(image, ops, bounds, box_distances)
    if polygons is not None:
        layer.made = (objects, draws_of(polygons, projected, kept.polygons, pose, camera, shading, shows))
    return layer
