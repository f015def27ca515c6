"""Task-level switching (Tsai et al. 2015, Remarks 1-2): one pick-and-place as a state machine.

The machine is driven by a tiny idealised plant written here: the tool goes exactly to the
commanded pose each period (or one period late), a pinhole gripper camera mounted behind the
tool computes the object's pixel and a cube's image angle, and a two-jaw gripper takes two
periods to close or open. Optionally the plant truncates small speeds to zero, like the
quantising stepper card (Figs. 8, 12, 13).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np
import pytest

from control.reactive import TABLE_V_F1_IDEAL, TABLE_V_F3, ReactiveFunction, ReactiveParams
from control.task import (
    PICK_PLACE_STATES,
    PickPlaceConfig,
    PickPlaceStateMachine,
    PickPlaceTask,
    TaskCommand,
    TaskObservation,
    TaskState,
    gripper_closure,
    jaw_reports,
    next_state,
    state_row,
    table_v_functions,
)

S = TaskState
TS = 0.04  # 25 Hz, the paper's vision rate
F = 600.0  # focal length [px]
CX, CY = 320.0, 240.0
Z_MOVE = 0.30
OBJECT_Z = 0.0  # grasp point on the table (Z_pick = 0)
# Behind the tool so that an object right below it at Z_move lands on X_ref = (320, 320).
CAMERA_BEHIND = (320.0 - CY) * (Z_MOVE - OBJECT_Z) / F

OBJECT_ESTIMATE = (0.220, 0.090)  # overhead camera's approximate position
OBJECT_TRUE = np.array([0.232, 0.078, OBJECT_Z])
HOLE_XY = (0.050, -0.200)
HOLE_THETA = math.radians(30.0)
START = np.array([0.25, 0.0, 0.25])

EPS1 = 3.0
EPS3 = math.radians(1.5)
NEED = 3

SPHERE_SEQUENCE = [S.MOVE_ABOVE_OBJECT, S.ALIGN_OBJECT, S.DESCEND_TO_PICK, S.GRIP, S.LIFT, S.MOVE_TO_HOLE,
                   S.DESCEND_TO_PLACE, S.RELEASE, S.RETREAT, S.DONE]
CUBE_SEQUENCE = [S.MOVE_ABOVE_OBJECT, S.ALIGN_OBJECT, S.DESCEND_TO_PICK, S.GRIP, S.LIFT, S.MOVE_TO_HOLE,
                 S.ALIGN_WITH_HOLE, S.DESCEND_TO_PLACE, S.RELEASE, S.RETREAT, S.DONE]

N = r"(\d+\.\d)"
STILL = r", stationary for (\d+) periods"
REASONS = {
    (S.MOVE_ABOVE_OBJECT, S.ALIGN_OBJECT):
        rf"position error {N} mm <= 5\.0 mm above the object's overhead estimate \(0\.220, 0\.090\) m{STILL}",
    (S.ALIGN_OBJECT, S.DESCEND_TO_PICK, "sphere"): rf"image error {N} px <= 3\.0 px{STILL}",
    (S.ALIGN_OBJECT, S.DESCEND_TO_PICK, "cube"):
        rf"image error {N} px <= 3\.0 px and orientation error {N} deg <= 1\.5 deg{STILL}",
    (S.DESCEND_TO_PICK, S.GRIP): rf"depth error {N} mm <= 5\.0 mm at Z_pick 0\.000 m, gripper open{STILL}",
    (S.GRIP, S.LIFT): rf"gripper closed{STILL}",
    (S.LIFT, S.MOVE_TO_HOLE): rf"depth error {N} mm <= 5\.0 mm at Z_move 0\.300 m{STILL}",
    (S.MOVE_TO_HOLE, S.ALIGN_WITH_HOLE):
        rf"position error {N} mm <= 5\.0 mm above the hole \(0\.050, -0\.200\) m{STILL}",
    (S.MOVE_TO_HOLE, S.DESCEND_TO_PLACE):
        rf"position error {N} mm <= 5\.0 mm above the hole \(0\.050, -0\.200\) m{STILL}"
        r"; ALIGN_WITH_HOLE skipped: a sphere needs no wrist alignment for its round hole",
    (S.ALIGN_WITH_HOLE, S.DESCEND_TO_PLACE):
        rf"orientation error {N} deg <= 1\.5 deg to the hole orientation 30\.0 deg \(mod 90 deg\) "
        rf"and position error {N} mm <= 5\.0 mm{STILL}",
    (S.DESCEND_TO_PLACE, S.RELEASE, "sphere"): rf"depth error {N} mm <= 5\.0 mm at Z_place_ball 0\.270 m{STILL}",
    (S.DESCEND_TO_PLACE, S.RELEASE, "cube"): rf"depth error {N} mm <= 5\.0 mm at Z_place_cube 0\.350 m{STILL}",
    (S.RELEASE, S.RETREAT): rf"gripper open{STILL}",
    (S.RETREAT, S.DONE): rf"depth error {N} mm <= 5\.0 mm at Z_move 0\.300 m{STILL}",
}


def wrap(angle: float, period: float) -> float:
    return (angle + period / 2) % period - period / 2


def camera_axes(yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """x_c, y_c of the gripper camera in the world for tool yaw `yaw` (z_c = (0, 0, -1))."""
    s, c = math.sin(yaw), math.cos(yaw)
    return np.array([-s, c, 0.0]), np.array([c, s, 0.0])


@dataclass
class Plant:
    """Idealised arm + gripper camera + gripper + one object."""

    kind: str
    object_position: np.ndarray = field(default_factory=lambda: OBJECT_TRUE.copy())
    object_yaw: float = 0.0
    x: np.ndarray = field(default_factory=lambda: START.copy())
    yaw: float = 0.0
    lag: int = 0  # 0: reach the command in the same period; 1: one period late
    v_truncate: float = 0.0  # speeds [m/s] below this are not executed (quantising drive)
    w_truncate: float = 0.0  # yaw rates [rad/s] below this are not executed
    gripper_stuck: bool = False
    visible: bool = True
    angle_visible: bool = True
    gripper: int = 0  # 0 open .. 2 closed
    attached: bool = False
    grip_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    moved: bool = False
    pending: TaskCommand | None = None
    released_at: np.ndarray | None = None
    released_yaw: float | None = None

    def camera_position(self) -> np.ndarray:
        _, y_c = camera_axes(self.yaw)
        return self.x - CAMERA_BEHIND * y_c  # behind the tool: along -x_tool = -y_c

    def pixel(self) -> np.ndarray | None:
        if not self.visible or self.attached:
            return None
        d = self.object_position - self.camera_position()
        depth = -d[2]  # along z_c = (0, 0, -1)
        if depth <= 1e-6:
            return None
        x_c, y_c = camera_axes(self.yaw)
        u, v = CX + F * float(d @ x_c) / depth, CY + F * float(d @ y_c) / depth
        if not (0.0 <= u < 640.0 and 0.0 <= v < 480.0):
            return None
        return np.array([u, v])

    def image_angle(self) -> float | None:
        """A square's orientation in the image relative to the tool, in the sense of the tool yaw."""
        if self.kind != "cube" or not self.angle_visible:
            return None
        edge = np.array([math.cos(self.object_yaw), math.sin(self.object_yaw), 0.0])
        x_c, y_c = camera_axes(self.yaw)
        return wrap(math.atan2(-float(edge @ y_c), float(edge @ x_c)), math.pi / 2)

    def observe(self) -> TaskObservation:
        pixel = self.pixel()
        return TaskObservation(x_e=self.x.copy(), theta_e=self.yaw, stationary=not self.moved, object_pixel=pixel,
                               object_angle=self.image_angle() if pixel is not None else None,
                               gripper_closed=self.gripper == 2, gripper_open=self.gripper == 0)

    def apply(self, cmd: TaskCommand) -> None:
        if self.lag:
            cmd, self.pending = self.pending, cmd
        old_x, old_yaw = self.x.copy(), self.yaw
        if cmd is not None:
            target = np.array([cmd.pose.x, cmd.pose.y, cmd.pose.z])
            dx = target - self.x
            if np.linalg.norm(dx) / TS >= self.v_truncate:
                self.x = target
            dyaw = cmd.pose.yaw - self.yaw
            if abs(dyaw) / TS >= self.w_truncate:
                self.yaw = cmd.pose.yaw
        self.moved = bool(np.linalg.norm(self.x - old_x) > 1e-12 or abs(self.yaw - old_yaw) > 1e-12)
        if self.attached:
            self.object_position = self.x + self.grip_offset
            self.object_yaw += self.yaw - old_yaw

    def apply_gripper(self, command: str) -> None:
        was_closed = self.gripper == 2
        if command == "close" and not self.gripper_stuck:
            self.gripper = min(2, self.gripper + 1)
        elif command == "open":
            self.gripper = max(0, self.gripper - 1)
        if self.gripper == 2 and not was_closed and np.linalg.norm(self.object_position - self.x) < 0.01:
            self.attached = True
            self.grip_offset = self.object_position - self.x
            # Parallel jaws square a cube to the jaws (modulo its 90 deg symmetry) as they close.
            if self.kind == "cube":
                self.object_yaw -= wrap(self.object_yaw - self.yaw, math.pi / 2)
        if self.attached and self.gripper < 2:
            self.attached = False
            self.released_at = self.object_position.copy()
            self.released_yaw = self.object_yaw


