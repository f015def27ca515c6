"""The fast renderer against `reference_render`: batched projection, cached static layers, objects' draws
and painted prefixes give the same bits, and the noise draws the same numbers from the rng."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from hil.tools.shape_dataset import random_render_params, random_view
from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell import WorkCell, default_workcell, pan_workcell, random_workcell
from sim_backends.workcell import frame_ops as frame_ops_module
from sim_backends.workcell import render_cache as render_cache_module
from sim_backends.workcell.frame_ops import scene_of
from sim_backends.workcell.item_tests import LazyBounds, facing, overlaps_any, shown
from sim_backends.workcell.object_draws import (
    _object_set,
    _one_sphere_bbox,
    _shaded_draws,
    _with_moved,
    cube_shape,
    object_draws,
)
from sim_backends.workcell.painter import (
    _marker_image,
    bgr,
    cube_sides,
    overlap,
    side_factor,
    sphere_colours,
    sphere_layers,
    warp_marker,
)
from sim_backends.workcell.projection import project_batch
from sim_backends.workcell.render import RenderCache, RenderParams, overhead_camera_pose, reference_render, render

CELL = default_workcell()
OVERHEAD = overhead_camera_pose()
EFFECTS = RenderParams(noise_sigma=2.0, blur_ksize=3, gain=1.05, offset=-4.0, seed=4)
CAMERAS = (PinholeCamera(), PinholeCamera(k1=-0.12, k2=0.03),
           PinholeCamera(fx=420, fy=430, cx=161, cy=119.5, width=320, height=240))


def _down_at(x: float, y: float, z: float, yaw: float = 0.0, tilt: float = 0.0) -> np.ndarray:
    """A camera at (x, y, z) looking down, turned by `yaw` and tipped by `tilt` about its x axis."""
    pose = overhead_camera_pose(z, (x, y))
    c, s = math.cos(yaw), math.sin(yaw)
    ct, st = math.cos(tilt), math.sin(tilt)
    pose[:3, :3] = pose[:3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) \
        @ np.array([[1.0, 0.0, 0.0], [0.0, ct, -st], [0.0, st, ct]])
    return pose


def _rng_state(rng: np.random.Generator) -> object:
    return rng.bit_generator.state


def _same_as_reference(cell: WorkCell, pose: np.ndarray, camera: PinholeCamera, params: RenderParams,
                       cache: RenderCache | None, seed: int = 0) -> None:
    rng_fast, rng_ref = np.random.default_rng(seed), np.random.default_rng(seed)
    fast = render(cell, pose, camera, params=params, rng=rng_fast, cache=cache)
    slow = reference_render(cell, pose, camera, params=params, rng=rng_ref)
    assert np.array_equal(fast, slow)
    assert _rng_state(rng_fast) == _rng_state(rng_ref)


def _moved(cell: WorkCell, rng: np.random.Generator) -> WorkCell:
    """Some objects shifted, lifted, turned, or hung over a box's hole (behind or inside its walls)."""
    objects = []
    for o in cell.objects:
        roll = rng.uniform()
        if roll < 0.4:
            objects.append(o)
        elif roll < 0.6 and cell.boxes:
            box = cell.boxes[int(rng.integers(len(cell.boxes)))]
            hole = box.square_hole_centre() if rng.uniform() < 0.5 else box.round_hole_centre()
            objects.append(replace(o, position=(float(hole[0] + rng.normal(0, 0.03)),
                                                float(hole[1] + rng.normal(0, 0.03)),
                                                max(0.0, float(hole[2] + rng.uniform(-0.1, 0.15))))))
        else:
            x, y, _ = o.position
            objects.append(replace(o, position=(x + float(rng.normal(0, 0.05)), y + float(rng.normal(0, 0.05)),
                                                float(rng.uniform(0.0, 0.45))), yaw=o.yaw + float(rng.normal(0, 0.4))))
    return replace(cell, objects=tuple(objects))


