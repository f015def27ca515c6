"""`hil emulate`: serve an emulated device (on a pseudo-terminal, or a CAN bus over socketcand) until a signal
(`until_signal`)."""

from __future__ import annotations

import copy
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any, Protocol, TextIO

from sim_backends.pulse_card import FaultPlan, PulseCardEmulator


class _Served(Protocol):
    device_path: str

    def stop(self) -> None: ...

    def wait(self, timeout: float | None = None) -> bool: ...


@contextmanager
def until_signal() -> Iterator[threading.Event]:
    """While the block runs, SIGINT and SIGTERM set the yielded event instead of killing the process;
    the previous handlers are back afterwards. Every long-running `hil emulate` serves inside one."""
    stopped = threading.Event()

    def _stop(signum: int, frame: object) -> None:
        stopped.set()

    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stopped
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _serve_device(emulator: _Served, banner: str, summary: Callable[[], str], out: TextIO) -> int:
    """Print the device line and ``banner``, serve until a signal (or the emulator ends), stop, print ``summary()``."""
    try:
        with until_signal() as stopped:
            # The first line is a contract for scripts: "device: PATH".
            print(f"device: {emulator.device_path}", file=out, flush=True)
            print(banner, file=out, flush=True)
            while not stopped.is_set() and not emulator.wait(0.1):
                pass
    finally:
        emulator.stop()
        print(summary(), file=out, flush=True)
    return 0


def serve_pulse_card(axes: int, mode: str, seed: int, corrupt: float = 0.0, drop: float = 0.0,
                     out: TextIO = sys.stdout) -> int:
    """Start the emulated pulse card, print its device path, serve until SIGINT/SIGTERM.

    `corrupt` and `drop` are per-frame probabilities of a flipped bit and of a lost frame,
    applied to both directions, so a host's retransmission can be exercised by hand.
    """
    plan = FaultPlan(seed=seed, corrupt_rx=corrupt, corrupt_tx=corrupt, drop_rx=drop, drop_tx=drop)
    emulator = PulseCardEmulator(n_axes=axes, mode=mode, faults=plan).start()

    def summary() -> str:
        st = emulator.stats
        return (f"pulse-card emulator stopped: {st.rx_frames} frames received, {st.replies_sent} replies, "
                f"{st.crc_errors} CRC errors, {st.duplicates} duplicates, "
                f"{st.dropped_rx + st.dropped_tx} dropped and {st.corrupted_rx + st.corrupted_tx} corrupted by "
                "injection")

    return _serve_device(emulator, f"pulse-card emulator, {axes} axes, {mode} mode; Ctrl-C stops it",
                               summary, out)


def serve_dynamixel(ids: Sequence[int], mode: str, seed: int, corrupt: float = 0.0, drop: float = 0.0,
                    out: TextIO = sys.stdout) -> int:
    """Start an emulated Dynamixel bus of XM430-W350 servos, print its device path, serve until a signal.

    `corrupt` and `drop` are per-packet probabilities (instruction and status packets alike) of a
    flipped bit and of a lost packet; the servos come up at 1 Mbit/s, IDs `ids`, factory defaults.
    """
    from sim_backends.dynamixel import DynamixelBusEmulator, DynamixelFaultPlan, ServoSpec

    plan = DynamixelFaultPlan(seed=seed, corrupt_rx=corrupt, corrupt_tx=corrupt, drop_rx=drop, drop_tx=drop)
    emulator = DynamixelBusEmulator([ServoSpec(i) for i in ids], mode=mode, faults=plan).start()
    listed = ", ".join(map(str, ids))

    def summary() -> str:
        st = emulator.stats
        return (f"dynamixel bus emulator stopped: {st.rx_packets} packets received, {st.replies_sent} status "
                f"packets, {st.crc_errors} CRC errors, {st.dropped_rx + st.dropped_tx} dropped and "
                f"{st.corrupted_rx + st.corrupted_tx} corrupted by injection")

    banner = (f"dynamixel bus emulator, {len(ids)} servos XM430-W350 (IDs {listed}), Protocol 2.0 at "
              f"{emulator.baudrate} bit/s, {mode} mode; Ctrl-C stops it")
    return _serve_device(emulator, banner, summary, out)


#: the bus name the socketcand server serves the emulated arm's virtual channel under
CAN_BUS_NAME = "can0"


def can_drives(entry: Mapping[str, Any]) -> list[tuple[str, int]]:
    """The CiA 402 drives a `can_arm` [driver] table describes: (joint name or "gripper", node ID), bus order."""
    drives = [(str(j.get("name", f"joint {k + 1}")), int(j.get("node_id", 0)))
              for k, j in enumerate(entry.get("joints") or [])]
    gripper = entry.get("gripper")
    if isinstance(gripper, Mapping) and gripper.get("kind", "drive") == "drive":
        drives.append(("gripper", int(gripper.get("node_id", 0))))
    return drives


