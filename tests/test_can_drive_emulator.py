"""The emulated CiA 402 drives, reached only through a real CANopen master on python-can's virtual bus:
canopen's `Network` with `RemoteNode`s (SDO, NMT, EMCY decoding) or `BaseNode402`s, and raw
`can.Message`s for the cyclic traffic and for garbage. docs/can_arm_profile.md is the reference."""

from __future__ import annotations

import math
import random
import struct
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import can
import canopen
import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402, State402

from sim_backends.can_drive import (
    CanDriveBus,
    CanFaultPlan,
    DriveSpec,
    EmulatedCanArm,
    drive_object_dictionary,
)
from sim_backends.can_drive.objects import interpolation_period
from sim_backends.can_drive.state402 import TRANSITIONS, state_of
from sim_backends.emulated_arm import EmulatedArmError, EmulatorOptions, WireFaults, make_emulated_arm

TI = 0.02
COUNTS = 131072 * 50 / (2 * math.pi)
"""Increments per joint radian of the profile's example joint (131072 counts, gear 50)."""
VMAX = round(1.0 * COUNTS)
AMAX = round(4.0 * COUNTS)
WINDOW = round(0.05 * COUNTS)

SOD, RTSO, SO, OE = "SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED"
QSA, FAULT = "QUICK STOP ACTIVE", "FAULT"


def driver_entry(joints: int = 5, gripper: dict[str, Any] | None = None) -> dict[str, Any]:
    """A can_arm [driver] table like the profile's section 8."""
    names = ["base", "shoulder", "elbow", "wrist_pitch", "wrist_roll", "wrist_yaw"]
    entry: dict[str, Any] = {
        "driver": "can_arm", "bitrate": 1_000_000, "heartbeat_ms": 100,
        "joints": [{"name": names[i], "node_id": i + 1, "lower": -2.967, "upper": 2.967, "counts_per_rev": 131072,
                    "gear_ratio": 50, "invert_dir": False, "max_velocity": 1.0, "max_acceleration": 4.0,
                    "following_error": 0.05} for i in range(joints)],
    }
    if gripper is not None:
        entry["gripper"] = gripper
    return entry


GRIPPER_DRIVE = {"kind": "drive", "node_id": 6, "counts_per_rev": 4096, "gear_ratio": 1, "open": 0.0, "closed": 1.2,
                 "max_velocity": 6.0, "max_acceleration": 60.0}


class Master:
    """A CANopen master on the drives' virtual bus: canopen for SDO, NMT and EMCY; PDOs and SYNC raw."""

    def __init__(self, channel: str, node_ids: Sequence[int], node_class: type = canopen.RemoteNode) -> None:
        self.net = canopen.Network()
        self.net.NOTIFIER_CYCLE = 0.02  # its notifier thread then stops in 20 ms, not a second
        self.net.connect(interface="virtual", channel=channel)
        self.ids = list(node_ids)
        self.nodes: dict[int, Any] = {}
        self.frames: list[tuple[int, bytes]] = []
        self._cond = threading.Condition()
        for i in self.ids:
            node = node_class(i, drive_object_dictionary(i))
            node.sdo.RESPONSE_TIMEOUT = 0.2
            node.sdo.MAX_RETRIES = 1  # one try (0 would retry for ever)
            self.net.add_node(node)
            self.nodes[i] = node
            for base in (0x080, 0x180, 0x280, 0x700):
                self.net.subscribe(base + i, self._on_frame)

    def _on_frame(self, cob: int, data: bytearray, _timestamp: float) -> None:
        with self._cond:
            self.frames.append((cob, bytes(data)))
            self._cond.notify_all()

    def close(self) -> None:
        self.net.disconnect()

    def sdo(self, node_id: int) -> Any:
        return self.nodes[node_id].sdo

    def wait(self, predicate: Callable[[list[tuple[int, bytes]]], bool], timeout: float = 1.0) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate(self.frames):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def seen(self, cob: int, since: int = 0) -> list[bytes]:
        with self._cond:
            return [data for c, data in self.frames[since:] if c == cob]

    def mark(self) -> int:
        with self._cond:
            return len(self.frames)

    def nmt(self, command: int, node_id: int = 0) -> None:
        self.net.send_message(0, bytes([command, node_id]))

    def reset_communication(self) -> None:
        mark = self.mark()
        self.nmt(0x82)
        assert self.wait(lambda f: all((0x700 + i, b"\x00") in f[mark:] for i in self.ids)), "no boot-up"

    def configure(self, node_id: int, *, mode: int = 8, vmax: int = VMAX, amax: int = AMAX, window: int = WINDOW,
                  lower: int = -round(2.967 * COUNTS), upper: int = round(2.967 * COUNTS)) -> None:
        """What the driver's configure() writes (profile section 3), less heartbeats."""
        sdo = self.sdo(node_id)
        sdo[0x6060].raw = mode
        sdo[0x60C2][1].raw, sdo[0x60C2][2].raw = interpolation_period(TI)
        sdo[0x607D][1].raw, sdo[0x607D][2].raw = lower, upper
        sdo[0x607F].raw = vmax
        sdo[0x6081].raw = vmax
        sdo[0x60C5].raw = amax
        sdo[0x6085].raw = amax
        sdo[0x605A].raw = 2
        sdo[0x6065].raw = window

    def enable(self, node_id: int) -> list[int]:
        """Shutdown, switch on, enable operation by SDO; the statusword after each."""
        sdo, words = self.sdo(node_id), []
        sdo[0x607A].raw = sdo[0x6064].raw
        for cw in (0x06, 0x07, 0x0F):
            sdo[0x6040].raw = cw
            words.append(sdo[0x6041].raw)
        return words

    def period(self, commands: dict[int, tuple[int, int]] | None = None, expect: Sequence[int] | None = None,
               timeout: float = 1.0) -> dict[int, tuple[int, int, int, int]]:
        """RPDO1 (controlword, target) to each commanded drive, one SYNC, then TPDO1 and TPDO2 of each
        expected drive: node -> (statusword, position, velocity, digital inputs)."""
        for node_id, (cw, target) in (commands or {}).items():
            self.net.send_message(0x200 + node_id, struct.pack("<Hi", cw, target))
        mark = self.mark()
        self.net.send_message(0x080, b"")
        wanted = self.ids if expect is None else expect
        cobs = {base + i for i in wanted for base in (0x180, 0x280)}
        ok = self.wait(lambda f: cobs <= {c for c, _ in f[mark:]}, timeout)
        assert ok, f"TPDOs missing after SYNC: {sorted(cobs - {c for c, _ in self.frames[mark:]})}"
        out = {}
        for i in wanted:
            sw, pos = struct.unpack("<Hi", self.seen(0x180 + i, mark)[0])
            vel, inputs = struct.unpack("<iI", self.seen(0x280 + i, mark)[0])
            out[i] = (sw, pos, vel, inputs)
        return out

    def emcys(self, node_id: int, since: int = 0) -> list[tuple[int, int]]:
        return [struct.unpack_from("<HB", d) for d in self.seen(0x080 + node_id, since)]


