"""`hil calibrate hand-eye` on the emulated twin against known truth, on every arm kind; the pose checks; the
refusals; the bench file written with its comments and keys.

The twin (`--twin TRUTH.toml`) renders the board through the truth's intrinsics, distortion and mount
(55 mm above, 30 mm behind the tool point), which differ from the bench file under calibration
(50 mm above, no mount_behind); the procedure only knows the bench file.
"""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from control.kinematics import forward
from hil.calibration.hand_eye import (
    HandEyeError,
    View,
    check_mount,
    check_solution,
    mount_of,
    solve,
)
from hil.calibration.hand_eye_poses import SafetyChecks, candidates, plan_views
from hil.calibration.hand_eye_run import BOARD_CENTRE, calibration_cell, default_board_centre, run_hand_eye
from hil.calibration.session import PoseRefused, open_calibration_bench
from hil.calibration.table_board import TableBoard
from hil.cli import main
from hil.run.cameras import DEFAULT_OBJECT_TOP, gripper_mount, pinhole_model
from hil.run.config import load_bench, load_scenario
from hil.run.config_files import builtin_config, set_toml_values
from recordings import read_recording
from sim_backends.workcell import dump_workcell
from sim_backends.workcell.render import render
from tests.calibration_benches import DISTORTION, TRUE_ABOVE, TRUE_BEHIND, bench_pair


def _hand_eye(bench: Path, twin: Path, out: Path, *extra: str) -> int:
    return main(["calibrate", "hand-eye", "--bench", str(bench), "--twin", str(twin), "--out", str(out),
                 "--recording", str(out.with_suffix(".mcap")), *extra])


def _rotation_line(text: str) -> tuple[float, float]:
    found = re.search(r"tilt ([\d.]+) deg, twist ([-+\d.]+) deg", text)
    assert found, text
    return float(found.group(1)), float(found.group(2))


