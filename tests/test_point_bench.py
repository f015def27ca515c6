"""Closed loop on the emulated pulse card with the simple point world (Tsai Figs. 12 and 13)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from control.kinematics import TSAI_5DOF, ToolPose, forward, solve_tsai
from control.task import PickPlaceTask, TaskState, table_v_functions
from hil.emulated.point_bench import PointBenchConfig, pick_and_place, point_bench, servo_to_point
from hil.run.trajectory import READY_POSE
from sim_backends.pinhole import GripperCameraMount, PinholeCamera, image_angle_of_square
from sim_backends.point_world import PointHole, PointObject, PointWorld

EPSILON_PX = 3.0  # Table V: epsilon of f1


def _cube() -> PointObject:
    # 0.03 m out and 0.04 m sideways of the ready pose: about 86 px of image error at the start.
    return PointObject("red_cube", "cube", np.array([0.33, 0.04, 0.0]), yaw=0.3)


def _servo(kind: str, periods: int = 400) -> tuple[np.ndarray, list[bool], list[bool]]:
    obj = _cube()
    with point_bench(PointWorld([obj], [])) as bench:
        bench.move_to(READY_POSE)
        f1, _f2, f3 = table_v_functions(kind)  # type: ignore[arg-type]
        trace = servo_to_point(bench, obj, f1, f3, periods)
    return np.array(trace.image_error), trace.moving, trace.truncated


def test_ideal_s_function_stalls_on_the_card_min_pulse_rate() -> None:
    """Fig. 12: the ideal S-function's speeds fall under the start rate and the card truncates them."""
    error, moving, truncated = _servo("ideal")
    assert error[0] > 80.0
    assert error[-1] > 2 * EPSILON_PX  # a steady-state error the controller cannot remove
    assert not any(moving[-200:])  # the arm stands still...
    assert all(truncated[-200:])  # ...because the card truncates every command it gets
    assert np.ptp(error[-200:]) == 0.0


def test_hardware_aware_s_function_converges_inside_epsilon() -> None:
    """Fig. 13: s_min keeps the commanded speed above the start rate until the error is inside epsilon."""
    error, moving, _truncated = _servo("hardware_aware")
    converged = np.nonzero(error <= EPSILON_PX)[0]
    assert converged.size and converged[0] < 300  # within 6 s at Ts = 20 ms
    assert error[-1] <= EPSILON_PX
    assert not any(moving[-50:])


