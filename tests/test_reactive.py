"""Reactive S-functions, eqs. 6-7 and Table V of Tsai et al. 2015."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from control.reactive import (
    TABLE_V_F1,
    TABLE_V_F1_IDEAL,
    TABLE_V_F2,
    TABLE_V_F3,
    ReactiveFunction,
    ReactiveParams,
    hardware_aware_s,
    ideal_s,
)

HW_TABLE = [TABLE_V_F1, TABLE_V_F2, TABLE_V_F3]


@st.composite
def hw_params(draw: st.DrawFn) -> ReactiveParams:
    """Valid hardware-aware parameters: 0 <= eps < e_min < e_max, 0 <= s_min <= s_max."""
    e_max = draw(st.floats(1e-3, 1e3))
    e_min = e_max * draw(st.floats(0.01, 0.99))
    eps = e_min * draw(st.floats(0.0, 0.99))
    s_max = draw(st.floats(1e-3, 10.0))
    s_min = s_max * draw(st.floats(0.0, 1.0))
    return ReactiveParams(e_max=e_max, s_max=s_max, epsilon=eps, e_min=e_min, s_min=s_min)


def literal_eq6(e: float, p: ReactiveParams) -> float:
    """Eq. 6 exactly as printed."""
    if e > p.e_max:
        return p.s_max
    return p.s_max / 2 * (math.cos(math.pi * (e / p.e_max - 1)) + 1)


def literal_eq7(e: float, p: ReactiveParams) -> float:
    """Eq. 7 exactly as printed."""
    if e <= p.epsilon:
        return 0.0
    if e <= p.e_min:
        return p.s_min
    if e <= p.e_max:
        return (p.s_max - p.s_min) / 2 * (math.cos(math.pi * ((e - p.e_min) / (p.e_max - p.e_min) - 1)) + 1) + p.s_min
    return p.s_max


# --- Table V ---------------------------------------------------------------------------------

def test_table_v_constants_in_si() -> None:
    assert (TABLE_V_F1_IDEAL.e_max, TABLE_V_F1_IDEAL.s_max, TABLE_V_F1_IDEAL.epsilon) == (80.0, 0.17, 3.0)
    assert (TABLE_V_F1_IDEAL.e_min, TABLE_V_F1_IDEAL.s_min) == (0.0, 0.0)
    assert (TABLE_V_F1.e_min, TABLE_V_F1.e_max, TABLE_V_F1.epsilon) == (20.0, 80.0, 3.0)
    assert (TABLE_V_F1.s_min, TABLE_V_F1.s_max) == pytest.approx((0.02, 0.17))
    assert (TABLE_V_F2.e_min, TABLE_V_F2.e_max, TABLE_V_F2.epsilon) == pytest.approx((0.01, 0.08, 0.005))
    assert (TABLE_V_F2.s_min, TABLE_V_F2.s_max) == pytest.approx((0.02, 0.25))
    assert TABLE_V_F3.e_min == pytest.approx(5 * math.pi / 180)
    assert TABLE_V_F3.e_max == pytest.approx(25 * math.pi / 180)
    assert TABLE_V_F3.epsilon == pytest.approx(1.5 * math.pi / 180)
    assert (TABLE_V_F3.s_min, TABLE_V_F3.s_max) == pytest.approx((0.025, 0.15))


def test_table_v_printed_e_min_is_rejected() -> None:
    """The printed e_min = 2 px lies below epsilon = 3 px: an empty s_min band, refused."""
    with pytest.raises(ValueError, match="epsilon < e_min < e_max"):
        ReactiveParams(e_max=80.0, s_max=0.17, epsilon=3.0, e_min=2.0, s_min=0.02)


def test_table_v_f1_numbers() -> None:
    f1 = ReactiveFunction("hardware_aware", TABLE_V_F1)
    assert f1(0.0) == 0.0
    assert f1(3.0) == 0.0
    assert f1(3.0001) == 0.02
    assert f1(20.0) == pytest.approx(0.02)
    assert f1(50.0) == pytest.approx(0.095)  # halfway up the cosine: (0.02 + 0.17) / 2
    assert f1(80.0) == pytest.approx(0.17)
    assert f1(500.0) == 0.17
    ideal = ReactiveFunction("ideal", TABLE_V_F1_IDEAL)
    assert ideal(40.0) == pytest.approx(0.085)
    assert ideal(2.0) > 0.0  # eq. 6 has no dead band: epsilon is only the convergence tolerance
    assert ideal.converged(3.0) and not ideal.converged(3.1)


# --- eq. 6 -----------------------------------------------------------------------------------

def test_ideal_exactly_zero_at_zero_and_s_max_at_e_max() -> None:
    assert ideal_s(0.0, TABLE_V_F1_IDEAL) == 0.0
    assert ideal_s(80.0, TABLE_V_F1_IDEAL) == 0.17
    assert ideal_s(math.inf, TABLE_V_F1_IDEAL) == 0.17


@given(st.floats(0.0, 1e4), hw_params())
def test_ideal_matches_printed_eq6(e: float, p: ReactiveParams) -> None:
    assert ideal_s(e, p) == pytest.approx(literal_eq6(e, p), rel=1e-12, abs=1e-12 * p.s_max)


@given(hw_params(), st.floats(1e-9, 1e-6))
def test_ideal_continuous_at_e_max(p: ReactiveParams, h: float) -> None:
    below, above = ideal_s(p.e_max * (1 - h), p), ideal_s(p.e_max * (1 + h), p)
    assert above == p.s_max
    assert below == pytest.approx(p.s_max, rel=1e-9)


@given(hw_params(), st.floats(0.0, 1.0))
def test_ideal_derivative_bound(p: ReactiveParams, x: float) -> None:
    """0 <= df/de <= 0.5 pi s_max / e_max on [0, e_max] (central finite differences)."""
    h = 1e-6 * p.e_max
    e = min(max(x * p.e_max, h), p.e_max - h)
    slope = (ideal_s(e + h, p) - ideal_s(e - h, p)) / (2 * h)
    bound = 0.5 * math.pi * p.s_max / p.e_max
    assert -1e-6 * bound <= slope <= bound * (1 + 1e-6)


@given(hw_params(), st.floats(0.0, 2e3), st.floats(0.0, 2e3))
def test_both_forms_monotone_and_bounded(p: ReactiveParams, a: float, b: float) -> None:
    lo, hi = min(a, b), max(a, b)
    for f in (ideal_s, hardware_aware_s):
        f_lo, f_hi = f(lo, p), f(hi, p)
        assert 0.0 <= f_lo <= f_hi <= p.s_max


# --- eq. 7 -----------------------------------------------------------------------------------

@given(hw_params(), st.floats(0.0, 1e4))
def test_hardware_aware_matches_printed_eq7(p: ReactiveParams, e: float) -> None:
    assert hardware_aware_s(e, p) == pytest.approx(literal_eq7(e, p), rel=1e-12, abs=1e-12 * p.s_max)


@given(hw_params(), st.floats(0.0, 1.0))
def test_hardware_aware_zero_inside_dead_band(p: ReactiveParams, x: float) -> None:
    assert hardware_aware_s(x * p.epsilon, p) == 0.0


@given(hw_params(), st.floats(0.0, 1.0, exclude_min=True))
def test_hardware_aware_s_min_band_is_exactly_s_min(p: ReactiveParams, x: float) -> None:
    e = p.epsilon + x * (p.e_min - p.epsilon)
    if e > p.epsilon:  # rounding can land exactly on epsilon for tiny x
        assert hardware_aware_s(e, p) == p.s_min


@given(hw_params())
def test_hardware_aware_jumps_at_epsilon_by_design(p: ReactiveParams) -> None:
    """Eq. 7 is discontinuous at epsilon: 0 at epsilon, s_min just above it."""
    assert hardware_aware_s(p.epsilon, p) == 0.0
    assert hardware_aware_s(float(np.nextafter(p.epsilon, math.inf)), p) == p.s_min


@given(hw_params(), st.floats(1e-9, 1e-6))
def test_hardware_aware_continuous_at_e_min_and_e_max(p: ReactiveParams, h: float) -> None:
    span = p.e_max - p.e_min
    tol = 10 * h * (p.s_max - p.s_min) + 1e-12 * p.s_max
    at_min = hardware_aware_s(p.e_min, p)
    assert at_min == p.s_min
    assert hardware_aware_s(p.e_min + h * span, p) == pytest.approx(at_min, abs=tol)
    at_max = hardware_aware_s(p.e_max, p)
    assert at_max == p.s_max
    assert hardware_aware_s(p.e_max - h * span, p) == pytest.approx(at_max, abs=tol)
    assert hardware_aware_s(p.e_max + h * span, p) == p.s_max


def test_hardware_aware_table_v_breakpoints_explicit() -> None:
    p = TABLE_V_F2
    assert hardware_aware_s(0.005, p) == 0.0
    assert hardware_aware_s(0.0051, p) == 0.02
    assert hardware_aware_s(0.01, p) == 0.02
    assert hardware_aware_s(0.01 + 1e-9, p) == pytest.approx(0.02, abs=1e-9)
    assert hardware_aware_s(0.045, p) == pytest.approx(0.135)
    assert hardware_aware_s(0.08 - 1e-9, p) == pytest.approx(0.25, abs=1e-9)
    assert hardware_aware_s(1.0, p) == 0.25


# --- vectorisation and types -----------------------------------------------------------------

@given(hw_params(), st.lists(st.floats(0.0, 1e4), min_size=1, max_size=20))
def test_vectorised_equals_scalar(p: ReactiveParams, es: list[float]) -> None:
    arr = np.array(es)
    for f in (ideal_s, hardware_aware_s):
        out = f(arr, p)
        assert isinstance(out, np.ndarray) and out.shape == arr.shape
        assert out.tolist() == [f(e, p) for e in es]


def test_scalar_in_float_out_and_2d_arrays() -> None:
    assert type(ideal_s(10, TABLE_V_F1)) is float
    assert type(hardware_aware_s(np.float64(10.0), TABLE_V_F1)) is float
    grid = np.array([[0.0, 3.0], [10.0, 100.0]])
    np.testing.assert_array_equal(hardware_aware_s(grid, TABLE_V_F1), [[0.0, 0.0], [0.02, 0.17]])
    f = ReactiveFunction("hardware_aware", TABLE_V_F3)
    np.testing.assert_array_equal(f(np.array([0.0, 1.0])), [0.0, 0.15])


# --- validation ------------------------------------------------------------------------------

@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"e_max": 0.0, "s_max": 1.0}, "e_max must be positive"),
        ({"e_max": -1.0, "s_max": 1.0}, "e_max must be positive"),
        ({"e_max": 1.0, "s_max": 0.0}, "s_max must be positive"),
        ({"e_max": 1.0, "s_max": 1.0, "s_min": 2.0}, "0 <= s_min <= s_max"),
        ({"e_max": 1.0, "s_max": 1.0, "s_min": -0.1}, "0 <= s_min <= s_max"),
        ({"e_max": 1.0, "s_max": 1.0, "epsilon": -0.1}, "0 <= epsilon < e_max"),
        ({"e_max": 1.0, "s_max": 1.0, "epsilon": 1.0}, "0 <= epsilon < e_max"),
        ({"e_max": 1.0, "s_max": 1.0, "e_min": 1.0}, "0 <= e_min < e_max"),
        ({"e_max": 1.0, "s_max": 1.0, "e_min": 0.2, "epsilon": 0.2}, "epsilon < e_min < e_max"),
        ({"e_max": math.nan, "s_max": 1.0}, "e_max must be finite"),
        ({"e_max": 1.0, "s_max": math.inf}, "s_max must be finite"),
    ],
)
def test_bad_params_raise(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ReactiveParams(**kwargs)


def test_hardware_aware_needs_an_s_min_band() -> None:
    with pytest.raises(ValueError, match="hardware-aware reactive function needs 0 <= epsilon < e_min"):
        hardware_aware_s(1.0, TABLE_V_F1_IDEAL)
    with pytest.raises(ValueError, match="hardware-aware reactive function needs"):
        ReactiveFunction("hardware_aware", TABLE_V_F1_IDEAL)
    with pytest.raises(ValueError, match="kind must be 'ideal' or 'hardware_aware'"):
        ReactiveFunction("smooth", TABLE_V_F1)  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", [-1.0, math.nan, np.array([1.0, -0.5])])
def test_bad_error_magnitude_raises(bad: float | np.ndarray) -> None:
    with pytest.raises(ValueError, match="error magnitude"):
        ideal_s(bad, TABLE_V_F1)
    with pytest.raises(ValueError, match="error magnitude"):
        hardware_aware_s(bad, TABLE_V_F1)


# --- one error as a float: the same bits as the array form ------------------------------------

def _bits(x: float) -> bytes:
    return np.float64(x).tobytes()


@given(hw_params(), st.lists(st.floats(0.0, 2e3), min_size=1, max_size=20))
def test_a_float_error_gives_the_array_forms_bits(p: ReactiveParams, errors: list[float]) -> None:
    """The scalar fast paths of eqs. 6-7 (a control period's one error) are the array computation's,
    to the bit, at the band edges too."""
    edges = [p.epsilon, p.e_min, p.e_max, float(np.nextafter(p.e_min, math.inf)),
             float(np.nextafter(p.e_max, 0.0)), 0.0, math.inf]
    values = errors + edges
    hw_array, ideal_array = hardware_aware_s(np.array(values), p), ideal_s(np.array(values), p)
    for i, e in enumerate(values):
        assert _bits(hardware_aware_s(e, p)) == _bits(hw_array[i])
        assert _bits(ideal_s(e, p)) == _bits(ideal_array[i])
        assert type(hardware_aware_s(e, p)) is float and type(ideal_s(e, p)) is float


@pytest.mark.parametrize("bad", [math.nan, -1.0])
def test_a_float_error_is_refused_as_an_array_one(bad: float) -> None:
    for f in (hardware_aware_s, ideal_s):
        with pytest.raises(ValueError) as scalar:
            f(bad, TABLE_V_F2)
        with pytest.raises(ValueError) as array:
            f(np.array(bad), TABLE_V_F2)
        assert str(scalar.value) == str(array.value)
