"""control.kinematics: FK against an independent D-H product, Jacobian against finite
differences, the Tsai closed-form IK by round trip, DLS IK on both arms."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from control.kinematics import (
    ELBOW_DOWN,
    ELBOW_UP,
    HIWIN_RA605,
    TSAI_5DOF,
    TSAI_GEOMETRY,
    DHArm,
    ToolPose,
    TsaiGeometry,
    forward,
    forward_shared,
    jacobian,
    link_frames,
    link_matrices,
    rotation_log,
    solve_dls,
    solve_tsai,
    tool_pose,
    tsai_arm,
    wrap_angle,
)

ARMS = [TSAI_5DOF, HIWIN_RA605]
CONFIG = Path(__file__).parents[1] / "hil" / "configs" / "pulse_card_5dof.toml"
G = TSAI_GEOMETRY


# --- an independent oracle: the D-H table written out, one explicit matrix per link ---


def _dh_matrix(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def _tsai_oracle(q: np.ndarray, d1: float, a1: float, a2: float, d2: float) -> np.ndarray:
    """Table I of Tsai et al. typed in again: (theta, d, a, alpha) per joint."""
    h = math.pi / 2
    rows = [
        (q[0], d1, 0.0, h),
        (q[1], 0.0, a1, 0.0),
        (q[2], 0.0, a2, 0.0),
        (q[3] + h, 0.0, 0.0, h),
        (q[4], d2, 0.0, 0.0),
    ]
    t = np.eye(4)
    for row in rows:
        t = t @ _dh_matrix(*row)
    return t


def _ra605_oracle(q: np.ndarray) -> np.ndarray:
    h = math.pi / 2
    rows = [
        (q[0], 0.375, 0.030, -h),
        (q[1] - h, 0.0, 0.340, 0.0),
        (q[2], 0.0, 0.040, -h),
        (q[3], 0.338, 0.0, h),
        (q[4], 0.0, 0.0, -h),
        (q[5], 0.0865, 0.0, 0.0),
    ]
    t = np.eye(4)
    for row in rows:
        t = t @ _dh_matrix(*row)
    return t


def _random_q(rng: np.random.Generator, arm: DHArm, count: int) -> np.ndarray:
    return rng.uniform(arm.lower, arm.upper, size=(count, arm.n))


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# --- models ---


def test_tsai_model_matches_bench_config() -> None:
    joints = tomllib.loads(CONFIG.read_text())["driver"]["joints"]
    assert tuple(j["name"] for j in joints) == TSAI_5DOF.joint_names
    np.testing.assert_array_equal(TSAI_5DOF.lower, [j["lower"] for j in joints])
    np.testing.assert_array_equal(TSAI_5DOF.upper, [j["upper"] for j in joints])


def test_zero_poses() -> None:
    t = forward(TSAI_5DOF, np.zeros(5))  # stretched out along +x, tool axis along +x
    np.testing.assert_allclose(t[:3, 3], [G.a1 + G.a2 + G.d2, 0.0, G.d1], atol=1e-15)
    np.testing.assert_allclose(t[:3, 2], [1.0, 0.0, 0.0], atol=1e-15)
    t = forward(HIWIN_RA605, np.zeros(6))  # upper arm up, forearm forward
    np.testing.assert_allclose(t[:3, 3], [0.03 + 0.338 + 0.0865, 0.0, 0.375 + 0.340 + 0.04], atol=1e-15)
    np.testing.assert_allclose(t[:3, 2], [1.0, 0.0, 0.0], atol=1e-15)


# --- forward kinematics and frames ---


def test_fk_matches_independent_product_tsai() -> None:
    rng = np.random.default_rng(1)
    geometry = TsaiGeometry(d1=0.31, a1=0.27, a2=0.19, d2=0.07)
    arm = tsai_arm(geometry)
    for q in _random_q(rng, arm, 300):
        np.testing.assert_allclose(forward(arm, q), _tsai_oracle(q, 0.31, 0.27, 0.19, 0.07), atol=1e-14)
        np.testing.assert_allclose(forward(TSAI_5DOF, q), _tsai_oracle(q, G.d1, G.a1, G.a2, G.d2), atol=1e-14)


@pytest.mark.parametrize("arm", ARMS, ids=lambda a: a.name)
def test_fk_remembers_its_answers_without_sharing_them(arm: DHArm) -> None:
    """A repeated joint vector gets the first answer's bits, in a new writable array; past FK_MEMO_SIZE
    joint vectors (the memo starts again) every answer is still the plain product's."""
    rng = np.random.default_rng(3)
    qs = list(_random_q(rng, arm, 40))
    for q in qs + qs[::-1] + qs:
        a = link_matrices(arm, q)
        plain = a[0]
        for i in range(1, arm.n):
            plain = plain @ a[i]
        t = forward(arm, q)
        assert t.tobytes() == plain.tobytes() and t.flags.writeable
        t[:] = 0.0  # the caller's to keep: the next answer is not touched
        assert forward(arm, q.copy()).tobytes() == plain.tobytes()
        assert not forward_shared(arm, q).flags.writeable