@contextmanager
def drives(n: int = 1, *, mode: str = "lockstep", faults: CanFaultPlan | None = None,
           specs: Sequence[DriveSpec] | None = None, node_class: type = canopen.RemoteNode
           ) -> Iterator[tuple[CanDriveBus, Master]]:
    specs = list(specs) if specs is not None else [DriveSpec(i, f"j{i}") for i in range(1, n + 1)]
    with CanDriveBus(specs, mode=mode, period_s=TI, faults=faults) as bus:
        master = Master(bus.channel, [s.node_id for s in specs], node_class)
        try:
            master.reset_communication()
            yield bus, master
        finally:
            master.close()


def operational(master: Master, **config: Any) -> None:
    for i in master.ids:
        master.configure(i, **config)
    master.nmt(0x01)
    for i in master.ids:
        master.enable(i)


# --------------------------------------------------------------------------- tables and bring-up


def test_the_drive_side_transitions_are_the_masters_table() -> None:
    """Every controlword transition of State402.TRANSITIONTABLE is one of the drive's, to the same state."""
    from sim_backends.can_drive.state402 import decode_command

    for (source, target), cw in State402.TRANSITIONTABLE.items():
        command = decode_command(cw)
        if command is not None and source not in ("START", "NOT READY TO SWITCH ON", "FAULT REACTION ACTIVE"):
            assert TRANSITIONS[source, command] == target


def test_boot_up_on_reset_communication_then_identity_by_sdo() -> None:
    with drives(3) as (bus, master):
        for i in master.ids:
            assert master.seen(0x700 + i).count(b"\x00") >= 1  # power-on boot-up missed; reset's seen
            sdo = master.sdo(i)
            assert sdo[0x1000].raw == 0x00020192
            identity = [sdo[0x1018][s].raw for s in range(1, 5)]
            assert identity[0] == 0x00000B1E and identity[3] == 0x00010000 + i
            assert sdo[0x6502].raw == 0x81 and sdo[0x1005].raw == 0x80
        mark = master.mark()
        master.nmt(0x82, node_id=2)  # addressed to one node: only it boots
        assert master.wait(lambda f: (0x702, b"\x00") in f[mark:])
        assert master.seen(0x701, mark) == [] and master.seen(0x703, mark) == []
        assert bus.totals()["bootups_sent"] == 3 + 3 + 1


