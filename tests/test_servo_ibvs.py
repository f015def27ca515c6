"""control.servo.ibvs: the classical IBVS law (Pan et al. eqs. 1-4) in closed loop with a simulated camera
(pure kinematics: the pose integrated with the twist, true depths), its exponential decrease, saturation,
the adaptive gain, singular configurations and option validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_servo_interaction import se3_exp

from control.servo import AdaptiveGain, IbvsLaw, IbvsOptions, SingularInteraction, normalised, point_interaction

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
DT = 0.02
#: a 10 cm square, 0.4 m in front of the desired camera pose (the world frame)
SQUARE = np.array([[-0.05, -0.05, 0.4], [0.05, -0.05, 0.4], [0.05, 0.05, 0.4], [-0.05, 0.05, 0.4]])


def _view(camera: np.ndarray, points: np.ndarray = SQUARE) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) and depths (N,) of world points seen from a camera pose (world_from_camera)."""
    p = (points - camera[:3, 3]) @ camera[:3, :3]
    return p[:, :2] / p[:, 2:3] @ np.diag([K[0, 0], K[1, 1]]) + K[:2, 2], p[:, 2]


DESIRED, DESIRED_DEPTH = _view(np.eye(4))


def _pose(x: float, y: float, z: float, yaw_deg: float) -> np.ndarray:
    """A camera pose offset from the desired one, turned about its optical axis."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    t = np.eye(4)
    t[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    t[:3, 3] = (x, y, z)
    return t


START = _pose(0.05, 0.0, -0.03, 10.0)  # 5 cm sideways, 3 cm further away, 10 deg about the optical axis


def _mean_px(pixels: np.ndarray) -> float:
    return float(np.linalg.norm(pixels - DESIRED, axis=1).mean())


def _servo(law: IbvsLaw, max_steps: int, true_depth: bool = True) -> tuple[int | None, np.ndarray]:
    """Steps until the mean pixel error is under 0.1 px (None if never), and the final camera pose."""
    camera = START.copy()
    for k in range(max_steps + 1):
        pixels, depth = _view(camera)
        if _mean_px(pixels) < 0.1:
            return k, camera
        step = law.step(pixels, depth if true_depth else DESIRED_DEPTH)
        camera = camera @ se3_exp(DT * step.twist)
    return None, camera


@pytest.mark.parametrize("interaction", ["current", "desired", "mean"])
def test_converges_from_an_offset_pose(interaction: str) -> None:
    """lambda = 0.8 /s, dt = 0.02 s: (1 - 0.016)^k takes the initial ~71 px to 0.1 px in ~410 steps."""
    assert 60.0 < _mean_px(_view(START)[0]) < 80.0
    law = IbvsLaw(IbvsOptions(gain=0.8, interaction=interaction), K, DESIRED, DESIRED_DEPTH)  # type: ignore[arg-type]
    steps, camera = _servo(law, max_steps=500)
    assert steps is not None and 350 < steps <= 500
    np.testing.assert_allclose(camera, np.eye(4), atol=5e-4)  # back at the desired pose (0.5 mm, 0.03 deg)


def test_converges_with_a_constant_depth_guess() -> None:
    law = IbvsLaw(IbvsOptions(gain=0.8, interaction="current"), K, DESIRED, DESIRED_DEPTH)
    steps, _ = _servo(law, max_steps=500, true_depth=False)
    assert steps is not None and steps <= 500


def test_adaptive_gain_converges_faster() -> None:
    adaptive = AdaptiveGain(gain_at_zero=4.0, gain_at_infinity=0.4, slope_at_zero=30.0)
    law = IbvsLaw(IbvsOptions(adaptive=adaptive), K, DESIRED, DESIRED_DEPTH)
    steps, camera = _servo(law, max_steps=150)  # ~100 steps: the gain rises to 4 /s near convergence
    assert steps is not None and steps <= 150
    np.testing.assert_allclose(camera, np.eye(4), atol=5e-4)
    step = law.step(*_view(START))
    assert step.gain == pytest.approx(adaptive(float(np.abs(step.error).max())))
    assert 0.4 < step.gain < 4.0


def test_adaptive_gain_values() -> None:
    gain = AdaptiveGain(gain_at_zero=4.0, gain_at_infinity=0.4, slope_at_zero=30.0)
    assert gain(0.0) == pytest.approx(4.0)
    assert gain(1e3) == pytest.approx(0.4)
    h = 1e-7
    assert (gain(h) - gain(0.0)) / h == pytest.approx(-30.0, rel=1e-5)


def test_error_decreases_exponentially() -> None:
    """Exact L(s) and true depths, near the goal: |e| after one step dt is (1 - lambda dt) |e|."""
    law = IbvsLaw(IbvsOptions(gain=0.8), K, DESIRED, DESIRED_DEPTH)
    camera = _pose(0.002, -0.001, 0.001, 0.3)
    step = law.step(*_view(camera))
    after = law.step(*_view(camera @ se3_exp(DT * step.twist)))
    ratio = np.linalg.norm(after.error) / np.linalg.norm(step.error)
    assert abs(ratio - (1.0 - 0.8 * DT)) < 1e-3 * 0.8 * DT


def test_step_reports_errors_rank_and_singular_values() -> None:
    law = IbvsLaw(IbvsOptions(gain=0.5), K, DESIRED, DESIRED_DEPTH)
    pixels, depth = _view(START)
    step = law.step(pixels, depth)
    np.testing.assert_allclose(step.error_px, (pixels - DESIRED).reshape(-1), rtol=0, atol=0)
    np.testing.assert_allclose(step.error, (normalised(pixels, K) - normalised(DESIRED, K)).reshape(-1), atol=1e-15)
    assert step.rank == 6 and step.singular_values.shape == (6,)
    assert np.all(np.diff(step.singular_values) <= 0.0) and step.singular_values[-1] > 0.0
    matrix = point_interaction(normalised(pixels, K), depth)
    np.testing.assert_allclose(step.singular_values, np.linalg.svd(matrix, compute_uv=False), rtol=1e-12)
    np.testing.assert_allclose(step.twist, -0.5 * np.linalg.pinv(matrix) @ step.error, rtol=1e-9, atol=1e-12)
    assert step.gain == 0.5 and not step.saturated
    again = law.step(pixels + 1.0, depth)  # fresh arrays: the first step is not overwritten
    assert not np.shares_memory(again.twist, step.twist) and not np.shares_memory(again.error, step.error)
    np.testing.assert_allclose(step.error_px, (pixels - DESIRED).reshape(-1))


@pytest.mark.parametrize("interaction", ["current", "desired", "mean"])
def test_interaction_options_use_the_matrix_they_name(interaction: str) -> None:
    pixels, depth = _view(START)
    current = point_interaction(normalised(pixels, K), depth)
    desired = point_interaction(normalised(DESIRED, K), DESIRED_DEPTH)
    matrix = {"current": current, "desired": desired, "mean": 0.5 * (current + desired)}[interaction]
    law = IbvsLaw(IbvsOptions(gain=1.0, interaction=interaction), K, DESIRED, DESIRED_DEPTH)  # type: ignore[arg-type]
    step = law.step(pixels, depth)
    np.testing.assert_allclose(step.twist, -np.linalg.pinv(matrix) @ step.error, rtol=1e-9, atol=1e-12)


def test_saturation_keeps_the_direction() -> None:
    pixels, depth = _view(START)
    free = IbvsLaw(IbvsOptions(gain=0.8), K, DESIRED, DESIRED_DEPTH).step(pixels, depth)
    linear, angular = np.abs(free.twist[:3]).max(), np.abs(free.twist[3:]).max()
    for max_linear, max_angular in ((0.5 * linear, None), (None, 0.5 * angular), (0.5 * linear, 0.2 * angular)):
        law = IbvsLaw(IbvsOptions(gain=0.8, max_linear=max_linear, max_angular=max_angular), K, DESIRED, DESIRED_DEPTH)
        step = law.step(pixels, depth)
        assert step.saturated
        factor = step.twist @ free.twist / (free.twist @ free.twist)
        assert 0.0 < factor < 1.0
        np.testing.assert_allclose(step.twist, factor * free.twist, rtol=1e-12, atol=1e-15)  # parallel
        at_linear = max_linear is not None and np.abs(step.twist[:3]).max() == pytest.approx(max_linear)
        at_angular = max_angular is not None and np.abs(step.twist[3:]).max() == pytest.approx(max_angular)
        assert at_linear or at_angular
        assert max_linear is None or np.abs(step.twist[:3]).max() <= max_linear * (1 + 1e-12)
        assert max_angular is None or np.abs(step.twist[3:]).max() <= max_angular * (1 + 1e-12)
    roomy = IbvsLaw(IbvsOptions(gain=0.8, max_linear=2 * linear, max_angular=2 * angular), K, DESIRED, DESIRED_DEPTH)
    step = roomy.step(pixels, depth)
    assert not step.saturated
    np.testing.assert_array_equal(step.twist, free.twist)


@pytest.mark.parametrize(("pixels", "depth"), [
    (np.array([[200.0, 200.0], [280.0, 230.0], [360.0, 260.0], [440.0, 290.0]]), 0.4),  # collinear
    (np.full((4, 2), 300.0), 0.4),  # coincident
    (np.full((4, 2), 300.0), np.array([0.3, 0.4, 0.5, 0.6])),  # coincident at different depths
])
def test_degenerate_features_raise_singular(pixels: np.ndarray, depth: object) -> None:
    law = IbvsLaw(IbvsOptions(), K, DESIRED, DESIRED_DEPTH)
    with pytest.raises(SingularInteraction, match=r"^interaction matrix rank [0-5] < 6 \(singular values ") as info:
        law.step(pixels, depth)
    assert "collinear, coincide or are too few" in str(info.value) and "\n" not in str(info.value)


def test_too_few_points_raise_singular() -> None:
    law = IbvsLaw(IbvsOptions(), K, DESIRED[:2], DESIRED_DEPTH[:2])
    with pytest.raises(SingularInteraction, match=r"rank 4 < 6"):
        law.step(DESIRED[:2] + 1.0, 0.4)
    few = IbvsLaw(IbvsOptions(min_rank=4), K, DESIRED[:2], 0.4)  # allowed: a rank-4 twist
    assert few.step(DESIRED[:2] + 1.0, 0.4).rank == 4
    with pytest.raises(SingularInteraction, match="rank"):  # "desired": L(s*) is decomposed up front
        IbvsLaw(IbvsOptions(interaction="desired"), K, np.full((4, 2), 300.0), 0.4)


@pytest.mark.parametrize(("pixels", "depth", "message"), [
    (np.where(np.arange(8).reshape(4, 2) == 3, np.nan, DESIRED), 0.4, "pixels: expected finite values"),
    (DESIRED + np.inf, 0.4, "pixels: expected finite values"),
    (DESIRED[:3], 0.4, r"pixels: expected shape \(4, 2\)"),
    (DESIRED, math.nan, r"depth: expected finite depths > 0 \[m\]"),
    (DESIRED, -0.4, r"depth: expected finite depths > 0 \[m\]"),
    (DESIRED, np.array([0.4, 0.4, np.inf, 0.4]), r"depth: expected a scalar or 4 finite depths > 0"),
    (DESIRED, np.array([0.4, 0.4, np.nan, 0.4]), r"depth: expected a scalar or 4 finite depths > 0"),
    (DESIRED, np.array([0.4, 0.0, 0.4, 0.4]), r"depth: expected a scalar or 4 finite depths > 0"),
    (DESIRED, np.array([0.4, 0.4]), r"depth: expected a scalar or 4 finite depths > 0"),
])
@pytest.mark.parametrize("interaction", ["current", "desired"])
def test_non_finite_inputs_raise(pixels: np.ndarray, depth: object, message: str, interaction: str) -> None:
    law = IbvsLaw(IbvsOptions(interaction=interaction), K, DESIRED, DESIRED_DEPTH)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=message) as info:
        law.step(pixels, depth)
    assert "\n" not in str(info.value) and not isinstance(info.value, SingularInteraction)


@pytest.mark.parametrize(("field", "value", "expected"), [
    ("gain", 0.0, "a finite number > 0 [1/s]"),
    ("gain", math.nan, "a finite number > 0 [1/s]"),
    ("gain", True, "a finite number > 0 [1/s]"),
    ("interaction", "both", "'current' | 'desired' | 'mean'"),
    ("adaptive", 0.5, "an AdaptiveGain or None"),
    ("max_linear", -0.1, "None or a finite number > 0 [m/s]"),
    ("max_angular", math.inf, "None or a finite number > 0 [rad/s]"),
    ("rank_tolerance", 0.0, "a number in (0, 1)"),
    ("min_rank", 7, "an integer in 1..6"),
    ("min_rank", 5.0, "an integer in 1..6"),
])
def test_bad_options_raise_one_line_naming_the_field(field: str, value: object, expected: str) -> None:
    with pytest.raises(ValueError) as info:
        IbvsOptions(**{field: value})  # type: ignore[arg-type]
    assert str(info.value) == f"IbvsOptions.{field}: expected {expected}, got {value!r}"


@pytest.mark.parametrize(("values", "field"), [
    ((0.4, 0.4, 30.0), "gain_at_zero"),
    ((4.0, 0.0, 30.0), "gain_at_infinity"),
    ((4.0, 0.4, 0.0), "slope_at_zero"),
    ((4.0, 0.4, math.nan), "slope_at_zero"),
])
def test_bad_adaptive_gain_raises_naming_the_field(values: tuple[float, float, float], field: str) -> None:
    with pytest.raises(ValueError, match=rf"^AdaptiveGain\.{field}: expected .*, got ") as info:
        AdaptiveGain(*values)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(("camera", "desired", "message"), [
    (np.eye(4), DESIRED, "camera_matrix: expected a finite 3x3 matrix"),
    (np.array([[600.0, 1.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]), DESIRED, "camera_matrix: expected"),
    (np.array([[-600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]), DESIRED, "camera_matrix: expected"),
    (K, DESIRED.reshape(-1), r"desired_pixels: expected a finite \(N, 2\) array"),
    (K, np.full((4, 2), np.nan), r"desired_pixels: expected a finite \(N, 2\) array"),
])
def test_bad_law_arguments_raise(camera: np.ndarray, desired: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        IbvsLaw(IbvsOptions(), camera, desired, 0.4)
