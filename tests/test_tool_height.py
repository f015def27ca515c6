"""The float recursion for the tool point's height stays within its bound of forward's z, and the
supervisor's table check, which decides on it away from the floor, decides as forward's z does."""

from __future__ import annotations

import numpy as np
import pytest

from control.kinematics import DHArm, DHLink, forward
from control.kinematics.arms import HIWIN_RA605, TSAI_5DOF
from control.kinematics.tool_height import HEIGHT_ERROR_BOUND, tool_height
from hil.run.config import load_bench
from hil.run.supervisor import SafetyStop, Supervisor

_TILTED_TOOL = DHArm("tilted tool", TSAI_5DOF.links, tool=np.array([
    [0.0, -1.0, 0.0, 0.01], [1.0, 0.0, 0.0, -0.02], [0.0, 0.0, 1.0, 0.05], [0.0, 0.0, 0.0, 1.0]]))
_OFFSETS = DHArm("offsets", tuple(DHLink(a=0.1 * i, alpha=0.3 * i - 0.5, d=0.05 * i, theta_offset=0.7 - 0.2 * i)
                                  for i in range(6)))


@pytest.mark.parametrize("arm", [TSAI_5DOF, HIWIN_RA605, _TILTED_TOOL, _OFFSETS, load_bench().arm.dh],
                         ids=lambda arm: arm.name)
def test_tool_height_is_forwards_z_within_a_tiny_fraction_of_its_bound(arm: DHArm) -> None:
    rng = np.random.default_rng(11)
    lower = np.array([max(link.lower, -4.0) for link in arm.links])
    upper = np.array([min(link.upper, 4.0) for link in arm.links])
    worst = 0.0
    for _ in range(3000):
        q = rng.uniform(lower, upper)
        worst = max(worst, abs(tool_height(arm, q.tolist()) - float(forward(arm, q)[2, 3])))
    assert worst < HEIGHT_ERROR_BOUND * 1e-3


def test_tool_height_refuses_the_wrong_number_of_joints() -> None:
    with pytest.raises(ValueError, match="5 joints"):
        tool_height(TSAI_5DOF, [0.0] * 4)


def _plain_table_check(sup: Supervisor, q: np.ndarray) -> bool:
    """Whether the supervisor stops on the table plane, by forward's z (as it always decided)."""
    return float(forward(sup.arm, q)[2, 3]) < -sup.table_margin


def test_the_table_check_decides_as_forwards_z_at_and_near_the_floor() -> None:
    bench = load_bench()
    joints = bench.driver["joints"]
    lower, upper = np.array([j["lower"] for j in joints]), np.array([j["upper"] for j in joints])
    rng = np.random.default_rng(12)
    decided = {True: 0, False: 0}
    for k in range(600):
        q = rng.uniform(lower, upper) * 0.8
        z = float(forward(bench.arm.dh, q)[2, 3])
        # a margin that puts the floor exactly at z, a hair on either side, or well away from it
        margin = -z + (0.0, 1e-15, -1e-15, 5e-10, -5e-10, 1e-3, -1e-3)[k % 7]
        sup = Supervisor(tuple(j["name"] for j in joints), lower, upper, 10.0, bench.arm.dh, margin, 0.2)
        stops = _plain_table_check(sup, q)
        if stops:
            with pytest.raises(SafetyStop, match="below the table plane"):
                sup.joints(q, q)
        else:
            out, _limited = sup.joints(q, q)
            assert out.tobytes() == q.tobytes()
        decided[stops] += 1
    assert min(decided.values()) > 100
