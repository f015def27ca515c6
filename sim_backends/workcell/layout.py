"""The work cell as data: table, objects, boxes with their holes, Pan's targets, distractors, markers.

World frame: the arm's base at the origin, z up, z = 0 on the table's surface; metres, radians.
Tsai et al.'s scene (Figs. 1-2): objects of four colours x {sphere, cube} on the table, and boxes
with a round hole on an inclined face and a square hole on top, each box the colour of the
objects it takes. Pan et al.'s scene (Fig. 8/10): planar targets (triangle, circle, cross,
rectangle) with "interference" (a cable, the table's edges, stray clutter).

An object's (x, y, z) is the point under its centre at its bottom: on the table z = 0, which is
also its grasp point at Tsai's Z_pick = 0 (Remark 2), as in the point world. Hole centres lie at
the placing depths (0.27 m round, 0.35 m square by default). Cells load from TOML
(`load_workcell`), dump back (`dump_workcell`) and come seeded at random (`random_workcell`).
"""

from __future__ import annotations

import math
import struct
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, Self

import numpy as np
import tomlkit
from pydantic import AfterValidator, Field, PositiveFloat, Strict, ValidationError, field_validator, model_validator

from sim_backends.config_schema import Pair, Schema, bad_value, error_line
from sim_backends.point_world import PointHole, PointObject, PointWorld

ObjectKind = Literal["sphere", "cube"]
TargetShape = Literal["triangle", "circle", "cross", "rectangle"]
COLOURS: tuple[str, ...] = ("red", "green", "blue", "yellow")
TARGET_SHAPES: tuple[str, ...] = ("triangle", "circle", "cross", "rectangle")
TARGET_COLOURS: dict[str, str] = {"triangle": "red", "circle": "green", "cross": "blue", "rectangle": "yellow"}
"""The paint of each of Pan's targets (one colour per shape, what S-FRA's eq. 12 expects)."""

PALETTE: dict[str, tuple[int, int, int]] = {
    "red": (40, 40, 210),
    "green": (60, 170, 40),
    "blue": (200, 90, 30),
    "yellow": (40, 210, 230),
    "orange": (30, 130, 245),
    "purple": (150, 50, 130),
    "cyan": (210, 200, 40),
    "white": (245, 245, 245),
    "black": (20, 20, 20),
    "cable": (35, 35, 40),
    "hole": (22, 22, 22),
    "table": (170, 190, 205),
    "floor": (70, 70, 70),
}
"""Colour names -> BGR (uint8) used by the renderer."""

WORKSPACE_RADII: tuple[float, float] = (0.18, 0.35)
"""Reachable distance [m] from the base of every object and hole centre."""
OBJECT_MIN_X: float = 0.1
"""Objects lie on the table side x > 0.1 m."""


class WorkCellError(ValueError):
    """A work-cell file or description is wrong: the message names the file, the key and the problem."""


@dataclass(frozen=True)
class Table:
    """The table's rectangle [m] (centre, size along x and y) and colour; z = 0 is its surface."""

    centre: tuple[float, float] = (0.25, 0.0)
    size: tuple[float, float] = (0.8, 1.0)
    colour: str = "table"
    floor_colour: str = "floor"

    def corners(self) -> np.ndarray:
        """The four corners (4, 3) on z = 0."""
        (x, y), (sx, sy) = self.centre, self.size
        return np.array([[x - sx / 2, y - sy / 2, 0.0], [x + sx / 2, y - sy / 2, 0.0],
                         [x + sx / 2, y + sy / 2, 0.0], [x - sx / 2, y + sy / 2, 0.0]])


@dataclass(frozen=True)
class SceneObject:
    """A sphere (size = diameter) or a cube (size = edge, yaw = edge direction) at (x, y, z) [m]."""

    name: str
    kind: ObjectKind
    colour: str
    position: tuple[float, float, float]
    size: float = 0.035
    yaw: float = 0.0

    @property
    def visible_height(self) -> float:
        """Height above `position` of what a camera sees of it: cube top face, sphere centre [m]."""
        return self.size if self.kind == "cube" else self.size / 2


