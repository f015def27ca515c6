"""What a camera's frames share, kept between frames: static layers, objects' draws, a painted prefix.

Painter's order is: the static layer (floor, table layer, every box farthest first), then the boxes
and objects farthest first, an object's ops filled over what is there and a box's ops filled again
when an object drawn before it overlaps its bounds. Whatever a cache re-uses is what that order
would paint again: the static layer of an unchanged pose (key: the cell's static geometry, the pose's
bytes, the camera, shading), the ops of an object that has not moved (same pose), and, for a
`RenderCache`, the image after the longest run of items that has stayed the same since the previous
frame (items compared in depth order: a moving object and everything painted after it are redrawn).
"""

from __future__ import annotations

import itertools
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import cast

import numpy as np

from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.frame_ops import StaticLayer, StaticScene, scene_of, static_layer
from sim_backends.workcell.item_tests import Bounds, LazyBounds
from sim_backends.workcell.layout import SceneObject, WorkCell
from sim_backends.workcell.object_draws import ObjectDraw, object_draws
from sim_backends.workcell.painter import fill_fixed

_TOKENS = itertools.count()
"""Tokens of static geometries and cameras, unique across caches."""
_TOKEN_MEMORY = 64

_OBJECT_MEMORY = 64
"""Objects' draws a static layer keeps (a few objects move; a carried one is new every frame)."""


@dataclass
class _Frame:
    """The items of one frame in painting order: box index or object, with the objects' draws."""

    layer: StaticLayer
    keys: list[int | SceneObject]
    draws: dict[int, ObjectDraw]
    """Position in `keys` -> the object's draw."""


@dataclass
class _Snapshot:
    """The frame painted up to `keys` (the items before the first change), and the objects' bounds so far."""

    layer: StaticLayer
    keys: list[int | SceneObject]
    image: np.ndarray
    drawn: list[Bounds | LazyBounds]


def _common_prefix(a: list[int | SceneObject], b: list[int | SceneObject]) -> int:
    n = 0
    for x, y in zip(a, b, strict=False):
        if x is not y and x != y:
            break
        n += 1
    return n


class RenderCache:
    """One camera's reusable rendering work; pass the same one to `render(..., cache=...)` for every
    frame of that camera (a fixed overhead camera re-paints only what moved). `layers`: static layers
    kept (poses a camera returns to); `snapshots`: keep the painted prefix between frames.

    A pose's static layer is kept from the second frame at that pose on: a moving camera's frame is
    painted straight onto its fresh layer (no copy), a still camera's frames start from a copy."""

    def __init__(self, layers: int = 2, snapshots: bool = True) -> None:
        if layers < 1:
            raise ValueError(f"RenderCache keeps at least one static layer, got layers={layers}")
        self._size = layers
        self._snapshots = snapshots
        self._layers: OrderedDict[tuple[object, ...], StaticLayer] = OrderedDict()
        self._seen: OrderedDict[tuple[object, ...], None] = OrderedDict()
        self._last_key: tuple[object, ...] | None = None
        self._tokens: dict[object, int] = {}
        self._last_token: tuple[object, int] | None = None
        self._scene: tuple[tuple[object, ...], StaticScene] | None = None
        self._previous: _Frame | None = None
        self._snapshot: _Snapshot | None = None
        self._lock = threading.Lock()

    def frame(self, cell: WorkCell, pose: np.ndarray, camera: PinholeCamera, shading: bool) -> tuple[np.ndarray, bool]:
        """The cell painted from `pose` (before post-processing), and whether the array is this cache's own
        (then the caller must not change it)."""
        with self._lock:
            layer, kept = self._layer(cell, pose, camera, shading)
            frame = _items(cell, layer, pose, camera, shading)
            if kept and self._snapshots:
                return self._paint(frame)
            if not kept:
                self._previous = None
        if not kept:  # nobody else holds this layer: paint on it
            _paint_range(layer.image, frame, 0, len(frame.keys), [])
            return layer.image, False
        return _paint_from(layer.image, frame, 0, [])

    # --- static layers ---------------------------------------------------------------------------------
    def _layer(self, cell: WorkCell, pose: np.ndarray, camera: PinholeCamera,
               shading: bool) -> tuple[StaticLayer, bool]:
        """The static layer for the pose, and whether it is kept (False: first frame at this pose)."""
        static = cell.static_key()
        key = (self._token((static, camera)), pose.tobytes(), shading)
        if key == self._last_key:  # the same camera at the same pose: no hashing of the cell
            return self._layers[key], True
        found = self._layers.get(key)
        if found is not None:
            self._layers.move_to_end(key)
            self._last_key = key
            return found, True
        layer = static_layer(self._scene_of(static, cell), pose, camera, shading, cell.objects)
        if key not in self._seen:
            self._seen[key] = None
            if len(self._seen) > self._size + 2:
                self._seen.popitem(last=False)
            return layer, False
        del self._seen[key]
        self._layers[key] = layer
        if len(self._layers) > self._size:
            self._layers.popitem(last=False)
        self._last_key = key
        return layer, True

    def _token(self, geometry: tuple[object, ...]) -> int:
        """A small stand-in for the cell's static geometry and the camera in layer keys: hashing those each
        frame costs more than the rest of the key, and a camera sees the same ones frame after frame
        (compared first by identity)."""
        last = self._last_token
        if last is not None and last[0] == geometry:
            return last[1]
        token = self._tokens.get(geometry)
        if token is None:
            if len(self._tokens) >= _TOKEN_MEMORY:
                self._tokens.clear()
            token = self._tokens[geometry] = next(_TOKENS)
        self._last_token = (geometry, token)
        return token

    def _scene_of(self, static: tuple[object, ...], cell: WorkCell) -> StaticScene:
        if self._scene is None or self._scene[0] != static:
            self._scene = (static, scene_of(cell))
        return self._scene[1]

    # --- painting --------------------------------------------------------------------------------------
    def _paint(self, frame: _Frame) -> tuple[np.ndarray, bool]:
        """Paint from the snapshot when it is a prefix of this frame; snapshot the frame where it stops
        being the previous frame (what stayed still is likely to stay still)."""
        layer, keys = frame.layer, frame.keys
        snap = self._snapshot
        if snap is not None and (snap.layer is not layer or _common_prefix(keys, snap.keys) < len(snap.keys)):
            snap = None
        start = len(snap.keys) if snap is not None else 0
        base = snap.image if snap is not None else layer.image
        drawn = list(snap.drawn) if snap is not None else []
        previous = self._previous
        stable = _common_prefix(keys, previous.keys) if previous is not None and previous.layer is layer else 0
        self._previous = frame
        if stable <= start:
            return _paint_from(base, frame, start, drawn)
        image = base.copy()
        _paint_range(image, frame, start, stable, drawn)
        self._snapshot = _Snapshot(layer, keys[:stable], image.copy(), list(drawn))
        _paint_range(image, frame, stable, len(keys), drawn)
        return image, False


