"""The arm's kinematic model from the bench file's [arm] table: D-H table, joint names and limits, IK.

`[arm] model` names a kinematic family (its D-H structure and the inverse kinematics that solve
it); the table's other keys are that family's link lengths [m], and `ready = [x, y, z, yaw]` (m,
rad), the tool-down pose every run starts from. Joint names and limits are the driver's (the
[[driver.joints]] tables), so the model, the supervisor and the driver cannot disagree about them.
Families: "tsai_5dof", Tsai et al.'s Table I with the closed-form IK of eqs. 12-18
(control/kinematics/tsai_ik.py); "hiwin_ra605", Pan et al.'s 6-DOF HIWIN RA605
(control/kinematics/arms.py) with damped-least-squares IK of the full pose, tool pointing down.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, Self

import numpy as np
from pydantic import ConfigDict, Field, Strict, ValidationError, ValidationInfo, field_validator, model_validator

from control.kinematics import (
    HIWIN_RA605,
    DHArm,
    DHLink,
    IKResult,
    ToolPose,
    TsaiGeometry,
    solve_dls,
    solve_tsai,
    tool_pose,
    tsai_arm,
)
from drivers import JointSpec
from drivers.config_schema import Schema, bad_value, error_line
from hil.run.trajectory import READY_POSE


class ArmModelError(ValueError):
    """The [arm] table does not describe an arm this bench can solve (one line, names the key)."""


@dataclass(frozen=True)
class ArmModel:
    """What the bench needs of the arm: FK through `dh`, the tool pose, and IK of a desired tool pose."""

    name: str
    dh: DHArm
    solve: Callable[[ToolPose, np.ndarray], IKResult]
    """IK: (desired tool pose, current joints [rad]) -> joint angles, or the reason it is unreachable."""
    ready: ToolPose = READY_POSE
    """Where every run starts (the tool pointing down)."""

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


_RA605 = {name: value for name, value in zip(("d1", "a1", "a2", "a3", "d4", "d6"),
                                                (HIWIN_RA605.links[0].d, HIWIN_RA605.links[0].a, HIWIN_RA605.links[1].a,
                                                 HIWIN_RA605.links[2].a, HIWIN_RA605.links[3].d,
                                                 HIWIN_RA605.links[5].d), strict=True)}


class _Ra605Lengths(Schema):
    """The link lengths [m] of [arm] model "hiwin_ra605" (unset: Pan et al.'s Table 1); 6 joints."""

    d1: float = Field(_RA605["d1"], gt=0)
    a1: float = Field(_RA605["a1"], ge=0)
    a2: float = Field(_RA605["a2"], gt=0)
    a3: float = Field(_RA605["a3"], ge=0)
    d4: float = Field(_RA605["d4"], gt=0)
    d6: float = Field(_RA605["d6"], ge=0)

    @model_validator(mode="after")
    def _six_joints(self, info: ValidationInfo) -> Self:
        joints = (info.context or {}).get("joints", 6)
        if joints != 6:
            raise bad_value(f"an arm model for the driver's {joints} joints (hiwin_ra605 has 6)", "hiwin_ra605",
                            "model")
        return self


def tool_down(pose: ToolPose) -> np.ndarray:
    """The 4x4 tool pose of `pose` with the tool axis pointing down and its x axis at `pose.yaw`."""
    c, s = np.cos(pose.yaw), np.sin(pose.yaw)
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2] = (c, s, 0.0), (s, -c, 0.0), (0.0, 0.0, -1.0)
    t[:3, 3] = (pose.x, pose.y, pose.z)
    return t


def _hiwin_ra605(lengths: Mapping[str, Any], joints: Sequence[JointSpec], where: str) -> ArmModel:
    try:
        arm = _Ra605Lengths.model_validate(lengths, context={"joints": len(joints)})
    except ValidationError as exc:
        raise ArmModelError(error_line(exc, prefix=where, model=_Ra605Lengths)) from None
    shape = HIWIN_RA605.links
    values = ((arm.a1, arm.d1), (arm.a2, 0.0), (arm.a3, 0.0), (0.0, arm.d4), (0.0, 0.0), (0.0, arm.d6))
    links = tuple(DHLink(a=a, alpha=k.alpha, d=d, theta_offset=k.theta_offset, lower=j.lower, upper=j.upper,
                         name=j.name) for k, (a, d), j in zip(shape, values, joints, strict=True))
    dh = DHArm(name="hiwin_ra605", links=links, tool=np.eye(4))
    return ArmModel("hiwin_ra605", dh, lambda pose, q: solve_dls(dh, tool_down(pose), q, tol=1e-9))


#: kinematic families by name: (link lengths, the driver's joints, where in the file) -> ArmModel
ARM_MODELS: dict[str, Callable[[Mapping[str, Any], Sequence[JointSpec], str], ArmModel]] = {
    "tsai_5dof": _tsai_5dof,
    "hiwin_ra605": _hiwin_ra605,
}


class _ArmTable(Schema):
    """The [arm] table's `model` key, the family whose own schema then reads the table's other keys."""

    model_config = ConfigDict(extra="allow")

    model: str = "tsai_5dof"
    ready: Annotated[tuple[float, float, float, float], Strict(False)] = (
        READY_POSE.x, READY_POSE.y, READY_POSE.z, READY_POSE.yaw)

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
        head = _ArmTable.model_validate(table)
    except ValidationError as exc:
        raise ArmModelError(error_line(exc, prefix=where)) from None
    model = ARM_MODELS[head.model]({k: v for k, v in table.items() if k not in ("model", "ready")}, joints, where)
    ready = ToolPose(*head.ready)
    check = model.solve(ready, np.zeros(len(joints)))
    if not check.ok:
        raise ArmModelError(f"{where}.ready: expected a pose the arm reaches (tool down), got {list(head.ready)}: "
                            f"{check.reason}")
    return dataclasses.replace(model, ready=ready)
