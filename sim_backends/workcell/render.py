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
centre; correct for cameras above the boxes' tops). The table layer and the boxes form the static
layer of a pose, painted once per pose (./frame_ops.py projects its polygons that can show in one numpy pass);
a box is painted again over an object only where an object drawn before it overlaps it. A
`RenderCache` per camera keeps that layer, the objects that did not move and the frame painted up to
the first item that changed (./render_cache.py); `reference_render` paints everything from scratch,
one polygon at a time (./painter.py), and gives the same bits. Then lighting gain/offset, blur and
Gaussian sensor noise (drawn from a seeded bank of noise frames at a random offset per frame, which
keeps a frame cheap).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.layout import Box, WorkCell
from sim_backends.workcell.painter import (
    bbox,
    box_ops,
    cube_top,
    depth_order,
    draw_marker,
    fill,
    flat_ops,
    floor_image,
    object_ops,
    overlap,
    polygon_centroid,
    round_hole,
    sphere_silhouette,
    square_hole,
)
from sim_backends.workcell.projection import SHIFT, project_polygon
from sim_backends.workcell.render_cache import RenderCache

__all__ = ["SHIFT", "RenderCache", "RenderParams", "overhead_camera_pose", "polygon_centroid", "project_centroids",
           "project_polygon", "reference_render", "render", "render_labels"]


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

_SHARED = RenderCache(layers=8, snapshots=False)
"""The cache of callers that pass none: static layers and objects' draws of the last 8 poses seen."""


def render(workcell: WorkCell, world_from_camera: np.ndarray, camera: PinholeCamera | None = None, *,
           params: RenderParams | None = None, rng: np.random.Generator | None = None,
           cache: RenderCache | None = None) -> np.ndarray:
    """The BGR image (H, W, 3) uint8 the camera at `world_from_camera` (4x4) sees of the cell.

    `rng` draws the per-frame noise (None: the same noise every frame); the same cell, pose,
    params and rng state give the same image. `cache`: the camera's own `RenderCache` (None: a
    shared one); whatever it re-uses, the image is bit for bit `reference_render`'s.
    """
    camera = camera or PinholeCamera()
    params = params or RenderParams()
    pose = np.asarray(world_from_camera, dtype=float)
    image, cached = (cache if cache is not None else _SHARED).frame(workcell, pose, camera, params.shading)
    out = _post(image, params, rng)
    return out.copy() if out is image and cached else out


def reference_render(workcell: WorkCell, world_from_camera: np.ndarray, camera: PinholeCamera | None = None, *,
                     params: RenderParams | None = None, rng: np.random.Generator | None = None) -> np.ndarray:
    """`render` from scratch, one polygon at a time and no cache: the definition the fast paths must match."""
    camera = camera or PinholeCamera()
    params = params or RenderParams()
    pose = np.asarray(world_from_camera, dtype=float)
    image = floor_image(camera, workcell.table.floor_colour)
    table, markers, flat = flat_ops(workcell, pose, camera)
    fill(image, table + markers)
    for m in workcell.markers:
        draw_marker(image, pose, camera, m)
    fill(image, flat)
    order = depth_order(workcell, pose)
    boxes = {b.name: box_ops(pose, camera, b, params.shading) for b in workcell.boxes}
    for item in order:
        if isinstance(item, Box):
            fill(image, boxes[item.name])
    drawn: list[tuple[float, float, float, float]] = []
    for item in order:
        if isinstance(item, Box):
            box_bbox = bbox(boxes[item.name])
            if box_bbox is not None and any(overlap(box_bbox, d) for d in drawn):
                fill(image, boxes[item.name])
        else:
            ops = object_ops(pose, camera, item, params.shading)
            fill(image, ops)
            obj_bbox = bbox(ops)
            if obj_bbox is not None:
                drawn.append(obj_bbox)
    return _post(image, params, rng)


def render_labels(workcell: WorkCell, world_from_camera: np.ndarray,
                  camera: PinholeCamera | None = None) -> tuple[np.ndarray, list[str]]:
    """Per-pixel labels (H, W) int32 and their names: label i > 0 is names[i]; 0 is the floor.

    Names: "table", "marker<id>", "cable<k>", clutter, target, box, "<box>_round", "<box>_square"
    and object names. Drawn without anti-aliasing (a pixel belongs to what covers its centre).
    """
    camera = camera or PinholeCamera()
    pose = np.asarray(world_from_camera, dtype=float)
    table, markers, flat = flat_ops(workcell, pose, camera)
    ops = table + markers + flat
    for item in depth_order(workcell, pose):
        ops += (box_ops(pose, camera, item, False) if isinstance(item, Box)
                else object_ops(pose, camera, item, False))
    names = ["floor", *dict.fromkeys(op.label for op in ops)]
    ids = {name: i for i, name in enumerate(names)}
    labels = np.zeros((camera.height, camera.width), np.int32)
    fill(labels, ops, cv2.LINE_8, ids)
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
        shapes[o.name] = sphere_silhouette(pose, o, n) if o.kind == "sphere" else cube_top(o)
    for b in workcell.boxes:
        shapes[f"{b.name}_round"] = round_hole(b, n)
        shapes[f"{b.name}_square"] = square_hole(b)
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