@pytest.mark.parametrize("name", ["pulse_card_5dof.toml", "dynamixel_5dof.toml"])
def test_hand_eye_on_the_twin_recovers_the_mount_within_1_mm_and_0_2_deg(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> None:
    bench, twin = bench_pair(tmp_path, name)
    out = tmp_path / "calibrated.toml"
    assert _hand_eye(bench, twin, out) == 0
    printed = capsys.readouterr().out
    calibrated = load_bench(out)
    assert calibrated.gripper_behind is not None
    assert abs(calibrated.gripper_above - TRUE_ABOVE) < 0.001
    assert abs(calibrated.gripper_behind - TRUE_BEHIND) < 0.001
    tilt, twist = _rotation_line(printed)  # the twin's camera looks straight down the tool axis
    assert tilt < 0.2 and abs(twist) < 0.2
    for method in ("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS"):
        assert f"method {method}: board scatter" in printed
    assert "<- chosen" in printed
    errors = re.search(r"twin truth: .* error ([\d.]+) mm above, ([\d.]+) mm behind", printed)
    assert errors and float(errors.group(1)) < 1.0 and float(errors.group(2)) < 1.0, printed
    values = tomllib.loads(out.read_text())["bench"]["cameras"]["gripper"]
    assert 0 <= values["mount_residual_mm"] < 1.0 and 0 <= values["mount_residual_deg"] < 0.5


@pytest.mark.parametrize("name", ["can_5dof.toml", "can_ra605.toml"])
def test_hand_eye_on_the_can_arms(tmp_path: Path, name: str) -> None:
    """The CAN arms (CiA 402 drives over the emulated bus: the 5-DOF arm and the 6-DOF RA605, whose board lies
    farther out with its ready pose), a short run of 8 views."""
    bench, twin = bench_pair(tmp_path, name)
    assert DISTORTION.split("\n")[0] in bench.read_text()
    out = tmp_path / "calibrated.toml"
    assert _hand_eye(bench, twin, out, "--views", "8") == 0
    calibrated = load_bench(out)
    assert calibrated.gripper_behind is not None
    assert abs(calibrated.gripper_above - TRUE_ABOVE) < 0.001
    assert abs(calibrated.gripper_behind - TRUE_BEHIND) < 0.001


def test_the_written_bench_file_keeps_its_comments_and_keys(tmp_path: Path) -> None:
    bench, twin = bench_pair(tmp_path, "pulse_card_5dof.toml")
    original = bench.read_text()
    out = tmp_path / "calibrated.toml"
    assert _hand_eye(bench, twin, out, "--views", "8") == 0
    written = out.read_text()
    assert bench.read_text() == original  # --out leaves the bench file alone
    comments = [line.strip() for line in original.splitlines() if line.strip().startswith("#")]
    assert comments and all(c in written for c in comments)
    before, after = tomllib.loads(original), tomllib.loads(written)
    changed = {"mount_above", "mount_behind", "mount_residual_mm", "mount_residual_deg"}
    assert {k: v for k, v in before["bench"]["cameras"]["gripper"].items() if k not in changed} == \
        {k: v for k, v in after["bench"]["cameras"]["gripper"].items() if k not in changed}
    assert {k: v for k, v in before.items() if k != "bench"} == {k: v for k, v in after.items() if k != "bench"}
    for key in ("mount_above =", "reference_pixel =", "# its offset behind the tool axis"):
        assert written.count(key) == original.count(key)
    # in place: the same result in the bench file itself, which `hil run` still takes
    code = main(["calibrate", "hand-eye", "--bench", str(bench), "--twin", str(twin), "--write", "--views", "6",
                 "--recording", str(tmp_path / "inplace.mcap")])
    assert code == 0
    assert abs(load_bench(bench).gripper_above - TRUE_ABOVE) < 0.001


def test_a_board_never_seen_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The twin's camera sits 30 cm ahead of the tool, looking at the table far from the board."""
    bench, twin = bench_pair(tmp_path, "pulse_card_5dof.toml")
    twin.write_text(twin.read_text().replace(f"mount_behind = {TRUE_BEHIND}", "mount_behind = -0.3"))
    assert _hand_eye(bench, twin, tmp_path / "out.toml", "--views", "6") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("hil calibrate: the gripper camera never saw the board in 6 views")
    assert "Traceback" not in "\n".join(err)
    assert not (tmp_path / "out.toml").exists()


def test_a_camera_that_cannot_be_opened_is_one_line_and_exit_2(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    text = builtin_config("pulse_card_5dof.toml").read_text()
    text = text.replace('kind = "emulated" ', 'kind = "physical" ').replace('device = "" ', 'device = "/dev/null-arm" ')
    text = text.replace('clock = "lockstep"', 'clock = "realtime"')
    text = text.replace('source = ""', 'source = "/nonexistent/video9"')
    bench = tmp_path / "physical.toml"
    bench.write_text(text)
    code = main(["calibrate", "hand-eye", "--bench", str(bench), "--yes", "--out", str(tmp_path / "out.toml")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len([line for line in err if line.startswith("hil calibrate")]) == 1
    assert re.match(r"hil calibrate: .*physical\.toml: bench\.cameras\.overhead\.source: .*/nonexistent/video9",
                    err[-1]), err


def test_a_twin_on_a_physical_bench_and_bad_options_are_refused_with_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bench, twin = bench_pair(tmp_path, "pulse_card_5dof.toml")
    assert _hand_eye(bench, twin, tmp_path / "o.toml", "--views", "2") == 2
    assert "--views must be at least 6" in capsys.readouterr().err
    assert _hand_eye(bench, twin, tmp_path / "nowhere" / "o.toml") == 2
    assert "no such directory" in capsys.readouterr().err
    other, _ = bench_pair(tmp_path, "dynamixel_5dof.toml")  # another driver: not this bench's twin
    assert _hand_eye(bench, other, tmp_path / "o.toml") == 2
    assert re.search(r"the twin's driver 'dynamixel' .* not the bench's \('pulse_card'", capsys.readouterr().err)
    physical = tmp_path / "physical.toml"
    physical.write_text(bench.read_text().replace('kind = "emulated" ', 'kind = "physical" ')
                        .replace('device = "" ', 'device = "/dev/null-arm" ')
                        .replace('clock = "lockstep"', 'clock = "realtime"').replace('source = ""', 'source = 0'))
    assert _hand_eye(physical, twin, tmp_path / "o.toml") == 2
    assert "only an emulated bench has a twin" in capsys.readouterr().err
    assert not (tmp_path / "o.toml").exists()


def test_an_interrupted_calibration_stops_the_arm_and_says_so(tmp_path: Path) -> None:
    """Ctrl-C in the middle of the views: the arm is stopped (a controlled stop), the recording closed and
    saying so, nothing written; the CLI turns the KeyboardInterrupt into exit code 130."""
    bench, twin = bench_pair(tmp_path, "pulse_card_5dof.toml")

    def operator(line: str) -> None:
        if "view 2/" in line:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_hand_eye(load_bench(bench), tmp_path / "cut.mcap", travel_height=0.30, twin=load_bench(twin),
                     say=operator)
    events = [m.message.message for m in read_recording(tmp_path / "cut.mcap").messages["/events"]]
    assert any(e == "interrupted (Ctrl-C); controlled stop" for e in events), events


def test_a_camera_tilted_on_the_tool_is_found_and_refused_with_exit_1(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The twin's camera turned 4 deg about its x axis: hand-eye measures the tilt and refuses the mount (the
    bench's model looks straight down the tool axis); nothing is written."""
    bench, twin = bench_pair(tmp_path, "pulse_card_5dof.toml")
    twin.write_text(twin.read_text().replace(f"mount_behind = {TRUE_BEHIND}",
                                             f"mount_behind = {TRUE_BEHIND}\nemulated_tilt_deg = [4.0, 0.0, 0.0]"))
    out = tmp_path / "out.toml"
    assert _hand_eye(bench, twin, out, "--views", "8") == 1
    captured = capsys.readouterr()
    tilt, _twist = _rotation_line(captured.out)
    assert abs(tilt - 4.0) < 0.2
    assert re.search(r"hil calibrate hand-eye: refused: the camera is tilted 4\.\d deg .*(at most 3 deg each).*"
                     r"looks straight along the tool axis", captured.err.strip().splitlines()[-1])
    assert not out.exists()


def test_hand_eye_through_the_twins_real_transports(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`hil emulate bench`'s twin built from the truth (the card on a pty, MJPEG cameras, the world on the wall
    clock) with the board on its table (a work-cell file's [[markers]]); the uncalibrated bench file made
    physical points at it. A short run: 8 views at full speed."""
    from hil.emulated.twin import BenchTwin

    bench, twin_file = bench_pair(tmp_path, "pulse_card_5dof.toml")
    cell, scenario = tmp_path / "cell.toml", tmp_path / "scenario.toml"
    cell.write_text(dump_workcell(calibration_cell(TableBoard(centre=BOARD_CENTRE))))
    scenario.write_text(f'[scenario]\nworkcell = "{cell}"\n')
    out = tmp_path / "calibrated.toml"
    with BenchTwin(load_bench(twin_file), load_scenario(scenario)) as twin:
        physical = tmp_path / "physical.toml"
        physical.write_text(set_toml_values(bench.read_text(), {
            "bench": {"kind": "physical", "device": twin.device_path, "clock": "realtime"},
            **{f"bench.cameras.{name}": {"source": twin.camera_url(name)} for name in ("overhead", "gripper")}}))
        code = main(["calibrate", "hand-eye", "--bench", str(physical), "--yes", "--out", str(out), "--views", "8",
                     "--speed", "1.0", "--recording", str(tmp_path / "eye.mcap")])
    assert code == 0, capsys.readouterr().err
    calibrated = load_bench(out)
    assert calibrated.gripper_behind is not None
    assert abs(calibrated.gripper_above - TRUE_ABOVE) < 0.001
    assert abs(calibrated.gripper_behind - TRUE_BEHIND) < 0.001
    assert calibrated.kind == "physical"  # the file calibrated is the physical one, its other keys kept


def test_ctrl_c_stops_the_arm_and_exits_130(tmp_path: Path) -> None:
    """SIGINT to `hil calibrate hand-eye` in the middle of its views: exit code 130, one line, nothing written."""
    bench, twin = bench_pair(tmp_path, "pulse_card_5dof.toml")
    out = tmp_path / "out.toml"
    proc = subprocess.Popen([sys.executable, "-m", "hil", "calibrate", "hand-eye", "--bench", str(bench), "--twin",
                             str(twin), "--out", str(out), "--recording", str(tmp_path / "cut.mcap"),
                             "--speed", "0.05"],  # slow moves: the signal lands mid-procedure, not after it
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # a terminal's Ctrl-C: SIGINT as a shell leaves it, whatever this process inherited
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert proc.stderr is not None
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if "view 2/" in line:
            proc.send_signal(signal.SIGINT)
            break
    rest = proc.communicate(timeout=60)[1]
    assert proc.returncode == 130, "".join(lines) + rest
    assert rest.strip().splitlines()[-1] == "hil calibrate: interrupted"
    assert not out.exists()
    events = [m.message.message for m in read_recording(tmp_path / "cut.mcap").messages["/events"]]
    assert any(e.startswith("interrupted (Ctrl-C); ") for e in events), events


# --- the poses: never an unreachable or table-colliding one -----------------------------------------------------

def test_the_plan_refuses_unreachable_and_low_views_and_keeps_only_checked_ones() -> None:
    bench = load_bench()
    arm = bench.arm
    links = arm.dh.links  # a clearance of 210 mm: the 180 mm views would bring the tool too near the table
    checks = SafetyChecks(np.array([k.lower for k in links]), np.array([k.upper for k in links]), 0.21)
    mount = gripper_mount(bench, 0.30, DEFAULT_OBJECT_TOP)
    camera = pinhole_model(bench.gripper)
    assert default_board_centre(bench) == BOARD_CENTRE  # 10 cm nearer the base than the ready pose
    assert default_board_centre(load_bench(builtin_config("can_ra605.toml"))) == (0.30, 0.0)
    board = TableBoard(centre=BOARD_CENTRE)
    ready = arm.solve(arm.ready, np.zeros(5)).q
    plan = plan_views(arm, mount, camera, board, checks, ready, candidates(arm, mount, camera, board, ready), 99)
    reasons = dict(plan.refused)
    assert any("above the table (at least 210 mm)" in r for r in reasons.values()), reasons
    assert any("unreachable" in r or "outside its limits" in r or "out of joint limits" in r
               for r in reasons.values()), reasons
    assert len(plan.views) >= 6
    here = ready
    for name, q in plan.views:
        assert name not in reasons
        assert checks.problem(arm, mount, q) == "" and checks.path_problem(arm, mount, here, q) == ""
        assert forward(arm.dh, q)[2, 3] >= 0.21
        here = q
    short = plan_views(arm, mount, camera, board, checks, ready, candidates(arm, mount, camera, board, ready), 6)
    assert len(short.views) == 6 and sum("not needed" in r for _n, r in short.refused) == len(plan.views) - 6
    for (_a, qa), (_b, qb) in zip([("ready", ready), *short.views], short.views, strict=False):
        assert checks.path_problem(arm, mount, qa, qb) == ""  # the paths of the views kept, not of the full plan
    far = TableBoard(centre=(0.9, 0.0))  # out of reach: every candidate refused, nothing to visit
    pool = candidates(arm, mount, camera, far, ready)
    assert plan_views(arm, mount, camera, far, checks, ready, pool, 99).views == []


def test_a_refused_pose_is_never_commanded(tmp_path: Path) -> None:
    """On the emulated bench: a goal under the table, one outside the joint limits and a path through the
    table are refused before a single command; the arm stays where it was."""
    bench = load_bench()
    cell = calibration_cell(TableBoard(centre=BOARD_CENTRE))
    with open_calibration_bench(bench, cell, tmp_path / "refused.mcap", "test", travel_height=0.30) as cal:
        cal.move_to(bench.arm.ready)
        start, periods = cal.joints, cal.loop.clock.periods
        low = start + np.array([0.0, -1.5, 0.0, 0.0, 0.0])  # the shoulder forward: the wrist down to the table
        assert forward(bench.arm.dh, low)[2, 3] < 0.01
        outside = start.copy()
        outside[3] = 2.2  # past wrist_pitch's 2.094 rad
        via_table = start + np.array([0.0, -1.46, -0.92, 1.43, 0.0])  # safe there, but the path dips to 46 mm
        assert cal.checks.problem(bench.arm, cal.nominal, via_table) == ""
        for goal, why in ((low, "mm above the table"), (outside, "outside its limits"),
                          (via_table, "on the way there the tool point would be 46 mm above the table")):
            with pytest.raises(PoseRefused, match=why):
                cal.move(goal)
            assert cal.loop.clock.periods == periods
            assert np.array_equal(cal.joints, start)
        assert cal.commanded_min_z >= 0.05


# --- the solver against exact synthetic views (real OpenCV, no rendering) -----------------------------------

def _synthetic_views(tool_from_camera: np.ndarray, only_yaw: bool = False) -> tuple[list[View], np.ndarray]:
    bench = load_bench()
    arm = bench.arm
    board = TableBoard(centre=BOARD_CENTRE)
    mount = gripper_mount(bench, 0.30, DEFAULT_OBJECT_TOP)
    camera = pinhole_model(bench.gripper)
    ready = arm.solve(arm.ready, np.zeros(5)).q
    tilts = (0.0,) if only_yaw else (-0.45, -0.25, 0.0, 0.25)
    pool = [c for c in candidates(arm, mount, camera, board, ready, tilts=tilts) if c.q is not None]
    views = []
    for c in pool:
        tool = forward(arm.dh, c.q)
        views.append(View(tool, np.linalg.inv(tool @ tool_from_camera) @ board.world_from_board))
    return views, board.object_points()


def _tilted(deg: float) -> np.ndarray:
    """The built-in bench's tool_from_camera, its camera turned `deg` about its x axis."""
    x = gripper_mount(load_bench(), 0.30).camera_pose(np.eye(4))
    x[:3, :3] = x[:3, :3] @ cv2.Rodrigues(np.array([math.radians(deg), 0.0, 0.0]))[0]
    return x


def test_the_solver_recovers_an_exact_mount_and_refuses_a_tilted_camera() -> None:
    straight = _tilted(0.0)
    views, points = _synthetic_views(straight)
    best = solve(views, points)[0]
    assert np.allclose(best.tool_from_camera, straight, atol=1e-6) and best.scatter_m < 1e-6
    check_solution(best, views)
    check_mount(mount_of(best.tool_from_camera))
    tilted = _tilted(5.0)
    views, points = _synthetic_views(tilted)
    best = solve(views, points)[0]
    mount = mount_of(best.tool_from_camera)
    assert abs(math.degrees(mount.tilt) - 5.0) < 1e-3
    with pytest.raises(HandEyeError, match=r"tilted 5\.0 deg .*looks straight along the tool axis"):
        check_mount(mount)


def test_too_few_views_or_a_residual_too_high_are_refused() -> None:
    views, points = _synthetic_views(_tilted(0.0))
    with pytest.raises(HandEyeError, match="5 usable views, at least 6 needed"):
        check_solution(solve(views[:5], points)[0], views[:5])
    bumped = list(views)
    moved = bumped[3].camera_from_board.copy()
    moved[:3, 3] += (0.01, 0.0, 0.0)  # one view's board 1 cm off (a bumped board, a bad detection)
    bumped[3] = View(bumped[3].base_from_tool, moved)
    best = solve(bumped, points)[0]
    with pytest.raises(HandEyeError, match=r"residual too high: the board scatters \d+\.\d+ mm"):
        check_solution(best, bumped)


def test_views_turning_about_one_axis_only_are_refused() -> None:
    views, points = _synthetic_views(_tilted(0.0), only_yaw=True)
    best = solve(views, points)[0]
    with pytest.raises(HandEyeError, match="about one axis only"):
        check_solution(best, views)


def test_the_board_rendered_on_the_twin_is_detected_where_it_lies() -> None:
    """The board's markers (work-cell `Marker`s) and OpenCV's GridBoard agree: its pose from a rendered view."""
    board = TableBoard(centre=BOARD_CENTRE, yaw=0.1)
    assert set(board.ids).isdisjoint({0, 1, 2, 3})
    corners = np.concatenate([m.corners() for m in board.markers()])
    assert np.allclose(corners, board.world_points()[:, :2], atol=1e-12)
    camera = pinhole_model(load_bench().gripper)
    pose = np.eye(4)
    pose[:3, :3] = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    pose[:3, 3] = (*BOARD_CENTRE, 0.25)
    found = board.detect_pose(render(calibration_cell(board), pose, camera), camera.matrix, camera.dist_coeffs)
    truth = np.linalg.inv(pose) @ board.world_from_board
    assert len(found.marker_ids) == 12 and found.rms_px < 0.5
    assert np.linalg.norm(found.camera_from_board[:3, 3] - truth[:3, 3]) < 0.5e-3
