"""Standard Denavit-Hartenberg serial arms: forward kinematics, link frames, Jacobian.

Convention (standard, "distal" D-H): the transform from frame i-1 to frame i is

    A_i(q_i) = Rz(q_i + theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)

and the base-to-tool transform is T = A_1 A_2 ... A_n @ tool, where `tool` is a fixed
transform from the last D-H frame to the tool point. Joint i turns about the z axis of
frame i-1. All joints are revolute. Metres and radians.

Speed: A_i is linear in (cos, sin) of its angle, A_i = c_i P_i + s_i Q_i + K_i with
P, Q, K constant per arm. They are precomputed once per arm, so one forward pass is a
few array operations and n small matrix products. An arm also remembers its last few
`forward` results by joint vector (`FK_MEMO_SIZE`): a control period asks for the pose at the
same joints several times (the controller at the planned joints, the bench at the true ones,
the camera renderer again at those), and a repeat is a copy of the first answer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

_EYE4 = np.eye(4)
_EYE4.setflags(write=False)

FK_MEMO_SIZE = 16
"""How many `forward` results (by joint vector) an arm keeps; when full it starts again empty."""


@dataclass(frozen=True)
class DHLink:
    """One revolute link in standard D-H form; lower/upper are joint limits on q (rad)."""

    a: float
    alpha: float
    d: float
    theta_offset: float = 0.0
    lower: float = -math.pi
    upper: float = math.pi
    name: str = ""


def _constant_parts(links: tuple[DHLink, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P, Q, K (n, 4, 4) with A_i = cos(theta_i) P_i + sin(theta_i) Q_i + K_i."""
    n = len(links)
    p, q, k = np.zeros((n, 4, 4)), np.zeros((n, 4, 4)), np.zeros((n, 4, 4))
    for i, link in enumerate(links):
        ca, sa = math.cos(link.alpha), math.sin(link.alpha)
        # Rz(theta) Tz(d) Tx(a) Rx(alpha) =
        # [[c, -s ca,  s sa, a c], [s, c ca, -c sa, a s], [0, sa, ca, d], [0, 0, 0, 1]]
        p[i, 0, 0], p[i, 1, 1], p[i, 1, 2], p[i, 0, 3] = 1.0, ca, -sa, link.a
        q[i, 1, 0], q[i, 0, 1], q[i, 0, 2], q[i, 1, 3] = 1.0, -ca, sa, link.a
        k[i, 2, 1], k[i, 2, 2], k[i, 2, 3], k[i, 3, 3] = sa, ca, link.d, 1.0
    return p, q, k


