"""One emulated CiA 402 servo drive: its object dictionary behind canopen's SDO server, its NMT and
402 state machines, PDOs, heartbeat, EMCY and motion (docs/can_arm_profile.md).

canopen's `LocalNode` gives the object dictionary and the SDO server (expedited and segmented
transfers); everything else a drive does is here, because `LocalNode` has no 402 logic, applies no
RPDO and sends no TPDO on SYNC. The drive never touches a bus: the bus (`bus.py`) hands it the
frames addressed to it and sends what it transmits, under the bus's lock.

What the drive does, where the profile leaves a choice (also in the profile's "emulated drives"
notes):

- Every SYNC is one interpolation period Ti (0x60C2) of drive time in every NMT state: RPDO data
  latched before it is applied, the host-heartbeat consumer is checked (lockstep), the motion
  advances, the TPDOs are sent (NMT operational only), then a heartbeat if one is due (lockstep).
  In lockstep mode the drive's clock is the sum of those periods; in real-time mode the bus's
  wall clock, and the bus thread runs heartbeats and the consumer timeout.
- NMT: pre-operational serves SDO, EMCY and heartbeat; operational also PDOs; stopped only NMT and
  heartbeat. Reset communication restores 0x1000-0x1FFF; reset node everything and the 402 state
  machine's power-on; both send the boot-up message. The shaft and the drive clock survive both.
- The host-heartbeat consumer (0x1016:1) starts watching at the first heartbeat it receives after
  it was written or after a fault reset (CiA 301), and faults once per loss (0x8130).
- Quick stop option codes: 0 stops at once, 1-4 ramp at 0x6085 then Switch On Disabled, 5-8 ramp
  and stay in Quick Stop Active (0x0F then re-enables). Disable operation, shutdown and disable
  voltage stop the demand where the shaft is.
- A fault in a moving state (Operation Enabled, Quick Stop Active) ramps at 0x6085 in Fault
  Reaction Active and enters Fault at rest; at rest, or in any other state, it enters Fault at
  once. Its EMCY carries the code and error register of profile section 6 exactly (no generic bit
  0 added); a fault reset clears the blocked axis, sends EMCY 0x0000 and returns to Switch On
  Disabled.
- Profile position (0x6060 = 1): a new set-point on the rising edge of controlword bit 4 while
  Operation Enabled, absolute and immediate (bits 5, 6, 8 ignored); statusword bit 12 is the
  set-point acknowledge (set on acceptance, cleared with bit 4).
- TPDO transmission types: 1-240 every n-th SYNC; 0, 254, 255 at a SYNC when the data changed; 252,
  253 (remote request) never. RPDO types 0-240 apply at the next SYNC, 254 and 255 at once.
- The mapping writes of CiA 301 are honoured as they come (entry count, entries, any order); a
  mapping of an object that does not exist is aborted 0x06020000, of one that cannot be mapped
  (direction, length) 0x06040041, beyond 64 bits 0x06040042, any mapping write while Operation
  Enabled 0x08000022. A PDO COB-ID cannot change while the PDO is valid (0x06090030, CiA 301).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from canopen import LocalNode
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError, SdoServer
from canopen.sdo.constants import (
    REQUEST_ABORTED,
    REQUEST_BLOCK_UPLOAD,
    REQUEST_DOWNLOAD,
    REQUEST_SEGMENT_DOWNLOAD,
    REQUEST_SEGMENT_UPLOAD,
    REQUEST_UPLOAD,
)

from sim_backends.can_drive import state402 as s402
from sim_backends.can_drive.faults import ERROR_RESET, FOLLOWING_ERROR, HOST_HEARTBEAT_LOST, DriveFault, emcy_payload
from sim_backends.can_drive.motion import Axis
from sim_backends.can_drive.objects import (
    ABORT_COMMAND,
    ABORT_GENERAL,
    ABORT_LENGTH,
    ABORT_NO_SUBINDEX,
    ABORT_NOT_IN_OD,
    ABORT_NOT_MAPPABLE,
    ABORT_PDO_LENGTH,
    ABORT_RANGE,
    ABORT_READ_ONLY,
    ABORT_STATE,
    ABORT_WRITE_ONLY,
    COB_EMCY,
    COB_EXTENDED,
    COB_HEARTBEAT,
    COB_SDO_RX,
    COB_SDO_TX,
    PDO_INVALID,
    SYNC_PRODUCER,
    drive_object_dictionary,
    variables,
)

# NMT states (the heartbeat's state byte) and commands (CiA 301)
INITIALISING = 0x00
STOPPED = 0x04
OPERATIONAL = 0x05
PRE_OPERATIONAL = 0x7F
NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82
NMT_COMMANDS = frozenset({NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMMUNICATION})

MODE_NONE = 0
MODE_PROFILE_POSITION = 1
MODE_CSP = 8
MODES = frozenset({MODE_NONE, MODE_PROFILE_POSITION, MODE_CSP})

RPDO_COM, RPDO_MAP = 0x1400, 0x1600
TPDOS = ((0x1800, 0x1A00), (0x1801, 0x1A01))
"""(communication, mapping) index of TPDO1 and TPDO2."""
_MAPPINGS = frozenset({RPDO_MAP, 0x1A00, 0x1A01})
_COMS = frozenset({RPDO_COM, 0x1800, 0x1801})
_LIVE = frozenset({0x1001, 0x603F, 0x6041, 0x6061, 0x6064, 0x606C, 0x60FD})
"""Read-only objects computed from the drive's state when read."""


