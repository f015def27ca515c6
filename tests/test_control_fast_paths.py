"""The control period's shortcuts give the straightforward answers: a reactive function of one float, the
laws' constant status texts."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest

from control.reactive import TABLE_V_F1, TABLE_V_F2, TABLE_V_F3, ReactiveFunction, hardware_aware_s
from control.task import PickPlaceConfig, PickPlaceStateMachine, PickPlaceTask, TaskObservation, TaskState, _mm


@pytest.mark.parametrize("params", [TABLE_V_F1, TABLE_V_F2, TABLE_V_F3], ids=["f1", "f2", "f3"])
def test_a_float_error_is_the_checked_functions_answer(params: object) -> None:
    f = ReactiveFunction("hardware_aware", params)  # type: ignore[arg-type]
    p = f.params
    rng = random.Random(3)
    edges = [0.0, -0.0, p.epsilon, p.e_min, p.e_max, math.nextafter(p.epsilon, 1.0), math.nextafter(p.e_min, 0.0),
             math.nextafter(p.e_max, 0.0), math.inf, 1e300]
    values = edges + [rng.uniform(0.0, 1.5 * p.e_max) for _ in range(2000)]
    for e in values:
        got, want = f(e), hardware_aware_s(e, p)
        assert type(got) is type(want) is float and got.hex() == want.hex()
        assert f(np.float64(e)) == want
    for bad in (math.nan, -1e-9, -math.inf):
        with pytest.raises(ValueError) as fast:
            f(bad)
        with pytest.raises(ValueError) as plain:
            hardware_aware_s(bad, p)
        assert str(fast.value) == str(plain.value)
    arr = np.array(values[:50])
    assert f(arr).tobytes() == hardware_aware_s(arr, p).tobytes()


def _obs(x: float, y: float, z: float) -> TaskObservation:
    return TaskObservation([x, y, z], 0.1, True, None, None, False, True)


def test_status_texts_are_the_formatted_ones() -> None:
    rng = random.Random(5)
    for _ in range(50):
        ox, oy, hx, hy = (rng.choice([rng.uniform(-0.4, 0.4), -0.0, 0.0]) for _ in range(4))
        task = PickPlaceTask("cube", (ox, oy), (hx, hy), hole_theta=rng.uniform(-1.0, 1.0))
        cfg = PickPlaceConfig(position_tolerance=rng.uniform(0.005, 0.02), depth_tolerance=rng.uniform(0.005, 0.02))
        m = PickPlaceStateMachine(task, cfg)
        cmd = m.step(_obs(0.3, 0.0, 0.3), 0.02)
        assert cmd.state is TaskState.MOVE_ABOVE_OBJECT
        e = cmd.internals.reactive.position_error_norm  # type: ignore[union-attr]
        law = m._law(_obs(0.3, 0.0, 0.3), 0.02)
        tol = cfg.position_tolerance
        cmp = "<=" if e <= tol else ">"
        assert law.status == (f"position error {_mm(e)} {cmp} {_mm(tol)} above the object's overhead estimate "
                              f"({ox:.3f}, {oy:.3f}) m")
        m.state = TaskState.MOVE_TO_HOLE
        law = m._law(_obs(0.3, 0.0, 0.3), 0.02)
        assert law.status.endswith(f" {_mm(tol)} above the hole ({hx:.3f}, {hy:.3f}) m")
        m.state = TaskState.LIFT
        law = m._law(_obs(0.3, 0.0, 0.3), 0.02)
        assert f" {_mm(cfg.depth_tolerance)} at Z_move " in law.status


def test_status_texts_follow_a_replaced_task_or_config() -> None:
    task = PickPlaceTask("sphere", (0.30, 0.10), (0.20, -0.10))
    m = PickPlaceStateMachine(task, PickPlaceConfig())
    m.step(_obs(0.3, 0.0, 0.3), 0.02)
    m.task = dataclasses.replace(task, object_xy=(0.25, 0.05))
    assert m._law(_obs(0.3, 0.0, 0.3), 0.02).status.endswith("estimate (0.250, 0.050) m")
    m.config = PickPlaceConfig(position_tolerance=0.0125)
    assert " 12.5 mm above the object" in m._law(_obs(0.3, 0.0, 0.3), 0.02).status


def test_terminal_is_done_or_failed() -> None:
    for state in TaskState:
        assert state.terminal == (state in (TaskState.DONE, TaskState.FAILED))
        assert state._name_ == state.name


def test_the_laws_pbvs_on_floats_is_pbvs_step() -> None:
    from control.reactive_laws import CUBE_PERIOD, NO_SYMMETRY_PERIOD, pbvs_step
    from control.task import _pbvs

    rng = random.Random(9)
    task = PickPlaceTask("cube", (0.3, 0.1), (0.2, -0.1), hole_theta=0.3)
    for kind in ("hardware_aware", "ideal"):
        cfg = PickPlaceConfig.table_v(kind)  # type: ignore[arg-type]
        m = PickPlaceStateMachine(task, cfg)
        for _ in range(500):
            x_e = [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0.0, 0.5)]
            near = rng.random() < 0.3
            target = np.array([x + rng.uniform(-0.006, 0.006) for x in x_e] if near else
                              [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0.0, 0.5)])
            if rng.random() < 0.1:
                target = np.array(x_e)  # no error at all
            obs = TaskObservation(x_e, rng.uniform(-4.0, 4.0), True, None, None, False, False)
            yaw, period, ts = rng.uniform(-4.0, 4.0), rng.choice([CUBE_PERIOD, NO_SYMMETRY_PERIOD]), 0.02
            got = _pbvs(m, obs, ts, target, yaw, period)
            want = pbvs_step(target, obs.x_e, yaw, obs.theta_e, cfg.f2, cfg.f3, ts, period=period)
            for field in ("mode", "position_error_norm", "speed", "orientation_error", "angular_velocity", "desired"):
                assert repr(getattr(got, field)) == repr(getattr(want, field))
            for field in ("position_error", "velocity"):
                assert getattr(got, field).tobytes() == getattr(want, field).tobytes()
    with pytest.raises(ValueError, match="x_t must be finite"):
        _pbvs(m, obs, 0.02, np.array([0.0, math.nan, 0.0]), 0.0, CUBE_PERIOD)