def _items(cell: WorkCell, layer: StaticLayer, pose: np.ndarray, camera: PinholeCamera, shading: bool) -> _Frame:
    """The frame's items in painting order, with the objects' draws (made once per object and layer)."""
    made = layer.made
    if made is not None and made[0] is cell.objects:  # the objects the layer was made with: no look-ups
        draws = made[1]
    else:
        known = layer.objects
        if made is not None:
            layer.made = None
            known.update(zip(made[0], made[1], strict=True))
        found = [known.get(o) for o in cell.objects]
        missing = [k for k, draw in enumerate(found) if draw is None]
        if missing:
            if len(known) + len(missing) > _OBJECT_MEMORY:
                known.clear()
            new = [cell.objects[k] for k in missing]
            for k, obj, draw in zip(missing, new, object_draws(pose, camera, new, shading), strict=True):
                known[obj] = found[k] = draw
        draws = cast(list[ObjectDraw], found)
    nb = len(layer.box_ops)
    distances = layer.box_distance + [d.distance for d in draws]
    order = sorted(range(len(distances)), key=distances.__getitem__, reverse=True)
    keys: list[int | SceneObject] = [i if i < nb else cell.objects[i - nb] for i in order]
    return _Frame(layer, keys, {p: draws[i - nb] for p, i in enumerate(order) if i >= nb})


def _paint_from(base: np.ndarray, frame: _Frame, start: int,
                drawn: list[Bounds | LazyBounds]) -> tuple[np.ndarray, bool]:
    """The items from `start` on painted over a copy of `base`; `base` itself when there is nothing to
    paint (then True: the array is the cache's)."""
    if start >= len(frame.keys):
        return base, True
    image = base.copy()
    _paint_range(image, frame, start, len(frame.keys), drawn)
    return image, False


def _paint_range(image: np.ndarray, frame: _Frame, start: int, stop: int,
                 drawn: list[Bounds | LazyBounds]) -> None:
    """Paint the items from `start` to `stop`: an object's ops (noting its bounds), or a box again where an
    object painted before it overlaps it (no ops: a redraw paints nothing)."""
    keys, layer, draws = frame.keys, frame.layer, frame.draws
    for pos in range(start, stop):
        key = keys[pos]
        if isinstance(key, int):
            ops = layer.box_ops[key]
            if ops and drawn and layer.box_bounds.overlaps(key, drawn):
                fill_fixed(image, ops)
            continue
        draw = draws[pos]
        if draw.ops:
            fill_fixed(image, draw.ops)
        if draw.bbox is not None:
            drawn.append(draw.bbox)
