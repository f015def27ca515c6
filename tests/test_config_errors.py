"""Every configuration problem is one line: `<file>: <dotted.key>: expected <what>, got <value!r>`.

Per file kind (the bench file's [bench] sections with the cameras, its [arm] table, the pulse
card's and the Dynamixel bench's [driver] tables, the scenario file, the work-cell file): a wrong
type, a value out of range, an unknown key, a missing required key (where the kind has one), a
bool where a number goes, and a broken cross-field rule. A [driver] problem is the driver's
`ConfigError(where, cause)`, so its line names the table ("<driver> driver for [driver]") too.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
import tomlkit

from drivers import ConfigError
from drivers.dynamixel import DynamixelConfig
from hil.cli import main
from hil.run.config import ConfigFileError, load_bench, load_scenario
from hil.run.config_files import builtin_config
from sim_backends.workcell import WorkCellError, default_workcell, dump_workcell, load_workcell

_DELETE = object()
PULSE, DYNAMIXEL = "pulse_card_5dof.toml", "dynamixel_5dof.toml"


def _edit(text: str, edits: dict[str, Any]) -> str:
    """TOML `text` with each dotted key ("bench.cameras.overhead.fx", "driver.joints.0.lower") set, or removed."""
    doc = tomlkit.parse(text)
    for dotted, value in edits.items():
        *path, key = dotted.split(".")
        table: Any = doc
        for part in path:
            table = table[int(part)] if part.isdigit() else table[part]
        if value is _DELETE:
            del table[key]
        else:
            table[key] = value
    return tomlkit.dumps(doc)


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _assert_line(message: str, where: str, key: str, expected: str, got: str) -> None:
    """`message` is one line naming `where` and `key`, with what was expected and what it got (regexes)."""
    assert "\n" not in message, message
    pattern = rf"{re.escape(where)}: {re.escape(key)}: expected {expected}, got {got}"
    assert re.fullmatch(pattern, message), f"{message!r} !~ {pattern!r}"


# --- the bench file's [bench] sections and cameras ----------------------------------------------

@pytest.mark.parametrize(("edits", "key", "expected", "got"), [
    ({"bench.period_s": "fast"}, "bench.period_s", "a number", "'fast'"),
    ({"bench.cameras.overhead.width": "wide"}, "bench.cameras.overhead.width", "an integer", "'wide'"),
    ({"bench.cameras.overhead.width": 8}, "bench.cameras.overhead.width", "a value >= 16", "8"),
    ({"bench.cameras.gripper.latency_s": 2.0}, "bench.cameras.gripper.latency_s", r"a value <= 1\.0", r"2\.0"),
    ({"bench.period_s": 0}, "bench.period_s", r"a value > 0\.0", "0"),
    ({"bench.hold_cpu_wakeup": "yes"}, "bench.hold_cpu_wakeup", "true or false", "'yes'"),
    ({"bench.kind": "virtual"}, "bench.kind", "'emulated' or 'physical'", "'virtual'"),
    ({"bench.cameras.overhead.distortion": [0.0] * 6}, "bench.cameras.overhead.distortion",
     "a list of at most 5 items", r"\[0\.0, 0\.0, 0\.0, 0\.0, 0\.0, 0\.0\]"),
    ({"bench.cameras.overhead.emulated_above": [0.25]}, "bench.cameras.overhead.emulated_above",
     "a list of at least 2 items", r"\[0\.25\]"),
    ({"bench.cameras.overhead.lens": 3}, "bench.cameras.overhead.lens", "one of cx, cy, distortion, .*",
     "unknown key 'lens'"),
    ({"bench.limits.speed": 1.0}, "bench.limits.speed", "one of max_joint_step, table_margin", "unknown key 'speed'"),
    ({"wheels": {"n": 4}}, "wheels", "one of arm, bench, driver", "unknown key 'wheels'"),
    ({"driver": _DELETE}, "driver", r"a value \(the key is required\)", "nothing"),
    ({"bench": 3}, "bench", "a table", "3"),
    ({"bench.cameras.stale_after_s": True}, "bench.cameras.stale_after_s", "a number", "True"),
    ({"bench.cameras.record_every": True}, "bench.cameras.record_every", "an integer", "True"),
    ({"bench.cameras.overhead.source": True}, "bench.cameras.overhead.source", "a device index, path or URL",
     "True"),
    ({"bench.cameras.overhead.cx": 640.0}, "bench.cameras.overhead.cx",
     r"a principal point inside the 640x480 image, 0 <= cx < 640", r"640\.0"),
    ({"bench.cameras.gripper.height": 240}, "bench.cameras.gripper.cy",
     r"a principal point inside the 640x240 image, 0 <= cy < 240", r"240\.0"),
    ({"bench.cameras.gripper.reference_pixel": [700.0, 10.0]}, "bench.cameras.gripper.reference_pixel",
     r"a pixel \[u, v\] inside the 640x480 image", r"\[700\.0, 10\.0\]"),
    ({"bench.kind": "physical", "bench.clock": "realtime"}, "bench.device",
     'a device string on a physical bench, e.g. "/dev/ttyUSB0"', "''"),
    ({"bench.kind": "physical", "bench.device": "/dev/ttyUSB0"}, "bench.clock",
     r'"realtime" on a physical bench \(it runs on the wall clock\)', "'lockstep'"),
    ({"bench.cameras.gripper.source": "/dev/video0"}, "bench.cameras.gripper.source",
     r"an empty source \(an emulated bench renders its cameras\)", "'/dev/video0'"),
    ({"bench.kind": "physical", "bench.device": "/dev/ttyUSB0", "bench.clock": "realtime",
      "bench.cameras.overhead.source": 0}, "bench.cameras.gripper.source",
     "the camera's device index, path or URL on a physical bench, .*", "''"),
    ({"bench.cameras.gripper.distortion": [0.1, 0.0, 0.01]}, "bench.cameras.gripper.distortion",
     r"k1 and k2 only, .*", r"\[0\.1, 0\.0, 0\.01\]"),
])
def test_bench_section_errors(tmp_path: Path, edits: dict[str, Any], key: str, expected: str, got: str) -> None:
    path = _write(tmp_path, "bench.toml", _edit(builtin_config(PULSE).read_text(), edits))
    with pytest.raises(ConfigFileError) as info:
        load_bench(path)
    _assert_line(str(info.value), str(path), key, expected, got)


# --- the [arm] table (no key of it is required) -----------------------------------------------

@pytest.mark.parametrize(("edits", "key", "expected", "got"), [
    ({"arm.d1": "tall"}, "arm.d1", "a number", "'tall'"),
    ({"arm.model": 5}, "arm.model", "a string", "5"),
    ({"arm.a1": 0}, "arm.a1", r"a value > 0(\.0)?", "0"),
    ({"arm.a2": -0.18}, "arm.a2", r"a value > 0(\.0)?", r"-0\.18"),
    ({"arm.d7": 0.1}, "arm.d7", "one of a1, a2, d1, d2", "unknown key 'd7'"),
    ({"arm.d2": True}, "arm.d2", "a number", "True"),
    ({"arm": "tsai"}, "arm", "a table", "'tsai'"),
    ({"arm.model": "scara"}, "arm.model", r"a known arm model \(tsai_5dof, hiwin_ra605\)", "'scara'"),
])
def test_arm_table_errors(tmp_path: Path, edits: dict[str, Any], key: str, expected: str, got: str) -> None:
    path = _write(tmp_path, "bench.toml", _edit(builtin_config(DYNAMIXEL).read_text(), edits))
    with pytest.raises(ConfigFileError) as info:
        load_bench(path)
    _assert_line(str(info.value), str(path), key, expected, got)


def test_arm_model_must_fit_the_driver(tmp_path: Path) -> None:
    """Cross-table rule: tsai_5dof needs the driver's 5 joints."""
    doc = tomlkit.parse(builtin_config(PULSE).read_text())
    doc["driver"]["joints"].pop()  # type: ignore[union-attr]
    path = _write(tmp_path, "four.toml", tomlkit.dumps(doc))
    with pytest.raises(ConfigFileError) as info:
        load_bench(path)
    _assert_line(str(info.value), str(path), "arm.model",
                 r"an arm model for the driver's 4 joints \(tsai_5dof has 5\)", "'tsai_5dof'")