@dataclass(frozen=True)
class Box:
    """A box: a block (square footprint `width`, top at `height` with the square hole) and, on its
    local +x side, a wedge whose face inclined at `incline` [rad] carries the round hole at height
    `round_hole_z`. Local frame: origin at the block's footprint centre, x along `yaw`.
    """

    name: str
    colour: str
    position: tuple[float, float]
    yaw: float = 0.0
    width: float = 0.08
    height: float = 0.35
    round_hole_z: float = 0.27
    wedge_run: float = 0.06
    incline: float = math.pi / 4
    square_hole_side: float = 0.045
    round_hole_radius: float = 0.025

    @property
    def wedge_heights(self) -> tuple[float, float]:
        """Height [m] of the inclined face where it meets the block and at its outer edge."""
        half_drop = 0.5 * self.wedge_run * math.tan(self.incline)
        return self.round_hole_z + half_drop, self.round_hole_z - half_drop

    def to_world(self, local: np.ndarray) -> np.ndarray:
        """World points (N, 3) of box-local points (N, 3)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return np.asarray(local, dtype=float).reshape(-1, 3) @ rot.T + np.array([*self.position, 0.0])

    def square_hole_centre(self) -> np.ndarray:
        """World centre [m] of the square hole (top face)."""
        return self.to_world(np.array([0.0, 0.0, self.height]))[0]

    def round_hole_centre(self) -> np.ndarray:
        """World centre [m] of the round hole (middle of the inclined face)."""
        return self.to_world(np.array([self.width / 2 + self.wedge_run / 2, 0.0, self.round_hole_z]))[0]

    def round_hole_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """Two orthonormal world directions spanning the inclined face (down-slope, across)."""
        down = self.to_world(np.array([math.cos(self.incline), 0.0, -math.sin(self.incline)]))[0]
        across = self.to_world(np.array([0.0, 1.0, 0.0]))[0]
        origin = np.array([*self.position, 0.0])
        return down - origin, across - origin

    def footprint(self) -> np.ndarray:
        """Corners (4, 2) of the footprint, block and wedge."""
        w, r = self.width / 2, self.wedge_run
        local = np.array([[-w, -w, 0.0], [w + r, -w, 0.0], [w + r, w, 0.0], [-w, w, 0.0]])
        return self.to_world(local)[:, :2]


@dataclass(frozen=True)
class Target:
    """A planar target on the table (Pan et al.): shape, colour, centre [m], size [m], yaw [rad]."""

    name: str
    shape: TargetShape
    colour: str
    position: tuple[float, float]
    size: float = 0.03
    yaw: float = 0.0

    def outline(self, samples: int = 96) -> np.ndarray:
        """Outline (N, 2) [m] on the table; `size` is the side, circle diameter or cross span."""
        h = self.size / 2
        if self.shape == "circle":
            t = np.linspace(0.0, 2 * math.pi, samples, endpoint=False)
            local = h * np.stack([np.cos(t), np.sin(t)], axis=1)
        elif self.shape == "triangle":
            t = np.array([90.0, 210.0, 330.0]) * math.pi / 180
            local = (self.size / math.sqrt(3)) * np.stack([np.cos(t), np.sin(t)], axis=1)
        elif self.shape == "rectangle":
            local = np.array([[-h, -0.65 * h], [h, -0.65 * h], [h, 0.65 * h], [-h, 0.65 * h]])
        else:
            a = h / 3
            local = np.array([[a, a], [a, h], [-a, h], [-a, a], [-h, a], [-h, -a],
                              [-a, -a], [-a, -h], [a, -h], [a, -a], [h, -a], [h, a]])
        return _place(local, self.position, self.yaw)


@dataclass(frozen=True)
class Cable:
    """A cable lying on the table: a dark polyline of `width` [m] through `points` [m]."""

    points: tuple[tuple[float, float], ...]
    width: float = 0.008
    colour: str = "cable"


@dataclass(frozen=True)
class Clutter:
    """A stray coloured blob on the table: a polygon (points [m]) of no target shape."""

    name: str
    colour: str
    points: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Marker:
    """An ArUco marker (DICT_4X4_50) flat on the table: id, centre [m], side [m] (black border
    included), yaw [rad], with a white quiet zone `margin` [m] around it."""

    id: int
    position: tuple[float, float]
    side: float = 0.05
    yaw: float = 0.0
    margin: float = 0.012

    def corners(self, grow: float = 0.0) -> np.ndarray:
        """Table corners (4, 2) in ArUco's order (marker image top-left, top-right, bottom-right,
        bottom-left); the marker image's right points along yaw + 90 deg, its down along yaw, so
        at yaw 0 it reads upright in the overhead image."""
        h = self.side / 2 + grow
        local = np.array([[-h, -h], [-h, h], [h, h], [h, -h]])  # (down, right) -> (x, y)
        return _place(local, self.position, self.yaw)


def _place(local: np.ndarray, position: Sequence[float], yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.asarray(local, dtype=float) @ np.array([[c, s], [-s, c]]) + np.asarray(position[:2], dtype=float)


DEFAULT_MARKERS: tuple[Marker, ...] = (
    Marker(0, (0.0, -0.42)), Marker(1, (0.0, 0.42)), Marker(2, (0.55, 0.42)), Marker(3, (0.55, -0.42)),
)
"""Four markers at known table positions inside the overhead camera's view, outside the workspace."""


