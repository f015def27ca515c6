"""`hil conformance can DEVICE`: check that the drives on a CAN bus implement docs/can_arm_profile.md.

The checks never enable a drive: they write no controlword and no target, send no RPDO, and
refuse to write anything to a drive that is already Operation Enabled. They send NMT commands
(reset communication, start, enter pre-operational), SYNC, the host's heartbeat (node 127), and
SDOs that read objects or write communication objects -- the TPDO1 mapping and the producer
heartbeat time -- each restored to the value it had. A drive that is not Operation Enabled
cannot move, whatever its NMT state.

Checks, in order, each over every node that booted (details name the nodes that failed):

- `boot_up`: after NMT reset communication (0x82, all nodes) each node sends its boot-up message
  (COB 0x700 + id, one byte 0x00) within the boot timeout; without a node list, the nodes that
  boot are the ones checked;
- `device_type`: 0x1000 reads profile 402 (0x0192 in bits 0-15);
- `identity`: 0x1018:1..4 (vendor, product, revision, serial number) read;
- `statusword`: 0x6041 reads a CiA 402 state, and no drive is in Operation Enabled;
- `pdo_mapping`: TPDO1 disabled (bit 31 of 0x1800:1), 0x1A00 written to statusword (0x60410010)
  and position actual value (0x60640020), re-enabled, read back, and restored;
- `tpdo1`: with that mapping, NMT start and one SYNC at a time until the node sends TPDO1: six
  bytes whose statusword is the one SDO reads; then NMT enter pre-operational;
- `heartbeat`: each node's heartbeat (0x700 + id) is seen (0x1017 of 0 is set to 100 ms for the
  check and put back). SYNCs go out while waiting, since drives in lockstep count time in SYNCs.
"""

from __future__ import annotations

import socket
import struct
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TextIO

import can
import canopen
from canopen.objectdictionary import ObjectDictionary
from canopen.profiles.p402 import State402
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from drivers.can_arm.device import parse_device
from drivers.errors import DeviceDisconnected
from hil.tools.number_ranges import format_ranges
from hil.tools.pulse_card_conformance import CheckResult, print_results

PROFILE_402 = 0x0192
HOST_NODE_ID = 127
STATUSWORD_MAP = 0x60410010
POSITION_ACTUAL_MAP = 0x60640020
PDO_INVALID = 0x80000000
NMT_START, NMT_PRE_OPERATIONAL, NMT_RESET_COMMUNICATION = 0x01, 0x80, 0x82
NMT_STATE_NAMES = {0x00: "boot-up", 0x04: "stopped", 0x05: "operational", 0x7F: "pre-operational"}
CHECK_NAMES: tuple[str, ...] = ("boot_up", "device_type", "identity", "statusword", "pdo_mapping", "tpdo1",
                                "heartbeat")
"""Every check, in the order it runs."""
_DISCOVERY_QUIET_S = 0.5
_HOST_HEARTBEAT_S = 0.1
_SYNC_EVERY_S = 0.01
_CHECK_HEARTBEAT_MS = 100
_CONNECT_TIMEOUT_S = 2.0


class _Failed(Exception):
    """The bus did not conform; the message is the detail."""


def node_list(ids: Iterable[int]) -> str:
    """1, 2, 3, 5 -> "1-3, 5"."""
    return format_ranges(ids)


def nodes_text(ids: Iterable[int]) -> str:
    """"node 4" or "nodes 1-3, 5"."""
    ordered = sorted(set(ids))
    return f"node {ordered[0]}" if len(ordered) == 1 else f"nodes {node_list(ordered)}"


def state_402(statusword: int) -> str | None:
    """The CiA 402 state a statusword shows (canopen's State402 tables), None if none."""
    for state, (mask, value) in State402.SW_MASK.items():
        if statusword & mask == value:
            return state
    return None


