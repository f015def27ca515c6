"""The per-frame detector and S-FRA on rendered work cells: accuracy, centroids, precision, the hook."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.vision.classifier import ShapeClassifier
from control.vision.contours import Blob
from control.vision.pipeline import Detection, DetectorParams, ShapeDetector, detect
from control.vision.sfra import precision, sfra, svm_fra
from hil.tools.shape_dataset import PAN_SHAPE_LABELS, generate, item_labels, random_render_params
from sim_backends.workcell import WorkCell, default_workcell, pan_workcell, random_workcell
from sim_backends.workcell.render import RenderParams, overhead_camera_pose, project_centroids, render

NOMINAL_STANDOFF = 0.35  # m from the camera down to the object's top or the hole


@pytest.fixture(scope="session")
def tsai_model() -> ShapeClassifier:
    data = generate(11, 30, "tsai")
    assert len(data.labels) > 400 and min(data.counts().values()) > 60
    return ShapeClassifier("tsai", seed=11).fit(data.features, data.labels)


@pytest.fixture(scope="session")
def pan_model() -> ShapeClassifier:
    data = generate(12, 30, "pan")
    assert len(data.labels) > 150 and min(data.counts().values()) > 25
    return ShapeClassifier("pan", seed=12).fit(data.features, data.labels)


@pytest.mark.parametrize(("label_set", "scenes"), [("tsai", 12), ("pan", 20)])
def test_held_out_rendered_accuracy_is_at_least_99_percent(label_set: str, scenes: int, tsai_model: ShapeClassifier,
                                                          pan_model: ShapeClassifier) -> None:
    model = tsai_model if label_set == "tsai" else pan_model
    held_out = generate(1000 + scenes, scenes, label_set)
    predicted = np.array(model.predict(held_out.features))
    accuracy = float(np.mean(predicted == np.array(held_out.labels)))
    assert len(held_out.labels) >= 100 and accuracy >= 0.99, (len(held_out.labels), accuracy)


def _nearest(detections: list[Detection], uv: tuple[float, float]) -> tuple[Detection, float]:
    best = min(detections, key=lambda d: math.hypot(d.centroid[0] - uv[0], d.centroid[1] - uv[1]))
    return best, math.hypot(best.centroid[0] - uv[0], best.centroid[1] - uv[1])


def _views_over(cell: WorkCell) -> list[tuple[str, np.ndarray]]:
    """(item name, pose) with the camera NOMINAL_STANDOFF above each object's top and hole, on and off centre."""
    views = []
    for o in cell.objects:
        top = o.position[2] + o.size
        for dx, dy in ((0.0, 0.0), (0.03, 0.0), (0.0, -0.04), (0.04, 0.04)):
            above = (o.position[0] + dx, o.position[1] + dy)
            views.append((o.name, overhead_camera_pose(top + NOMINAL_STANDOFF, above)))
    for b in cell.boxes:
        for name, c in ((f"{b.name}_square", b.square_hole_centre()), (f"{b.name}_round", b.round_hole_centre())):
            views.append((name, overhead_camera_pose(c[2] + NOMINAL_STANDOFF, (c[0], c[1]))))
    return views


def test_centroids_at_the_nominal_depth_are_within_a_pixel_of_ground_truth(tsai_model: ShapeClassifier) -> None:
    cell = default_workcell()
    labels = item_labels(cell, "tsai")
    colours = {o.name: o.colour for o in cell.objects} | {f"{b.name}_{k}": b.colour for b in cell.boxes
                                                          for k in ("round", "square")}
    rng = np.random.default_rng(3)
    worst: dict[str, float] = {}
    for name, pose in _views_over(cell):
        truth = project_centroids(cell, pose)[name]
        image = render(cell, pose, params=RenderParams(noise_sigma=2.0), rng=rng)
        found, error = _nearest(detect(image, tsai_model), truth)
        assert (found.label, found.colour) == (labels[name], colours[name]), name
        worst[labels[name]] = max(worst.get(labels[name], 0.0), error)
    assert set(worst) == {"sphere", "cube", "round_hole", "square_hole"}
    assert max(worst.values()) < 1.0, worst