@dataclass(frozen=True)
class WorkCell:
    """Everything on the table."""

    table: Table = field(default_factory=Table)
    objects: tuple[SceneObject, ...] = ()
    boxes: tuple[Box, ...] = ()
    targets: tuple[Target, ...] = ()
    cables: tuple[Cable, ...] = ()
    clutter: tuple[Clutter, ...] = ()
    markers: tuple[Marker, ...] = DEFAULT_MARKERS

    def static_key(self) -> tuple[Any, ...]:
        """Hashable key of everything that never moves (for caching pre-rendered layers)."""
        return (self.table, self.boxes, self.targets, self.cables, self.clutter, self.markers)

    def marker_corners(self) -> dict[int, np.ndarray]:
        """Marker id -> table corners (4, 2) [m] in ArUco's corner order (for calibration)."""
        return {m.id: m.corners() for m in self.markers}

    def hole_names(self) -> list[str]:
        """Names of every hole: `<box>_round` and `<box>_square`."""
        return [f"{b.name}_{kind}" for b in self.boxes for kind in ("round", "square")]

    def to_point_world(self, hole_tolerance: float = 0.012, **kwargs: Any) -> PointWorld:
        """The point world of this cell (objects, holes with colours) for the grasp/placement judge."""
        objects = [PointObject(o.name, o.kind, np.array(o.position, dtype=float), o.yaw, colour=o.colour)
                   for o in self.objects]
        holes: list[PointHole] = []
        for b in self.boxes:
            holes.append(PointHole(f"{b.name}_round", "round", b.round_hole_centre(), b.yaw, hole_tolerance, b.colour))
            holes.append(PointHole(f"{b.name}_square", "square", b.square_hole_centre(), b.yaw, hole_tolerance,
                                   b.colour))
        return PointWorld(objects, holes, **kwargs)

    def with_point_world(self, world: PointWorld) -> WorkCell:
        """This cell with the objects moved to where the point world has them (held ones too). An object
        already there (the same float bits) is kept as it is, and the cell itself when none moved: a
        renderer's caches know them at once."""
        where = {o.name: o for o in world.objects}
        moved = []
        for o in self.objects:
            p = where.get(o.name)
            if p is None:
                moved.append(o)
                continue
            position, yaw = tuple(float(v) for v in p.position[:3]), float(p.yaw)
            moved.append(o if _same_floats((*o.position, o.yaw), (*position, yaw)) else
                         replace(o, position=position, yaw=yaw))
        if all(a is b for a, b in zip(moved, self.objects, strict=True)):
            return self
        return replace(self, objects=tuple(moved))