def _abort_text(exc: Exception) -> str:
    if isinstance(exc, SdoAbortedError):
        return f"SDO abort 0x{exc.code:08X} ({SdoAbortedError.CODES.get(exc.code, 'unknown code')})"
    return f"no SDO answer ({exc})"


@dataclass
class _Session:
    """The bus under test: a canopen master (no object dictionaries; raw SDO), what the nodes sent."""

    device: str
    network: canopen.Network
    nodes: dict[int, canopen.RemoteNode] = field(default_factory=dict)
    booted: list[int] = field(default_factory=list)
    enabled: list[int] = field(default_factory=list)
    boot_ups: dict[int, float] = field(default_factory=dict)
    heartbeats: dict[int, list[tuple[float, int]]] = field(default_factory=dict)
    tpdo1: dict[int, bytes] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        node = can_id - 0x700
        now = time.monotonic()
        with self.lock:
            if len(data) == 1 and data[0] == 0:
                self.boot_ups.setdefault(node, now)
            elif len(data) == 1:
                self.heartbeats.setdefault(node, []).append((now, data[0] & 0x7F))

    def on_tpdo1(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self.lock:
            self.tpdo1[can_id - 0x180] = bytes(data)

    def node(self, node_id: int) -> canopen.RemoteNode:
        if node_id not in self.nodes:
            self.nodes[node_id] = self.network.add_node(canopen.RemoteNode(node_id, ObjectDictionary()))
        return self.nodes[node_id]

    def read(self, node_id: int, index: int, sub: int, fmt: str) -> int:
        where = f"node {node_id}: 0x{index:04X}:{sub}" if sub else f"node {node_id}: 0x{index:04X}"
        try:
            data = self.node(node_id).sdo.upload(index, sub)
        except (SdoAbortedError, SdoCommunicationError) as exc:
            raise _Failed(f"{where} not readable: {_abort_text(exc)}") from None
        size = struct.calcsize(fmt)
        if len(data) < size:
            raise _Failed(f"{where} answered {len(data)} byte(s), expected {size}")
        return int(struct.unpack_from(fmt, data)[0])

    def write(self, node_id: int, index: int, sub: int, fmt: str, value: int) -> None:
        if node_id in self.enabled:
            raise _Failed(f"node {node_id} is Operation Enabled: the checker writes nothing to an enabled drive")
        try:
            self.node(node_id).sdo.download(index, sub, struct.pack(fmt, value))
        except (SdoAbortedError, SdoCommunicationError) as exc:
            raise _Failed(f"node {node_id}: writing 0x{index:04X}:{sub} = 0x{value:X}: {_abort_text(exc)}") from None

    def nmt(self, command: int, node_id: int = 0) -> None:
        self.network.send_message(0, [command, node_id])

    def sync(self) -> None:
        self.network.send_message(0x80, b"")

    def require_booted(self) -> list[int]:
        if not self.booted:
            raise _Failed("skipped: no node booted")
        return self.booted


def _skipped(s: _Session, wanted: Sequence[int]) -> str:
    missing = sorted(set(wanted) - set(s.booted))
    return f"; {nodes_text(missing)} skipped (no boot-up)" if missing else ""


def _check_boot_up(s: _Session, wanted: Sequence[int] | None, boot_timeout: float) -> str:
    with s.lock:
        s.boot_ups.clear()
    s.nmt(NMT_RESET_COMMUNICATION)
    start = time.monotonic()
    deadline = start + boot_timeout
    while time.monotonic() < deadline:
        with s.lock:
            seen = dict(s.boot_ups)
        if wanted is not None and set(wanted) <= set(seen):
            break
        if wanted is None and seen and time.monotonic() - max(seen.values()) > _DISCOVERY_QUIET_S:
            break
        time.sleep(0.01)
    with s.lock:
        seen = dict(s.boot_ups)
    if wanted is None:
        s.booted = sorted(n for n in seen if 1 <= n <= 126)
        if not s.booted:
            raise _Failed(f"no node sent a boot-up message within {boot_timeout:g} s of NMT reset communication")
        return f"{nodes_text(s.booted)} booted after NMT reset communication"
    s.booted = [n for n in wanted if n in seen]
    missing = [n for n in wanted if n not in seen]
    if missing:
        raise _Failed(f"no boot-up from {nodes_text(missing)} within {boot_timeout:g} s of NMT reset "
                      f"communication" + (f" (booted: {node_list(s.booted)})" if s.booted else ""))
    slowest = max(seen[n] for n in wanted) - start
    return f"{nodes_text(wanted)} booted within {slowest * 1000:.0f} ms of NMT reset communication"


def _check_device_type(s: _Session) -> str:
    values: dict[int, list[int]] = {}
    wrong: list[str] = []
    for n in s.require_booted():
        value = s.read(n, 0x1000, 0, "<I")
        values.setdefault(value, []).append(n)
        if value & 0xFFFF != PROFILE_402:
            wrong.append(f"node {n} reads 0x{value:08X}")
    if wrong:
        raise _Failed("; ".join(wrong) + f": not profile 402 (0x{PROFILE_402:04X} in bits 0-15)")
    return "; ".join(f"0x{v:08X} (profile 402, type 0x{v >> 16:04X}) on {nodes_text(ns)}"
                     for v, ns in values.items())


def _check_identity(s: _Session) -> str:
    seen: dict[tuple[int, int], list[int]] = {}
    for n in s.require_booted():
        vendor, product, _revision, _serial = (s.read(n, 0x1018, sub, "<I") for sub in (1, 2, 3, 4))
        seen.setdefault((vendor, product), []).append(n)
    return "0x1018:1..4 read; " + "; ".join(f"vendor 0x{v:08X} product 0x{p:08X} on {nodes_text(ns)}"
                                           for (v, p), ns in seen.items())


def _check_statusword(s: _Session) -> str:
    states: dict[str, list[int]] = {}
    odd: list[str] = []
    for n in s.require_booted():
        word = s.read(n, 0x6041, 0, "<H")
        state = state_402(word)
        if state is None:
            odd.append(f"node {n} 0x{word:04X} is no CiA 402 state")
            continue
        states.setdefault(state, []).append(n)
    s.enabled = sorted(states.get("OPERATION ENABLED", []))
    if odd:
        raise _Failed("; ".join(odd))
    if s.enabled:
        raise _Failed(f"{nodes_text(s.enabled)} Operation Enabled: a drive must not be enabled before the host "
                      "enables it (the checker never disables one)")
    return "; ".join(f"{state} on {nodes_text(ns)}" for state, ns in states.items()) + " (none enabled)"


def _set_mapping(s: _Session, n: int, cob: int, entries: Sequence[int]) -> None:
    """The CiA 301 sequence: invalidate the PDO, clear the count, write the entries, set the count, validate."""
    s.write(n, 0x1800, 1, "<I", cob | PDO_INVALID)
    s.write(n, 0x1A00, 0, "<B", 0)
    for k, entry in enumerate(entries, start=1):
        s.write(n, 0x1A00, k, "<I", entry)
    s.write(n, 0x1A00, 0, "<B", len(entries))
    s.write(n, 0x1800, 1, "<I", cob)


def _read_mapping(s: _Session, n: int) -> tuple[int, list[int]]:
    cob = s.read(n, 0x1800, 1, "<I")
    count = s.read(n, 0x1A00, 0, "<B")
    return cob, [s.read(n, 0x1A00, k, "<I") for k in range(1, count + 1)]


def _check_pdo_mapping(s: _Session) -> str:
    wanted = [STATUSWORD_MAP, POSITION_ACTUAL_MAP]
    for n in s.require_booted():
        cob, entries = _read_mapping(s, n)
        valid_cob = cob & ~PDO_INVALID
        try:
            _set_mapping(s, n, valid_cob, wanted)
            back_cob, back = _read_mapping(s, n)
            if back != wanted or back_cob != valid_cob:
                raise _Failed(f"node {n}: TPDO1 reads back COB-ID 0x{back_cob:08X} mapping "
                              f"{', '.join(f'0x{e:08X}' for e in back) or 'empty'}; wrote 0x{valid_cob:08X} "
                              f"{', '.join(f'0x{e:08X}' for e in wanted)}")
        finally:
            _set_mapping(s, n, cob, entries)
        if _read_mapping(s, n) != (cob, entries):
            raise _Failed(f"node {n}: TPDO1 not restored to COB-ID 0x{cob:08X}")
    return (f"0x1A00 = 0x{STATUSWORD_MAP:08X}, 0x{POSITION_ACTUAL_MAP:08X} written, read back and restored on "
            f"{nodes_text(s.booted)}")


def _check_tpdo1(s: _Session) -> str:
    late: list[str] = []
    for n in s.require_booted():
        if n in s.enabled:
            raise _Failed(f"skipped: node {n} is Operation Enabled")
        cob, entries = _read_mapping(s, n)
        valid_cob = (cob & ~PDO_INVALID) & 0x7FF
        s.network.subscribe(valid_cob, s.on_tpdo1)
        try:
            _set_mapping(s, n, cob & ~PDO_INVALID, [STATUSWORD_MAP, POSITION_ACTUAL_MAP])
            with s.lock:
                s.tpdo1.pop(valid_cob - 0x180, None)
            s.nmt(NMT_START, n)
            data: bytes | None = None
            deadline = time.monotonic() + 1.0
            while data is None and time.monotonic() < deadline:
                s.sync()
                time.sleep(_SYNC_EVERY_S)
                with s.lock:
                    data = s.tpdo1.get(valid_cob - 0x180)
        finally:
            s.nmt(NMT_PRE_OPERATIONAL, n)
            time.sleep(0.02)
            s.network.unsubscribe(valid_cob, s.on_tpdo1)
            _set_mapping(s, n, cob, entries)
        if data is None:
            late.append(f"node {n}: no TPDO1 (COB 0x{valid_cob:03X}) within 1 s of SYNCs in NMT operational")
            continue
        if len(data) != 6:
            raise _Failed(f"node {n}: TPDO1 has {len(data)} bytes; statusword + position actual is 6")
        word, _position = struct.unpack("<Hi", data)
        sdo_word = s.read(n, 0x6041, 0, "<H")
        if state_402(word) != state_402(sdo_word):
            raise _Failed(f"node {n}: TPDO1 statusword 0x{word:04X}, SDO 0x6041 reads 0x{sdo_word:04X}")
    if late:
        raise _Failed("; ".join(late))
    return f"6 bytes (statusword, position actual) after SYNC from {nodes_text(s.booted)}; back to pre-operational"


def _check_heartbeat(s: _Session) -> str:
    periods: dict[int, int] = {}
    changed: list[int] = []
    nodes = s.require_booted()
    try:
        for n in nodes:
            periods[n] = s.read(n, 0x1017, 0, "<H")
            if periods[n] == 0:
                s.write(n, 0x1017, 0, "<H", _CHECK_HEARTBEAT_MS)
                changed.append(n)
        start = time.monotonic()
        longest = max(periods[n] or _CHECK_HEARTBEAT_MS for n in nodes)
        deadline = start + max(1.0, 3 * longest / 1000.0)
        seen: dict[int, int] = {}
        while time.monotonic() < deadline and len(seen) < len(nodes):
            s.sync()
            time.sleep(_SYNC_EVERY_S)
            with s.lock:
                for n in nodes:
                    fresh = [state for t, state in s.heartbeats.get(n, []) if t >= start]
                    if fresh:
                        seen[n] = fresh[-1]
    finally:
        for n in changed:
            s.write(n, 0x1017, 0, "<H", 0)
    missing = [n for n in nodes if n not in seen]
    if missing:
        raise _Failed(f"no heartbeat from {nodes_text(missing)} within {deadline - start:.1f} s")
    by_period: dict[int, list[int]] = {}
    for n in nodes:
        by_period.setdefault(periods[n], []).append(n)
    states = sorted({NMT_STATE_NAMES.get(v, f"0x{v:02X}") for v in seen.values()})
    text = "; ".join(f"every {p} ms from {nodes_text(ns)}" if p else
                     f"{nodes_text(ns)} (0x1017 was 0: set to {_CHECK_HEARTBEAT_MS} ms for the check, put back)"
                     for p, ns in by_period.items())
    return f"{text}; NMT state {', '.join(states)}"


def open_bus(device: str, bitrate: int) -> can.BusABC:
    """The bus `device` names (the driver's `parse_device`), open. A socketcand server is asked once
    first: python-can's client retries a refused connection for 10 s without a pause."""
    parsed = parse_device(device)
    if parsed.interface == "socketcand":
        try:
            socket.create_connection((parsed.host, parsed.port), timeout=_CONNECT_TIMEOUT_S).close()
        except OSError as exc:
            raise DeviceDisconnected(device, f"no socketcand server at {parsed.host}:{parsed.port} "
                                             f"({exc.strerror or exc})") from None
    return parsed.open(bitrate)


def can_conformance(device: str, nodes: Sequence[int] | None = None, *, bitrate: int = 1_000_000,
                    boot_timeout: float = 2.0) -> list[CheckResult]:
    """Run every check on the CAN bus `device` against `nodes` (None: the nodes that boot).

    Raises ConfigError for a bad device string, DeviceDisconnected if the bus cannot be opened.
    """
    bus = open_bus(device, bitrate)
    network = canopen.Network(bus)
    network.connect()
    host_heartbeat: can.CyclicSendTaskABC | None = None
    try:
        session = _Session(device, network)
        for n in range(1, 128):
            network.subscribe(0x700 + n, session.on_heartbeat)
        # the host's own heartbeat (0x77F, operational), as the driver produces it: a drive that watches
        # the host (0x1016) must not fault because a checker is on the bus
        host_heartbeat = bus.send_periodic(can.Message(arbitration_id=0x700 + HOST_NODE_ID, data=[0x05],
                                                       is_extended_id=False), _HOST_HEARTBEAT_S)
        checks: list[tuple[str, Callable[[], str]]] = [
            ("boot_up", lambda: _check_boot_up(session, nodes, boot_timeout)),
            ("device_type", lambda: _check_device_type(session)),
            ("identity", lambda: _check_identity(session)),
            ("statusword", lambda: _check_statusword(session)),
            ("pdo_mapping", lambda: _check_pdo_mapping(session)),
            ("tpdo1", lambda: _check_tpdo1(session)),
            ("heartbeat", lambda: _check_heartbeat(session)),
        ]
        results: list[CheckResult] = []
        for name, check in checks:
            try:
                detail = check()
                if name != "boot_up" and nodes is not None:
                    detail += _skipped(session, nodes)
                results.append(CheckResult(name, True, detail))
            except _Failed as failed:
                results.append(CheckResult(name, False, str(failed)))
            except (can.CanError, OSError) as exc:
                raise DeviceDisconnected(device, f"the bus failed during the checks ({exc})") from exc
        return results
    finally:
        if host_heartbeat is not None:
            host_heartbeat.stop()
        network.disconnect()


def run_can_conformance(device: str, nodes: Sequence[int] | None = None, as_json: bool = False,
                        out: TextIO | None = None, *, bitrate: int = 1_000_000, boot_timeout: float = 2.0) -> int:
    """`hil conformance can DEVICE`: run, print (one line or JSON object per check), 0 if all passed, else 1."""
    results = can_conformance(device, nodes, bitrate=bitrate, boot_timeout=boot_timeout)
    print_results(results, as_json, sys.stdout if out is None else out)
    return 0 if all(r.passed for r in results) else 1