# --- the pulse card's [driver] table ------------------------------------------------------------

@pytest.mark.parametrize(("edits", "key", "expected", "got"), [
    ({"driver.baudrate": "fast"}, "baudrate", "an integer", "'fast'"),
    ({"driver.joints.0.name": 7}, "joints[0].name", "a string", "7"),
    ({"driver.retries": 21}, "retries", "a value <= 20", "21"),
    ({"driver.reply_timeout": 0.0}, "reply_timeout", r"a value >= 0\.001", r"0\.0"),
    ({"driver.joints.0.microsteps": 3}, "joints[0].microsteps", "a power of two", "3"),
    ({"driver.joints.0.gear": 2}, "joints[0].gear", "one of .*gear_ratio.*", "unknown key 'gear'"),
    ({"driver.gripper.jaw": 1.0}, "gripper.jaw", "one of closed, .*, open, .*", "unknown key 'jaw'"),
    ({"driver.joints.0.lower": _DELETE}, "joints[0].lower", r"a value \(the key is required\)", "nothing"),
    ({"driver.gripper.open": _DELETE}, "gripper.open", r"a value \(the key is required\)", "nothing"),
    ({"driver.joints.1.max_velocity": True}, "joints[1].max_velocity", "a number", "True"),
    ({"driver.retries": False}, "retries", "an integer", "False"),
    ({"driver.joints.0.gear_ratio": [1, 0]}, "joints[0].gear_ratio", r"a positive number or \[num, den\]",
     r"\[1, 0\]"),
    ({"driver.joints.2.lower": 3.0}, "joints[2].lower", r"a value below upper \(2\.356\)", r"3\.0"),
    ({"driver.joints.2.home": 3.0}, "joints[2].home", r"a value within \[lower, upper\] = \[-2\.356, 2\.356\]",
     r"3\.0"),
    ({"driver.joints.0.min_velocity": 2.0}, "joints[0].min_velocity", r"a value <= max_velocity \(1\.0\)", r"2\.0"),
    ({"driver.joints.1.name": "base"}, "joints[1].name", "a name no other joint has", "'base'"),
    ({"driver.gripper.closed": 0.0}, "gripper.closed", r"a value other than open \(0\.0\)", r"0\.0"),
])
def test_pulse_card_driver_table_errors(tmp_path: Path, edits: dict[str, Any], key: str, expected: str,
                                        got: str) -> None:
    path = _write(tmp_path, "bench.toml", _edit(builtin_config(PULSE).read_text(), edits))
    with pytest.raises(ConfigFileError) as info:
        load_bench(path)
    _assert_line(str(info.value), f"{path}: pulse_card driver for [driver]", key, expected, got)