def _same_floats(a: tuple[Any, ...], b: tuple[float, ...]) -> bool:
    """Whether `a` holds floats with exactly the bits of `b` (-0.0 is not 0.0)."""
    return len(a) == len(b) and all(type(v) is float for v in a) and struct.pack(f"<{len(a)}d", *a) == struct.pack(
        f"<{len(b)}d", *b)


# --- default and random cells -------------------------------------------------------------------

def _polar(r: float, deg: float) -> tuple[float, float]:
    return (round(r * math.cos(math.radians(deg)), 4), round(r * math.sin(math.radians(deg)), 4))


def default_workcell() -> WorkCell:
    """Tsai et al.'s scene: 8 objects (4 colours x sphere, cube) and 4 boxes, inside the workspace.

    The boxes stand in a row across x = 0.31 m, inclined faces towards the arm, so that from the
    overhead camera (above (0.25, 0)) they lean away from the objects, which lie in front of them.
    No object lies next to the box of its own colour: seen from above, the two would merge into one blob.
    """
    boxes = tuple(Box(f"{c}_box", c, (0.31, y), yaw=math.pi)
                  for c, y in zip(COLOURS, (-0.15, -0.05, 0.05, 0.15), strict=True))
    spots = {"red_sphere": (0.115, 0.14), "green_cube": (0.165, 0.18), "blue_sphere": (0.115, 0.22),
             "yellow_cube": (0.165, -0.18), "yellow_sphere": (0.115, -0.14), "blue_cube": (0.165, 0.26),
             "green_sphere": (0.115, -0.22), "red_cube": (0.165, -0.26)}
    yaws = {"green_cube": 0.15, "yellow_cube": 0.45, "blue_cube": -0.3, "red_cube": 0.0}
    objects = tuple(SceneObject(name, kind, colour, (*spots[name], 0.0), 0.035, yaws.get(name, 0.0))  # type: ignore[arg-type]
                    for kind in ("sphere", "cube") for colour in COLOURS if (name := f"{colour}_{kind}"))
    return WorkCell(objects=objects, boxes=boxes)


TASK_SPOT_JITTER = 0.005
"""How far [m] `random_task_cell` moves each object from its spot, at most, in x and in y."""
TASK_MAX_YAW = math.radians(30.0)
"""The largest cube yaw [rad] `random_task_cell` draws, either way."""


def random_task_cell(seed: int, *, jitter: float = TASK_SPOT_JITTER, max_yaw: float = TASK_MAX_YAW) -> WorkCell:
    """A seeded random pick-and-place cell (`workcell = "random"`): Tsai's scene (`default_workcell`) with
    each object moved from its spot by up to `jitter` [m] in x and y and each cube at a random yaw within
    `max_yaw` either way.

    The spots stay near the ones the task's views are known to keep clear: every marker, object and hole in
    view of the overhead camera, no object in front of the box row (from above it hides or splits a square
    hole's face) or next to the box of its own colour (the two would merge into one blob). The overhead
    detector is sensitive here: of seeds 0-39, with these defaults 34 layouts are planned (the rest lose a
    cube at its drawn yaw, mostly the red one in the image corner), with 10 mm and 30 deg 16, dealing the
    objects to other spots or scattering them fewer still; `random_workcell`'s cells, made for the shape
    dataset, keep none of it (0 of 40). A layout the overhead camera cannot plan stops its run with the
    object or hole it did not find (a campaign's row says which)."""
    rng = np.random.default_rng(seed)
    base = default_workcell()
    objects = []
    for o in base.objects:
        dx, dy = rng.uniform(-jitter, jitter, 2)
        yaw = round(float(rng.uniform(-max_yaw, max_yaw)), 4) if o.kind == "cube" else 0.0
        x, y = o.position[0] + dx, o.position[1] + dy
        objects.append(replace(o, position=(round(float(x), 4), round(float(y), 4), 0.0), yaw=yaw))
    return WorkCell(objects=tuple(objects), boxes=base.boxes)