def test_tool_pose_is_the_fk_matrix_read_as_arrays() -> None:
    rng = np.random.default_rng(4)
    for q in _random_q(rng, TSAI_5DOF, 200):
        t = forward(TSAI_5DOF, q)
        approach = t[:3, 2]
        pitch = math.atan2(approach[2], approach[0] * math.cos(q[0]) + approach[1] * math.sin(q[0]))
        plain = ToolPose(float(t[0, 3]), float(t[1, 3]), float(t[2, 3]), wrap_angle(math.atan2(t[1, 0], t[0, 0])),
                         pitch)
        assert tool_pose(TSAI_5DOF, q) == plain


def test_fk_matches_independent_product_ra605() -> None:
    rng = np.random.default_rng(2)
    for q in _random_q(rng, HIWIN_RA605, 300):
        np.testing.assert_allclose(forward(HIWIN_RA605, q), _ra605_oracle(q), atol=1e-14)


def test_link_frames_layout_and_tool() -> None:
    tool = np.eye(4)
    tool[:3, :3] = _rz(0.3)
    tool[:3, 3] = [0.01, -0.02, 0.05]
    arm = DHArm("ra605_with_tool", HIWIN_RA605.links, tool)
    q = np.random.default_rng(3).uniform(arm.lower, arm.upper)
    frames = link_frames(arm, q)
    assert frames.shape == (arm.n + 1, 4, 4)
    np.testing.assert_array_equal(frames[0], np.eye(4))
    np.testing.assert_allclose(frames[-1], forward(arm, q), atol=1e-15)
    np.testing.assert_allclose(frames[-1], _ra605_oracle(q) @ tool, atol=1e-14)
    np.testing.assert_allclose(frames[1], _dh_matrix(q[0], 0.375, 0.030, -math.pi / 2), atol=1e-15)


def test_bad_joint_vector_is_rejected() -> None:
    with pytest.raises(ValueError, match="5 joints"):
        forward(TSAI_5DOF, np.zeros(6))


# --- Jacobian ---


@pytest.mark.parametrize("arm", ARMS, ids=lambda a: a.name)
def test_jacobian_matches_central_differences(arm: DHArm) -> None:
    rng = np.random.default_rng(4)
    h = 1e-6
    for q in _random_q(rng, arm, 40):
        jac = jacobian(arm, q)
        assert jac.shape == (6, arm.n)
        for i in range(arm.n):
            dq = np.zeros(arm.n)
            dq[i] = h
            tp, tm = forward(arm, q + dq), forward(arm, q - dq)
            np.testing.assert_allclose(jac[:3, i], (tp[:3, 3] - tm[:3, 3]) / (2 * h), atol=1e-8)
            # angular velocity in the base frame: log(R(q+h) R(q-h)^T) / 2h
            np.testing.assert_allclose(jac[3:, i], rotation_log(tp[:3, :3] @ tm[:3, :3].T) / (2 * h), atol=1e-8)


# --- helpers ---


def test_wrap_angle_and_rotation_log() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi + 0.1) == pytest.approx(-math.pi + 0.1, abs=1e-12)
    rng = np.random.default_rng(5)
    for angle in [0.0, 1e-9, 1e-4, 1.0, 3.0, math.pi - 1e-7, math.pi]:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        r = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
        w = rotation_log(r)
        if angle < math.pi - 1e-6:
            np.testing.assert_allclose(w, angle * axis, atol=1e-12)
        else:  # at pi the axis sign is arbitrary
            assert abs(abs(w @ axis) - angle) < 1e-6


