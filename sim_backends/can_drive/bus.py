"""The emulated drives' side of a CAN bus: one python-can virtual bus, one thread, N drives.

`CanDriveBus(specs).start()` opens `can.Bus(interface="virtual", channel=...)` on a channel name
of its own (`device` is "virtual:<channel>", which a master in the same process opens: python-can's
virtual bus connects bus objects inside one process only), powers the drives on (each sends its
boot-up message) and serves them from a daemon thread: every frame is read in arrival order and
handed, under the bus's lock, to the drives it is addressed to (NMT, SYNC, SDO, RPDO, the host's
heartbeat), so a master's RPDOs and the SYNC after them are applied in the order it sent them and a
lockstep run is the same on every machine. In real-time mode the same thread runs the drives'
heartbeat producers and host-heartbeat consumers on the wall clock between frames.

Frames that are not ours (unknown COB-IDs, remote, error, extended or FD frames, an NMT command for
another node) and frames of ours that are malformed (a wrong DLC, garbage) are ignored and counted,
never raised. The link's faults (`CanFaultPlan`) act on every frame either way, before a drive sees
it and after a drive sent it; a silent drive hears and sends nothing; `bus_off` sends one error
frame (CAN_ERR_BUSOFF, 0x40 in its identifier) and silences its drives; `unplug` shuts the bus.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Self

import can

from sim_backends.can_drive.drive import NMT_COMMANDS, DriveCounters, DriveSpec, EmulatedDrive
from sim_backends.can_drive.faults import CanFaultPlan
from sim_backends.can_drive.objects import COB_HEARTBEAT, COB_NMT, COB_SDO_RX

_log = logging.getLogger(__name__)

CAN_ERR_BUSOFF = 0x40
"""The SocketCAN error class of a controller gone bus-off, in an error frame's identifier."""
MODES = ("lockstep", "realtime")
_RECV_TIMEOUT_S = 0.05
_REALTIME_TICK_S = 0.002
_channels = itertools.count(1)


def unique_channel() -> str:
    """A virtual-bus channel name no other bus in this process uses."""
    return f"can_arm-{os.getpid()}-{next(_channels)}-{os.urandom(3).hex()}"


@dataclass
class BusCounters:
    """The bus's own counters (the drives keep theirs)."""

    frames_received: int = 0
    """Every frame the bus read, before the link's receive faults."""
    frames_sent: int = 0
    unknown_frames: int = 0
    """Frames addressed to no drive: unknown COB-IDs, remote/error/extended frames, NMT for other nodes."""
    bad_broadcasts: int = 0
    """Broadcast frames (NMT, SYNC) with a wrong DLC or an unknown NMT command."""
    silent_ignored: int = 0
    """Frames a silent drive would have handled."""
    send_errors: int = 0
    bus_off_frames: int = 0
    internal_errors: int = 0
    """Exceptions caught while handling a frame (0 unless the emulator has a bug)."""