def pan_workcell(interference: bool = False) -> WorkCell:
    """Pan et al.'s scene: four planar targets near (0.30, 0); with `interference` a cable, the table's
    far edge in view (a shorter table) and stray clutter blobs."""
    spots = {"triangle": (0.27, -0.035), "circle": (0.27, 0.035), "cross": (0.33, -0.035), "rectangle": (0.33, 0.035)}
    targets = tuple(Target(f"{TARGET_COLOURS[s]}_{s}", s, TARGET_COLOURS[s], p, 0.03)  # type: ignore[arg-type]
                    for s, p in spots.items())
    if not interference:
        return WorkCell(targets=targets)
    table = Table(centre=(0.20, 0.0), size=(0.7, 1.0))
    cable = Cable(((0.22, -0.2), (0.25, -0.08), (0.30, 0.0), (0.37, 0.06), (0.40, 0.2)))
    clutter = (Clutter("orange_blob", "orange", ((0.36, -0.10), (0.385, -0.11), (0.39, -0.085), (0.37, -0.075))),
               Clutter("purple_blob", "purple", ((0.22, 0.08), (0.245, 0.07), (0.25, 0.095), (0.235, 0.11),
                                                 (0.215, 0.1))))
    markers = (*DEFAULT_MARKERS[:2], Marker(2, (0.47, 0.42)), Marker(3, (0.47, -0.42)))
    return WorkCell(table=table, targets=targets, cables=(cable,), clutter=clutter, markers=markers)


def _footprints(cell: WorkCell, clearance_markers: bool = True) -> list[tuple[str, np.ndarray]]:
    items: list[tuple[str, np.ndarray]] = []
    for o in cell.objects:
        h = o.size / 2
        items.append((o.name, _place(np.array([[-h, -h], [h, -h], [h, h], [-h, h]]), o.position, o.yaw)))
    items += [(b.name, b.footprint()) for b in cell.boxes]
    items += [(t.name, t.outline(16)) for t in cell.targets]
    items += [(c.name, np.array(c.points)) for c in cell.clutter]
    if clearance_markers:
        items += [(f"marker{m.id}", m.corners(m.margin)) for m in cell.markers]
    return items


def _gap(a: np.ndarray, b: np.ndarray) -> float:
    """A lower bound on the distance between two convex polygons (separating-axis test)."""
    best = -math.inf
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        pa, pb = a @ normals.T, b @ normals.T
        gaps = np.maximum(pb.min(axis=0) - pa.max(axis=0), pa.min(axis=0) - pb.max(axis=0))
        best = max(best, float(gaps.max()))
    return best


def layout_problems(cell: WorkCell, clearance: float = 0.005) -> list[str]:
    """What is wrong with a layout: overlaps, objects or holes out of reach, things off the table."""
    problems = []
    items = _footprints(cell)
    for i, (na, pa) in enumerate(items):
        for nb, pb in items[i + 1:]:
            if _gap(_convex(pa), _convex(pb)) < clearance:
                problems.append(f"{na} overlaps {nb}")
    rmin, rmax = WORKSPACE_RADII
    for o in cell.objects:
        r = math.hypot(*o.position[:2])
        if not rmin <= r <= rmax or o.position[0] <= OBJECT_MIN_X:
            problems.append(f"{o.name} at r = {r:.3f} m, x = {o.position[0]:.3f} m is outside the workspace")
    for b in cell.boxes:
        for kind, c in (("round", b.round_hole_centre()), ("square", b.square_hole_centre())):
            r = math.hypot(c[0], c[1])
            if not rmin <= r <= rmax:
                problems.append(f"{b.name}_{kind} at r = {r:.3f} m is out of reach")
    corners = cell.table.corners()[:, :2]
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    for name, poly in items:
        if np.any(poly < lo) or np.any(poly > hi):
            problems.append(f"{name} hangs off the table")
    return problems


