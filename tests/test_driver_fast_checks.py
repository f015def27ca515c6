"""ArmDriver.write's per-period checks in line are the straightforward ones: the same targets, periods and
gripper targets pass, the same ones are refused with the same error (drivers/base.py)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from drivers.base import ArmDriver, JointSpec, JointState, _finite_bounds
from drivers.errors import NoGripper, TargetOutOfLimits


class _Recorder(ArmDriver):
    """A driver whose hooks do nothing; `_write` keeps what it was given."""

    def __init__(self, joints: list[JointSpec], gripper: bool) -> None:
        super().__init__("recorder", joints)
        self._gripper = gripper
        self.sent: list[tuple[list[float], float, float | None]] = []

    @property
    def has_gripper(self) -> bool:
        return self._gripper

    def _on_open(self) -> None: ...
    def _on_configure(self) -> None: ...
    def _on_enable(self) -> None: ...
    def _on_disable(self) -> None: ...
    def _on_stop(self) -> None: ...
    def _on_emergency_stop(self) -> None: ...
    def _on_recover(self) -> None: ...
    def _on_close(self) -> None: ...

    def _write(self, targets: np.ndarray, period: float, gripper: float | None) -> None:
        self.sent.append((targets.tolist(), period, gripper))

    def _read(self) -> JointState:
        return JointState(0.0, 0.0, np.zeros(len(self.joints)), np.zeros(len(self.joints)))


def _reference_write(driver: ArmDriver, targets: list[float], period: float, gripper: object) -> object:
    """What `write` checked before its checks were put in line: the error it raises, or the gripper it sends."""
    if not (math.isfinite(period) and period > 0):
        return TargetOutOfLimits
    for joint, value in zip(driver.joints, targets, strict=True):
        if not (math.isfinite(value) and joint.lower <= value <= joint.upper):
            return TargetOutOfLimits
    try:
        return ("sent", driver._check_gripper(gripper))  # type: ignore[arg-type]
    except (TargetOutOfLimits, NoGripper) as exc:
        return type(exc)


_ENDS = [-math.inf, -3.0, -1.0, 0.0, 0.5, 2.0, math.inf]
_VALUES = [-math.inf, math.inf, math.nan, -3.0, -1.0, -0.0, 0.0, 0.5, 2.0, 1e308, -1e308,
           np.nextafter(2.0, 3.0), np.nextafter(-1.0, -2.0)]


def test_finite_bounds_compare_like_isfinite_and_the_limits() -> None:
    rng = random.Random(7)
    for _ in range(3000):
        lower, upper = rng.choice(_ENDS), rng.choice(_ENDS)
        value = rng.choice(_VALUES) if rng.random() < 0.5 else rng.uniform(-4, 4)
        lo, hi = _finite_bounds(lower, upper)
        assert (lo <= value <= hi) == (math.isfinite(value) and lower <= value <= upper), (lower, upper, value)


@pytest.mark.parametrize("gripper", [False, True])
def test_write_refuses_and_sends_what_the_straightforward_checks_do(gripper: bool) -> None:
    rng = random.Random(11 + gripper)
    joints = [JointSpec("a", -1.0, 2.0, 0.01, 1.0), JointSpec("b", -math.inf, 0.5, 0.01, 1.0),
              JointSpec("c", 0.0, math.inf, 0.01, 1.0)]
    driver = _Recorder(joints, gripper)
    driver.configure()
    driver.enable()
    grippers = [None, 0.0, 1.0, 0.25, -0.1, 1.5, math.nan, math.inf, np.float64(0.75), np.float32(0.5), 1, 0,
                True, "0.5", np.int64(1)]
    periods = [0.02, 1.0, 0.0, -0.02, math.nan, math.inf, 1e-9]
    for _ in range(3000):
        targets = [rng.choice(_VALUES) if rng.random() < 0.2 else rng.uniform(-1.5, 2.5) for _ in joints]
        period, target = rng.choice(periods), rng.choice(grippers)
        want = _reference_write(driver, targets, period, target)
        driver.sent.clear()
        try:
            driver.write(np.array(targets), period, gripper=target)  # type: ignore[arg-type]
        except (TargetOutOfLimits, NoGripper) as exc:
            assert want is type(exc), (targets, period, target)
            assert not driver.sent
            continue
        assert want == ("sent", driver.sent[0][2]), (targets, period, target)
        assert type(driver.sent[0][2]) in (float, type(None))