@dataclass(frozen=True, eq=False)
class DHArm:
    """A serial arm: its D-H links (base to flange) and a fixed flange-to-tool transform.

    Compared by identity (it holds arrays). The constant parts of the link matrices are
    precomputed at construction.
    """

    name: str
    links: tuple[DHLink, ...]
    tool: np.ndarray = field(default_factory=lambda: np.eye(4))
    _p: np.ndarray = field(init=False, repr=False)
    _q: np.ndarray = field(init=False, repr=False)
    _k: np.ndarray = field(init=False, repr=False)
    _offset: np.ndarray = field(init=False, repr=False)
    _lower: np.ndarray = field(init=False, repr=False)
    _upper: np.ndarray = field(init=False, repr=False)
    _tool_is_identity: bool = field(init=False, repr=False)
    _fk_memo: dict[bytes, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.links:
            raise ValueError(f"arm {self.name!r} has no links")
        tool = np.array(self.tool, dtype=float)
        if tool.shape != (4, 4):
            raise ValueError(f"arm {self.name!r}: tool must be 4x4, got shape {tool.shape}")
        tool.setflags(write=False)
        links = tuple(self.links)
        p, q, k = _constant_parts(links)
        arrays = {
            "_p": p,
            "_q": q,
            "_k": k,
            "_offset": np.array([link.theta_offset for link in links]),
            "_lower": np.array([link.lower for link in links]),
            "_upper": np.array([link.upper for link in links]),
        }
        object.__setattr__(self, "links", links)
        object.__setattr__(self, "tool", tool)
        object.__setattr__(self, "_tool_is_identity", bool(np.array_equal(tool, _EYE4)))
        object.__setattr__(self, "_fk_memo", {})
        for key, value in arrays.items():
            value.setflags(write=False)
            object.__setattr__(self, key, value)

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.links)

    @property
    def lower(self) -> np.ndarray:
        """Lower joint limits (rad), shape (n,)."""
        return self._lower

    @property
    def upper(self) -> np.ndarray:
        """Upper joint limits (rad), shape (n,)."""
        return self._upper

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names (the link's name, or "joint<i>" counted from 1 when unnamed)."""
        return tuple(link.name or f"joint{i + 1}" for i, link in enumerate(self.links))


def _joint_vector(arm: DHArm, q: ArrayLike) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (arm.n,):
        raise ValueError(f"arm {arm.name!r} has {arm.n} joints; q has shape {q.shape}")
    return q


def link_matrices(arm: DHArm, q: ArrayLike) -> np.ndarray:
    """The n link transforms A_i(q_i), shape (n, 4, 4)."""
    return _link_matrices(arm, _joint_vector(arm, q))


def _link_matrices(arm: DHArm, q: np.ndarray) -> np.ndarray:
    theta = q + arm._offset
    c = np.cos(theta)[:, None, None]
    s = np.sin(theta)[:, None, None]
    return c * arm._p + s * arm._q + arm._k


def forward(arm: DHArm, q: ArrayLike) -> np.ndarray:
    """Base-to-tool transform A_1 ... A_n @ tool (4x4) at joint angles q (a new array each call)."""
    return forward_shared(arm, q).copy()


def forward_shared(arm: DHArm, q: ArrayLike) -> np.ndarray:
    """`forward`, read-only and possibly the array an earlier call returned: for a caller that only reads it."""
    q = _joint_vector(arm, q)
    key = q.tobytes()  # the same bytes are the same angles: the same products, to the bit
    memo = arm._fk_memo
    t = memo.get(key)
    if t is None:
        a = _link_matrices(arm, q)
        t = a[0]
        for i in range(1, len(a)):
            t = t @ a[i]
        if not arm._tool_is_identity:
            t = t @ arm.tool
        t.setflags(write=False)
        if len(memo) >= FK_MEMO_SIZE:
            memo.clear()  # not an LRU: one dict operation at a time, safe for a caller in another thread
        memo[key] = t
    return t


def link_frames(arm: DHArm, q: ArrayLike) -> np.ndarray:
    """Frames in the base frame, shape (n + 1, 4, 4).

    frames[0] is the identity (the base frame, the axis of joint 1 is its z axis);
    frames[i] for 1 <= i < n is A_1 ... A_i (frame i, on the axis of joint i + 1);
    frames[n] is A_1 ... A_n @ tool, the tool frame, equal to forward(arm, q). The last
    D-H frame itself is not returned when the tool is not the identity.
    """
    a = link_matrices(arm, q)
    frames = np.empty((arm.n + 1, 4, 4))
    frames[0] = _EYE4
    frames[1] = a[0]
    for i in range(1, arm.n):
        np.matmul(frames[i], a[i], out=frames[i + 1])
    if not arm._tool_is_identity:
        frames[arm.n] = frames[arm.n] @ arm.tool
    return frames


def jacobian_from_frames(frames: np.ndarray) -> np.ndarray:
    """Geometric Jacobian (6, n) of the tool point from link_frames' output; rows [v; w]."""
    n = frames.shape[0] - 1
    z = frames[:n, :3, 2]
    r = frames[n, :3, 3] - frames[:n, :3, 3]
    jac = np.empty((6, n))
    # v_i = z_i x (p - o_i), written out: np.cross costs more than the whole FK here
    jac[0] = z[:, 1] * r[:, 2] - z[:, 2] * r[:, 1]
    jac[1] = z[:, 2] * r[:, 0] - z[:, 0] * r[:, 2]
    jac[2] = z[:, 0] * r[:, 1] - z[:, 1] * r[:, 0]
    jac[3:] = z.T
    return jac


def jacobian(arm: DHArm, q: ArrayLike) -> np.ndarray:
    """Geometric Jacobian (6, n) in the base frame for the tool point.

    Rows [v; w]: the tool point's linear velocity and the tool's angular velocity in base
    coordinates are J @ qdot. Column i is [z_i x (p - o_i); z_i] for the axis z_i and
    origin o_i of frame i (0-based), p the tool point.
    """
    return jacobian_from_frames(link_frames(arm, q))
