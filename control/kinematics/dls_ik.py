"""Damped-least-squares (Levenberg-Marquardt) numerical IK for any DHArm.

Error in the base frame: e = [p_target - p; log(R_target R^T)] (metres, radians), or the
position part alone. Step dq solves the damped normal equations; the damping shrinks
after a step that lowers |e| (towards Gauss-Newton, quadratic convergence near the
solution) and grows after one that does not (the step is then retried). Joint limits
are respected by clamping each trial q. Used for the 6-DOF RA605 and to cross-check the
closed form of the 5-DOF arm.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from control.kinematics.dh import DHArm, forward, jacobian_from_frames, link_frames
from control.kinematics.rotations import rotation_log
from control.kinematics.tsai_ik import IKResult

_DAMPING_MIN = 1e-12
_DAMPING_MAX = 1e6


def pose_error(target: np.ndarray, current: np.ndarray, position_only: bool = False) -> np.ndarray:
    """[p_t - p; log(R_t R^T)] (6,) or p_t - p (3,), both in the base frame."""
    dp = target[:3, 3] - current[:3, 3]
    if position_only:
        return dp
    return np.concatenate((dp, rotation_log(target[:3, :3] @ current[:3, :3].T)))


def _step(jac: np.ndarray, err: np.ndarray, damping: float) -> np.ndarray:
    m, n = jac.shape
    if m <= n:  # J^T (J J^T + l I)^-1 e
        return jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(m), err)
    return np.linalg.solve(jac.T @ jac + damping * np.eye(n), jac.T @ err)  # (J^T J + l I)^-1 J^T e


def solve_dls(
    arm: DHArm,
    target: np.ndarray,
    q0: ArrayLike,
    *,
    position_only: bool = False,
    damping: float = 1e-3,
    tol: float = 1e-10,
    max_iter: int = 100,
) -> IKResult:
    """Joint angles bringing the tool to target (4x4 base-to-tool), iterating from q0.

    ok when |e| <= tol (e as in pose_error, metres and radians mixed in one norm);
    otherwise ok=False with the residual in reason and in IKResult.residual. damping is
    the initial Levenberg-Marquardt parameter (added to J J^T or J^T J).
    """
    target = np.asarray(target, dtype=float)
    if target.shape != (4, 4):
        raise ValueError(f"target must be a 4x4 transform, got shape {target.shape}")
    q = np.clip(np.asarray(q0, dtype=float), arm.lower, arm.upper)
    if q.shape != (arm.n,):
        raise ValueError(f"arm {arm.name!r} has {arm.n} joints; q0 has shape {q.shape}")
    if not (np.all(np.isfinite(target)) and np.all(np.isfinite(q))):
        return IKResult(False, None, "invalid input: non-finite target or start")
    rows = slice(0, 3) if position_only else slice(0, 6)
    frames = link_frames(arm, q)
    err = pose_error(target, frames[-1], position_only)
    norm = float(np.linalg.norm(err))
    lam = damping
    iterations = 0
    while norm > tol and iterations < max_iter:
        iterations += 1
        jac = jacobian_from_frames(frames)[rows]
        while True:
            trial = np.clip(q + _step(jac, err, lam), arm.lower, arm.upper)
            trial_err = pose_error(target, forward(arm, trial), position_only)
            trial_norm = float(np.linalg.norm(trial_err))
            if trial_norm < norm:
                lam = max(lam * 0.1, _DAMPING_MIN)
                break
            lam *= 10.0
            if lam > _DAMPING_MAX:
                break
        if lam > _DAMPING_MAX:
            break
        q = trial
        frames = link_frames(arm, q)
        err = pose_error(target, frames[-1], position_only)
        norm = float(np.linalg.norm(err))
    if norm <= tol:
        return IKResult(True, q, "", residual=norm, iterations=iterations)
    dp = float(np.linalg.norm(err[:3]))
    detail = f"position {dp:.2e} m"
    if not position_only:
        detail += f", orientation {float(np.linalg.norm(err[3:])):.2e} rad"
    why = "did not converge"
    if lam > _DAMPING_MAX:
        why = "stalled (no damped step lowers the error: a joint limit, singularity or local minimum)"
    return IKResult(
        False,
        None,
        f"{why}: residual {norm:.2e} ({detail}) after {iterations} iterations",
        residual=norm,
        iterations=iterations,
    )