def _convex(points: np.ndarray) -> np.ndarray:
    import cv2

    hull = cv2.convexHull(points.astype(np.float32)).reshape(-1, 2)
    return hull.astype(float)


def random_workcell(seed: int, *, colours: Sequence[str] = COLOURS, kinds: Sequence[str] = ("sphere", "cube"),
                    boxes: bool = True, targets: bool = False, cables: int = 0, clutter: int = 0,
                    size_range: tuple[float, float] = (0.03, 0.04), clearance: float = 0.01,
                    max_tries: int = 2000) -> WorkCell:
    """A seeded random cell: one object per colour x kind, one box per colour (holes within reach),
    optional Pan targets, cables and clutter, nothing overlapping (`clearance` [m] apart). Made for the
    shape dataset: its boxes may hide markers and objects from the overhead camera (`random_task_cell`
    is the pick-and-place one)."""
    rng = np.random.default_rng(seed)
    rmin, rmax = WORKSPACE_RADII
    cell = WorkCell()
    placed = _footprints(cell)

    def fits(poly: np.ndarray) -> bool:
        lo, hi = cell.table.corners()[:, :2].min(axis=0), cell.table.corners()[:, :2].max(axis=0)
        if np.any(poly < lo) or np.any(poly > hi):
            return False
        return all(_gap(_convex(poly), _convex(other)) >= clearance for _, other in placed)

    def place(what: str, make: Any) -> Any:
        for _ in range(max_tries):
            item, poly = make()
            if item is not None and fits(poly):
                placed.append((what, poly))
                return item
        raise WorkCellError(f"random_workcell(seed={seed}): no room left for {what} after {max_tries} tries")

    def in_reach(p: np.ndarray) -> bool:
        return rmin <= math.hypot(p[0], p[1]) <= rmax

    def make_box(colour: str) -> Any:
        deg = rng.uniform(-80.0, 80.0)
        box = Box(f"{colour}_box", colour, _polar(rng.uniform(0.27, 0.36), deg),
                  yaw=float(math.radians(deg) + math.pi + rng.uniform(-0.4, 0.4)))
        if not (in_reach(box.round_hole_centre()) and in_reach(box.square_hole_centre())):
            return None, None
        return box, box.footprint()

    def make_object(colour: str, kind: str) -> Any:
        r, deg = rng.uniform(rmin, rmax), rng.uniform(-75.0, 75.0)
        x, y = _polar(r, deg)
        if x <= OBJECT_MIN_X:
            return None, None
        obj = SceneObject(f"{colour}_{kind}", kind, colour, (x, y, 0.0), round(float(rng.uniform(*size_range)), 4),  # type: ignore[arg-type]
                          yaw=round(float(rng.uniform(-math.pi / 4, math.pi / 4)), 4) if kind == "cube" else 0.0)
        h = obj.size / 2
        return obj, _place(np.array([[-h, -h], [h, -h], [h, h], [-h, h]]), obj.position, obj.yaw)

    def make_target(shape: str, colour: str) -> Any:
        r, deg = rng.uniform(rmin, rmax), rng.uniform(-75.0, 75.0)
        t = Target(f"{colour}_{shape}", shape, colour, _polar(r, deg), 0.03,  # type: ignore[arg-type]
                   round(float(rng.uniform(-math.pi, math.pi)), 4))
        return t, t.outline(16)

    def make_clutter(i: int) -> Any:
        centre = np.array(_polar(rng.uniform(0.12, 0.42), rng.uniform(-80.0, 80.0)))
        n = int(rng.integers(5, 8))
        angles = np.sort(rng.uniform(0, 2 * math.pi, n))
        radii = rng.uniform(0.008, 0.02, n)
        pts = centre + np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
        colour = ("orange", "purple", "cyan", "white")[i % 4]
        blob = Clutter(f"clutter{i}", colour, tuple((round(float(a), 4), round(float(b), 4)) for a, b in pts))
        return blob, np.array(blob.points)

    box_list = tuple(place(f"{c}_box", lambda c=c: make_box(c)) for c in colours) if boxes else ()
    objects = tuple(place(f"{c}_{k}", lambda c=c, k=k: make_object(c, k)) for k in kinds for c in colours)
    target_list: tuple[Target, ...] = ()
    if targets:
        target_list = tuple(place(f"{c}_{s}", lambda s=s, c=c: make_target(s, c)) for s, c in TARGET_COLOURS.items())
    blobs = tuple(place(f"clutter{i}", lambda i=i: make_clutter(i)) for i in range(clutter))
    cable_list = []
    for _ in range(cables):
        start = np.array(_polar(rng.uniform(0.1, 0.45), rng.uniform(-85, 85)))
        heading = rng.uniform(-math.pi, math.pi)
        pts = [start]
        for _ in range(5):
            heading += rng.uniform(-0.6, 0.6)
            pts.append(pts[-1] + 0.06 * np.array([math.cos(heading), math.sin(heading)]))
        cable_list.append(Cable(tuple((round(float(a), 4), round(float(b), 4)) for a, b in pts)))
    return WorkCell(objects=objects, boxes=box_list, targets=target_list, cables=tuple(cable_list), clutter=blobs)


