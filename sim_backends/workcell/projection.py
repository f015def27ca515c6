"""Pinhole projection of planar world polygons to pixel outlines, one at a time or many in one numpy pass.

`project_polygon` is the per-polygon reference: near-plane clip, guard-band clip, edge subdivision
when the camera distorts. `project_batch` projects a `PolygonBatch` (every polygon of a frame in one
vertex array) with one matrix product and a handful of array operations, subdividing all the edges
at once; the few polygons that need a clip are clipped one by one on Python floats. Every step does
the reference's floating-point operations in the reference's order, so every outline is
bit-identical to `project_polygon`'s (the BLAS product of a row does not depend on the rows around
it; elementwise operations do not depend on the array's shape). Clips whose outcome is known without
them are not made: a polygon wholly past the guard band is empty, and one wholly off the image can
wait until its bounds are asked for (`ProjectedBatch.late_bounds`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim_backends.pinhole import PinholeCamera

SHIFT = 8
"""Fractional bits of the fixed-point vertices handed to OpenCV."""
SCALE = float(1 << SHIFT)
NEAR = 1e-3
"""Near plane [m]: polygons are clipped to camera depth >= NEAR."""
GUARD_PX = 64.0
"""Clip band [px] around the image when the camera distorts (the radial model is valid near the image)."""
FAR_GUARD_PX = 20000.0
"""Clip band [px] without distortion: only keeps fixed-point vertices in range; OpenCV clips the rest."""
_EMPTY = np.empty((0, 2))


def to_fixed(pixels: np.ndarray) -> np.ndarray:
    """Fixed-point vertices (int32, SHIFT fractional bits, C order) of pixels, as `np.round(pixels * SCALE)`
    gives them (round half to even, which is `np.rint`), with one temporary rounded in place."""
    scaled = np.multiply(pixels, SCALE)
    np.rint(scaled, out=scaled)
    return scaled.astype(np.int32, order="C")


def _clip_near(pc: np.ndarray) -> np.ndarray:
    inside = pc[:, 2] >= NEAR
    if inside.all():
        return pc
    out = []
    n = len(pc)
    for i in range(n):
        a, b = pc[i], pc[(i + 1) % n]
        if a[2] >= NEAR:
            out.append(a)
        if (a[2] >= NEAR) != (b[2] >= NEAR):
            t = (NEAR - a[2]) / (b[2] - a[2])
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


@functools.lru_cache(maxsize=16)
def guard_box(camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Normalised image bounds (lo, hi) of the clip band around the image."""
    f = np.array([camera.fx, camera.fy])
    c = np.array([camera.cx, camera.cy])
    guard = GUARD_PX if camera.distorted else FAR_GUARD_PX
    return (-guard - c) / f, (np.array([camera.width, camera.height]) + guard - c) / f


def _camera_polygon_to_pixels(pc: np.ndarray, camera: PinholeCamera, step_px: float) -> np.ndarray:
    """`project_polygon` after the change to camera coordinates: clip, subdivide, distort."""
    pc = _clip_near(pc)
    if len(pc) < 3:
        return _EMPTY
    xy = pc[:, :2] / pc[:, 2:3]
    lo, hi = guard_box(camera)
    if (xy < lo).any() or (xy > hi).any():
        xy = _clip_rect(xy, lo, hi)
        if len(xy) < 3:
            return _EMPTY
    if camera.distorted:
        xy = _subdivide(xy, step_px / camera.fx)
    return camera.normalised_to_pixels(xy)


def project_polygon(pose: np.ndarray, camera: PinholeCamera, points: np.ndarray, step_px: float = 6.0) -> np.ndarray:
    """Pixel outline (N, 2) of a planar world polygon (M, 3), clipped to the near plane and a guard band
    around the image; straight edges are subdivided every `step_px` when the camera distorts."""
    pc = (np.asarray(points, dtype=float) - pose[:3, 3]) @ pose[:3, :3]
    return _camera_polygon_to_pixels(pc, camera, step_px)