def test_overhead_view_of_the_default_cell_finds_every_object_and_hole(tsai_model: ShapeClassifier) -> None:
    cell = default_workcell()
    pose = overhead_camera_pose()
    image = render(cell, pose, params=RenderParams(noise_sigma=2.0, blur_ksize=3), rng=np.random.default_rng(0))
    detections = detect(image, tsai_model)
    truths = project_centroids(cell, pose)
    labels = item_labels(cell, "tsai")
    seen = [n for n, (u, v) in truths.items() if 10 < u < 630 and 10 < v < 470]
    assert len(seen) >= 14
    found = 0
    for name in seen:
        nearest, error = _nearest(detections, truths[name])
        if error < 2.0:
            assert nearest.label == labels[name], name
            found += 1
    # every object and hole: no object touches a box of its own colour in the default layout
    assert found == len(seen)
    assert len(detections) == found  # box faces are carriers; the markers and the table are no colour


def test_orientation_hook_is_called_for_each_detection(tsai_model: ShapeClassifier) -> None:
    cell = default_workcell()
    image = render(cell, overhead_camera_pose())
    calls: list[tuple[Blob, str]] = []

    def orient(blob: Blob, label: str, frame: np.ndarray) -> float | None:
        assert frame is image
        calls.append((blob, label))
        return 0.25 if label in ("cube", "square_hole") else None

    detector = ShapeDetector(tsai_model, DetectorParams(), orientation=orient)
    detections = detector(image)
    assert len(calls) == len(detections) > 0
    assert all((d.angle == 0.25) == (d.label in ("cube", "square_hole")) for d in detections)
    assert all(d.angle is None for d in detect(image, tsai_model))


