"""`hil run`: the full emulated pick-and-place, Figs. 12/13 in the bench, faults, config errors, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from control.task import TaskState
from hil.cli import main
from hil.run import RunResult, run_bench
from hil.run.config import ConfigFileError, load_bench, load_scenario
from recordings import read_recording
from sim_backends.pulse_card import FaultPlan


def _scenario(tmp_path: Path, tasks: list[str] | None = None, controller: str = "hardware_aware",
              timeout: int = 1500) -> Path:
    path = tmp_path / "scenario.toml"
    names = ", ".join(f'"{t}"' for t in tasks or [])
    path.write_text(f'[scenario]\nworkcell = "default"\nseed = 0\ntasks = [{names}]\ncontroller = "{controller}"\n'
                    f"state_timeout_periods = {timeout}\n[success]\nmin_placed = -1\n")
    return path


def _run(tmp_path: Path, name: str, scenario: Path | None = None, **kwargs: object) -> RunResult:
    return run_bench(load_bench(), load_scenario(scenario), tmp_path / f"{name}.mcap", **kwargs)  # type: ignore[arg-type]


def _measured(path: Path) -> list[tuple[float, ...]]:
    return [tuple(m.message.position) for m in read_recording(path).messages["/joints/measured"]]


@pytest.mark.timeout(240)
def test_a_sphere_and_a_cube_are_placed_visiting_every_state(tmp_path: Path) -> None:
    """The fewest objects that visit every state (a sphere skips ALIGN_WITH_HOLE, a cube does not), on seed 1.
    That a lockstep run is the same run every time is tests/test_lockstep_golden.py's (bit for bit, against
    a recorded one); the default scenario's 8 objects over 20 seeds are the `bench_run` benchmark."""
    scenario = _scenario(tmp_path, ["green_sphere", "yellow_cube"])
    sa = _run(tmp_path, "a", scenario, seed=1).summary()
    assert sa["objects_total"] == 2 and sa["objects_placed"] == 2 and not sa["faults"], sa
    assert all(p["correct"] and p["hole"].startswith(p["object"].split("_")[0]) for p in sa["placements"])
    assert sa["sim_time_s"] / sa["wall_time_s"] > 1.0  # faster than real time
    stages = sa["stage_seconds"]  # where the wall time went (hil/run/stage_times.py)
    assert set(stages) == {"render", "vision", "driver", "control", "plant", "recording", "other"}
    assert all(stages[k] > 0 for k in ("render", "vision", "driver", "control", "recording")), stages
    assert sum(stages.values()) == pytest.approx(sa["wall_time_s"], abs=0.01 + 0.01 * sa["wall_time_s"])
    states = [m.message.message for m in read_recording(tmp_path / "a.mcap").messages["/events"]]
    assert any("ALIGN_WITH_HOLE ->" in e for e in states) and any("ALIGN_WITH_HOLE skipped" in e for e in states)


def _task_internals(path: Path) -> list[tuple[float, ...]]:
    """(state, stationary_count, periods_in_state, object_seen, error) per period of /controller/task."""
    return [tuple(m.message.data) for m in read_recording(path).messages["/controller/task"]]