@pytest.mark.parametrize("seed", range(12))
def test_one_frame_is_the_reference_frame(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    cell = (CELL, pan_workcell(interference=True), random_workcell(seed + 1))[seed % 3]
    if seed % 2:
        cell = _moved(cell, rng)
    pose = random_view(rng, ("overhead", "gripper", "pan")[seed % 3])
    params = (RenderParams(), random_render_params(rng), RenderParams(shading=False), EFFECTS)[seed % 4]
    _same_as_reference(cell, pose, CAMERAS[seed % len(CAMERAS)], params, None, seed)


@pytest.mark.parametrize("pose", [_down_at(0.15, 0.0, 0.35, 0.3), _down_at(0.2, 0.05, 0.30, -0.5, 0.4),
                                  _down_at(0.3, 0.0, 0.25, 1.2, 1.3)], ids=["box_tops", "inside_boxes", "tilted"])
def test_clipped_views_are_the_reference_frame(pose: np.ndarray) -> None:
    """The camera at the boxes' tops, between them, or looking at the horizon: near-plane and guard-band
    clipping of many polygons."""
    for camera in CAMERAS[:2]:
        _same_as_reference(CELL, pose, camera, RenderParams(), RenderCache())


def test_a_cached_overhead_camera_paints_the_reference_frames() -> None:
    """Fixed pose, objects moving (carried, over and into boxes): every frame is the reference frame,
    the static layer is built twice at most, and the rng is drawn from as by the reference."""
    cache = RenderCache()
    rng_fast, rng_ref = np.random.default_rng(3), np.random.default_rng(3)
    moves = np.random.default_rng(5)
    cells = [CELL, CELL, CELL]
    for _ in range(12):
        cells.append(_moved(CELL, moves) if moves.uniform() < 0.7 else cells[-1])
    built = []
    original = render_cache_module.static_layer

    def counting(*args: object, **kwargs: object) -> object:
        built.append(1)
        return original(*args, **kwargs)  # type: ignore[arg-type]

    render_cache_module.static_layer = counting  # type: ignore[assignment]
    try:
        for cell in cells:
            fast = render(cell, OVERHEAD, params=EFFECTS, rng=rng_fast, cache=cache)
            assert np.array_equal(fast, reference_render(cell, OVERHEAD, params=EFFECTS, rng=rng_ref))
    finally:
        render_cache_module.static_layer = original  # type: ignore[assignment]
    assert len(built) == 2
    assert _rng_state(rng_fast) == _rng_state(rng_ref)


def test_a_cached_gripper_camera_paints_the_reference_frames_moving_and_still() -> None:
    cache = RenderCache()
    path = [_down_at(0.12 + 0.01 * k, -0.1 + 0.03 * k, 0.35 - 0.01 * k, 0.1 * k) for k in range(6)]
    poses = [path[0], *path, path[-1], path[-1], path[-1], path[2]]
    moves = np.random.default_rng(6)
    for k, pose in enumerate(poses):
        cell = _moved(CELL, moves) if k % 3 == 2 else CELL
        _same_as_reference(cell, pose, PinholeCamera(), RenderParams(), cache, k)


def test_frames_do_not_share_memory_with_the_cache() -> None:
    cache = RenderCache()
    first = [render(CELL, OVERHEAD, cache=cache) for _ in range(3)]
    for frame in first:
        frame[:] = 0
    again = render(CELL, OVERHEAD, cache=cache)
    assert np.array_equal(again, reference_render(CELL, OVERHEAD))
    shared = render(CELL, OVERHEAD)
    shared[:] = 0
    assert np.array_equal(render(CELL, OVERHEAD), again)


def test_clips_left_for_later_give_the_bounds_clipping_at_once_gives() -> None:
    """Box polygons wholly off the image are clipped only when a redraw asks for their bounds: the same
    bounds as clipping them with the rest (cameras at the boxes' tops, whose walls cross the near plane)."""
    rng = np.random.default_rng(9)
    scene = scene_of(CELL)
    deferred = 0
    for _ in range(60):
        pose = _down_at(float(rng.uniform(0.0, 0.4)), float(rng.uniform(-0.3, 0.3)), float(rng.uniform(0.3, 0.4)),
                        float(rng.uniform(-2, 2)), float(rng.uniform(-0.5, 0.5)))
        camera = PinholeCamera()
        wanted = np.append(facing(pose, scene.normals, scene.face_points), True)[scene.face_of]
        now = project_batch(pose, camera, scene.batch, wanted=wanted)
        later = project_batch(pose, camera, scene.batch, wanted=wanted, deferrable=scene.deferrable, margin_px=10.0)
        for i in range(len(scene.batch)):
            if i in later.deferred:
                deferred += 1
                assert later.late_bounds(i) == now.bounds[i]
                assert now.bounds[i] is None or not shown(np.array([now.bounds[i]]), camera)[0]
            else:
                assert later.bounds[i] == now.bounds[i] and np.array_equal(later.fixed(i), now.fixed(i))
    assert deferred > 0


def _low_views(rng: np.random.Generator, count: int) -> list[np.ndarray]:
    """Cameras low over the table, among and beside the boxes, yawed and tilted: most items lie off their
    images, some behind them, some across the near plane."""
    return [_down_at(float(rng.uniform(-0.1, 0.5)), float(rng.uniform(-0.45, 0.45)), float(rng.uniform(0.08, 0.45)),
                     float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(-0.9, 0.9))) for _ in range(count)]