class CanDriveBus:
    """Emulated CiA 402 drives on a virtual CAN bus; ``with CanDriveBus([DriveSpec(1, "base")]) as bus:``."""

    def __init__(self, specs: Sequence[DriveSpec], *, mode: str = "lockstep", period_s: float = 0.02,
                 faults: CanFaultPlan | None = None, seed: int = 0, channel: str | None = None) -> None:
        """The drives, not yet on a bus (see `start`). ValueError on a bad mode or duplicate node IDs."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        ids = [s.node_id for s in specs]
        if len(set(ids)) != len(ids):
            raise ValueError(f"node IDs must be unique, got {ids}")
        self.mode = mode
        self.channel = channel or unique_channel()
        self._lock = threading.RLock()
        self._idle = threading.Condition(self._lock)
        self._faults = faults if faults is not None else CanFaultPlan(seed=seed)
        self._epoch_ns = time.monotonic_ns()
        self.counters = BusCounters()
        self.drives = tuple(EmulatedDrive(spec, period_s=period_s, lockstep=mode == "lockstep",
                                          transmit=self._sender(spec.node_id), clock_ns=self.now_ns)
                            for spec in specs)
        self._by_id = {d.node_id: d for d in self.drives}
        self._bus: can.BusABC | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False

    # ------------------------------------------------------------------ lifecycle

    @property
    def device(self) -> str:
        """The device string a master opens: "virtual:<channel>"."""
        return f"virtual:{self.channel}"

    @property
    def lock(self) -> threading.RLock:
        """Held while any drive changes state; hold it to read several things at once."""
        return self._lock

    @property
    def faults(self) -> CanFaultPlan:
        """The link's fault plan (change it while holding `lock`)."""
        return self._faults

    @property
    def running(self) -> bool:
        """True while the bus thread serves."""
        return self._thread is not None and self._thread.is_alive()

    def now_ns(self) -> int:
        """Wall-clock time since the bus was made [ns] (the real-time drives' clock)."""
        return time.monotonic_ns() - self._epoch_ns

    def drive(self, node_id: int) -> EmulatedDrive:
        """The drive with `node_id`."""
        try:
            return self._by_id[node_id]
        except KeyError:
            raise KeyError(f"no drive with node ID {node_id} (IDs: {sorted(self._by_id)})") from None

    def start(self) -> Self:
        """Open the bus, power the drives on (boot-up messages) and serve them; a second call is a no-op."""
        with self._lock:
            if self._bus is not None or self._closed:
                return self
            self._bus = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)
            for drive in self.drives:
                drive.power_on()
        self._thread = threading.Thread(target=self._serve, name=f"can-drives {self.channel}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and shut the bus (idempotent)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        with self._lock:
            self._closed = True
            if self._bus is not None:
                self._bus.shutdown()
                self._bus = None

    def unplug(self) -> None:
        """The bus goes away, as a pulled connector: nothing answers any more and the bus is shut."""
        self.stop()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ faults and test hooks

    def set_silent(self, node_ids: Sequence[int], silent: bool = True) -> None:
        """Drives that neither hear nor send anything (their motion stops with the SYNCs they miss)."""
        with self._lock:
            for node_id in node_ids:
                self.drive(node_id).silent = silent

    def bus_off(self, node_ids: Sequence[int]) -> None:
        """Bus-off: one error frame with CAN_ERR_BUSOFF, then those drives are silent."""
        with self._lock:
            if self._bus is not None:
                try:
                    self._bus.send(can.Message(is_error_frame=True, arbitration_id=CAN_ERR_BUSOFF))
                    self.counters.bus_off_frames += 1
                except can.CanError:
                    self.counters.send_errors += 1
            self.set_silent(node_ids)

    def wait_received(self, count: int, timeout: float = 5.0) -> bool:
        """Block until the bus has read and handled `count` frames in all; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._idle:
            while self.counters.frames_received < count:
                left = deadline - time.monotonic()
                if left <= 0 or not self.running:
                    return False
                self._idle.wait(min(left, 0.05))
        return True

    def totals(self) -> dict[str, int]:
        """The bus's counters, the drives' summed, and the link's (one consistent snapshot)."""
        with self._lock:
            out = dataclasses.asdict(self.counters)
            for field in dataclasses.fields(DriveCounters):
                out[field.name] = sum(getattr(d.counters, field.name) for d in self.drives)
            plan = self._faults
            out.update(dropped_rx=plan.dropped_rx, corrupted_rx=plan.corrupted_rx, dropped_tx=plan.dropped_tx,
                       corrupted_tx=plan.corrupted_tx)
            return out

    # ------------------------------------------------------------------ the thread

    def _serve(self) -> None:
        bus = self._bus
        realtime = self.mode == "realtime"
        timeout = _REALTIME_TICK_S if realtime else _RECV_TIMEOUT_S
        while not self._stop.is_set() and bus is not None:
            try:
                msg = bus.recv(timeout)
            except (can.CanError, ValueError, OSError):
                break  # the bus was shut under us (stop, unplug)
            with self._lock:
                if msg is not None:
                    try:
                        self._dispatch(msg)
                    except Exception:
                        self.counters.internal_errors += 1
                        _log.exception("emulated CAN drives: frame 0x%03X %s not handled", msg.arbitration_id,
                                       bytes(msg.data).hex())
                    self._idle.notify_all()
                if realtime:
                    now = self.now_ns()
                    for drive in self.drives:
                        if not drive.silent:
                            drive.service(now)

    def _sender(self, node_id: int) -> Callable[[int, bytes], bool]:
        def send(cob_id: int, data: bytes) -> bool:
            return self._send(node_id, cob_id, data)
        return send

    def _send(self, node_id: int, cob_id: int, data: bytes) -> bool:
        """A drive's frame onto the bus, through the link's faults (the drives send under the lock)."""
        bus = self._bus
        if bus is None or self._by_id[node_id].silent:
            return False
        if not self._faults.transmit(cob_id.to_bytes(2, "little") + data):
            return False
        delay = self._faults.take_delay()
        if delay:
            time.sleep(delay)  # an injected late frame (the bus thread waits, as a slow drive would)
        try:
            bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))
        except can.CanError:
            self.counters.send_errors += 1
            return False
        self.counters.frames_sent += 1
        return True

    def _dispatch(self, msg: can.Message) -> None:
        counters = self.counters
        counters.frames_received += 1
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
            counters.unknown_frames += 1
            return
        cob = msg.arbitration_id
        data = bytes(msg.data)
        if not self._faults.receive(cob.to_bytes(2, "little") + data):
            return
        if cob == COB_NMT:
            self._nmt(data)
            return
        handled = False
        for drive in self.drives:
            handler = self._route(drive, cob)
            if handler is None:
                continue
            handled = True
            if drive.silent:
                counters.silent_ignored += 1
            elif handler == "sync":
                if len(data) > 1:
                    counters.bad_broadcasts += 1
                    return  # one bad broadcast frame, counted once
                drive.on_sync()
            elif handler == "sdo":
                drive.on_sdo(data)
            elif handler == "rpdo":
                drive.on_rpdo(data)
            else:
                drive.on_heartbeat(data)
        if not handled:
            counters.unknown_frames += 1

    @staticmethod
    def _route(drive: EmulatedDrive, cob: int) -> str | None:
        if cob == drive.sync_cob():
            return "sync"
        if cob == COB_SDO_RX + drive.node_id:
            return "sdo"
        if cob == drive.rpdo_cob():
            return "rpdo"
        node, ms = drive.consumer()
        if ms and cob == COB_HEARTBEAT + node:
            return "heartbeat"
        return None

    def _nmt(self, data: bytes) -> None:
        counters = self.counters
        if len(data) != 2:
            counters.bad_broadcasts += 1
            return
        command, node_id = data
        targets = self.drives if node_id == 0 else tuple(d for d in self.drives if d.node_id == node_id)
        if not targets:
            counters.unknown_frames += 1
            return
        if command not in NMT_COMMANDS:
            counters.bad_broadcasts += 1
            return
        for drive in targets:
            if drive.silent:
                counters.silent_ignored += 1
            else:
                drive.on_nmt(command)