# --- Tsai closed form ---


def _pitch_constrained_q(rng: np.random.Generator, count: int) -> np.ndarray:
    """q inside the limits with q2 + q3 + q4 = -90 deg, clear of the singular sets."""
    lo, hi = TSAI_5DOF.lower, TSAI_5DOF.upper
    out = []
    while len(out) < count:
        q = rng.uniform(lo, hi)
        q[3] = -math.pi / 2 - q[1] - q[2]
        xc = G.a1 * math.cos(q[1]) + G.a2 * math.cos(q[1] + q[2])  # wrist centre radius
        if lo[3] <= q[3] <= hi[3] and abs(q[2]) > 1e-3 and xc > 1e-3:
            out.append(q)
    return np.array(out)


def test_tsai_round_trip_5000_poses_both_elbows() -> None:
    rng = np.random.default_rng(6)
    qs = _pitch_constrained_q(rng, 5000)
    positions = np.array([forward(TSAI_5DOF, q)[:3, 3] for q in qs])
    # coverage: both elbows, all azimuths, the whole radial and height range
    assert (qs[:, 2] < 0).sum() > 1000 and (qs[:, 2] > 0).sum() > 1000
    radius = np.hypot(positions[:, 0], positions[:, 1])
    assert radius.min() < 0.01 and radius.max() > 0.41
    assert positions[:, 2].min() < -0.2 and positions[:, 2].max() > 0.45
    in_box = (radius > 0.18) & (radius < 0.35) & (positions[:, 2] > 0.0) & (positions[:, 2] < 0.35)
    assert in_box.sum() > 1000  # the Remark-2 working box is well sampled
    assert np.ptp(np.arctan2(positions[:, 1], positions[:, 0])) > 2 * TSAI_5DOF.upper[0] - 0.1  # +-170 deg
    for q in qs:
        pose = tool_pose(TSAI_5DOF, q)
        assert pose.pitch == pytest.approx(-math.pi / 2, abs=1e-9)
        result = solve_tsai(G, pose, elbow=ELBOW_UP if q[2] < 0 else ELBOW_DOWN)
        assert result.ok, (q, result.reason)
        assert result.reason == ""
        back = tool_pose(G, result.q)
        assert abs(back.x - pose.x) < 1e-9 and abs(back.y - pose.y) < 1e-9 and abs(back.z - pose.z) < 1e-9
        assert abs(wrap_angle(back.yaw - pose.yaw)) < 1e-9
        assert abs(back.pitch + math.pi / 2) < 1e-9
        # the solver returns the very configuration that made the pose (same elbow branch)
        np.testing.assert_allclose(result.q, q, atol=1e-6)


def test_tsai_elbow_follows_current_q3() -> None:
    rng = np.random.default_rng(7)
    for q in _pitch_constrained_q(rng, 200):
        pose = tool_pose(G, q)
        result = solve_tsai(G, pose, q_current=q + rng.normal(scale=0.01, size=5) * [1, 1, 0, 1, 1])
        assert result.ok
        assert np.sign(result.q[2]) == np.sign(q[2])
    pose = ToolPose(0.25, 0.05, 0.1, 0.3)
    assert solve_tsai(G, pose).q[2] < 0  # default: elbow up


