"""Fuzz targets: the Dynamixel driver's reply path, dynamixel-sdk's packet handler through drivers/dynamixel.

Two runs, both seeded. `fuzz_receive`: each input is one (Fast) Sync Read's replies, mutated or
not, written into a loop:// port and taken by the bus's receive halves (they count, never raise):
accepted when every servo's slot came through. Oracle: a slot holds the state block's length (or
an error number), never a block that only a packet with a bad CRC carried, and replies that were
not mutated all come through (if the deadline of a fraction of a millisecond passed, within a
second try of 20 ms). `fuzz_driver`: each
input is one call of the whole driver (`read()` and `write()`, the Alert path, unicast reads,
PING) against a loop:// port that answers every instruction with a mutated reply; documented:
DriverError. Afterwards the same driver, back on the emulated bus, must recover and move.
"""

from __future__ import annotations

import contextlib
import copy
import random
from collections.abc import Iterator
from typing import Any

import numpy as np

from benchmarks.fuzzing.bring_up import brought_up
from benchmarks.fuzzing.dynamixel_replies import IDS, Batch, ReplyMutator, Responder, batch, loop_bus
from benchmarks.fuzzing.tally import GarbageAccepted, Tally, Watchdog
from drivers import DriverError, Lifecycle, make_driver
from drivers.dynamixel import DynamixelBus, DynamixelDriver
from drivers.dynamixel.bus import BlockRead
from drivers.dynamixel.driver import STATE_LENGTH, STATE_START
from hil.run.config_files import builtin_config, driver_entry, load_toml
from sim_backends.dynamixel import DynamixelBusEmulator, ServoSpec


def _receive(bus: DynamixelBus, group: BlockRead, fast: bool, wire: bytes) -> None:
    """`wire` into the port, then the receive half of a (Fast) Sync Read of the state block into `group`."""
    bus.port.ser.reset_input_buffer()
    bus.port.ser.write(wire)
    group.reset()
    bus.port.setPacketTimeout((11 + STATE_LENGTH) * len(IDS))
    (bus.receive_fast if fast else bus.receive)(group)  # counts, never raises


def fuzz_receive(count: int, seed: int = 0, watchdog: Watchdog | None = None) -> Tally:
    """`count` Sync Read / Fast Sync Read replies into the bus's receive halves; see the module docstring."""
    tally = Tally("dynamixel_receive", watchdog)
    bus = loop_bus()
    m = ReplyMutator(seed)
    group = BlockRead(bus.port, bus.ph, STATE_START, STATE_LENGTH, IDS)
    try:
        for _ in range(count):
            fast = m.rng.random() < 0.3
            replies = batch(m, fast, mutate=0.7)

            def receive(fast: bool = fast, replies: Batch = replies) -> bool:
                _receive(bus, group, fast, replies.wire)
                if bus.port.is_using:
                    raise GarbageAccepted("the port was left in use")
                for k, dxl_id in enumerate(IDS):
                    if not group.received[k]:
                        continue
                    if len(group.data[k]) != STATE_LENGTH and not group.errors[k] & 0x7F:
                        raise GarbageAccepted(f"servo {dxl_id}: a {len(group.data[k])}-byte block taken")
                    if replies.forbidden.get(dxl_id) == group.data[k]:
                        raise GarbageAccepted(f"servo {dxl_id}: a block with a bad CRC taken")
                if replies.intact and not all(group.received):
                    # the deadline is a fraction of a millisecond: a process the machine did not run for that
                    # long finds it passed; a second try with 20 ms tells a stall from a lost reply
                    margin, bus.port.margin_ms = bus.port.margin_ms, 20.0
                    try:
                        _receive(bus, group, fast, replies.wire)
                    finally:
                        bus.port.margin_ms = margin
                    if not all(group.received):
                        raise GarbageAccepted(f"valid replies lost: {group.received}")
                return all(group.received)

            tally.feed(receive, (), replies.wire)
        bus.port.margin_ms = 20.0  # still correct on good packets: a clean batch comes through whole
        for fast in (False, True):
            data = batch(m, fast, mutate=0.0).wire
            _receive(bus, group, fast, data)
            if not all(group.received):
                tally.crash("a clean batch did not come through after the fuzz", data)
    finally:
        bus.close()
    return tally


def _call(driver: DynamixelDriver, k: int) -> bool:
    op = k % 8
    if op == 0:
        driver.bus.ping(1 + k % 6)
    elif op == 1:
        driver.bus.read_item(3, driver.config.joints[2].servo.model["Hardware Error Status"])
    else:
        if driver.state is Lifecycle.ACTIVE:
            driver.write(np.zeros(5), 0.02)
        state = driver.read()
        if state.positions.shape != (5,) or not np.all(np.isfinite(state.positions)):
            raise GarbageAccepted(f"joint state {state.positions}")
    if driver.bus.port.is_using:
        raise GarbageAccepted("the port was left in use")
    return True


@contextlib.contextmanager
def _enabled(entry: dict[str, Any]) -> Iterator[DynamixelDriver]:
    """The driver of `entry`, configured and enabled on an emulated bus of IDS; closed, then the bus."""
    with DynamixelBusEmulator([ServoSpec(i) for i in IDS], mode="lockstep", seed=5) as emu:
        driver = make_driver(entry, emu.device_path)
        assert isinstance(driver, DynamixelDriver)
        try:
            driver.configure()
            driver.enable()
            yield driver
        finally:
            driver.close()


def fuzz_driver(count: int, seed: int = 0, watchdog: Watchdog | None = None) -> Tally:
    """`count` driver calls with every reply mutated at random; see the module docstring."""
    tally = Tally("dynamixel_driver", watchdog)
    path = builtin_config("dynamixel_5dof.toml")
    entry = copy.deepcopy(driver_entry(load_toml(path), path))
    with brought_up(lambda: _enabled(entry)) as driver:
        port = driver.bus.port
        timing = port.latency_timer_ms, port.margin_ms, port.tx_time_per_byte
        responder = Responder(ReplyMutator(random.Random(seed)))
        pty = port.attach(responder)
        port.latency_timer_ms, port.margin_ms, port.tx_time_per_byte = 0.0, 0.05, 1e-4
        try:
            for k in range(count):
                tally.feed(lambda k=k: _call(driver, k), (DriverError,), f"call {k} in {driver.state.name}")
        finally:
            assert pty is not None
            port.attach(pty)
            port.latency_timer_ms, port.margin_ms, port.tx_time_per_byte = timing
        try:  # back on the healthy bus: recover, enable, move
            if driver.state is not Lifecycle.ERROR:
                driver.emergency_stop()
            driver.recover()
            driver.enable()
            target = np.array([0.2, -0.1, 0.3, 0.0, 0.1])
            for _ in range(60):
                driver.write(target, 0.02)
                state = driver.read()
            if state.faults or not np.allclose(state.positions, target, atol=driver.joints[0].resolution):
                tally.crash(f"after the fuzz the arm did not reach its target: {state}", target)
        except DriverError as exc:
            tally.crash(f"no recovery on the healthy bus: {type(exc).__name__}: {exc}", None)
    return tally
