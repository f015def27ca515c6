"""Small rotation helpers: angle wrapping, a pose's yaw and the SO(3) log."""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(angle: float) -> float:
    """The angle brought into (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)  # in [-pi, pi]
    return math.pi if wrapped == -math.pi else wrapped


def yaw_of(pose: np.ndarray) -> float:
    """The yaw [rad] of a 4x4 pose (or 3x3 rotation) about the world z axis: where its x axis points."""
    return math.atan2(float(pose[1, 0]), float(pose[0, 0]))


def rotation_log(r: np.ndarray) -> np.ndarray:
    """Rotation vector w (axis * angle, angle in [0, pi]) with expm([w]x) = r.

    Accurate near 0 (first-order series) and near pi (axis from the symmetric part), so
    it can serve as an orientation error down to 1e-12 rad.
    """
    skew = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    sin2 = math.sqrt(skew @ skew)  # 2 sin(angle)
    cos1 = 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0)  # cos(angle)
    angle = math.atan2(0.5 * sin2, cos1)
    if angle < 1e-6:
        return 0.5 * (1.0 + angle * angle / 6.0) * skew  # angle / (2 sin angle) ~ 1/2 (1 + a^2/6)
    if angle < math.pi - 1e-6:
        return (angle / sin2) * skew
    # near pi: r ~ 2 u u^T - I; take the best-conditioned column of r + I, sign from skew
    sym = r + np.eye(3)
    col = int(np.argmax(np.diag(sym)))
    axis = sym[:, col] / math.sqrt(sym[col, col] * 2.0)
    axis /= np.linalg.norm(axis)
    if axis @ skew < 0.0:
        axis = -axis
    return angle * axis