# --- TOML ---------------------------------------------------------------------------------------

def _palette_colour(name: str) -> str:
    if name not in PALETTE:
        raise ValueError(f"a colour of the palette ({', '.join(PALETTE)})")
    return name


Colour = Annotated[str, AfterValidator(_palette_colour)]
"""A colour name of the renderer's PALETTE."""


class _Item(Schema):
    """A work-cell item's table; `build()` makes the dataclass it describes (defaults are the dataclass's)."""

    kind_of: ClassVar[type]

    def build(self) -> Any:
        return self.kind_of(**{k: tuple(v) if isinstance(v, list) else v for k, v in self})


class _TableItem(_Item):
    """[table]: the table's rectangle [m] and colours."""

    kind_of = Table
    centre: Pair = Table.centre
    size: Annotated[tuple[PositiveFloat, PositiveFloat], Strict(False)] = Table.size
    colour: Colour = Table.colour
    floor_colour: Colour = Table.floor_colour


class _ObjectItem(_Item):
    """[[objects]]: a sphere or cube [m, rad]."""

    kind_of = SceneObject
    name: str
    kind: ObjectKind
    colour: Colour
    position: Annotated[tuple[float, float, float], Strict(False)]
    """[x, y, z] or [x, y] on the table (z = 0)."""
    size: float = Field(SceneObject.size, gt=0)
    yaw: float = SceneObject.yaw

    @field_validator("position", mode="before")
    @classmethod
    def _on_the_table(cls, value: Any) -> Any:
        return [*value, 0.0] if isinstance(value, list) and len(value) == 2 else value


class _BoxItem(_Item):
    """[[boxes]]: a box with its two holes [m, rad]; the inclined face lies between the table and the top."""

    kind_of = Box
    name: str
    colour: Colour
    position: Pair
    yaw: float = Box.yaw
    width: float = Field(Box.width, gt=0)
    height: float = Field(Box.height, gt=0)
    round_hole_z: float = Box.round_hole_z
    wedge_run: float = Field(Box.wedge_run, gt=0)
    incline: float = Box.incline
    square_hole_side: float = Field(Box.square_hole_side, gt=0)
    round_hole_radius: float = Field(Box.round_hole_radius, gt=0)

    @model_validator(mode="after")
    def _inclined_face(self) -> Self:
        hi, lo = self.build().wedge_heights
        face = f"the inclined face ({lo:.3f}..{hi:.3f} m)"
        if not lo < hi:
            raise bad_value("an incline between 0 and pi/2 rad", self.incline, "incline")
        if not lo > 0.0:
            raise bad_value(f"a round hole high enough that {face} stays above the table", self.round_hole_z,
                            "round_hole_z")
        if not hi <= self.height:
            raise bad_value(f"a box top at or above {face}", self.height, "height")
        return self


