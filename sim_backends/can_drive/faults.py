"""Faults of the emulated CAN drives: the EMCY codes of profile section 6, and the link's fault plan.

The link. CAN frames carry a CRC checked by every controller: a frame with a flipped bit is never
delivered to any application; the receivers signal an error frame and the transmitter's controller
sends the frame again by itself (ISO 11898-1 automatic retransmission). So a corrupted frame
arrives intact, one frame time late, and is counted (`corrupted_*`, `retransmitted`): the master
never sees a wrong value and, at the rates a working bus has, no loss. A dropped frame (`drop`: a
receiver overrun, a frame the controller gave up on) is lost. `*_rx` acts on frames the drives
receive, `*_tx` on frames the drives send. Probabilities draw from one
seeded `random.Random` only when non-zero, so a seed gives the same losses on every run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sim_backends.link_faults import LinkFaults


@dataclass(frozen=True)
class DriveFault:
    """One fault a drive reports: its EMCY error code and error register (0x1001) value."""

    name: str
    code: int
    register: int


FOLLOWING_ERROR = DriveFault("following error", 0x8611, 0x20)
OVER_CURRENT = DriveFault("over-current", 0x2310, 0x02)
OVER_VOLTAGE = DriveFault("over-voltage", 0x3210, 0x04)
OVER_TEMPERATURE = DriveFault("over-temperature", 0x4310, 0x08)
HOST_HEARTBEAT_LOST = DriveFault("host heartbeat lost", 0x8130, 0x10)
ERROR_RESET = DriveFault("error reset", 0x0000, 0x00)
"""The EMCY a fault reset sends."""

DRIVE_FAULTS = {f.code: f for f in (FOLLOWING_ERROR, OVER_CURRENT, OVER_VOLTAGE, OVER_TEMPERATURE,
                                    HOST_HEARTBEAT_LOST)}
"""EMCY error code -> fault, for a master's decoding."""


def emcy_payload(fault: DriveFault) -> bytes:
    """The 8 EMCY bytes: error code U16 little-endian, error register U8, 5 manufacturer bytes (0)."""
    return fault.code.to_bytes(2, "little") + bytes([fault.register]) + bytes(5)


@dataclass
class CanFaultPlan(LinkFaults):
    """The CAN link's faults (`LinkFaults`: drop and corrupt, either way, seeded): a dropped frame is
    lost, a corrupted one is retransmitted by the controller and gets through (`retransmitted`)."""

    retransmitted: int = field(default=0, init=False)

    def receive(self, frame: bytes) -> bool:
        """Whether a frame the drives receive gets through (False: dropped)."""
        return self._through(self.on_rx(frame), frame)

    def transmit(self, frame: bytes) -> bool:
        """Whether a frame a drive sends gets through (False: dropped)."""
        return self._through(self.on_tx(frame), frame)

    def _through(self, wire: bytes | None, frame: bytes) -> bool:
        if wire is not None and wire != frame:
            self.retransmitted += 1  # the CRC failed everywhere; the sender's controller sent it again
        return wire is not None