@dataclass
class Run:
    machine: PickPlaceStateMachine
    plant: Plant
    observations: list[TaskObservation]
    commands: list[TaskCommand]


def make_task(kind: str) -> PickPlaceTask:
    return PickPlaceTask(kind=kind, object_xy=OBJECT_ESTIMATE, hole_xy=HOLE_XY,
                         hole_theta=HOLE_THETA if kind == "cube" else None)


def run(plant: Plant, config: PickPlaceConfig | None = None, max_periods: int = 3000, hook=None) -> Run:
    machine = PickPlaceStateMachine(make_task(plant.kind), config)
    observations, commands = [], []
    for k in range(max_periods):
        if hook is not None:
            hook(k, machine, plant)
        obs = plant.observe()
        cmd = machine.step(obs, TS)
        observations.append(obs)
        commands.append(cmd)
        assert np.all(np.isfinite(cmd.pose.as_vector())), f"non-finite command in period {k}"
        assert cmd.state is machine.state
        if machine.finished:
            break
        plant.apply(cmd)
        plant.apply_gripper(cmd.gripper)
    return Run(machine, plant, observations, commands)


def visited(machine: PickPlaceStateMachine) -> list[TaskState]:
    return [S.MOVE_ABOVE_OBJECT] + [t.to_state for t in machine.history]