@dataclass(frozen=True)
class PolygonBatch:
    """World polygons (each >= 3 vertices) stacked in one (N, 3) vertex array: polygon i is
    points[edges[i]:edges[i + 1]]; rows after the last polygon are loose points (projected, not
    clipped). Built once per set of polygons; projected once per frame."""

    points: np.ndarray
    starts: np.ndarray
    """(polygons + 1,) first row of each polygon, then the end of the last."""
    edges: tuple[int, ...]
    """`starts` as Python ints."""
    sizes: np.ndarray
    """(polygons,) vertices per polygon."""

    @classmethod
    def of(cls, polygons: Sequence[np.ndarray], loose: Sequence[np.ndarray] = ()) -> PolygonBatch:
        """The batch of `polygons` (each (M, 3), M >= 3), in order, then the `loose` points (K, 3)."""
        sizes = np.array([len(p) for p in polygons], np.intp)
        starts = np.zeros(len(sizes) + 1, np.intp)
        np.cumsum(sizes, out=starts[1:])
        parts = [*polygons, *loose]
        points = np.concatenate(parts).reshape(-1, 3).astype(float, copy=False) if parts else np.empty((0, 3))
        return cls(points, starts, tuple(starts.tolist()), sizes)

    @classmethod
    def laid_out(cls, points: np.ndarray, sizes: tuple[int, ...]) -> PolygonBatch:
        """The batch of polygons of `sizes` vertices whose rows, in order, are the first of `points` (the
        rows after them: loose points); the layout is made once per `sizes`."""
        starts, edges, sizes_array = _layout(sizes)
        return cls(points, starts, edges, sizes_array)

    @functools.cached_property
    def next_rows(self) -> np.ndarray:
        """(rows of the polygons,) the row of each vertex's successor around its polygon."""
        rows = np.arange(self.edges[-1]) + 1
        rows[self.starts[1:] - 1] = self.starts[:-1]
        return rows

    def __len__(self) -> int:
        return len(self.edges) - 1


def layout_of(sizes: tuple[int, ...]) -> tuple[np.ndarray, tuple[int, ...], np.ndarray]:
    """`PolygonBatch`'s starts, edges and sizes for polygons of `sizes` vertices."""
    sizes_array = np.array(sizes, np.intp)
    starts = np.zeros(len(sizes) + 1, np.intp)
    np.cumsum(sizes_array, out=starts[1:])
    return starts, tuple(starts.tolist()), sizes_array


_layout = functools.lru_cache(maxsize=64)(layout_of)


Bounds = tuple[float, float, float, float]


class ProjectedBatch:
    """A projected `PolygonBatch`, per polygon i: `pixels(i)` its pixel outline (N, 2) (empty when
    clipping leaves nothing), `fixed(i)` the same in fixed point (int32, SHIFT fractional bits) for
    `cv2.fillPoly`, `bounds[i]` its pixel bounds (x0, y0, x1, y1) (None when empty; `corners` holds them
    all as an array); and, per row of the
    batch, `pixels_of_vertices` (N, 2), the projection of the row, not clipped nor subdivided (the
    markers' corners), and `in_front` (N,), depth >= NEAR."""

    def __init__(self, vertices: np.ndarray, in_front: np.ndarray, outlines: np.ndarray, fixed: np.ndarray,
                 edges: tuple[int, ...], bounds: list[Bounds | None], corners: np.ndarray,
                 clipped: dict[int, tuple[np.ndarray, np.ndarray]], deferred: frozenset[int] = frozenset(),
                 late: tuple[PolygonBatch, np.ndarray, PinholeCamera, float] | None = None) -> None:
        self.pixels_of_vertices = vertices
        self.in_front = in_front
        self.bounds = bounds
        self.corners = corners
        """(polygons, 4) the bounds as an array, NaN where a polygon is empty (or deferred)."""
        self.deferred = deferred
        """Polygons left unclipped because they lie wholly off the image: empty here, bounds by `late_bounds`."""
        self._outlines = outlines
        self._fixed = fixed
        self._edges = edges
        self._clipped = clipped
        self._late = late

    def late_bounds(self, i: int) -> Bounds | None:
        """The bounds of deferred polygon i, as its clip would have given them (undistorted: pixels on
        Python floats, cx + fx * x as `PinholeCamera.normalised_to_pixels`)."""
        assert self._late is not None and i in self.deferred
        batch, pc, camera, _ = self._late
        rows = _clip_near_rows(pc[batch.edges[i]:batch.edges[i + 1]].tolist())
        if len(rows) < 3:
            return None
        _, _, lo, hi = _pixel_map(camera)
        xy = _clip_rect_rows([[x / z, y / z] for x, y, z in rows], lo, hi)
        if len(xy) < 3:
            return None
        us = [camera.cx + camera.fx * x for x, _ in xy]
        vs = [camera.cy + camera.fy * y for _, y in xy]
        return (min(us), min(vs), max(us), max(vs))
    def pixels(self, i: int) -> np.ndarray:
        """Pixel outline (N, 2) of polygon i."""
        found = self._clipped.get(i)
        return found[0] if found is not None else self._outlines[self._edges[i]:self._edges[i + 1]]

    def fixed(self, i: int) -> np.ndarray:
        """Fixed-point outline (N, 2) int32 of polygon i."""
        found = self._clipped.get(i)
        return found[1] if found is not None else self._fixed[self._edges[i]:self._edges[i + 1]]

    def whole(self, count: int, size: int, first: int = 0) -> tuple[np.ndarray, list[int]]:
        """The outlines (m, size, 2) of those of the `count` polygons from `first` on that are whole (not
        clipped) and have `size` vertices each, and their positions among the `count`."""
        edges, clipped = self._edges, self._clipped
        ids = [k for k in range(count) if first + k not in clipped and edges[first + k + 1] - edges[first + k] == size]
        if len(ids) == count and (count == 0 or edges[first + count] - edges[first] == count * size):
            return self._outlines[edges[first]:edges[first + count]].reshape(count, size, 2), ids
        if ids and edges[first + ids[-1] + 1] - edges[first] == (ids[-1] + 1) * size:  # one block, some clipped
            block = self._outlines[edges[first]:edges[first + ids[-1] + 1]].reshape(ids[-1] + 1, size, 2)
            return block[ids], ids
        return np.concatenate([self.pixels(first + k)[None] for k in ids]) if ids else np.empty((0, size, 2)), ids


