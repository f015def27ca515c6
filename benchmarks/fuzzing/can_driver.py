"""Fuzz target: the CAN arm driver's received-frame path, through canopen's dispatch to the driver's callbacks.

The driver (the built-in can_5dof bench) is enabled against the emulated drives on a virtual bus;
then each input, one random frame (can_frames.py), is delivered to the driver's bus listeners (the
one that feeds canopen, and the driver's own watch) the way python-can's Notifier does, in this
thread: an exception out of a listener (it would end the receive thread) or an error a listener
logged (a callback that failed) is a crash. "Rejected" is a frame that is not the profile's
(docs/can_arm_profile.md: its COB-ID, an 11-bit ID, not remote or FD, its length; a heartbeat
carries an NMT state). Oracle: such a frame changes nothing the driver holds of a drive (state,
position, velocity, inputs, heartbeat, faults, the RPDO it sends); a profile frame updates exactly
what it carries (read from the driver's per-drive records, its private `_drives`: no public API
shows them between periods). Every `check_every` inputs and at the end the driver must still work: a
write/read cycle, or a clean DriverError and then `recover()`, `enable()` and cycles that work.
Last, a bus-off error frame must end in DeviceDisconnected.
"""

from __future__ import annotations

import logging
import random
from typing import Any

import can
import numpy as np
from canopen.nmt import NMT_STATES

from benchmarks.fuzzing.bring_up import brought_up
from benchmarks.fuzzing.can_frames import BUS_OFF, KINDS, frame
from benchmarks.fuzzing.tally import GarbageAccepted, Tally, Watchdog
from drivers import DeviceDisconnected, DriverError, Lifecycle
from drivers.can_arm.driver import CanArmDriver
from hil.emulated.arm import default_driver_entry, emulated_arm

_SIGNED32 = 1 << 31


class _Errors(logging.Handler):
    """ERROR records of the listeners (canopen's, the driver's): a callback that failed on a frame."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record.getMessage())


def _snapshot(driver: Any) -> list[tuple[Any, ...]]:
    return [(d.statusword, d.position, d.tpdo1_sync, d.velocity, d.inputs, d.tpdo2_sync, d.hb_count, d.nmt_state,
             d.booted, tuple(d.faults), bytes(d.rpdo.data)) for d in driver._drives]


def _i32(data: bytes) -> int:
    value = int.from_bytes(data[:4], "little")
    return value - 2 * _SIGNED32 if value >= _SIGNED32 else value


def _profile_kind(msg: can.Message, nodes: set[int]) -> tuple[str, int] | None:
    """(kind, node) of a frame the profile's master takes in, else None."""
    if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
        return None
    for kind in ("emcy", "tpdo1", "tpdo2", "sdo_tx", "heartbeat"):
        base, length = KINDS[kind]
        node = msg.arbitration_id - base
        if node in nodes and len(msg.data) == length:
            return None if kind == "heartbeat" and msg.data[0] & 0x7F not in NMT_STATES else (kind, node)
    return None


def deliver(driver: Any, msg: can.Message) -> None:
    """`msg` to every listener of the driver's bus, as python-can's Notifier hands it over."""
    for listener in driver._network.listeners:
        listener.on_message_received(msg)


def _check(before: list[tuple[Any, ...]], after: list[tuple[Any, ...]], ids: list[int], msg: can.Message,
           profile: tuple[str, int] | None) -> None:
    for node_id, old, new in zip(ids, before, after, strict=True):
        if profile is None or profile[1] != node_id:
            if old != new:
                raise GarbageAccepted(f"node {node_id} changed from {old} to {new} on a frame not its own: {msg}")
            continue
        kind = profile[0]
        data = bytes(msg.data)
        if kind == "tpdo1" and (new[0], new[1]) != (int.from_bytes(data[:2], "little"), _i32(data[2:])):
            raise GarbageAccepted(f"node {node_id}: TPDO1 {data.hex()} read as {new[:2]}")
        if kind == "tpdo2" and (new[3], new[4]) != (_i32(data), int.from_bytes(data[4:8], "little")):
            raise GarbageAccepted(f"node {node_id}: TPDO2 {data.hex()} read as {new[3:5]}")
        if kind == "heartbeat" and (new[6] != old[6] + 1 or new[7] != data[0] & 0x7F):
            raise GarbageAccepted(f"node {node_id}: heartbeat {data.hex()} read as {new[6:8]}")
        if new[10] != old[10]:
            raise GarbageAccepted(f"node {node_id}: the RPDO to send became {new[10].hex()}")


def _healthy(driver: CanArmDriver, targets: np.ndarray) -> str | None:
    """None if the driver works (after a recover if it had to); else why not."""
    try:
        driver.write(targets, 0.02) if driver.state is Lifecycle.ACTIVE else None
        driver.read()
        if driver.state is Lifecycle.ACTIVE:
            return None
    except DriverError:
        pass
    try:  # a clean error: recover and go on
        if driver.state is not Lifecycle.ERROR:
            driver.emergency_stop()
        driver.recover()
        driver.enable()
        for _ in range(3):
            driver.write(targets, 0.02)
            state = driver.read()
        return None if not state.faults else f"faults after recover: {state.faults}"
    except DriverError as exc:
        return f"no recovery: {type(exc).__name__}: {exc}"


def fuzz(count: int, seed: int = 0, watchdog: Watchdog | None = None, check_every: int = 2000) -> Tally:
    """`count` random frames into the enabled driver's listeners; see the module docstring."""
    rng = random.Random(seed)
    tally = Tally("can_driver", watchdog)
    with brought_up(lambda: emulated_arm(default_driver_entry("can_5dof.toml"))) as (_arm, driver):
        assert isinstance(driver, CanArmDriver)
        ids = [d.id for d in driver._drives]
        nodes = set(ids)
        targets = np.zeros(len(driver.joints))
        errors = _Errors()
        loggers = [logging.getLogger(name) for name in ("canopen", "drivers")]
        for logger in loggers:
            logger.addHandler(errors)
        for k in range(count):
            msg = frame(rng, ids)

            def feed(msg: can.Message = msg) -> bool:
                profile = _profile_kind(msg, nodes)
                before = _snapshot(driver)
                deliver(driver, msg)
                if errors.records:
                    raise GarbageAccepted(f"a listener's callback failed: {errors.records.pop()}")
                _check(before, _snapshot(driver), ids, msg, profile)
                return profile is not None

            tally.feed(feed, (), msg)
            if (k + 1) % check_every == 0:
                why = _healthy(driver, targets)
                if why is not None:
                    tally.crash(why, f"after input {k}")
        for logger in loggers:
            logger.removeHandler(errors)
        why = _healthy(driver, targets)
        if why is not None:
            tally.crash(why, "at the end")
        deliver(driver, can.Message(arbitration_id=BUS_OFF, is_error_frame=True, dlc=8, data=bytes(8)))
        try:
            driver.read()
            tally.crash("a bus-off error frame did not end the link", "bus-off")
        except DeviceDisconnected:
            pass
        except DriverError as exc:
            tally.crash(f"bus-off read as {type(exc).__name__}: {exc}", "bus-off")
    return tally