def check_reasons(r: Run, kind: str) -> None:
    for t in r.machine.history:
        key = (t.from_state, t.to_state, kind)
        pattern = REASONS.get(key, REASONS.get(key[:2]))
        assert pattern is not None, t
        m = re.fullmatch(pattern, t.reason)
        assert m, f"unexpected reason for {t.from_state.name} -> {t.to_state.name}: {t.reason!r}"
        assert int(re.search(r"stationary for (\d+) periods", t.reason).group(1)) >= NEED


def check_switches_only_when_stationary(r: Run) -> None:
    for t in r.machine.history:
        window = r.observations[t.period - NEED + 1: t.period + 1]
        assert len(window) == NEED and all(o.stationary for o in window), t


def check_bounded(r: Run) -> None:
    """Every command is one reactive step: |X_d - X_e| <= s_max(f2) Ts (+ the IBVS snap to Z_move) and
    |yaw_d - yaw_e| <= s_max(f3) Ts."""
    for obs, cmd in zip(r.observations, r.commands, strict=True):
        step = np.linalg.norm(np.array([cmd.pose.x, cmd.pose.y, cmd.pose.z]) - obs.x_e)
        assert step <= 0.25 * TS + 0.005 + 1e-12
        assert abs(cmd.pose.yaw - obs.theta_e) <= 0.15 * TS + 1e-12
        assert cmd.pose.pitch == pytest.approx(-math.pi / 2)


