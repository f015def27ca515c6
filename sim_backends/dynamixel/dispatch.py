"""Routing host packets to the servos on the bus, and the status packets they answer with.

The rules of the e-manual's Protocol 2.0 page: a unicast instruction is executed by the servo
with that ID (and, silently, by servos with that Secondary(Shadow) ID, which never answer and
cannot write EEPROM); the broadcast ID 0xFE runs WRITE-like instructions on every servo without
replies, is ignored by READ, and makes every servo answer PING in ID order. SYNC/BULK READ are
answered in the order of the IDs in the packet; Fast Sync/Bulk Read are answered as one packet
(ID 0xFE, ERR ID DATA CRC per servo, each CRC running over everything before it, no stuffing)
whose LEN counts every listed servo, so a missing servo leaves it short. Status Return Level: 0
answers PING only, 1 PING and reads, 2 everything. A packet whose CRC failed is answered with CRC
Error by the servo its ID names (unicast only, within its Status Return Level), our reading of
the e-manual's error 0x03. Status packets from other devices (INST 0x55) are ignored.

The dispatcher does no I/O and keeps no clock: it is handed the servos that can hear the packet
(right baud rate, Protocol 2.0, not silent) and the bus time, and returns the replies and
whether the packet wrote Goal Position (the lockstep clock's tick).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from sim_backends.dynamixel.packet import (
    ACTION,
    BROADCAST_ID,
    BULK_READ,
    BULK_WRITE,
    CLEAR,
    CONTROL_TABLE_BACKUP,
    CRC_ERROR,
    FACTORY_RESET,
    FAST_BULK_READ,
    FAST_SYNC_READ,
    HEADER,
    INSTRUCTION_ERROR,
    PING,
    READ,
    REBOOT,
    REG_WRITE,
    STATUS,
    SYNC_READ,
    SYNC_WRITE,
    WRITE,
    CrcFailure,
    Packet,
    crc16,
    encode_status,
)
from sim_backends.dynamixel.servo import Servo

GOAL_POSITION = 116
READS = frozenset({READ, SYNC_READ, BULK_READ, FAST_SYNC_READ, FAST_BULK_READ})
GROUP = frozenset({SYNC_READ, SYNC_WRITE, FAST_SYNC_READ, BULK_READ, BULK_WRITE, FAST_BULK_READ})


@dataclass(frozen=True, slots=True)
class Reply:
    """A status packet to send after ``delay_s`` (the sender's Return Delay Time, simulated in lockstep) and
    ``late_s`` (an injected late reply: waited in either mode)."""

    servo_id: int
    delay_s: float
    data: bytes
    late_s: float = 0.0


@dataclass(frozen=True, slots=True)
class Outcome:
    """What one packet did: the replies, and whether it wrote Goal Position (116)."""

    replies: list[Reply]
    goal_written: bool = False


def answers(servo: Servo, instruction: int) -> bool:
    """Whether ``servo``'s Status Return Level lets it answer ``instruction``."""
    level = servo.status_return_level
    return instruction == PING or level >= 2 or (level == 1 and instruction in READS)


def _covers_goal(address: int, length: int) -> bool:
    return address <= GOAL_POSITION < address + length


def _u16(data: bytes, i: int) -> int:
    return data[i] | (data[i + 1] << 8)


class Dispatcher:
    """Executes one host packet on the servos that heard it."""

    def crc_failure(self, failure: CrcFailure, servos: Sequence[Servo]) -> Outcome:
        """A packet with a bad CRC: its addressee answers CRC Error (if it answers that instruction)."""
        if failure.id == BROADCAST_ID:
            return Outcome([])
        return Outcome([self._reply(s, CRC_ERROR) for s in servos
                        if s.id == failure.id and answers(s, failure.instruction)])

    def handle(self, packet: Packet, servos: Sequence[Servo], now: float) -> Outcome:
        """Execute ``packet`` on ``servos`` (those that heard it) at bus time ``now``."""
        inst = packet.instruction
        if inst == STATUS:
            return Outcome([])
        if packet.id == BROADCAST_ID:
            return self._broadcast(packet, servos, now)
        replies: list[Reply] = []
        goal = False
        for servo in servos:
            primary = servo.id == packet.id
            if not primary and servo.secondary_id != packet.id:
                continue
            servo.heard(now)
            # The reply follows the settings the packet found (ID, Return Delay Time, Status Return
            # Level): a servo whose ID or level is rewritten answers that write as it was.
            answer = primary and answers(servo, inst)
            sid, delay = servo.id, servo.return_delay_s
            if inst in GROUP:  # group instructions must be broadcast
                error, params, wrote = INSTRUCTION_ERROR, b"", False
            else:
                error, params, wrote = self._unicast(servo, packet, now, eeprom_allowed=primary)
            goal = goal or wrote
            if answer:
                replies.append(Reply(sid, delay, encode_status(sid, servo.status_error(error), params)))
        return Outcome(replies, goal or self._writes_goal(packet))

    @staticmethod
    def _writes_goal(packet: Packet) -> bool:
        p = packet.params
        return packet.instruction == WRITE and len(p) > 2 and _covers_goal(_u16(p, 0), len(p) - 2)

    @staticmethod
    def _reply(servo: Servo, error: int, params: bytes = b"") -> Reply:
        return Reply(servo.id, servo.return_delay_s, encode_status(servo.id, servo.status_error(error), params))

    def _unicast(self, servo: Servo, packet: Packet, now: float, *,
                 eeprom_allowed: bool = True) -> tuple[int, bytes, bool]:
        """(error, reply params, goal written) of a non-group instruction on one servo."""
        inst, p = packet.instruction, packet.params
        if inst == PING:
            error, data = servo.ping()
            return error, data, False
        if inst == READ:
            if len(p) != 4:
                return INSTRUCTION_ERROR, b"", False
            error, data = servo.read(_u16(p, 0), _u16(p, 2), now)
            return error, data, False
        if inst in (WRITE, REG_WRITE):
            if len(p) < 2:
                return INSTRUCTION_ERROR, b"", False
            if inst == WRITE:
                return servo.write(_u16(p, 0), p[2:], now, eeprom_allowed=eeprom_allowed), b"", False
            return servo.reg_write(_u16(p, 0), p[2:], now), b"", False
        if inst == ACTION:
            registered = servo.registered
            wrote = registered is not None and _covers_goal(registered[0], len(registered[1]))
            return servo.action(now), b"", wrote
        if inst == REBOOT:
            error = servo.status_error(0)
            servo.reboot(now)
            return error, b"", False
        if inst == FACTORY_RESET:
            if len(p) != 1:
                return INSTRUCTION_ERROR, b"", False
            return servo.factory_reset(p[0], now), b"", False
        if inst == CLEAR:
            return servo.clear(p, now), b"", False
        if inst == CONTROL_TABLE_BACKUP:
            return servo.backup(p, now), b"", False
        return INSTRUCTION_ERROR, b"", False

    def _broadcast(self, packet: Packet, servos: Sequence[Servo], now: float) -> Outcome:
        inst, p = packet.instruction, packet.params
        by_id = {s.id: s for s in servos}
        if inst == PING:
            for s in servos:
                s.heard(now)
            return Outcome([self._reply(s, *s.ping()) for s in sorted(servos, key=lambda s: s.id)])
        if inst == READ:
            return Outcome([])  # "Read Instructions are not executed when sent to the Broadcast ID"
        if inst in (SYNC_READ, FAST_SYNC_READ):
            if len(p) < 4:
                return Outcome([])
            address, length = _u16(p, 0), _u16(p, 2)
            entries = [(i, address, length) for i in p[4:]]
            return self._group_read(inst == FAST_SYNC_READ, entries, by_id, now)
        if inst in (BULK_READ, FAST_BULK_READ):
            entries = [(p[i], _u16(p, i + 1), _u16(p, i + 3)) for i in range(0, len(p) - 4, 5)]
            return self._group_read(inst == FAST_BULK_READ, entries, by_id, now)
        if inst == SYNC_WRITE:
            if len(p) < 4:
                return Outcome([])
            address, length = _u16(p, 0), _u16(p, 2)
            step = 1 + length
            for i in range(4, len(p) - step + 1, step):
                servo = by_id.get(p[i])
                if servo is not None:
                    servo.heard(now)
                    servo.write(address, p[i + 1 : i + step], now)
            return Outcome([], length > 0 and _covers_goal(address, length))
        if inst == BULK_WRITE:
            goal, i = False, 0
            while i + 5 <= len(p):
                sid, address, length = p[i], _u16(p, i + 1), _u16(p, i + 3)
                data = p[i + 5 : i + 5 + length]
                i += 5 + length
                if len(data) < length:
                    break
                goal = goal or (length > 0 and _covers_goal(address, length))
                servo = by_id.get(sid)
                if servo is not None:
                    servo.heard(now)
                    servo.write(address, data, now)
            return Outcome([], goal)
        if inst == FACTORY_RESET and p[:1] == b"\xff":
            return Outcome([])  # Reset All is never executed from the broadcast ID
        goal = self._writes_goal(packet)
        for servo in servos:
            servo.heard(now)
            if inst in (WRITE, REG_WRITE, ACTION, REBOOT, FACTORY_RESET, CLEAR, CONTROL_TABLE_BACKUP):
                _, _, wrote = self._unicast(servo, packet, now)
                goal = goal or wrote
        return Outcome([], goal)

    def _group_read(self, fast: bool, entries: list[tuple[int, int, int]], by_id: dict[int, Servo],
                    now: float) -> Outcome:
        """Sync/Bulk Read (one status packet per servo) or their Fast forms (one packet for all)."""
        parts: list[tuple[Servo, int, bytes, int]] = []
        for sid, address, length in entries:
            servo = by_id.get(sid)
            if servo is None:
                continue
            servo.heard(now)
            if not answers(servo, SYNC_READ):
                continue
            error, data = servo.read(address, length, now)
            parts.append((servo, servo.status_error(error), data, length))
        if not fast:
            return Outcome([Reply(s.id, s.return_delay_s, encode_status(s.id, err, data)) for s, err, data, _ in parts])
        if not parts:
            return Outcome([])
        length_field = 1 + sum(length + 4 for _, _, length in entries)
        if length_field > 0xFFFF:  # a reply longer than its 16-bit LEN can count: no servo can send it
            return Outcome([])
        frame = bytearray(HEADER + bytes((BROADCAST_ID,)) + length_field.to_bytes(2, "little") + bytes((STATUS,)))
        for servo, error, data, length in parts:
            frame += bytes((error, servo.id)) + data.ljust(length, b"\x00")[:length]
            frame += crc16(frame).to_bytes(2, "little")
        first = parts[0][0]
        return Outcome([Reply(first.id, first.return_delay_s, bytes(frame))])
