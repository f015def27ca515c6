"""From a camera twist to joint velocities on an eye-in-hand arm (Pan et al. 2018, eqs. 5-6).

Twists are (v, w): the linear velocity of a point [m/s] and the angular velocity [rad/s]. The
camera twist is the camera origin's velocity in the camera frame (what IbvsLaw gives); it
becomes the tool point's twist in the tool frame through the constant velocity twist matrix of
the mount (velocity_twist), then the base frame by the tool's rotation, where the geometric
Jacobian of control.kinematics (rows [v; w] at the tool point, base frame) maps joint
velocities to it: qdot = J^-1 X (eq. 5), or damped least squares near a singularity.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from control.kinematics.dh import DHArm
from control.servo.fast_jacobian import FastJacobian

__all__ = ["JointVelocity", "velocity_twist"]


def _skew(t: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def _rigid_transform(name: str, value: ArrayLike) -> np.ndarray:
    t = np.asarray(value, dtype=float)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise ValueError(f"{name}: expected a finite 4x4 rigid transform, got shape {t.shape}")
    r = t[:3, :3]
    if not (np.allclose(r.T @ r, np.eye(3), atol=1e-9) and np.linalg.det(r) > 0.0
            and np.array_equal(t[3], [0.0, 0.0, 0.0, 1.0])):
        raise ValueError(f"{name}: expected a rotation (orthonormal, det +1) and last row [0 0 0 1], got {t.tolist()}")
    return t


def velocity_twist(tool_from_camera: ArrayLike) -> np.ndarray:
    """The 6x6 matrix V that maps a camera twist (camera frame) to the tool's twist (tool frame).

    tool_from_camera = [R t; 0 1] is the camera's pose in the tool frame (p_tool = R p_cam + t).
    V = [[R, [t]x R], [0, R]] (ViSP's vpVelocityTwistMatrix): the tool origin moves with
    R v + (R w) x (-t), the frame turns with R w. Both twists are (v, w) of the frame's origin.
    """
    t = _rigid_transform("tool_from_camera", tool_from_camera)
    r, p = t[:3, :3], t[:3, 3]
    v = np.zeros((6, 6))
    v[:3, :3] = r
    v[:3, 3:] = _skew(p) @ r
    v[3:, 3:] = r
    return v


class JointVelocity:
    """Joint velocities [rad/s] that give the camera a commanded twist, for one arm and camera mount.

    Six joints, no `damping`: qdot = J^-1 X from one LU solve, J [J^-1 | qdot] = [I | X], whose
    J^-1 also gives `min_singular_bound` = 1 / |J^-1|_F, a lower bound on J's smallest singular
    value within a factor sqrt(n) (sigma_min / sqrt(n) <= bound <= sigma_min), for the price of
    six more right-hand sides instead of a second decomposition. Below `singular_threshold` the
    solve becomes damped least squares, qdot = J^T (J J^T + mu^2 I)^-1 X, with a variable damping
    mu^2 = threshold^2 - bound^2 that rises continuously from 0 at the threshold to mu = threshold
    at the singularity, so |qdot| <= |X| / (2 mu) stays finite there. `damping` > 0 damps always
    (mu >= damping). Both are in J's units (m for the linear rows, the arm being in metres).
    Other joint counts: damped least squares, least squares (n < 6) or least norm (n > 6) at
    mu = 0, with the exact sigma_min as the bound.

    After each solve: `min_singular_bound`, `damping_used` (mu) and `jacobian` (the buffer the
    next solve overwrites); `min_singular_value()` is the exact sigma_min (one more SVD, on demand).
    """

    def __init__(self, arm: DHArm, tool_from_camera: ArrayLike, damping: float = 0.0,
                 singular_threshold: float = 0.01) -> None:
        if not (math.isfinite(damping) and damping >= 0.0):
            raise ValueError(f"damping: expected a finite number >= 0, got {damping!r}")
        if not (math.isfinite(singular_threshold) and singular_threshold > 0.0):
            raise ValueError(f"singular_threshold: expected a finite number > 0, got {singular_threshold!r}")
        self.arm = arm
        self.damping = float(damping)
        self.singular_threshold = float(singular_threshold)
        self.tool_from_camera = _rigid_transform("tool_from_camera", tool_from_camera).copy()
        self.tool_from_camera.setflags(write=False)
        self._twist_matrix = velocity_twist(self.tool_from_camera)
        self._fast = FastJacobian(arm)
        self._rotation_t = self._fast.tool_rotation.T
        self._tool_twist = np.empty((2, 3))
        self._flat_tool_twist = self._tool_twist.reshape(6)
        self._rhs_t = np.zeros((7, 6))  # rows: I, then the base-frame twist X
        self._rhs_t[:6] = np.eye(6)
        self._rhs = self._rhs_t.T
        self._base_twist = self._rhs_t[6]
        self._base_rows = self._base_twist.reshape(2, 3)  # (R v, R w)
        self._eye6 = np.eye(6)
        self._eye_n = np.eye(arm.n)
        self.min_singular_bound = math.nan
        self.damping_used = math.nan

    @property
    def jacobian(self) -> np.ndarray:
        """The Jacobian (6, n) of the last solve (a buffer the next solve overwrites)."""
        return self._fast.jacobian

    def min_singular_value(self) -> float:
        """The exact smallest singular value of the last solve's Jacobian (one SVD)."""
        return float(np.linalg.svd(self._fast.jacobian, compute_uv=False)[-1])

    def solve(self, q: ArrayLike, camera_twist: ArrayLike) -> np.ndarray:
        """Joint velocities qdot (n,) [rad/s] at joints q [rad] for a camera twist (6,) [m/s, rad/s]."""
        qv = np.asarray(q, dtype=float)
        x = np.asarray(camera_twist, dtype=float)
        n = self.arm.n
        if qv.shape != (n,) or not math.isfinite(sum(qv.tolist())):
            raise ValueError(f"q: expected {n} finite joint angles [rad], got {qv.tolist()}")
        if x.shape != (6,) or not math.isfinite(sum(x.tolist())):
            raise ValueError(f"camera_twist: expected 6 finite values [m/s, rad/s], got {x.tolist()}")
        jac = self._fast.update(qv)
        np.dot(self._twist_matrix, x, out=self._flat_tool_twist)
        np.dot(self._tool_twist, self._rotation_t, out=self._base_rows)
        solution = None
        if n == 6:
            try:
                solution = np.linalg.solve(jac, self._rhs)  # [J^-1 | qdot]
                inverse = solution[:, :6]
                bound = 1.0 / math.sqrt(np.vdot(inverse, inverse))
            except np.linalg.LinAlgError:  # exactly singular
                bound = 0.0
        else:
            bound = float(np.linalg.svd(jac, compute_uv=False)[-1])
        threshold, mu = self.singular_threshold, self.damping
        if bound < threshold:
            mu = max(mu, math.sqrt(threshold * threshold - bound * bound))
        self.min_singular_bound = bound
        self.damping_used = mu
        qdot = solution[:, 6].copy() if mu == 0.0 and solution is not None else self._damped(jac, mu * mu)
        if not math.isfinite(sum(qdot.tolist())):
            raise ValueError(f"joint velocities not finite at q = {qv.tolist()} (sigma_min bound {bound:.3g})")
        return qdot

    def _damped(self, jac: np.ndarray, mu2: float) -> np.ndarray:
        """Damped least squares for the twist in the right-hand side buffer."""
        x = self._base_twist
        if jac.shape[1] >= 6:  # J^T (J J^T + mu^2 I)^-1 X
            return jac.T @ np.linalg.solve(jac @ jac.T + mu2 * self._eye6, x)
        # (J^T J + mu^2 I)^-1 J^T X: the same for mu > 0, and least squares at mu = 0
        return np.linalg.solve(jac.T @ jac + mu2 * self._eye_n, jac.T @ x)