@pytest.mark.parametrize("lag", [0, 1])
def test_sphere_completes_the_whole_sequence(lag: int) -> None:
    r = run(Plant("sphere", lag=lag))
    assert r.machine.state is S.DONE, r.machine.history
    assert visited(r.machine) == SPHERE_SEQUENCE
    check_reasons(r, "sphere")
    check_switches_only_when_stationary(r)
    check_bounded(r)
    # Released into the round hole at Z_place_ball, then retreated to Z_move.
    assert r.plant.released_at is not None
    assert np.linalg.norm(r.plant.released_at[:2] - np.array(HOLE_XY)) <= 0.005 + 0.002
    release = next(t for t in r.machine.history if t.to_state is S.RETREAT)
    assert abs(r.observations[release.period].x_e[2] - 0.27) <= 0.005  # the tool, within depth_tolerance
    assert abs(r.plant.released_at[2] - 0.27) <= 0.010  # the object: plus the grasp height error
    assert abs(r.plant.x[2] - Z_MOVE) <= 0.005
    # The gripper command follows the stages.
    grippers = {c.state: c.gripper for c in r.commands}
    assert grippers[S.DESCEND_TO_PICK] == "open" and grippers[S.GRIP] == "close" and grippers[S.RELEASE] == "open"
    assert grippers[S.MOVE_TO_HOLE] == "hold"


@pytest.mark.parametrize("lag", [0, 1])
@pytest.mark.parametrize("object_deg", [20.0, 70.0, -44.0])
def test_cube_completes_and_matches_the_hole_orientation(lag: int, object_deg: float) -> None:
    r = run(Plant("cube", object_yaw=math.radians(object_deg), lag=lag))
    assert r.machine.state is S.DONE, r.machine.history
    assert visited(r.machine) == CUBE_SEQUENCE
    check_reasons(r, "cube")
    check_switches_only_when_stationary(r)
    check_bounded(r)
    assert r.plant.released_yaw is not None
    assert abs(wrap(r.plant.released_yaw - HOLE_THETA, math.pi / 2)) <= EPS3
    # The wrist at release, too.
    release = next(t for t in r.machine.history if t.to_state is S.RETREAT)
    assert abs(wrap(r.observations[release.period].theta_e - HOLE_THETA, math.pi / 2)) <= EPS3
    assert abs(r.observations[release.period].x_e[2] - 0.35) <= 0.005
    assert abs(r.plant.released_at[2] - 0.35) <= 0.010
    # IBVS kept Z at Z_move and turned the wrist by the image angle (shortest way, modulo 90 deg).
    ibvs = [c for c in r.commands if c.internals.law == "ibvs"]
    assert ibvs and all(c.pose.z == pytest.approx(Z_MOVE) for c in ibvs)
    align_end = next(t for t in r.machine.history if t.from_state is S.ALIGN_OBJECT)
    yaw_at_grasp = r.observations[align_end.period].theta_e
    assert abs(wrap(yaw_at_grasp - math.radians(object_deg), math.pi / 2)) <= EPS3
    assert abs(yaw_at_grasp) <= math.radians(45.0) + EPS3


def test_runs_are_deterministic() -> None:
    a, b = run(Plant("cube", object_yaw=0.3)), run(Plant("cube", object_yaw=0.3))
    assert a.machine.history == b.machine.history
    assert [c.pose for c in a.commands] == [c.pose for c in b.commands]


def at_target_observation(stationary: bool, stationary_periods: int | None = None) -> TaskObservation:
    return TaskObservation(x_e=np.array([*OBJECT_ESTIMATE, Z_MOVE]), theta_e=0.0, stationary=stationary,
                           object_pixel=None, object_angle=None, gripper_closed=False, gripper_open=True,
                           stationary_periods=stationary_periods)


