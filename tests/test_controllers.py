"""Controllers behind one interface: the registry by name, the `hil.controllers` entry points, and a
third-party controller driving the emulated bench through the same loop as Tsai's."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from control.controllers import (
    BUILTIN_CONTROLLERS,
    ControllerOutput,
    ControllerSetup,
    UnknownController,
    available_controllers,
    controller_class,
    make_controller,
)
from control.controllers.tsai import TsaiController
from control.kinematics import TSAI_GEOMETRY, tsai_arm
from hil.cli import main
from hil.run import load_bench, load_scenario, run_bench
from recordings import read_recording

_THIRD_PARTY = '''
from control.controllers import Controller, ControllerOutput, Internal


class HoldStill(Controller):
    """Holds the arm where it is for five periods, looking once, then reports done."""

    name = "hold_still"
    vision_labels = "tsai"
    travel_height = 0.30

    def begin(self, task):
        self.k = 0

    def wants_view(self):
        return self.k == 2

    def step(self, inp):
        self.k += 1
        seen = -1.0 if inp.detections is None else float(len(inp.detections))
        internals = (Internal("hold", ("k", "seen"), (float(self.k), seen)),)
        if self.k > 5:
            return ControllerOutput("hold", "done", "DONE", internals=internals)
        return ControllerOutput("open", "running", "HOLD", joints=inp.planned, internals=internals)
'''


@pytest.fixture
def third_party(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """A real installed distribution (a dist-info with entry_points.txt on sys.path) registering a controller."""
    site = tmp_path / "site"
    (site / "thirdparty_ctrl-0.1.dist-info").mkdir(parents=True)
    (site / "thirdparty_ctrl-0.1.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: thirdparty-ctrl\nVersion: 0.1\n")
    (site / "thirdparty_ctrl-0.1.dist-info" / "entry_points.txt").write_text(
        "[hil.controllers]\nhold_still = thirdparty_ctrl:HoldStill\nnot_a_controller = thirdparty_ctrl:textwrap\n")
    (site / "thirdparty_ctrl.py").write_text("import textwrap\n" + textwrap.dedent(_THIRD_PARTY))
    monkeypatch.syspath_prepend(str(site))
    return "hold_still"


def _setup() -> ControllerSetup:
    return ControllerSetup(arm=tsai_arm(TSAI_GEOMETRY), period_s=0.02, joint_names=TSAI_GEOMETRY.joint_names,
                           slowest_joint_speed=0.077, lever_arm=0.5, reference_pixel=(320.0, 320.0))


def test_builtin_controllers_are_tsais_two_variants() -> None:
    assert set(BUILTIN_CONTROLLERS) <= set(available_controllers())
    aware, ideal = make_controller("hardware_aware", _setup()), make_controller("ideal", _setup())
    assert isinstance(aware, TsaiController) and isinstance(ideal, TsaiController)
    assert aware.config.f1.kind == "hardware_aware" and ideal.config.f1.kind == "ideal"
    # the hardware floor: f3's s_min raised to the arm's slowest joint speed, f1/f2 times the lever arm
    assert aware.config.f3.params.s_min == pytest.approx(0.077)
    assert aware.config.f2.params.s_min == pytest.approx(0.077 * 0.5)
    assert ideal.config.f3.params.s_min == 0.0  # the ideal form has no band to raise


def test_unknown_controller_lists_the_available_ones() -> None:
    with pytest.raises(UnknownController, match=r"unknown controller 'nope'; available: .*hardware_aware.*ideal"):
        controller_class("nope")


def test_an_entry_point_that_is_not_a_controller_is_refused(third_party: str) -> None:
    with pytest.raises(UnknownController, match=r"'not_a_controller' is .*not a control.controllers.Controller"):
        controller_class("not_a_controller")


def test_a_running_output_needs_exactly_one_of_pose_and_joints() -> None:
    with pytest.raises(ValueError, match="exactly one of pose and joints"):
        ControllerOutput("hold", "running", "X")
    with pytest.raises(ValueError, match="exactly one of pose and joints"):
        ControllerOutput("hold", "running", "X", pose=object(), joints=np.zeros(5))  # type: ignore[arg-type]
    assert ControllerOutput("hold", "done", "DONE").pose is None  # an ended task commands nothing


@pytest.mark.timeout(60)
def test_a_third_party_controller_drives_the_emulated_bench(third_party: str, tmp_path: Path) -> None:
    assert third_party in available_controllers()
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(f'[scenario]\ntasks = ["red_sphere"]\ncontroller = "{third_party}"\n')
    out = tmp_path / "hold.mcap"
    result = run_bench(load_bench(), load_scenario(scenario), out)
    summary = result.summary()
    # the ready-pose approach (100 + 10 periods), then five periods of the controller's own commands
    assert summary["periods"] == 115 and summary["controller"] == third_party, summary
    assert summary["object_states"] == {"red_sphere": "DONE"} and summary["objects_placed"] == 0
    assert not summary["faults"] and not summary["success"]  # nothing was placed
    rec = read_recording(out)
    rows = [tuple(m.message.data) for m in rec.messages["/controller/hold"]]
    assert [r[0] for r in rows] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert [r[1] >= 0 for r in rows] == [False, False, True, False, False, False]  # detections only when asked
    measured = [tuple(m.message.position) for m in rec.messages["/joints/measured"]]
    assert measured[-1] == measured[-5]  # held still: joints = planned


def test_an_unknown_controller_in_the_scenario_is_one_line_and_exit_2(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    scenario = tmp_path / "bad.toml"
    scenario.write_text('[scenario]\ncontroller = "nope"\n')
    assert main(["run", str(scenario), "--out", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "scenario.controller" in err[0] and "nope" in err[0], err