def test_sdo_aborts_carry_the_profiles_codes() -> None:
    with drives(1) as (_bus, master):
        node = master.nodes[1]
        cases = [
            (lambda: node.sdo.upload(0x2000, 0), 0x06020000),  # no such object
            (lambda: node.sdo.download(0x1000, 0, b"\x00\x00\x00\x00"), 0x06010002),  # read-only
            (lambda: node.sdo.download(0x6041, 0, b"\x00\x00"), 0x06010002),
            (lambda: node.sdo.upload(0x1018, 5), 0x06090011),  # no such sub-index
            (lambda: node.sdo.upload(0x6041, 1), 0x06090011),
            (lambda: node.sdo.download(0x6060, 0, b"\x05"), 0x06090030),  # mode 5 unsupported
            (lambda: node.sdo.download(0x605A, 0, b"\x09\x00"), 0x06090030),
            (lambda: node.sdo.download(0x6040, 0, b"\x06"), 0x06070010),  # 1 byte for a U16
            (lambda: node.sdo.download(0x1A00, 1, struct.pack("<I", 0x20000020)), 0x06020000),  # maps nothing
            (lambda: node.sdo.download(0x1A00, 1, struct.pack("<I", 0x60650020)), 0x06040041),  # not mappable
        ]
        for call, code in cases:
            with pytest.raises(canopen.SdoAbortedError) as err:
                call()
            assert err.value.code == code
        master.configure(1)
        node.tpdo.read()
        master.nmt(0x01)
        master.enable(1)
        for call in (lambda: node.sdo.download(0x6060, 0, b"\x01"),  # mode change while enabled
                     lambda: node.sdo.download(0x1A00, 0, b"\x00"), lambda: node.tpdo[1].save()):
            with pytest.raises(canopen.SdoAbortedError) as err:
                call()
            assert err.value.code == 0x08000022
        assert node.sdo[0x6041].raw & 0x6F == 0x27  # still enabled: the aborts changed nothing


# --------------------------------------------------------------------------- the 402 state machine


def test_402_sequence_statusword_per_state_and_back() -> None:
    with drives(1) as (_bus, master):
        sdo = master.sdo(1)
        master.configure(1)
        master.nmt(0x01)

        def command(cw: int) -> int:
            sdo[0x6040].raw = cw
            return sdo[0x6041].raw

        assert sdo[0x6041].raw == 0x0660  # Switch On Disabled, remote, target reached, bit 5
        assert command(0x06) == 0x0621  # Ready to Switch On
        assert command(0x07) == 0x0633  # Switched On: voltage enabled (bit 4)
        assert command(0x0F) == 0x1637  # Operation Enabled, CSP following the command (bit 12)
        assert sdo[0x6061].raw == 8
        assert command(0x07) == 0x0633  # disable operation
        assert command(0x06) == 0x0621  # shutdown
        assert command(0x00) == 0x0660  # disable voltage
        assert command(0x0F) == 0x0660  # not a transition from Switch On Disabled: ignored
        for cw in (0x06, 0x07, 0x0F):
            command(cw)
        assert command(0x02) == 0x0660  # quick stop at rest: straight to Switch On Disabled (0x605A = 2)
        command(0x06)
        assert command(0x0F) == 0x1637  # switch on + enable operation from Ready to Switch On (3 + 4)


def test_fault_emcy_decoded_and_fault_reset_sends_emcy_zero(request: pytest.FixtureRequest) -> None:
    arm = EmulatedCanArm.from_entry(driver_entry(1), EmulatorOptions(period_s=TI))
    with arm:
        master = Master(arm.bus.channel, [1])
        request.addfinalizer(master.close)
        master.reset_communication()
        operational(master)
        node = master.nodes[1]
        arm.inject("over_current", "base")
        assert master.wait(lambda f: any(c == 0x81 for c, _ in f))
        assert master.wait(lambda _f: bool(node.emcy.log))  # canopen's EMCY consumer decoded it
        error = node.emcy.log[-1]
        assert (error.code, error.register) == (0x2310, 0x02) and "current" in error.get_desc().lower()
        assert state_of(node.sdo[0x6041].raw) == FAULT and node.sdo[0x6041].raw & 0x10 == 0
        assert node.sdo[0x603F].raw == 0x2310 and node.sdo[0x1001].raw == 0x02
        node.sdo[0x6040].raw = 0x0F  # a Fault ignores commands
        assert state_of(node.sdo[0x6041].raw) == FAULT
        mark = master.mark()
        node.sdo[0x6040].raw = 0x00
        node.sdo[0x6040].raw = 0x80  # fault reset: the rising edge of bit 7
        assert state_of(node.sdo[0x6041].raw) == SOD
        assert master.emcys(1, mark) == [(0x0000, 0x00)]
        assert node.sdo[0x603F].raw == 0 and node.sdo[0x1001].raw == 0
        node.sdo[0x6040].raw = 0x80  # bit 7 held: no second reset, no second EMCY
        assert master.emcys(1, mark) == [(0x0000, 0x00)]


def test_canopens_own_402_master_walks_the_drive_there_and_back() -> None:
    """BaseNode402 (the master's side of the same tables) with the controlword in RPDO1 and the
    statusword in TPDO1, a SYNC every 5 ms."""
    with drives(1, node_class=BaseNode402) as (_bus, master):
        node = master.nodes[1]
        master.configure(1)
        node.setup_402_state_machine(read_pdos=True)
        master.nmt(0x01)
        node.rpdo[1]["Target position"].raw = 0
        node.rpdo[1].start(0.005)
        master.net.sync.start(0.005)
        try:
            node.state = OE
            assert node.state == OE and node.op_mode == "CYCLIC SYNCHRONOUS POSITION"
            node.state = SOD
            assert node.state == SOD
        finally:
            master.net.sync.stop()
            node.rpdo[1].stop()


