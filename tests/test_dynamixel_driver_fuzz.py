"""Fuzz: random and mutated status packets into the Dynamixel driver's reply path (a seeded sample).

Two phases (benchmarks/fuzzing/dynamixel_driver.py, 100,000 inputs each in `hil bench fuzz_parsers`):
(A) status packets written into a pyserial `loop://` port under the URL PortHandler and taken by the
bus's receive halves (Sync Read, Fast Sync Read); (B) the whole driver (`read()`, the Alert path,
unicast reads, PING) against a `loop://` port that answers every instruction with a mutated reply.
Only DriverError subclasses may come out, no call may hang, and afterwards the same driver, back on
the emulated bus, recovers and moves. Then the status byte of the periodic read, scripted.
"""

from __future__ import annotations

import copy
from typing import Any

import pytest

from benchmarks.fuzzing.dynamixel_driver import fuzz_driver, fuzz_receive
from benchmarks.fuzzing.dynamixel_replies import IDS, LoopPort, fast, status
from drivers import Lifecycle, make_driver
from drivers.dynamixel import DynamixelDriver, ServoStatusError
from hil.run.config_files import builtin_config, driver_entry, load_toml
from sim_backends.dynamixel import DynamixelBusEmulator, ServoSpec

RECEIVE_BATCHES = 2_000
DRIVER_CALLS = 3_000
"""Seeded samples; `hil bench fuzz_parsers` runs 100,000 of each (benchmarks/fuzzing/dynamixel_driver.py)."""


def test_receive_path_takes_mutated_status_packets() -> None:
    tally = fuzz_receive(RECEIVE_BATCHES, seed=20261214)
    assert tally.crashes == 0 and tally.hangs == 0, tally
    assert tally.accepted > 200 and tally.rejected > 1000, tally
    assert tally.max_s < 0.5, tally


def test_driver_takes_mutated_replies_and_still_works() -> None:
    tally = fuzz_driver(DRIVER_CALLS, seed=7)  # ends with the same driver recovering and moving on the bus
    assert tally.crashes == 0 and tally.hangs == 0, tally
    assert tally.accepted > 100, tally
    assert tally.reasons.get("DeviceTimeout", 0) > 100 and tally.reasons.get("ServoStatusError", 0) > 100, tally
    assert tally.max_s < 1.0, tally


class _Scripted(LoopPort):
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
            self.buf += fast(errors, datas)
        elif len(raw) > 7 and raw[7] == 0x82:
            self.buf += b"".join(status(i, e, d) for i, e, d in zip(IDS, errors, datas, strict=True))
        elif len(raw) > 11 and raw[7] == 0x02:  # READ (Hardware Error Status): overload
            self.buf += status(raw[4], self.errors.get(raw[4], 0), bytes((0x20,)) + bytes(raw[10] - 1))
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