_NO_FIXED = np.empty((0, 2), np.int32)


# The clips of `_clip_near` and `_clip_rect` on Python floats: the same operations in the same order (so the
# same bits), without numpy's cost per vertex; a clipped polygon has a few vertices. Index k + 1 - n is the
# vertex after k around a polygon of n (negative indices wrap).

def _clip_near_rows(rows: list[list[float]]) -> list[list[float]]:
    ins = [r[2] >= NEAR for r in rows]
    if all(ins):
        return rows
    out = []
    n = len(rows)
    for k in range(n):
        a = rows[k]
        if ins[k]:
            out.append(a)
        if ins[k] != ins[k + 1 - n]:
            b = rows[k + 1 - n]
            t = (NEAR - a[2]) / (b[2] - a[2])
            out.append([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])])
    return out


def _cut(xy: list[list[float]], d: list[float]) -> list[list[float]]:
    """One pass of `_clip_rect`: the vertices with d >= 0, and where an edge crosses d = 0 the point
    p + d_p / (d_p - d_q) * (q - p)."""
    out = []
    n = len(xy)
    for k in range(n):
        dp, dq = d[k], d[k + 1 - n]
        if dp >= 0:
            out.append(xy[k])
        if (dp >= 0) != (dq >= 0):
            p, q = xy[k], xy[k + 1 - n]
            s = dp / (dp - dq)
            out.append([p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1])])
    return out


def _clip_rect_rows(xy: list[list[float]], lo: list[float], hi: list[float]) -> list[list[float]]:
    """`_clip_rect`: d = sign * (x - bound) is x - bound for the low bounds and -(x - bound) for the high
    ones (multiplying by +-1 only sets the sign); a pass whose d are all >= 0 changes nothing."""
    for axis, bound, low in ((0, lo[0], True), (0, hi[0], False), (1, lo[1], True), (1, hi[1], False)):
        if not xy:
            return xy
        v = [p[axis] for p in xy]
        if low:  # some d = v - bound < 0, that is some v < bound (finite floats: the difference has the sign)
            if min(v) < bound:
                xy = _cut(xy, [c - bound for c in v])
        elif max(v) > bound:
            xy = _cut(xy, [-(c - bound) for c in v])
    return xy


