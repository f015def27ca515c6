"""Arm kinematics: standard D-H models, forward kinematics, Jacobians, closed-form and DLS IK.

Pure: arrays in, arrays out, metres and radians.
"""

from control.kinematics.arms import HIWIN_RA605, TSAI_5DOF, TSAI_GEOMETRY, TSAI_JOINT_NAMES, TsaiGeometry, tsai_arm
from control.kinematics.dh import (
    DHArm,
    DHLink,
    forward,
    forward_shared,
    jacobian,
    jacobian_from_frames,
    link_frames,
    link_matrices,
)
from control.kinematics.dls_ik import pose_error, solve_dls
from control.kinematics.rotations import rotation_log, wrap_angle, yaw_of
from control.kinematics.tsai_ik import ELBOW_DOWN, ELBOW_UP, PITCH_DOWN, IKResult, ToolPose, solve_tsai, tool_pose

__all__ = [
    "ELBOW_DOWN",
    "ELBOW_UP",
    "HIWIN_RA605",
    "PITCH_DOWN",
    "TSAI_5DOF",
    "TSAI_GEOMETRY",
    "TSAI_JOINT_NAMES",
    "DHArm",
    "DHLink",
    "IKResult",
    "ToolPose",
    "TsaiGeometry",
    "forward",
    "forward_shared",
    "jacobian",
    "jacobian_from_frames",
    "link_frames",
    "link_matrices",
    "pose_error",
    "rotation_log",
    "solve_dls",
    "solve_tsai",
    "tool_pose",
    "tsai_arm",
    "wrap_angle",
    "yaw_of",
]
