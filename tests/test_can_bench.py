"""`hil run` on the CAN arm: the bench loop over emulated CiA 402 drives on python-can's virtual bus,
through the canopen master, with the same scenario as the other arms. The full 8-object runs are the
`bench_run_can` benchmark; these tests run the fewest objects and periods that prove each point."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.cli import main
from hil.run import load_bench, load_scenario, run_bench
from hil.run.config_files import builtin_config
from hil.run.plant import Plant
from recordings import read_recording

BENCH = builtin_config("can_5dof.toml")


def _scenario(tmp_path: Path, tasks: list[str]) -> Path:
    path = tmp_path / f"scenario_{'_'.join(tasks)}.toml"
    path.write_text(f"[scenario]\nworkcell = \"default\"\ntasks = {json.dumps(tasks)}\n")
    return path


@pytest.mark.timeout(240)
def test_sphere_and_cube_are_placed_in_their_holes_on_the_can_arm(tmp_path: Path) -> None:
    out, summary = tmp_path / "can.mcap", tmp_path / "can.json"
    code = main(["run", str(_scenario(tmp_path, ["red_sphere", "blue_cube"])), "--bench", str(BENCH),
                 "--out", str(out), "--summary", str(summary)])
    result = json.loads(summary.read_text())
    assert code == 0, result
    assert result["objects_placed"] == 2 and not result["faults"] and result["clock"] == "lockstep"
    assert [(p["object"], p["hole"], p["correct"], p["judged_by"]) for p in result["placements"]] == [
        ("red_sphere", "red_box_round", True, "world"), ("blue_cube", "blue_box_square", True, "world")]
    rec = read_recording(out)
    assert rec.metadata["run"]["driver"] == "can_arm"


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("fault", "joint", "named"), [
    ("following_error", "elbow", "following error"),
    ("heartbeat_lost", "shoulder", "heartbeat"),
    ("bus_off", None, "bus-off"),
])
def test_a_drive_fault_mid_run_is_named_and_stops_the_arm(tmp_path: Path, fault: str, joint: str | None,
                                                          named: str) -> None:
    """Injected at period 60 of the approach to the ready pose: the run ends in a stop within a bounded
    number of periods, the fault names its cause (and the joint where it has one), the recording is readable."""
    def inject(period: int, plant: Plant) -> None:
        if period == 60:
            plant.inject(fault, joint)

    out = tmp_path / f"{fault}.mcap"
    result = run_bench(load_bench(BENCH), load_scenario(_scenario(tmp_path, ["red_sphere"])), out, inject=inject)
    summary = result.summary()
    assert not summary["success"] and len(summary["faults"]) == 1, summary
    f = summary["faults"][0]
    assert 60 <= f["period"] <= 60 + 25, f  # the heartbeat takes its consumer timeout (350 ms, 18 periods)
    assert named in f["cause"].lower() and (joint is None or joint in f["cause"]), f
    rec = read_recording(out)  # closed and readable, with the stop in its events
    errors = [e.message.message for e in rec.messages["/events"] if e.message.level == 4]
    assert any("stop" in e for e in errors), errors
    assert "summary" in rec.metadata
