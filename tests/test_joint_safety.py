"""Joint-space safety helpers: limit clamping and the per-period step bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from control.joint_safety import LimitViolation, clamp_to_limits, limit_step

LOWER = np.array([-2.0, -1.0, -2.5, -1.5, -3.0])
UPPER = np.array([2.0, 1.5, 0.5, 1.5, 3.0])
NAMES = ["base", "shoulder", "elbow", "wrist_pitch", "wrist_roll"]
joints5 = hnp.arrays(np.float64, 5, elements=st.floats(-5.0, 5.0))


def test_clamp_reports_each_violation() -> None:
    q = np.array([0.0, 2.0, -3.0, 1.5, 0.1])
    out, violations = clamp_to_limits(q, LOWER, UPPER, NAMES)
    np.testing.assert_array_equal(out, [0.0, 1.5, -2.5, 1.5, 0.1])
    assert violations == [
        LimitViolation(1, "shoulder", 2.0, 1.5, "upper"),
        LimitViolation(2, "elbow", -3.0, -2.5, "lower"),
    ]
    assert str(violations[0]) == "shoulder: target 2 above upper limit 1.5"
    _, unnamed = clamp_to_limits(q, LOWER, UPPER)
    assert unnamed[0].name is None and str(unnamed[1]) == "joint 2: target -3 below lower limit -2.5"
    assert q[1] == 2.0  # input untouched


@given(joints5)
def test_clamp_properties(q: np.ndarray) -> None:
    out, violations = clamp_to_limits(q, LOWER, UPPER)
    assert np.all(out >= LOWER) and np.all(out <= UPPER)
    inside = (q >= LOWER) & (q <= UPPER)
    np.testing.assert_array_equal(out[inside], q[inside])
    assert [v.joint for v in violations] == np.flatnonzero(~inside).tolist()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_targets_raise(bad: float) -> None:
    q = np.array([0.0, bad, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"q is not finite at joint\(s\) \[1\]"):
        clamp_to_limits(q, LOWER, UPPER)
    with pytest.raises(ValueError, match=r"q_target is not finite at joint\(s\) \[1\]"):
        limit_step(q, np.zeros(5), 0.1)
    with pytest.raises(ValueError, match="q_current is not finite"):
        limit_step(np.zeros(5), q, 0.1)


def test_clamp_rejects_inconsistent_inputs() -> None:
    with pytest.raises(ValueError, match="upper has 4 joints, expected 5"):
        clamp_to_limits(np.zeros(5), LOWER, UPPER[:4])
    with pytest.raises(ValueError, match=r"lower > upper at joint\(s\) \[0\]"):
        clamp_to_limits(np.zeros(5), np.array([3.0, -1.0, -2.5, -1.5, -3.0]), UPPER)
    with pytest.raises(ValueError, match="names has 2 entries, expected 5"):
        clamp_to_limits(np.zeros(5), LOWER, UPPER, ["a", "b"])


def test_limit_step_scales_uniformly() -> None:
    current = np.zeros(3)
    out, limited = limit_step(np.array([0.4, -0.1, 0.05]), current, 0.1)
    assert limited
    np.testing.assert_allclose(out, [0.1, -0.025, 0.0125])  # one factor (1/4) on every joint
    out, limited = limit_step(np.array([0.05, -0.1, 0.0]), current, 0.1)
    assert not limited
    np.testing.assert_array_equal(out, [0.05, -0.1, 0.0])


def test_limit_step_per_joint_bounds() -> None:
    out, limited = limit_step(np.array([1.0, 1.0]), np.zeros(2), np.array([0.5, 0.1]))
    assert limited
    np.testing.assert_allclose(out, [0.1, 0.1])  # joint 1 binds; joint 0 scaled with it
    out, limited = limit_step(np.array([1.0, 0.05]), np.zeros(2), np.array([math.inf, 0.1]))
    assert not limited and out.tolist() == [1.0, 0.05]


@given(joints5, joints5, st.floats(1e-3, 1.0))
def test_limit_step_properties(target: np.ndarray, current: np.ndarray, max_step: float) -> None:
    out, limited = limit_step(target, current, max_step)
    step, taken = target - current, out - current
    assert np.all(np.abs(taken) <= max_step * (1 + 1e-12))
    if not limited:
        np.testing.assert_array_equal(out, target)
        return
    scale = np.max(np.abs(taken)) / np.max(np.abs(step))
    assert 0.0 < scale < 1.0
    np.testing.assert_allclose(taken, scale * step, atol=1e-12)  # same joint-space direction
    assert np.max(np.abs(taken)) == pytest.approx(max_step)


@pytest.mark.parametrize("bad", [0.0, -0.1, math.nan, np.array([0.1, 0.0, 0.1])])
def test_limit_step_bad_bound(bad: float | np.ndarray) -> None:
    with pytest.raises(ValueError, match=r"max_step must be positive \(or \+inf\)"):
        limit_step(np.ones(3), np.zeros(3), bad)
    with pytest.raises(ValueError, match="max_step must be a scalar or have 3 entries"):
        limit_step(np.ones(3), np.zeros(3), np.ones(2))


# --- the float computations are the array formulas, to the bit ----------------------------------

def _plain_limit_step(q_target: np.ndarray, q_current: np.ndarray, max_step: float | np.ndarray) -> np.ndarray:
    """limit_step as first written, on arrays."""
    bound = np.asarray(max_step, dtype=float)
    if bound.ndim == 0:
        bound = np.full(q_target.shape[0], float(bound))
    step = q_target - q_current
    ratio = float(np.max(np.abs(step) / bound))
    return q_target.copy() if ratio <= 1.0 else q_current + step / ratio


_signed = st.one_of(st.floats(-5.0, 5.0), st.sampled_from([0.0, -0.0, 1e-300, -1e-300]))
_joints = hnp.arrays(np.float64, 5, elements=_signed)


@given(_joints, _joints, st.one_of(st.floats(1e-6, 3.0), hnp.arrays(np.float64, 5, elements=st.floats(1e-6, 3.0))))
def test_limit_step_is_the_array_formula(q: np.ndarray, current: np.ndarray, bound: float | np.ndarray) -> None:
    out, limited = limit_step(q, current, bound)
    assert out.tobytes() == _plain_limit_step(q, current, bound).tobytes()
    assert limited == (float(np.max(np.abs(q - current) / bound)) > 1.0)


@given(_joints, st.sampled_from([(LOWER, UPPER), (np.array([-2.0, 0.0, -0.0, -1.5, -3.0]),
                                                  np.array([0.0, 1.5, 0.5, -0.0, 3.0]))]))
def test_clamp_is_np_clip_to_the_bit(q: np.ndarray, limits: tuple[np.ndarray, np.ndarray]) -> None:
    """Signed zeros included: with a zero limit the clamp is np.clip itself."""
    lower, upper = limits
    out, _violations = clamp_to_limits(q, lower, upper)
    assert out.tobytes() == np.clip(q, lower, upper).tobytes()