def test_finished_subtask_waits_until_the_arm_is_stationary() -> None:
    machine = PickPlaceStateMachine(make_task("sphere"))
    for _ in range(50):
        cmd = machine.step(at_target_observation(stationary=False), TS)
        assert cmd.state is S.MOVE_ABOVE_OBJECT
    assert machine.history == []
    assert machine.period == 50 and machine.periods_in_state == 50
    for _ in range(NEED - 1):
        assert machine.step(at_target_observation(stationary=True), TS).state is S.MOVE_ABOVE_OBJECT
    # One moving period resets the count.
    machine.step(at_target_observation(stationary=False), TS)
    for _ in range(NEED - 1):
        assert machine.step(at_target_observation(stationary=True), TS).state is S.MOVE_ABOVE_OBJECT
    cmd = machine.step(at_target_observation(stationary=True), TS)
    assert cmd.state is S.ALIGN_OBJECT and cmd.transition is machine.history[-1]
    assert machine.history[-1].period == 50 + (NEED - 1) + 1 + NEED - 1
    assert machine.history[-1].reason.endswith("stationary for 3 periods")


def test_bench_supplied_stationary_count_is_honoured() -> None:
    machine = PickPlaceStateMachine(make_task("sphere"), PickPlaceConfig(stationary_periods_required=5))
    assert machine.step(at_target_observation(True, stationary_periods=4), TS).state is S.MOVE_ABOVE_OBJECT
    # stationary=False wins over any count.
    assert machine.step(at_target_observation(False, stationary_periods=9), TS).state is S.MOVE_ABOVE_OBJECT
    cmd = machine.step(at_target_observation(True, stationary_periods=5), TS)
    assert cmd.state is S.ALIGN_OBJECT
    assert machine.history[0].reason.endswith("stationary for 5 periods")


def test_object_lost_for_too_long_fails_with_a_reason() -> None:
    hidden_at: list[int] = []

    def hide(k: int, machine: PickPlaceStateMachine, plant: Plant) -> None:
        if machine.state is S.ALIGN_OBJECT and not hidden_at:
            hidden_at.append(k)
            plant.visible = False

    r = run(Plant("sphere"), PickPlaceConfig(lost_object_tolerance_periods=10), hook=hide)
    assert r.machine.state is S.FAILED
    last = r.machine.history[-1]
    assert (last.from_state, last.to_state) == (S.ALIGN_OBJECT, S.FAILED)
    assert last.reason == ("object lost: object not seen by the gripper camera for 11 consecutive periods "
                           "(tolerance 10) in ALIGN_OBJECT")
    assert r.machine.failure_reason == last.reason
    assert last.period == hidden_at[0] + 10
    # While the object was missing the machine held the tool still at Z_move.
    for obs, cmd in zip(r.observations[hidden_at[0]:], r.commands[hidden_at[0]:], strict=True):
        assert not cmd.internals.object_seen
        assert np.allclose([cmd.pose.x, cmd.pose.y], obs.x_e[:2]) and cmd.pose.z == pytest.approx(Z_MOVE)
    # The FAILED command holds the pose and leaves the gripper alone; further steps change nothing.
    assert r.commands[-1].gripper == "hold" and r.commands[-1].state is S.FAILED
    after = r.machine.step(r.plant.observe(), TS)
    assert after.state is S.FAILED and len(r.machine.history) == 2
    assert np.allclose([after.pose.x, after.pose.y, after.pose.z], r.plant.x)


def test_brief_occlusion_is_tolerated() -> None:
    def blink(k: int, machine: PickPlaceStateMachine, plant: Plant) -> None:
        if machine.state is S.ALIGN_OBJECT and machine.periods_in_state == 1:
            plant.visible = False
        if machine.state is S.ALIGN_OBJECT and machine.periods_in_state == 11:
            plant.visible = True

    r = run(Plant("sphere"), PickPlaceConfig(lost_object_tolerance_periods=10), hook=blink)
    assert r.machine.state is S.DONE, r.machine.history
    assert max(c.internals.lost_periods for c in r.commands) == 10


