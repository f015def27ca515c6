"""The CAN arm driver's listener in canopen's place: only the profile's frames reach canopen.

canopen's own listener (`canopen.network.MessageListener`) hands every frame but error and remote
frames to its subscribers by the bare identifier, so a 29-bit or CAN FD frame whose ID equals a
profile COB-ID is taken as that drive's TPDO, EMCY or heartbeat; its heartbeat consumer takes a
frame of any length (its first byte); and a frame on the host's own RPDO COB-ID replaces the data
the host transmits (canopen subscribes every PDO map it saves), so one longer frame there made
the host send RPDOs of the wrong length for good; and a heartbeat whose state byte is no NMT
state made canopen's next NMT command to that node fail (it looks the state's name up), so the
driver could not start it again (all four found by benchmarks/fuzzing). This one passes on a
classic 11-bit data frame only when its COB-ID is one the driver receives and its length is the
profile's for that COB-ID, and a heartbeat only with an NMT state; the driver counts the others
(`ignored_frames`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

import can
import canopen
from canopen.nmt import NMT_STATES

from drivers.can_arm.profile import COB_HEARTBEAT

_log = logging.getLogger(__name__)


class ProfileListener(can.Listener):
    """Feeds `network` the frames whose COB-ID is in `lengths` with that data length (see the module)."""

    def __init__(self, network: canopen.Network, lengths: Mapping[int, int]) -> None:
        self.network = network
        self.lengths = lengths

    def on_message_received(self, msg: can.Message) -> None:
        """Pass the frame to canopen if it is the profile's; a callback's failure is logged, as canopen does."""
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
            return
        if self.lengths.get(msg.arbitration_id) != len(msg.data):
            return
        if msg.arbitration_id & 0x780 == COB_HEARTBEAT and msg.data[0] & 0x7F not in NMT_STATES:
            return
        try:
            self.network.notify(msg.arbitration_id, msg.data, msg.timestamp)
        except Exception as exc:  # as canopen's listener: a callback's failure must not end the receive thread
            _log.error("frame 0x%03X %s not handled: %s", msg.arbitration_id, bytes(msg.data).hex(), exc)

    def stop(self) -> None:
        """Nothing to release."""