# --- the Dynamixel bench's [driver] table (hil/configs/dynamixel_5dof.toml) ----------------------

@pytest.mark.parametrize(("edits", "key", "expected", "got"), [
    ({"driver.joints.0.model": 430}, "joints[0].model", "a string", "430"),
    ({"driver.fast_sync_read": "yes"}, "fast_sync_read", "true or false", "'yes'"),
    ({"driver.joints.0.id": 253}, "joints[0].id", "a value <= 252", "253"),
    ({"driver.latency_timer": 0.5}, "latency_timer", r"a value <= 0\.1", r"0\.5"),
    ({"driver.baudrate": 250_000}, "baudrate", r"a Dynamixel baud rate \(9600, 57600, .*\)", "250000"),
    ({"driver.gripper.squeeze": 1.0}, "gripper.squeeze", "one of closed, .*", "unknown key 'squeeze'"),
    ({"driver.baud": 1}, "baud", "one of baudrate, driver, .*", "unknown key 'baud'"),
    ({"driver.gripper.grasp_current": _DELETE}, "gripper.grasp_current", r"a value \(the key is required\)",
     "nothing"),
    ({"driver.joints.3.id": _DELETE}, "joints[3].id", r"a value \(the key is required\)", "nothing"),
    ({"driver.latency_timer": True}, "latency_timer", "a number", "True"),
    ({"driver.joints.0.id": True}, "joints[0].id", "an integer", "True"),
    ({"driver.joints.4.id": 6}, "gripper.id", "an ID no other servo on the bus has", "6"),
    ({"driver.gripper.current_limit": 0.1}, "gripper.grasp_current", r"a current <= current_limit \(0\.1 A\)",
     r"0\.3"),
    ({"driver.joints.0.max_velocity": 30.0}, "joints[0].max_velocity",
     r"1\.\.1023 counts of 0\.229 rpm \(.*; this is 1251\)", r"30\.0"),
    ({"driver.watchdog": 0.01}, "watchdog", r"0 \(off\) or at least the Bus Watchdog's 0\.02 s unit", r"0\.01"),
])
def test_dynamixel_driver_table_errors(tmp_path: Path, edits: dict[str, Any], key: str, expected: str,
                                       got: str) -> None:
    path = _write(tmp_path, "bench.toml", _edit(builtin_config(DYNAMIXEL).read_text(), edits))
    with pytest.raises(ConfigFileError) as info:
        load_bench(path)
    _assert_line(str(info.value), f"{path}: dynamixel driver for [driver]", key, expected, got)
    entry = tomlkit.parse(path.read_text()).unwrap()["driver"]
    with pytest.raises(ConfigError) as direct:  # the same line from the driver's own config, its table named
        DynamixelConfig.from_mapping(entry, "bench.toml [driver]")
    _assert_line(str(direct.value), "bench.toml [driver]", key, expected, got)