def test_tsai_yaw_and_eq18_mapping() -> None:
    """yaw is the heading of tool x; q5 = q1 - yaw (eq. 18 with angles about the approach axis)."""
    for q1, yaw in [(0.0, 0.0), (0.4, 0.0), (0.4, 1.2), (-2.0, 2.9)]:
        pose = ToolPose(0.25 * math.cos(q1), 0.25 * math.sin(q1), 0.1, yaw)
        result = solve_tsai(G, pose)
        assert result.ok
        assert result.q[0] == pytest.approx(q1, abs=1e-12)
        assert result.q[4] == pytest.approx(wrap_angle(q1 - yaw), abs=1e-12)
        t = forward(TSAI_5DOF, result.q)
        np.testing.assert_allclose(t[:3, 0], [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-12)
        np.testing.assert_allclose(t[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)


def test_tsai_remark2_workspace_is_reachable_elbow_up() -> None:
    """Every Remark-2 depth (and the moves between them) over r 0.18-0.35 m, any azimuth."""
    rng = np.random.default_rng(8)
    margin = math.radians(3)
    for r in np.linspace(0.18, 0.35, 18):
        for z in [*np.linspace(0.0, 0.35, 15), 0.27, 0.30]:
            azimuth, yaw = rng.uniform(-2.9, 2.9), rng.uniform(-math.pi, math.pi)
            pose = ToolPose(r * math.cos(azimuth), r * math.sin(azimuth), z, yaw)
            result = solve_tsai(G, pose, elbow=ELBOW_UP)
            assert result.ok, (r, z, result.reason)
            q = result.q
            assert np.all(q[1:4] > TSAI_5DOF.lower[1:4] + margin) and np.all(q[1:4] < TSAI_5DOF.upper[1:4] - margin)
            assert math.hypot(r, z - G.d1 + G.d2) < 0.95 * G.reach


def test_tsai_unreachable_poses_are_reported() -> None:
    far = solve_tsai(G, ToolPose(0.6, 0.0, 0.3, 0.0))
    assert not far.ok and far.q is None
    assert far.reason == "unreachable: wrist centre 0.612 m from the shoulder, reach is 0.420 m"
    below = solve_tsai(G, ToolPose(0.2, 0.0, -0.4, 0.0))
    assert not below.ok and below.reason.startswith("unreachable: wrist centre 0.614 m from the shoulder")
    close = solve_tsai(G, ToolPose(0.03, 0.0, G.d1 - G.d2, 0.0))  # wrist centre 0.03 m from the shoulder
    assert not close.ok
    assert close.reason == (
        "unreachable: wrist centre 0.030 m from the shoulder, closer than the minimum reach 0.060 m"
    )
    folded = solve_tsai(G, ToolPose(0.07, 0.0, 0.2, 0.0))  # reachable only by folding the elbow past 135 deg
    assert not folded.ok
    assert folded.reason.startswith("out of joint limits (elbow up): joint 'elbow' would need -168.6 deg")
    assert "outside its limits [-135.0, 135.0] deg" in folded.reason
    behind = solve_tsai(G, ToolPose(-0.25, 0.01, 0.1, 0.0))
    assert not behind.ok
    assert "joint 'base' would need 177.7 deg, outside its limits [-170.0, 170.0] deg" in behind.reason
    tilted = solve_tsai(G, ToolPose(0.25, 0.0, 0.1, 0.0, pitch=-1.0))
    assert not tilted.ok and tilted.reason.startswith("unsupported pitch -57.296 deg")
    nan = solve_tsai(G, ToolPose(math.nan, 0.0, 0.1, 0.0))
    assert not nan.ok and nan.reason.startswith("invalid pose")


def test_tsai_base_singularity_keeps_base_angle() -> None:
    wide = TsaiGeometry(lower=(-7.0,) * 5, upper=(7.0,) * 5)  # the bench limits exclude this pose
    pose = ToolPose(0.0, 0.0, 0.35, 0.4)
    for q_current in (None, np.array([1.1, 0.5, -1.0, 0.0, 0.0])):
        result = solve_tsai(wide, pose, q_current=q_current)
        assert result.ok and np.all(np.isfinite(result.q))
        assert result.q[0] == (0.0 if q_current is None else 1.1)
        back = tool_pose(wide, result.q)
        np.testing.assert_allclose(back.position, pose.position, atol=1e-12)
        assert abs(wrap_angle(back.yaw - pose.yaw)) < 1e-12
    bench = solve_tsai(G, pose)  # with the bench limits: a clear not-ok, no NaN
    assert not bench.ok and "out of joint limits" in bench.reason


def test_tsai_roll_picks_equivalent_angle_nearest_current() -> None:
    roomy = TsaiGeometry(lower=(*G.lower[:4], -6.0), upper=(*G.upper[:4], 6.0))
    pose = ToolPose(0.25, 0.0, 0.1, -3.0)  # q5 = 0 - yaw = 3.0 rad, or 3.0 - 2 pi
    assert solve_tsai(roomy, pose).q[4] == pytest.approx(3.0)
    near = solve_tsai(roomy, pose, q_current=[0.0, 0.5, -1.0, 0.0, -3.0])
    assert near.q[4] == pytest.approx(3.0 - 2 * math.pi)


# --- damped least squares ---


def test_dls_agrees_with_closed_form() -> None:
    rng = np.random.default_rng(9)
    for q in _pitch_constrained_q(rng, 200):
        pose = tool_pose(G, q)
        closed = solve_tsai(G, pose, elbow=ELBOW_UP if q[2] < 0 else ELBOW_DOWN)
        target = forward(TSAI_5DOF, closed.q)
        start = np.clip(closed.q + rng.normal(scale=0.05, size=5), TSAI_5DOF.lower, TSAI_5DOF.upper)
        numeric = solve_dls(TSAI_5DOF, target, start)
        assert numeric.ok, numeric.reason
        reached = forward(TSAI_5DOF, numeric.q)
        np.testing.assert_allclose(reached[:3, 3], [pose.x, pose.y, pose.z], atol=1e-9)
        assert np.linalg.norm(rotation_log(reached[:3, :3] @ target[:3, :3].T)) < 1e-9
        if abs(q[2]) > 0.2:  # near the stretched arm DLS may cross to the other elbow branch
            np.testing.assert_allclose(numeric.q, closed.q, atol=1e-6)


@pytest.mark.parametrize("position_only", [False, True])
def test_dls_ra605_converges_from_nearby_starts(position_only: bool) -> None:
    rng = np.random.default_rng(10)
    arm = HIWIN_RA605
    margin = 0.2  # keep the true solution inside the limits, so clamping does not bite
    for q in rng.uniform(arm.lower + margin, arm.upper - margin, size=(300, arm.n)):
        if np.linalg.svd(jacobian(arm, q), compute_uv=False)[-1] < 1e-3:
            continue  # a singular target: convergence is slow there by nature
        target = forward(arm, q)
        start = q + rng.normal(scale=0.1, size=arm.n)
        result = solve_dls(arm, target, start, position_only=position_only)
        assert result.ok, result.reason
        assert result.residual <= 1e-10 and result.iterations <= 20
        reached = forward(arm, result.q)
        np.testing.assert_allclose(reached[:3, 3], target[:3, 3], atol=1e-10)
        if not position_only:
            assert np.linalg.norm(rotation_log(reached[:3, :3] @ target[:3, :3].T)) < 1e-10
        assert np.all(result.q >= arm.lower) and np.all(result.q <= arm.upper)


def test_dls_reports_unreachable_target_with_residual() -> None:
    target = np.eye(4)
    target[:3, 3] = [2.0, 0.0, 0.5]  # far outside the RA605's reach
    result = solve_dls(HIWIN_RA605, target, np.zeros(6), position_only=True, max_iter=30)
    assert not result.ok and result.q is None
    assert result.residual > 1.0
    assert "residual" in result.reason and " m" in result.reason
    assert not math.isnan(result.residual)


def test_tsai_a_pose_a_few_tenths_of_a_degree_past_a_joint_limit_is_solved_on_the_limit() -> None:
    """A lift above an object close to the base can need the elbow just past its limit: within
    LIMIT_TOLERANCE the solver puts the joint on the limit (the pose missed by millimetres), past it
    the pose is refused naming the joint."""
    from control.kinematics.tsai_ik import LIMIT_TOLERANCE

    lower = G.lower[2]
    for past, solved in ((math.radians(0.2), True), (LIMIT_TOLERANCE + math.radians(0.5), False)):
        q = np.array([0.8, 1.2, lower - past, 0.0, 0.3])
        q[3] = -math.pi / 2 - q[1] - q[2]  # tool down
        result = solve_tsai(G, tool_pose(TSAI_5DOF, q), elbow=ELBOW_UP)
        assert result.ok is solved, result.reason
        if solved:
            assert result.q[2] == lower
            miss = np.linalg.norm(forward(TSAI_5DOF, result.q)[:3, 3] - forward(TSAI_5DOF, q)[:3, 3])
            assert 0 < miss < 0.002, miss
        else:
            assert "joint 'elbow' would need" in result.reason
