"""The painter's per-item float tests for many items at once, bit for bit: which faces face the camera,
how far items are, the union of polygons' bounds, which polygons touch the image.

./painter.py tests one item at a time on numpy scalars (`visible`, `distance`, `bbox`, `on_image`);
the batched renderer (./frame_ops.py, ./object_draws.py) asks the same questions of every item of
a frame in one numpy pass and must get the same answers.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.painter import MARGIN_PX, Colour, on_image, overlap
from sim_backends.workcell.projection import NEAR

Bounds = tuple[float, float, float, float]
FixedOp = tuple[np.ndarray, Colour]
"""A fixed-point pixel polygon (N, 2) int32 and its colour."""


def row_dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a[i] . b[i] for every row (k, 3), as `a[i] @ b[i]` computes it (one BLAS dot per row: the same
    bits, where a sum of products in numpy would round differently)."""
    return np.matmul(a[:, None, :], b[:, :, None])[:, 0, 0]


def grown(bounds: Sequence[Bounds | None]) -> Bounds | None:
    """`painter.bbox` of ops from their polygons' bounds: the union, grown by 1 px."""
    real = [b for b in bounds if b is not None]
    if not real:
        return None
    x0, y0, x1, y1 = zip(*real, strict=True)
    return (min(x0) - 1, min(y0) - 1, max(x1) + 1, max(y1) + 1)


def facing(pose: np.ndarray, normals: np.ndarray, points: np.ndarray) -> np.ndarray:
    """`painter.visible` of many faces at once, (faces,) bool."""
    if not len(normals):
        return np.zeros(0, bool)
    return row_dots(normals, pose[:3, 3] - points) > 0.0


def distances(pose: np.ndarray, centres: np.ndarray) -> list[float]:
    """`painter.distance` of many points at once."""
    if not len(centres):
        return []
    d = centres - pose[:3, 3]
    return np.sqrt(row_dots(d, d)).tolist()


def shown(corners: np.ndarray, camera: PinholeCamera) -> list[bool]:
    """`painter.on_image` of many polygons' bounds (k, 4) (x0, y0, x1, y1) at once; False for NaN (empty)."""
    m = MARGIN_PX
    with np.errstate(invalid="ignore"):
        inside = ((corners[:, 2] >= -m) & (corners[:, 3] >= -m) & (corners[:, 0] <= camera.width - 1 + m)
                  & (corners[:, 1] <= camera.height - 1 + m))
    return inside.tolist()


@dataclass
class LazyBounds:
    """Bounds made only when asked for (`exact`), known meanwhile to lie within `outer` and to hold `inner`;
    `solid`: known to be real bounds (x0 <= x1, y0 <= y1), so that whatever holds `outer` overlaps them."""

    outer: Bounds
    make: Callable[[], Bounds]
    made: list[Bounds] = field(default_factory=list)
    solid: bool = False
    inner: Bounds | None = None
    """Bounds known to lie within the bounds (what overlaps them overlaps the bounds)."""

    def exact(self) -> Bounds:
        """The bounds, made the first time."""
        if not self.made:
            self.made.append(self.make())
        return self.made[0]


def _holds(a: Bounds, b: Bounds) -> bool:
    """Whether bounds `a` hold bounds `b`."""
    return a[0] <= b[0] and a[1] <= b[1] and a[2] >= b[2] and a[3] >= b[3]


def overlaps_any(bbox: Bounds, drawn: Sequence[Bounds | LazyBounds]) -> bool:
    """`painter.overlap` of `bbox` with any of `drawn`; lazy bounds made only when nothing else decides:
    what lies within their `outer` overlaps nothing `outer` does not, solid bounds within an `outer` that
    `bbox` holds overlap `bbox`, and so do bounds holding an `inner` that `bbox` overlaps."""
    pending = []
    for d in drawn:
        if isinstance(d, LazyBounds):
            outer = d.outer
            if not overlap(bbox, outer):
                continue
            if d.made:
                if overlap(bbox, d.made[0]):
                    return True
            elif (d.solid and _holds(bbox, outer)) or (d.inner is not None and overlap(bbox, d.inner)):
                return True
            else:
                pending.append(d)
        elif overlap(bbox, d):
            return True
    return any(overlap(bbox, d.exact()) for d in pending)


