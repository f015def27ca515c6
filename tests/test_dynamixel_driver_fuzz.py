"""Fuzz: 100,000 random and mutated status packets into the Dynamixel driver's reply path.

Two phases, both seeded: (A) status packets written into a pyserial `loop://` port under the
URL PortHandler and taken by the bus's receive halves (Sync Read, Fast Sync Read); (B) the whole
driver (`read()`, the Alert path, unicast reads, PING) against a `loop://` port that answers every
instruction with a mutated reply. Only DriverError subclasses may come out, no call may hang, and
afterwards the same driver, back on the emulated bus, recovers and moves.
"""

from __future__ import annotations

import copy
import random
import time
from typing import Any

import numpy as np
import pytest
from dynamixel_sdk import Protocol2PacketHandler
from serial.urlhandler import protocol_loop

from drivers import DriverError, Lifecycle, make_driver
from drivers.dynamixel import DynamixelBus, DynamixelDriver, ServoStatusError
from drivers.dynamixel.bus import BlockRead
from drivers.dynamixel.driver import STATE_LENGTH, STATE_START
from hil.run.config_files import builtin_config, driver_entry, load_toml
from sim_backends.dynamixel import DynamixelBusEmulator, ServoSpec

IDS = (1, 2, 3, 4, 5, 6)
PACKETS_A = 70_000
PACKETS_B = 30_000
_PH = Protocol2PacketHandler()


def _crc(frame: bytes | bytearray) -> bytes:
    crc = _PH.updateCRC(0, list(frame), len(frame))
    return bytes((crc & 0xFF, crc >> 8))


def _status(dxl_id: int, error: int, params: bytes) -> bytes:
    body = bytes((0x55, error)) + params
    body = body.replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")  # stuffed, as a servo sends it
    frame = b"\xff\xff\xfd\x00" + bytes((dxl_id,)) + (len(body) + 2).to_bytes(2, "little") + body
    return frame + _crc(frame)


def _fast(errors: list[int], datas: list[bytes]) -> bytes:
    length = 1 + sum(len(d) + 4 for d in datas)
    frame = bytearray(b"\xff\xff\xfd\x00\xfe" + length.to_bytes(2, "little") + b"\x55")
    for dxl_id, error, data in zip(IDS, errors, datas, strict=True):
        frame += bytes((error, dxl_id)) + data
        frame += _crc(frame)
    return bytes(frame)


