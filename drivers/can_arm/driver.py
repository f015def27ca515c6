"""ArmDriver for an arm of CiA 402 servo drives on one CAN bus: the host is the CANopen master.

The profile is docs/can_arm_profile.md; canopen (over python-can) does the CANopen services: NMT,
SDO (configuration), the PDO maps (their configuration and reception), the heartbeat consumer and
the EMCY consumer. This module does what the profile adds: the bring-up order, the 402 state
sequences (canopen's `State402` tables, driven by RPDO1 and confirmed by TPDO1 after each SYNC),
one control period, and turning what the drives say into the bench's errors.

One period (`write` then `read`): `write` sends one RPDO1 per drive (controlword 0x0F and the
target position in increments); `read` sends one SYNC, at which every drive applies its last
RPDO1 and answers with TPDO1 (statusword, position actual) and TPDO2 (velocity actual, digital
inputs); the driver waits for all of them for `pdo_timeout` of host time. Counts never leave the
driver: config.py and units.py convert.

What a reading means:

- `positions` from 0x6064, `velocities` from 0x606C (the drive's own: the change of its demand
  over the interpolation period), both through each joint's `Scale`.
- `planned` [rad] is where each joint will be once the motion its drive has accepted is done. In
  cyclic synchronous position mode a drive accepts a target at the SYNC after its RPDO1 and then
  interpolates to it, so after a read `planned` is the target the drive applied at that SYNC
  (the last one `write` sent before it), while `positions` is where the motor is. A drive that is
  not in Operation Enabled accepts nothing, and one at rest within one increment of its target
  (the drive's own "target reached") has nothing left to do: for those `planned` is `positions`.
  So a controller that adds its next step to `planned` never commands the same motion twice, and
  an arm at rest reads `velocities == 0 and planned == positions`.
- `stamp` is the bus time: the sum of the periods of the SYNCs sent so far (the drives' time in
  lockstep, and a drive advances one interpolation period per SYNC either way).
- `JointSpec.resolution` is one increment in rad (2 pi / (counts_per_rev x gear_ratio)), and
  `min_velocity` is 0: a CSP drive has no start rate, it follows any target sequence down to one
  increment now and then, so the slowest speed a command over one period moves at is the
  resolution over the period (`JointSpec.slowest_speed`), as for the Dynamixel servos.

Faults (section 6): an EMCY latches a named fault on its drive ("following error on elbow (node
3)", "node 3 (elbow) lost the host's heartbeat"); a statusword in Fault without one is named from
0x603F. A latched fault is reported in `read().faults` (the base class then moves to ERROR with a
DeviceFault) until `recover()`. A per-period SYNC whose TPDOs do not all come within `pdo_wait()`
(half the period, at most `pdo_timeout`) is a late period: the drive's last values stand, and only
more than `late_budget` late periods in a row of one drive are a DeviceTimeout naming the node and
the joint (`drivers.link_health`); a drive heartbeat missing is one at once. An error frame with the bus-off
bit is DeviceDisconnected "bus-off on <device>". Frames that are not the profile's are counted
(`counters.ignored_frames`), never raised.

Heartbeats: the host produces its own (node 127, every `heartbeat_ms` of the wall clock, and once
more whenever that much bus time has passed since the last, so a drive that counts time in SYNCs
sees it as often as one on the wall clock). A drive's heartbeat is overdue when it has been
missing for `heartbeat_timeout_ms` on both the wall clock and the bus time, or on either while the
other drives have sent enough heartbeats in the meantime to span that timeout: whichever clock the
drives keep, an idle host (no SYNCs, no time for a lockstep drive) or a fast one (many SYNCs in
little wall time) is not mistaken for a silent drive.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import can
import canopen
import numpy as np
from canopen.emcy import EmcyError
from canopen.network import MessageListener
from canopen.pdo import PdoMap
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from drivers.base import ArmDriver, JointSpec, JointState, Lifecycle
from drivers.can_arm.config import CanArmConfig, DriveGripper, OutputGripper
from drivers.can_arm.device import CanDevice, parse_device
from drivers.can_arm.listener import ProfileListener
from drivers.can_arm.profile import (
    CAN_ERR_BUSOFF,
    COB_EMCY,
    COB_HEARTBEAT,
    COB_NMT,
    COB_RPDO1,
    COB_SDO_TX,
    COB_SYNC,
    COB_TPDO1,
    COB_TPDO2,
    CONSUMER_HEARTBEAT,
    CONTROLWORD,
    CSP,
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_NEW_SET_POINT,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    DEVICE_TYPE,
    DIGITAL_INPUTS,
    DIGITAL_OUTPUTS,
    ERROR_CODE,
    FAULT,
    FAULT_STATES,
    FOLLOWING_ERROR_WINDOW,
    GRIPPER_OUTPUT_BIT,
    HOST_NODE_ID,
    IDENTITY,
    INTERPOLATION_PERIOD,
    JAW_CLOSED_SENSOR,
    JAW_OPEN_SENSOR,
    MAX_ACCELERATION,
    MAX_PROFILE_VELOCITY,
    MODES_OF_OPERATION,
    NMT_OPERATIONAL_STATE,
    NMT_PRE_OPERATIONAL,
    NMT_RESET_COMMUNICATION,
    NMT_START,
    NMT_STOP,
    NOT_READY,
    OPERATION_ENABLED,
    POSITION_ACTUAL,
    PP,
    PRODUCER_HEARTBEAT,
    PROFILE_402,
    PROFILE_VELOCITY,
    QUICK_STOP_DECELERATION,
    QUICK_STOP_OPTION,
    QUICK_STOP_TO_SWITCH_ON_DISABLED,
    READY_TO_SWITCH_ON,
    RPDO1_LAYOUT,
    SOFTWARE_LIMIT,
    STATUSWORD,
    SW_INTERNAL_LIMIT,
    SWITCH_ON_DISABLED,
    SWITCHED_ON,
    TARGET_POSITION,
    TPDO1_BYTES,
    TPDO1_LAYOUT,
    TPDO2_BYTES,
    TPDO2_LAYOUT,
    TRANSMISSION_SYNC,
    VELOCITY_ACTUAL,
    drive_object_dictionary,
    fault_text,
    interpolation_period,
    is_error_reset,
    state_of,
    toward_operation_enabled,
    transition,
)
from drivers.can_arm.units import Scales
from drivers.errors import (
    ConfigError,
    DeviceDisconnected,
    DeviceFault,
    DeviceTimeout,
    DriverError,
    ProtocolError,
    TargetOutOfLimits,
)
from drivers.pacing import Pacer

_log = logging.getLogger(__name__)

DEFAULT_PERIOD = 0.02
"""The control period [s] written to 0x60C2 at configure; `write(..., period)` rewrites it when it differs."""
SDO_TIMEOUT = 0.3
"""How long one SDO request waits for its answer [s] (one try)."""
SDO_TRIES = 3
"""Tries of one SDO request (canopen's `MAX_RETRIES` counts the first: 1 means never resent): a request or
answer lost on the bus is sent again, as every SDO request here is safe to repeat."""
_QUIET_SEND_TIMEOUT = 0.05
_PERIOD_SHARE = 0.5  # of the period, the most a per-period SYNC waits for its TPDOs
_BRINGUP_RESYNCS = 3  # SYNCs sent again in bring-up and the 402 sequences when TPDOs are missing
_PERIOD_FRAME_BITS = 111  # a CAN 2.0A frame of 8 bytes with worst-case stuffing and the interframe space
"""How long the emergency stop and close wait to hand one frame to the interface [s]."""
_NOTIFIER_CYCLE = 0.1
"""python-can's receive thread wakes this often [s], so close() returns quickly."""
_ENABLE_TOLERANCE = 8
"""Increments a joint may sit outside its 0x607D limits at enable and still be held (at the limit)."""


@dataclass
class CanCounters:
    """What went over the bus, counted by the host."""

    rpdos: int = 0
    tpdos: int = 0
    syncs: int = 0
    emcys: int = 0
    heartbeats: int = 0
    host_heartbeats: int = 0
    sdos: int = 0
    missed_tpdos: int = 0
    error_frames: int = 0
    ignored_frames: int = 0

    def as_dict(self) -> dict[str, int]:
        """Counters by name."""
        return asdict(self)


class _Drive:
    """One drive on the bus: its canopen node and PDO maps, what it said last, what it is told next."""

    def __init__(self, node_id: int, name: str, node: canopen.RemoteNode, is_joint: bool) -> None:
        self.id = node_id
        self.name = name
        self.node = node
        self.is_joint = is_joint
        self.label = f"node {node_id} ({name})"
        self.rpdo: PdoMap = node.rpdo[1]
        self.tpdo1: PdoMap = node.tpdo[1]
        self.tpdo2: PdoMap = node.tpdo[2]
        # the last TPDO1 / TPDO2, and the SYNC each arrived after
        self.statusword = 0
        self.position = 0
        self.velocity = 0
        self.inputs = 0
        self.tpdo1_sync = -1
        self.tpdo2_sync = -1
        self.missed_syncs = 0  # per-period SYNCs in a row this drive missed a TPDO of
        self.arrived = 0.0
        # the next RPDO1, the last one sent, and the one applied at the last SYNC
        self.controlword = CW_DISABLE_VOLTAGE
        self.target = 0
        self.sent = (CW_DISABLE_VOLTAGE, 0)
        self.applied = (CW_DISABLE_VOLTAGE, 0)
        # NMT and heartbeat consumer
        self.booted = False
        self.nmt_state: int | None = None
        self.hb_count = 0
        self.hb_wall = 0.0
        self.hb_bus = 0.0
        self.hb_seen: dict[int, int] = {}
        # latched faults, by name
        self.faults: list[str] = []
        self.identity: tuple[int, int, int, int] | None = None
        self.device_type: int | None = None

    @property
    def state(self) -> str:
        """The CiA 402 state of the last statusword."""
        return state_of(self.statusword)


class _BusWatch(can.Listener):
    """Every frame the bus receives, next to canopen's listener: error frames (bus-off), frames that are not
    the profile's (counted), a receive thread that failed."""

    def __init__(self, driver: CanArmDriver) -> None:
        self._driver = driver

    def on_message_received(self, msg: can.Message) -> None:
        self._driver._on_frame(msg)

    def on_error(self, exc: Exception) -> None:
        self._driver._on_receive_error(exc)

    def stop(self) -> None:
        """Nothing to release."""


class CanArmDriver(ArmDriver):
    """N CiA 402 drives (one per joint) on one CAN bus, plus a gripper drive or a drive's digital output."""

    def __init__(self, config: CanArmConfig, device: str) -> None:
        joints = [JointSpec(j.name, j.lower, j.upper, j.resolution, j.max_velocity, 0.0) for j in config.joints]
        super().__init__(device, joints)
        self.config = config
        try:  # refused at open(): building a driver touches no device (bench files are checked with "[driver]")
            self._can_device: CanDevice | ConfigError = parse_device(device)
        except ConfigError as exc:
            self._can_device = exc
        self.counters = CanCounters()
        self.link.budget = config.late_budget
        self._cond = threading.Condition()
        self._network: canopen.Network | None = None
        self._watch = _BusWatch(self)
        self._heartbeat_task: Any = None
        self._drives: list[_Drive] = []
        self._by_id: dict[int, _Drive] = {}
        self._n = len(config.joints)
        self._scales = Scales([j.scale for j in config.joints])
        self._low = np.array([j.position_limits[0] for j in config.joints], dtype=np.int64)
        self._high = np.array([j.position_limits[1] for j in config.joints], dtype=np.int64)
        self._residual = np.zeros(self._n)
        self._period = DEFAULT_PERIOD
        self._written_period: float | None = None
        self._sync_index = 0
        self._bus_time = 0.0
        self._host_hb_bus = 0.0
        self._watching = False  # heartbeats are checked (after configure)
        self._configured = False
        self._estopped = False
        self._bus_off = False
        self._lost: Exception | None = None
        self._setpoint_pending = False  # the gripper drive's target is still to be started (bit 4 edge)
        self._output_closed: bool | None = None  # the digital-output gripper's bit as last written
        self._outputs = 0  # 0x60FE:1 of the digital-output gripper's drive, as last written
        self._known_cobs: dict[int, int] = {}

    @classmethod
    def from_config(cls, entry: Mapping[str, Any], device: str) -> CanArmDriver:
        """Factory used by `drivers.make_driver`."""
        return cls(CanArmConfig.from_mapping(entry, source=f"can_arm driver for {device}"), device)

    # --- description ------------------------------------------------------------------------
    @property
    def can_device(self) -> CanDevice:
        """The parsed device string; a ConfigError (one line, naming it) when it is not a CAN device."""
        if isinstance(self._can_device, ConfigError):
            raise self._can_device
        return self._can_device

    @property
    def has_gripper(self) -> bool:
        """True when the configuration has a [driver.gripper] table (either kind)."""
        return self.config.gripper is not None

    def describe(self) -> dict[str, Any]:
        """Driver, device, interface and bit rate, every drive (node ID, name, identity), the counters."""
        info = super().describe()
        info["interface"] = None if isinstance(self._can_device, ConfigError) else self._can_device.interface
        info["bitrate"] = self.config.bitrate
        drives = []
        for node_id, name in zip(self.config.node_ids, self.config.names, strict=True):
            entry: dict[str, Any] = {"node_id": node_id, "name": name}
            drive = self._by_id.get(node_id)
            if drive is not None and drive.identity is not None:
                entry.update(zip(("vendor_id", "product_code", "revision", "serial"), drive.identity, strict=True))
                entry["device_type"] = drive.device_type
            drives.append(entry)
        info["drives"] = drives
        info["counters"] = self.counters.as_dict()
        return info

    @property
    def _joint_drives(self) -> list[_Drive]:
        return self._drives[: self._n]

    @property
    def _gripper_drive(self) -> _Drive | None:
        return self._drives[self._n] if len(self._drives) > self._n else None

    @property
    def _output_drive(self) -> _Drive | None:
        gripper = self.config.gripper
        if not isinstance(gripper, OutputGripper) or not self._drives:
            return None
        return self._drives[self.joint_names.index(gripper.joint)]

    # --- lifecycle hooks --------------------------------------------------------------------
    def _on_open(self) -> None:
        self._connect()
        try:
            self._boot()
            for drive in self._drives:
                self._identify(drive)
        except BaseException:
            self._disconnect()
            raise

    def _connect(self) -> None:
        bus = self.can_device.open(self.config.bitrate)
        network = canopen.Network(bus)
        network.NOTIFIER_CYCLE = _NOTIFIER_CYCLE
        network.listeners.append(self._watch)
        self._drives = []
        for node_id, name in zip(self.config.node_ids, self.config.names, strict=True):
            node = canopen.RemoteNode(node_id, drive_object_dictionary())
            node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT
            node.sdo.MAX_RETRIES = SDO_TRIES
            network.add_node(node)
            drive = _Drive(node_id, name, node, is_joint=len(self._drives) < self._n)
            node.nmt.add_heartbeat_callback(lambda state, d=drive: self._on_heartbeat(d, state))
            node.emcy.add_callback(lambda entry, d=drive: self._on_emcy(d, entry))
            drive.tpdo1.add_callback(lambda pdo, d=drive: self._on_tpdo1(d, pdo))
            drive.tpdo2.add_callback(lambda pdo, d=drive: self._on_tpdo2(d, pdo))
            self._drives.append(drive)
        self._by_id = {d.id: d for d in self._drives}
        self._known_cobs = {}
        for d in self._drives:
            self._known_cobs.update({COB_EMCY + d.id: 8, COB_TPDO1 + d.id: TPDO1_BYTES, COB_TPDO2 + d.id: TPDO2_BYTES,
                                     COB_SDO_TX + d.id: 8, COB_HEARTBEAT + d.id: 1})
        network.listeners[:] = [ProfileListener(network, self._known_cobs) if isinstance(listener, MessageListener)
                                else listener for listener in network.listeners]
        self._bus_off = False
        self._lost = None
        self._configured = False
        self._estopped = False
        self._watching = False
        self._written_period = None
        try:
            network.connect()
        except Exception as exc:
            bus.shutdown()
            raise DeviceDisconnected(self.device, f"cannot listen on the CAN bus: {exc}") from None
        self._network = network

    def _boot(self) -> None:
        """NMT reset communication to all nodes, then every drive's boot-up within `boot_timeout`."""
        with self._cond:
            for drive in self._drives:
                drive.booted = False
        network = self._network
        assert network is not None
        self._send(lambda: network.nmt.send_command(NMT_RESET_COMMUNICATION), "NMT reset communication")
        timeout = self.config.boot_timeout
        with self._cond:
            self._cond.wait_for(lambda: all(d.booted for d in self._drives) or self._bus_off, timeout=timeout)
            missing = [d for d in self._drives if not d.booted]
        self._check_link()
        if missing:
            which = ", ".join(d.label for d in missing)
            raise DeviceTimeout(self.device, f"no boot-up from {which} within {timeout:g} s of NMT reset "
                                f"communication (is node ID {missing[0].id} powered and on this bus?)")

    def _identify(self, drive: _Drive) -> None:
        """0x1000 must be a CiA 402 drive; 0x1018:1..4 is kept for describe()."""
        device_type = self._sdo_read(drive, DEVICE_TYPE)
        if device_type & 0xFFFF != PROFILE_402:
            raise ProtocolError(self.device, f"{drive.label} is not a CiA 402 drive: device type (0x1000) is "
                                f"0x{device_type:08X}, its low 16 bits should be 0x{PROFILE_402:04X}")
        drive.device_type = device_type
        vendor, product, revision, serial = (self._sdo_read(drive, IDENTITY, sub) for sub in (1, 2, 3, 4))
        drive.identity = (vendor, product, revision, serial)

    def _on_configure(self) -> None:
        self._configure_drives()
        self._start()
        self._raise_latched("faulted at configure (recover() resets the drives)")

    def _configure_drives(self) -> None:
        """Section 3's SDOs to every drive in pre-operational, disabled; then the PDO maps."""
        network = self._network
        assert network is not None
        self._send(lambda: network.nmt.send_command(NMT_PRE_OPERATIONAL), "NMT enter pre-operational")
        self._start_host_heartbeat()  # before 0x1016: a drive may start watching at once
        cfg = self.config
        value, index = interpolation_period(self._period)
        for k, drive in enumerate(self._drives):
            self._disable_by_sdo(drive)
            if k < self._n:
                joint = cfg.joints[k]
                mode, (low, high) = CSP, joint.position_limits
                velocity, acceleration, window = (joint.velocity_increments, joint.acceleration_increments,
                                                  joint.following_window)
            else:
                gripper = cfg.gripper
                assert isinstance(gripper, DriveGripper)
                mode, (low, high) = PP, gripper.position_limits
                velocity, acceleration = gripper.velocity_increments, gripper.acceleration_increments
                window = high - low + 1  # a jaw closing on an object lags its demand: only a blocked stroke faults
            writes: list[tuple[int, int | None, int]] = [
                (MODES_OF_OPERATION, None, mode),
                (INTERPOLATION_PERIOD, 1, value), (INTERPOLATION_PERIOD, 2, index),
                (SOFTWARE_LIMIT, 1, low), (SOFTWARE_LIMIT, 2, high),
                (MAX_PROFILE_VELOCITY, None, velocity),
                (MAX_ACCELERATION, None, acceleration),
                (QUICK_STOP_DECELERATION, None, acceleration),
                (QUICK_STOP_OPTION, None, QUICK_STOP_TO_SWITCH_ON_DISABLED),
                (FOLLOWING_ERROR_WINDOW, None, window),
            ]
            if mode == PP:
                writes.append((PROFILE_VELOCITY, None, velocity))
            consumer = (HOST_NODE_ID << 16) | cfg.host_timeout_ms if cfg.host_timeout_ms else 0
            writes += [(PRODUCER_HEARTBEAT, None, cfg.heartbeat_ms), (CONSUMER_HEARTBEAT, 1, consumer)]
            for obj, sub, number in writes:
                self._sdo_write(drive, obj, sub, number)
            self._map_pdos(drive)
        self._written_period = self._period
        output = self._output_drive
        if output is not None:
            self._outputs = self._sdo_read(output, DIGITAL_OUTPUTS, 1)
            self._output_closed = bool(self._outputs & GRIPPER_OUTPUT_BIT)

    def _disable_by_sdo(self, drive: _Drive) -> None:
        """A drive left energised (by an earlier host) is disabled before configure writes what Operation
        Enabled forbids: controlword 0x00 by SDO, until its statusword says Switch On Disabled."""
        state = state_of(self._sdo_read(drive, STATUSWORD))
        if state in (SWITCH_ON_DISABLED, NOT_READY) or state in FAULT_STATES:
            return
        self._sdo_write(drive, CONTROLWORD, None, CW_DISABLE_VOLTAGE)
        deadline = time.monotonic() + self.config.state_timeout
        while state not in (SWITCH_ON_DISABLED, NOT_READY) and state not in FAULT_STATES:
            if time.monotonic() > deadline:
                raise DeviceTimeout(self.device, f"{drive.label} stuck in {state} for "
                                    f"{self.config.state_timeout:g} s (configure: disable voltage by SDO, waiting "
                                    f"for {SWITCH_ON_DISABLED})")
            network = self._network
            assert network is not None
            self._send(network.sync.transmit, "SYNC")
            time.sleep(0.005)
            state = state_of(self._sdo_read(drive, STATUSWORD))

    def _map_pdos(self, drive: _Drive) -> None:
        """RPDO1, TPDO1, TPDO2 of section 2: canopen's `PdoMap.save` disables each (bit 31 of its COB-ID),
        writes the transmission type and the mapping, and enables it again."""
        for pdo, base, layout in ((drive.rpdo, COB_RPDO1, RPDO1_LAYOUT), (drive.tpdo1, COB_TPDO1, TPDO1_LAYOUT),
                                  (drive.tpdo2, COB_TPDO2, TPDO2_LAYOUT)):
            pdo.clear()
            for index, sub in layout:
                pdo.add_variable(index, sub)
            pdo.cob_id = base + drive.id
            pdo.trans_type = TRANSMISSION_SYNC
            pdo.enabled = True
            self._sdo(drive, pdo.save, f"the {pdo.name} mapping")

    def _start(self) -> None:
        """NMT start, the heartbeat watch from now, and a first SYNC for the drives' positions."""
        for drive in self._drives:
            self._send(lambda d=drive: d.node.nmt.send_command(NMT_START), "NMT start")
        self._estopped = False
        self._reset_heartbeat_watch()
        self._configured = True
        self._sync()
        for drive in self._drives:
            drive.controlword, drive.target = CW_DISABLE_VOLTAGE, drive.position
            drive.sent = drive.applied = (CW_DISABLE_VOLTAGE, drive.position)
        self._residual = np.zeros(self._n)
        self._setpoint_pending = False

    def _on_enable(self) -> None:
        self._sync()
        self._raise_latched("cannot enable")
        for k, drive in enumerate(self._joint_drives):
            low, high = self._low[k], self._high[k]
            if not low - _ENABLE_TOLERANCE <= drive.position <= high + _ENABLE_TOLERANCE:
                joint = self.config.joints[k]
                raise TargetOutOfLimits(self.device, f"joint {joint.name} ({drive.label}) is at "
                                        f"{joint.scale.angle(drive.position):.4f} rad, outside [{joint.lower}, "
                                        f"{joint.upper}]: bring it inside its limits before enabling")

        def command(drive: _Drive, state: str) -> int:
            if state == OPERATION_ENABLED:
                return CW_ENABLE_OPERATION
            drive.target = drive.position  # nothing jumps: the target is where the motor is until enabled
            if drive.is_joint:
                k = self._drives.index(drive)
                drive.target = int(np.clip(drive.position, self._low[k], self._high[k]))
            following = toward_operation_enabled(state)
            return CW_DISABLE_VOLTAGE if following is None else transition(state, following)

        self._sequence("enable", self._drives, OPERATION_ENABLED, command)
        self._setpoint_pending = False
        self._residual = np.zeros(self._n)

    def _on_disable(self) -> None:
        steps = {OPERATION_ENABLED: CW_SWITCH_ON, SWITCHED_ON: CW_SHUTDOWN, READY_TO_SWITCH_ON: CW_SHUTDOWN,
                 SWITCH_ON_DISABLED: CW_SHUTDOWN}
        self._sequence("disable", self._drives, READY_TO_SWITCH_ON,
                       lambda drive, state: steps.get(state, CW_DISABLE_VOLTAGE))

    def _on_stop(self) -> None:
        """Quick stop to every joint drive (decelerates at 0x6085, then Switch On Disabled), SYNCing once a
        period until each reports it; the gripper drive stays enabled and holds, a digital output stays."""
        joints = self._joint_drives
        for drive in joints:
            drive.controlword = CW_QUICK_STOP
        ramp = max(j.max_velocity / j.max_acceleration for j in self.config.joints)
        self._sequence("stop", joints, SWITCH_ON_DISABLED, lambda drive, state: CW_QUICK_STOP,
                       allowance=2 * ramp)

    def _on_emergency_stop(self) -> None:
        """Disable voltage to every drive (RPDO1, applied at the SYNC right after), then NMT stop; every frame
        handed over with a short timeout and its failure ignored, so a dead bus costs at most `pdo_timeout`."""
        network = self._network
        if network is None:
            return
        if not self._configured:  # no PDOs yet: NMT stop is all there is
            self._send_quiet(COB_NMT, bytes([NMT_STOP, 0]))
            self._estopped = True
            return
        for drive in self._drives:
            drive.controlword = CW_DISABLE_VOLTAGE
            drive.target = drive.position
        for drive in self._drives:
            self._encode_rpdo(drive)
            self._send_quiet(drive.rpdo.cob_id, bytes(drive.rpdo.data))
        k = self._begin_sync()
        self._send_quiet(COB_SYNC, b"")
        if not (self._bus_off or self._lost):
            with contextlib.suppress(DriverError):
                self._collect(k, self.pdo_wait())
        self._send_quiet(COB_NMT, bytes([NMT_STOP, 0]))
        self._estopped = True

    def _on_recover(self) -> None:
        """Bring-up again where it is missing, NMT start, the fault-reset edge (controlword 0x00 then 0x80) to
        every drive in Fault and disable voltage to the others, until each reports Switch On Disabled: the state
        configure leaves, INACTIVE; `enable()` then runs the enable sequence again."""
        if self._network is None:
            self._on_open()
            self._connected = True
        with self._cond:
            self._bus_off = False
            for drive in self._drives:
                drive.faults.clear()
                drive.node.emcy.reset()
        if not self._configured:
            self._configure_drives()
            self._start()
        else:
            for drive in self._drives:
                self._send(lambda d=drive: d.node.nmt.send_command(NMT_START), "NMT start")
            self._estopped = False
            self._reset_heartbeat_watch()

        def command(drive: _Drive, state: str) -> int:
            """The fault-reset edge, again every other SYNC while the drive is in Fault (its ramp in Fault
            Reaction Active first waited out: an edge there would be spent); disable voltage otherwise."""
            drive.target = drive.position
            if state == FAULT:
                return CW_DISABLE_VOLTAGE if drive.applied[0] & CW_FAULT_RESET else CW_FAULT_RESET
            return CW_DISABLE_VOLTAGE

        ramp = max(j.max_velocity / j.max_acceleration for j in self.config.joints)
        self._sequence("recover", self._drives, SWITCH_ON_DISABLED, command, allowance=2 * ramp, faults_allowed=True)
        with self._cond:
            for drive in self._drives:
                drive.faults.clear()
        self._setpoint_pending = False

    def _on_close(self) -> None:
        """Disable voltage to every drive, then NMT reset communication of each (their heartbeat consumer
        off, PDOs stopped: a drive does not fault because the host left); the bus closed."""
        try:
            network = self._network
            if network is not None and not (self._bus_off or self._lost):
                if not self._estopped and self._configured:
                    for drive in self._drives:
                        drive.controlword, drive.target = CW_DISABLE_VOLTAGE, drive.position
                        self._encode_rpdo(drive)
                        self._send_quiet(drive.rpdo.cob_id, bytes(drive.rpdo.data))
                    k = self._begin_sync()
                    self._send_quiet(COB_SYNC, b"")
                    with contextlib.suppress(DriverError):
                        self._collect(k, self.pdo_wait())
                for drive in self._drives:
                    self._send_quiet(COB_NMT, bytes([NMT_RESET_COMMUNICATION, drive.id]))
        finally:
            self._disconnect()

    def _disconnect(self) -> None:
        network, self._network = self._network, None
        self._configured = self._watching = False
        task, self._heartbeat_task = self._heartbeat_task, None
        if task is not None:
            with contextlib.suppress(Exception):  # the bus may be gone already
                task.stop()
        if network is not None:
            try:
                network.disconnect()
            except Exception as exc:  # the receive thread's own failure, re-raised by canopen: nothing to do
                _log.debug("%s: closing the CAN bus: %s", self.device, exc)

    # --- per period -------------------------------------------------------------------------
    def _write(self, targets: np.ndarray, period: float, gripper: float | None) -> None:
        self._check_link()
        if self._written_period is None or abs(period - self._written_period) > 1e-9:
            self._set_period(period)
        counts = np.clip(self._scales.increments(targets), self._low, self._high)
        self._residual = targets - self._scales.angles(counts)
        for drive, count in zip(self._joint_drives, counts, strict=True):
            drive.controlword, drive.target = CW_ENABLE_OPERATION, int(count)
        config = self.config.gripper
        if gripper is not None and isinstance(config, OutputGripper):
            self._switch_output(gripper >= 0.5)
        jaw = self._gripper_drive
        if jaw is not None:
            assert isinstance(config, DriveGripper)
            if gripper is not None:
                target = config.target_increments(gripper)
                if target != jaw.target:
                    jaw.target, self._setpoint_pending = target, True
            # the new set-point edge goes out once a SYNC has applied the target with bit 4 low, so the drive has
            # the target in 0x607A whatever order it applies an RPDO's objects in
            loaded = jaw.applied == (CW_ENABLE_OPERATION, jaw.target)
            edge = self._setpoint_pending and loaded
            jaw.controlword = CW_ENABLE_OPERATION | (CW_NEW_SET_POINT if edge else 0)
        self._send_rpdos()

    def _set_period(self, period: float) -> None:
        """0x60C2 of every drive = `period` (and the pacing of the state sequences)."""
        value, index = interpolation_period(period)
        for drive in self._drives:
            self._sdo_write(drive, INTERPOLATION_PERIOD, 1, value)
            self._sdo_write(drive, INTERPOLATION_PERIOD, 2, index)
        self._period = self._written_period = period

    def _switch_output(self, closed: bool) -> None:
        """Bit 16 of 0x60FE:1 on the gripper's drive, by SDO, when it changes."""
        drive = self._output_drive
        if drive is None or closed == self._output_closed:
            return
        value = (self._outputs | GRIPPER_OUTPUT_BIT) if closed else (self._outputs & ~GRIPPER_OUTPUT_BIT)
        self._sdo_write(drive, DIGITAL_OUTPUTS, 1, value)
        self._outputs, self._output_closed = value, closed

    def _read(self) -> JointState:
        if not self._estopped:
            self._sync(per_period=True)
            if self.state is Lifecycle.ACTIVE:
                self._check_enabled()
        return self._joint_state()

    def _check_enabled(self) -> None:
        """A drive that left Operation Enabled without a fault while ACTIVE is a fault too."""
        with self._cond:
            for drive in self._drives:
                state = drive.state
                if state != OPERATION_ENABLED and state not in FAULT_STATES and not drive.faults:
                    drive.faults.append(f"{drive.name} left operation enabled (node {drive.id} in {state.lower()})")

    def _joint_state(self) -> JointState:
        with self._cond:
            joints = self._joint_drives
            position = np.array([d.position for d in joints], dtype=np.int64)
            velocity = np.array([d.velocity for d in joints], dtype=np.int64)
            applied = np.array([d.applied[1] for d in joints], dtype=np.int64)
            enabled = np.array([d.state == OPERATION_ENABLED for d in joints])
            limited = tuple(f"internal limit on {d.name}" for d in joints if d.statusword & SW_INTERNAL_LIMIT)
            faults = tuple(f for d in self._drives for f in d.faults)
            host_time = max((d.arrived for d in self._drives), default=time.monotonic())
            jaw = self._gripper_drive
            jaw_position = jaw.position if jaw is not None else 0
            output = self._output_drive
            inputs = output.inputs if output is not None else 0
        done = (velocity == 0) & (np.abs(applied - position) <= 1)
        planned = np.where(enabled & ~done, applied, position)
        gripper: float | None = None
        config = self.config.gripper
        if isinstance(config, DriveGripper):
            gripper = config.closure(jaw_position)
        elif isinstance(config, OutputGripper):
            gripper = 1.0 if inputs & JAW_CLOSED_SENSOR and not inputs & JAW_OPEN_SENSOR else (
                0.0 if inputs & JAW_OPEN_SENSOR and not inputs & JAW_CLOSED_SENSOR else 0.5)
        return JointState(
            stamp=self._bus_time,
            host_time=host_time,
            positions=self._scales.angles(position),
            velocities=self._scales.angles(velocity),
            faults=faults,
            residual=self._residual.copy(),
            flags=limited,
            gripper=gripper,
            planned=self._scales.angles(planned),
        )

    # --- the state sequences ------------------------------------------------------------------
    def _sequence(self, what: str, drives: Sequence[_Drive], goal: str, command: Callable[[_Drive, str], int],
                  allowance: float = 0.0, faults_allowed: bool = False) -> None:
        """Each period: every drive in `drives` gets `command(drive, its state)` in its RPDO1 (the others keep
        theirs), one SYNC, the TPDOs; until all report `goal`. A drive that stays in one other state for
        `state_timeout` (+ `allowance`) is a DeviceTimeout naming it and that state; one that faults (unless
        `faults_allowed`) a DeviceFault."""
        pacer = Pacer(self._period)
        since = {d.id: (d.state, time.monotonic()) for d in drives}
        limit = self.config.state_timeout + allowance
        while True:
            for drive in drives:
                if drive.state in FAULT_STATES and not faults_allowed:
                    self._raise_latched(f"{what}: {drive.label} is in {drive.state.lower()}")
                drive.controlword = command(drive, drive.state)
            self._send_rpdos()
            self._sync(name_faults=not faults_allowed)
            pending = [d for d in drives if d.state != goal]
            if not pending:
                return
            now = time.monotonic()
            for drive in pending:
                state, start = since[drive.id]
                if drive.state != state:
                    since[drive.id] = (drive.state, now)
                elif now - start > limit:
                    if state in FAULT_STATES:
                        self._name_faults()
                        faults = tuple(drive.faults) or (f"fault on {drive.name} (node {drive.id})",)
                        raise DeviceFault(self.device, f"{what}: {drive.label} still in {state.lower()} after "
                                          f"{now - start:.2f} s: {', '.join(faults)}", faults)
                    raise DeviceTimeout(self.device, f"{drive.label} stuck in {state} for {now - start:.2f} s "
                                        f"({what}: waiting for {goal})")
            pacer.wait()

    def _raise_latched(self, why: str) -> None:
        """A DeviceFault with every latched fault, if there is one."""
        self._name_faults()
        with self._cond:
            faults = tuple(f for d in self._drives for f in d.faults)
        if faults:
            raise DeviceFault(self.device, f"{why}: {', '.join(faults)}", faults)

    # --- one SYNC -------------------------------------------------------------------------------
    def _send_rpdos(self) -> None:
        """One RPDO1 per drive: its controlword and target position."""
        self._check_link()
        for drive in self._drives:
            self._encode_rpdo(drive)
            self._send(drive.rpdo.transmit, f"RPDO1 to {drive.label}")
        self.counters.rpdos += len(self._drives)

    def _encode_rpdo(self, drive: _Drive) -> None:
        drive.rpdo[CONTROLWORD].raw = drive.controlword
        drive.rpdo[TARGET_POSITION].raw = drive.target
        drive.sent = (drive.controlword, drive.target)

    def _begin_sync(self) -> int:
        """Book the next SYNC: its index, the bus time, what each drive applies at it."""
        with self._cond:
            self._sync_index += 1
            self._bus_time += self._period
            for drive in self._drives:
                drive.applied = drive.sent
                if drive is self._gripper_drive and drive.sent[0] & CW_NEW_SET_POINT and drive.sent[1] == drive.target:
                    self._setpoint_pending = False
            return self._sync_index

    def _sync(self, name_faults: bool = True, per_period: bool = False) -> None:
        """One SYNC and every drive's TPDO1 and TPDO2 after it, the drives' heartbeats checked, the faults
        of drives in Fault named.

        Per period (`read()`), the TPDOs are waited for `pdo_wait()`; a SYNC some of whose TPDOs did
        not come is a late period (the drive's last values stand; a DeviceTimeout naming what is
        missing past the late budget). In bring-up and the state sequences, a SYNC with TPDOs missing
        is sent again, `_BRINGUP_RESYNCS` times, each waited for `pdo_timeout`."""
        self._check_link()
        network = self._network
        assert network is not None
        resyncs = 0 if per_period else _BRINGUP_RESYNCS
        for attempt in range(1 + resyncs):
            if attempt:
                self.link.retry()
            k = self._begin_sync()
            self._host_heartbeat_if_due()
            self._send(network.sync.transmit, "SYNC")
            self.counters.syncs += 1
            wait = self.pdo_wait() if per_period else self.config.pdo_timeout
            missing = self._collect(k, wait)
            late = {id(d) for d, _, _ in missing}
            for drive in self._drives:
                drive.missed_syncs = drive.missed_syncs + 1 if id(drive) in late else 0
            if not missing:
                if per_period:
                    self.link.on_time()
                break
            self.counters.missed_tpdos += sum(int(one) + int(two) for _, one, two in missing)
            why = self._missing_text(missing, k, wait)
            if per_period:
                # the drives' last values stand; a DeviceTimeout once one drive misses more than the budget in a row
                self.link.late(why, streak=max(d.missed_syncs for d in self._drives))
                break
        else:
            raise DeviceTimeout(self.device, f"{why} (SYNC sent {1 + resyncs} times)")
        self._check_heartbeats()
        if name_faults:
            self._name_faults()

    def pdo_wait(self) -> float:
        """How long a per-period SYNC waits for its TPDOs [s]: half the period, at least four wire times
        of the period's frames at the bit rate (`_PERIOD_FRAME_BITS` each), at most `pdo_timeout`."""
        frames = 3 * len(self._drives) + 1  # an RPDO1, a TPDO1 and a TPDO2 per drive, and the SYNC
        wire = frames * _PERIOD_FRAME_BITS / self.config.bitrate
        return min(self.config.pdo_timeout, max(4 * wire, _PERIOD_SHARE * self._period))

    def _collect(self, k: int, wait: float) -> list[tuple[_Drive, bool, bool]]:
        """Wait up to `wait` for every drive's TPDO1 and TPDO2 after SYNC `k`; (drive, TPDO1 missing, TPDO2
        missing) of each drive still missing one (DeviceDisconnected when the link went away)."""
        with self._cond:
            self._cond.wait_for(lambda: self._bus_off or self._lost is not None or all(
                d.tpdo1_sync == k and d.tpdo2_sync == k for d in self._drives), timeout=wait)
            missing = [(d, d.tpdo1_sync != k, d.tpdo2_sync != k) for d in self._drives
                       if d.tpdo1_sync != k or d.tpdo2_sync != k]
        self._check_link()
        return missing

    def _missing_text(self, missing: list[tuple[_Drive, bool, bool]], k: int, wait: float) -> str:
        """What did not come after SYNC `k`, naming the drives (or all of them, and the bus)."""
        ms = f"{wait * 1000:.0f} ms"
        if len(missing) == len(self._drives) and all(one and two for _, one, two in missing):
            ids = ", ".join(str(d.id) for d in self._drives)
            return f"no TPDO from any drive (nodes {ids}) within {ms} of SYNC {k}: nothing answers on {self.device}"
        parts = []
        for drive, one, two in missing:
            which = "TPDO1 and TPDO2" if one and two else ("TPDO1" if one else "TPDO2")
            parts.append(f"no {which} from {drive.label}")
        return f"{'; '.join(parts)} within {ms} of SYNC {k}"

    def _name_faults(self) -> None:
        """A drive whose statusword says Fault gets a fault name: its EMCY's (waited for up to pdo_timeout, it
        may still be on its way), else its 0x603F's."""
        for drive in self._drives:
            if drive.state not in FAULT_STATES or drive.faults:
                continue
            with self._cond:
                self._cond.wait_for(lambda d=drive: bool(d.faults), timeout=self.config.pdo_timeout)
                if drive.faults:
                    continue
            try:
                code = self._sdo_read(drive, ERROR_CODE)
            except DriverError:
                code = 0
            name = fault_text(code, drive.name, drive.id) if code else f"fault on {drive.name} (node {drive.id})"
            with self._cond:
                if not drive.faults:
                    drive.faults.append(name)

    # --- heartbeats ------------------------------------------------------------------------------
    def _start_host_heartbeat(self) -> None:
        """The host's heartbeat (node 127, operational) every heartbeat_ms of the wall clock."""
        if self._heartbeat_task is not None or not self.config.heartbeat_ms:
            return
        network = self._network
        assert network is not None
        period = self.config.heartbeat_ms / 1000.0
        try:
            self._heartbeat_task = network.send_periodic(COB_HEARTBEAT + HOST_NODE_ID, [NMT_OPERATIONAL_STATE], period)
        except Exception as exc:
            raise DeviceDisconnected(self.device, f"cannot send the host's heartbeat on {self.device}: {exc}") from None

    def _host_heartbeat_if_due(self) -> None:
        """One more host heartbeat when heartbeat_ms of bus time passed since the last one sent here."""
        period = self.config.heartbeat_ms / 1000.0
        if period and self._bus_time - self._host_hb_bus >= period - 1e-9:
            network = self._network
            assert network is not None
            self._send(lambda: network.send_message(COB_HEARTBEAT + HOST_NODE_ID, bytes([NMT_OPERATIONAL_STATE])),
                       "the host's heartbeat")
            self._host_hb_bus = self._bus_time
            self.counters.host_heartbeats += 1

    def _reset_heartbeat_watch(self) -> None:
        now = time.monotonic()
        with self._cond:
            counts = {d.id: d.hb_count for d in self._drives}
            for drive in self._drives:
                drive.hb_wall, drive.hb_bus, drive.hb_seen = now, self._bus_time, dict(counts)
            self._host_hb_bus = self._bus_time
            self._watching = bool(self.config.heartbeat_ms)

    def _check_heartbeats(self) -> None:
        """DeviceTimeout for a drive whose heartbeat is overdue (see the module's docstring)."""
        cfg = self.config
        if not self._watching:
            return
        limit = cfg.heartbeat_timeout_ms / 1000.0
        span = math.ceil(cfg.heartbeat_timeout_ms / cfg.heartbeat_ms)
        now = time.monotonic()
        with self._cond:
            for drive in self._drives:
                wall, bus = now - drive.hb_wall, self._bus_time - drive.hb_bus
                lead = max((o.hb_count - drive.hb_seen.get(o.id, 0) for o in self._drives if o is not drive), default=0)
                if min(wall, bus) > limit:
                    missing = min(wall, bus)
                elif lead >= span and max(wall, bus) > limit:
                    missing = max(wall, bus)
                else:
                    continue
                raise DeviceTimeout(self.device, f"no heartbeat from {drive.label} for {missing * 1000:.0f} ms")

    # --- received frames (python-can's receive thread) ---------------------------------------
    def _on_tpdo1(self, drive: _Drive, pdo: PdoMap) -> None:
        if len(pdo.data) != TPDO1_BYTES:
            return  # counted by _on_frame
        statusword, position = pdo[STATUSWORD].raw, pdo[POSITION_ACTUAL].raw
        now = time.monotonic()
        with self._cond:
            drive.statusword, drive.position, drive.arrived = statusword, position, now
            drive.tpdo1_sync = self._sync_index
            self.counters.tpdos += 1
            self._cond.notify_all()

    def _on_tpdo2(self, drive: _Drive, pdo: PdoMap) -> None:
        if len(pdo.data) != TPDO2_BYTES:
            return
        velocity, inputs = pdo[VELOCITY_ACTUAL].raw, pdo[DIGITAL_INPUTS].raw
        now = time.monotonic()
        with self._cond:
            drive.velocity, drive.inputs, drive.arrived = velocity, inputs, now
            drive.tpdo2_sync = self._sync_index
            self.counters.tpdos += 1
            self._cond.notify_all()

    def _on_heartbeat(self, drive: _Drive, state: int) -> None:
        now = time.monotonic()
        with self._cond:
            self.counters.heartbeats += 1
            drive.nmt_state = state
            if state == 0:
                drive.booted = True
                restarted = f"{drive.name} restarted (boot-up from node {drive.id})"
                if self._watching and restarted not in drive.faults:
                    drive.faults.append(restarted)
            drive.hb_count += 1
            drive.hb_wall, drive.hb_bus = now, self._bus_time
            drive.hb_seen = {d.id: d.hb_count for d in self._drives}
            self._cond.notify_all()

    def _on_emcy(self, drive: _Drive, entry: EmcyError) -> None:
        with self._cond:
            self.counters.emcys += 1
            if not is_error_reset(entry.code):
                name = fault_text(entry.code, drive.name, drive.id)
                if name not in drive.faults:
                    drive.faults.append(name)
                _log.info("%s: EMCY 0x%04X (error register 0x%02X) from %s", self.device, entry.code,
                          entry.register, drive.label)
            self._cond.notify_all()

    def _on_frame(self, msg: can.Message) -> None:
        """Error frames (bus-off), and the count of frames that are not the profile's."""
        if msg.is_error_frame:
            with self._cond:
                self.counters.error_frames += 1
                if msg.arbitration_id & CAN_ERR_BUSOFF:
                    self._bus_off = True
                    self._cond.notify_all()
            return
        length = self._known_cobs.get(msg.arbitration_id)
        bad = (msg.is_remote_frame or msg.is_extended_id or length is None or len(msg.data) != length
               or (msg.arbitration_id & 0x780 == COB_SDO_TX and msg.data[0] >> 5 == 7))
        if bad:
            with self._cond:
                self.counters.ignored_frames += 1

    def _on_receive_error(self, exc: Exception) -> None:
        with self._cond:
            self._lost = exc
            self._cond.notify_all()

    # --- sending, SDO ----------------------------------------------------------------------------
    def _check_link(self) -> None:
        if self._network is None:
            raise DeviceDisconnected(self.device, f"the CAN bus {self.device} is not open")
        if self._bus_off:
            raise DeviceDisconnected(self.device, f"bus-off on {self.device}")
        if self._lost is not None:
            raise DeviceDisconnected(self.device, f"receiving on {self.device} failed: {self._lost}")

    def _send(self, action: Callable[[], Any], what: str) -> None:
        try:
            action()
        except Exception as exc:
            self._check_link()
            raise DeviceDisconnected(self.device, f"cannot send {what} on {self.device}: {exc}") from None

    def _send_quiet(self, cob_id: int, data: bytes) -> None:
        """One frame handed to the interface with a short timeout; any failure ignored (emergency stop, close)."""
        network = self._network
        bus = None if network is None else network.bus
        if bus is None:
            return
        try:
            bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False), timeout=_QUIET_SEND_TIMEOUT)
        except Exception as exc:
            _log.debug("%s: frame 0x%03X not sent: %s", self.device, cob_id, exc)

    def _sdo(self, drive: _Drive, action: Callable[[], Any], what: str) -> Any:
        """Run an SDO exchange; its failures as the bench's errors, naming the drive and `what`."""
        self._check_link()
        self.counters.sdos += 1
        try:
            return action()
        except SdoAbortedError as exc:
            raise ProtocolError(self.device, f"{drive.label} refused {what}: {exc}") from None
        except SdoCommunicationError as exc:
            if "No SDO response" in str(exc):
                raise DeviceTimeout(self.device, f"{drive.label} did not answer the SDO for {what} within "
                                    f"{SDO_TIMEOUT:g} s ({SDO_TRIES} tries)") from None
            raise ProtocolError(self.device, f"{drive.label} answered the SDO for {what} wrongly: {exc}") from None
        except (can.CanError, OSError, RuntimeError) as exc:
            self._check_link()
            raise DeviceDisconnected(self.device, f"SDO for {what} to {drive.label} failed: {exc}") from None
        except Exception as exc:  # a malformed answer canopen could not parse
            raise ProtocolError(self.device, f"{drive.label} answered the SDO for {what} wrongly: {exc}") from None

    def _sdo_read(self, drive: _Drive, index: int, sub: int | None = None) -> int:
        obj = drive.node.sdo[index] if sub is None else drive.node.sdo[index][sub]
        where = f"0x{index:04X}" + ("" if sub is None else f":{sub}")
        return int(self._sdo(drive, lambda: obj.raw, f"the read of {where}"))

    def _sdo_write(self, drive: _Drive, index: int, sub: int | None, value: int) -> None:
        obj = drive.node.sdo[index] if sub is None else drive.node.sdo[index][sub]
        where = f"0x{index:04X}" + ("" if sub is None else f":{sub}")

        def write() -> None:
            obj.raw = value

        self._sdo(drive, write, f"the write of {where} = {value}")


__all__ = ["DEFAULT_PERIOD", "CanArmDriver", "CanCounters"]
