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
    return (min(b[0] for b in real) - 1, min(b[1] for b in real) - 1,
            max(b[2] for b in real) + 1, max(b[3] for b in real) + 1)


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
    """Bounds made only when asked for (`exact`), known meanwhile to lie within `outer`."""

    outer: Bounds
    make: Callable[[], Bounds]
    made: list[Bounds] = field(default_factory=list)

    def exact(self) -> Bounds:
        """The bounds, made the first time."""
        if not self.made:
            self.made.append(self.make())
        return self.made[0]


def overlaps_any(bbox: Bounds, drawn: Sequence[Bounds | LazyBounds]) -> bool:
    """`painter.overlap` of `bbox` with any of `drawn`; lazy bounds made only when their `outer` overlaps
    (what lies within `outer` overlaps nothing `outer` does not)."""
    for d in drawn:
        if isinstance(d, LazyBounds):
            if overlap(bbox, d.outer) and overlap(bbox, d.exact()):
                return True
        elif overlap(bbox, d):
            return True
    return False


def spread(bounds: Bounds, factor: float, margin: float) -> Bounds:
    """`bounds` grown on every side by `factor` times their diagonal plus `margin`."""
    x0, y0, x1, y1 = bounds
    e = factor * math.hypot(x1 - x0, y1 - y0) + margin
    return (x0 - e, y0 - e, x1 + e, y1 + e)


def surely_off(bounds: Bounds, camera: PinholeCamera) -> bool:
    """`not painter.on_image(bounds)`: what lies within `bounds` changes no pixel."""
    return not on_image(bounds, camera)