def _clip_alone(batch: PolygonBatch, pc: np.ndarray, todo: list[int], camera: PinholeCamera,
                step_px: float) -> tuple[dict[int, tuple[np.ndarray, np.ndarray]], list[int], np.ndarray]:
    """`_camera_polygon_to_pixels` of the polygons `todo`: the (pixels, fixed point) outlines of those of
    which something is left, by batch index; those indices; their bounds (k, 4). The clips run on Python
    floats per polygon (skipping `_camera_polygon_to_pixels`' test for a vertex outside the guard band:
    a clip that keeps every vertex changes nothing); the change to pixels and fixed point of all the
    undistorted outlines is one numpy pass."""
    _, _, lo, hi = _pixel_map(camera)
    edges = batch.edges
    done: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    left: list[tuple[int, list[list[float]]]] = []
    for i in todo:
        rows = _clip_near_rows(pc[edges[i]:edges[i + 1]].tolist())
        if len(rows) < 3:
            continue
        xy = _clip_rect_rows([[x / z, y / z] for x, y, z in rows], lo, hi)
        if len(xy) >= 3:
            left.append((i, xy))
    if not left:
        return done, [], np.empty((0, 4))
    ids = [i for i, _ in left]
    if camera.distorted:
        corners = []
        for i, xy in left:
            pts = camera.normalised_to_pixels(_subdivide_one(np.array(xy), step_px / camera.fx))
            done[i] = (pts, to_fixed(pts))
            corners.append([*pts.min(axis=0).tolist(), *pts.max(axis=0).tolist()])
        return done, ids, np.array(corners)
    focal, centre, _, _ = _pixel_map(camera)
    starts = [0]
    for _, xy in left:
        starts.append(starts[-1] + len(xy))
    pixels = np.array([p for _, xy in left for p in xy]) * focal + centre  # PinholeCamera.normalised_to_pixels
    fixed = to_fixed(pixels)
    for k, i in enumerate(ids):
        done[i] = (pixels[starts[k]:starts[k + 1]], fixed[starts[k]:starts[k + 1]])
    return done, ids, np.concatenate((np.minimum.reduceat(pixels, starts[:-1], axis=0),
                                      np.maximum.reduceat(pixels, starts[:-1], axis=0)), axis=1)


@functools.lru_cache(maxsize=16)
def _pixel_map(camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray, list[float], list[float]]:
    """(fx, fy), (cx, cy) and the guard box as Python lists, per camera."""
    lo, hi = guard_box(camera)
    return np.array([camera.fx, camera.fy]), np.array([camera.cx, camera.cy]), lo.tolist(), hi.tolist()