def test_quick_stop_decelerates_at_0x6085_then_switch_on_disabled() -> None:
    with drives(1) as (_bus, master):
        operational(master, amax=AMAX)
        master.sdo(1)[0x6085].raw = AMAX // 2
        target, step = 0, round(0.5 * COUNTS * TI)
        for k in range(1, 41):  # accelerate to 0.5 rad/s at 2 rad/s^2: a feasible ramp
            target += min(step, round(k * 2.0 * COUNTS * TI * TI))
            state = master.period({1: (0x0F, target)})
        v0 = step / TI
        assert state[1][2] == round(v0)
        velocities = []
        for _ in range(40):
            sw, _pos, vel, _ = master.period({1: (0x02, target)})[1]
            velocities.append((state_of(sw), vel))
            if state_of(sw) == SOD:
                break
        braking = [v for s, v in velocities if s == QSA]
        steps = np.diff([v0, *braking])
        assert np.all(np.abs(steps + AMAX // 2 * TI) <= 1.0)  # exactly 0x6085 x Ti per period
        assert velocities[-1] == (SOD, 0) and len(braking) == 12  # 0.5 rad/s at 2 rad/s^2 in 20 ms steps


# --------------------------------------------------------------------------- cyclic operation


def test_1000_sync_periods_six_drives_one_tpdo_each_positions_follow_the_ramp() -> None:
    arm = EmulatedCanArm.from_entry(driver_entry(6), EmulatorOptions(period_s=TI))
    with arm:
        master = Master(arm.bus.channel, range(1, 7))
        try:
            master.reset_communication()
            upper = round(0.3 * COUNTS)  # joint 6 is limited at 0.3 rad; its target goes to 0.4
            for i in master.ids:
                master.configure(i, upper=upper if i == 6 else round(2.967 * COUNTS))
            master.nmt(0x01)
            for i in master.ids:
                master.enable(i)
            start = master.mark()
            amplitude = np.array([0.5, -0.4, 0.3, -0.2, 0.6, 0.4])
            previous = np.zeros(6)
            for k in range(1, 1001):
                wanted = np.round(amplitude * (1 - math.cos(2 * math.pi * k / 1000)) / 2 * COUNTS)
                state = master.period({i: (0x0F, int(wanted[i - 1])) for i in master.ids})
                expected = wanted.copy()
                expected[5] = min(expected[5], upper)
                positions = np.array([state[i][1] for i in master.ids])
                assert np.array_equal(positions, expected), f"period {k}"
                velocities = np.array([state[i][2] for i in master.ids])
                assert np.all(np.abs(velocities - (expected - previous) / TI) <= 0.5 + 1e-6)
                limited = [bool(state[i][0] & 0x800) for i in master.ids]
                assert limited == [False] * 5 + [wanted[5] > upper], f"period {k}"
                assert all(state_of(state[i][0]) == OE for i in master.ids)
                previous = expected
            truth = arm.true_joint_angles()
            assert np.all(np.abs(truth - previous / COUNTS) <= 0.5 / COUNTS + 1e-12)
            time.sleep(0.05)  # anything late or doubled would be in by now
            for i in master.ids:
                assert len(master.seen(0x180 + i, start)) == 1000 and len(master.seen(0x280 + i, start)) == 1000
            stats = arm.stats()
            assert stats["syncs"] == 6 * 1000 and stats["pdos_sent"] == 2 * 6 * 1000
            assert stats["rpdos_applied"] == 6 * 1000 and stats["internal_errors"] == 0
        finally:
            master.close()


def test_only_the_last_rpdo_before_a_sync_counts() -> None:
    with drives(1) as (_bus, master):
        operational(master)
        master.net.send_message(0x201, struct.pack("<Hi", 0x0F, 999))
        master.net.send_message(0x201, struct.pack("<Hi", 0x0F, 50))
        assert master.period()[1][1] == 50
        master.net.send_message(0x201, struct.pack("<Hi", 0x0F, 80))  # after the SYNC: waits for the next
        assert master.sdo(1)[0x6064].raw == 50
        assert master.period()[1][1] == 80


def test_velocity_and_acceleration_limits_hold_on_a_step() -> None:
    with drives(1) as (_bus, master):
        operational(master)
        target = round(2.0 * COUNTS)
        log = [master.period({1: (0x0F, target)})[1] for _ in range(130)]
        velocities = np.array([v for _sw, _p, v, _ in log], dtype=float)
        positions = np.array([p for _sw, p, _v, _ in log])
        assert np.max(np.abs(velocities)) <= VMAX + 1
        assert np.max(np.abs(np.diff(np.concatenate([[0.0], velocities])))) <= AMAX * TI + 2
        assert positions.max() == target and positions[-1] == target  # no overshoot: braked onto it
        assert log[-1][0] & 0x400 and not log[50][0] & 0x400  # target reached only at rest on it


def test_following_error_when_the_axis_is_blocked() -> None:
    arm = EmulatedCanArm.from_entry(driver_entry(1), EmulatorOptions(period_s=TI))
    with arm:
        master = Master(arm.bus.channel, [1])
        try:
            master.reset_communication()
            operational(master)
            arm.inject("following_error", "base")  # the axis blocks: the shaft stops, the demand goes on
            target, states = 0, []
            for _ in range(60):
                target += round(0.5 * COUNTS * TI)
                sw, pos, _v, _ = master.period({1: (0x0F, target)})[1]
                states.append(state_of(sw))
                assert pos == 0
                if states[-1] == FAULT:
                    break
            assert FAULT in states and "FAULT REACTION ACTIVE" in states  # it was moving: ramps, then Fault
            assert 0.5 * COUNTS * TI * len(states) > WINDOW  # only beyond the window
            assert master.emcys(1) == [(0x8611, 0x20)]
            assert sw & 0x2000 and master.sdo(1)[0x603F].raw == 0x8611
            master.sdo(1)[0x6040].raw = 0x80
            assert master.sdo(1)[0x6041].raw & 0x2000 == 0  # reset clears bit 13 and the obstruction
            assert not arm.drive("base").axis.blocked
        finally:
            master.close()


def test_host_heartbeat_lost_faults_the_drive_with_0x8130_in_sync_time() -> None:
    with drives(2) as (_bus, master):
        operational(master)
        master.sdo(1)[0x1016][1].raw = (127 << 16) | 100  # node 1 watches the host, 100 ms
        mark = master.mark()
        states = []
        for k in range(30):  # the host's heartbeat before every 5th SYNC up to the 16th, then silence
            if k % 5 == 0 and k <= 15:
                master.net.send_message(0x77F, b"\x05")
            states.append(state_of(master.period()[1][0]))
        # the last heartbeat at 15 x 20 ms of SYNC time; 100 ms later is still in time, 120 ms is not
        assert states.index(FAULT) == 20 and set(states[:20]) == {OE}
        assert master.emcys(1, mark) == [(0x8130, 0x10)]
        assert state_of(master.period()[2][0]) == OE  # node 2 does not watch


def test_nmt_states_gate_pdos_sdo_and_the_heartbeat_byte() -> None:
    with drives(1) as (_bus, master):
        sdo = master.sdo(1)
        sdo[0x1017].raw = 40  # two periods
        mark = master.mark()
        master.net.send_message(0x080, b"")  # pre-operational: no TPDO
        master.net.send_message(0x080, b"")
        assert master.wait(lambda f: (0x701, b"\x7f") in f[mark:])
        assert master.seen(0x181, mark) == []
        master.nmt(0x01)
        assert set(master.period()) == {1}
        master.nmt(0x02)  # stopped: heartbeat only
        mark = master.mark()
        for _ in range(2):
            master.net.send_message(0x080, b"")
        assert master.wait(lambda f: (0x701, b"\x04") in f[mark:])
        assert master.seen(0x181, mark) == []
        with pytest.raises(canopen.SdoCommunicationError):
            sdo[0x1000].raw  # noqa: B018
        master.nmt(0x80)
        assert sdo[0x1000].raw == 0x00020192


def test_the_masters_pdo_mapping_is_honoured() -> None:
    with drives(1) as (_bus, master):
        node = master.nodes[1]
        master.configure(1)
        node.tpdo.read()
        node.tpdo[1].clear()
        node.tpdo[1].add_variable(0x6064)  # position first, then mode display and statusword
        node.tpdo[1].add_variable(0x6061)
        node.tpdo[1].add_variable(0x6041)
        node.tpdo[1].save()
        node.tpdo[2].enabled = False
        node.tpdo[2].save()
        with pytest.raises(canopen.SdoAbortedError) as err:  # 56 + 32 bits do not fit in one frame
            node.sdo.download(0x1A00, 3, struct.pack("<I", 0x60640020))
        assert err.value.code == 0x06040042
        master.nmt(0x01)
        master.enable(1)
        mark = master.mark()
        master.net.send_message(0x201, struct.pack("<Hi", 0x0F, 1234))
        master.net.send_message(0x080, b"")
        assert master.wait(lambda f: any(c == 0x181 for c, _ in f[mark:]))
        time.sleep(0.02)
        assert struct.unpack("<ibH", master.seen(0x181, mark)[0]) == (1234, 8, 0x1237)
        assert master.seen(0x281, mark) == []  # TPDO2 invalid: not sent


# --------------------------------------------------------------------------- grippers


def test_digital_output_gripper_jaw_takes_close_time_and_reports_its_sensors(request: pytest.FixtureRequest) -> None:
    entry = driver_entry(5, {"kind": "digital_output", "joint": "wrist_roll", "close_time": 0.4})
    arm = make_emulated_arm(entry, EmulatorOptions(period_s=TI))
    assert isinstance(arm, EmulatedCanArm)
    with arm:
        master = Master(arm.bus.channel, range(1, 6))
        request.addfinalizer(master.close)
        master.reset_communication()
        master.nmt(0x01)
        assert arm.true_gripper_closure() == 0.0 and master.period()[5][3] == 1 << 17  # open sensor
        master.sdo(5)[0x60FE][1].raw = 1 << 16  # close
        inputs = [master.period()[5][3] for _ in range(20)]
        assert inputs[:19] == [0] * 19 and inputs[19] == 1 << 16  # 0.4 s = 20 periods
        assert arm.true_gripper_closure() == 1.0
        assert all(state[3] == 0 for i, state in master.period().items() if i != 5)  # only its drive has it
        master.sdo(5)[0x60FE][1].raw = 0
        master.period()
        assert arm.true_gripper_closure() == pytest.approx(1 - TI / 0.4)


def test_gripper_drive_profile_position_on_a_new_set_point(request: pytest.FixtureRequest) -> None:
    arm = EmulatedCanArm.from_entry(driver_entry(1, GRIPPER_DRIVE), EmulatorOptions(period_s=TI))
    per_rad = 4096 / (2 * math.pi)
    with arm:
        master = Master(arm.bus.channel, [1, 6])
        request.addfinalizer(master.close)
        master.reset_communication()
        master.configure(6, mode=1, vmax=round(6 * per_rad), amax=round(60 * per_rad), window=round(0.5 * per_rad))
        master.nmt(0x01)
        master.enable(6)
        closed = round(1.2 * per_rad)
        assert master.period({6: (0x0F, closed)}, expect=[6])[6][1] == 0  # no set-point yet: no motion
        log = [master.period({6: (0x1F, closed)}, expect=[6])[6] for _ in range(25)]  # bit 4 rising
        assert log[0][0] & 0x1000  # set-point acknowledged
        assert max(abs(v) for _sw, _p, v, _ in log) <= round(6 * per_rad) + 1
        assert log[-1][1] == closed and log[-1][0] & 0x400
        assert arm.true_gripper_closure() == pytest.approx(1.0, abs=1 / closed)  # one increment
        sw = master.period({6: (0x0F, 0)}, expect=[6])[6][0]  # bit 4 cleared: acknowledge cleared, no move
        assert not sw & 0x1000 and master.period(expect=[6])[6][1] == closed


# --------------------------------------------------------------------------- injected faults


@pytest.mark.parametrize("fault", EmulatedCanArm.FAULTS)
def test_each_injected_fault_produces_what_the_profile_says(fault: str, request: pytest.FixtureRequest) -> None:
    arm = EmulatedCanArm.from_entry(driver_entry(2), EmulatorOptions(period_s=TI))
    with arm:
        master = Master(arm.bus.channel, [1, 2])
        request.addfinalizer(master.close)
        master.reset_communication()
        for i in master.ids:
            master.sdo(i)[0x1017].raw = 40
        operational(master)
        for _ in range(4):
            master.period({1: (0x0F, 0), 2: (0x0F, 0)})
        joint = None if fault in arm.DEVICE_WIDE_FAULTS else "shoulder"
        listener = can.Bus(interface="virtual", channel=arm.bus.channel)  # sees every frame, error frames too
        request.addfinalizer(listener.shutdown)
        mark = master.mark()
        arm.inject(fault, joint)
        if fault in ("bus_off", "silent"):
            if fault == "bus_off":
                msg = listener.recv(1.0)
                assert msg is not None and msg.is_error_frame and msg.arbitration_id & 0x40
            master.net.send_message(0x080, b"")
            time.sleep(0.05)
            assert [c for c, _ in master.frames[mark:] if c >= 0x180] == []  # nothing more from anybody
            with pytest.raises(canopen.SdoCommunicationError):
                master.sdo(1)[0x1000].raw  # noqa: B018
            return
        states = []
        for _ in range(6):
            master.net.send_message(0x201, struct.pack("<Hi", 0x0F, 0))
            master.net.send_message(0x202, struct.pack("<Hi", 0x0F, 5000 * (len(states) + 1)))
            mark_sync = master.mark()
            master.net.send_message(0x080, b"")
            master.wait(lambda f, m=mark_sync: {0x181, 0x281, 0x282} <= {c for c, _ in f[m:]})
            time.sleep(0.005)
            states.append(master.seen(0x182, mark_sync))
        if fault == "tpdo_drop":
            assert [len(s) for s in states] == [0, 1, 1, 1, 1, 1]  # only the next TPDO1 of that drive
            assert len(master.seen(0x282, mark)) == 6 and len(master.seen(0x181, mark)) == 6
        elif fault == "heartbeat_lost":
            assert master.seen(0x702, mark) == [] and len(master.seen(0x701, mark)) == 3
            assert all(len(s) == 1 for s in states)  # everything else goes on
        elif fault == "over_current":
            assert master.emcys(2, mark) == [(0x2310, 0x02)] and master.emcys(1, mark) == []
            assert state_of(struct.unpack_from("<H", states[-1][0])[0]) == FAULT
        elif fault == "following_error":  # blocked: 5000 increments a period, a window of 52 000
            sws = [struct.unpack_from("<H", s[0])[0] for s in states]
            assert arm.drive("shoulder").axis.blocked and all(state_of(sw) == OE for sw in sws)
            for k in range(7, 30):
                sw = master.period({1: (0x0F, 0), 2: (0x0F, 5000 * k)})[2][0]
                if state_of(sw) == FAULT:
                    break
            assert master.emcys(2, mark) == [(0x8611, 0x20)] and sw & 0x2000


# --------------------------------------------------------------------------- garbage and determinism


def test_malformed_frames_are_ignored_and_counted() -> None:
    with drives(2) as (bus, master):
        operational(master)
        before = bus.totals()
        raw = can.Bus(interface="virtual", channel=bus.channel)
        try:
            garbage = [
                can.Message(arbitration_id=0x201, data=b"\x0f\x00\x01", is_extended_id=False),  # RPDO, wrong DLC
                can.Message(arbitration_id=0x601, data=b"\x40\x00\x10", is_extended_id=False),  # SDO, 3 bytes
                can.Message(arbitration_id=0x000, data=b"\x01", is_extended_id=False),  # NMT, 1 byte
                can.Message(arbitration_id=0x000, data=b"\x07\x00", is_extended_id=False),  # NMT, no such command
                can.Message(arbitration_id=0x000, data=b"\x81\x09", is_extended_id=False),  # NMT for node 9
                can.Message(arbitration_id=0x080, data=b"\x00\x00", is_extended_id=False),  # SYNC, 2 bytes
                can.Message(arbitration_id=0x123, data=b"\x00", is_extended_id=False),  # nobody's
                can.Message(arbitration_id=0x601, is_remote_frame=True, is_extended_id=False),
                can.Message(arbitration_id=0x601, data=bytes(8), is_extended_id=True),
                can.Message(arbitration_id=0x601, data=b"\xe0" + bytes(7), is_extended_id=False),  # bad SDO command
            ]
            for msg in garbage:
                raw.send(msg)
            assert bus.wait_received(before["frames_received"] + len(garbage))
        finally:
            raw.shutdown()
        after = bus.totals()
        delta = {k: after[k] - before[k] for k in after}
        assert delta["bad_frames"] == 2 and delta["bad_broadcasts"] == 3 and delta["unknown_frames"] == 4
        assert delta["sdo_aborts"] == 1 and delta["internal_errors"] == 0
        assert all(state_of(s[0]) == OE for s in master.period().values())


def test_100000_random_frames_do_not_crash_the_drives(request: pytest.FixtureRequest) -> None:
    arm = EmulatedCanArm.from_entry(driver_entry(6), EmulatorOptions(period_s=TI))
    with arm:
        master = Master(arm.bus.channel, range(1, 7))
        request.addfinalizer(master.close)
        master.reset_communication()
        operational(master)
        raw = can.Bus(interface="virtual", channel=arm.bus.channel)
        request.addfinalizer(raw.shutdown)
        rng = random.Random(20261)
        start = arm.stats()["frames_received"]
        n = 100_000
        for _ in range(n):
            size = rng.randrange(9)
            raw.send(can.Message(arbitration_id=rng.randrange(0x800), data=rng.randbytes(size), is_extended_id=False))
        assert arm.bus.wait_received(start + n, timeout=30.0)
        stats = arm.stats()
        assert stats["frames_received"] - start == n and stats["internal_errors"] == 0
        assert stats["bad_frames_ignored"] > n // 2  # most are nobody's
        assert arm.bus.running
        master.nmt(0x81)  # whatever the garbage did: reset the nodes, bring them up again, drive
        assert master.wait(lambda f: all(f.count((0x700 + i, b"\x00")) >= 2 for i in master.ids), timeout=2.0)
        operational(master)  # the garbage's SYNCs and RPDOs moved the shafts: from where they are
        start_at = {i: master.sdo(i)[0x6064].raw for i in master.ids}
        for k in range(1, 6):
            state = master.period({i: (0x0F, start_at[i] + 100 * k) for i in master.ids})
        assert all(s[1] == start_at[i] + 500 and state_of(s[0]) == OE for i, s in state.items())


def _scripted_run(drop: float = 0.0, corrupt: float = 0.0) -> tuple[list[tuple[int, ...]], np.ndarray,
                                                                     dict[str, float]]:
    """150 periods of jumping targets on 3 drives; with `drop`/`corrupt`, the drives' frames are lost on
    the link (seeded) once they are up, and the master waits for none of them."""
    arm = EmulatedCanArm.from_entry(driver_entry(3), EmulatorOptions(period_s=TI, faults=CanFaultPlan(seed=3)))
    with arm:
        master = Master(arm.bus.channel, [1, 2, 3])
        try:
            master.reset_communication()
            operational(master)
            with arm.lock:
                arm.bus.faults.drop_tx, arm.bus.faults.corrupt_tx = drop, corrupt
            rng = random.Random(7)
            log = []
            for _ in range(150):  # targets that jump: the limits shape everything
                cmds = {i: (0x0F, rng.randrange(-300_000, 300_000)) for i in master.ids}
                if drop or corrupt:
                    master.period(cmds, expect=[])
                    assert arm.bus.wait_received(arm.stats()["frames_received"] + 1)
                    continue
                state = master.period(cmds)
                log.append(tuple(v for i in sorted(state) for v in state[i][1:3]))
            with arm.lock:
                truth = arm.true_joint_angles()
            return log, truth, arm.stats()
        finally:
            master.close()


def test_lockstep_runs_are_deterministic() -> None:
    first, truth1, _ = _scripted_run()
    second, truth2, _ = _scripted_run()
    assert first == second and np.array_equal(truth1, truth2)
    assert len(set(first)) > 100  # it really moved


def test_wire_faults_are_seeded_drops_lose_frames_and_corrupted_ones_are_retransmitted() -> None:
    _, truth1, stats1 = _scripted_run(drop=0.02, corrupt=0.02)
    _, truth2, stats2 = _scripted_run(drop=0.02, corrupt=0.02)
    keys = ("dropped_tx", "corrupted_tx", "pdos_sent", "frames_sent")
    assert stats1["dropped_tx"] > 0 and stats1["corrupted_tx"] > 0
    assert {k: stats1[k] for k in keys} == {k: stats2[k] for k in keys} and np.array_equal(truth1, truth2)
    # a dropped frame is lost; a corrupted one fails the CRC and the controller sends it again (ISO 11898-1)
    assert stats1["pdos_sent"] == 2 * 3 * 150 - stats1["dropped_tx"]
    arm = EmulatedCanArm.from_entry(driver_entry(1), EmulatorOptions(faults=WireFaults(corrupt=0.5, seed=1)))
    assert arm.bus.faults.corrupt_rx == 0.5 and arm.bus.faults.corrupt_tx == 0.5


# --------------------------------------------------------------------------- real time


def test_realtime_heartbeats_and_host_timeout_run_on_the_wall_clock() -> None:
    with drives(1, mode="realtime") as (_bus, master):
        sdo = master.sdo(1)
        sdo[0x1016][1].raw = (127 << 16) | 100
        mark = master.mark()
        sdo[0x1017].raw = 50
        master.net.send_message(0x77F, b"\x05")  # one host heartbeat, then silence: no SYNC at all
        time.sleep(0.4)
        beats = master.seen(0x701, mark)
        assert 5 <= len(beats) <= 9 and set(beats) == {b"\x7f"}
        assert master.emcys(1, mark) == [(0x8130, 0x10)]
        assert state_of(sdo[0x6041].raw) == FAULT


# --------------------------------------------------------------------------- the emulated arm


def test_the_arm_from_its_driver_table_and_its_ground_truth() -> None:
    entry = driver_entry(2, GRIPPER_DRIVE)
    entry["joints"][1]["invert_dir"] = True
    entry["joints"][1]["gear_ratio"] = [100, 3]
    arm = make_emulated_arm(entry, EmulatorOptions(period_s=TI))
    assert isinstance(arm, EmulatedCanArm) and arm.driver_name == "can_arm"
    assert arm.joint_names == ("base", "shoulder") and arm.device.startswith("virtual:")
    other = make_emulated_arm(entry)
    assert other.device != arm.device
    with arm:
        assert np.array_equal(arm.true_joint_angles(), [0.0, 0.0]) and arm.true_gripper_closure() == 0.0
        with arm.lock:
            arm.drive("base").axis.position = 0.25 * COUNTS
            arm.drive("shoulder").axis.position = 1000.0
            arm.drive("gripper").axis.position = 0.6 * 4096 / (2 * math.pi)
        expected_shoulder = -1000.0 * 2 * math.pi / (131072 * 100 / 3)
        assert np.allclose(arm.true_joint_angles(), [0.25, expected_shoulder], rtol=0, atol=1e-12)
        assert arm.true_gripper_closure() == pytest.approx(0.5)
        with arm.lock:
            arm.drive("gripper").axis.position = -5.0
        assert arm.true_gripper_closure() == 0.0  # clipped
        assert set(arm.stats()) >= {"frames_received", "pdos_sent", "sdos_served", "sdo_aborts", "emcys_sent",
                                    "bad_frames_ignored"}
        arm.unplug()
        assert not arm.bus.running
    arm.stop()  # idempotent


@pytest.mark.parametrize(("change", "message"), [
    (lambda e: e["joints"][0].pop("node_id"), r"driver\.joints\[0\]\.node_id: expected a value"),
    (lambda e: e["joints"][0].update(node_id=127), r"driver\.joints\[0\]\.node_id: expected an integer 1\.\.126"),
    (lambda e: e["joints"][1].update(node_id=1), r"node IDs must be unique, got \[1, 1\]"),
    (lambda e: e["joints"][0].update(gear_ratio=[50, 0]), r"gear_ratio: expected a positive number or \[num, den\]"),
    (lambda e: e["joints"][0].update(counts_per_rev=0.5), r"counts_per_rev: expected an integer"),
    (lambda e: e.update(joints=[]), r"driver\.joints: expected a list of \[\[driver\.joints\]\] tables"),
    (lambda e: e.update(gripper={"kind": "claw"}), r"driver\.gripper\.kind: expected 'drive' or 'digital_output'"),
    (lambda e: e.update(gripper={"kind": "digital_output", "joint": "tail", "close_time": 0.4}),
     r"driver\.gripper\.joint: expected one of base, shoulder, got 'tail'"),
    (lambda e: e.update(gripper={"kind": "digital_output", "joint": "base", "close_time": 0}),
     r"driver\.gripper\.close_time: expected a positive number"),
    (lambda e: e.update(gripper={**GRIPPER_DRIVE, "closed": 0.0}), r"driver\.gripper\.closed: expected an angle"),
])
def test_bad_driver_tables_are_one_line_errors(change: Callable[[dict[str, Any]], Any], message: str) -> None:
    entry = driver_entry(2)
    change(entry)
    with pytest.raises(EmulatedArmError, match=message) as err:
        make_emulated_arm(entry)
    assert "\n" not in str(err.value) and str(err.value).startswith("emulated can_arm: ")
    with pytest.raises(EmulatedArmError, match="faults must be WireFaults or a CanFaultPlan"):
        make_emulated_arm(driver_entry(1), EmulatorOptions(faults="lots"))