def test_cube_orientation_unknown_for_too_long_fails() -> None:
    def no_angle(k: int, machine: PickPlaceStateMachine, plant: Plant) -> None:
        plant.angle_visible = machine.state is not S.ALIGN_OBJECT

    r = run(Plant("cube", object_yaw=0.3), PickPlaceConfig(lost_object_tolerance_periods=5), hook=no_angle)
    assert r.machine.state is S.FAILED
    assert r.machine.failure_reason == ("object lost: cube orientation unknown for 6 consecutive periods "
                                        "(tolerance 5) in ALIGN_OBJECT")


def test_gripper_that_never_closes_times_out() -> None:
    config = PickPlaceConfig(state_timeouts={S.GRIP: 40})
    r = run(Plant("sphere", gripper_stuck=True), config)
    assert r.machine.state is S.FAILED
    last = r.machine.history[-1]
    assert last.from_state is S.GRIP
    assert last.reason == "timeout: GRIP not finished after 40 periods (gripper not closed)"
    grip_start = next(t.period for t in r.machine.history if t.to_state is S.GRIP)
    assert last.period == grip_start + 40


def test_timeout_names_a_missing_stationarity() -> None:
    machine = PickPlaceStateMachine(make_task("sphere"), PickPlaceConfig(state_timeout_periods=5))
    for _ in range(5):
        machine.step(at_target_observation(stationary=False), TS)
    assert machine.state is S.FAILED
    assert re.fullmatch(r"timeout: MOVE_ABOVE_OBJECT not finished after 5 periods \(position error 0\.0 mm <= "
                        r"5\.0 mm above the object's overhead estimate \(0\.220, 0\.090\) m, but stationary for "
                        r"only 0 of 3 periods\)", machine.failure_reason)


def test_ideal_reactive_functions_stall_on_a_quantising_drive_fig12() -> None:
    """Fig. 12 vs Fig. 13: with speeds below 1 cm/s (0.02 rad/s) truncated to zero, the ideal f1/f3
    leave a steady-state error above epsilon and ALIGN_OBJECT times out; hardware-aware ones finish."""
    quantised = {"v_truncate": 0.01, "w_truncate": 0.02}
    f1_ideal = ReactiveFunction("ideal", TABLE_V_F1_IDEAL)
    f3_ideal = ReactiveFunction("ideal", ReactiveParams(e_max=TABLE_V_F3.e_max, s_max=TABLE_V_F3.s_max,
                                                        epsilon=TABLE_V_F3.epsilon))
    ideal = PickPlaceConfig(f1=f1_ideal, f3=f3_ideal, state_timeouts={S.ALIGN_OBJECT: 200})
    r = run(Plant("cube", object_yaw=math.radians(20.0), **quantised), ideal)
    assert r.machine.state is S.FAILED
    assert r.machine.history[-1].from_state is S.ALIGN_OBJECT
    assert r.machine.failure_reason.startswith("timeout: ALIGN_OBJECT not finished after 200 periods (image error ")
    final = r.commands[-2].internals.reactive
    assert final.position_error_norm > EPS1 or abs(final.orientation_error) > EPS3
    assert final.velocity.tolist() != [0.0, 0.0, 0.0]  # commanded, but too slow for the drive

    hardware_aware = run(Plant("cube", object_yaw=math.radians(20.0), **quantised), PickPlaceConfig())
    assert hardware_aware.machine.state is S.DONE, hardware_aware.machine.history
    assert visited(hardware_aware.machine) == CUBE_SEQUENCE


