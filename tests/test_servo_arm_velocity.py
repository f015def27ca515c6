"""control.servo.arm_velocity and fast_jacobian: the camera-to-tool velocity twist matrix against finite
differences of poses, the fast Jacobian against control.kinematics.jacobian, and camera twist -> joint
velocities on the HIWIN RA605 (Pan et al. eqs. 5-6) at the bench's ready pose and near a singularity."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from test_servo_interaction import se3_exp

from control.kinematics import HIWIN_RA605, TSAI_5DOF, DHArm, forward, jacobian
from control.servo import FastJacobian, JointVelocity, velocity_twist
from hil.run.config import load_bench
from sim_backends.pinhole import GripperCameraMount

BENCH_FILE = Path(__file__).parents[1] / "hil" / "configs" / "can_ra605.toml"


def _tool_from_camera() -> np.ndarray:
    """The gripper camera 5 cm ahead of the flange along z_tool, image x along -y_tool, image y along x_tool."""
    t = np.eye(4)
    t[:3, :3] = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    t[2, 3] = 0.05
    return t


TOOL_FROM_CAMERA = _tool_from_camera()


@pytest.fixture(scope="module")
def ra605() -> tuple[DHArm, np.ndarray]:
    """The bench's RA605 model and its joints at the ready pose (tool pointing down)."""
    arm_model = load_bench(BENCH_FILE).arm
    q = arm_model.solve(arm_model.ready, np.zeros(arm_model.dh.n)).q
    assert q is not None
    return arm_model.dh, q


def _body_rate(pose: object, h: float = 1e-6) -> np.ndarray:
    """(v, w) of a pose path p(t) in its own frame at t = 0, by central differences of p(0)^-1 p(+-h)."""
    p0 = pose(0.0)  # type: ignore[operator]
    inv = np.linalg.inv(p0)
    d = (inv @ pose(h) - inv @ pose(-h)) / (2 * h)  # type: ignore[operator]
    return np.concatenate([d[:3, 3], [d[2, 1], d[0, 2], d[1, 0]]])


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    return se3_exp(rng.normal(scale=[0.1, 0.1, 0.1, 1.0, 1.0, 1.0]))


def test_camera_rotation_is_the_benchs_gripper_camera() -> None:
    mount = GripperCameraMount(behind=0.0, above=0.0)
    np.testing.assert_array_equal(TOOL_FROM_CAMERA[:3, :3], mount.camera_pose(np.eye(4))[:3, :3])


