"""The rendered work cell: determinism, sub-pixel blob centroids for both cameras, distortion, labels."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from control.kinematics import TSAI_GEOMETRY, ToolPose, forward, solve_tsai, tsai_arm
from hil.emulated.point_bench import PointBenchConfig
from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell import PALETTE, SceneObject, WorkCell, default_workcell, pan_workcell
from sim_backends.workcell.render import (
    RenderParams,
    overhead_camera_pose,
    project_centroids,
    render,
    render_labels,
)

CELL = default_workcell()
OVERHEAD = overhead_camera_pose()


def _gripper_pose_over(x: float, y: float, object_z: float, yaw: float = 0.0, z_move: float = 0.30) -> np.ndarray:
    config = PointBenchConfig()
    ik = solve_tsai(TSAI_GEOMETRY, ToolPose(x, y, z_move, yaw))
    assert ik.ok and ik.q is not None
    return config.mount(object_z=object_z).camera_pose(forward(tsai_arm(TSAI_GEOMETRY), ik.q))


def _blob_centroid(image: np.ndarray, cell: WorkCell, pose: np.ndarray, name: str, colour: str,
                   camera: PinholeCamera | None = None, top_only: bool = False) -> np.ndarray:
    """Centroid of the pixels of `colour` (hue and saturation; the cube's bright top only with `top_only`)
    inside the object's own label region grown by 3 px (so a same-coloured box cannot leak in)."""
    labels, names = render_labels(cell, pose, camera)
    roi = cv2.dilate((labels == names.index(name)).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV).astype(float)
    ref = cv2.cvtColor(np.uint8([[PALETTE[colour]]]), cv2.COLOR_BGR2HSV)[0, 0].astype(float)
    table = cv2.cvtColor(np.uint8([[PALETTE["table"]]]), cv2.COLOR_BGR2HSV)[0, 0].astype(float)
    hue_ok = np.abs((hsv[..., 0] - ref[0] + 90) % 180 - 90) < 12
    mask = roi & hue_ok & (hsv[..., 1] > (ref[1] + table[1]) / 2)
    if top_only:
        mask &= hsv[..., 2] > 0.7 * ref[2]  # sides are at most 0.46 of the top's brightness
    v, u = np.nonzero(mask)
    assert len(u) > 50
    return np.array([u.mean(), v.mean()])


def test_render_is_deterministic_for_a_seed() -> None:
    params = RenderParams(noise_sigma=3.0, blur_ksize=3, gain=1.1, offset=-8.0, seed=5)
    a = render(CELL, OVERHEAD, params=params, rng=np.random.default_rng(1))
    b = render(CELL, OVERHEAD, params=params, rng=np.random.default_rng(1))
    c = render(CELL, OVERHEAD, params=params, rng=np.random.default_rng(2))
    assert a.shape == (480, 640, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    clean = render(CELL, OVERHEAD).astype(float)
    assert 1.5 < np.std(render(CELL, OVERHEAD, params=RenderParams(noise_sigma=3.0), rng=np.random.default_rng(0))
                        .astype(float) - clean) < 3.5


@pytest.mark.parametrize("obj", CELL.objects, ids=lambda o: o.name)
def test_overhead_blob_centroid_matches_ground_truth(obj: SceneObject) -> None:
    image = render(CELL, OVERHEAD)
    truth = np.array(project_centroids(CELL, OVERHEAD)[obj.name])
    found = _blob_centroid(image, CELL, OVERHEAD, obj.name, obj.colour, top_only=obj.kind == "cube")
    assert np.linalg.norm(found - truth) < 0.5


@pytest.mark.parametrize("name", ["red_sphere", "blue_cube", "yellow_cube", "green_sphere"])
def test_gripper_camera_sees_the_object_under_the_tool_at_x_ref(name: str) -> None:
    obj = next(o for o in CELL.objects if o.name == name)
    pose = _gripper_pose_over(obj.position[0], obj.position[1], obj.visible_height, yaw=0.2)
    truth = np.array(project_centroids(CELL, pose)[name])
    found = _blob_centroid(render(CELL, pose), CELL, pose, name, obj.colour, top_only=obj.kind == "cube")
    assert np.linalg.norm(truth - np.array(PointBenchConfig().x_ref)) < (0.05 if obj.kind == "cube" else 0.5)
    assert np.linalg.norm(found - truth) < 0.5


def test_cube_top_edge_angle_follows_yaw() -> None:
    obj = next(o for o in CELL.objects if o.name == "yellow_cube")
    pose = _gripper_pose_over(obj.position[0], obj.position[1], obj.visible_height)
    labels, names = render_labels(CELL, pose)
    image = render(CELL, pose)
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    mask = ((labels == names.index(obj.name)) & (hsv[..., 2] > 180)).astype(np.uint8)
    contour = max(cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0], key=cv2.contourArea)
    angle = cv2.minAreaRect(contour)[2]
    # image x = world +y, image y = world +x at tool yaw 0: an edge at world yaw a appears at 90 - a deg
    expected = (90.0 - np.degrees(obj.yaw)) % 90.0
    assert abs((angle - expected + 45) % 90 - 45) < 1.0


def test_distortion_moves_pixels_radially() -> None:
    plain, barrel = PinholeCamera(), PinholeCamera(k1=-0.2, k2=0.05)
    point = np.array([0.45, 0.30, 0.0])
    a, b = plain.project_points(OVERHEAD, point)[0], barrel.project_points(OVERHEAD, point)[0]
    x = (a - (plain.cx, plain.cy)) / plain.fx
    r2 = float(x @ x)
    assert np.allclose(b - (320, 240), (a - (320, 240)) * (1 - 0.2 * r2 + 0.05 * r2 * r2))
    assert np.linalg.norm(b - (320, 240)) < np.linalg.norm(a - (320, 240))
    obj = SceneObject("far_sphere", "sphere", "red", (0.50, 0.36, 0.0), 0.04)
    cell = WorkCell(objects=(obj,))
    truth_plain = np.array(project_centroids(cell, OVERHEAD, plain)[obj.name])
    truth = np.array(project_centroids(cell, OVERHEAD, barrel)[obj.name])
    assert np.linalg.norm(truth - truth_plain) > 5.0
    found = _blob_centroid(render(cell, OVERHEAD, barrel), cell, OVERHEAD, obj.name, obj.colour, barrel)
    assert np.linalg.norm(found - truth) < 0.5


def test_labels_cover_objects_holes_and_targets() -> None:
    labels, names = render_labels(CELL, OVERHEAD)
    present = {names[i] for i in np.unique(labels)}
    assert {o.name for o in CELL.objects} <= present
    assert {"red_box_round", "red_box_square", "marker0", "table"} <= present
    pan = pan_workcell(interference=True)
    pose = _gripper_pose_over(0.30, 0.0, 0.0)
    labels, names = render_labels(pan, pose)
    present = {names[i] for i in np.unique(labels)}
    assert {t.name for t in pan.targets} | {"cable0", "orange_blob"} <= present


def test_pan_targets_render_at_their_ground_truth_centroids() -> None:
    pan = pan_workcell(interference=False)
    pose = _gripper_pose_over(0.30, 0.0, 0.0)
    image = render(pan, pose)
    truth = project_centroids(pan, pose)
    for t in pan.targets:
        found = _blob_centroid(image, pan, pose, t.name, t.colour)
        assert np.linalg.norm(found - np.array(truth[t.name])) < 0.5, t.name
def test_overhead_camera_sees_every_object_of_the_default_cell_whole() -> None:
    labels, names = render_labels(CELL, OVERHEAD)
    for obj in CELL.objects:
        alone, alone_names = render_labels(WorkCell(objects=(obj,)), OVERHEAD)
        whole = int((alone == alone_names.index(obj.name)).sum())
        assert int((labels == names.index(obj.name)).sum()) == whole > 300, obj.name