def test_table_v_constructor() -> None:
    hw = PickPlaceConfig.table_v()
    assert (hw.f1.kind, hw.f2.kind, hw.f3.kind) == ("hardware_aware",) * 3
    ideal = PickPlaceConfig.table_v("ideal", stationary_periods_required=4)
    assert (ideal.f1.kind, ideal.f2.kind, ideal.f3.kind) == ("ideal",) * 3
    assert ideal.f1.params.epsilon == 3.0 and ideal.stationary_periods_required == 4
    assert [f.kind for f in table_v_functions("hardware_aware")] == ["hardware_aware"] * 3
    with pytest.raises(ValueError, match="reactive kind"):
        table_v_functions("fuzzy")  # type: ignore[arg-type]
    cfg = PickPlaceConfig()
    assert (cfg.z_move, cfg.z_pick, cfg.z_place_ball, cfg.z_place_cube) == (0.30, 0.0, 0.27, 0.35)
    assert cfg.x_ref == (320.0, 320.0) and cfg.theta_ref == 0.0
    assert cfg.timeout_for(S.GRIP) == 1500
    assert PickPlaceConfig(state_timeouts={"GRIP": 7}).timeout_for(S.GRIP) == 7


def test_terminal_state_holds() -> None:
    r = run(Plant("sphere"))
    n = len(r.machine.history)
    for _ in range(3):
        cmd = r.machine.step(r.plant.observe(), TS)
        assert cmd.state is S.DONE and cmd.gripper == "hold" and cmd.transition is None
        assert cmd.internals.law == "none" and cmd.internals.reactive is None
    assert len(r.machine.history) == n


@pytest.mark.parametrize(
    ("kwargs", "field_name"),
    [
        ({"z_move": float("nan")}, "z_move"),
        ({"z_place_cube": "high"}, "z_place_cube"),
        ({"x_ref": (320.0,)}, "x_ref"),
        ({"theta_ref": float("inf")}, "theta_ref"),
        ({"depth_tolerance": 0.0}, "depth_tolerance"),
        ({"depth_tolerance": 0.001}, "depth_tolerance"),
        ({"position_tolerance": 0.004}, "position_tolerance"),
        ({"stationary_periods_required": 0}, "stationary_periods_required"),
        ({"stationary_periods_required": 2.5}, "stationary_periods_required"),
        ({"state_timeout_periods": 0}, "state_timeout_periods"),
        ({"state_timeouts": {S.DONE: 3}}, "state_timeouts"),
        ({"state_timeouts": {"NOPE": 3}}, "state_timeouts"),
        ({"state_timeouts": {S.GRIP: -1}}, "state_timeouts"),
        ({"lost_object_tolerance_periods": -1}, "lost_object_tolerance_periods"),
        ({"f1": lambda e: e}, "f1"),
    ],
)
def test_bad_config_names_the_field(kwargs: dict, field_name: str) -> None:
    with pytest.raises(ValueError, match=re.escape(f"PickPlaceConfig.{field_name}")):
        PickPlaceConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "field_name"),
    [
        ({"kind": "pyramid"}, "kind"),
        ({"kind": "cube", "hole_theta": None}, "hole_theta"),
        ({"object_xy": (0.1, float("nan"))}, "object_xy"),
        ({"hole_xy": (0.1, 0.2, 0.3)}, "hole_xy"),
    ],
)
def test_bad_task_names_the_field(kwargs: dict, field_name: str) -> None:
    base = {"kind": "sphere", "object_xy": OBJECT_ESTIMATE, "hole_xy": HOLE_XY}
    with pytest.raises(ValueError, match=re.escape(f"PickPlaceTask.{field_name}")):
        PickPlaceTask(**{**base, **kwargs})