@dataclass(frozen=True)
class DriveSpec:
    """One drive on the bus at power-on: node ID, name, where its shaft starts [increments], and the
    jaw on its digital output (its open-to-closed time [s]; None: no jaw wired)."""

    node_id: int
    name: str
    gripper_drive: bool = False
    initial_position: float = 0.0
    jaw_close_time_s: float | None = None


@dataclass
class DriveCounters:
    """One drive's counters (the bus adds its own and sums them)."""

    syncs: int = 0
    rpdos_received: int = 0
    rpdos_applied: int = 0
    tpdo1_sent: int = 0
    tpdo2_sent: int = 0
    tpdos_dropped: int = 0
    """TPDOs not sent because of an injected `tpdo_drop`."""
    sdos_served: int = 0
    sdo_aborts: int = 0
    emcys_sent: int = 0
    heartbeats_sent: int = 0
    bootups_sent: int = 0
    nmt_commands: int = 0
    bad_frames: int = 0
    """Frames addressed to this drive that it ignored: wrong length, garbage."""
    ignored_in_state: int = 0
    """Frames its NMT state forbids (a PDO outside operational, an SDO while stopped)."""
    faults: int = 0


Transmit = Callable[[int, bytes], bool]


class _Link:
    """What canopen's SDO server takes for a network: one `send_message`, into the drive's transmit."""

    def __init__(self, drive: EmulatedDrive) -> None:
        self._drive = drive

    def send_message(self, can_id: int, data: bytes | bytearray, remote: bool = False) -> None:
        self._drive.transmit(can_id, bytes(data))