class _Mutator:
    """Seeded mutations of a valid packet, some with the CRC recomputed so they get past it."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)

    def data(self, n: int) -> bytes:
        r = self.rng
        if r.random() < 0.1:
            return bytes(r.choice((0xFF, 0xFD, 0x00)) for _ in range(n))  # stuffing-prone bytes
        return r.randbytes(n)

    def error(self) -> int:
        r = self.rng.random()
        return 0 if r < 0.8 else 0x80 if r < 0.9 else self.rng.randrange(256)

    def _recrc(self, frame: bytearray) -> bytes:
        return bytes(frame[:-2]) + _crc(frame[:-2]) if len(frame) >= 9 else bytes(frame)

    def mutate(self, packet: bytes) -> bytes:
        r = self.rng
        p = bytearray(packet)
        kind = r.randrange(12)
        if kind == 0:
            return packet
        if kind == 1:  # bit flips, CRC left wrong
            for _ in range(r.randint(1, 3)):
                i = r.randrange(len(p))
                p[i] ^= 1 << r.randrange(8)
            return bytes(p)
        if kind == 2:  # bit flips after the header, CRC made right
            for _ in range(r.randint(1, 3)):
                i = r.randrange(4, len(p) - 2)
                p[i] ^= 1 << r.randrange(8)
            return self._recrc(p)
        if kind == 3:  # truncated
            return bytes(p[: r.randrange(len(p))])
        if kind == 4:  # garbage
            return self.data(r.randrange(0, 48))
        if kind == 5:  # any LEN, CRC over what is there
            p[5:7] = r.randrange(0x10000).to_bytes(2, "little")
            return self._recrc(p)
        if kind == 6:  # a tiny LEN (0..5) with a CRC that matches that LEN: the SDK's short-packet path
            n = r.randrange(6)
            p[5:7] = n.to_bytes(2, "little")
            head = bytes(p[: 5 + max(n, 0)])
            return head + _crc(head) + self.data(r.randrange(8))
        if kind == 7:  # another ID or instruction
            if r.random() < 0.5:
                p[4] = r.randrange(256)
            else:
                p[7] = r.randrange(256)
            return self._recrc(p)
        if kind == 8:  # any error byte
            p[8] = r.randrange(256)
            return self._recrc(p)
        if kind == 9:  # a header or stuffing inside the body
            i = r.randrange(7, len(p) - 2)
            p[i:i] = r.choice((b"\xff\xff\xfd", b"\xff\xff\xfd\xfd", b"\xff\xff\xfd\x00"))
            p[5:7] = (len(p) - 7).to_bytes(2, "little")
            return self._recrc(p)
        if kind == 10:  # garbage before, or twice
            return self.data(r.randrange(1, 12)) + (packet if r.random() < 0.5 else packet + packet)
        return bytes(p[: r.randrange(4, len(p))]) + packet  # a cut packet, then a whole one


def _batch(m: _Mutator, fast: bool, mutate: float) -> tuple[bytes, int]:
    datas = [m.data(STATE_LENGTH) for _ in IDS]
    errors = [m.error() for _ in IDS]
    if fast:
        packet = _fast(errors, datas)
        return (m.mutate(packet) if m.rng.random() < mutate else packet), 1
    packets = [_status(i, e, d) for i, e, d in zip(IDS, errors, datas, strict=True)]
    return b"".join(m.mutate(p) if m.rng.random() < mutate else p for p in packets), len(packets)


class _Loop(protocol_loop.Serial):
    """pyserial's loop:// port with a bytearray for its queue (the stock one queues byte by byte,
    three quarters of the run time at 100k packets)."""

    def __init__(self) -> None:
        self.buf = bytearray()
        super().__init__("loop://", timeout=0)

    def write(self, data: Any) -> int:
        self.buf += bytes(data)
        return len(data)

    def read(self, size: int = 1) -> bytes:
        out = bytes(self.buf[:size])
        del self.buf[:size]
        return out

    @property
    def in_waiting(self) -> int:
        return len(self.buf)

    def reset_input_buffer(self) -> None:
        self.buf.clear()


def _loop_bus() -> DynamixelBus:
    bus = DynamixelBus("loop://", 1_000_000, latency_timer_ms=0.0)
    bus.open()  # the URL PortHandler opens loop://; its queue is then swapped for a faster one
    stock = bus.port.attach(_Loop())
    assert stock is not None
    stock.close()
    bus.port.margin_ms = 0.05
    bus.port.tx_time_per_byte = 1e-4
    return bus


def test_receive_path_takes_70k_mutated_status_packets() -> None:
    bus = _loop_bus()
    m = _Mutator(seed=20261214)
    group = BlockRead(bus.port, bus.ph, STATE_START, STATE_LENGTH, IDS)
    sent = 0
    slowest = 0.0
    start = time.monotonic()
    try:
        while sent < PACKETS_A:
            fast = m.rng.random() < 0.3
            data, n = _batch(m, fast, mutate=0.7)
            bus.port.ser.reset_input_buffer()
            bus.port.ser.write(data)
            group.reset()
            t0 = time.monotonic()
            bus.port.setPacketTimeout((11 + STATE_LENGTH) * len(IDS))
            (bus.receive_fast if fast else bus.receive)(group)  # counts, never raises
            slowest = max(slowest, time.monotonic() - t0)
            assert bus.port.is_using is False
            for k in range(len(IDS)):
                assert not group.received[k] or len(group.data[k]) == STATE_LENGTH or group.errors[k] & 0x7F
            sent += n
        # still correct on good packets: a clean batch comes through whole
        bus.port.margin_ms = 20.0
        for fast in (False, True):
            data, _ = _batch(m, fast, mutate=0.0)
            bus.port.ser.reset_input_buffer()
            bus.port.ser.write(data)
            group.reset()
            bus.port.setPacketTimeout((11 + STATE_LENGTH) * len(IDS))
            (bus.receive_fast if fast else bus.receive)(group)
            assert all(group.received)
    finally:
        bus.close()
    assert slowest < 0.5 and time.monotonic() - start < 60
    assert bus.counters.corrupt > 1000 and bus.counters.timeouts > 100


class _Responder(_Loop):
    """A loop:// port that answers every instruction packet with a (mutated) reply instead of an echo."""

    def __init__(self, mutator: _Mutator) -> None:
        super().__init__()
        self.m = mutator
        self.packets = 0

    def write(self, data: Any) -> int:
        raw = bytes(data)
        if len(raw) < 8:
            return len(raw)
        dxl_id, inst = raw[4], raw[7]
        reply = b""
        if inst in (0x82, 0x8A):  # Sync Read / Fast Sync Read of the state block
            reply, n = _batch(self.m, inst == 0x8A, mutate=0.6)
            self.packets += n
        elif inst == 0x02:  # READ: a status with `length` bytes
            length = raw[10] | raw[11] << 8
            reply = self.m.mutate(_status(dxl_id, self.m.error(), self.m.data(length)))
            self.packets += 1
        elif inst in (0x01, 0x03, 0x08):  # PING, WRITE, REBOOT
            params = bytes((0xFC, 0x03, 52)) if inst == 0x01 else b""
            reply = self.m.mutate(_status(dxl_id, self.m.error(), params))
            self.packets += 1
        self.buf += reply
        return len(raw)