@pytest.mark.timeout(120)
def test_ideal_s_function_stalls_where_the_hardware_aware_one_completes(tmp_path: Path) -> None:
    """Figs. 12/13 in the full bench (rendered cameras, detector, card start rate 0.02 rad/s).

    The ideal S-functions (eq. 6) command speeds that fall under the card's start rate as the
    error shrinks; the card truncates them to zero and the arm stands still short of the
    tolerance. In the full bench this happens first in the PBVS approach (f2), before IBVS starts:
    MOVE_ABOVE_OBJECT times out 5-10 mm from the target. The hardware-aware ones (eq. 7) finish it.
    """
    timeout = 300
    ideal = _run(tmp_path, "ideal", _scenario(tmp_path, ["red_sphere"], "ideal", timeout=timeout)).summary()
    aware = _run(tmp_path, "aware", _scenario(tmp_path, ["red_sphere"], "hardware_aware", timeout=timeout)).summary()
    assert ideal["objects_placed"] == 0 and ideal["object_states"] == {"red_sphere": "FAILED"}, ideal
    assert not ideal["faults"] and not ideal["success"]
    assert aware["objects_placed"] == 1 and aware["object_states"] == {"red_sphere": "DONE"}, aware
    assert aware["success"] and not aware["faults"]

    events = [m.message for m in read_recording(tmp_path / "ideal.mcap").messages["/events"]]
    failed = [e for e in events if "-> FAILED" in e.message]
    assert len(failed) == 1 and failed[0].level == 4  # ERROR
    assert "MOVE_ABOVE_OBJECT -> FAILED: timeout" in failed[0].message
    assert f"after {timeout} periods" in failed[0].message

    # The stall, from the recorded internals: the last 150 periods of the timed-out state stand
    # still (stationary count growing by one each period) with the error constant above 5 mm.
    move_above = float(list(TaskState).index(TaskState.MOVE_ABOVE_OBJECT))
    rows = [r for r in _task_internals(tmp_path / "ideal.mcap") if r[0] == move_above]
    assert len(rows) >= timeout - 1
    tail = rows[-150:]
    tolerance = 0.005  # PickPlaceConfig.position_tolerance [m]
    assert all(r[4] > tolerance for r in tail), [r[4] for r in tail[:5]]
    assert max(r[4] for r in tail) - min(r[4] for r in tail) < 1e-9  # the error does not move
    assert [r[1] for r in tail] == [tail[0][1] + i for i in range(len(tail))]  # stationary every period
    measured = _measured(tmp_path / "ideal.mcap")
    assert len(set(measured[-150:])) == 1  # the joints do not move: every command is truncated

    aware_events = [m.message.message for m in read_recording(tmp_path / "aware.mcap").messages["/events"]]
    assert any("MOVE_ABOVE_OBJECT -> ALIGN_OBJECT" in e for e in aware_events)
    assert any("ALIGN_OBJECT -> DESCEND_TO_PICK: image error" in e for e in aware_events)
    assert any("RETREAT -> DONE" in e for e in aware_events)
    aware_rows = [r for r in _task_internals(tmp_path / "aware.mcap") if r[0] == move_above]
    assert aware_rows[-1][4] <= tolerance < rows[-1][4]
    # The reactive law's internals are on the contract groups that replay plots: the IBVS image
    # error ends inside epsilon = 3 px, and the reactive velocity is recorded alongside.
    aware = read_recording(tmp_path / "aware.mcap")
    image_error = [m.message.data for m in aware.messages["/controller/image_error"]]
    assert image_error and image_error[-1][2] <= 3.0 < max(e[2] for e in image_error)
    assert len(aware.messages["/controller/reactive_velocity"]) >= len(image_error)


def test_corrupted_bytes_are_absorbed(tmp_path: Path) -> None:
    faults = FaultPlan(seed=3, corrupt_rx=1e-3, corrupt_tx=1e-3)
    summary = _run(tmp_path, "corrupt", _scenario(tmp_path, ["red_sphere"]), faults=faults).summary()
    assert summary["objects_placed"] == 1 and not summary["faults"], summary


@pytest.mark.parametrize("fault", ["stall", "silent"])
def test_stalled_axis_and_silent_card_end_in_a_stop_with_the_cause(tmp_path: Path, fault: str) -> None:
    def inject(period: int, emulator: object) -> None:
        if period == 200:
            assert emulator is not None
            emulator.inject(fault, "shoulder" if fault == "stall" else None)

    result = _run(tmp_path, fault, _scenario(tmp_path, ["red_sphere"]), inject=inject)
    summary = result.summary()
    assert not summary["success"] and len(summary["faults"]) == 1, summary
    f = summary["faults"][0]
    assert f["period"] >= 200 and f["device"]
    cause = f["cause"].lower()
    assert ("stall" in cause) if fault == "stall" else ("timeout" in cause or "no reply" in cause or "answer" in cause)
    events = read_recording(tmp_path / f"{fault}.mcap").messages["/events"]
    assert any(f["cause"] in e.message.message for e in events)


def test_bad_config_and_cli_input_give_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[scenario]\ncontroller = "fast"\n')
    with pytest.raises(ConfigFileError, match=r"bad.toml: scenario.controller"):
        load_scenario(bad)
    for argv in (["run", str(bad)], ["run", "--seed", "x"], ["run", str(tmp_path / "missing.toml")],
                 ["run", "--bench", str(bad)], ["run", "--summary", str(tmp_path / "no" / "run.json")],
                 ["run", "--out", str(tmp_path / "no" / "run.mcap")]):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's own exit
            code = int(exc.code or 0)
        assert code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err


