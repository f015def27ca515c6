"""Fault plans as data: `hil run --faults PLAN.toml` and a scenario's [faults] table on the emulated bench.

Each run is one object on the default (pulse-card) bench in lockstep: the fewest periods that show a
fault injected at its period, named, stopped, recorded; a refused plan; a lossy link that costs
retries, not the run.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from drivers.cameras import CameraError, Frame
from hil.cli import main
from hil.emulated.camera_faults import FaultyCamera
from hil.run.config_files import BenchConfigError
from hil.run.fault_plan import load_fault_plan
from recordings.reader import read_recording

ONE = '[scenario]\ntasks = ["red_sphere"]\n[success]\nmin_placed = 1\n'


def _run(tmp_path: Path, plan: str, name: str, scenario: str = ONE) -> tuple[int, dict, Path]:
    (tmp_path / "one.toml").write_text(scenario)
    args = ["run", str(tmp_path / "one.toml"), "--out", str(tmp_path / f"{name}.mcap"),
            "--summary", str(tmp_path / f"{name}.json")]
    if plan:
        (tmp_path / f"{name}.plan.toml").write_text(plan)
        args += ["--faults", str(tmp_path / f"{name}.plan.toml")]
    code = main(args)
    summary = json.loads((tmp_path / f"{name}.json").read_text()) if (tmp_path / f"{name}.json").exists() else {}
    return code, summary, tmp_path / f"{name}.mcap"


def _events(path: Path) -> list[tuple[int, str, str]]:
    rec = read_recording(path)
    return [(e.message.level, e.message.name, e.message.message) for e in rec.messages["/events"]]


@pytest.mark.timeout(120)
def test_a_device_fault_at_a_period_is_injected_named_stopped_and_recorded(tmp_path: Path) -> None:
    code, summary, out = _run(tmp_path, '[faults]\n[[faults.at]]\nperiod = 150\nfault = "stall"\njoint = "elbow"\n',
                              "stall")
    assert code == 1 and not summary["success"]
    [fault] = summary["faults"]
    assert "stall (elbow)" in fault["cause"] and 150 <= fault["period"] <= 152, fault
    events = _events(out)
    assert (3, "faults", "fault injected: stall on elbow (plan, period 150)") in events  # 3: WARNING
    assert any(level == 4 and "stall (elbow)" in text and "stop" in text for level, _, text in events)


@pytest.mark.timeout(120)
def test_a_frozen_gripper_camera_is_a_stale_frame_stop(tmp_path: Path) -> None:
    plan = '[faults]\n[[faults.at]]\nperiod = 120\nfault = "camera_frozen"\ncamera = "gripper"\nperiods = 0\n'
    code, summary, out = _run(tmp_path, plan, "frozen")
    assert code == 1
    [fault] = summary["faults"]
    assert fault["device"] == "camera/gripper" and "stale frame" in fault["cause"], fault
    assert read_recording(out).metadata["summary"]


def test_a_fault_the_arm_cannot_produce_is_refused_in_one_line_before_the_arm_moves(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _summary, _out = _run(tmp_path, '[faults]\n[[faults.at]]\nperiod = 10\nfault = "overheating"\n', "bad")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].endswith("faults.at[0].fault: this bench's emulated arm cannot produce 'overheating'; it can: "
                            "stall, limit_switch, driver_fault, silent, unplug, drop_rx, drop_tx, corrupt_rx, "
                            "corrupt_tx, camera_frozen, camera_black, camera_lost, camera_late"), err


@pytest.mark.parametrize(("text", "message"), [
    ('[faults]\ndrop = 1.5\n', "faults.drop"),
    ('[faults]\n[[faults.at]]\nperiod = 3\nfault = "camera_black"\n',
     "faults.at[0].camera: expected gripper or overhead"),
    ('[faults]\n[[faults.at]]\nperiod = -1\nfault = "stall"\n', "faults.at[0].period"),
    ('[faults]\nlouder = 1\n', "louder"),
    ('[faults\n', "invalid TOML"),
])
def test_a_bad_fault_plan_file_is_one_line_naming_the_key(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "plan.toml"
    path.write_text(text)
    with pytest.raises(BenchConfigError) as err:
        load_fault_plan(path)
    assert str(path) in str(err.value) and message in str(err.value) and "\n" not in str(err.value), err.value


@pytest.mark.timeout(120)
def test_a_lossy_link_in_the_scenario_costs_retries_not_the_run(tmp_path: Path) -> None:
    """1 % of the frames lost and 1 % damaged, each way: the object is placed, the retries are counted."""
    code, summary, _out = _run(tmp_path, "", "lossy", ONE + "[faults]\nseed = 3\ncorrupt = 0.01\ndrop = 0.01\n")
    assert code == 0 and summary["objects_placed"] == 1 and not summary["faults"], summary
    assert summary["link"]["retries"] > 5 and summary["link"]["longest_late_streak"] == 0, summary["link"]


class _Counting:
    def __init__(self) -> None:
        self.n = 0

    def read(self) -> Frame:
        self.n += 1
        return Frame(np.full((4, 4, 3), 100, np.uint8), float(self.n), self.n, "test")


def test_camera_faults_frozen_black_lost_late_and_their_length() -> None:
    """Each fault for a while on the bench clock (here: the camera's own frame count), then good frames."""
    inner = _Counting()
    cam = FaultyCamera(inner, "gripper", lambda: float(inner.n))
    assert cam.read().stamp == 1.0
    cam.start("camera_frozen", 2.0)  # until the clock reaches 3
    assert [cam.read().stamp for _ in range(3)] == [1.0, 1.0, 1.0]  # frozen: no new frame is even taken
    inner.n = 3
    assert cam.read().stamp == 4.0
    cam.start("camera_black", 1.0)
    black = cam.read()
    assert black.image.max() == 0 and black.stamp == 5.0
    assert cam.read().image.max() == 100
    cam.start("camera_late", 2.0)
    assert [cam.read().stamp for _ in range(3)] == [6.0, 7.0, 9.0]  # one frame behind while it lasts
    cam.start("camera_lost", 0.0)
    for _ in range(2):
        with pytest.raises(CameraError, match="camera gripper: no frame"):
            cam.read()
    cam.clear()
    assert cam.read().stamp == 10.0


def test_a_physical_bench_refuses_a_fault_plan_before_it_touches_anything(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from hil.run.config_files import builtin_config, set_toml_values

    bench = tmp_path / "physical.toml"
    bench.write_text(set_toml_values(builtin_config("pulse_card_5dof.toml").read_text(), {
        "bench": {"kind": "physical", "clock": "realtime", "device": "/dev/does-not-exist"},
        "bench.cameras.overhead": {"source": "/dev/video-none"},
        "bench.cameras.gripper": {"source": "/dev/video-none"}}))
    (tmp_path / "one.toml").write_text(ONE)
    (tmp_path / "plan.toml").write_text('[faults]\ndrop = 0.01\n')
    code = main(["run", str(tmp_path / "one.toml"), "--bench", str(bench), "--faults", str(tmp_path / "plan.toml"),
                 "--out", str(tmp_path / "p.mcap")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1].endswith(f"physical.toml: a physical bench takes no fault plan ({tmp_path}/plan.toml)")
    assert not (tmp_path / "p.mcap").exists()  # nothing was started, not even the recording