def test_velocity_twist_matches_finite_differences() -> None:
    """Move the camera by exp(t twist) in its own frame; the tool, rigidly attached, moves with V twist."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        tool_from_camera, base_from_tool = _random_pose(rng), _random_pose(rng)
        camera_from_tool = np.linalg.inv(tool_from_camera)
        twist = rng.normal(size=6)

        def tool_path(t: float, twist: np.ndarray = twist, tc: np.ndarray = tool_from_camera,
                      bt: np.ndarray = base_from_tool, ct: np.ndarray = camera_from_tool) -> np.ndarray:
            return bt @ tc @ se3_exp(t * twist) @ ct

        np.testing.assert_allclose(velocity_twist(tool_from_camera) @ twist, _body_rate(tool_path), atol=1e-8)


def test_velocity_twist_layout() -> None:
    v = velocity_twist(TOOL_FROM_CAMERA)
    r = TOOL_FROM_CAMERA[:3, :3]
    np.testing.assert_array_equal(v[:3, :3], r)
    np.testing.assert_array_equal(v[3:, 3:], r)
    np.testing.assert_array_equal(v[3:, :3], np.zeros((3, 3)))
    # turning about the camera's x axis (-y_tool) swings the tool origin, 5 cm behind on the axis, along +x_tool
    np.testing.assert_allclose(v @ [0.0, 0.0, 0.0, 1.0, 0.0, 0.0], [0.05, 0.0, 0.0, 0.0, -1.0, 0.0], atol=1e-17)


@pytest.mark.parametrize("bad", [np.eye(3), np.diag([1.0, 1.0, -1.0, 1.0]), np.full((4, 4), np.nan),
                                 np.diag([2.0, 1.0, 1.0, 1.0])])
def test_velocity_twist_rejects_non_rigid_transforms(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match="tool_from_camera: expected a"):
        velocity_twist(bad)


def _tooled_arm() -> DHArm:
    tool = se3_exp(np.array([0.01, -0.02, 0.1, 0.2, -0.1, 0.3]))
    return DHArm(name="ra605_tooled", links=HIWIN_RA605.links, tool=tool)


@pytest.mark.parametrize("arm", [HIWIN_RA605, TSAI_5DOF, _tooled_arm()], ids=lambda a: a.name)
def test_fast_jacobian_matches_control_kinematics(arm: DHArm) -> None:
    rng = np.random.default_rng(11)
    fast = FastJacobian(arm)
    for _ in range(50):
        q = rng.uniform(arm.lower, arm.upper)
        result = fast.update(q)
        assert result is fast.jacobian and result.shape == (6, arm.n)
        np.testing.assert_allclose(result, jacobian(arm, q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.tool_rotation, forward(arm, q)[:3, :3], rtol=0, atol=1e-12)


def _base_twist(arm: DHArm, q: np.ndarray, camera_twist: np.ndarray) -> np.ndarray:
    """The commanded tool twist in the base frame, built independently of JointVelocity."""
    tool = velocity_twist(TOOL_FROM_CAMERA) @ camera_twist
    r = forward(arm, q)[:3, :3]
    return np.concatenate([r @ tool[:3], r @ tool[3:]])


def test_ready_pose_points_the_tool_down(ra605: tuple[DHArm, np.ndarray]) -> None:
    arm, q = ra605
    assert forward(arm, q)[2, 2] == pytest.approx(-1.0)


@pytest.mark.parametrize("which", ["ready", "hand_picked"])
def test_joint_velocities_reproduce_the_tool_twist(ra605: tuple[DHArm, np.ndarray], which: str) -> None:
    arm, ready = ra605
    q = ready if which == "ready" else np.array([0.0, 0.3, -0.5, 0.0, 0.8, 0.0])
    solver = JointVelocity(arm, TOOL_FROM_CAMERA)
    rng = np.random.default_rng(5)
    for _ in range(10):
        camera_twist = rng.normal(scale=[0.05, 0.05, 0.05, 0.3, 0.3, 0.3])
        qdot = solver.solve(q, camera_twist)
        assert solver.damping_used == 0.0
        np.testing.assert_allclose(jacobian(arm, q) @ qdot, _base_twist(arm, q, camera_twist), atol=1e-12)
    bound, sigma_min = solver.min_singular_bound, solver.min_singular_value()
    assert sigma_min / math.sqrt(6) <= bound <= sigma_min * (1 + 1e-12)


def test_joint_motion_moves_the_camera_by_the_twist(ra605: tuple[DHArm, np.ndarray]) -> None:
    """q + t qdot moves the camera (forward(q) @ tool_from_camera) with the commanded twist, to first order."""
    arm, q = ra605
    solver = JointVelocity(arm, TOOL_FROM_CAMERA)
    camera_twist = np.array([0.02, -0.01, 0.03, 0.1, -0.2, 0.3])
    qdot = solver.solve(q, camera_twist)

    def camera_path(t: float) -> np.ndarray:
        return forward(arm, q + t * qdot) @ TOOL_FROM_CAMERA

    np.testing.assert_allclose(_body_rate(camera_path), camera_twist, atol=1e-8)


def test_damping_near_the_wrist_singularity(ra605: tuple[DHArm, np.ndarray]) -> None:
    """q5 = 0 aligns the wrist axes: J is singular; the solve damps and stays finite and bounded."""
    arm, ready = ra605
    solver = JointVelocity(arm, TOOL_FROM_CAMERA, singular_threshold=0.01)
    camera_twist = np.array([0.01, 0.01, 0.0, 0.1, 0.0, 0.1])
    speeds = []
    for q5 in (0.0, 1e-6, 1e-3, 5e-3):
        q = ready.copy()
        q[4] = q5
        qdot = solver.solve(q, camera_twist)
        assert np.all(np.isfinite(qdot))
        assert 0.0 < solver.damping_used <= 0.01 and solver.min_singular_bound < 0.01
        mu = solver.damping_used
        bound = np.linalg.norm(_base_twist(arm, q, camera_twist)) / (2 * mu)
        assert np.linalg.norm(qdot) <= bound * (1 + 1e-9)
        j = jacobian(arm, q)  # J^T (J J^T + mu^2 I)^-1 X
        expected = j.T @ np.linalg.solve(j @ j.T + mu * mu * np.eye(6), _base_twist(arm, q, camera_twist))
        np.testing.assert_allclose(qdot, expected, rtol=1e-9, atol=1e-12)
        speeds.append(np.linalg.norm(qdot))
    assert max(speeds) < 1.0  # rad/s: no blow-up through the singularity
    q = ready.copy()
    q[4] = 0.05  # far enough: undamped again
    solver.solve(q, camera_twist)
    assert solver.damping_used == 0.0


def test_constant_damping(ra605: tuple[DHArm, np.ndarray]) -> None:
    arm, q = ra605
    camera_twist = np.array([0.01, -0.02, 0.01, 0.1, 0.2, -0.1])
    exact = JointVelocity(arm, TOOL_FROM_CAMERA).solve(q, camera_twist)
    damped_solver = JointVelocity(arm, TOOL_FROM_CAMERA, damping=0.05)
    damped = damped_solver.solve(q, camera_twist)
    assert damped_solver.damping_used == 0.05
    j, x = jacobian(arm, q), _base_twist(arm, q, camera_twist)
    np.testing.assert_allclose(damped, j.T @ np.linalg.solve(j @ j.T + 0.05**2 * np.eye(6), x), rtol=1e-9)
    assert np.linalg.norm(damped) < np.linalg.norm(exact)
    np.testing.assert_allclose(JointVelocity(arm, TOOL_FROM_CAMERA, damping=1e-9).solve(q, camera_twist), exact,
                               rtol=1e-6)


def test_five_joints_get_the_least_squares_solution() -> None:
    q = np.array([0.1, 0.6, -1.6, -0.5 * np.pi + 1.0, 0.2])
    camera_twist = np.array([0.01, -0.02, 0.01, 0.1, 0.2, -0.1])
    solver = JointVelocity(TSAI_5DOF, TOOL_FROM_CAMERA)
    qdot = solver.solve(q, camera_twist)
    tool = velocity_twist(TOOL_FROM_CAMERA) @ camera_twist
    r = forward(TSAI_5DOF, q)[:3, :3]
    x = np.concatenate([r @ tool[:3], r @ tool[3:]])
    np.testing.assert_allclose(qdot, np.linalg.lstsq(jacobian(TSAI_5DOF, q), x, rcond=None)[0], rtol=1e-9)
    assert solver.min_singular_bound == pytest.approx(solver.min_singular_value())


@pytest.mark.parametrize(("q", "twist", "message"), [
    (np.array([0.0, 0.3, math.nan, 0.0, 0.8, 0.0]), np.zeros(6), r"q: expected 6 finite joint angles \[rad\]"),
    (np.zeros(5), np.zeros(6), r"q: expected 6 finite joint angles"),
    (np.zeros(6), np.array([0.0, 0.0, math.inf, 0.0, 0.0, 0.0]), r"camera_twist: expected 6 finite values"),
    (np.zeros(6), np.zeros(3), r"camera_twist: expected 6 finite values"),
])
def test_bad_solve_inputs_raise(q: np.ndarray, twist: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        JointVelocity(HIWIN_RA605, TOOL_FROM_CAMERA).solve(q, twist)


def test_bad_solver_arguments_raise() -> None:
    with pytest.raises(ValueError, match=r"damping: expected a finite number >= 0, got -0\.1"):
        JointVelocity(HIWIN_RA605, TOOL_FROM_CAMERA, damping=-0.1)
    with pytest.raises(ValueError, match=r"singular_threshold: expected a finite number > 0, got 0\.0"):
        JointVelocity(HIWIN_RA605, TOOL_FROM_CAMERA, singular_threshold=0.0)
    with pytest.raises(ValueError, match="tool_from_camera: expected a"):
        JointVelocity(HIWIN_RA605, np.eye(3))
