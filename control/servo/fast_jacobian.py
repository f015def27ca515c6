"""The geometric Jacobian of a DHArm in preallocated buffers: control.kinematics.jacobian for a servo loop.

Same maths as control/kinematics/dh.py (link matrices A_i = cos P_i + sin Q_i + K_i from the
arm's own P, Q, K, the frames chained by 4x4 products, columns [z_i x (p - o_i); z_i]), so the
result matches `jacobian(arm, q)` to rounding (the tests hold it to 1e-12); dh.py itself is
untouched. What differs is the cost, about a third: every intermediate lives in a buffer made
once; the n link matrices are one batched product (cos, sin, 1) @ (P, Q, K) instead of four
array operations; the chain uses np.dot on prebuilt views (half of matmul's call overhead on
4x4); and one gather (np.take with fixed indices) lays out z and the rotated copies of z, o and
p that the cross products need, so the Jacobian is three more array operations, in place.
"""

from __future__ import annotations

import numpy as np

from control.kinematics.dh import DHArm

__all__ = ["FastJacobian"]

#: (z x r)_k = z_{k+1} r_{k+2} - z_{k+2} r_{k+1}
_UP, _DOWN = (1, 2, 0), (2, 0, 1)


def _gather_indices(n: int) -> np.ndarray:
    """Flat indices into the (n + 1, 4, 4) frames for rows 1-7 of the work buffer (see FastJacobian)."""
    idx = np.empty((7, 3, n), dtype=np.intp)
    for i in range(n):
        for k in range(3):
            idx[0, k, i] = 16 * i + 4 * k + 2  # z_i
            idx[1, k, i] = 16 * i + 4 * _UP[k] + 2
            idx[2, k, i] = 16 * i + 4 * _DOWN[k] + 2
            idx[3, k, i] = 16 * i + 4 * _DOWN[k] + 3  # o_i
            idx[4, k, i] = 16 * i + 4 * _UP[k] + 3
            idx[5, k, i] = 16 * n + 4 * _DOWN[k] + 3  # p, the same for every joint
            idx[6, k, i] = 16 * n + 4 * _UP[k] + 3
    return idx


class FastJacobian:
    """Geometric Jacobian (6, n) in the base frame at the tool point, rows [v; w], for one arm.

    `update(q)` recomputes the frames and the Jacobian into buffers that the next call
    overwrites: copy what you keep. `tool_rotation` is the base-from-tool rotation (3x3) and
    `tool_position` the tool point (3,) [m] of the last update, views of the same buffers. q [rad]
    is not checked here (the caller validates).
    """

    def __init__(self, arm: DHArm) -> None:
        n = arm.n
        self.arm = arm
        # the arm's precomputed link parts (dh.py's own, so the link matrices are the same numbers)
        self._offset = arm._offset
        self._parts = np.stack((arm._p, arm._q, arm._k), axis=1).reshape(n, 3, 16)
        self._tool = None if arm._tool_is_identity else arm.tool
        self._theta = np.empty(n)
        self._trig = np.ones((n, 1, 3))  # (cos, sin, 1) per link
        self._cos, self._sin = self._trig[:, 0, 0], self._trig[:, 0, 1]
        links = np.empty((n, 4, 4))
        self._flat_links = links.reshape(n, 1, 16)
        self._frames = np.empty((n + 1, 4, 4))
        self._frames[0] = np.eye(4)
        frames = list(self._frames)
        self._chain = [(frames[i], links[i], frames[i + 1]) for i in range(1, n)]
        self._first, self._first_link, self._last = frames[1], links[0], frames[n]
        self._flat_frames = self._frames.reshape(-1)
        self._indices = _gather_indices(n)
        # work rows (3, n) each: 0 v = z x r, 1 z, 2-3 z up/down, 4-5 o down/up, 6-7 p down/up
        work = np.empty((8, 3, n))
        self._gathered = work[1:]
        self._v, self._z_up, self._z_down = work[0], work[2], work[3]
        self._o, self._p = work[4:6], work[6:8]
        self._z_rot = work[2:4]
        self.jacobian: np.ndarray = work[:2].reshape(6, n)
        self.tool_rotation: np.ndarray = self._frames[n, :3, :3]
        self.tool_position: np.ndarray = self._frames[n, :3, 3]

    def update(self, q: np.ndarray) -> np.ndarray:
        """The Jacobian (6, n) at joint angles q [rad] (a view of this object's buffer)."""
        np.add(q, self._offset, out=self._theta)
        np.cos(self._theta, out=self._cos)
        np.sin(self._theta, out=self._sin)
        np.matmul(self._trig, self._parts, out=self._flat_links)  # A = c P + s Q + K
        self._first[...] = self._first_link
        for left, right, out in self._chain:
            np.dot(left, right, out=out)
        if self._tool is not None:
            self._last[...] = self._last @ self._tool
        np.take(self._flat_frames, self._indices, out=self._gathered, mode="wrap")
        np.subtract(self._p, self._o, out=self._o)  # r = p - o, both orders
        np.multiply(self._z_rot, self._o, out=self._z_rot)
        np.subtract(self._z_up, self._z_down, out=self._v)
        return self.jacobian
