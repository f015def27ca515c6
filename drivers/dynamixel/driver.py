"""ArmDriver for an arm of Dynamixel servos (Protocol 2.0) over the official dynamixel-sdk.

One servo per joint, plus optionally a servo gripper in current-based position mode, on one bus
(a device path or a pyserial URL, opened by `UrlPortHandler`). Per control period the driver
sends exactly one instruction packet each way:

- `write`: ONE Sync Write of Goal Position (116, 4 bytes) to the joints and, in the periods after
  its target changed, the gripper (a squeezing jaw is not re-planned every period, see
  `_send_goals`). The SDK group objects are built at configure time; a period only fills numbers.
- `read`: ONE Sync Read (or, when configured and every servo's firmware has it, ONE Fast Sync
  Read: a single status packet from the whole bus) of the block 120..135 from every servo:
  Realtime Tick (120), Moving (122), Moving Status (123), Present PWM (124), Present Current (126),
  Present Velocity (128), Present Position (132). Hardware Error Status (70) is not contiguous with
  it (a block 70..135 would be 66 bytes a servo); instead every status packet's error byte carries
  the Alert bit, set while the servo has a hardware error, and only then the driver reads 70 from
  that servo (one more packet, on the fault path only).

Counts never leave the driver: `config.py` converts SI to counts, `_read` converts back.

`JointState.planned`: while a servo reports Moving = 1 (a profile in progress, or |velocity| above
its Moving Threshold) with its torque on, `planned` is its goal (where the accepted motion ends);
once Moving = 0 it is the present position and the velocity is reported as exactly 0 (what
remains is below the servo's own motion threshold). So a servo at rest reads
`velocities == 0 and planned == positions`, and one that is moving never does.

Faults: the Alert bit makes the driver read Hardware Error Status; each bit becomes a latched
fault named like `overload (id 3 elbow)` in `JointState.faults` (the base class then puts the
driver in ERROR with a DeviceFault), until `recover()` reboots the servo. Configure writes Shutdown
with every hardware error bit, so each of them latches and de-energises the servo. A tripped Bus
Watchdog (the host silent longer than `watchdog`) is `bus_watchdog (id N name)`: a Sync Write gets
no status, so a torqued servo that stays at rest off its goal is asked for its Bus Watchdog. A
status packet with an error number is a `ServoStatusError` (a ProtocolError naming the code, e.g.
`access`, and the ID); CRC Error is resent first (the instruction was damaged on the wire). A reply
that does not come or does not check out is retried `retries` times, then a DeviceTimeout naming
the servos that did not answer; a port that fails is DeviceDisconnected.

Stop: every joint's goal becomes where it can stop under its profile, the driver waits (bounded)
for Moving = 0 and switches the joints' torque off; the gripper keeps its torque and its goal, so
what it holds stays held (disable, emergency_stop and close release it).
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from dynamixel_sdk.robotis_def import (
    BROADCAST_ID,
)

from drivers.base import ArmDriver, JointSpec, JointState
from drivers.dynamixel.bus import BlockRead, BlockWrite, BusCounters, DynamixelBus
from drivers.dynamixel.config import DynamixelConfig, Servo
from drivers.dynamixel.control_table import (
    ACCELERATION_UNIT,
    CENTRE_COUNTS,
    CURRENT_UNIT,
    DRIVE_MODE_DEFAULT,
    RAD_PER_COUNT,
    REALTIME_TICK_MODULUS,
    SHUTDOWN_ALL,
    STATUS_RETURN_ALL,
    VELOCITY_UNIT,
    XM430_ITEMS,
    Item,
    hardware_error_names,
    model_name,
)
from drivers.errors import ConfigError, DeviceFault, DeviceTimeout, ProtocolError, TargetOutOfLimits
from drivers.pacing import Pacer

_log = logging.getLogger(__name__)

STATE_START = 120
"""First address of the per-period read block (Realtime Tick)."""
STATE_LENGTH = 16
"""Bytes of the block 120..135 (Realtime Tick .. Present Position)."""
_STATE = np.dtype([("tick", "<u2"), ("moving", "u1"), ("moving_status", "u1"), ("pwm", "<i2"), ("current", "<i2"),
                   ("velocity", "<i4"), ("position", "<i4")])
"""The block 120..135 of one servo, little-endian as on the wire."""
_REBOOT_WAIT_S = 2.0
"""How long `recover` waits for a rebooted servo to answer PING again."""
_ENABLE_TOLERANCE = 8
"""Counts a joint may sit outside its position limits at enable and still be held at the limit."""
_FAST_READ_STRIKES = 3
"""Periods in a row with no valid Fast Sync Read (while Sync Read works) before staying on Sync Read."""
_GRIPPER_SENDS = 3
"""Periods in which a changed gripper goal is sent (then left alone, so a squeeze is not re-planned)."""
_OFF_GOAL_COUNTS = 3
"""A servo at rest this far from its goal is not following it (blocked, or its Bus Watchdog tripped)."""
_OFF_GOAL_CHECK = (5, 50)
"""Read Bus Watchdog of a servo at rest off its goal after this many reads, then every this many."""



# --- the driver ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ServoInfo:
    """What PING said about a servo at open."""

    id: int
    name: str
    model_number: int
    firmware: int


class DynamixelDriver(ArmDriver):
    """A joint-per-servo Dynamixel arm (XM430-W350, Protocol 2.0) with an optional servo gripper."""

    def __init__(self, config: DynamixelConfig, device: str) -> None:
        joints = [JointSpec(j.name, j.lower, j.upper, j.rad_per_count, j.max_velocity) for j in config.joints]
        super().__init__(device, joints)
        self.config = config
        self.bus = DynamixelBus(device, config.baudrate, retries=config.retries,
                                latency_timer_ms=config.latency_timer * 1000.0,
                                names=dict(zip(config.ids, config.names, strict=True)))
        self.servo_info: dict[int, ServoInfo] = {}
        self.moving_threshold: dict[int, int] = {}
        self._servos: tuple[Servo, ...] = config.servos
        self._ids = config.ids
        self._n = len(config.joints)
        self._fast = False
        self._fast_failures = 0
        self._goal_write: BlockWrite | None = None
        self._joint_goal_write: BlockWrite | None = None
        self._sent_gripper: int | None = None
        self._gripper_sends = 0
        self._torque_write: BlockWrite | None = None
        self._joint_torque_write: BlockWrite | None = None
        self._state_read: BlockRead | None = None
        self._goals = np.full(len(self._ids), CENTRE_COUNTS, dtype=np.int64)
        self._torque_on: set[int] = set()
        self._held = np.zeros(len(self._ids), dtype=bool)  # the same as a mask in `ids` order
        self._faults: dict[int, tuple[str, ...]] = {}
        self._period = 0.02
        self._residual = np.zeros(self._n)
        # per-joint conversion, as arrays for the hot path
        self._sign = np.array([j.sign for j in config.joints], dtype=float)
        self._rad = np.array([j.rad_per_count for j in config.joints])
        self._vel = self._sign * VELOCITY_UNIT / np.array([float(j.gear) for j in config.joints])
        self._min = np.array([s.min_position for s in self._servos], dtype=np.int64)
        self._max = np.array([s.max_position for s in self._servos], dtype=np.int64)
        # the last reading, in counts (all servos)
        self._position = np.full(len(self._ids), CENTRE_COUNTS, dtype=np.int64)
        self._velocity = np.zeros(len(self._ids), dtype=np.int64)
        self._current = np.zeros(len(self._ids), dtype=np.int64)
        self._moving = np.zeros(len(self._ids), dtype=bool)
        self._moving_status = np.zeros(len(self._ids), dtype=np.int64)
        self._off_goal = np.zeros(len(self._ids), dtype=np.int64)
        self._host_time = 0.0
        self._have_reading = False  # a state block has been read (a late period can keep it)
        self.link.budget = config.late_budget
        self._tick_last: int | None = None
        self._tick_host = 0.0
        self._tick_total_ms = 0

    @classmethod
    def from_config(cls, entry: Mapping[str, Any], device: str) -> DynamixelDriver:
        """Factory used by `drivers.make_driver`."""
        return cls(DynamixelConfig.from_mapping(entry, source=f"dynamixel driver for {device}"), device)

    # --- description ------------------------------------------------------------------------
    @property
    def has_gripper(self) -> bool:
        """True when the configuration has a [driver.gripper] table."""
        return self.config.gripper is not None

    @property
    def counters(self) -> BusCounters:
        """The bus counters."""
        return self.bus.counters

    @property
    def fast_sync_read(self) -> bool:
        """True when the per-period read is a Fast Sync Read."""
        return self._fast

    @property
    def currents(self) -> np.ndarray:
        """Present Current of every servo at the last read [A], joints then gripper."""
        return self._current * CURRENT_UNIT

    @property
    def gripper_current(self) -> float | None:
        """The gripper servo's Present Current at the last read [A]."""
        return float(self._current[-1] * CURRENT_UNIT) if self.has_gripper else None

    def describe(self) -> dict[str, Any]:
        """Driver, device, every servo (ID, name, model, firmware), the read layout, the counters."""
        info = super().describe()
        info["servos"] = [
            {"id": s.id, "name": name, "model": s.model.name,
             **({"model_number": self.servo_info[s.id].model_number, "firmware": self.servo_info[s.id].firmware}
                if s.id in self.servo_info else {}),
             **({"moving_threshold": self.moving_threshold[s.id]} if s.id in self.moving_threshold else {})}
            for s, name in zip(self._servos, self.config.names, strict=True)
        ]
        info["read"] = (f"{'fast sync read' if self._fast else 'sync read'} of {STATE_LENGTH} bytes at "
                        f"{STATE_START} (tick, moving, moving status, PWM, current, velocity, position)")
        info["baudrate"] = self.config.baudrate
        info["counters"] = self.bus.counters.as_dict()
        return info

    def _label(self, dxl_id: int) -> str:
        return self.bus.label(dxl_id)

    def _fault_name(self, dxl_id: int, fault: str) -> str:
        return f"{fault} (id {dxl_id} {self.bus.names.get(dxl_id, '')})".replace(" )", ")")

    # --- lifecycle hooks --------------------------------------------------------------------
    def _on_open(self) -> None:
        self.bus.open()
        try:
            self._identify()
        except BaseException:
            self.bus.close()
            raise

    def _identify(self) -> None:
        missing: list[int] = []
        for servo, name in zip(self._servos, self.config.names, strict=True):
            try:
                number, firmware = self.bus.ping(servo.id)
            except DeviceTimeout:
                missing.append(servo.id)
                continue
            if number != servo.model.number:
                raise ConfigError(self.device, f"servo id {servo.id} ({name}) is model {model_name(number)}, "
                                  f"the config expects {servo.model.name} ({servo.model.number})")
            self.servo_info[servo.id] = ServoInfo(servo.id, name, number, firmware)
        if missing:
            tries = 1 + self.config.retries
            raise DeviceTimeout(self.device, f"{', '.join(self._label(i) for i in missing)} did not answer PING "
                                f"after {tries} tries at {self.config.baudrate} bit/s")
        self._fast = self._fast_possible()
        if self.config.fast_sync_read and not self._fast:
            old = [f"{self._label(s.id)} v{self.servo_info[s.id].firmware}" for s in self._servos
                   if self.servo_info[s.id].firmware < s.model.fast_sync_read_firmware]
            _log.info("%s: plain Sync Read: Fast Sync Read needs firmware 45+, %s", self.device, ", ".join(old))

    def _fast_possible(self) -> bool:
        """Fast Sync Read when configured and every servo's firmware answers it."""
        return self.config.fast_sync_read and all(
            s.id in self.servo_info and self.servo_info[s.id].firmware >= s.model.fast_sync_read_firmware
            for s in self._servos)

    def _build_groups(self) -> None:
        port, ph = self.bus.port, self.bus.ph
        self._goal_write = BlockWrite(port, ph, XM430_ITEMS["Goal Position"], self._ids)
        self._joint_goal_write = BlockWrite(port, ph, XM430_ITEMS["Goal Position"], self._ids[: self._n])
        self._torque_write = BlockWrite(port, ph, XM430_ITEMS["Torque Enable"], self._ids)
        self._joint_torque_write = BlockWrite(port, ph, XM430_ITEMS["Torque Enable"], self._ids[: self._n])
        self._joint_torque_write.fill([0] * self._n)
        self._state_read = BlockRead(port, ph, STATE_START, STATE_LENGTH, self._ids)

    def _on_configure(self) -> None:
        if self._state_read is None:
            self._build_groups()
        self._torque_off_confirmed(self._ids)  # EEPROM is writable only with torque off
        for servo in self._servos:
            self._configure_servo(servo)
        self._poll()
        self._goals[:] = np.clip(self._position, self._min, self._max)
        self._raise_faults()

    def _configure_servo(self, servo: Servo) -> None:
        """Write (where it differs) and verify every item the driver relies on, torque off."""
        t = servo.model.items
        dxl_id = servo.id
        # a servo at Status Return Level 0 or 1 does not answer a WRITE: one try, its silence tolerated
        level = t["Status Return Level"]
        with contextlib.suppress(DeviceTimeout):
            self.bus.write_item(dxl_id, level, STATUS_RETURN_ALL, retries=0)
        self._verify(servo, level, STATUS_RETURN_ALL)
        wanted: list[tuple[Item, int]] = [
            (t["Operating Mode"], servo.operating_mode),
            (t["Drive Mode"], DRIVE_MODE_DEFAULT),
            (t["Return Delay Time"], self.config.return_delay_counts),
            (t["Homing Offset"], servo.homing_offset_counts),
            (t["Shutdown"], SHUTDOWN_ALL),
            (t["Current Limit"], servo.current_limit),
            (t["Velocity Limit"], servo.velocity_limit),
            (t["Max Position Limit"], servo.max_position),
            (t["Min Position Limit"], servo.min_position),
            (t["Profile Acceleration"], servo.profile_acceleration),
            (t["Profile Velocity"], servo.profile_velocity),
        ]
        gripper = self.config.gripper
        if gripper is not None and dxl_id == gripper.id:
            wanted.append((t["Goal Current"], gripper.grasp_current_counts))
        for item, value in wanted:
            if self.bus.read_item(dxl_id, item) != value:
                self.bus.write_item(dxl_id, item, value)
                self._verify(servo, item, value)
        # Bus Watchdog: 0 clears a latched watchdog error, then the timeout (it runs only with torque on)
        self.bus.write_item(dxl_id, t["Bus Watchdog"], 0)
        self.bus.write_item(dxl_id, t["Bus Watchdog"], self.config.watchdog_counts)
        self._verify(servo, t["Bus Watchdog"], self.config.watchdog_counts)
        self.moving_threshold[dxl_id] = self.bus.read_item(dxl_id, t["Moving Threshold"])

    def _verify(self, servo: Servo, item: Item, value: int) -> None:
        got = self.bus.read_item(servo.id, item)
        if got != value:
            raise ConfigError(self.device, f"{self._label(servo.id)}: {item} reads {got} after writing {value}")

    def _set_torque(self, on: bool, ids: Sequence[int] | None = None) -> None:
        """Torque on/off in ONE Sync Write (all servos, or the joints only)."""
        assert self._torque_write is not None and self._joint_torque_write is not None
        if ids is None or tuple(ids) == self._ids:
            group, ids = self._torque_write, self._ids
        else:
            group = self._joint_torque_write
        group.fill([1 if on else 0] * len(group.ids))
        self.bus.sync_write(group, f"SYNC_WRITE Torque Enable = {int(on)}")
        self._mark_torque(group.ids, on)

    def _mark_torque(self, ids: Iterable[int], on: bool) -> None:
        """Remember which servos hold torque (a set, and a mask for the per-period read)."""
        if on:
            self._torque_on.update(ids)
        else:
            self._torque_on.difference_update(ids)
        self._held = np.array([dxl_id in self._torque_on for dxl_id in self._ids], dtype=bool)

    def _on_enable(self) -> None:
        self._poll()
        self._check_alerts()
        if self._faults:
            raise DeviceFault(self.device, f"cannot enable: latched {', '.join(self._fault_list())}",
                              self._fault_list())
        goals = self._position.copy()
        for k, servo in enumerate(self._servos):
            if servo.id in self._torque_on:  # still holding (the gripper after a stop): keep its goal
                goals[k] = self._goals[k]
                continue
            if k < self._n and not (servo.min_position - _ENABLE_TOLERANCE <= goals[k]
                                    <= servo.max_position + _ENABLE_TOLERANCE):
                joint = self.config.joints[k]
                raise TargetOutOfLimits(self.device, f"joint {joint.name} ({self._label(servo.id)}) is at "
                                        f"{joint.to_angle(int(goals[k])):.4f} rad, outside [{joint.lower}, "
                                        f"{joint.upper}]: bring it inside its limits by hand before enabling")
        self._goals[:] = np.clip(goals, self._min, self._max)
        gripper_held = self.has_gripper and self._ids[-1] in self._torque_on
        self._send_goals(gripper=not gripper_held)  # a jaw still squeezing is not re-planned
        gripper = self.config.gripper
        if gripper is not None:
            self.bus.write_item(gripper.id, gripper.servo.model["Goal Current"], gripper.grasp_current_counts)
        watchdog = XM430_ITEMS["Bus Watchdog"]
        for dxl_id in self._ids:  # clear a watchdog error left from before, then arm it
            self.bus.write_item(dxl_id, watchdog, 0)
            self.bus.write_item(dxl_id, watchdog, self.config.watchdog_counts)
        self._set_torque(True)
        off = self._torque_differs(self._ids, True)
        if off:
            self._check_alerts()
            if self._faults:
                raise DeviceFault(self.device, f"torque did not come on: {', '.join(self._fault_list())}",
                                  self._fault_list())
            raise ProtocolError(self.device, f"torque did not come on for {', '.join(self._label(i) for i in off)}")

    def _torque_differs(self, ids: Sequence[int], on: bool) -> list[int]:
        """The servos among `ids` whose Torque Enable does not read `on` (a Sync Write gets no status)."""
        torque = XM430_ITEMS["Torque Enable"]
        return [dxl_id for dxl_id in ids if self.bus.read_item(dxl_id, torque) != int(on)]

    def _torque_off_confirmed(self, ids: Sequence[int]) -> None:
        """Torque off in one Sync Write, read back; a servo still on gets one more (unicast) try."""
        self._set_torque(False, ids)
        for dxl_id in self._torque_differs(ids, False):
            self.bus.write_item(dxl_id, XM430_ITEMS["Torque Enable"], 0)

    def _on_disable(self) -> None:
        self._torque_off_confirmed(self._ids)

    def _on_stop(self) -> None:
        """Goal = where each joint can stop under its profile; wait for Moving = 0; torque off the joints.

        The gripper keeps its goal and its torque (current-based position at grasp_current), so what it
        holds stays held; its Bus Watchdog is switched off so that a quiet host does not make it let go.
        `disable()`, `emergency_stop()` and `close()` switch it off.
        """
        self._poll()
        self._raise_faults()
        n = self._n
        # stopping distance v^2 / 2a under Profile Acceleration, in counts, from the present velocity
        v = self._velocity[:n] * VELOCITY_UNIT / RAD_PER_COUNT
        a = np.array([s.profile_acceleration for s in self._servos[:n]]) * ACCELERATION_UNIT / RAD_PER_COUNT
        stop = self._position[:n] + np.rint(np.sign(v) * v * v / (2 * a)).astype(np.int64)
        self._goals[:n] = np.clip(stop, self._min[:n], self._max[:n])
        slowest = max(j.max_velocity / j.max_acceleration for j in self.config.joints)
        deadline = time.monotonic() + min(5.0, 2 * slowest + 0.5)
        pacer = Pacer(self._period)
        while True:
            self._send_goals(gripper=False)  # the gripper keeps its goal untouched (see _send_goals)
            self._poll()
            self._raise_faults()
            if not self._moving[:n].any():
                break
            if time.monotonic() > deadline:
                moving = [self.config.names[k] for k in range(n) if self._moving[k]]
                _log.warning("%s: controlled stop: %s still moving after %.1f s; torque off anyway",
                             self.device, ", ".join(moving), min(5.0, 2 * slowest + 0.5))
                break
            pacer.wait()
        self._torque_off_confirmed(self._ids[:n])
        gripper = self.config.gripper
        if gripper is not None and gripper.id in self._torque_on:
            self.bus.write_item(gripper.id, gripper.servo.model["Bus Watchdog"], 0)

    def _on_emergency_stop(self) -> None:
        """Torque off every servo on the bus at once: one broadcast WRITE (no status comes back)."""
        self._mark_torque(self._ids, False)
        self.bus.write_no_reply(BROADCAST_ID, XM430_ITEMS["Torque Enable"], 0)

    def _on_recover(self) -> None:
        """REBOOT every faulted servo, wait for it, re-configure the bus, verify the errors are gone."""
        if self._state_read is None:
            self._build_groups()
        hardware = XM430_ITEMS["Hardware Error Status"]
        errors = {dxl_id: self.bus.read_item(dxl_id, hardware) for dxl_id in self._ids}
        faulted = [dxl_id for dxl_id in self._ids if errors[dxl_id] or dxl_id in self._faults]
        self._torque_off_confirmed(self._ids)
        for dxl_id in faulted:
            self.bus.reboot(dxl_id)
        for dxl_id in faulted:
            self._await_reboot(dxl_id)
        for servo in self._servos:
            self._configure_servo(servo)
        still = {dxl_id: self.bus.read_item(dxl_id, hardware) for dxl_id in self._ids}
        bad = tuple(self._fault_name(i, f) for i, bits in still.items() if bits for f in hardware_error_names(bits))
        if bad:
            raise DeviceFault(self.device, f"still faulted after REBOOT: {', '.join(bad)}", bad)
        self._faults.clear()
        self.bus.alerts.clear()
        self._off_goal[:] = 0
        self._fast = self._fast_possible()  # a Fast Sync Read given up on a bad bus gets another chance
        self._fast_failures = 0
        self._tick_last = None
        self._poll()
        self._goals[:] = np.clip(self._position, self._min, self._max)

    def _await_reboot(self, dxl_id: int) -> None:
        deadline = time.monotonic() + _REBOOT_WAIT_S
        while True:
            try:
                self.bus.ping(dxl_id, retries=0)
                return
            except DeviceTimeout:
                if time.monotonic() > deadline:
                    raise DeviceTimeout(self.device, f"{self._label(dxl_id)} did not answer PING within "
                                        f"{_REBOOT_WAIT_S:.1f} s of its REBOOT") from None

    def _on_close(self) -> None:
        try:
            if self._torque_on and self.bus.is_open:
                self.bus.write_no_reply(BROADCAST_ID, XM430_ITEMS["Torque Enable"], 0, retries=0)
        except Exception:  # closing must not fail because the bus is gone
            pass
        finally:
            self._mark_torque(self._ids, False)
            self.bus.close()

    # --- per period -------------------------------------------------------------------------
    def goal_counts(self, targets: np.ndarray) -> np.ndarray:
        """Goal Position of joint targets [rad] (round half to even), inside the position limits."""
        n = self._n
        counts = np.rint(CENTRE_COUNTS + self._sign * targets / self._rad).astype(np.int64)
        return np.clip(counts, self._min[:n], self._max[:n])

    def _write(self, targets: np.ndarray, period: float, gripper: float | None) -> None:
        counts = self.goal_counts(targets)
        self._goals[: self._n] = counts
        self._residual = targets - self._sign * (counts - CENTRE_COUNTS) * self._rad
        if gripper is not None and self.config.gripper is not None:
            self._goals[self._n] = self.config.gripper.target_counts(gripper)
        if self.has_gripper and self._goals[-1] != self._sent_gripper:
            self._gripper_sends = _GRIPPER_SENDS
        self._send_goals(gripper=self._gripper_sends > 0)
        self._period = period

    def _send_goals(self, gripper: bool) -> None:
        """ONE Sync Write of Goal Position: the joints, and the gripper when `gripper` (its goal changed).

        A servo re-plans its profile on every Goal Position write; a jaw blocked by the object it
        holds would restart its profile from the contact point each period and squeeze with a
        fraction of grasp_current. So the gripper's goal goes out only when it changes, in the
        `_GRIPPER_SENDS` periods after the change (a Sync Write has no status: one lost packet must
        not lose the jaw's command for good). Both packets are built at configure time.
        """
        group = self._goal_write if gripper else self._joint_goal_write
        assert group is not None
        group.fill(self._goals[: len(group.ids)])
        self.bus.sync_write(group, "SYNC_WRITE Goal Position")
        if gripper and self.has_gripper:
            self._sent_gripper = int(self._goals[-1])
            self._gripper_sends = max(0, self._gripper_sends - 1)

    def link_stats(self) -> dict[str, int]:
        """The per-period exchange's health (`drivers.link_health`), its retries counted by the bus."""
        return {**self.link.stats(), "retries": self.bus.counters.retries}

    def _poll(self, per_period: bool = False) -> None:
        """One (Fast) Sync Read of the state block into the last reading (counts).

        `per_period` (read()): a read that got no valid reply in 1 + `retries` tries (each sized by the
        SDK on the wire time and the adapter's latency timer) is a late period (`drivers.link_health`):
        the last reading stands, and only more than `late_budget` of them in a row are the
        DeviceTimeout naming the silent servos. Retries are not cut at a share of the period: a
        lockstep servo answers the same whenever it is asked, so the run stays the same under load."""
        if self._state_read is None:
            self._build_groups()
        group = self._state_read
        assert group is not None
        try:
            try:
                self.bus.sync_read(group, self._fast)
                self._fast_failures = 0
            except DeviceTimeout:
                if not self._fast:
                    raise
                self._diagnose_fast_read()
        except DeviceTimeout as exc:
            if not (per_period and self._have_reading):
                raise
            self.link.late(exc.cause)
            return
        if per_period:
            self.link.on_time()
        self._have_reading = True
        self._host_time = time.monotonic()
        block = np.frombuffer(b"".join(group.data), dtype=_STATE)  # every servo's block in one go
        self._advance_tick(int(block["tick"][0]))
        self._moving = block["moving"] != 0
        self._moving_status = block["moving_status"]
        self._current = block["current"].astype(np.int64)
        self._velocity = block["velocity"].astype(np.int64)
        self._position = block["position"].astype(np.int64)

    def _diagnose_fast_read(self) -> None:
        """A Fast Sync Read failed every try: a plain Sync Read names the silent servos, or stands in.

        If every servo answers the plain Sync Read, this period's reading is that; after
        `_FAST_READ_STRIKES` such periods in a row the driver stays on plain Sync Read (until
        `recover`): a bus whose Fast Sync Read never works costs a few slow periods, not every one.
        """
        assert self._state_read is not None
        self.bus.sync_read(self._state_read, fast=False)  # raises DeviceTimeout naming who is silent
        self.bus.counters.fast_read_fallbacks += 1
        self._fast_failures += 1
        if self._fast_failures >= _FAST_READ_STRIKES:
            _log.warning("%s: no valid Fast Sync Read reply in %d periods although every servo answers Sync "
                         "Read; using plain Sync Read from now on", self.device, self._fast_failures)
            self._fast = False

    def _advance_tick(self, tick: int) -> None:
        """Unwrap Realtime Tick (ms, mod 32768) into a device clock; whole wraps from the host clock."""
        now = time.monotonic()
        if self._tick_last is None:
            # the first reading, or the servo's clock restarted (REBOOT): carry on from the host's clock
            self._tick_total_ms = tick if self._tick_host == 0.0 else (
                self._tick_total_ms + max(1, round((now - self._tick_host) * 1000.0)))
        else:
            delta = (tick - self._tick_last) % REALTIME_TICK_MODULUS
            elapsed_ms = (now - self._tick_host) * 1000.0
            wraps = max(0, round((elapsed_ms - delta) / REALTIME_TICK_MODULUS))
            self._tick_total_ms += delta + wraps * REALTIME_TICK_MODULUS
        self._tick_last = tick
        self._tick_host = now

    def _check_alerts(self) -> None:
        """Read Hardware Error Status of every servo that raised the Alert bit; latch the faults."""
        hardware = XM430_ITEMS["Hardware Error Status"]
        for dxl_id in sorted(self.bus.alerts):
            bits = self.bus.read_item(dxl_id, hardware)
            names = hardware_error_names(bits) or ("alert",)
            latched = self._faults.get(dxl_id, ())
            self._faults[dxl_id] = latched + tuple(n for n in names if n not in latched)

    def _fault_list(self) -> tuple[str, ...]:
        return tuple(self._fault_name(i, f) for i in self._ids for f in self._faults.get(i, ()))

    def _raise_faults(self) -> None:
        self._check_alerts()
        if self._faults:
            faults = self._fault_list()
            raise DeviceFault(self.device, f"latched {', '.join(faults)}", faults)

    def _check_following(self) -> None:
        """A torqued servo at rest away from its goal: blocked (the gripper's squeeze), or its Bus Watchdog
        tripped (the host fell silent for longer than `watchdog`) and it now refuses every goal. A
        Sync Write gets no status, so the driver asks Bus Watchdog, rarely: after a few such reads,
        then every 50."""
        off = (~self._moving) & (np.abs(self._goals - self._position) > _OFF_GOAL_COUNTS) & self._held
        if not off.any():
            self._off_goal[:] = 0
            return
        for k, dxl_id in enumerate(self._ids):
            if not off[k]:
                self._off_goal[k] = 0
                continue
            self._off_goal[k] += 1
            first, every = _OFF_GOAL_CHECK
            due = self._off_goal[k] == first or (self._off_goal[k] > first and (self._off_goal[k] - first) % every == 0)
            latched = self._faults.get(dxl_id, ())
            if due and self.bus.read_item(dxl_id, XM430_ITEMS["Bus Watchdog"]) == -1 and "bus_watchdog" not in latched:
                self._faults[dxl_id] = (*latched, "bus_watchdog")

    def _read(self) -> JointState:
        self._poll(per_period=True)
        if self.bus.alerts:
            self._check_alerts()
        if self._torque_on:
            self._check_following()
        n = self._n
        counts = self._position[:n]
        positions = self._sign * (counts - CENTRE_COUNTS) * self._rad
        moving = self._moving[:n]
        velocities = np.where(moving, self._velocity[:n] * self._vel, 0.0)
        goals = self._sign * (self._goals[:n] - CENTRE_COUNTS) * self._rad
        planned = np.where(moving & self._held[:n], goals, positions)
        gripper = self.config.gripper
        return JointState(
            stamp=self._tick_total_ms / 1000.0,
            host_time=self._host_time,
            positions=positions,
            velocities=velocities,
            faults=self._fault_list(),
            residual=self._residual.copy(),
            flags=("fast_sync_read",) if self._fast else (),
            gripper=None if gripper is None else gripper.closure(int(self._position[n])),
            planned=planned,
        )
