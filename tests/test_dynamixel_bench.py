"""`hil run` on the Dynamixel arm: the bench loop over the emulated XM430 bus behind its pty, through
the dynamixel-sdk driver, with the same scenario as the pulse card. The full 8-object runs per seed
are the `bench_run_dynamixel` benchmark; these tests run the fewest objects that prove each point."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.cli import main
from hil.run import RunResult, run_bench
from hil.run.config import load_bench, load_scenario
from hil.run.config_files import builtin_config
from recordings import read_recording
from sim_backends.emulated_arm import EmulatedArm

BENCH = builtin_config("dynamixel_5dof.toml")


def _scenario(tmp_path: Path, tasks: list[str]) -> Path:
    path = tmp_path / f"scenario_{'_'.join(tasks)}.toml"
    path.write_text(f"[scenario]\nworkcell = \"default\"\ntasks = {json.dumps(tasks)}\n")
    return path


@pytest.mark.timeout(240)
def test_sphere_and_cube_are_placed_in_their_holes_deterministically(tmp_path: Path) -> None:
    scenario = _scenario(tmp_path, ["red_sphere", "blue_cube"])
    out, summary = tmp_path / "dxl.mcap", tmp_path / "dxl.json"
    code = main(["run", str(scenario), "--bench", str(BENCH), "--out", str(out), "--summary", str(summary)])
    result = json.loads(summary.read_text())
    assert code == 0, result
    assert result["objects_placed"] == 2 and not result["faults"]
    assert [(p["object"], p["hole"], p["correct"], p["judged_by"]) for p in result["placements"]] == [
        ("red_sphere", "red_box_round", True, "world"), ("blue_cube", "blue_box_square", True, "world")]
    rec = read_recording(out)
    assert rec.metadata["run"]["driver"] == "dynamixel"
    # the same seed gives the same run: the first object again, alone, repeats its trajectory exactly
    again = run_bench(load_bench(BENCH), load_scenario(_scenario(tmp_path, ["red_sphere"])), tmp_path / "again.mcap")
    assert again.objects_placed == 1
    alone = [list(m.message.position) for m in read_recording(tmp_path / "again.mcap").messages["/joints/measured"]]
    both = [list(m.message.position) for m in rec.messages["/joints/measured"]]
    assert len(alone) > 200 and both[: len(alone)] == alone


@pytest.mark.timeout(120)
def test_overload_mid_run_ends_in_a_controlled_stop_naming_the_servo(tmp_path: Path) -> None:
    def overload(period: int, arm: EmulatedArm | None) -> None:
        if period == 150:
            assert arm is not None
            arm.inject("overload", "elbow")  # servo ID 3

    out = tmp_path / "overload.mcap"
    result: RunResult = run_bench(load_bench(BENCH), load_scenario(_scenario(tmp_path, ["red_sphere"])), out,
                                  inject=overload)
    summary = result.summary()
    assert not summary["success"] and len(summary["faults"]) == 1, summary
    fault = summary["faults"][0]
    assert fault["period"] >= 150 and "overload" in fault["cause"] and "3" in fault["cause"], fault
    rec = read_recording(out)  # closed and readable
    errors = [e.message.message for e in rec.messages["/events"] if e.message.level == 4]  # foxglove ERROR
    assert any("overload" in e and "stop" in e for e in errors), errors
    assert "summary" in rec.metadata  # the recording was closed with its summary