class _SdoServer(SdoServer):
    """canopen's SDO server, fed only 8-byte frames, counting its answers and aborts, and answering
    garbage (a segment outside a transfer, an unknown command) with an abort instead of an exception."""

    def __init__(self, drive: EmulatedDrive, node: LocalNode) -> None:
        super().__init__(COB_SDO_RX + drive.node_id, COB_SDO_TX + drive.node_id, node)
        self._drive = drive
        self._index = 0
        self._subindex = 0
        self.network = _Link(drive)  # type: ignore[assignment]

    def on_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        command = data[0]
        ccs = command & 0xE0
        if ccs not in (REQUEST_SEGMENT_DOWNLOAD, REQUEST_SEGMENT_UPLOAD):
            self._index, self._subindex = struct.unpack_from("<HB", data, 1)
        try:
            if ccs in (REQUEST_UPLOAD, REQUEST_BLOCK_UPLOAD):
                self.init_upload(data)
            elif ccs == REQUEST_DOWNLOAD:
                self.init_download(data)
            elif ccs == REQUEST_SEGMENT_UPLOAD and self._buffer:
                self.segmented_upload(command)
            elif ccs == REQUEST_SEGMENT_DOWNLOAD and self._buffer is not None:
                self.segmented_download(command, data)
            elif ccs == REQUEST_ABORTED:
                self.request_aborted(data)
                self._buffer = None
            else:  # block download (not supported), or no such command
                self._buffer = None
                self.abort(ABORT_COMMAND)
        except SdoAbortedError as exc:
            self._buffer = None
            self.abort(exc.code)
        except Exception:  # garbage that got past the checks: an abort, never a dead drive
            self._buffer = None
            self.abort(ABORT_GENERAL)

    def abort(self, abort_code: int = ABORT_GENERAL) -> None:
        self._drive.counters.sdo_aborts += 1
        super().abort(abort_code)


class _DriveNode(LocalNode):
    """A `LocalNode` whose object access is the drive's: the SDO server reads and writes through it."""

    def __init__(self, drive: EmulatedDrive) -> None:
        super().__init__(drive.node_id, drive.od)
        self._drive = drive
        self.sdo = _SdoServer(drive, self)

    def get_data(self, index: int, subindex: int, check_readable: bool = False) -> bytes:
        return self._drive.read_raw(index, subindex, check_readable=check_readable)

    def set_data(self, index: int, subindex: int, data: bytes | bytearray, check_writable: bool = False) -> None:
        self._drive.write_raw(index, subindex, bytes(data), check_writable=check_writable)


