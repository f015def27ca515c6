"""The arm model from the bench file's [arm] table: kinematic family, link lengths, the driver's joints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.cli import main
from hil.run.config import ConfigFileError, load_bench
from hil.run.config_files import builtin_config


def _bench_with_arm(tmp_path: Path, arm: str, base: str = "pulse_card_5dof.toml") -> Path:
    text = builtin_config(base).read_text()
    start, end = text.index("[arm]"), text.index("# --- the bench around the driver")
    path = tmp_path / "bench.toml"
    path.write_text(text[:start] + arm + "\n" + text[end:])
    return path


@pytest.mark.parametrize("base", ["pulse_card_5dof.toml", "dynamixel_5dof.toml", "can_5dof.toml"])
def test_builtin_benches_name_tsai_arm_on_their_drivers_joints(base: str) -> None:
    bench = load_bench(builtin_config(base))
    assert bench.arm.name == "tsai_5dof"
    assert bench.arm.joint_names == ("base", "shoulder", "elbow", "wrist_pitch", "wrist_roll")
    lower = [link.lower for link in bench.arm.dh.links]
    assert lower == [j["lower"] for j in bench.driver["joints"]]  # the driver's limits, not a constant


def test_link_lengths_reach_the_kinematics(tmp_path: Path) -> None:
    taller = load_bench(_bench_with_arm(tmp_path, '[arm]\nmodel = "tsai_5dof"\nd1 = 0.35\n'))
    default = load_bench(builtin_config("pulse_card_5dof.toml"))
    q = np.zeros(5)
    assert taller.arm.tool(q).z == pytest.approx(default.arm.tool(q).z + 0.05, abs=1e-12)
    target = taller.arm.tool(np.array([0.2, 0.3, -0.9, 0.6 - np.pi / 2, 0.1]))  # tool pointing down
    ik = taller.arm.solve(target, np.zeros(5))
    assert ik.ok and ik.q is not None
    assert np.allclose(taller.arm.tool(ik.q).position, target.position, atol=1e-9)
    assert not np.allclose(default.arm.tool(ik.q).position, target.position, atol=1e-3)  # other lengths, elsewhere


def test_no_arm_table_is_tsai_with_default_lengths(tmp_path: Path) -> None:
    bench = load_bench(_bench_with_arm(tmp_path, ""))
    default = load_bench(builtin_config("pulse_card_5dof.toml"))
    q = np.array([0.1, 0.2, -0.3, 0.4, 0.5])
    assert bench.arm.tool(q) == default.arm.tool(q)


@pytest.mark.parametrize(("arm", "message"), [
    ('[arm]\nmodel = "scara"\n',
     r"bench.toml: arm.model: expected a known arm model \(tsai_5dof, hiwin_ra605\), got 'scara'$"),
    ('[arm]\nd1 = -0.3\n', r"bench.toml: arm.d1: expected a value > 0.0, got -0.3$"),
    ('[arm]\nd1 = "tall"\n', r"bench.toml: arm.d1: expected a number, got 'tall'$"),
    ('[arm]\nd7 = 0.1\n', r"bench.toml: arm.d7: expected one of a1, a2, d1, d2, got unknown key 'd7'$"),
])
def test_bad_arm_table_is_one_line_naming_file_and_key(tmp_path: Path, arm: str, message: str,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    path = _bench_with_arm(tmp_path, arm)
    with pytest.raises(ConfigFileError, match=message):
        load_bench(path)
    code = main(["run", "--bench", str(path), "--out", str(tmp_path / "x.mcap")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "bench.toml: arm." in err


def test_a_driver_with_other_than_five_joints_is_refused_for_tsai(tmp_path: Path) -> None:
    text = builtin_config("pulse_card_5dof.toml").read_text()
    start = text.index("[[driver.joints]]\nname = \"wrist_roll\"")
    end = text.index("# The parallel-jaw gripper")
    path = tmp_path / "four.toml"
    path.write_text(text[:start] + text[end:])
    with pytest.raises(ConfigFileError, match=r"four.toml: arm.model: expected an arm model for the driver's 4 joints "
                                              r"\(tsai_5dof has 5\), got 'tsai_5dof'$"):
        load_bench(path)


def test_a_bad_driver_table_is_refused_when_the_bench_file_loads(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(builtin_config("dynamixel_5dof.toml").read_text().replace("id = 3\n", "id = 300\n", 1))
    with pytest.raises(ConfigFileError, match=r"bad.toml: .*\[driver\]: joints\[2\]\.id: expected a value <= 252, "
                                              r"got 300$"):
        load_bench(path)


def _ra605_joints() -> list:
    from control.kinematics import HIWIN_RA605
    from drivers import JointSpec

    return [JointSpec(link.name, link.lower, link.upper, 1e-6, 1.0) for link in HIWIN_RA605.links]


def test_the_ra605_family_is_pans_table_and_solves_tool_down_poses() -> None:
    from control.kinematics import HIWIN_RA605, ToolPose, forward
    from hil.run.arm_model import arm_model

    model = arm_model({"model": "hiwin_ra605", "ready": [0.40, 0.0, 0.30, 0.0]}, _ra605_joints())
    np.testing.assert_allclose(forward(model.dh, np.zeros(6)), forward(HIWIN_RA605, np.zeros(6)), atol=1e-12)
    np.testing.assert_allclose(forward(model.dh, np.zeros(6))[:3, 3], [0.4545, 0.0, 0.755], atol=1e-9)
    q = np.zeros(6)
    for x, y, z, yaw in [(0.40, 0.0, 0.30, 0.0), (0.35, 0.15, 0.10, 0.5), (0.30, -0.20, 0.25, -0.7)]:
        ik = model.solve(ToolPose(x, y, z, yaw), q)
        assert ik.ok, ik.reason
        got = model.tool(ik.q)
        assert np.allclose([got.x, got.y, got.z], [x, y, z], atol=1e-6) and abs(got.yaw - yaw) < 1e-6
        assert abs(got.pitch + np.pi / 2) < 1e-6  # tool pointing down
        q = ik.q
    assert model.ready == ToolPose(0.40, 0.0, 0.30, 0.0)


@pytest.mark.parametrize(("table", "message"), [
    ({"model": "hiwin_ra605", "ready": [2.0, 0.0, 0.3, 0.0]}, r"^arm\.ready: expected a pose the arm reaches"),
    ({"model": "hiwin_ra605", "ready": [0.4, "x", 0.3, 0.0]}, r"^arm\.ready\[1\]: expected a number, got 'x'$"),
    ({"model": "hiwin_ra605", "d4": -0.3}, r"^arm\.d4: expected a value > 0"),
    ({"model": "hiwin_ra605", "d5": 0.1}, r"^arm\.d5: expected one of a1, a2, a3, d1, d4, d6, got unknown key 'd5'$"),
])
def test_a_bad_ra605_table_is_one_line_naming_the_key(table: dict, message: str) -> None:
    from hil.run.arm_model import ArmModelError, arm_model

    with pytest.raises(ArmModelError, match=message):
        arm_model(table, _ra605_joints())


def test_the_ra605_needs_six_joints_and_tsai_five() -> None:
    from hil.run.arm_model import ArmModelError, arm_model

    with pytest.raises(ArmModelError, match=r"arm\.model: expected an arm model for the driver's 5 joints"):
        arm_model({"model": "hiwin_ra605"}, _ra605_joints()[:5])
    with pytest.raises(ArmModelError, match=r"arm\.model: expected an arm model for the driver's 6 joints"):
        arm_model({"model": "tsai_5dof"}, _ra605_joints())


def test_the_ready_pose_comes_from_the_arm_table(tmp_path: Path) -> None:
    from control.kinematics import ToolPose

    bench = load_bench(_bench_with_arm(tmp_path, '[arm]\nmodel = "tsai_5dof"\nready = [0.28, 0.05, 0.25, 0.1]\n'))
    assert bench.arm.ready == ToolPose(0.28, 0.05, 0.25, 0.1)
    assert load_bench().arm.ready == ToolPose(0.30, 0.0, 0.30, 0.0)


def test_the_ra605_bench_file_names_pans_arm_on_six_can_drives() -> None:
    bench = load_bench(builtin_config("can_ra605.toml"))
    assert bench.arm.name == "hiwin_ra605" and bench.arm.joint_names == ("j1", "j2", "j3", "j4", "j5", "j6")
    assert [link.upper for link in bench.arm.dh.links] == [j["upper"] for j in bench.driver["joints"]]
    ik = bench.arm.solve(bench.arm.ready, np.zeros(6))
    assert ik.ok and bench.driver["gripper"]["kind"] == "digital_output"
