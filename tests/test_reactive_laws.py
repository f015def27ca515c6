"""Reactive visual-servo laws, eqs. 8-10 of Tsai et al. 2015."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from control.reactive import TABLE_V_F1, TABLE_V_F2, TABLE_V_F3, ReactiveFunction
from control.reactive_laws import (
    CUBE_PERIOD,
    NO_SYMMETRY_PERIOD,
    DesiredPose,
    ReactiveStep,
    angular_velocity,
    ibvs_step,
    ibvs_velocity,
    image_error,
    interaction_free_matrix,
    orientation_error_ibvs,
    orientation_error_pbvs,
    pbvs_step,
    pbvs_velocity,
    pose_update,
    wrap_to_period,
)

F1 = ReactiveFunction("hardware_aware", TABLE_V_F1)
F2 = ReactiveFunction("hardware_aware", TABLE_V_F2)
F3 = ReactiveFunction("hardware_aware", TABLE_V_F3)
angles = st.floats(-10.0, 10.0)


def camera_axes(theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gripper camera axes in the world for tool yaw theta (tool pointing down)."""
    s, c = math.sin(theta), math.cos(theta)
    return np.array([-s, c, 0.0]), np.array([c, s, 0.0]), np.array([0.0, 0.0, -1.0])


def test_image_error_is_reference_minus_observed() -> None:
    np.testing.assert_array_equal(image_error(np.array([320.0, 320.0]), np.array([300.0, 350.0])), [20.0, -30.0])
    with pytest.raises(ValueError, match=r"x_obs must have shape \(2,\)"):
        image_error(np.array([1.0, 2.0]), np.array([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match="x_obs must be finite"):
        image_error(np.array([1.0, 2.0]), np.array([math.nan, 2.0]))


def test_interaction_free_matrix_as_printed() -> None:
    th = 0.3
    expected = [[math.sin(th), -math.cos(th)], [-math.cos(th), -math.sin(th)], [0.0, 0.0]]
    np.testing.assert_array_equal(interaction_free_matrix(th), expected)
    np.testing.assert_array_equal(interaction_free_matrix(0.0), [[0.0, -1.0], [-1.0, 0.0], [0.0, 0.0]])


@given(angles)
def test_interaction_free_matrix_orthonormal_columns(th: float) -> None:
    m = interaction_free_matrix(th)
    assert m.shape == (3, 2)
    np.testing.assert_allclose(m.T @ m, np.eye(2), atol=1e-15)
    x_c, y_c, _ = camera_axes(th)
    np.testing.assert_allclose(m[:, 0], -x_c, atol=1e-15)
    np.testing.assert_allclose(m[:, 1], -y_c, atol=1e-15)


@given(angles, st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(0.05, 0.5), st.floats(200.0, 900.0))
def test_ibvs_velocity_moves_camera_towards_object(th: float, dx: float, dy: float, depth: float,
                                                    focal: float) -> None:
    """An object at world offset D off the optical axis is seen at d = f/Z (D.x_c, D.y_c) from the
    reference; e = -d, and V = M e/|e| f1(|e|) points along +D, so moving the camera reduces |e|."""
    offset = np.array([dx, dy, 0.0])
    x_c, y_c, _ = camera_axes(th)
    e = -focal / depth * np.array([offset @ x_c, offset @ y_c])
    if np.linalg.norm(e) <= TABLE_V_F1.epsilon:
        return  # inside the dead band: no motion asked
    v = ibvs_velocity(e, th, F1)
    assert v[2] == 0.0
    direction = offset / np.linalg.norm(offset)
    np.testing.assert_allclose(v / np.linalg.norm(v), direction, atol=1e-9)
    assert np.linalg.norm(v) == pytest.approx(F1(float(np.linalg.norm(e))))
    moved = offset - 1e-3 * v  # the camera moves by v * dt, the object's offset shrinks
    e_after = -focal / depth * np.array([moved @ x_c, moved @ y_c])
    assert np.linalg.norm(e_after) < np.linalg.norm(e)


def test_zero_error_gives_zero_velocity_without_nan() -> None:
    ideal = ReactiveFunction("ideal", TABLE_V_F1)
    for f in (F1, ideal):
        v = ibvs_velocity(np.zeros(2), 0.7, f)
        assert v.shape == (3,) and np.all(v == 0.0)
    assert np.all(pbvs_velocity(np.zeros(3), F2) == 0.0)
    assert pbvs_velocity(np.zeros(2), F2).shape == (2,)
    assert angular_velocity(0.0, F3) == 0.0
    tiny = ibvs_velocity(np.array([1e-300, 0.0]), 0.0, ideal)
    assert np.all(np.isfinite(tiny))


def test_ibvs_velocity_numbers() -> None:
    # theta_e = 0: x_c = (0, 1, 0), y_c = (1, 0, 0); e = (0, 50) px -> V = -y_c f1(50) = (-0.095, 0, 0)
    np.testing.assert_allclose(ibvs_velocity(np.array([0.0, 50.0]), 0.0, F1), [-0.095, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ibvs_velocity(np.array([-300.0, 0.0]), 0.0, F1), [0.0, 0.17, 0.0], atol=1e-12)


def test_pbvs_velocity_numbers() -> None:
    e = np.array([0.03, 0.0, -0.04])  # |e| = 5 cm
    speed = F2(0.05)
    np.testing.assert_allclose(pbvs_velocity(e, F2), [0.6 * speed, 0.0, -0.8 * speed])
    np.testing.assert_allclose(pbvs_velocity(np.array([0.0, 2.0]), F2), [0.0, 0.25])
    np.testing.assert_array_equal(pbvs_velocity(np.array([0.004, 0.0, 0.0]), F2), [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"e_w must have shape \(2,\) or \(3,\)"):
        pbvs_velocity(np.zeros(4), F2)


@given(st.floats(-3.0, 3.0))
def test_angular_velocity_is_odd(e: float) -> None:
    w = angular_velocity(e, F3)
    assert w == -angular_velocity(-e, F3)
    assert abs(w) == F3(abs(e))
    assert w == 0.0 or math.copysign(1.0, w) == math.copysign(1.0, e)


def test_orientation_errors_wrap_for_the_cube() -> None:
    deg = math.radians
    assert orientation_error_ibvs(deg(50.0), 0.0, period=CUBE_PERIOD) == pytest.approx(deg(-40.0))
    assert orientation_error_ibvs(deg(-50.0), 0.0, period=CUBE_PERIOD) == pytest.approx(deg(40.0))
    assert orientation_error_ibvs(deg(100.0), deg(5.0), period=CUBE_PERIOD) == pytest.approx(deg(5.0))
    assert orientation_error_ibvs(deg(10.0), 0.0, period=CUBE_PERIOD) == deg(10.0)  # exact when no wrap
    assert orientation_error_pbvs(deg(30.0), deg(-60.0), period=CUBE_PERIOD) == pytest.approx(0.0, abs=1e-15)
    assert orientation_error_pbvs(deg(30.0), deg(-60.0), period=NO_SYMMETRY_PERIOD) == pytest.approx(deg(90.0))
    assert orientation_error_pbvs(deg(170.0), deg(-170.0), period=NO_SYMMETRY_PERIOD) == pytest.approx(deg(-20.0))
    # the half-open interval (-period/2, period/2]
    assert orientation_error_ibvs(math.pi / 4, 0.0, period=CUBE_PERIOD) == math.pi / 4
    assert orientation_error_ibvs(-math.pi / 4, 0.0, period=CUBE_PERIOD) == math.pi / 4
    with pytest.raises(ValueError, match="period must be positive"):
        wrap_to_period(0.1, 0.0)


@given(st.floats(-100.0, 100.0), st.sampled_from([CUBE_PERIOD, NO_SYMMETRY_PERIOD, 1.0]))
def test_wrap_is_the_smallest_equivalent_angle(a: float, period: float) -> None:
    r = wrap_to_period(a, period)
    assert -period / 2 < r <= period / 2
    k = (a - r) / period
    assert k == pytest.approx(round(k), abs=1e-9)


def test_pose_update_numbers() -> None:
    x_d, th_d = pose_update(np.array([0.2, -0.1, 0.3]), 0.5, np.array([0.1, 0.0, -0.05]), -0.15, 0.04)
    np.testing.assert_allclose(x_d, [0.204, -0.1, 0.298])
    assert th_d == pytest.approx(0.494)
    with pytest.raises(ValueError, match="ts must be positive"):
        pose_update(np.zeros(3), 0.0, np.zeros(3), 0.0, 0.0)


def test_desired_pose_vector() -> None:
    p = DesiredPose(0.2, -0.1, 0.3, 0.5)
    np.testing.assert_array_equal(p.as_vector(), [0.2, -0.1, 0.3, 0.5, -math.pi / 2])
    assert DesiredPose.from_position(np.array([0.2, -0.1, 0.3]), 0.5) == p


def test_ibvs_step_records_everything() -> None:
    step = ibvs_step(np.array([320.0, 320.0]), np.array([320.0, 270.0]), math.radians(10.0), 0.0,
                     np.array([0.25, 0.0, 0.3]), 0.0, F1, F3, 0.04, period=CUBE_PERIOD)
    assert isinstance(step, ReactiveStep) and step.mode == "ibvs"
    np.testing.assert_array_equal(step.position_error, [0.0, 50.0])
    assert step.position_error_norm == 50.0 and step.speed == pytest.approx(0.095)
    np.testing.assert_allclose(step.velocity, [-0.095, 0.0, 0.0], atol=1e-12)
    assert step.orientation_error == pytest.approx(math.radians(10.0))
    assert step.angular_velocity == pytest.approx(F3(math.radians(10.0)))
    np.testing.assert_allclose(step.desired.as_vector(),
                               [0.25 - 0.04 * 0.095, 0.0, 0.3, 0.04 * step.angular_velocity, -math.pi / 2], atol=1e-12)
    with pytest.raises(ValueError):
        step.velocity[0] = 1.0  # read-only record


def test_pbvs_step_converges_on_a_kinematic_tool() -> None:
    """Integrating eq. 10 with the hardware-aware f2/f3 reaches the target within epsilon."""
    target, hole = np.array([0.3, 0.1, 0.27]), math.radians(35.0)
    x, th = np.array([0.15, -0.05, 0.30]), 0.0
    for _ in range(2000):
        step = pbvs_step(target, x, hole, th, F2, F3, 0.04, period=CUBE_PERIOD)
        if F2.converged(step.position_error_norm) and F3.converged(abs(step.orientation_error)):
            break
        x, th = step.desired.as_vector()[:3], step.desired.yaw
    assert np.linalg.norm(target - x) <= TABLE_V_F2.epsilon
    assert abs(wrap_to_period(hole - th, CUBE_PERIOD)) <= TABLE_V_F3.epsilon


_coordinate = st.floats(-1.0, 1.0)


@given(st.tuples(_coordinate, _coordinate, _coordinate), st.tuples(_coordinate, _coordinate, _coordinate), angles,
       angles, st.sampled_from([CUBE_PERIOD, NO_SYMMETRY_PERIOD]))
def test_pbvs_step_is_its_laws_composed(target: tuple[float, ...], x: tuple[float, ...], theta_s: float,
                                        theta_e: float, period: float) -> None:
    """pbvs_step (on floats) gives the bits of pbvs_velocity, pose_update and from_position on arrays."""
    x_t, x_e = np.array(target), np.array(x)
    step = pbvs_step(x_t, x_e, theta_s, theta_e, F2, F3, 0.02, period=period)
    e_w = x_t - x_e
    v = pbvs_velocity(e_w, F2)
    omega = angular_velocity(orientation_error_pbvs(theta_s, theta_e, period=period), F3)
    x_d, theta_d = pose_update(x_e, theta_e, v, omega, 0.02)
    desired = DesiredPose.from_position(x_d, theta_d)
    assert step.position_error.tobytes() == e_w.tobytes() and step.velocity.tobytes() == v.tobytes()
    assert step.position_error_norm == math.hypot(*e_w) and step.angular_velocity == omega
    assert step.desired.as_vector().tobytes() == desired.as_vector().tobytes()


def test_pbvs_step_refuses_what_its_laws_refuse() -> None:
    with pytest.raises(ValueError, match="x_t must have shape"):
        pbvs_step(np.zeros(2), np.zeros(3), 0.0, 0.0, F2, F3, 0.02, period=CUBE_PERIOD)
    with pytest.raises(ValueError, match=r"x_e must be finite, got \[nan, 0.0, 0.0\]"):
        pbvs_step(np.zeros(3), np.array([math.nan, 0.0, 0.0]), 0.0, 0.0, F2, F3, 0.02, period=CUBE_PERIOD)
    with pytest.raises(ValueError, match="ts must be positive"):
        pbvs_step(np.ones(3), np.zeros(3), 0.0, 0.0, F2, F3, 0.0, period=CUBE_PERIOD)