def test_observation_checks_and_tolerates_a_non_finite_detection() -> None:
    with pytest.raises(ValueError, match=r"TaskObservation\.x_e"):
        TaskObservation(x_e=np.array([0.0, np.nan, 0.3]), theta_e=0.0, stationary=True, object_pixel=None,
                        object_angle=None, gripper_closed=False, gripper_open=True)
    with pytest.raises(ValueError, match="both"):
        TaskObservation(x_e=np.zeros(3), theta_e=0.0, stationary=True, object_pixel=None, object_angle=None,
                        gripper_closed=True, gripper_open=True)
    obs = TaskObservation(x_e=np.zeros(3), theta_e=0.0, stationary=True, object_pixel=np.array([np.nan, 1.0]),
                          object_angle=float("nan"), gripper_closed=False, gripper_open=True)
    assert obs.object_pixel is None and obs.object_angle is None
    machine = PickPlaceStateMachine(make_task("sphere"))
    with pytest.raises(ValueError, match=r"step\.ts"):
        machine.step(obs, 0.0)


def test_gripper_commands_map_to_closure_targets() -> None:
    assert (gripper_closure("open"), gripper_closure("close"), gripper_closure("hold")) == (0.0, 1.0, None)
    with pytest.raises(ValueError, match="got 'grab'"):
        gripper_closure("grab")  # type: ignore[arg-type]
    assert jaw_reports(1.0) == (True, False) and jaw_reports(0.0) == (False, True)
    assert jaw_reports(0.5) == (False, False) and jaw_reports(None) == (False, False)


# -- the state table ---------------------------------------------------------------------------------


def test_state_table_has_one_row_per_state() -> None:
    assert [row.state for row in PICK_PLACE_STATES] == list(TaskState)
    assert all(state_row(row.state) is row for row in PICK_PLACE_STATES)
    assert all((row.next is None) == row.state.terminal for row in PICK_PLACE_STATES)
    assert all(row.applies_to for row in PICK_PLACE_STATES)
    assert all(row.skip_reason for row in PICK_PLACE_STATES if set(row.applies_to) != {"sphere", "cube"})


def test_every_next_chain_reaches_done() -> None:
    for row in PICK_PLACE_STATES:
        if row.state.terminal:
            continue
        seen, state = [row.state], row.next
        while state is not None and state not in seen:
            seen.append(state)
            state = state_row(state).next
        assert seen[-1] is S.DONE, (row.state, seen)


@pytest.mark.parametrize(("kind", "sequence"), [("sphere", SPHERE_SEQUENCE), ("cube", CUBE_SEQUENCE)])
def test_next_state_skips_the_rows_not_for_the_kind(kind: str, sequence: list[TaskState]) -> None:
    chain, skipped = [PICK_PLACE_STATES[0].state], []
    while not chain[-1].terminal:
        nxt, passed = next_state(chain[-1], kind)  # type: ignore[arg-type]
        chain.append(nxt)
        skipped += [(chain[-2], row.state) for row in passed]
    assert chain == sequence
    assert skipped == ([(S.MOVE_TO_HOLE, S.ALIGN_WITH_HOLE)] if kind == "sphere" else [])
    assert state_row(S.ALIGN_WITH_HOLE).applies_to == ("cube",)
    assert state_row(S.ALIGN_WITH_HOLE).skip_reason == "a sphere needs no wrist alignment for its round hole"
    with pytest.raises(ValueError, match="DONE"):
        next_state(S.DONE, kind)  # type: ignore[arg-type]


def test_gripper_column_is_what_each_state_commands() -> None:
    runs = [run(Plant("sphere")), run(Plant("cube", object_yaw=0.3)),
            run(Plant("sphere", gripper_stuck=True), PickPlaceConfig(state_timeouts={S.GRIP: 40}))]
    commanded: dict[TaskState, set[str]] = {}
    for r in runs:
        for cmd in r.commands:
            commanded.setdefault(cmd.state, set()).add(cmd.gripper)
    assert set(commanded) == set(TaskState)
    assert commanded == {row.state: {row.gripper} for row in PICK_PLACE_STATES}
    # Open until the grasp, close to grip, open to release, otherwise leave the jaws alone.
    assert {s for s, g in commanded.items() if g == {"open"}} == {S.MOVE_ABOVE_OBJECT, S.ALIGN_OBJECT,
                                                                   S.DESCEND_TO_PICK, S.RELEASE}
    assert {s for s, g in commanded.items() if g == {"close"}} == {S.GRIP}