@functools.lru_cache(maxsize=16)
def _spans_map(camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For polygons' normalised bounds as planes (x0, y0, x1, y1) (4, polygons): the signs and limits (4, 1)
    that test them against the guard box (signs * bounds < limits: x0 < lo[0], y0 < lo[1], x1 > hi[0],
    y1 > hi[1]; multiplying by -1 is exact), and the scale and offset that make them pixels (fx * x + cx, ...)."""
    lo, hi = guard_box(camera)
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    return (np.array([[1.0], [1.0], [-1.0], [-1.0]]), np.array([[lo[0]], [lo[1]], [-hi[0]], [-hi[1]]]),
            np.array([[fx], [fy], [fx], [fy]]), np.array([[cx], [cy], [cx], [cy]]))


def _pieces(xy: np.ndarray, d: np.ndarray, step: float) -> np.ndarray:
    """How many pieces `_subdivide` cuts each edge (from xy to xy + d) into."""
    return np.maximum(1, np.ceil(np.sqrt((d * d).sum(axis=1)) / step).astype(np.intp))


def _split(xy: np.ndarray, d: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """`_subdivide`'s points of edges (from xy to xy + d) cut into `counts` pieces, without its loop:
    a + np.linspace(0, 1, k, endpoint=False)[:, None] * d, whose fractions are j * (1 / k) + 0."""
    first = np.cumsum(counts) - counts
    within = np.arange(int(first[-1] + counts[-1])) - np.repeat(first, counts)
    t = within * np.repeat(1.0 / counts, counts)
    return np.repeat(xy, counts, axis=0) + t[:, None] * np.repeat(d, counts, axis=0)


def _subdivide_one(xy: np.ndarray, step: float) -> np.ndarray:
    """`_subdivide` of one polygon (the same bits)."""
    d = np.concatenate((xy[1:], xy[:1])) - xy  # np.roll(xy, -1, axis=0) - xy
    counts = _pieces(xy, d, step)
    return xy if counts.max() == 1 else _split(xy, d, counts)


def _subdivided(batch: PolygonBatch, xy: np.ndarray, clipped: np.ndarray,
                step: float) -> tuple[np.ndarray, np.ndarray]:
    """`_subdivide` of every polygon not `clipped` at once (normalised outlines, and their starts); the
    clipped ones keep their rows (not used)."""
    d = xy[batch.next_rows] - xy
    counts = _pieces(xy, d, step)
    counts[np.repeat(clipped, batch.sizes)] = 1
    sub = _split(xy, d, counts)
    starts = np.zeros(len(batch) + 1, np.intp)
    np.cumsum(np.add.reduceat(counts, batch.starts[:-1]), out=starts[1:])
    return sub, starts


# Elementwise operations broadcasting a row of 2 or 3 over many rows run an inner loop of 2 or 3 per
# row, several times slower than a column at a time for a frame's batch (not for a few polygons, where
# the extra calls cost more); the values are the same.

_COLUMNS_FROM = 256
"""Rows from which a batch is projected a column at a time."""

def _relative(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """points - origin (N, 3), a column at a time."""
    out = np.empty_like(points)
    for k in range(3):
        np.subtract(points[:, k], origin[k], out=out[:, k])
    return out


def _pixels(xy: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    """`PinholeCamera.normalised_to_pixels` (undistorted: cx + fx * x, cy + fy * y) a column at a time."""
    out = np.empty(xy.shape)
    for k, (f, c) in enumerate(((camera.fx, camera.cx), (camera.fy, camera.cy))):
        np.multiply(xy[:, k], f, out=out[:, k])
        np.add(out[:, k], c, out=out[:, k])
    return out


@functools.lru_cache(maxsize=16)
def _planes(camera: PinholeCamera, margin_px: float) -> np.ndarray:
    """(3, 8) the normals (camera frame) of the planes through the camera centre past which a point lies
    beyond the guard band with `_PAST_GUARD_PX` to spare (columns 0-3), or more than `margin_px` off the image
    (columns 4-7): a point p is past plane k when p . normal_k > 0 (x < lo[0] z, x > hi[0] z, y < lo[1] z,
    y > hi[1] z)."""
    _, _, lo, hi = _pixel_map(camera)
    past = (_PAST_GUARD_PX / camera.fx, _PAST_GUARD_PX / camera.fy)
    guard = ([lo[0] - past[0], lo[1] - past[1]], [hi[0] + past[0], hi[1] + past[1]])
    boxes = [guard, _off_image_box(camera, margin_px)]
    columns = []
    for low, high in boxes:
        columns += [[-1.0, 0.0, low[0]], [1.0, 0.0, -high[0]], [0.0, -1.0, low[1]], [0.0, 1.0, -high[1]]]
    return np.array(columns).T


def _wholly_beyond(pc: np.ndarray, batch: PolygonBatch, polygons: list[int], planes: np.ndarray) -> list[list[bool]]:
    """Per polygon of `polygons` (batch indices), per box of `_planes`: every vertex of the polygon (camera
    coordinates, behind the camera too) lies past one of the box's four planes, so that every point of the
    polygon in front of the camera has x / z < lo[0], or > hi[0], ... (a polygon's points are convex
    combinations of its vertices). The signs come from one matrix product of those polygons' rows, whose
    rounding can only tip a vertex that lies on a plane to the nanometre: the boxes have room to spare for
    that."""
    edges = batch.edges
    rows = [pc[edges[i]:edges[i + 1]] for i in polygons]
    starts = [0]
    for r in rows[:-1]:
        starts.append(starts[-1] + len(r))
    past = np.logical_and.reduceat((np.concatenate(rows) @ planes) > 0.0, starts, axis=0)
    return past.reshape(len(past), -1, 4).any(axis=2).tolist()


def _off_image_box(camera: PinholeCamera, margin_px: float) -> tuple[list[float], list[float]]:
    """The normalised box of the image grown by `margin_px` (undistorted cameras)."""
    return ([(-margin_px - camera.cx) / camera.fx, (-margin_px - camera.cy) / camera.fy],
            [(camera.width - 1 + margin_px - camera.cx) / camera.fx,
             (camera.height - 1 + margin_px - camera.cy) / camera.fy])


_PAST_GUARD_PX = 1.0
"""How far past the guard band [px] all of a polygon must lie for its clip to be known empty without making
it (rounding in the clip is many orders of magnitude smaller)."""


def project_batch(pose: np.ndarray, camera: PinholeCamera, batch: PolygonBatch, step_px: float = 6.0,
                  wanted: np.ndarray | None = None, deferrable: np.ndarray | None = None,
                  margin_px: float = 0.0) -> ProjectedBatch:
    """Every polygon of `batch` projected as `project_polygon` does, in one pass for the polygons that
    lie in front of the camera and inside the guard band (the others are clipped one by one; those not
    `wanted` are left empty when they need that). A `deferrable` polygon that needs a clip but lies
    wholly more than `margin_px` off the image (undistorted cameras) is not clipped: `deferred`, empty,
    its bounds made when asked for (`late_bounds`)."""
    focal, centre, _, _ = _pixel_map(camera)
    distorted = camera.distorted
    columns = len(batch.points) >= _COLUMNS_FROM
    pc = (_relative(batch.points, pose[:3, 3]) if columns else batch.points - pose[:3, 3]) @ pose[:3, :3]
    end = batch.edges[-1]
    n = len(batch)
    firsts = batch.starts[:-1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # behind the camera: clipped alone
        if columns:
            planes = np.empty((2, len(pc)))  # pc[:, :2] / pc[:, 2:3] as x and y planes, a column at a time
            np.divide(pc[:, 0], pc[:, 2], out=planes[0])
            np.divide(pc[:, 1], pc[:, 2], out=planes[1])
            xy = planes.T
        else:
            xy = pc[:, :2] / pc[:, 2:3]
            planes = xy.T
        if distorted:
            vertices = camera.normalised_to_pixels(xy)
        else:  # cx + fx * x, as PinholeCamera.normalised_to_pixels (+ and * commute exactly)
            vertices = _pixels(xy, camera) if columns else xy * focal + centre
        in_front = pc[:, 2] >= NEAR
        if n:
            # the polygons' bounds as planes (x0, y0, x1, y1) (a reduction along each plane's contiguous rows)
            spans = np.concatenate((np.minimum.reduceat(planes[:, :end], firsts, axis=1),
                                    np.maximum.reduceat(planes[:, :end], firsts, axis=1)))
            signs, limits, scale, offset = _spans_map(camera)
            outside = (spans * signs < limits).any(axis=0)  # some vertex beyond the guard band (low < lo, high > hi)
            clipped = outside | ~np.logical_and.reduceat(in_front[:end], firsts)
        else:
            clipped = np.zeros(0, bool)
        if distorted and n:
            sub, starts = _subdivided(batch, xy[:end], clipped, step_px / camera.fx)
            outlines, edges = camera.normalised_to_pixels(sub), tuple(starts.tolist())
        else:
            outlines, starts, edges = vertices[:end], batch.starts, batch.edges
        fixed = to_fixed(outlines)
        if not distorted and n and camera.fx > 0 and camera.fy > 0:
            # cx + fx * x is monotonic in x (fx > 0; IEEE rounding is monotonic): the bounds of the
            # pixels are the pixels of the bounds
            corners = (spans * scale + offset).T  # (low * focal + centre, high * focal + centre)
        elif not clipped.all():
            corners = np.concatenate((np.minimum.reduceat(outlines, starts[:-1], axis=0),
                                      np.maximum.reduceat(outlines, starts[:-1], axis=0)), axis=1)
        else:
            corners = np.full((n, 4), np.nan)
    done: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    deferred: frozenset[int] = frozenset()
    if clipped.any():
        corners[clipped] = np.nan
        todo = clipped & np.logical_or.reduceat(in_front[:end], firsts)  # wholly behind: nothing left
        if wanted is not None:
            todo &= wanted
        clips = np.flatnonzero(todo).tolist()
        if clips and camera.fx > 0 and camera.fy > 0:
            beyond = _wholly_beyond(pc, batch, clips, _planes(camera, margin_px))
            can_wait = (deferrable[clips].tolist() if deferrable is not None and not distorted
                        else [False] * len(clips))
            later = [i for i, (guard, off), wait in zip(clips, beyond, can_wait, strict=True)
                     if wait and off and not guard]
            clips = [i for i, (guard, off), wait in zip(clips, beyond, can_wait, strict=True)
                     if not guard and not (wait and off)]  # nothing left inside the guard band; or can wait
            if later:
                deferred = frozenset(later)
        done, ids, found = _clip_alone(batch, pc[:end], clips, camera, step_px)
        corners[ids] = found
        empty = [i for i in np.flatnonzero(clipped).tolist() if i not in done]
        done = {**dict.fromkeys(empty, (_EMPTY, _NO_FIXED)), **done}
    else:
        empty = []
    bounds: list[Bounds | None] = list(zip(*corners.T.tolist(), strict=True))  # rows as tuples, from 4 lists
    for i in empty:  # the clipped polygons of which nothing is left: NaN corners
        bounds[i] = None
    return ProjectedBatch(vertices, in_front, outlines, fixed, edges, bounds, corners, done, deferred,
                          (batch, pc[:end], camera, step_px) if deferred else None)