@pytest.mark.parametrize(("kind", "hole_kind", "hole_z"), [("sphere", "round", 0.27), ("cube", "square", 0.35)])
def test_state_machine_places_one_object(kind: str, hole_kind: str, hole_z: float) -> None:
    obj = PointObject(f"red_{kind}", kind, np.array([0.33, 0.04, 0.0]), yaw=0.3)  # type: ignore[arg-type]
    hole_yaw = math.radians(20.0)
    hole = PointHole(f"red_{hole_kind}", hole_kind, np.array([0.20, -0.20, hole_z]), yaw=hole_yaw)  # type: ignore[arg-type]
    decoy = PointHole("blue_round" if kind == "cube" else "blue_square", "round" if kind == "cube" else "square",
                      np.array([0.25, 0.20, hole_z]))
    world = PointWorld([obj], [hole, decoy])
    with point_bench(world) as bench:
        bench.move_to(READY_POSE)
        # The overhead camera's estimate of the object is 1.4 cm off; the gripper camera fixes it.
        task = PickPlaceTask(kind, (0.32, 0.05), (0.20, -0.20),  # type: ignore[arg-type]
                             hole_theta=hole_yaw if kind == "cube" else None)
        run = pick_and_place(bench, obj, task)
    assert run.state is TaskState.DONE, run.history[-1].reason
    assert run.periods < 1500  # 30 s of bench time
    states = [t.to_state for t in run.history]
    expected = [TaskState.ALIGN_OBJECT, TaskState.DESCEND_TO_PICK, TaskState.GRIP, TaskState.LIFT,
                TaskState.MOVE_TO_HOLE]
    expected += [TaskState.ALIGN_WITH_HOLE] if kind == "cube" else []
    expected += [TaskState.DESCEND_TO_PLACE, TaskState.RELEASE, TaskState.RETREAT, TaskState.DONE]
    assert states == expected
    reasons = {t.from_state: t.reason for t in run.history}
    assert "stationary for" in reasons[TaskState.MOVE_ABOVE_OBJECT]
    assert re.search(r"image error \d+\.\d px <= 3\.0 px", reasons[TaskState.ALIGN_OBJECT])
    assert reasons[TaskState.GRIP].startswith("gripper closed")
    assert reasons[TaskState.RELEASE].startswith("gripper open")
    assert [(p.object, p.hole, p.correct) for p in run.placements] == [(obj.name, hole.name, True)]
    if kind == "cube":
        error = (obj.yaw - hole_yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4
        assert abs(error) <= math.radians(3.0)


def test_mount_puts_the_point_under_the_tool_on_the_reference_pixel() -> None:
    config = PointBenchConfig()
    q = solve_tsai(config.geometry, READY_POSE).q
    assert q is not None
    tool = forward(TSAI_5DOF, q)
    camera_pose = config.mount().camera_pose(tool)
    below = tool[:3, 3] - np.array([0.0, 0.0, config.z_move])
    pixel = config.camera.project(camera_pose, below)
    assert pixel is not None and np.allclose(pixel, config.x_ref, atol=1e-9)
    # The camera axes are those eq. 8's M(theta) assumes: x_c = (-sin, cos, 0), y_c = (cos, sin, 0).
    yaw = 0.7
    q_yawed = solve_tsai(config.geometry, ToolPose(0.3, 0.05, 0.3, yaw)).q
    assert q_yawed is not None
    pose = config.mount().camera_pose(forward(TSAI_5DOF, q_yawed))
    assert np.allclose(pose[:3, 0], [-math.sin(yaw), math.cos(yaw), 0.0], atol=1e-9)
    assert np.allclose(pose[:3, 1], [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-9)
    assert np.allclose(pose[:3, 2], [0.0, 0.0, -1.0], atol=1e-9)


def test_image_angle_follows_object_yaw_minus_tool_yaw() -> None:
    mount = GripperCameraMount(behind=0.04, above=0.05)
    for tool_yaw, cube_yaw in [(0.0, 0.2), (0.5, 0.2), (-1.0, 0.6), (2.0, -0.3)]:
        q = solve_tsai(PointBenchConfig().geometry, ToolPose(0.3, 0.0, 0.3, tool_yaw)).q
        assert q is not None
        angle = image_angle_of_square(cube_yaw, mount.camera_pose(forward(TSAI_5DOF, q)))
        expected = (cube_yaw - tool_yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4
        assert angle == pytest.approx(expected, abs=1e-9)


def test_projection_rejects_points_behind_or_off_the_image() -> None:
    camera = PinholeCamera()
    looking_down = np.diag([1.0, -1.0, -1.0, 1.0])
    looking_down[:3, 3] = [0.0, 0.0, 1.0]
    assert camera.project(looking_down, np.array([0.0, 0.0, 2.0])) is None  # behind
    assert camera.project(looking_down, np.array([5.0, 0.0, 0.0])) is None  # off the image
    assert np.allclose(camera.project(looking_down, np.array([0.0, 0.0, 0.0])), [320.0, 240.0])


def test_judge_names_wrong_hole_misaligned_cube_and_miss() -> None:
    holes = [PointHole("round", "round", np.array([0.2, 0.0, 0.27])),
             PointHole("square", "square", np.array([0.2, 0.2, 0.35]), yaw=0.0)]
    cases = [
        ("cube", np.array([0.2, 0.0, 0.27]), 0.0, "a cube does not fit the round hole"),
        ("cube", np.array([0.2, 0.2, 0.35]), math.radians(10.0), "cube 10.0 deg off the square hole"),
        ("sphere", np.array([0.5, 0.5, 0.27]), 0.0, "released outside every hole"),
        ("cube", np.array([0.2, 0.205, 0.35]), math.radians(91.0), "in square, 5.0 mm off centre"),
    ]
    for kind, where, yaw, reason in cases:
        obj = PointObject("o", kind, np.array([0.0, 0.0, 0.0]))  # type: ignore[arg-type]
        world = PointWorld([obj], holes)
        world.step(np.zeros(3), 0.0, 1.0)
        assert world.held is obj
        world.step(where, yaw, 0.0)
        assert world.placements[-1].reason == reason
        assert world.placements[-1].correct is reason.startswith("in ")
