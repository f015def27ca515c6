"""`scan_dynamixel` and `run_dynamixel_conformance` against the emulated Dynamixel bus."""

from __future__ import annotations

import io
import json
from collections.abc import Iterator

import pytest
from dynamixel_sdk import Protocol2PacketHandler

from drivers import DeviceDisconnected
from hil.tools.dynamixel import (
    CHECK_NAMES,
    ScanHit,
    dynamixel_conformance,
    print_scan,
    run_dynamixel_conformance,
    scan_dynamixel,
)
from sim_backends.dynamixel import DynamixelBusEmulator, ServoSpec


@pytest.fixture
def emulator() -> Iterator[DynamixelBusEmulator]:
    with DynamixelBusEmulator([ServoSpec(i) for i in (1, 2, 3)], mode="lockstep") as emu:
        yield emu


@pytest.fixture
def sent(monkeypatch: pytest.MonkeyPatch) -> list[bytes]:
    """Every instruction packet the SDK sends (its txPacket fills header and CRC in place)."""
    packets: list[bytes] = []
    real = Protocol2PacketHandler.txPacket

    def spy(self: Protocol2PacketHandler, port: object, txpacket: list[int]) -> int:
        result = real(self, port, txpacket)
        length = txpacket[5] | txpacket[6] << 8
        packets.append(bytes(txpacket[: 7 + length]))
        return result

    monkeypatch.setattr(Protocol2PacketHandler, "txPacket", spy)
    return packets


def _writes_torque_on(packet: bytes) -> bool:
    inst, params = packet[7], packet[8:-2]
    if inst == 0x03:  # WRITE address, data...
        address = params[0] | params[1] << 8
        return address <= 64 < address + len(params) - 2 and params[2 + 64 - address] != 0
    if inst == 0x83:  # SYNC_WRITE address, length, (id, data)*
        address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
        if address <= 64 < address + length:
            return any(params[i + 1 + 64 - address] for i in range(4, len(params), 1 + length))
    return False


def test_scan_finds_each_servo_at_its_own_baud_rate() -> None:
    specs = [ServoSpec(1), ServoSpec(2), ServoSpec(7, baudrate=1)]  # id 7 at 57600 (index 1)
    with DynamixelBusEmulator(specs, mode="lockstep") as emu:
        hits = scan_dynamixel(emu.device_path, (57600, 115200, 1_000_000), wait_s=0.05)
    assert hits == [ScanHit(57600, 7, 1020, "XM430-W350", 52), ScanHit(1_000_000, 1, 1020, "XM430-W350", 52),
                    ScanHit(1_000_000, 2, 1020, "XM430-W350", 52)]
    out = io.StringIO()
    print_scan(hits, out)
    assert out.getvalue().splitlines() == [
        "dynamixel servos (3):",
        "  57600 bit/s  id 7  model 1020 (XM430-W350)  firmware 52",
        "  1000000 bit/s  id 1  model 1020 (XM430-W350)  firmware 52",
        "  1000000 bit/s  id 2  model 1020 (XM430-W350)  firmware 52",
    ]


def test_scan_of_a_missing_port_is_disconnected() -> None:
    with pytest.raises(DeviceDisconnected, match="ttyDOES-NOT-EXIST"):
        scan_dynamixel("/dev/ttyDOES-NOT-EXIST", wait_s=0.01)


def test_conformance_passes_on_a_conforming_bus_and_never_energises(emulator: DynamixelBusEmulator,
                                                                    sent: list[bytes]) -> None:
    shafts = [emulator.servo(i).shaft for i in (1, 2, 3)]
    out = io.StringIO()
    assert run_dynamixel_conformance(emulator.device_path, 1_000_000, None, False, out) == 0
    lines = out.getvalue().splitlines()
    assert [line.split()[1].rstrip(":") for line in lines[:-1]] == list(CHECK_NAMES)
    assert all(line.startswith("PASS ") for line in lines[:-1]), lines
    assert lines[-1] == f"{len(CHECK_NAMES)} passed, 0 failed"
    assert "answered with status error crc" in out.getvalue()
    assert sent and not any(_writes_torque_on(p) for p in sent)
    assert not any(emulator.servo(i).torque for i in (1, 2, 3))
    assert [emulator.servo(i).shaft for i in (1, 2, 3)] == shafts
    # what it wrote it put back
    assert all(emulator.servo(i).value("LED") == 0 for i in (1, 2, 3))
    servo = emulator.servo(1)
    assert servo.value("Goal PWM") == servo.value("PWM Limit") and servo.value("Goal Current") == 1193


def test_conformance_json_is_one_object_per_check(emulator: DynamixelBusEmulator) -> None:
    out = io.StringIO()
    assert run_dynamixel_conformance(emulator.device_path, 1_000_000, [1, 2], True, out) == 0
    objects = [json.loads(line) for line in out.getvalue().splitlines()]
    assert [o["check"] for o in objects[:-1]] == list(CHECK_NAMES)
    assert all(o["passed"] is True and o["detail"] for o in objects[:-1])
    assert objects[-1] == {"passed": len(CHECK_NAMES), "failed": 0}


def test_conformance_refuses_to_write_with_torque_on(emulator: DynamixelBusEmulator, sent: list[bytes]) -> None:
    with emulator.lock:
        emulator.servo(2).poke("Torque Enable", 1)
    results = {r.name: r for r in dynamixel_conformance(emulator.device_path, 1_000_000, [1, 2, 3])}
    assert not results["torque_off"].passed and "Torque Enable is 1 on id 2" in results["torque_off"].detail
    for name in ("status_return_level", "bad_crc", "read_only_access", "data_limit", "status_stuffing"):
        assert not results[name].passed and results[name].detail.startswith("skipped: torque is on for id 2")
    assert results["ping_model"].passed and results["sync_read"].passed
    assert not any(_writes_torque_on(p) for p in sent)
    assert not any(p[7] == 0x03 and p[4] == 2 for p in sent)  # nothing at all written to the torqued servo


def test_conformance_fails_a_non_conforming_servo(emulator: DynamixelBusEmulator) -> None:
    with emulator.lock:
        emulator.servo(3).poke("Status Return Level", 1)  # writes get no status
    out = io.StringIO()
    assert run_dynamixel_conformance(emulator.device_path, 1_000_000, [1, 2, 3], False, out) == 1
    text = out.getvalue()
    assert "FAIL status_return_level: id 3: Status Return Level is 1; the driver needs 2" in text
    assert text.splitlines()[-1] == f"{len(CHECK_NAMES) - 1} passed, 1 failed"


def test_conformance_with_no_servo_fails_every_check() -> None:
    with DynamixelBusEmulator([ServoSpec(1, baudrate=1)], mode="lockstep") as emu:  # only at 57600
        results = dynamixel_conformance(emu.device_path, 1_000_000)
    assert [r.name for r in results] == list(CHECK_NAMES) and not any(r.passed for r in results)
    assert results[0].detail == "no servo answered a broadcast PING"


def test_conformance_of_a_missing_id_fails_ping(emulator: DynamixelBusEmulator) -> None:
    results = dynamixel_conformance(emulator.device_path, 1_000_000, [1, 9])
    assert not results[0].passed and "id 9: servo id 9 did not answer PING" in results[0].detail
    assert all(r.detail == "skipped: PING failed" for r in results[1:])


def test_conformance_of_a_missing_port_is_disconnected() -> None:
    with pytest.raises(DeviceDisconnected, match="ttyDOES-NOT-EXIST"):
        run_dynamixel_conformance("/dev/ttyDOES-NOT-EXIST", 1_000_000, [1], False, io.StringIO())
