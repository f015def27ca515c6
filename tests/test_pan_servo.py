"""Pan et al. 2018 end to end on the emulated RA605 (CiA 402 drives behind the CAN driver, lockstep):
IBVS along the 8 training lines, `hil train fcmac|cmac` on its recording, the learned controllers
from new starts (Fig. 17's ordering), the gains of Fig. 16, and bad input (one line or a stop)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from control.controllers import ControllerInput, ControllerOptionError, controller_class
from control.learning import FcmacTs, InputLayout, save_model
from control.servo_task import ServoTask
from hil.cli import main
from hil.experiments import run_experiment
from hil.experiments.fig14 import measure
from hil.experiments.fig17 import compare
from hil.experiments.step_timing import servo_setup
from hil.run.assembly import run_bench
from hil.run.config import ConfigFileError, load_bench, load_scenario
from hil.run.config_files import builtin_config
from hil.run.result import RunResult
from hil.run.servo_job import servo_starts
from hil.run.tasks import RunError
from recordings import read_recording

SERVO_KEYS = {"sim_time_s", "wall_time_s", "periods", "faults", "recording", "success", "final_error_px",
              "converged", "steps", "step_time_ms"}


@pytest.fixture(scope="module")
def bench():
    return load_bench(builtin_config("can_ra605.toml"))


@pytest.fixture(scope="module")
def ibvs_lines(tmp_path_factory: pytest.TempPathFactory, bench) -> tuple[RunResult, Path]:
    """The built-in training scenario: IBVS (K = 0.8) from the 8 training starts."""
    out = tmp_path_factory.mktemp("pan") / "ibvs_lines.mcap"
    return run_bench(bench, load_scenario(builtin_config("pan_servo.toml")), out), out


def _scenario(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return path


# --- IBVS ---------------------------------------------------------------------------------------------
def test_ibvs_converges_from_the_8_training_starts_through_the_can_driver(ibvs_lines: tuple[RunResult, Path]) -> None:
    result, path = ibvs_lines
    summary = result.summary()
    assert set(summary) >= SERVO_KEYS and "objects_placed" not in summary
    why = (summary["faults"], [(s["start"], s["reason"]) for s in summary["starts"]])  # pytest truncates the dict
    assert summary["success"] and summary["converged"] and not summary["faults"], why
    assert [s["start"] for s in summary["starts"]] == [f"line {k}" for k in range(1, 9)]
    for start in result.servos:
        assert start.initial_error_px > 60.0  # 4 cm from the goal: about 69 px
        assert start.final_error_px < 1.0 and start.steps < 400, start  # budget 600
    assert summary["final_error_px"] < 1.0 and summary["steps"] == sum(s.steps for s in result.servos)
    assert set(summary["step_time_ms"]) == {"median", "p99"}
    rec = read_recording(path)
    assert rec.run["device"] == "emulated can_arm" and rec.run["job"] == "servo"
    errors = rec.messages["/controller/feature_error"]
    assert len(errors) == summary["steps"] + 8  # every step's error, and each start's final one
    starts = [g.sequence for g in rec.messages["/controller/servo_goal"]] + [errors[-1].sequence + 1]
    finals = [[m for m in errors if a <= m.sequence < b][-1].message.data[-1] for a, b in itertools.pairwise(starts)]
    assert len(finals) == 8 and max(finals) < 1.0, finals  # each start's last recorded mean error
    assert len(rec.messages["/controller/joint_step"]) == summary["steps"]
    for topic, width in (("camera_twist", 6), ("joint_velocity", 6), ("ibvs_singular_values", 6)):
        assert {len(m.message.data) for m in rec.messages[f"/controller/{topic}"]} == {width}
    assert {m.message.data[0] for m in rec.messages["/controller/ibvs"]} == {6.0}  # full task rank
    assert rec.summary["converged"] == "True"  # the summary went into the file on close


def test_the_training_starts_are_sec_v_e_and_the_new_ones_are_seeded_near_them() -> None:
    servo = load_scenario(builtin_config("pan_servo.toml")).servo
    gx, gy, gz, _ = servo.goal
    lines = servo_starts(servo, 0)
    assert len(lines) == 8
    assert all(abs(np.hypot(p.x - gx, p.y - gy) - servo.radius) < 1e-12 and p.z == gz for _n, p in lines)
    near = servo.model_copy(update={"starts": "near_training"})
    new = servo_starts(near, 0)
    assert len(new) == 3 and new == servo_starts(near, 0) and new != servo_starts(near, 1)
    assert all(0.5 * servo.radius < np.hypot(p.x - gx, p.y - gy) < servo.radius for _n, p in new)


# --- the learned controllers ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def models(ibvs_lines: tuple[RunResult, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("models")
    models = {}
    for kind in ("fcmac", "cmac"):
        models[kind] = out / f"{kind}.model"
        assert main(["train", kind, str(ibvs_lines[1]), "--out", str(models[kind]), "--epochs", "20"]) == 0
    return models


def test_hil_train_prints_the_error_per_epoch(models: dict[str, Path], capsys: pytest.CaptureFixture[str],
                                              ibvs_lines: tuple[RunResult, Path], tmp_path: Path) -> None:
    assert main(["train", "fcmac", str(ibvs_lines[1]), "--out", str(tmp_path / "m"), "--epochs", "3"]) == 0
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert [line.split()[:2] for line in lines[:3]] == [["epoch", "1"], ["epoch", "2"], ["epoch", "3"]]
    assert lines[-1].startswith(f"hil train fcmac: {ibvs_lines[0].summary()['steps']} pairs from 1 recordings")
    assert "epoch 3/3" in err  # the progress bar


def test_fcmac_ts_generalises_to_new_starts_and_the_cmac_ends_further(
        ibvs_lines: tuple[RunResult, Path], tmp_path: Path) -> None:
    """Fig. 17: trained on the 8 lines, from 3 seeded new starts near them."""
    result = compare(ibvs_lines[1], tmp_path, steps=300)
    fcmac, cmac = result.figures["fcmac_ts_final_error_px"], result.figures["cmac_final_error_px"]
    assert fcmac < 2.0, result.table
    assert cmac > 2.0 * fcmac and cmac > 2.0, result.table
    assert result.reproduced and result.plot.is_file()
    runs = {name: read_recording(tmp_path / f"fig17_{name}.mcap").summary for name in ("fcmac_ts", "cmac")}
    assert runs["fcmac_ts"]["converged"] == "True" and runs["cmac"]["converged"] == "False"


def test_fig16_ordering_for_the_three_gains(tmp_path: Path) -> None:
    result = run_experiment("fig16", tmp_path, quick=True)
    for gain in ("0.4", "0.8", "1.2"):
        assert result.figures[f"fcmac_ts_k{gain}_end_error_px"] < result.figures[f"cmac_k{gain}_end_error_px"], \
            result.table
    assert result.reproduced and len(result.claims) == 3


def test_fig14_replays_one_run_through_the_three_controllers(ibvs_lines: tuple[RunResult, Path],
                                                            tmp_path: Path) -> None:
    result = measure(ibvs_lines[1], tmp_path, repeats=1)
    assert {f"{c}_{k}_ms" for c in ("ibvs", "fcmac_ts", "cmac") for k in ("median", "p99")} <= set(result.figures)
    assert result.figures["ibvs_over_fcmac_ts"] > 0 and result.plot.is_file()
    assert "65.0" in result.table and "16.0" in result.table  # next to the paper's figures


# --- bad input ---------------------------------------------------------------------------------------
def _run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    code = main(args)
    return code, capsys.readouterr().err.strip().splitlines()


def test_targets_out_of_view_are_refused_before_the_arm_moves(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    path = _scenario(tmp_path, '[scenario]\njob = "servo"\nworkcell = "pan"\ncontroller = "ibvs"\n'
                               "[servo]\nstarts = [[0.345, 0.25, 0.30, 0.0]]\n")
    code, err = _run_cli(["run", str(path), "--bench", str(builtin_config("can_ra605.toml")), "--out",
                          str(tmp_path / "r.mcap")], capsys)
    assert code == 2 and len(err) == 1 and "servo.starts: start 1: targets out of view from this pose" in err[0], err
    assert not (tmp_path / "r.mcap").exists()  # nothing started


@pytest.mark.parametrize(("controller", "options", "message"), [
    ("ibvs", "interaction = \"sideways\"", 'interaction: expected "current", "desired" or "mean"'),
    ("ibvs", "gain = -1.0", "gain: expected a gain > 0"),
    ("ibvs", "speed = 2", "speed: not an option of controller 'ibvs'"),
    ("ibvs", "adaptive = { l0 = 1.0 }", "[controller] adaptive: expected a table with l0, linf and slope0"),
    ("ibvs", "adaptive = { l0 = 0.1, linf = 0.4, slope0 = 30 }", "[controller] AdaptiveGain.gain_at_zero: expected"),
    ("fcmac_ts", "", "model: controller 'fcmac_ts' needs a model file"),
    ("cmac", "model = \"/nonexistent/cmac.model\"", "[controller] model: "),
])
def test_controller_options_are_one_line(tmp_path: Path, controller: str, options: str, message: str) -> None:
    path = _scenario(tmp_path, f'[scenario]\njob = "servo"\nworkcell = "pan"\ncontroller = "{controller}"\n'
                               f"[controller]\n{options}\n")
    with pytest.raises(ConfigFileError) as err:
        load_scenario(path)
    assert "\n" not in str(err.value) and message in str(err.value), str(err.value)


def test_ibvs_options_reach_the_law() -> None:
    settings = controller_class("ibvs").parse_options({"gain": 1.5, "interaction": "mean", "max_linear": 0.05,
                                                      "adaptive": {"l0": 4.0, "linf": 0.4, "slope0": 30.0}})
    law = settings.law
    assert (law.gain, law.interaction, law.max_linear, law.max_angular) == (1.5, "mean", 0.05, 1.0)
    assert law.adaptive is not None and law.adaptive(0.0) == 4.0 and abs(law.adaptive(1e3) - 0.4) < 1e-9


def test_a_corrupted_model_file_is_one_line(tmp_path: Path) -> None:
    model = tmp_path / "fcmac.model"
    model.write_bytes(b"PK\x03\x04 not really a model")
    path = _scenario(tmp_path, f'[scenario]\njob = "servo"\nworkcell = "pan"\ncontroller = "fcmac_ts"\n'
                               f'[controller]\nmodel = "{model}"\n')
    with pytest.raises(ConfigFileError) as err:
        load_scenario(path)
    assert "\n" not in str(err.value) and str(model) in str(err.value)


def test_a_job_and_controller_mismatch_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigFileError, match=r"scenario.controller: 'ibvs' does servo tasks, but scenario.job "
                                              r"is 'pick_place'"):
        load_scenario(_scenario(tmp_path, '[scenario]\ncontroller = "ibvs"\n'))


def test_a_servo_job_without_targets_is_refused(tmp_path: Path, bench) -> None:
    scenario = dataclasses.replace(load_scenario(builtin_config("pan_servo.toml")), workcell="default")
    with pytest.raises(RunError, match="a servo job needs targets on the table"):
        run_bench(bench, scenario, tmp_path / "r.mcap")


def test_a_model_for_other_features_stops_the_run_in_control(tmp_path: Path, bench) -> None:
    """The layout check needs the task (its targets): the arm is at the goal by then, so a controlled stop."""
    layout = InputLayout(tuple(f"e_{a}_{n}" for n in ("p", "q", "r", "s") for a in "uv"), -80.0, 80.0, 2.0, 4, 20)
    model = tmp_path / "other.model"
    save_model(model, FcmacTs(layout, tuple(f"j{i}" for i in range(1, 7))))
    base = load_scenario(builtin_config("pan_servo.toml"))
    cls = controller_class("fcmac_ts")
    scenario = dataclasses.replace(base, controller="fcmac_ts", controller_options=cls.parse_options(
        {"model": str(model)}), servo=base.servo.model_copy(update={"lines": 1}))
    result = run_bench(bench, scenario, tmp_path / "r.mcap")
    assert not result.success and [f.device for f in result.faults] == ["controller"]
    assert "do not match the task's features" in result.faults[0].cause
    events = [m.message.message for m in read_recording(tmp_path / "r.mcap").messages["/events"]]
    assert any("controlled stop" in e for e in events), events


def test_singular_features_stop_ibvs_with_one_line_and_no_nan(bench) -> None:
    cls = controller_class("ibvs")
    controller = cls(servo_setup(bench, cls, {}))
    desired = np.array([[260.0, 190.0], [380.0, 190.0], [260.0, 295.0], [380.0, 295.0]])
    controller.begin(ServoTask("t", ("a", "b", "c", "d"), desired, np.full(4, 0.35), 0.0, 1.0))
    q = bench.arm.solve(bench.arm.ready, np.zeros(6)).q
    collinear = np.array([[200.0, 240.0], [260.0, 240.0], [320.0, 240.0], [380.0, 240.0]])
    out = controller.step(ControllerInput(0, 0.0, 0.02, q, np.zeros(6), q, None, features=collinear))
    assert out.status == "failed" and out.joints is None
    assert len(out.events) == 1 and "rank" in out.events[0].message and "\n" not in out.events[0].message


def test_true_depth_needs_ground_truth_and_estimated_depth_matches_it(bench) -> None:
    from hil.run.cameras import gripper_mount

    q = bench.arm.solve(bench.arm.ready, np.zeros(6)).q
    cls = controller_class("ibvs")
    camera = gripper_mount(bench, cls.travel_height).camera_pose(
        __import__("control.kinematics", fromlist=["forward"]).forward(bench.arm.dh, q))
    points = np.array([[0.40, 0.03, 0.0], [0.44, -0.03, 0.0], [0.37, -0.02, 0.0], [0.42, 0.04, 0.0]])
    from hil.run.cameras import pinhole_model

    pixels = pinhole_model(bench.gripper).project_points(camera, points)
    truth = (points - camera[:3, 3]) @ camera[:3, 2]
    task = ServoTask("t", ("a", "b", "c", "d"), pixels + 5.0, truth, 0.0, 1.0)
    for depth, expected in (("estimated", None), ("true", "needs the emulated bench's ground truth")):
        controller = cls(servo_setup(bench, cls, {"depth": depth}))
        controller.begin(task)
        inp = ControllerInput(0, 0.0, 0.02, q, np.zeros(6), q, None, features=pixels)
        if expected is None:
            np.testing.assert_allclose(controller._depth(inp, pixels), truth, rtol=1e-9)
            assert controller.step(inp).status == "running"
        else:
            out = controller.step(inp)
            assert out.status == "failed" and expected in out.events[0].message
    with pytest.raises(ControllerOptionError):
        cls.parse_options({"depth": "guessed"})


@pytest.mark.parametrize("content", [b"", b"\x89MCAP0\r\n garbage"])
def test_hil_train_refuses_unusable_recordings(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                               content: bytes) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    code, err = _run_cli(["train", "cmac", str(bad), "--out", str(tmp_path / "m")], capsys)
    assert code == 2 and len(err) == 1 and err[0].startswith(f"hil train cmac: {bad}"), err
    assert not (tmp_path / "m").exists()


def test_true_depth_on_a_physical_bench_is_refused_before_anything_opens(tmp_path: Path, bench) -> None:
    base = load_scenario(builtin_config("pan_servo.toml"))
    cls = controller_class("ibvs")
    scenario = dataclasses.replace(base, controller_options=cls.parse_options({"depth": "true"}))
    physical = dataclasses.replace(bench, kind="physical", device="socketcand:127.0.0.1:1/can0", clock="realtime")
    with pytest.raises(RunError, match="needs the emulated bench's ground truth; a physical bench has none"):
        run_bench(physical, scenario, tmp_path / "r.mcap")
    assert not (tmp_path / "r.mcap").exists()


@pytest.mark.timeout(120)
def test_ibvs_servos_the_twin_of_a_physical_ra605_on_the_physical_path(tmp_path: Path) -> None:
    """`hil run` on a physical bench file: socketcand to the twin's CiA 402 drives, the MJPEG eye-in-hand
    camera through cv2.VideoCapture, the wall clock. One training line, to under 1 px."""
    scenario = tmp_path / "one_line.toml"
    scenario.write_text(builtin_config("pan_servo.toml").read_text().replace("lines = 8 ", "lines = 1 "))
    bench_file = tmp_path / "physical.toml"
    twin = subprocess.Popen([sys.executable, "-m", "hil", "emulate", "bench", "--bench",
                             str(builtin_config("can_ra605.toml")), "--scenario", str(scenario),
                             "--write-bench", str(bench_file)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert twin.stdout is not None
        lines = [twin.stdout.readline() for _ in range(4)]
        assert lines[0].startswith("device: socketcand:127.0.0.1:") and lines[3] == f"bench file: {bench_file}\n"
        out, summary = tmp_path / "twin.mcap", tmp_path / "twin.json"
        code = main(["run", str(scenario), "--bench", str(bench_file), "--out", str(out), "--summary", str(summary)])
        result = json.loads(summary.read_text())
        assert code == 0 and result["success"] and result["clock"] == "realtime", result
        assert result["final_error_px"] < 1.0 and result["starts"][0]["steps"] < 400, result
        assert read_recording(out).run["bench_kind"] == "physical"
        twin.send_signal(signal.SIGINT)
        _stdout, stderr = twin.communicate(timeout=20)
        assert twin.returncode == 0, stderr
    finally:
        if twin.poll() is None:
            twin.kill()