def can_entry_on_nodes(entry: Mapping[str, Any], nodes: Sequence[int] | None) -> dict[str, Any]:
    """`entry` (a `can_arm` [driver] table) with its drives, in bus order (joints, then a gripper drive),
    given node IDs `nodes`: fewer IDs keep only the first drives (a digital-output gripper goes with
    its joint); more IDs than drives is a ValueError. None: the table as it is."""
    out = copy.deepcopy(dict(entry))
    if nodes is None:
        return out
    drives = can_drives(out)
    if len(nodes) > len(drives):
        raise ValueError(f"the arm has {len(drives)} drives ({', '.join(name for name, _ in drives)}); --nodes lists "
                         f"{len(nodes)}")
    joints = list(out.get("joints") or [])
    kept = joints[:len(nodes)]
    for joint, node in zip(kept, nodes, strict=False):
        joint["node_id"] = node
    out["joints"] = kept
    gripper = out.get("gripper")
    if isinstance(gripper, Mapping):
        if gripper.get("kind", "drive") == "drive":
            if len(nodes) > len(joints):
                out["gripper"] = {**gripper, "node_id": nodes[len(joints)]}
            else:
                del out["gripper"]
        elif gripper.get("joint") not in {j.get("name") for j in kept}:
            del out["gripper"]
    return out


def serve_can(entry: Mapping[str, Any], nodes: Sequence[int] | None, mode: str, seed: int = 0, *,
              period_s: float = 0.02, corrupt: float = 0.0, drop: float = 0.0, port: int = 0,
              label: str = "can arm", out: TextIO = sys.stdout) -> int:
    """Start the emulated CAN arm `entry` describes on the drives' node IDs `nodes` (None: the
    table's), serve its virtual channel over socketcand on 127.0.0.1:`port` (0: a free port), print
    `device: socketcand:127.0.0.1:PORT/can0` first, then a banner; serve until SIGINT/SIGTERM, then
    print the counters.

    A bad entry or node list is a BenchConfigError (one line, exit 2).
    """
    from hil.run.config_files import BenchConfigError
    from sim_backends.emulated_arm import EmulatedArmError, EmulatorOptions, WireFaults, make_emulated_arm
    from sim_backends.socketcand_server import SocketcandError, SocketcandServer

    try:
        arm_entry = can_entry_on_nodes(entry, nodes)
        faults = WireFaults(corrupt=corrupt, drop=drop, seed=seed) if corrupt or drop else None
        arm = make_emulated_arm(arm_entry, EmulatorOptions(mode=mode, period_s=period_s, faults=faults, seed=seed))
    except (ValueError, TypeError, EmulatedArmError) as exc:
        raise BenchConfigError(f"emulate can: {exc}") from None
    interface, _, channel = arm.device.partition(":")
    if interface != "virtual" or not channel:
        raise BenchConfigError(f"emulate can: the emulated arm serves {arm.device!r}, not a virtual channel")
    drives = can_drives(arm_entry)
    arm.start()
    try:
        server = SocketcandServer({CAN_BUS_NAME: channel}, port=port).start()
    except SocketcandError as exc:
        arm.stop()
        raise BenchConfigError(f"emulate can: {exc}") from None
    listed = ", ".join(f"{name} {node}" for name, node in drives)
    banner = (f"emulated {label}: {len(drives)} CiA 402 drives (node IDs: {listed}) on virtual channel {channel}, "
              f"served by socketcand at {server.host}:{server.port} as bus {CAN_BUS_NAME}, {mode} mode; "
              "Ctrl-C stops it")
    try:
        with until_signal() as stopped:
            print(f"device: {server.device()}", file=out, flush=True)  # the first line: a contract for scripts
            print(banner, file=out, flush=True)
            while not stopped.wait(0.2):
                pass
    finally:
        server.stop()
        arm.stop()
        st = server.stats
        drive_stats = ", ".join(f"{k} {v:g}" for k, v in sorted(arm.stats().items()))
        print(f"can emulator stopped: socketcand {st.connections} connections, {st.frames_to_bus} frames to the bus, "
              f"{st.frames_to_clients} frames to clients, {st.unknown_commands} unknown commands, "
              f"{st.malformed} malformed, {st.garbage_bytes} garbage bytes, {st.oversize} oversize, "
              f"{st.slow_clients} slow clients dropped; drives: {drive_stats or 'no counters'}", file=out, flush=True)
    return 0
