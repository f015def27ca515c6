"""A scripted serial device on a real pty, for tests of how hosts meet broken devices."""

from __future__ import annotations

import threading
from collections.abc import Callable

from drivers.pulse_card.wire import FrameParser
from sim_backends.pty_port import PtyPort


class ScriptedCard:
    """A card on a real pty whose receiver is the host's FrameParser (so: no inter-byte timeout).

    Every good frame goes to `reply(seq, cmd, payload)`, which returns the bytes to send;
    `link_errors(n)` hears of CRC errors.
    """

    def __init__(self, reply: Callable[[int, int, bytes], bytes],
                 link_errors: Callable[[int], None] | None = None) -> None:
        self.port = PtyPort()
        self.reply = reply
        self.link_errors = link_errors
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        parser = FrameParser()
        while not self._stop.is_set():
            before = parser.crc_errors
            frames = parser.feed(self.port.read(256, 0.002))
            if self.link_errors is not None and parser.crc_errors != before:
                self.link_errors(parser.crc_errors - before)
            for frame in frames:
                self.port.write(self.reply(frame.seq, frame.cmd, frame.payload))

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.port.close()