# --- the scenario file (no key of it is required) ---------------------------------------------

@pytest.mark.parametrize(("edits", "key", "expected", "got"), [
    ({"scenario.seed": "zero"}, "scenario.seed", "an integer", "'zero'"),
    ({"scenario.tasks": ["red_sphere", 1]}, "scenario.tasks[1]", "a string", "1"),
    ({"scenario.tasks": "red_sphere"}, "scenario.tasks", "a list", "'red_sphere'"),
    ({"scenario.max_periods": 0}, "scenario.max_periods", "a value >= 1", "0"),
    ({"scenario.speed": 2}, "scenario.speed",
     "one of controller, job, max_periods, seed, state_timeout_periods, tasks, workcell", "unknown key 'speed'"),
    ({"extra": {"a": 1}}, "extra", "one of controller, faults, scenario, servo, success", "unknown key 'extra'"),
    ({"success.min_placed": True}, "success.min_placed", "an integer", "True"),
    ({"scenario.state_timeout_periods": 1.5}, "scenario.state_timeout_periods", "an integer", r"1\.5"),
    ({"scenario.controller": "fast"}, "scenario.controller", "one of cmac, fcmac_ts, hardware_aware, ibvs, ideal",
     "'fast'"),
    ({"scenario.workcell": "nope.toml"}, "scenario.workcell",
     r'"default", "random", "pan", "pan_interference" or a work-cell file \(there is no .*nope\.toml\)', "'nope.toml'"),
])
def test_scenario_errors(tmp_path: Path, edits: dict[str, Any], key: str, expected: str, got: str) -> None:
    path = _write(tmp_path, "scenario.toml", _edit(builtin_config("pick_place_default.toml").read_text(), edits))
    with pytest.raises(ConfigFileError) as info:
        load_scenario(path)
    _assert_line(str(info.value), str(path), key, expected, got)


# --- the work-cell file -----------------------------------------------------------------------