def _aimed_pan_view(cell: WorkCell, rng: np.random.Generator) -> np.ndarray:
    centre = np.mean([t.position for t in cell.targets], axis=0)
    pose = overhead_camera_pose(float(rng.uniform(0.3, 0.42)), tuple(centre + rng.uniform(-0.02, 0.02, 2)))
    yaw = float(rng.uniform(-math.pi, math.pi))
    c, s = math.cos(yaw), math.sin(yaw)
    pose[:3, :3] = pose[:3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return pose


def _precision_counts(model: ShapeClassifier, interference: bool, views: int) -> dict[str, list[int]]:
    """[TP, FP] of S-FRA and SVM-FRA, and ["in view", 0]: targets whose centre is 40 px inside the image."""
    rng = np.random.default_rng(40 + interference)
    counts = {"sfra": [0, 0], "svm": [0, 0], "in_view": [0, 0]}
    for i in range(views):
        if i % 2 == 0:
            cell = pan_workcell(interference)
        else:
            cell = random_workcell(500 + i, kinds=(), boxes=False, targets=True, cables=2 * interference,
                                   clutter=3 * interference)
        pose = _aimed_pan_view(cell, rng)
        image = render(cell, pose, params=random_render_params(rng), rng=rng)
        truth = project_centroids(cell, pose)
        targets = [(PAN_SHAPE_LABELS[t.shape], truth[t.name]) for t in cell.targets if t.name in truth]
        counts["in_view"][0] += sum(40 < u < 600 and 40 < v < 440 for _lab, (u, v) in targets)
        for key, found in (("sfra", sfra(image, model)), ("svm", svm_fra(image, model))):
            for d in found:
                hit = any(lab == d.label and math.hypot(uv[0] - d.centroid[0], uv[1] - d.centroid[1]) < 2.0
                          for lab, uv in targets)
                counts[key][0 if hit else 1] += 1
    return counts


def test_without_interference_both_recognisers_are_precise(pan_model: ShapeClassifier) -> None:
    counts = _precision_counts(pan_model, interference=False, views=10)
    assert counts["sfra"][0] >= 0.95 * counts["in_view"][0], counts
    assert precision(*counts["sfra"]) >= 0.98 and precision(*counts["svm"]) >= 0.98


def test_with_interference_sfra_stays_precise_and_svm_fra_does_not(pan_model: ShapeClassifier) -> None:
    counts = _precision_counts(pan_model, interference=True, views=16)
    (tp_s, fp_s), (_tp_v, fp_v) = counts["sfra"], counts["svm"]
    p_sfra, p_svm = precision(tp_s, fp_s), precision(*counts["svm"])
    assert tp_s >= 0.9 * counts["in_view"][0], counts
    assert p_sfra >= 0.98, counts
    assert fp_v > 0 and p_svm <= p_sfra - 0.05, counts


def test_gripper_camera_cube_angle_matches_the_bench_convention(tsai_model: ShapeClassifier) -> None:
    """Renderer -> detector -> `projection_orientation` gives `image_angle_of_square`, the angle the
    reactive law's orientation_error_ibvs takes (object yaw minus tool yaw, modulo 90 deg)."""
    from control.kinematics import TSAI_GEOMETRY, ToolPose, forward, solve_tsai, tsai_arm
    from control.vision.pipeline import projection_orientation
    from hil.emulated.point_bench import PointBenchConfig
    from sim_backends.pinhole import image_angle_of_square

    cell = default_workcell()
    for name, tool_yaw in (("yellow_cube", -0.6), ("green_cube", 0.35), ("blue_cube", 1.0), ("red_cube", 0.0)):
        obj = next(o for o in cell.objects if o.name == name)
        ik = solve_tsai(TSAI_GEOMETRY, ToolPose(obj.position[0], obj.position[1], 0.30, tool_yaw))
        assert ik.q is not None
        pose = PointBenchConfig().mount(object_z=obj.visible_height).camera_pose(forward(tsai_arm(TSAI_GEOMETRY), ik.q))
        found, error = _nearest(detect(render(cell, pose), tsai_model, orientation=projection_orientation),
                                project_centroids(cell, pose)[name])
        assert error < 1.0 and found.label == "cube" and found.angle is not None, name
        expected = image_angle_of_square(obj.yaw, pose)
        assert abs((found.angle - expected + math.pi / 4) % (math.pi / 2) - math.pi / 4) < math.radians(1.0), name
        assert abs((expected - (obj.yaw - tool_yaw) + math.pi / 4) % (math.pi / 2) - math.pi / 4) < 1e-9


def test_cube_angle_has_no_dead_band_near_square(tsai_model: ShapeClassifier) -> None:
    """Within a degree or two of square, where the wrist servo ends, the frame's soft mask keeps the
    angle within 0.3 deg; the thresholded top face alone reads ~1 deg as 0 (a dead band)."""
    from control.kinematics import TSAI_GEOMETRY, ToolPose, forward, solve_tsai, tsai_arm
    from control.vision.orientation import estimate_orientation_projection
    from control.vision.pipeline import candidate_blobs, projection_orientation, top_face
    from hil.emulated.point_bench import PointBenchConfig
    from sim_backends.pinhole import image_angle_of_square

    cell = default_workcell()
    obj = next(o for o in cell.objects if o.name == "green_cube")
    dead = []
    for offset_deg in (-2.0, -1.2, -0.6, 0.6, 1.2, 2.0):
        tool_yaw = obj.yaw - math.radians(offset_deg)
        ik = solve_tsai(TSAI_GEOMETRY, ToolPose(obj.position[0], obj.position[1], 0.30, tool_yaw))
        assert ik.q is not None
        pose = PointBenchConfig().mount(object_z=obj.visible_height).camera_pose(forward(tsai_arm(TSAI_GEOMETRY), ik.q))
        image = render(cell, pose, rng=np.random.default_rng(3))
        expected = image_angle_of_square(obj.yaw, pose)
        found, _error = _nearest(detect(image, tsai_model, orientation=projection_orientation),
                                 project_centroids(cell, pose)[obj.name])
        assert found.angle is not None
        assert abs(math.degrees(found.angle - expected)) < 0.3, offset_deg
        blobs, hsv = candidate_blobs(image)
        blob = min((b for b in blobs if b.colour == "green" and not b.hole),
                   key=lambda b: math.hypot(b.centroid[0] - found.centroid[0], b.centroid[1] - found.centroid[1]))
        hard = estimate_orientation_projection((top_face(blob, hsv) or blob).region, "square").angle_rad
        dead.append(abs(math.degrees(hard - expected)))
    assert max(dead) > 0.5  # the thresholded region alone misses by more than half a degree


@pytest.mark.parametrize("image", [np.zeros((0, 0, 3), np.uint8), np.zeros((20, 20), np.uint8),
                                   np.zeros((20, 20, 3), np.float32), np.zeros((20, 20, 4), np.uint8)],
                         ids=["empty", "grey", "float", "bgra"])
def test_bad_frames_are_one_value_error_not_an_opencv_assertion(image: np.ndarray,
                                                                pan_model: ShapeClassifier) -> None:
    from control.vision.calibration import detect_markers
    from control.vision.sfra import SfraParams

    with pytest.raises(ValueError, match="image"):
        detect(image, pan_model)
    for channel in ("grey", "ink"):
        with pytest.raises(ValueError, match="BGR uint8"):
            sfra(image, pan_model, params=SfraParams(channel=channel))
    if image.ndim != 2:
        with pytest.raises(ValueError, match="uint8"):
            detect_markers(image)
