"""Closed-form inverse kinematics of the Tsai 5-DOF arm (Tsai et al. 2015, eqs. 12-18).

The tool points straight down (Assumption A1: pitch fixed at -90 deg); the pose left to
choose is the tool point (x, y, z) and the gripper's yaw about the vertical.

Frames and signs (those of control.kinematics.arms, verified by the FK round trip):

- Base frame = world frame: z up, origin on the table under joint 1.
- Eq. 12: q1 = atan2(y, x) (the tool point's azimuth; for pitch -90 deg the wrist centre
  is straight above it).
- Eqs. 13-14 as printed: in the arm's vertical plane, X'c = r - d2 cos(pitch),
  Z'c = z - d1 - d2 sin(pitch), r = hypot(x, y); with pitch -90 deg the wrist centre is d2
  above the tool point.
- Eq. 16: q3 = s acos((X'c^2 + Z'c^2 - a1^2 - a2^2) / (2 a1 a2)), s = +-1.
- Eq. 15: q2 = phi + psi, phi = atan2(Z'c, X'c), psi = -atan2(a2 sin q3, a1 + a2 cos q3)
  with the signed q3 just computed. (The printed psi = -sign(q3) atan2(a2 sin q3, ...)
  applies the sign twice when taken literally, which would put the elbow on the wrong side
  for one of the two branches; the form here is the one the round trip confirms.)
- Eq. 17: q4 = pitch - q2 - q3 holds as printed: the +90 deg offset of joint 4 in Table I
  makes q2 + q3 + q4 the elevation of the tool axis above the horizontal.
- Eq. 18: with the tool z axis pointing down, a positive q5 turns the gripper clockwise seen
  from above, so yaw = q1 - q5 and q5 = q1 - yaw. This is the paper's q5 = theta_w - q1
  with both angles measured about the approach axis (world -Z) instead of world +Z.

Yaw (ToolPose.yaw): the heading of the tool frame's x axis in the world horizontal plane,
atan2(x_tool . Y, x_tool . X), in (-pi, pi]. With the tool pointing down the x axis is
horizontal, so this is exactly the gripper's rotation about world +Z; at q5 = 0 it equals
the base angle q1 (tool x points radially outward).

Elbow: elbow = +1 ("elbow up", the elbow above the shoulder-wrist line) gives q3 <= 0 in
these frames; elbow = -1 ("elbow down") gives q3 >= 0. When no elbow is given, the branch
follows the current q3 (the paper's sign(theta_3) rule): q_current[2] < 0 -> elbow up,
> 0 -> elbow down, exactly 0 -> elbow up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from control.frozen_init import fast_frozen_init
from control.kinematics.arms import TsaiGeometry, tsai_arm
from control.kinematics.dh import DHArm, forward_shared
from control.kinematics.rotations import wrap_angle

ELBOW_UP = 1
ELBOW_DOWN = -1
PITCH_DOWN = -0.5 * math.pi
BASE_SINGULAR_RADIUS = 1e-9
"""m: a tool point closer than this to the base axis keeps the current base angle."""
_PITCH_TOL = 1e-9
LIMIT_TOLERANCE = math.radians(0.5)
"""A joint angle this far [rad] past a limit is solved as the limit: a pose at the edge of the workspace
(a lift above an object close to the base, a few tenths of a degree out) is reached as nearly as the
joint allows instead of refused."""
_REACH_TOL = 1e-12
_DEG = 180.0 / math.pi


@fast_frozen_init
@dataclass(frozen=True)
class ToolPose:
    """Tool pose in the base (world) frame: tool point (m), yaw about +Z and pitch (rad).

    yaw: heading of the tool x axis in the horizontal plane, atan2(x_tool.Y, x_tool.X);
    the gripper's rotation about world +Z when pitch = -pi/2 (the x axis is then
    horizontal), ill-defined when the tool axis is horizontal (the x axis is vertical).
    pitch: elevation of the tool z (approach) axis above the horizontal, measured in the
    arm's vertical plane outward from the base axis; -pi/2 points straight down.
    """

    x: float
    y: float
    z: float
    yaw: float
    pitch: float = PITCH_DOWN

    @property
    def position(self) -> np.ndarray:
        """Tool point (x, y, z) in metres."""
        return np.array([self.x, self.y, self.z])


@fast_frozen_init
@dataclass(frozen=True, eq=False)
class IKResult:
    """Outcome of an IK solve: q (rad) when ok, else None and a sentence in reason.

    residual: final pose error norm (DLS; 0 for the closed form); iterations: DLS steps.
    """

    ok: bool
    q: np.ndarray | None
    reason: str
    residual: float = 0.0
    iterations: int = 0


@lru_cache(maxsize=16)
def _arm_of(geometry: TsaiGeometry) -> DHArm:
    return tsai_arm(geometry)


def tool_pose(arm_or_geometry: DHArm | TsaiGeometry, q: ArrayLike) -> ToolPose:
    """The ToolPose of a Tsai-type 5-DOF arm at joint angles q, from forward kinematics."""
    arm = _arm_of(arm_or_geometry) if isinstance(arm_or_geometry, TsaiGeometry) else arm_or_geometry
    q = np.asarray(q, dtype=float)
    (r0, r1, r2, _r3) = forward_shared(arm, q).tolist()  # the numbers as floats: the same arithmetic
    c1, s1 = math.cos(q[0]), math.sin(q[0])
    pitch = math.atan2(r2[2], r0[2] * c1 + r1[2] * s1)  # the approach axis, column 2
    yaw = wrap_angle(math.atan2(r1[0], r0[0]))
    return ToolPose(r0[3], r1[3], r2[3], yaw, pitch)


def _fit_limits(value: float, lower: float, upper: float, near: float | None) -> float | None:
    """value, value - 2pi or value + 2pi inside [lower, upper] (closest to near); one outside by at most
    `LIMIT_TOLERANCE` is put on the limit (the pose then misses by as little); else None."""
    turns = (value, value - 2.0 * math.pi, value + 2.0 * math.pi)
    if lower <= value <= upper and not lower <= turns[1] <= upper and not lower <= turns[2] <= upper:
        return value  # the one candidate (the common case, without the lists below)
    candidates = [v for v in turns if lower <= v <= upper]
    if not candidates:
        candidates = [min(max(v, lower), upper) for v in turns
                      if lower - LIMIT_TOLERANCE <= v <= upper + LIMIT_TOLERANCE]
    if not candidates:
        return None
    if near is None:
        return candidates[0]
    return min(candidates, key=lambda v: abs(v - near))


def _elbow_sign(elbow: int | None, q_current: np.ndarray | None) -> int:
    if elbow is not None:
        if elbow not in (ELBOW_UP, ELBOW_DOWN):
            raise ValueError(f"elbow must be +1 (up) or -1 (down), got {elbow!r}")
        return elbow
    if q_current is not None and q_current[2] > 0.0:
        return ELBOW_DOWN
    return ELBOW_UP


def solve_tsai(
    geometry: TsaiGeometry,
    pose: ToolPose,
    *,
    elbow: int | None = None,
    q_current: ArrayLike | None = None,
) -> IKResult:
    """Joint angles placing the tool at pose (pitch -90 deg), by Tsai's eqs. 12-18.

    elbow: +1 elbow up (q3 <= 0), -1 elbow down (q3 >= 0); None follows q_current[2]
    (elbow up without q_current). q_current also keeps the base angle at the base
    singularity (tool point on the base axis) and picks, among equivalent angles
    2pi apart inside the limits, the one nearest the current joint angle.
    Never raises for an unreachable pose: ok=False with the reason instead.
    """
    g = geometry
    qc = None if q_current is None else np.asarray(q_current, dtype=float)
    if qc is not None and qc.shape != (5,):
        raise ValueError(f"q_current must have 5 joint angles, got shape {qc.shape}")
    values = (pose.x, pose.y, pose.z, pose.yaw, pose.pitch)
    if not all(map(math.isfinite, values)):
        return IKResult(False, None, f"invalid pose: non-finite value in {pose}")
    if abs(wrap_angle(pose.pitch - PITCH_DOWN)) > _PITCH_TOL:
        return IKResult(
            False, None, f"unsupported pitch {pose.pitch * _DEG:.3f} deg: the closed form needs -90 deg (tool down)"
        )
    sign = _elbow_sign(elbow, qc)
    branch = "elbow up" if sign == ELBOW_UP else "elbow down"

    # eq. 12, with the base singularity: on the base axis keep the current base angle
    r = math.hypot(pose.x, pose.y)
    q1 = math.atan2(pose.y, pose.x)
    if r < BASE_SINGULAR_RADIUS:
        q1 = 0.0 if qc is None else float(qc[0])
    # eqs. 13-14 (the projection onto the q1 direction equals r off the singularity)
    xd = pose.x * math.cos(q1) + pose.y * math.sin(q1)
    xc = xd - g.d2 * math.cos(PITCH_DOWN)
    zc = pose.z - g.d1 - g.d2 * math.sin(PITCH_DOWN)
    dist = math.hypot(xc, zc)
    cos3 = (xc * xc + zc * zc - g.a1 * g.a1 - g.a2 * g.a2) / (2.0 * g.a1 * g.a2)
    if cos3 > 1.0 + _REACH_TOL:
        return IKResult(
            False, None, f"unreachable: wrist centre {dist:.3f} m from the shoulder, reach is {g.reach:.3f} m"
        )
    if cos3 < -1.0 - _REACH_TOL:
        return IKResult(
            False,
            None,
            f"unreachable: wrist centre {dist:.3f} m from the shoulder, closer than the minimum reach "
            f"{g.min_reach:.3f} m",
        )
    # eqs. 16, 15, 17, 18
    q3 = -sign * math.acos(min(1.0, max(-1.0, cos3)))
    q2 = math.atan2(zc, xc) - math.atan2(g.a2 * math.sin(q3), g.a1 + g.a2 * math.cos(q3))
    q4 = PITCH_DOWN - q2 - q3
    q5 = q1 - pose.yaw

    q = []
    problems = []
    near = (None,) * 5 if qc is None else qc.tolist()
    for i, value in enumerate((q1, q2, q3, q4, q5)):
        wrapped = wrap_angle(value)
        fitted = _fit_limits(wrapped, g.lower[i], g.upper[i], near[i])
        if fitted is None:
            problems.append(
                f"joint '{g.joint_names[i]}' would need {wrapped * _DEG:.1f} deg, outside its limits "
                f"[{g.lower[i] * _DEG:.1f}, {g.upper[i] * _DEG:.1f}] deg"
            )
        else:
            q.append(fitted)
    if problems:
        return IKResult(False, None, f"out of joint limits ({branch}): " + "; ".join(problems))
    return IKResult(True, np.array(q), "")