def test_devices_lists_ports_and_can(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["devices"]) == 0
    out = capsys.readouterr().out
    assert "serial ports" in out and "CAN interfaces" in out


def test_devices_names_v4l2_cameras_in_index_order(tmp_path: Path) -> None:
    from hil.tools.devices import video_devices

    for index, name in ((10, "USB gripper cam"), (2, "Overhead UVC"), (0, "")):
        (tmp_path / f"video{index}").mkdir()
        if name:
            (tmp_path / f"video{index}" / "name").write_text(name + "\n")
    assert video_devices(str(tmp_path)) == [("/dev/video0", ""), ("/dev/video2", "Overhead UVC"),
                                            ("/dev/video10", "USB gripper cam")]
    assert video_devices(str(tmp_path / "none")) == []


def test_summary_json_keys(tmp_path: Path) -> None:
    out = tmp_path / "one.mcap"
    summary = tmp_path / "one.json"
    code = main(["run", str(_scenario(tmp_path, ["red_sphere"])), "--out", str(out), "--summary", str(summary)])
    data = json.loads(summary.read_text())
    assert code == 0
    for key in ("objects_total", "objects_placed", "placements", "sim_time_s", "wall_time_s", "periods", "faults",
                "recording"):
        assert key in data
    # the jaw on the recording: commanded closed for the grip, measured following it, open again after release
    jaw = np.array([m.message.data for m in read_recording(out).messages["/controller/gripper"]])
    assert jaw[0].tolist() == [0.0, 0.0] and jaw[:, 0].max() == 1.0 and jaw[:, 1].max() == 1.0
    closed = np.flatnonzero(jaw[:, 1] == 1.0)
    assert jaw[closed[0] - 1, 0] == 1.0 and jaw[-1].tolist() == [0.0, 0.0]


@pytest.mark.timeout(60)
def test_bench_run_benchmark_is_registered_and_reports_its_figures() -> None:
    from benchmarks import bench_run
    from hil.tools.benchmarks import BENCHMARKS

    assert "bench_run" in BENCHMARKS
    figures = bench_run.run(seeds=0, realtime_seconds=0.2)
    assert set(figures) == {"seeds_ok", "seeds_total", "speed_vs_real_time_median", "speed_vs_real_time_min",
                            "realtime_hz", "realtime_periods", "jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms",
                            "overruns", "overruns_per_1000_periods"}
    assert figures["overruns_per_1000_periods"] == pytest.approx(50.0 * figures["overruns"])
    assert figures["seeds_total"] == 0.0 and figures["realtime_hz"] == 100.0 and figures["realtime_periods"] == 20.0
    assert figures["jitter_max_ms"] >= figures["jitter_p99_ms"] >= figures["jitter_p50_ms"] >= 0.0


def test_cube_angle_benchmark_reports_both_sources() -> None:
    from benchmarks import cube_angle
    from hil.tools.benchmarks import BENCHMARKS

    assert {"cube_angle", "twin_run"} <= set(BENCHMARKS)
    errors = cube_angle.angle_errors(views_per_cube=2, seed=5)
    assert len(errors["soft"]) == len(errors["region"]) == 8  # 4 cubes x 2 views
    assert np.percentile(errors["soft"], 95) < 0.2 < errors["region"].max()


def test_bench_without_a_gripper_is_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from hil.run.config_files import builtin_config

    text = builtin_config("pulse_card_5dof.toml").read_text()
    start, end = text.index("[driver.gripper]"), text.index("# --- the bench around the driver")
    bench = tmp_path / "no_gripper.toml"
    bench.write_text(text[:start] + text[end:])
    code = main(["run", str(_scenario(tmp_path, ["red_sphere"])), "--bench", str(bench),
                 "--out", str(tmp_path / "none.mcap")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert not (tmp_path / "none.mcap").exists()  # refused before anything started
    assert "no_gripper.toml: [driver.gripper]: pick-and-place needs a gripper; add the table" in err