def spread(bounds: Bounds, factor: float, margin: float) -> Bounds:
    """`bounds` grown on every side by `factor` times their diagonal plus `margin`."""
    x0, y0, x1, y1 = bounds
    e = factor * math.hypot(x1 - x0, y1 - y0) + margin
    return (x0 - e, y0 - e, x1 + e, y1 + e)


def surely_off(bounds: Bounds, camera: PinholeCamera) -> bool:
    """`not painter.on_image(bounds)`: what lies within `bounds` changes no pixel."""
    return not on_image(bounds, camera)


# --- what lies wholly off the image, before projecting it ---------------------------------------------

_CULL_MARGIN_PX = MARGIN_PX + 8.0
"""How far off the image [px] every point of an item must project for it to be left out of a frame's
projection: beyond `painter.on_image`'s margin, with room to spare for rounding."""
_SLACK = 1e-9
"""Relative growth of the bounding spheres and the camera's box for the tests (rounding is ~1e-16)."""


_FRUSTA: dict[PinholeCamera, np.ndarray | None] = {}
_FRUSTUM_MEMORY = 16


def frustum(camera: PinholeCamera) -> np.ndarray | None:
    """(3, 5) unit normals (camera frame) of the planes through the camera centre beyond which every point
    projects more than `_CULL_MARGIN_PX` off the image (x = hi[0] z, x = lo[0] z, y = hi[1] z, y = lo[1] z,
    normals pointing away from the image), then -z; None when culling is not sound for the camera
    (distortion moves points across the image's edges; a focal length <= 0 flips them)."""
    try:  # one look-up: another thread may clear the memory meanwhile
        return _FRUSTA[camera]
    except KeyError:
        pass
    found = None
    if not camera.distorted and camera.fx > 0 and camera.fy > 0:
        m = _CULL_MARGIN_PX
        lx, ly = (-m - camera.cx) / camera.fx, (-m - camera.cy) / camera.fy
        hx, hy = (camera.width - 1 + m - camera.cx) / camera.fx, (camera.height - 1 + m - camera.cy) / camera.fy
        normals = [[1.0, 0.0, -hx], [-1.0, 0.0, lx], [0.0, 1.0, -hy], [0.0, -1.0, ly]]
        found = np.array([[v / math.sqrt(a * a + b * b + c * c) for v in (a, b, c)] for a, b, c in normals]
                         + [[0.0, 0.0, -1.0]]).T
    if len(_FRUSTA) >= _FRUSTUM_MEMORY:
        _FRUSTA.clear()
    _FRUSTA[camera] = found
    return found


def bounding_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """A sphere (centre (3,), radius) holding every point (N, 3), the radius grown for rounding."""
    centre = (points.min(axis=0) + points.max(axis=0)) / 2
    radius = float(np.sqrt(((points - centre) ** 2).sum(axis=1)).max())
    return centre, radius * (1.0 + _SLACK) + _SLACK


def cull_limits(radii: np.ndarray) -> np.ndarray:
    """(spheres, 5) what `beyond` compares the spheres' distances from `frustum`'s planes with: a sphere
    lies wholly beyond a plane when its centre lies more than its radius beyond it, and wholly behind the
    near plane when -z > radius - near."""
    limits = np.repeat(np.asarray(radii, dtype=float)[:, None], 5, axis=1)
    limits[:, 4] -= NEAR
    return limits


def beyond(pose: np.ndarray, centres: np.ndarray, limits: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """Per sphere (world centres (k, 3), `cull_limits` (k, 5)), bool: wholly behind the near plane or wholly
    beyond one of the `frustum` planes of the camera at `pose`. Then every polygon inside it projects to
    nothing or to pixels more than `_CULL_MARGIN_PX` off the image, clipped or not (a clip keeps convex
    combinations of a polygon's points), so that nothing of it is `shown` and no marker on it is warped
    (the radii are grown far past the rounding of these products)."""
    return ((centres - pose[:3, 3]) @ (pose[:3, :3] @ planes) > limits).any(axis=1)