@pytest.mark.parametrize("cell", [CELL, pan_workcell(interference=True), random_workcell(4)],
                         ids=["default", "pan", "random"])
def test_items_left_out_of_a_frame_show_nothing(cell: WorkCell) -> None:
    """What a new pose's batch leaves out (markers, flat items, boxes wholly off the image or behind the
    camera) shows nothing in the projection of the whole scene: no polygon touches the image, no marker is
    warped; and the frames are the reference frames."""
    rng = np.random.default_rng(21)
    scene = scene_of(cell)
    camera = PinholeCamera()
    left_out = 0
    for k, pose in enumerate(_low_views(rng, 80)):
        keep = frame_ops_module._kept(scene, pose, camera)
        assert keep[0]
        whole = project_batch(pose, camera, scene.batch)
        shows = shown(whole.corners, camera)
        corners = scene.batch.edges[-1]
        for g in np.flatnonzero(~keep).tolist():
            left_out += 1
            assert not any(shows[i] for i in scene.group_polygons[g])
            if 1 <= g <= len(scene.markers):  # a marker: behind the camera or off the image, as _paint_markers tests
                rows = slice(corners + 4 * (g - 1), corners + 4 * g)
                px = whole.pixels_of_vertices[rows]
                assert not whole.in_front[rows].all() or (px.max(axis=0) + 2 <= 0).any() or (
                    px.min(axis=0) - 2 >= (camera.width, camera.height)).any()
        if k % 8 == 0:
            _same_as_reference(cell, pose, camera, RenderParams(), RenderCache(), k)
    assert left_out > 80


def test_a_distorted_camera_leaves_nothing_out() -> None:
    camera = CAMERAS[1]
    pose = _down_at(0.3, 0.3, 0.2)
    assert frame_ops_module._kept(scene_of(CELL), pose, camera).all()
    _same_as_reference(CELL, pose, camera, RenderParams(), RenderCache())


def test_lazy_sphere_bounds_hold_the_layers_bbox_and_decide_overlaps_as_it_does() -> None:
    """An off-image sphere's lazy bbox lies within its outer bounds and holds its inner ones, and
    `overlaps_any` answers as the made bounds do, making them only when the outer and inner bounds do
    not decide."""
    rng = np.random.default_rng(8)
    spheres = [o for o in CELL.objects if o.kind == "sphere"]
    camera = PinholeCamera()
    lazy = 0
    for pose in _low_views(rng, 60):
        moved = [replace(o, position=(o.position[0] + float(rng.normal(0, 0.1)),
                                      o.position[1] + float(rng.normal(0, 0.1)), float(rng.uniform(0, 0.3))))
                 for o in spheres]
        for draw in object_draws(pose, camera, moved, True):
            if not isinstance(draw.bbox, LazyBounds):
                continue
            lazy += 1
            assert draw.ops == []
            bounds = draw.bbox
            boxes = [tuple(float(v) for v in np.sort(rng.uniform(-400, 1000, 2))) for _ in range(20)]
            boxes = [(a, c, b, d) for (a, b), (c, d) in zip(boxes[::2], boxes[1::2], strict=True)]
            exact = LazyBounds(bounds.outer, bounds.make).exact()
            for box in boxes:
                assert overlaps_any(box, [bounds]) == overlap(box, exact)
            x0, y0, x1, y1 = exact
            assert bounds.outer[0] <= x0 <= x1 <= bounds.outer[2] and bounds.outer[1] <= y0 <= y1 <= bounds.outer[3]
            assert bounds.inner is not None
            assert x0 <= bounds.inner[0] and y0 <= bounds.inner[1] and bounds.inner[2] <= x1 and bounds.inner[3] <= y1
    assert lazy > 20


def test_an_object_set_made_from_the_last_one_is_the_set_made_from_scratch() -> None:
    """One or two objects moved (a carried one), or equal objects rebuilt: the set derived from the last
    set holds what `_object_set` makes of the new objects; more moves, or a kind changed, are left to it."""
    moves = np.random.default_rng(12)
    before = CELL.objects
    found = _object_set(before)
    for step in range(16):
        objects = list(before)
        for k in moves.choice(len(objects), size=step % 3, replace=False).tolist():
            x, y, z = objects[k].position
            objects[k] = replace(objects[k], position=(x + float(moves.normal(0, 0.02)), y, z + 0.01 * step),
                                 yaw=objects[k].yaw + 0.1)
        if step % 4 == 3:  # equal objects, new instances
            objects = [replace(o) for o in objects]
        new = tuple(objects)
        derived = _with_moved(before, found, new)
        assert derived is not None
        fresh = _object_set(new)
        assert [o.colour for o in derived.spheres] == [o.colour for o in fresh.spheres]
        assert [s.colours for s in derived.shapes] == [s.colours for s in fresh.shapes]
        assert (derived.sizes, derived.slots) == (fresh.sizes, fresh.slots)
        for name in ("sphere_centres", "cube_points", "normals", "face_points", "centres"):
            assert np.array_equal(getattr(derived, name), getattr(fresh, name)), name
        before, found = new, derived
    assert _with_moved(before, found, tuple(replace(o, position=(0.0, 0.0, 0.0)) for o in before)) is None
    cube = next(k for k, o in enumerate(before) if o.kind == "cube")
    turned = tuple(replace(o, kind="sphere") if k == cube else o for k, o in enumerate(before))
    assert _with_moved(before, found, turned) is None
    assert _with_moved(before, found, before[:-1]) is None