class EmulatedDrive:
    """One CiA 402 drive. The bus calls `power_on`, `on_nmt`, `on_sync`, `on_sdo`, `on_rpdo`,
    `on_heartbeat` and (real time) `service`, always under its lock; `transmit` goes to the bus."""

    def __init__(self, spec: DriveSpec, *, period_s: float, lockstep: bool, transmit: Transmit,
                 clock_ns: Callable[[], int]) -> None:
        self.spec = spec
        self.node_id = spec.node_id
        self.name = spec.name
        self.lockstep = lockstep
        self.od = drive_object_dictionary(spec.node_id, period_s=period_s, gripper=spec.gripper_drive)
        self._vars: dict[tuple[int, int], ODVariable] = {(v.index, v.subindex): v for v in variables(self.od)}
        self._defaults = {key: int(var.default) for key, var in self._vars.items()}
        self.values: dict[tuple[int, int], int] = dict(self._defaults)
        self.counters = DriveCounters()
        self._transmit = transmit
        self._clock_ns = clock_ns
        self.node = _DriveNode(self)
        self.axis = Axis(position=spec.initial_position, demand=spec.initial_position)
        self.jaw_close_ns = None if spec.jaw_close_time_s is None else max(1, round(spec.jaw_close_time_s * 1e9))
        self.jaw_ns = 0
        """How far the jaw has travelled from open [ns of its close time]."""
        self.sync_time_ns = 0
        """Lockstep drive time: the sum of the interpolation periods of the SYNCs seen."""
        self.nmt_state = INITIALISING
        self.state = s402.NOT_READY
        self.fault: DriveFault | None = None
        self.error_code = 0
        self.following_error = False
        self.silent = False
        self.heartbeat_stopped = False
        """Injected `heartbeat_lost`: the producer is dead until the next NMT reset."""
        self.drop_tpdo1 = 0
        """Injected `tpdo_drop`: this many next TPDO1s are not sent."""
        self._fra_energised = False
        self._prev_target: float | None = None
        self._pp_target = 0.0
        self._pp_limited = False
        self._set_point_ack = False
        self._rpdo_latched: bytes | None = None
        self._syncs_since_boot = 0
        self._last_tpdo: dict[int, bytes] = {}
        self._next_heartbeat_ns: int | None = None
        self._host_seen_ns: int | None = None
        self._layouts: dict[int, list[tuple[ODVariable, int]]] = {}
        self._rebuild_layouts()

    # ------------------------------------------------------------------ time and transmission

    def now_ns(self) -> int:
        """The drive's time [ns]: SYNC periods in lockstep, the bus's wall clock in real time."""
        return self.sync_time_ns if self.lockstep else self._clock_ns()

    def ti_ns(self) -> int:
        """The interpolation period Ti (0x60C2) [ns]."""
        return self.values[0x60C2, 1] * 10 ** (9 + self.values[0x60C2, 2])

    def transmit(self, cob_id: int, data: bytes) -> bool:
        """Send one frame (False: silent, unplugged or lost on the link)."""
        return self._transmit(cob_id, data)

    def _emcy(self, fault: DriveFault) -> None:
        if self.nmt_state in (PRE_OPERATIONAL, OPERATIONAL) and self.transmit(COB_EMCY + self.node_id,
                                                                              emcy_payload(fault)):
            self.counters.emcys_sent += 1

    # ------------------------------------------------------------------ NMT and boot

    def power_on(self) -> None:
        """Power-on: every object at its default, Not Ready to Switch On -> Switch On Disabled
        (transition 1), then the boot-up message."""
        self._reset(application=True)

    def _reset(self, *, application: bool) -> None:
        for key, default in self._defaults.items():
            if application or key[0] < 0x2000:
                self.values[key] = default
        if application:
            self.state = s402.NOT_READY
            self.fault, self.error_code, self.following_error = None, 0, False
            self.axis.blocked = False
            self.axis.release()
            self._set_point_ack = False
            self.state = s402.SWITCH_ON_DISABLED  # transition 1, by itself
        self._rebuild_layouts()
        self._rpdo_latched = None
        self._syncs_since_boot = 0
        self._last_tpdo.clear()
        self._host_seen_ns = None
        self._next_heartbeat_ns = None
        self.heartbeat_stopped = False
        self.nmt_state = INITIALISING
        if self.transmit(COB_HEARTBEAT + self.node_id, b"\x00"):
            self.counters.bootups_sent += 1
        self.nmt_state = PRE_OPERATIONAL
        self._arm_heartbeat()

    def on_nmt(self, command: int) -> None:
        """An NMT command addressed to this node (or to all)."""
        self.counters.nmt_commands += 1
        if command == NMT_START:
            self.nmt_state = OPERATIONAL
        elif command == NMT_STOP:
            self.nmt_state = STOPPED
            self._rpdo_latched = None
        elif command == NMT_PRE_OPERATIONAL:
            self.nmt_state = PRE_OPERATIONAL
            self._rpdo_latched = None
        elif command == NMT_RESET_NODE:
            self._reset(application=True)
        elif command == NMT_RESET_COMMUNICATION:
            self._reset(application=False)

    # ------------------------------------------------------------------ heartbeat producer and consumer

    def _arm_heartbeat(self) -> None:
        period = self.values[0x1017, 0]
        self._next_heartbeat_ns = self.now_ns() + period * 1_000_000 if period else None

    def consumer(self) -> tuple[int, int]:
        """The watched node and its heartbeat timeout [ms] (0x1016:1; timeout 0 = not watching)."""
        word = self.values[0x1016, 1]
        node, ms = (word >> 16) & 0xFF, word & 0xFFFF
        return (node, ms) if 1 <= node <= 127 else (0, 0)

    def on_heartbeat(self, data: bytes) -> None:
        """A heartbeat of the node the consumer watches."""
        if len(data) != 1:
            self.counters.bad_frames += 1
            return
        if self.consumer()[1]:
            self._host_seen_ns = self.now_ns()

    def service(self, now_ns: int) -> None:
        """The timers at drive time `now_ns`: the host-heartbeat timeout, then the heartbeat."""
        self._check_consumer(now_ns)
        self._produce_heartbeat(now_ns)

    def _check_consumer(self, now_ns: int) -> None:
        _node, ms = self.consumer()
        if ms and self._host_seen_ns is not None and now_ns - self._host_seen_ns > ms * 1_000_000:
            self._host_seen_ns = None  # watching again from the next heartbeat
            self._fault(HOST_HEARTBEAT_LOST)

    def _produce_heartbeat(self, now_ns: int) -> None:
        period = self.values[0x1017, 0] * 1_000_000
        due = self._next_heartbeat_ns
        if not period or due is None or now_ns < due:
            return
        self._next_heartbeat_ns = due + period if due + period > now_ns else now_ns + period
        if not self.heartbeat_stopped and self.transmit(COB_HEARTBEAT + self.node_id, bytes([self.nmt_state])):
            self.counters.heartbeats_sent += 1

    # ------------------------------------------------------------------ routing

    def sync_cob(self) -> int:
        """The SYNC COB-ID this drive listens to (0x1005)."""
        return self.values[0x1005, 0] & 0x7FF

    def rpdo_cob(self) -> int | None:
        """RPDO1's COB-ID, None while it is invalid."""
        word = self.values[RPDO_COM, 1]
        return None if word & PDO_INVALID else word & 0x7FF

    def on_sdo(self, data: bytes) -> None:
        """An SDO request (COB 0x600 + node ID)."""
        if self.nmt_state == STOPPED:
            self.counters.ignored_in_state += 1
        elif len(data) != 8:
            self.counters.bad_frames += 1
        else:
            self.counters.sdos_served += 1
            self.node.sdo.on_request(COB_SDO_RX + self.node_id, bytearray(data), 0.0)

    def on_rpdo(self, data: bytes) -> None:
        """RPDO1: latched for the next SYNC (transmission types 0-240) or applied at once (254, 255)."""
        if self.nmt_state != OPERATIONAL:
            self.counters.ignored_in_state += 1
            return
        if len(data) != self._pdo_length(RPDO_MAP):
            self.counters.bad_frames += 1
            return
        self.counters.rpdos_received += 1
        if self.values[RPDO_COM, 2] <= 240:
            self._rpdo_latched = data  # only the last one before the SYNC counts
        else:
            self._apply_rpdo(data)

    # ------------------------------------------------------------------ SYNC: one period

    def on_sync(self) -> None:
        """One SYNC: one interpolation period of the drive (see the module docstring for the order)."""
        ti_ns = self.ti_ns()
        if self.lockstep:
            self.sync_time_ns += ti_ns
        self.counters.syncs += 1
        self._syncs_since_boot += 1
        if self._rpdo_latched is not None:
            data, self._rpdo_latched = self._rpdo_latched, None
            self._apply_rpdo(data)
        if self.lockstep:
            self._check_consumer(self.sync_time_ns)
        self._step(ti_ns / 1e9, ti_ns)
        if self.nmt_state == OPERATIONAL:
            self._send_tpdos()
        if self.lockstep:
            self._produce_heartbeat(self.sync_time_ns)

    def _apply_rpdo(self, data: bytes) -> None:
        self.counters.rpdos_applied += 1
        offset = 0
        for var, size in self._layouts[RPDO_MAP]:
            chunk = data[offset:offset + size]
            offset += size
            try:
                self._write(var.index, var.subindex, var, var.decode_raw(chunk))
            except (SdoAbortedError, ValueError):  # a value the object refuses: the entry is not applied
                continue

    def _step(self, ti: float, ti_ns: int) -> None:
        axis, state = self.axis, self.state
        if state == s402.OPERATION_ENABLED:
            mode = self.values[0x6060, 0]
            acceleration = float(self.values[0x60C5, 0])
            if mode == MODE_CSP:
                target, _limited = self._clamp(self.values[0x607A, 0])
                moving = self._prev_target is not None and target != self._prev_target
                self._prev_target = target
                axis.follow(target, ti, float(self.values[0x607F, 0]), acceleration, brake=not moving)
            elif mode == MODE_PROFILE_POSITION:
                speed = float(min(self.values[0x6081, 0], self.values[0x607F, 0]))
                axis.follow(self._pp_target, ti, speed, acceleration, brake=True)
            else:
                axis.hold(ti)
            if abs(axis.demand - axis.actual) > self.values[0x6065, 0]:
                self._fault(FOLLOWING_ERROR)
        elif state in (s402.QUICK_STOP_ACTIVE, s402.FAULT_REACTION_ACTIVE):
            if axis.decelerate(float(self.values[0x6085, 0]), ti):
                if state == s402.FAULT_REACTION_ACTIVE:
                    self._enter_fault()
                elif self.values[0x605A, 0] <= 4:
                    self._enter(s402.SWITCH_ON_DISABLED)
        else:
            axis.release()
        if self.jaw_close_ns is not None:
            closing = self.values[0x60FE, 1] >> 16 & 1
            self.jaw_ns = max(0, min(self.jaw_close_ns, self.jaw_ns + (ti_ns if closing else -ti_ns)))

    def _send_tpdos(self) -> None:
        for number, (com, mapping) in enumerate(TPDOS, start=1):
            word = self.values[com, 1]
            if word & PDO_INVALID:
                continue
            kind = self.values[com, 2]
            payload = b"".join(var.encode_raw(self.value(var.index, var.subindex))[:size]
                               for var, size in self._layouts[mapping])
            if 1 <= kind <= 240:
                if self._syncs_since_boot % kind:
                    continue
            elif kind in (0, 254, 255):
                if self._last_tpdo.get(com) == payload:
                    continue
            else:
                continue
            self._last_tpdo[com] = payload
            if number == 1 and self.drop_tpdo1 > 0:
                self.drop_tpdo1 -= 1
                self.counters.tpdos_dropped += 1
                continue
            if self.transmit(word & 0x7FF, payload):
                if number == 1:
                    self.counters.tpdo1_sent += 1
                else:
                    self.counters.tpdo2_sent += 1

    # ------------------------------------------------------------------ the 402 state machine

    def _enter(self, state: str) -> None:
        previous, self.state = self.state, state
        if state == s402.OPERATION_ENABLED:
            if previous != s402.QUICK_STOP_ACTIVE:
                self.axis.release()
            self._prev_target = None
            self._pp_target = self.axis.demand
            self._pp_limited = False
            self._set_point_ack = False
        elif state == s402.QUICK_STOP_ACTIVE:
            option = self.values[0x605A, 0]
            if option == 0 or self.axis.velocity == 0.0:
                if option == 0:
                    self.axis.release()
                if option <= 4:
                    self._enter(s402.SWITCH_ON_DISABLED)
        elif state not in s402.MOVING:
            self.axis.release()

    def _controlword(self, word: int) -> None:
        previous = self.values[0x6040, 0]
        self.values[0x6040, 0] = word
        rising = word & ~previous
        if self.state == s402.FAULT:
            if rising & s402.FAULT_RESET_BIT:
                self._fault_reset()
            return
        target = s402.next_state(self.state, word, self.values[0x605A, 0])
        if target is not None and target != self.state:
            self._enter(target)
        if self.values[0x6060, 0] == MODE_PROFILE_POSITION:
            if self.state == s402.OPERATION_ENABLED and rising & s402.NEW_SET_POINT_BIT:
                self._pp_target, self._pp_limited = self._clamp(self.values[0x607A, 0])
                self._set_point_ack = True
            if not word & s402.NEW_SET_POINT_BIT:
                self._set_point_ack = False

    def _fault(self, fault: DriveFault) -> None:
        """A fault: Fault Reaction Active (ramping if the drive was moving), its EMCY, then Fault."""
        if self.state in (s402.FAULT, s402.FAULT_REACTION_ACTIVE):
            return
        moving = self.state in (s402.OPERATION_ENABLED, s402.QUICK_STOP_ACTIVE)
        self._fra_energised = self.state in s402.ENERGISED
        self.fault, self.error_code = fault, fault.code
        self.following_error = self.following_error or fault is FOLLOWING_ERROR
        self.counters.faults += 1
        self.state = s402.FAULT_REACTION_ACTIVE
        self._emcy(fault)
        if not moving or self.axis.velocity == 0.0:
            self._enter_fault()

    def _enter_fault(self) -> None:
        self.state = s402.FAULT
        self.axis.release()

    def _fault_reset(self) -> None:
        self.state = s402.SWITCH_ON_DISABLED
        self.fault, self.error_code, self.following_error = None, 0, False
        self.axis.blocked = False
        self.axis.release()
        self._host_seen_ns = None
        self._emcy(ERROR_RESET)

    def inject(self, fault: DriveFault) -> None:
        """An injected drive fault (over-current ...), now."""
        self._fault(fault)

    def _clamp(self, target: int) -> tuple[float, bool]:
        lo, hi = self.values[0x607D, 1], self.values[0x607D, 2]
        if lo > hi:
            return float(target), False
        clamped = min(hi, max(lo, target))
        return float(clamped), clamped != target

    def statusword(self) -> int:
        """0x6041 now (profile section 4)."""
        state = self.state
        word = s402.state_bits(state) | s402.SW_REMOTE
        if state in s402.ENERGISED or (state == s402.FAULT_REACTION_ACTIVE and self._fra_energised):
            word |= s402.SW_VOLTAGE_ENABLED
        mode = self.values[0x6060, 0]
        if mode == MODE_PROFILE_POSITION:
            target, limited = self._pp_target, self._pp_limited
        else:
            target, limited = self._clamp(self.values[0x607A, 0])
        if abs(target - self.axis.actual) <= 1 and self.axis.velocity == 0.0:
            word |= s402.SW_TARGET_REACHED
        if limited:
            word |= s402.SW_INTERNAL_LIMIT
        if (mode == MODE_CSP and state == s402.OPERATION_ENABLED) or (mode == MODE_PROFILE_POSITION
                                                                      and self._set_point_ack):
            word |= s402.SW_OPERATION_MODE
        if self.following_error:
            word |= s402.SW_FOLLOWING_ERROR
        return word

    # ------------------------------------------------------------------ the object dictionary

    def value(self, index: int, subindex: int = 0) -> int:
        """An object's value now (the live ones computed)."""
        if index in _LIVE:
            if index == 0x6041:
                return self.statusword()
            if index == 0x6064:
                return self.axis.actual
            if index == 0x606C:
                return self.axis.actual_velocity
            if index == 0x6061:
                return self.values[0x6060, 0]
            if index == 0x1001:
                return self.fault.register if self.fault is not None else 0
            if index == 0x603F:
                return self.error_code
            if index == 0x60FD:
                return self.digital_inputs()
        return self.values[index, subindex]

    def digital_inputs(self) -> int:
        """0x60FD: bit 16 jaw closed, bit 17 jaw open (0 on a drive with no jaw)."""
        if self.jaw_close_ns is None:
            return 0
        return (1 << 16 if self.jaw_ns >= self.jaw_close_ns else 0) | (1 << 17 if self.jaw_ns <= 0 else 0)

    def jaw_closure(self) -> float | None:
        """The emulated jaw's closure (0 open .. 1 closed), None with no jaw."""
        return None if self.jaw_close_ns is None else self.jaw_ns / self.jaw_close_ns

    def _find(self, index: int, subindex: int) -> ODVariable:
        var = self._vars.get((index, subindex))
        if var is None:
            raise SdoAbortedError(ABORT_NO_SUBINDEX if index in self.od else ABORT_NOT_IN_OD)
        return var

    def read_raw(self, index: int, subindex: int, *, check_readable: bool = True) -> bytes:
        """An SDO upload's data; SdoAbortedError with the profile's abort code."""
        var = self._find(index, subindex)
        if check_readable and not var.readable:
            raise SdoAbortedError(ABORT_WRITE_ONLY)
        return var.encode_raw(self.value(index, subindex))

    def write_raw(self, index: int, subindex: int, data: bytes, *, check_writable: bool = True) -> None:
        """An SDO download; SdoAbortedError with the profile's abort code."""
        var = self._find(index, subindex)
        if check_writable and not var.writable:
            raise SdoAbortedError(ABORT_READ_ONLY)
        if len(data) * 8 != len(var):
            raise SdoAbortedError(ABORT_LENGTH)
        self._write(index, subindex, var, var.decode_raw(data))

    def _write(self, index: int, subindex: int, var: ODVariable, value: Any) -> None:
        if not var.writable:
            raise SdoAbortedError(ABORT_READ_ONLY)
        if not var.min <= value <= var.max:
            raise SdoAbortedError(ABORT_RANGE)
        if index in _MAPPINGS:
            self._write_mapping(index, subindex, value)
            return
        if index in _COMS:
            self._check_pdo_com(index, subindex, value)
        elif (index == 0x1005 and (value & (SYNC_PRODUCER | COB_EXTENDED | 0x1FFFF800) or not value & 0x7FF)) \
                or (index == 0x1016 and value >> 24):
            raise SdoAbortedError(ABORT_RANGE)
        elif index == 0x6040:
            self._controlword(value)
            return
        elif index == 0x6060:
            if self.state == s402.OPERATION_ENABLED:
                raise SdoAbortedError(ABORT_STATE)
            if value not in MODES:
                raise SdoAbortedError(ABORT_RANGE)
        self.values[index, subindex] = value
        if index == 0x1016:
            self._host_seen_ns = None
        elif index == 0x1017:
            self._arm_heartbeat()
        elif index in _COMS and subindex == 1:
            self._last_tpdo.pop(index, None)

    def _check_pdo_com(self, index: int, subindex: int, value: int) -> None:
        if subindex == 1:
            current = self.values[index, 1]
            if value & COB_EXTENDED or value & 0x1FFFF800:
                raise SdoAbortedError(ABORT_RANGE)
            valid = not value & PDO_INVALID
            if valid and (not value & 0x7FF or (not current & PDO_INVALID and (current ^ value) & 0x7FF)):
                raise SdoAbortedError(ABORT_RANGE)
        elif subindex == 2:
            allowed = value <= 240 or value in ((254, 255) if index == RPDO_COM else (252, 253, 254, 255))
            if not allowed:
                raise SdoAbortedError(ABORT_RANGE)

    def _write_mapping(self, index: int, subindex: int, value: int) -> None:
        if self.state == s402.OPERATION_ENABLED:
            raise SdoAbortedError(ABORT_STATE)
        if subindex == 0:
            entries = [self.values[index, sub] for sub in range(1, value + 1)]
            bits = sum(self._check_entry(index, entry) for entry in entries)
            if bits > 64:
                raise SdoAbortedError(ABORT_PDO_LENGTH)
        else:
            self._check_entry(index, value)
            count = self.values[index, 0]
            if subindex <= count:
                others = sum(self.values[index, sub] & 0xFF for sub in range(1, count + 1) if sub != subindex)
                if others + (value & 0xFF) > 64:
                    raise SdoAbortedError(ABORT_PDO_LENGTH)
        self.values[index, subindex] = value
        self._rebuild_layouts()

    def _check_entry(self, mapping: int, entry: int) -> int:
        """The length [bits] of a valid mapping entry (0 for an empty one); SdoAbortedError otherwise."""
        if entry == 0:
            return 0
        index, subindex, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        var = self._vars.get((index, subindex))
        if var is None:
            raise SdoAbortedError(ABORT_NOT_IN_OD)
        direction_ok = var.writable if mapping == RPDO_MAP else var.readable
        if not var.pdo_mappable or not direction_ok or bits != len(var):
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        return bits

    def _rebuild_layouts(self) -> None:
        for mapping in _MAPPINGS:
            layout = []
            for sub in range(1, self.values[mapping, 0] + 1):
                entry = self.values[mapping, sub]
                var = self._vars.get((entry >> 16, (entry >> 8) & 0xFF))
                if entry and var is not None:
                    layout.append((var, (entry & 0xFF) // 8))
            self._layouts[mapping] = layout

    def _pdo_length(self, mapping: int) -> int:
        return sum(size for _var, size in self._layouts[mapping])