class _TargetItem(_Item):
    """[[targets]]: a planar target [m, rad]."""

    kind_of = Target
    name: str
    shape: TargetShape
    colour: Colour
    position: Pair
    size: float = Field(Target.size, gt=0)
    yaw: float = Target.yaw


class _CableItem(_Item):
    """[[cables]]: a cable's polyline [m]."""

    kind_of = Cable
    points: list[Pair] = Field(min_length=2)
    width: float = Field(Cable.width, gt=0)
    colour: Colour = Cable.colour


class _ClutterItem(_Item):
    """[[clutter]]: a stray blob's polygon [m]."""

    kind_of = Clutter
    name: str
    colour: Colour
    points: list[Pair] = Field(min_length=2)


class _MarkerItem(_Item):
    """[[markers]]: an ArUco marker [m, rad] (all of them replace DEFAULT_MARKERS)."""

    kind_of = Marker
    id: int = Field(ge=0, le=49)
    """An ArUco DICT_4X4_50 id."""
    position: Pair
    side: float = Field(Marker.side, gt=0)
    yaw: float = Marker.yaw
    margin: float = Marker.margin


class _CellFile(Schema):
    """A work-cell file: [table] and the arrays of tables [[objects]], [[boxes]], ... (see `dump_workcell`)."""

    table: _TableItem | None = None
    objects: list[_ObjectItem] = Field(default_factory=list)
    boxes: list[_BoxItem] = Field(default_factory=list)
    targets: list[_TargetItem] = Field(default_factory=list)
    cables: list[_CableItem] = Field(default_factory=list)
    clutter: list[_ClutterItem] = Field(default_factory=list)
    markers: list[_MarkerItem] | None = None
    """None: DEFAULT_MARKERS."""

    @model_validator(mode="after")
    def _unique(self) -> Self:
        names: set[str] = set()
        for section in ("objects", "boxes", "targets"):
            for i, item in enumerate(getattr(self, section)):
                if item.name in names:
                    raise bad_value("a name no other object, box or target has", item.name, section, i, "name")
                names.add(item.name)
        ids = [m.id for m in self.markers or ()]
        for i, marker_id in enumerate(ids):
            if marker_id in ids[:i]:
                raise bad_value("an id no other marker has", marker_id, "markers", i, "id")
        return self

    def build(self) -> WorkCell:
        given = {name: value for name, value in self if value is not None}
        return WorkCell(**{name: value.build() if name == "table" else tuple(item.build() for item in value)
                           for name, value in given.items()})


_SECTIONS: tuple[str, ...] = ("objects", "boxes", "targets", "cables", "clutter", "markers")
"""The arrays of tables of a work-cell file, in file order (after [table])."""


def parse_workcell(data: Mapping[str, Any], source: str = "<workcell>") -> WorkCell:
    """A work cell from parsed TOML data; errors are one line naming `source`, the key and what was expected."""
    try:
        return _CellFile.model_validate(data).build()
    except ValidationError as exc:
        raise WorkCellError(error_line(exc, source)) from None


def load_workcell(path: str | Path) -> WorkCell:
    """Load a work cell from a TOML file (see `dump_workcell` for the format)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise WorkCellError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise WorkCellError(f"{path}: not valid TOML ({exc})") from None
    return parse_workcell(data, str(path))


def dump_workcell(cell: WorkCell) -> str:
    """The cell as TOML text that `load_workcell` reads back to an equal cell."""
    doc = tomlkit.document()
    doc["table"] = asdict(cell.table)
    for section in _SECTIONS:
        items = getattr(cell, section)
        if items:
            tables = tomlkit.aot()
            for item in items:
                tables.append(asdict(item))
            doc.add(tomlkit.nl())
            doc[section] = tables
    return tomlkit.dumps(doc)