def test_a_marker_warped_in_place_is_the_marker_warped_onto_a_copy_of_its_region() -> None:
    """`warp_marker` writes into the image's region itself: the pixels of warping onto a copy of the region
    and putting it back, for markers across the image's edges too."""
    rng = np.random.default_rng(21)
    camera = PinholeCamera()
    marker = CELL.markers[0]
    for _ in range(12):
        image = rng.integers(0, 256, (camera.height, camera.width, 3), dtype=np.uint8)
        centre = rng.uniform([-40.0, -40.0], [camera.width + 40.0, camera.height + 40.0])
        px = centre + rng.uniform(20.0, 90.0) * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) \
            + rng.normal(0.0, 4.0, (4, 2))
        expected = image.copy()
        x0, y0 = np.floor(px.min(axis=0) - 2).astype(int)
        x1, y1 = np.ceil(px.max(axis=0) + 2).astype(int)
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, camera.width), min(y1, camera.height)
        if x1 > x0 and y1 > y0:
            cell_px = max(2, round(float(np.linalg.norm(px[1] - px[0])) / 6))
            pad_cells = round(6 * marker.margin / marker.side * 0.8, 2)
            pad, side = round(pad_cells * cell_px), 6 * cell_px
            src = np.array([[pad, pad], [pad + side, pad], [pad + side, pad + side], [pad, pad + side]],
                           np.float32) - 0.5
            roi = expected[y0:y1, x0:x1].copy()
            cv2.warpPerspective(_marker_image(marker.id, cell_px, pad_cells),
                                cv2.getPerspectiveTransform(src, (px - (x0, y0)).astype(np.float32)),
                                (x1 - x0, y1 - y0), dst=roi, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
            expected[y0:y1, x0:x1] = roi
        warp_marker(image, camera, marker, px)
        assert np.array_equal(image, expected)


def test_a_cubes_shape_is_the_painters_cube() -> None:
    """`cube_shape` (numpy for the BLAS products, Python floats for the rest) gives the corners, normals and
    colours of `painter.cube_sides` and `painter.side_factor`, bit for bit, for cubes anywhere at any yaw."""
    rng = np.random.default_rng(31)
    base = next(o for o in CELL.objects if o.kind == "cube")
    for _ in range(300):
        cube = replace(base, size=float(rng.uniform(0.01, 0.08)), yaw=float(rng.uniform(-7.0, 7.0)),
                       position=(float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.6, 0.6)),
                                 float(rng.uniform(0.0, 0.5))))
        shape = cube_shape(cube)
        top, sides = cube_sides(cube)
        assert np.array_equal(shape.points, np.concatenate([face for face, _ in sides] + [top]))
        assert np.array_equal(shape.normals, np.array([normal for _, normal in sides]))
        assert np.array_equal(shape.face_points, np.array([face[3] for face, _ in sides]))
        assert list(shape.colours[1][:4]) == [bgr(cube.colour, side_factor(normal, True)) for _, normal in sides]
        assert list(shape.colours[0][:4]) == [bgr(cube.colour, side_factor(normal, False)) for _, normal in sides]


def test_a_lazy_spheres_bbox_is_the_bbox_of_its_shaded_draw() -> None:
    """The bbox a lazy sphere makes when asked for is the one `_shaded_draws` gives with the sphere's ops."""
    rng = np.random.default_rng(41)
    angles = np.linspace(0.0, 2 * math.pi, 96, endpoint=False)
    for _ in range(50):
        centre, radii = rng.uniform(-300.0, 900.0, 2), rng.uniform(0.5, 200.0, 2)
        outline = centre + radii * np.column_stack((np.cos(angles), np.sin(angles))) + rng.normal(0.0, 0.01, (96, 2))
        layers = sphere_layers(outline).transpose(2, 0, 1)[None]
        assert _one_sphere_bbox(outline) == _shaded_draws(layers, [sphere_colours("red", True)])[0][1]
