"""The arm's kinematic model from the bench file's [arm] table: D-H table, joint names and limits, IK.

`[arm] model` names a kinematic family (its D-H structure and the inverse kinematics that solve
it); the table's other keys are that family's link lengths [m]. Joint names and limits are the
driver's (the [[driver.joints]] tables), so the model, the supervisor and the driver cannot
disagree about them. One family today: "tsai_5dof", Tsai et al.'s Table I with the closed-form IK
of eqs. 12-18 (control/kinematics/tsai_ik.py).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from control.kinematics import DHArm, IKResult, ToolPose, TsaiGeometry, solve_tsai, tool_pose, tsai_arm
from drivers import JointSpec


class ArmModelError(ValueError):
    """The [arm] table does not describe an arm this bench can solve (one line, names the key)."""


@dataclass(frozen=True)
class ArmModel:
    """What the bench needs of the arm: FK through `dh`, the tool pose, and IK of a desired tool pose."""

    name: str
    dh: DHArm
    solve: Callable[[ToolPose, np.ndarray], IKResult]
    """IK: (desired tool pose, current joints [rad]) -> joint angles, or the reason it is unreachable."""

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names, in the driver's order."""
        return tuple(link.name for link in self.dh.links)

    @property
    def lever_arm(self) -> float:
        """An upper bound of how far [m] the tool point moves per radian of any one joint: the
        links' lengths past the base's height (sum of |a| and of |d| after the first link)."""
        links = self.dh.links
        return sum(abs(k.a) for k in links) + sum(abs(k.d) for k in links[1:])

    def tool(self, q: np.ndarray) -> ToolPose:
        """The tool pose at joint angles `q` [rad]."""
        return tool_pose(self.dh, q)


def _tsai_5dof(lengths: Mapping[str, Any], joints: Sequence[JointSpec], where: str) -> ArmModel:
    keys = {f.name for f in fields(TsaiGeometry)} - {"lower", "upper", "joint_names"}
    extra = sorted(set(lengths) - keys)
    if extra:
        raise ArmModelError(f"{where}.{extra[0]}: unknown key for model tsai_5dof (known: {', '.join(sorted(keys))})")
    for key, value in lengths.items():
        if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
            raise ArmModelError(f"{where}.{key}: expected a positive length in metres, got {value!r}")
    if len(joints) != 5:
        raise ArmModelError(f"{where}.model: tsai_5dof has 5 joints, the driver names {len(joints)}")
    geometry = TsaiGeometry(**{k: float(v) for k, v in lengths.items()},
                            lower=tuple(j.lower for j in joints), upper=tuple(j.upper for j in joints),
                            joint_names=tuple(j.name for j in joints))
    return ArmModel("tsai_5dof", tsai_arm(geometry),
                    lambda pose, q: solve_tsai(geometry, pose, q_current=q))


#: kinematic families by name: (link lengths, the driver's joints, where in the file) -> ArmModel
ARM_MODELS: dict[str, Callable[[Mapping[str, Any], Sequence[JointSpec], str], ArmModel]] = {
    "tsai_5dof": _tsai_5dof,
}


def arm_model(table: Mapping[str, Any], joints: Sequence[JointSpec], where: str = "arm") -> ArmModel:
    """The ArmModel an [arm] table (`model` plus its lengths) describes, on the driver's joints."""
    model = table.get("model", "tsai_5dof")
    if model not in ARM_MODELS:
        raise ArmModelError(f"{where}.model: unknown arm model {model!r} (known: {', '.join(ARM_MODELS)})")
    return ARM_MODELS[model]({k: v for k, v in table.items() if k != "model"}, joints, where)
