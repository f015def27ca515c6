"""The safety supervisor's own stops (joint limits, table plane, stale camera) and the bench clocks."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from control.kinematics import TSAI_GEOMETRY, ToolPose, solve_tsai
from hil.run.clocks import LockstepClock, RealtimeClock
from hil.run.config import load_bench
from hil.run.supervisor import BLACK_LEVEL, BLACK_SAMPLE_STEP, SafetyStop, Supervisor
from hil.run.trajectory import READY_POSE

NAMES = ("base", "shoulder", "elbow", "wrist_pitch", "wrist_roll")


def _supervisor(max_step: float = 0.015, margin: float = 0.01, stale: float = 0.2) -> Supervisor:
    joints = load_bench().driver["joints"]
    return Supervisor(NAMES, np.array([j["lower"] for j in joints]), np.array([j["upper"] for j in joints]),
                      max_step, load_bench().arm.dh, margin, stale)


def _q(x: float, z: float) -> np.ndarray:
    ik = solve_tsai(TSAI_GEOMETRY, ToolPose(x, 0.0, z, 0.0))
    assert ik.ok and ik.q is not None
    return ik.q


def test_a_target_inside_the_limits_passes_and_a_long_one_is_step_limited() -> None:
    sup = _supervisor(max_step=0.015)
    ready = _q(READY_POSE.x, READY_POSE.z)
    q, limited = sup.joints(ready, ready)
    assert np.array_equal(q, ready) and not limited
    far = ready + np.array([0.2, 0.0, 0.0, 0.0, -0.1])
    q, limited = sup.joints(far, ready)
    assert limited
    # the whole step is scaled (the direction kept) so that the largest joint change is max_step
    np.testing.assert_allclose(q - ready, [0.015, 0.0, 0.0, 0.0, -0.0075], atol=1e-12)


def test_joint_limit_violation_stops_and_names_the_joint() -> None:
    sup = _supervisor()
    ready = _q(READY_POSE.x, READY_POSE.z)
    target = ready.copy()
    target[2] = -2.5  # elbow lower limit -2.356 rad
    with pytest.raises(SafetyStop) as info:
        sup.joints(target, ready)
    assert info.value.device == "supervisor/joint_limits"
    assert "elbow" in info.value.cause and "joint limits" in info.value.cause
    # exactly on a limit (within the tolerance) is no violation
    on_limit = ready.copy()
    on_limit[4] = 3.1416 + 1e-9
    q, _ = sup.joints(on_limit, on_limit)
    assert q[4] == pytest.approx(3.1416)


def test_tool_below_the_table_plane_stops() -> None:
    sup = _supervisor(max_step=1.0, margin=0.01)
    just_above = _q(0.30, -0.005)  # 5 mm under the table: inside the 10 mm margin
    q, _ = sup.joints(just_above, just_above)
    assert np.array_equal(q, just_above)
    below = _q(0.30, -0.05)
    with pytest.raises(SafetyStop) as info:
        sup.joints(below, just_above)
    assert info.value.device == "supervisor/workspace"
    assert "-50.0 mm is below the table plane minus 10 mm" in info.value.cause


def test_table_check_uses_the_step_limited_command() -> None:
    # the target is under the table, but the one step the supervisor lets through is not (yet)
    sup = _supervisor(max_step=0.001, margin=0.01)
    start = _q(0.30, 0.0)
    q, limited = sup.joints(_q(0.30, -0.05), start)
    assert limited and np.max(np.abs(q - start)) <= 0.001 + 1e-12


def test_stale_or_missing_camera_frame_stops() -> None:
    sup = _supervisor(stale=0.2)
    sup.camera("gripper", 1.0, 1.2)  # exactly at the limit: fresh enough
    with pytest.raises(SafetyStop) as info:
        sup.camera("gripper", 1.0, 1.5)
    assert info.value.device == "camera/gripper"
    assert info.value.cause == "stale frame: 500 ms old > 200 ms"
    with pytest.raises(SafetyStop) as info:
        sup.camera("overhead", None, 0.0)
    assert (info.value.device, info.value.cause) == ("camera/overhead", "no frame")
    assert str(info.value) == "camera/overhead: no frame"


def test_lockstep_clock_advances_by_ts_and_has_no_jitter() -> None:
    clock = LockstepClock(0.02)
    assert clock.now() == 0.0
    for _ in range(50):
        clock.tick()
    assert clock.periods == 50 and clock.now() == pytest.approx(1.0)
    assert clock.stats() == {}


def test_realtime_clock_accounts_for_every_period_and_counts_an_overrun() -> None:
    clock = RealtimeClock(0.002)
    for _ in range(5):
        clock.tick()
    time.sleep(0.02)  # a period that takes ten periods' time: the next boundary is already past
    clock.tick()
    for _ in range(3):
        clock.tick()
    assert clock.periods == 9 and len(clock.lateness) == 9
    assert clock.overruns >= 1
    assert all(late >= 0.0 for late in clock.lateness)
    stats = clock.stats()
    assert set(stats) == {"overruns", "jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms"}
    assert stats["overruns"] == clock.overruns
    assert 0.0 <= stats["jitter_p50_ms"] <= stats["jitter_p99_ms"] <= stats["jitter_max_ms"]
    assert stats["jitter_max_ms"] >= 15.0  # the late period shows up as lateness (slept 20 ms, Ts 2 ms)


@pytest.mark.timeout(60)
def test_a_short_realtime_run_reports_its_clock_stats(tmp_path: Path) -> None:
    from benchmarks.bench_run import run_realtime

    result = run_realtime(0.3, tmp_path)
    summary = result.summary()
    assert summary["clock"] == "realtime" and summary["periods"] == 30
    assert summary["faults"] == [{"device": "bench/clock", "cause": "scenario.max_periods 30 reached", "period": 30}]
    stats = summary["clock_stats"]
    assert set(stats) == {"overruns", "jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms"}
    assert stats["overruns"] >= 0 and stats["jitter_max_ms"] >= stats["jitter_p50_ms"] >= 0.0
    assert summary["sim_time_s"] == pytest.approx(0.3)
    assert summary["wall_time_s"] >= 0.3 * 0.9  # paced by the wall clock, not lockstep


def test_realtime_clock_skips_the_periods_a_stall_missed_instead_of_bursting() -> None:
    """After a stall of many periods the next periods are paced again: a burst of back-to-back
    commands would overfill a device that queues motion (a real-time pulse card: QUEUE_FULL)."""
    clock = RealtimeClock(0.05)
    clock.start()
    clock.tick()
    time.sleep(0.5)  # ten periods lost
    clock.tick()
    overruns = clock.overruns
    for _ in range(3):
        clock.tick()
    assert overruns == 1 and clock.overruns == 1  # re-anchored: the three periods after it were on time
    assert clock.periods == 5


def test_black_frame_check_is_the_full_sampled_grids() -> None:
    """The middle sampled row first, then the whole sampled grid: a frame stops exactly when every sampled
    pixel is below BLACK_LEVEL, with the same message."""
    sup = _supervisor()
    rng = np.random.default_rng(3)
    stops = 0
    for k in range(400):
        shape = ((480, 640, 3), (481, 17, 3), (9, 9), (1, 1, 3), (15, 640))[k % 5]
        image = rng.integers(0, BLACK_LEVEL, size=shape, dtype=np.uint8)
        if k % 3:  # one bright pixel somewhere (sampled or not)
            image[tuple(int(rng.integers(0, n)) for n in shape)] = BLACK_LEVEL + int(rng.integers(0, 200))
        brightest = int(image[::BLACK_SAMPLE_STEP, ::BLACK_SAMPLE_STEP].max())
        if brightest < BLACK_LEVEL:
            with pytest.raises(SafetyStop) as info:
                sup.camera("gripper", 1.0, 1.0, image)
            assert info.value.cause == (f"black frame (brightest sampled pixel {brightest} of 255): "
                                        "lens covered or camera failed")
            stops += 1
        else:
            sup.camera("gripper", 1.0, 1.0, image)
    assert 50 < stops < 350
