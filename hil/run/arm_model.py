"""The arm's kinematic model from the bench file's [arm] table: D-H table, joint names and limits, IK.

`[arm] model` names a kinematic family (its D-H structure and the inverse kinematics that solve
it); the table's other keys are that family's link lengths [m]. Joint names and limits are the
driver's (the [[driver.joints]] tables), so the model, the supervisor and the driver cannot
disagree about them. One family today: "tsai_5dof", Tsai et al.'s Table I with the closed-form IK
of eqs. 12-18 (control/kinematics/tsai_ik.py).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Self

import numpy as np
from pydantic import ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator

from control.kinematics import DHArm, IKResult, ToolPose, TsaiGeometry, solve_tsai, tool_pose, tsai_arm
from drivers import JointSpec
from drivers.config_schema import Schema, bad_value, error_line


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


class _TsaiLengths(Schema):
    """The link lengths [m] of [arm] model "tsai_5dof" (unset: TsaiGeometry's); the driver names 5 joints."""

    d1: float = Field(TsaiGeometry.d1, gt=0)
    a1: float = Field(TsaiGeometry.a1, gt=0)
    a2: float = Field(TsaiGeometry.a2, gt=0)
    d2: float = Field(TsaiGeometry.d2, gt=0)

    @model_validator(mode="after")
    def _five_joints(self, info: ValidationInfo) -> Self:
        joints = (info.context or {}).get("joints", 5)
        if joints != 5:
            raise bad_value(f"an arm model for the driver's {joints} joints (tsai_5dof has 5)", "tsai_5dof", "model")
        return self


def _tsai_5dof(lengths: Mapping[str, Any], joints: Sequence[JointSpec], where: str) -> ArmModel:
    try:
        arm = _TsaiLengths.model_validate(lengths, context={"joints": len(joints)})
    except ValidationError as exc:
        raise ArmModelError(error_line(exc, prefix=where, model=_TsaiLengths)) from None
    geometry = TsaiGeometry(d1=arm.d1, a1=arm.a1, a2=arm.a2, d2=arm.d2,
                            lower=tuple(j.lower for j in joints), upper=tuple(j.upper for j in joints),
                            joint_names=tuple(j.name for j in joints))
    return ArmModel("tsai_5dof", tsai_arm(geometry),
                    lambda pose, q: solve_tsai(geometry, pose, q_current=q))


#: kinematic families by name: (link lengths, the driver's joints, where in the file) -> ArmModel
ARM_MODELS: dict[str, Callable[[Mapping[str, Any], Sequence[JointSpec], str], ArmModel]] = {
    "tsai_5dof": _tsai_5dof,
}


class _ArmTable(Schema):
    """The [arm] table's `model` key, the family whose own schema then reads the table's other keys."""

    model_config = ConfigDict(extra="allow")

    model: str = "tsai_5dof"

    @field_validator("model")
    @classmethod
    def _known_family(cls, name: str) -> str:
        if name not in ARM_MODELS:
            raise ValueError(f"a known arm model ({', '.join(ARM_MODELS)})")
        return name


def arm_model(table: Mapping[str, Any], joints: Sequence[JointSpec], where: str = "arm") -> ArmModel:
    """The ArmModel an [arm] table (`model` plus its lengths) describes, on the driver's joints.

    Raises ArmModelError, one line `<where>.<key>: expected ..., got ...`.
    """
    try:
        family = _ArmTable.model_validate(table).model
    except ValidationError as exc:
        raise ArmModelError(error_line(exc, prefix=where)) from None
    return ARM_MODELS[family]({k: v for k, v in table.items() if k != "model"}, joints, where)