@pytest.mark.parametrize(("edits", "key", "expected", "got"), [
    ({"objects.0.size": "big"}, "objects[0].size", "a number", "'big'"),
    ({"boxes.0.position": "here"}, "boxes[0].position", "a list", "'here'"),
    ({"markers.0.id": 50}, "markers[0].id", "a value <= 49", "50"),
    ({"objects.0.size": 0.0}, "objects[0].size", r"a value > 0(\.0)?", r"0\.0"),
    ({"objects.0.kind": "pyramid"}, "objects[0].kind", "'sphere' or 'cube'", "'pyramid'"),
    ({"table.colour": "mauve"}, "table.colour", r"a colour of the palette \(red, .*\)", "'mauve'"),
    ({"boxes.0.hieght": 0.3}, "boxes[0].hieght", "a known key", "unknown key 'hieght'"),
    ({"shelf": {"a": 1}}, "shelf", "a known key", "unknown key 'shelf'"),
    ({"objects.0.colour": _DELETE}, "objects[0].colour", r"a value \(the key is required\)", "nothing"),
    ({"markers.1.position": _DELETE}, "markers[1].position", r"a value \(the key is required\)", "nothing"),
    ({"objects.0.yaw": True}, "objects[0].yaw", "a number", "True"),
    ({"boxes.1.height": 0.2}, "boxes[1].height", r"a box top at or above the inclined face \(0\.240\.\.0\.300 m\)",
     r"0\.2"),
    ({"objects.1.name": "red_sphere"}, "objects[1].name", "a name no other object, box or target has",
     "'red_sphere'"),
    ({"markers.2.id": 0}, "markers[2].id", "an id no other marker has", "0"),
])
def test_workcell_errors(tmp_path: Path, edits: dict[str, Any], key: str, expected: str, got: str) -> None:
    path = _write(tmp_path, "cell.toml", _edit(dump_workcell(default_workcell()), edits))
    with pytest.raises(WorkCellError) as info:
        load_workcell(path)
    _assert_line(str(info.value), str(path), key, expected, got)


# --- the command line: exit code 2 and the one line on stderr ----------------------------------

def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    code = main(argv)
    return code, capsys.readouterr().err.strip().splitlines()


def test_hil_run_with_a_bad_bench_file_exits_2_with_one_line(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.mcap"
    for name, edits, key in (("pulse", {"bench.cameras.overhead.fx": True}, "bench.cameras.overhead.fx"),
                             ("dxl", {"driver.joints.1.id": 1}, "joints[1].id")):
        base = builtin_config(DYNAMIXEL if name == "dxl" else PULSE).read_text()
        bad = _write(tmp_path, f"{name}.toml", _edit(base, edits))
        code, err = _run(["run", "--bench", str(bad), "--out", str(out)], capsys)
        assert code == 2 and len(err) == 1, err
        assert err[0].startswith(f"hil run: {bad}: ") and f"{key}: expected " in err[0], err
        assert not out.exists()  # refused before anything started


def test_hil_run_with_a_bad_scenario_exits_2_with_one_line(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.mcap"
    bad = _write(tmp_path, "bad_scenario.toml", '[scenario]\ncontroller = "fast"\n')
    code, err = _run(["run", str(bad), "--out", str(out)], capsys)
    assert code == 2 and err == [f"hil run: {bad}: scenario.controller: expected one of cmac, fcmac_ts, "
                                 "hardware_aware, ibvs, ideal, got 'fast'"], err
    cell = _write(tmp_path, "cell.toml", _edit(dump_workcell(default_workcell()), {"boxes.0.incline": "steep"}))
    with_cell = _write(tmp_path, "with_cell.toml", f'[scenario]\nworkcell = "{cell.name}"\n')
    code, err = _run(["run", str(with_cell), "--out", str(out)], capsys)  # its work cell is checked up front
    assert code == 2 and err == [f"hil run: {cell}: boxes[0].incline: expected a number, got 'steep'"], err
    assert not out.exists()


def test_a_built_in_bench_or_scenario_is_found_by_its_name_from_any_directory(tmp_path: Path,
                                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """`--bench dynamixel_5dof.toml` works outside the repository; a file of that name here wins; a name that is
    neither stays a missing file."""
    from hil.run.config_files import BenchConfigError

    monkeypatch.chdir(tmp_path)
    assert load_bench("dynamixel_5dof.toml").path == builtin_config("dynamixel_5dof.toml")
    assert load_scenario("pick_place_default.toml") == load_scenario(None)
    local = tmp_path / "dynamixel_5dof.toml"
    local.write_text(builtin_config("pulse_card_5dof.toml").read_text())
    assert load_bench("dynamixel_5dof.toml").path == Path("dynamixel_5dof.toml")
    with pytest.raises(BenchConfigError, match=r"no_such_bench\.toml: no such file"):
        load_bench("no_such_bench.toml")
