"""The CAN bench tools' pieces that need no emulated drive: node lists, device strings, the drive list
of `hil emulate can --nodes`, and the conformance checker against a bus where nobody answers."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from drivers.can_arm.device import parse_device
from drivers.errors import ConfigError, DeviceDisconnected
from hil.cli import arguments, main
from hil.emulated.serve import can_drives, can_entry_on_nodes
from hil.run.config_files import driver_entry, load_toml
from hil.tools.can_conformance import CHECK_NAMES, can_conformance, node_list, open_bus, state_402

BENCH = Path(__file__).parent / "data" / "can_arm_6.toml"


@pytest.mark.parametrize(("text", "ids"), [("1-6", (1, 2, 3, 4, 5, 6)), ("1,3,5", (1, 3, 5)), ("1-3,7", (1, 2, 3, 7)),
                                           ("126", (126,))])
def test_node_ids(text: str, ids: tuple[int, ...]) -> None:
    assert arguments.node_ids(text) == ids


@pytest.mark.parametrize("text", ["0-3", "127", "1,1", "6-1", "a", "", "1-", "1-200"])
def test_bad_node_ids_are_refused(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError):
        arguments.node_ids(text)


def test_node_list_compacts_ranges() -> None:
    assert node_list([5, 1, 2, 3, 9, 10]) == "1-3, 5, 9-10"
    assert state_402(0x0240) == "SWITCH ON DISABLED" and state_402(0x0627) == "OPERATION ENABLED"


def test_the_drivers_device_strings_are_the_ones_conformance_takes() -> None:
    parsed = parse_device("socketcand:127.0.0.1:29536/can0")
    assert (parsed.interface, parsed.host, parsed.port, parsed.channel) == ("socketcand", "127.0.0.1", 29536, "can0")
    with pytest.raises(ConfigError):
        parse_device("can0")


def test_a_socketcand_server_that_is_not_there_is_a_disconnect_at_once() -> None:
    with pytest.raises(DeviceDisconnected, match="no socketcand server"):
        open_bus("socketcand:127.0.0.1:1/can0", 1_000_000)


def test_drives_on_other_node_ids() -> None:
    entry = driver_entry(load_toml(BENCH), BENCH)
    assert can_drives(entry) == [("base", 1), ("shoulder", 2), ("elbow", 3), ("wrist_pitch", 4), ("wrist_roll", 5),
                                 ("gripper", 6)]
    assert can_drives(can_entry_on_nodes(entry, (11, 12, 13, 14, 15, 16))) == [
        ("base", 11), ("shoulder", 12), ("elbow", 13), ("wrist_pitch", 14), ("wrist_roll", 15), ("gripper", 16)]
    assert can_drives(can_entry_on_nodes(entry, (1, 3, 5))) == [("base", 1), ("shoulder", 3), ("elbow", 5)]
    assert can_entry_on_nodes(entry, None) == entry and entry["joints"][0]["node_id"] == 1  # a copy, not changed
    with pytest.raises(ValueError, match="6 drives"):
        can_entry_on_nodes(entry, tuple(range(1, 8)))
    digital = {**entry, "gripper": {"kind": "digital_output", "joint": "wrist_roll", "close_time": 0.4}}
    assert "gripper" in can_entry_on_nodes(digital, (1, 2, 3, 4, 5)) and "gripper" not in can_entry_on_nodes(
        digital, (1, 2, 3))


def test_conformance_on_a_silent_bus_fails_every_check_naming_the_nodes() -> None:
    results = can_conformance("virtual:nobody-here", (1, 2), boot_timeout=0.2)
    assert [r.name for r in results] == list(CHECK_NAMES)
    assert not any(r.passed for r in results)
    assert results[0].detail.startswith("no boot-up from nodes 1-2 within 0.2 s")
    assert all(r.detail == "skipped: no node booted" for r in results[1:])


def test_conformance_cli_bad_input_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["conformance", "can", "can0"]) == 2
    assert "not a CAN device: expected <interface>:<channel>" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exited:
        main(["conformance", "can", "virtual:x", "--nodes", "0-3"])
    assert exited.value.code == 2
    assert main(["conformance", "can", "socketcand:127.0.0.1:1/can0"]) == 1


def test_emulate_can_refuses_a_bench_file_of_another_driver(capsys: pytest.CaptureFixture[str]) -> None:
    from hil.run.config_files import builtin_config

    assert main(["emulate", "can", "--bench", str(builtin_config("dynamixel_5dof.toml"))]) == 2
    assert "needs \"can_arm\"" in capsys.readouterr().err


# --- against `hil emulate can` in another process --------------------------------------------------
@pytest.mark.parametrize("mode", ["realtime", "lockstep"])
def test_conformance_passes_on_hil_emulate_can(mode: str, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("sim_backends.can_drive", reason="the emulated CiA 402 drives (branch h-canemu)")
    from emulated_can import emulate_can

    with emulate_can("--nodes", "1-6", "--mode", mode) as emu:
        code = main(["conformance", "can", emu.device, "--nodes", "1-6", "--json"])
        *checks, totals = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
        again = main(["conformance", "can", emu.device])  # everything was restored: it passes twice, nodes found
        second = capsys.readouterr().out
        exit_code, rest = emu.interrupt()
    assert code == 0, checks
    assert [c["check"] for c in checks] == list(CHECK_NAMES) and all(c["passed"] for c in checks), checks
    assert totals == {"passed": len(CHECK_NAMES), "failed": 0}
    assert again == 0, second
    assert second.splitlines()[0] == "PASS boot_up: nodes 1-6 booted after NMT reset communication"
    assert exit_code == 0, rest


def test_conformance_names_a_missing_node(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("sim_backends.can_drive", reason="the emulated CiA 402 drives (branch h-canemu)")
    from emulated_can import emulate_can

    with emulate_can("--nodes", "1-3", "--mode", "realtime") as emu:
        code = main(["conformance", "can", emu.device, "--nodes", "1-3,7"])
        out = capsys.readouterr().out.splitlines()
        emu.interrupt()
    assert code == 1
    assert out[0].startswith("FAIL boot_up: no boot-up from node 7 within 2 s"), out
    assert all(line.startswith("PASS ") and line.endswith("node 7 skipped (no boot-up)") for line in out[1:-1]), out
    assert out[-1] == f"{len(CHECK_NAMES) - 1} passed, 1 failed"
