"""TrackedDetector: the window's detections are the full frame's, exactly; fallback, lost track, cut blobs, reset."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from control.vision.classifier import ShapeClassifier
from control.vision.pipeline import Detection, ShapeDetector, projection_orientation
from control.vision.tracking import TrackedDetector
from hil.tools.shape_dataset import generate, random_render_params, random_view
from sim_backends.workcell import WorkCell, default_workcell, random_workcell
from sim_backends.workcell.render import overhead_camera_pose, render


@pytest.fixture(scope="module")
def detector() -> ShapeDetector:
    data = generate(0, 5, "tsai")
    return ShapeDetector(ShapeClassifier("tsai").fit(data.features, data.labels), orientation=projection_orientation)


def _same(a: Detection, b: Detection) -> bool:
    return ((a.label, a.colour, a.centroid, a.area, a.angle) == (b.label, b.colour, b.centroid, b.area, b.angle)
            and np.array_equal(a.contour, b.contour))


def _of(detections: list[Detection], colour: str, label: str) -> list[Detection]:
    return [d for d in detections if d.colour == colour and d.label == label]


def _view_over(cell: WorkCell, name: str, dx: float = 0.0, dy: float = 0.0, height: float = 0.35,
               scene: WorkCell | None = None) -> np.ndarray:
    """The gripper camera `height` above the object's top, (dx, dy) [m] off it, looking at `scene` (or the cell)."""
    obj = next(o for o in cell.objects if o.name == name)
    pose = overhead_camera_pose(obj.position[2] + obj.size + height, (obj.position[0] + dx, obj.position[1] + dy))
    return render(scene or cell, pose, rng=np.random.default_rng(0))


def test_every_tracked_detection_is_the_full_frame_one_on_rendered_views(detector: ShapeDetector) -> None:
    rng = np.random.default_rng(5)
    objects = in_window = 0
    for i in range(24):
        frame = render(random_workcell(70 + i % 9), random_view(rng, "overhead" if i % 4 == 0 else "gripper"),
                       params=random_render_params(rng), rng=rng)
        full = detector(frame)
        for d in full:
            tracker = TrackedDetector(detector, anchor=d.centroid)
            whole = tracker.detect(frame, d.colour, d.label)  # no track yet: the frame, for this colour only
            assert tracker.last_search == "full"
            assert len(whole) == len(_of(full, d.colour, d.label))
            assert all(_same(a, b) for a, b in zip(whole, _of(full, d.colour, d.label), strict=True))
            tracked = tracker.detect(frame, d.colour, d.label)
            assert any(_same(t, d) for t in tracked), (i, d.label, d.colour, d.centroid)
            assert all(any(_same(t, f) for f in full) for t in tracked)
            objects += 1
            in_window += tracker.last_search == "roi"
    assert objects > 120 and in_window >= 0.95 * objects, (objects, in_window)


def test_an_object_moving_a_few_pixels_a_frame_stays_in_the_window(detector: ShapeDetector) -> None:
    rng = np.random.default_rng(8)
    for seed in range(3):
        cell = random_workcell(200 + seed)
        obj = cell.objects[seed]
        tracker = TrackedDetector(detector)
        target = np.array(obj.position[:2])
        start = target + np.array([0.03, -0.02])
        step = 0.0025 * (target - start) / np.hypot(*(target - start))  # 2.5 mm a frame at 0.35 m: about 4 px
        for k in range(6):
            xy = start + k * step
            pose = overhead_camera_pose(obj.position[2] + obj.size + 0.35, (float(xy[0]), float(xy[1])))
            frame = render(cell, pose, params=random_render_params(rng), rng=rng)
            tracked = tracker.detect(frame, obj.colour, obj.kind)
            assert tracker.last_search == ("full" if k == 0 else "roi")
            full = _of(detector(frame), obj.colour, obj.kind)
            assert tracked and all(any(_same(t, f) for f in full) for t in tracked)


def test_an_object_that_jumps_out_of_the_window_is_found_in_the_full_frame(detector: ShapeDetector) -> None:
    cell = default_workcell()
    obj = cell.objects[0]
    tracker = TrackedDetector(detector)
    assert tracker.detect(_view_over(cell, obj.name), obj.colour, obj.kind)
    far = _view_over(cell, obj.name, 0.09, -0.11)  # the object ~150 px away in the image
    (det,) = tracker.detect(far, obj.colour, obj.kind)
    assert tracker.last_search == "full" and len(tracker.last_windows) >= 2
    (truth,) = _of(detector(far), obj.colour, obj.kind)
    assert _same(det, truth)
    assert tracker.detect(far, obj.colour, obj.kind) and tracker.last_search == "roi"


def test_a_lost_track_gives_nothing_and_the_next_call_searches_the_full_frame(detector: ShapeDetector) -> None:
    cell = default_workcell()
    obj = cell.objects[1]
    tracker = TrackedDetector(detector)
    assert tracker.detect(_view_over(cell, obj.name), obj.colour, obj.kind) and tracker.window is not None
    gone = replace(cell, objects=tuple(o for o in cell.objects if o.name != obj.name))
    assert tracker.detect(_view_over(cell, obj.name, scene=gone), obj.colour, obj.kind) == []
    assert tracker.last_search == "full" and tracker.window is None
    back = _view_over(cell, obj.name, 0.01, 0.0)
    (det,) = tracker.detect(back, obj.colour, obj.kind)
    assert tracker.last_search == "full" and _same(det, _of(detector(back), obj.colour, obj.kind)[0])


@pytest.mark.parametrize("shift", [(14, 0), (-12, 9), (0, -15)])
def test_an_object_cut_by_the_window_edge_is_measured_as_in_the_full_frame(detector: ShapeDetector,
                                                                          shift: tuple[int, int]) -> None:
    cell = default_workcell()
    cube = next(o for o in cell.objects if o.kind == "cube")
    frame = _view_over(cell, cube.name, 0.02, 0.01)
    tracker = TrackedDetector(detector, margin_px=2)  # a small margin: the moved cube straddles the window edge
    assert tracker.detect(frame, cube.colour, cube.kind)
    moved = np.roll(frame, shift, axis=(1, 0))
    (det,) = tracker.detect(moved, cube.colour, cube.kind)
    assert len(tracker.last_windows) >= 2  # the first window cut the cube: it grew (or fell back)
    (truth,) = _of(detector(moved), cube.colour, cube.kind)
    assert _same(det, truth) and det.angle is not None and math.isfinite(det.angle)


def test_reset_and_another_object_start_from_the_full_frame(detector: ShapeDetector) -> None:
    cell = default_workcell()
    first, second = cell.objects[0], cell.objects[3]
    frame = _view_over(cell, first.name, 0.0, 0.04, height=0.45)
    tracker = TrackedDetector(detector)
    tracker.detect(frame, first.colour, first.kind)
    tracker.detect(frame, first.colour, first.kind)
    assert tracker.last_search == "roi"
    tracker.reset()
    assert tracker.window is None and tracker.last_search == "none"
    tracker.detect(frame, first.colour, first.kind)
    assert tracker.last_search == "full"
    found = tracker.detect(frame, second.colour, second.kind)  # another colour and label: no window of its own
    assert tracker.last_search == "full"
    assert len(found) == len(_of(detector(frame), second.colour, second.kind))
    with pytest.raises(ValueError, match="unknown colour"):
        tracker.detect(frame, "purple", "cube")