def test_driver_takes_30k_mutated_replies_and_still_works() -> None:
    path = builtin_config("dynamixel_5dof.toml")
    entry = copy.deepcopy(driver_entry(load_toml(path), path))
    with DynamixelBusEmulator([ServoSpec(i) for i in IDS], mode="lockstep", seed=5) as emu:
        driver = make_driver(entry, emu.device_path)
        assert isinstance(driver, DynamixelDriver)
        driver.configure()
        driver.enable()
        port = driver.bus.port
        timing = port.latency_timer_ms, port.margin_ms, port.tx_time_per_byte
        responder = _Responder(_Mutator(seed=7))
        pty = port.attach(responder)
        port.latency_timer_ms, port.margin_ms, port.tx_time_per_byte = 0.0, 0.05, 1e-4
        outcomes: dict[str, int] = {}
        slowest = 0.0
        calls = 0
        try:
            while responder.packets < PACKETS_B:
                calls += 1
                t0 = time.monotonic()
                op = calls % 8
                try:
                    if op == 0:
                        driver.bus.ping(1 + calls % 6)
                    elif op == 1:
                        driver.bus.read_item(3, driver.config.joints[2].servo.model["Hardware Error Status"])
                    else:
                        if driver.state is Lifecycle.ACTIVE:
                            driver.write(np.zeros(5), 0.02)
                        state = driver.read()
                        assert state.positions.shape == (5,) and np.all(np.isfinite(state.positions))
                    outcomes["ok"] = outcomes.get("ok", 0) + 1
                except ServoStatusError as exc:
                    assert exc.code_name
                    outcomes["status error"] = outcomes.get("status error", 0) + 1
                except DriverError as exc:
                    outcomes[type(exc).__name__] = outcomes.get(type(exc).__name__, 0) + 1
                slowest = max(slowest, time.monotonic() - t0)
                assert port.is_using is False
        finally:
            assert pty is not None
            port.attach(pty)
            port.latency_timer_ms, port.margin_ms, port.tx_time_per_byte = timing
        assert slowest < 1.0
        assert outcomes.get("ok", 0) > 100 and outcomes.get("DeviceTimeout", 0) > 100, outcomes
        assert outcomes.get("status error", 0) > 100, outcomes
        # back on the healthy bus: recover, enable, move
        if driver.state is not Lifecycle.ERROR:
            driver.emergency_stop()
        driver.recover()
        driver.enable()
        target = np.array([0.2, -0.1, 0.3, 0.0, 0.1])
        for _ in range(60):
            driver.write(target, 0.02)
            state = driver.read()
        assert state.faults == () and state.positions == pytest.approx(target, abs=driver.joints[0].resolution)
        driver.close()


class _Scripted(_Loop):
    """A loop:// port that answers each (Fast) Sync Read with well-formed replies carrying chosen error bytes."""

    def __init__(self, errors: dict[int, int]) -> None:
        super().__init__()
        self.errors = errors

    def write(self, data: Any) -> int:
        raw = bytes(data)
        block = (2048).to_bytes(4, "little")
        datas = [bytes(12) + block for _ in IDS]  # at rest at the centre
        errors = [self.errors.get(i, 0) for i in IDS]
        if len(raw) > 7 and raw[7] == 0x8A:
            self.buf += _fast(errors, datas)
        elif len(raw) > 7 and raw[7] == 0x82:
            self.buf += b"".join(_status(i, e, d) for i, e, d in zip(IDS, errors, datas, strict=True))
        elif len(raw) > 11 and raw[7] == 0x02:  # READ (Hardware Error Status): overload
            self.buf += _status(raw[4], self.errors.get(raw[4], 0), bytes((0x20,)) + bytes(raw[10] - 1))
        return len(raw)


@pytest.mark.parametrize("fast", [True, False], ids=["fast_sync_read", "sync_read"])
@pytest.mark.parametrize(("error", "expect"), [(0x06, "data_limit"), (0x87, "access"), (0x80, None)])
def test_status_byte_of_the_periodic_read(fast: bool, error: int, expect: str | None) -> None:
    path = builtin_config("dynamixel_5dof.toml")
    entry = copy.deepcopy(driver_entry(load_toml(path), path))
    entry["fast_sync_read"] = fast
    with DynamixelBusEmulator([ServoSpec(i) for i in IDS], mode="lockstep") as emu:
        driver = make_driver(entry, emu.device_path)
        assert isinstance(driver, DynamixelDriver)
        driver.configure()
        driver.enable()
        pty = driver.bus.port.attach(_Scripted({3: error}))
        try:
            if expect is not None:  # an error number: a ProtocolError naming it and the servo
                with pytest.raises(ServoStatusError, match=rf"servo id 3 \(elbow\) refused .*status error {expect}"):
                    driver.read()
            else:  # the Alert bit alone: Hardware Error Status is read, the fault is latched and named
                assert driver.read().faults == ("overload (id 3 elbow)",)
            assert driver.state is Lifecycle.ERROR
        finally:
            assert pty is not None
            driver.bus.port.attach(pty)
        driver.close()
