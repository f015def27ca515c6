"""Dynamixel bench tools: find servos on a port (`scan_dynamixel`), check a real bus (`run_dynamixel_conformance`).

`hil devices --scan-dynamixel PORT` and `hil conformance dynamixel DEVICE` call these. Both talk
Protocol 2.0 through dynamixel-sdk on the driver's `DynamixelBus` (so a device path or any
pyserial URL works, with the same bounded reply deadlines as the driver).

The conformance checks never energise a motor: they never write Torque Enable (the servos must
already be torque-off, which the first check verifies; with torque on the writing checks are
skipped as failures rather than risk motion). They only PING, READ, and WRITE RAM items that
move nothing while the torque is off (LED, Goal PWM/Current/Position, each restored), write an
EEPROM item its own value (EEPROM is writable with torque off), and send packets a servo must
refuse (a bad CRC, an undefined instruction, a read-only item, a value beyond its limit).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TextIO

import serial
from dynamixel_sdk.robotis_def import COMM_RX_TIMEOUT, COMM_SUCCESS, INST_STATUS

from drivers.dynamixel.bus import BlockRead, DynamixelBus, ServoStatusError
from drivers.dynamixel.control_table import (
    BAUD_RATES,
    MODEL_NAMES,
    MODELS,
    STATUS_RETURN_ALL,
    XM430_ITEMS,
    Item,
    status_error_name,
)
from drivers.dynamixel.driver import STATE_LENGTH, STATE_START
from drivers.errors import DeviceDisconnected, DriverError
from hil.tools.pulse_card_conformance import CheckResult, print_results

SCAN_BAUDRATES: tuple[int, ...] = (57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 9600)
"""The common Dynamixel baud rates, most likely first (57600 is the factory default)."""
UNDEFINED_INSTRUCTION = 0x7E
"""An instruction number Protocol 2.0 does not define."""
_LATENCY_TIMER_MS = 16.0


@dataclass(frozen=True)
class ScanHit:
    """One servo found by `scan_dynamixel`."""

    baudrate: int
    id: int
    model_number: int
    model_name: str
    firmware: int


def scan_dynamixel(port: str, baudrates: Sequence[int] = SCAN_BAUDRATES, *,
                   wait_s: float | None = None, latency_timer_ms: float = _LATENCY_TIMER_MS) -> list[ScanHit]:
    """Broadcast PING (the SDK's `broadcastPing`) at each baud rate; every servo that answers.

    `wait_s` caps the wait at each rate (the SDK waits for 252 servos: about 0.8 s at 1 Mbps, 4.5 s
    at 9600). Raises DeviceDisconnected if the port cannot be opened.
    """
    hits: list[ScanHit] = []
    bus = DynamixelBus(port, baudrates[0] if baudrates else 1_000_000, latency_timer_ms=latency_timer_ms,
                       broadcast_timeout_ms=None if wait_s is None else wait_s * 1000.0)
    try:
        for baudrate in baudrates:
            bus.port.setBaudRate(baudrate)
            for dxl_id, (number, firmware) in sorted(bus.broadcast_ping().items()):
                hits.append(ScanHit(baudrate, dxl_id, number, MODEL_NAMES.get(number, "unknown"), firmware))
    finally:
        bus.close()
    return hits


def print_scan(hits: Sequence[ScanHit], out: TextIO | None = None) -> None:
    """One line per servo: `1000000 bit/s  id 1  model 1020 (XM430-W350)  firmware 52`."""
    out = sys.stdout if out is None else out
    print(f"dynamixel servos ({len(hits)}):", file=out)
    for h in hits:
        print(f"  {h.baudrate} bit/s  id {h.id}  model {h.model_number} ({h.model_name})  firmware {h.firmware}",
              file=out)


# --- conformance ----------------------------------------------------------------------------------
class _Failed(Exception):
    """The bus did not conform; the message is the detail."""


#: Items the driver reads or writes, checked to read back with their size and range.
DRIVER_ITEMS: tuple[str, ...] = (
    "Model Number", "Firmware Version", "ID", "Baud Rate", "Return Delay Time", "Drive Mode", "Operating Mode",
    "Homing Offset", "Moving Threshold", "Current Limit", "Velocity Limit", "Max Position Limit",
    "Min Position Limit", "Shutdown", "Torque Enable", "Status Return Level", "Hardware Error Status",
    "Bus Watchdog", "Goal Current", "Profile Acceleration", "Profile Velocity", "Goal Position", "Realtime Tick",
    "Moving", "Moving Status", "Present Current", "Present Velocity", "Present Position",
)


class _Session:
    """The bus under test, the servos found, and raw packet helpers with bounded deadlines."""

    def __init__(self, bus: DynamixelBus, ids: Sequence[int], baudrate: int) -> None:
        self.bus = bus
        self.ids = tuple(ids)
        self.baudrate = baudrate
        self.firmware: dict[int, int] = {}
        self.torque_on: list[int] = []

    def item(self, name: str) -> Item:
        return XM430_ITEMS[name]

    def read(self, dxl_id: int, name: str) -> int:
        return self.bus.read_item(dxl_id, self.item(name))

    def raw_packet(self, dxl_id: int, instruction: int, params: Sequence[int], *, bad_crc: bool = False) -> bytes:
        body = [0xFF, 0xFF, 0xFD, 0x00, dxl_id, 0, 0, instruction, *params]
        length = len(body) - 7 + 2
        body[5], body[6] = length & 0xFF, length >> 8
        crc = self.bus.ph.updateCRC(0, body, len(body))
        if bad_crc:
            crc ^= 0x5A5A
        return bytes([*body, crc & 0xFF, crc >> 8])

    def exchange(self, packet: bytes, reply_bytes: int = 11) -> tuple[int, list[int] | None]:
        """Send raw bytes; the SDK's receive of one status packet (result, packet)."""
        port = self.bus.port
        try:
            port.clearPort()
            port.writePort(packet)
            port.setPacketTimeout(reply_bytes)
            rx, result = self.bus.ph.rxPacket(port, False)
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnected(self.bus.device, f"port failed during the checks ({exc})") from exc
        except (IndexError, ValueError, TypeError):  # the SDK indexed past a malformed reply
            return -1, None
        finally:
            port.is_using = False
        return result, rx

    def raw_reply(self, packet: bytes, reply_bytes: int) -> bytes:
        """Send raw bytes and collect every raw byte that comes back before the reply deadline."""
        port = self.bus.port
        data = b""
        try:
            port.clearPort()
            port.writePort(packet)
            port.setPacketTimeout(reply_bytes)
            while port.remaining_ms() > 0:
                data += port.readPort(256)
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnected(self.bus.device, f"port failed during the checks ({exc})") from exc
        return data

    def expect_error(self, fn: Callable[[], object], code: str) -> str:
        try:
            fn()
        except ServoStatusError as exc:
            if exc.code_name != code:
                raise _Failed(f"status error {exc.code_name}, expected {code}") from None
            return exc.code_name
        raise _Failed(f"accepted; expected status error {code}")

    def require_torque_off(self) -> None:
        if self.torque_on:
            raise _Failed(f"skipped: torque is on for id {', '.join(map(str, self.torque_on))}; these checks need "
                          "Torque Enable = 0 and the checker never changes it")


def _check_ping(s: _Session) -> str:
    parts = []
    for dxl_id in s.ids:
        try:
            number, firmware = s.bus.ping(dxl_id)
        except DriverError as exc:
            raise _Failed(f"id {dxl_id}: {exc.cause}") from None
        if number not in {m.number for m in MODELS.values()}:
            raise _Failed(f"id {dxl_id} is model {number} ({MODEL_NAMES.get(number, 'unknown')}); the driver drives "
                          f"{', '.join(m.name for m in MODELS.values())}")
        s.firmware[dxl_id] = firmware
        parts.append(f"id {dxl_id} {MODEL_NAMES.get(number, number)} v{firmware}")
    return ", ".join(parts)


def _check_torque_off(s: _Session) -> str:
    s.torque_on = [i for i in s.ids if s.read(i, "Torque Enable") != 0]
    if s.torque_on:
        raise _Failed(f"Torque Enable is 1 on id {', '.join(map(str, s.torque_on))}")
    return f"Torque Enable 0 on {len(s.ids)} servo(s)"


def _check_read_items(s: _Session) -> str:
    bus_index = next((k for k, v in BAUD_RATES.items() if v == s.baudrate), None)
    for dxl_id in s.ids:
        for name in DRIVER_ITEMS:
            item = s.item(name)
            try:
                value = s.read(dxl_id, name)
            except DriverError as exc:
                raise _Failed(f"id {dxl_id}: {name}: {exc.cause}") from None
            if item.access == "RW" and name not in ("Goal Current", "Goal Position", "Bus Watchdog") and not (
                    item.low <= value <= item.high):
                raise _Failed(f"id {dxl_id}: {item} reads {value}, outside {item.low}..{item.high}")
        if bus_index is not None and s.read(dxl_id, "Baud Rate") != bus_index:
            raise _Failed(f"id {dxl_id}: Baud Rate (8) is not index {bus_index} ({s.baudrate} bit/s)")
        if s.read(dxl_id, "ID") != dxl_id:
            raise _Failed(f"id {dxl_id}: ID (7) reads another ID")
    return f"{len(DRIVER_ITEMS)} items on {len(s.ids)} servo(s) read with their sizes and ranges"


def _check_status_return_level(s: _Session) -> str:
    s.require_torque_off()
    for dxl_id in s.ids:
        level = s.read(dxl_id, "Status Return Level")
        if level != STATUS_RETURN_ALL:
            raise _Failed(f"id {dxl_id}: Status Return Level is {level}; the driver needs 2 (a status for every "
                          "instruction)")
        led = s.read(dxl_id, "LED")
        s.bus.write_item(dxl_id, s.item("LED"), led)  # answered at level 2 (DeviceTimeout otherwise)
    # a broadcast READ is never answered
    result, _rx = s.exchange(s.raw_packet(0xFE, 2, (65, 0, 1, 0)))
    if result != COMM_RX_TIMEOUT:
        raise _Failed("a broadcast READ was answered")
    return "level 2 on every servo: a WRITE is answered, a broadcast READ is not"


def _check_bad_crc(s: _Session) -> str:
    s.require_torque_off()
    dxl_id = s.ids[0]
    led = s.read(dxl_id, "LED")
    result, rx = s.exchange(s.raw_packet(dxl_id, 3, (65, 0, 1 - led), bad_crc=True))
    if s.read(dxl_id, "LED") != led:
        s.bus.write_item(dxl_id, s.item("LED"), led)
        raise _Failed("a WRITE with a bad CRC was executed (LED changed)")
    if result == COMM_SUCCESS and rx is not None:
        error = rx[8] & 0x7F
        if status_error_name(error) != "crc":
            raise _Failed(f"answered with status error {status_error_name(error) if error else 'none'}, expected crc "
                          "or no answer")
        return "not executed; answered with status error crc (3)"
    return "not executed; not answered"


def _check_unknown_instruction(s: _Session) -> str:
    dxl_id = s.ids[0]
    code = s.expect_error(lambda: s.bus.transact(dxl_id, UNDEFINED_INSTRUCTION, (), "an undefined instruction"),
                          "instruction")
    return f"instruction 0x{UNDEFINED_INSTRUCTION:02X} answered with status error {code} (2)"


def _check_read_only(s: _Session) -> str:
    s.require_torque_off()
    dxl_id = s.ids[0]
    model = s.read(dxl_id, "Model Number")
    s.expect_error(lambda: s.bus.write_item(dxl_id, s.item("Model Number"), model ^ 1), "access")
    position = s.read(dxl_id, "Present Position")
    s.expect_error(lambda: s.bus.write_item(dxl_id, s.item("Present Position"), position), "access")
    if s.read(dxl_id, "Model Number") != model:
        raise _Failed("Model Number changed")
    return "WRITE of Model Number (0) and Present Position (132) answered with status error access (7)"


def _check_data_limit(s: _Session) -> str:
    s.require_torque_off()
    dxl_id = s.ids[0]
    if s.read(dxl_id, "Operating Mode") == 3:
        item, value = s.item("Goal Position"), s.read(dxl_id, "Max Position Limit") + 1
    else:
        item, value = s.item("Goal Current"), s.read(dxl_id, "Current Limit") + 1
    before = s.bus.read_item(dxl_id, item)
    try:
        s.expect_error(lambda: s.bus.write_item(dxl_id, item, value), "data_limit")
    finally:
        if s.bus.read_item(dxl_id, item) != before:  # accepted: put it back before anyone enables torque
            s.bus.write_item(dxl_id, item, before)
    return f"WRITE {item} = {value} (beyond its limit) answered with status error data_limit (6)"


def _check_eeprom_torque_off(s: _Session) -> str:
    s.require_torque_off()
    dxl_id = s.ids[0]
    item = s.item("Return Delay Time")
    value = s.bus.read_item(dxl_id, item)
    s.bus.write_item(dxl_id, item, value)
    if s.bus.read_item(dxl_id, item) != value:
        raise _Failed(f"{item} changed after writing its own value")
    return f"EEPROM {item} written (its own value, {value}) with torque off"


def _check_sync_read(s: _Session) -> str:
    group = BlockRead(s.bus.port, s.bus.ph, STATE_START, STATE_LENGTH, s.ids)
    s.bus.sync_read(group, fast=False)
    for k, dxl_id in enumerate(s.ids):
        present = int.from_bytes(group.data[k][12:16], "little", signed=True)
        direct = s.read(dxl_id, "Present Position")
        if abs(present - direct) > 8:
            raise _Failed(f"id {dxl_id}: Sync Read Present Position {present}, READ {direct}")
    return f"{STATE_LENGTH} bytes at {STATE_START} from {len(s.ids)} servo(s) in one Sync Read"


def _check_fast_sync_read(s: _Session) -> str:
    old = [i for i in s.ids if s.firmware.get(i, 0) < 45]
    if old:
        return f"skipped (optional): firmware below 45 on id {', '.join(map(str, old))}"
    group = BlockRead(s.bus.port, s.bus.ph, STATE_START, STATE_LENGTH, s.ids)
    s.bus.sync_read(group, fast=True)
    return f"one status packet (ID 0xFE) with {len(s.ids)} slot(s)"


def _check_stuffing(s: _Session) -> str:
    s.require_torque_off()
    dxl_id = s.ids[0]
    pwm, current = s.item("Goal PWM"), s.item("Goal Current")
    before = (s.bus.read_item(dxl_id, pwm), s.bus.read_item(dxl_id, current))
    try:
        s.bus.write_item(dxl_id, pwm, -1)  # FF FF
        s.bus.write_item(dxl_id, current, -3)  # FD FF: bytes 100..103 read FF FF FD FF
        raw = s.raw_reply(s.raw_packet(dxl_id, 2, (100, 0, 4, 0)), 16)
        data = s.bus.read(dxl_id, 100, 4)
    finally:
        s.bus.write_item(dxl_id, pwm, before[0])
        s.bus.write_item(dxl_id, current, before[1])
    if data != b"\xff\xff\xfd\xff":
        raise _Failed(f"READ of 100..103 gave {data.hex(' ')} through the SDK, expected ff ff fd ff")
    body = raw[7:] if raw.startswith(b"\xff\xff\xfd\x00") else b""
    if len(raw) < 8 or raw[7] != INST_STATUS or b"\xff\xff\xfd\xfd" not in body:
        raise _Failed(f"status packet not stuffed: {raw.hex(' ')}")
    return "a status packet holding FF FF FD is sent stuffed (FF FF FD FD) and reads back unstuffed"


_CHECKS: tuple[tuple[str, Callable[[_Session], str]], ...] = (
    ("ping_model", _check_ping),
    ("torque_off", _check_torque_off),
    ("read_items", _check_read_items),
    ("status_return_level", _check_status_return_level),
    ("bad_crc", _check_bad_crc),
    ("unknown_instruction", _check_unknown_instruction),
    ("read_only_access", _check_read_only),
    ("data_limit", _check_data_limit),
    ("eeprom_write_torque_off", _check_eeprom_torque_off),
    ("sync_read", _check_sync_read),
    ("fast_sync_read", _check_fast_sync_read),
    ("status_stuffing", _check_stuffing),
)
CHECK_NAMES: tuple[str, ...] = tuple(name for name, _ in _CHECKS)
"""Every check, in the order it runs."""


def dynamixel_conformance(device: str, baudrate: int = 1_000_000, ids: Sequence[int] | None = None, *,
                          latency_timer_ms: float = _LATENCY_TIMER_MS) -> list[CheckResult]:
    """Run every check on `device` at `baudrate` against `ids` (None: whoever answers a broadcast PING).

    Raises DeviceDisconnected if the port cannot be opened or fails mid-run.
    """
    bus = DynamixelBus(device, baudrate, retries=1, latency_timer_ms=latency_timer_ms,
                       broadcast_timeout_ms=200.0)
    bus.open()
    try:
        if ids is None:
            ids = sorted(bus.broadcast_ping())
        results: list[CheckResult] = []
        if not ids:
            return [CheckResult(name, False, "no servo answered a broadcast PING" if k == 0 else "skipped: no servo")
                    for k, name in enumerate(CHECK_NAMES)]
        session = _Session(bus, ids, baudrate)
        for name, check in _CHECKS:
            if results and not results[0].passed:
                results.append(CheckResult(name, False, "skipped: PING failed"))
                continue
            try:
                results.append(CheckResult(name, True, check(session)))
            except _Failed as failed:
                results.append(CheckResult(name, False, str(failed)))
            except DeviceDisconnected:
                raise
            except DriverError as exc:
                results.append(CheckResult(name, False, exc.cause))
            time.sleep(0.002)  # let a late reply land before the next check flushes the line
        return results
    finally:
        bus.close()


def run_dynamixel_conformance(device: str, baudrate: int = 1_000_000, ids: Sequence[int] | None = None,
                              as_json: bool = False, out: TextIO | None = None) -> int:
    """`hil conformance dynamixel DEVICE`: run, print (one line or JSON object per check), 0 if all passed."""
    results = dynamixel_conformance(device, baudrate, ids)
    print_results(results, as_json, out)
    return 0 if all(r.passed for r in results) else 1
