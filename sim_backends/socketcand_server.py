"""A socketcand server in this process: TCP clients on a python-can `virtual` channel.

python-can's `virtual` interface connects bus objects inside one process only, and this machine
has no vcan module, so a CAN bus emulated here (the emulated CiA 402 drives) would be out of
reach of any other process. `SocketcandServer` speaks the socketcand protocol (linux-can's
socketcand, doc/protocol.md and its state_*.c) over TCP, so python-can's `socketcand` client
interface -- and `canopen` on top of it -- can reach a virtual channel from another process:

    server = SocketcandServer("arm").start()      # serves virtual channel "arm" as bus "arm"
    server.device                                 # "socketcand:127.0.0.1:PORT/arm"
    can.Bus(interface="socketcand", host="127.0.0.1", port=server.port, channel="arm")

Each TCP client, once it has opened a bus, gets its own `VirtualBus` on the channel, as each
socketcand client gets its own CAN socket: what a client sends reaches every other bus object on
the channel (the emulated drives, other clients) but not itself, and what anyone else sends
reaches it.

The protocol (ASCII elements `< ... >`, no separators, nothing outside the brackets):

- on connect the server sends `< hi >`; mode NO_BUS;
- NO_BUS: `< open BUS >` (a bus the server serves, at most 16 characters) answers `< ok >` and
  enters BCM mode; an unknown bus answers `< error could not open bus >` and closes the
  connection. `< BUS B ... >` (bit timing) and `< BUS C ... >` (control modes) answer `< ok >`
  and change nothing (a virtual channel has no bit timing);
- every mode after open: `< rawmode >`, `< bcmmode >`, `< controlmode >` switch mode and answer
  `< ok >`; `< echo >` is answered with `< echo >`;
- RAW: `< send ID DLC B0 B1 ... >` (ID hex, 8 digits = 29-bit ID; DLC decimal 0..8; each byte 1
  or 2 hex digits), `< sendrtr ID DLC >`, `< fdsend ID FLAGS LEN B0 ... >` put a frame on the
  bus; every frame anyone else puts on the bus comes back as `< frame ID SECS.USECS DATA >` (ID
  `%03X` or `%08X`, DATA the bytes as contiguous `%02X`, the bus time stamp), a remote frame as
  `< rtr ID SECS.USECS DLC >`, an error frame as `< error CLASS SECS.USECS >` (CLASS the error
  class bits of its ID, `%03X`: bus-off is `< error 040 ... >`), a CAN FD frame as
  `< fdframe ID FLAGS SECS.USECS DATA >`;
- BCM: `send`, `sendrtr`; `< subscribe SECS USECS ID >` and `< filter SECS USECS ID DLC MASK... >`
  (only when the masked content or the DLC changes), both throttled to one frame per interval
  when it is not zero, `< unsubscribe ID >`; cyclic send jobs `< add SECS USECS ID DLC DATA... >`
  (first sent after one interval), `< update ID DLC DATA... >`, `< delete ID >`. Frames are
  reported as `< frame ID SECS.USECS B0 B1 ... >` (each byte `%02X `, as socketcand's BCM mode
  writes them). A mode switch drops the BCM jobs and subscriptions, as closing socketcand's BCM
  socket does;
- CONTROL: `< statistics MS >` sends `< stat RBYTES RPACKETS TBYTES TPACKETS >` every MS
  milliseconds (0 = off): the data bytes and frames this client received from the bus and sent;
- an unknown command is answered `< error unknown command >` (as socketcand does: python-can's
  client cannot parse that one, but it never sends an unknown command); a known command with bad
  arguments is ignored, as socketcand ignores it; bytes outside `< >` are dropped; an element
  longer than 8290 bytes (socketcand's MAXLEN) is dropped. All of these are counted (`stats`).
  Not implemented: ISO-TP mode and `muxfilter` (answered `< error unknown command >`), the UDP
  discovery beacon.

One thing python-can's client needs that the protocol does not say: it reads each handshake
answer (`< hi >`, `< ok >`) with a single `recv` and compares it exactly, so nothing may follow
the `< ok >` of `< rawmode >` in the same TCP segment. The server therefore holds a client's
first raw frames for `raw_start_delay` seconds (frames are kept, not dropped).

Threads: one accepts connections; each client has a reader (its commands) and a writer (bus to
TCP, cyclic jobs, statistics). A client that disconnects, resets, or does not read its frames for
`send_timeout` seconds is dropped; nothing a client sends can stop the server. `stop()` closes
every connection and joins every thread.
"""

from __future__ import annotations

import contextlib
import logging
import select
import socket
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Self

import can
from can.interfaces.virtual import VirtualBus

_log = logging.getLogger(__name__)

DEFAULT_PORT = 29536
"""socketcand's default TCP port."""
MAX_ELEMENT = 2 * 4095 + 100
"""socketcand's MAXLEN: the longest element it reads; a longer one is dropped here."""
MAX_BUS_NAME = 16
"""The longest bus name `< open BUS >` takes (socketcand's MAX_BUSNAME - 1)."""
FD_LENGTHS = frozenset((0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64))
CANFD_BRS = 0x01
CANFD_ESI = 0x02
_POLL_S = 0.05
_BATCH = 512


class SocketcandError(ValueError):
    """The server cannot be set up as asked (one line)."""


@dataclass
class SocketcandStats:
    """The server's counters, over every client since `start()`."""

    connections: int = 0
    """TCP clients accepted."""
    disconnects: int = 0
    """Clients gone (closed, reset, dropped, or closed by `stop()`)."""
    opens: int = 0
    """`< open BUS >` accepted."""
    refused_opens: int = 0
    """`< open BUS >` of a bus the server does not serve (answered with an error, then closed)."""
    frames_to_bus: int = 0
    """Frames clients put on the bus (`send`, `sendrtr`, `fdsend`, cyclic jobs)."""
    frames_to_clients: int = 0
    """Frames written to clients (`< frame >`, `< rtr >`, `< error >`, `< fdframe >`)."""
    commands: int = 0
    """Elements `< ... >` received."""
    unknown_commands: int = 0
    """Elements that are no command of their mode (answered `< error unknown command >`)."""
    malformed: int = 0
    """Commands with bad arguments (ignored, as socketcand does)."""
    garbage_bytes: int = 0
    """Bytes outside `< >`, dropped."""
    oversize: int = 0
    """Elements longer than MAX_ELEMENT, dropped."""
    slow_clients: int = 0
    """Clients dropped because they did not read their frames for `send_timeout` seconds."""
    bus_errors: int = 0
    """Frames the virtual bus refused."""

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _timestamp(msg: can.Message) -> str:
    micros = round((msg.timestamp or time.time()) * 1_000_000)
    seconds, micros = divmod(micros, 1_000_000)
    return f"{seconds}.{micros:06d}"


def _can_id(msg: can.Message) -> str:
    if msg.is_extended_id:
        return f"{msg.arbitration_id & 0x1FFFFFFF:08X}"
    return f"{msg.arbitration_id & 0x7FF:03X}"


def format_raw(msg: can.Message) -> str:
    """A bus frame as RAW mode reports it (socketcand's state_raw.c)."""
    if msg.is_error_frame:
        return f"< error {msg.arbitration_id & 0x1FFFFFFF:03X} {_timestamp(msg)} >"
    if msg.is_remote_frame:
        return f"< rtr {_can_id(msg)} {_timestamp(msg)} {msg.dlc} >"
    data = bytes(msg.data[:msg.dlc] if not msg.is_fd else msg.data).hex().upper()
    if msg.is_fd:
        flags = (CANFD_BRS if msg.bitrate_switch else 0) | (CANFD_ESI if msg.error_state_indicator else 0)
        return f"< fdframe {_can_id(msg)} {flags:02X} {_timestamp(msg)} {data} >"
    return f"< frame {_can_id(msg)} {_timestamp(msg)} {data} >"


def format_bcm(msg: can.Message) -> str:
    """A bus frame as BCM mode reports it (socketcand's state_bcm.c: `%02X ` per byte)."""
    data = "".join(f"{b:02X} " for b in bytes(msg.data[:msg.dlc]))
    return f"< frame {_can_id(msg)} {_timestamp(msg)} {data} >"


class _BadArguments(Exception):
    """A known command with arguments it does not take."""


def _hex(token: str, digits: int) -> int:
    if not 1 <= len(token) <= digits or any(c not in "0123456789abcdefABCDEF" for c in token):
        raise _BadArguments(token)
    return int(token, 16)


def _dec(token: str, high: int) -> int:
    digits = token.lstrip("0") or "0"  # counted before int(), which refuses over 4300 digits (ValueError)
    if not token.isascii() or not token.isdigit() or len(digits) > len(str(high)) or int(digits) > high:
        raise _BadArguments(token)
    return int(digits)


def _parse_id(token: str) -> tuple[int, bool]:
    """ID hex; 8 digits = an extended (29-bit) ID, as socketcand's `element_length(buf, n) == 8`."""
    value = _hex(token, 8)
    extended = len(token) == 8
    if value > (0x1FFFFFFF if extended else 0x7FF):
        raise _BadArguments(token)
    return value, extended


def _parse_frame(args: list[str], *, remote: bool = False) -> can.Message:
    """`ID DLC [B0 ...]` (`sendrtr`: `ID DLC`)."""
    if len(args) < 2:
        raise _BadArguments(" ".join(args))
    can_id, extended = _parse_id(args[0])
    dlc = _dec(args[1], 8)
    payload = args[2:]
    if remote:
        if payload:
            raise _BadArguments(" ".join(args))
        return can.Message(arbitration_id=can_id, is_extended_id=extended, is_remote_frame=True, dlc=dlc)
    if len(payload) != dlc:
        raise _BadArguments(" ".join(args))
    data = bytes(_hex(b, 2) for b in payload)
    return can.Message(arbitration_id=can_id, is_extended_id=extended, data=data, dlc=dlc)


def _parse_fd_frame(args: list[str]) -> can.Message:
    """`ID FLAGS LEN [B0 ...]`."""
    if len(args) < 3:
        raise _BadArguments(" ".join(args))
    can_id, extended = _parse_id(args[0])
    flags = _hex(args[1], 2)
    length = _dec(args[2], 64)
    if length not in FD_LENGTHS or len(args) - 3 != length:
        raise _BadArguments(" ".join(args))
    data = bytes(_hex(b, 2) for b in args[3:])
    return can.Message(arbitration_id=can_id, is_extended_id=extended, data=data, dlc=length, is_fd=True,
                       bitrate_switch=bool(flags & CANFD_BRS), error_state_indicator=bool(flags & CANFD_ESI))


def _interval(secs: str, usecs: str) -> float:
    return _dec(secs, 2**32 - 1) + _dec(usecs, 2**32 - 1) / 1e6


@dataclass
class _RxOp:
    """A BCM subscription (mask None) or content filter, throttled to one frame per `interval`."""

    interval: float
    mask: bytes | None = None
    last_sent: float = float("-inf")
    last_content: tuple[int, bytes] | None = None
    pending: can.Message | None = None


@dataclass
class _TxJob:
    """A BCM cyclic send job."""

    interval: float
    frame: can.Message
    due: float = 0.0


@dataclass
class _Client:
    """One TCP connection and, once it has opened a bus, its own bus object on the channel."""

    sock: socket.socket
    peer: str
    mode: str = "no_bus"
    bus: VirtualBus | None = None
    bus_name: str = ""
    buffer: bytearray = field(default_factory=bytearray)
    raw_since: float = 0.0
    raw_hold_until: float = 0.0
    rx_ops: dict[tuple[int, bool], _RxOp] = field(default_factory=dict)
    tx_jobs: dict[tuple[int, bool], _TxJob] = field(default_factory=dict)
    statistics_ms: int = 0
    statistics_due: float = 0.0
    rx_frames: int = 0
    rx_bytes: int = 0
    tx_frames: int = 0
    tx_bytes: int = 0
    closed: threading.Event = field(default_factory=threading.Event)
    state_lock: threading.Lock = field(default_factory=threading.Lock)
    send_lock: threading.Lock = field(default_factory=threading.Lock)
    threads: list[threading.Thread] = field(default_factory=list)


class SocketcandServer:
    """Serve virtual CAN channels of this process to socketcand clients over TCP.

    `channels`: a virtual channel name (served under the same bus name), or a mapping
    {bus name the clients open: virtual channel}. `port` 0 picks a free port; `port` says which
    was bound once `start()` returns. `raw_start_delay`: how long a client's first RAW frames are
    held after the `< ok >` of its `< rawmode >` (see the module's doc). `send_timeout`: a client
    that takes longer than this to accept its frames is dropped.
    """

    def __init__(self, channels: str | Mapping[str, str], host: str = "127.0.0.1", port: int = 0, *,
                 max_clients: int = 32, raw_start_delay: float = 0.05, send_timeout: float = 5.0) -> None:
        served = {channels: channels} if isinstance(channels, str) else dict(channels)
        if not served:
            raise SocketcandError("socketcand server: no channel to serve")
        for name in served:
            if not name or len(name) > MAX_BUS_NAME or not name.isascii() or any(
                    c.isspace() or c in "<>" for c in name):
                raise SocketcandError(f"socketcand server: bus name {name!r} is not 1-{MAX_BUS_NAME} ASCII characters "
                                      "without spaces or < >")
        if not 0 <= port <= 65535:
            raise SocketcandError(f"socketcand server: port {port} is not 0-65535")
        self.channels: dict[str, str] = served
        self.host = host
        self._requested_port = port
        self.max_clients = max_clients
        self.raw_start_delay = raw_start_delay
        self.send_timeout = send_timeout
        self.stats = SocketcandStats()
        self._stats_lock = threading.Lock()
        self._listener: socket.socket | None = None
        self._accept_thread: threading.Thread | None = None
        self._clients: list[_Client] = []
        self._clients_lock = threading.Lock()
        self._stopped = threading.Event()
        self.port = port

    # --- life cycle --------------------------------------------------------------------------------
    def start(self) -> Self:
        """Bind, listen, and serve in background threads; returns self."""
        if self._listener is not None:
            return self
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((self.host, self._requested_port))
        except OSError as exc:
            listener.close()
            raise SocketcandError(f"socketcand server: cannot listen on {self.host}:{self._requested_port} "
                                  f"({exc.strerror or exc})") from None
        listener.listen(16)
        listener.settimeout(_POLL_S * 4)
        self._listener = listener
        self.port = listener.getsockname()[1]
        self._stopped.clear()
        self._accept_thread = threading.Thread(target=self._accept_loop, name=f"socketcand:{self.port}",
                                               daemon=True)
        self._accept_thread.start()
        return self

    def stop(self) -> None:
        """Close every connection and the listening socket, join every thread (idempotent)."""
        self._stopped.set()
        if self._accept_thread is not None and self._accept_thread is not threading.current_thread():
            self._accept_thread.join(timeout=5.0)
        self._accept_thread = None
        if self._listener is not None:
            with contextlib.suppress(OSError):
                self._listener.close()
            self._listener = None
        with self._clients_lock:
            clients = list(self._clients)
        for client in clients:
            self._close(client)
        for client in clients:
            for thread in client.threads:
                if thread is not threading.current_thread():
                    thread.join(timeout=5.0)

    def wait(self, timeout: float | None = None) -> bool:
        """True once the server is stopped; waits up to `timeout` seconds for that."""
        return self._stopped.wait(timeout)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # --- what it serves ----------------------------------------------------------------------------
    @property
    def address(self) -> tuple[str, int]:
        return self.host, self.port

    def device(self, bus_name: str | None = None) -> str:
        """The bench's device string for a served bus: `socketcand:HOST:PORT/BUS` (default: the first)."""
        name = next(iter(self.channels)) if bus_name is None else bus_name
        if name not in self.channels:
            raise SocketcandError(f"socketcand server serves no bus {name!r} (it serves {', '.join(self.channels)})")
        return f"socketcand:{self.host}:{self.port}/{name}"

    @property
    def device_path(self) -> str:
        """The device string of the first bus (what `hil emulate` prints)."""
        return self.device()

    @property
    def client_count(self) -> int:
        with self._clients_lock:
            return len(self._clients)

    def _count(self, name: str, n: int = 1) -> None:
        with self._stats_lock:
            setattr(self.stats, name, getattr(self.stats, name) + n)

    # --- connections -------------------------------------------------------------------------------
    def _accept_loop(self) -> None:
        listener = self._listener
        assert listener is not None
        while not self._stopped.is_set():
            try:
                sock, peer = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                if self._stopped.is_set():
                    return
                time.sleep(_POLL_S)
                continue
            try:
                self._admit(sock, f"{peer[0]}:{peer[1]}")
            except Exception:  # never let one connection end the accept loop
                _log.exception("socketcand server: could not admit %s", peer)
                with contextlib.suppress(OSError):
                    sock.close()

    def _admit(self, sock: socket.socket, peer: str) -> None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # as socketcand sets it
        sock.settimeout(self.send_timeout)
        client = _Client(sock, peer)
        with self._clients_lock:
            full = len(self._clients) >= self.max_clients
            if not full:
                self._clients.append(client)
        self._count("connections")
        if full:
            with contextlib.suppress(OSError):
                sock.sendall(b"< error too many clients >")
            self._count("disconnects")
            sock.close()
            return
        if not self._write(client, "< hi >"):
            return
        reader = threading.Thread(target=self._read_loop, args=(client,), name=f"socketcand:{peer}:rx", daemon=True)
        writer = threading.Thread(target=self._write_loop, args=(client,), name=f"socketcand:{peer}:tx",
                                  daemon=True)
        client.threads = [reader, writer]
        reader.start()
        writer.start()

    def _close(self, client: _Client) -> None:
        with client.state_lock:
            if client.closed.is_set():
                return
            client.closed.set()
            bus, client.bus = client.bus, None
        with contextlib.suppress(OSError):
            client.sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            client.sock.close()
        if bus is not None:
            with contextlib.suppress(Exception):
                bus.shutdown()
        with self._clients_lock:
            if client in self._clients:
                self._clients.remove(client)
        self._count("disconnects")

    def _write(self, client: _Client, text: str) -> bool:
        """Send `text` whole; a client that fails or stalls is dropped (False)."""
        try:
            with client.send_lock:
                client.sock.sendall(text.encode("ascii"))
        except TimeoutError:
            self._count("slow_clients")
            self._close(client)
            return False
        except OSError:
            self._close(client)
            return False
        return True

    # --- client to server --------------------------------------------------------------------------
    def _read_loop(self, client: _Client) -> None:
        try:
            while not client.closed.is_set() and not self._stopped.is_set():
                try:
                    ready, _, _ = select.select([client.sock], [], [], _POLL_S * 4)
                except (OSError, ValueError):
                    break
                if not ready:
                    continue
                try:
                    data = client.sock.recv(65536)
                except (TimeoutError, BlockingIOError, InterruptedError):
                    continue
                except OSError:
                    break
                if not data:
                    break
                client.buffer += data
                for element in self._elements(client):
                    self._count("commands")
                    try:
                        self._command(client, element)
                    except _BadArguments:
                        self._count("malformed")
                    if client.closed.is_set():
                        return
        except Exception:  # a bug here must drop this client, not the server
            _log.exception("socketcand server: client %s", client.peer)
        finally:
            self._close(client)

    def _elements(self, client: _Client) -> list[str]:
        """The complete `< ... >` elements in the client's buffer (as socketcand's receive_command)."""
        out: list[str] = []
        buf = client.buffer
        while buf:
            start = buf.find(b"<")
            if start < 0:
                self._count("garbage_bytes", len(buf))
                buf.clear()
                break
            if start:
                self._count("garbage_bytes", start)
                del buf[:start]
            stop = buf.find(b">", 1)
            if stop < 0:
                if len(buf) > MAX_ELEMENT:
                    self._count("oversize")
                    buf.clear()
                break
            element = bytes(buf[:stop + 1])
            del buf[:stop + 1]
            if len(element) > MAX_ELEMENT:
                self._count("oversize")
                continue
            out.append(element.decode("ascii", errors="replace"))
        return out

    def _unknown(self, client: _Client) -> None:
        self._count("unknown_commands")
        self._write(client, "< error unknown command >")

    def _command(self, client: _Client, element: str) -> None:
        words = element[1:-1].split()
        if not words:
            self._unknown(client)
            return
        verb, args = words[0], words[1:]
        if client.mode == "no_bus":
            self._no_bus_command(client, verb, args)
            return
        if not args and verb in ("rawmode", "bcmmode", "controlmode"):
            self._switch(client, verb.removesuffix("mode"))
            return
        if verb == "echo" and not args:
            self._write(client, "< echo >")
            return
        if client.mode == "control":
            if verb == "statistics":
                if len(args) != 1:
                    raise _BadArguments(element)
                with client.state_lock:
                    client.statistics_ms = _dec(args[0], 2**32 - 1)
                    client.statistics_due = time.monotonic() + client.statistics_ms / 1000.0
                return
            self._unknown(client)
            return
        if verb == "send":
            self._to_bus(client, _parse_frame(args))
        elif verb == "sendrtr":
            self._to_bus(client, _parse_frame(args, remote=True))
        elif verb == "fdsend":
            self._to_bus(client, _parse_fd_frame(args))
        elif client.mode == "bcm" and verb in ("subscribe", "filter", "unsubscribe", "add", "update", "delete"):
            self._bcm_command(client, verb, args)
        else:
            self._unknown(client)

    def _no_bus_command(self, client: _Client, verb: str, args: list[str]) -> None:
        if verb == "open":
            if len(args) != 1:
                raise _BadArguments(verb)
            name = args[0]
            if name not in self.channels:
                self._count("refused_opens")
                self._write(client, "< error could not open bus >")
                self._close(client)
                return
            bus = VirtualBus(channel=self.channels[name], receive_own_messages=False)
            with client.state_lock:
                if client.closed.is_set():
                    bus.shutdown()
                    return
                client.bus, client.bus_name, client.mode = bus, name, "bcm"
            self._count("opens")
            self._write(client, "< ok >")
            return
        if verb in self.channels and args and args[0] in ("B", "C"):
            self._write(client, "< ok >")  # bit timing / control modes: nothing to set on a virtual channel
            return
        if args and args[0] in ("B", "C"):  # a configuration of a bus we do not serve: socketcand hangs up
            self._count("refused_opens")
            self._write(client, "< error could not open bus >")
            self._close(client)
            return
        self._unknown(client)

    def _switch(self, client: _Client, mode: str) -> None:
        with client.state_lock:
            client.mode = mode
            client.rx_ops.clear()  # socketcand closes its BCM socket on a mode switch: jobs and filters go
            client.tx_jobs.clear()
            client.statistics_ms = 0
            if mode == "raw":
                client.raw_since = time.time()
                client.raw_hold_until = time.monotonic() + self.raw_start_delay
        self._write(client, "< ok >")

    def _to_bus(self, client: _Client, msg: can.Message) -> None:
        bus = client.bus
        if bus is None:
            return
        try:
            bus.send(msg)
        except can.CanError:
            self._count("bus_errors")
            return
        client.tx_frames += 1
        client.tx_bytes += len(msg.data)
        self._count("frames_to_bus")

    def _bcm_command(self, client: _Client, verb: str, args: list[str]) -> None:
        now = time.monotonic()
        if verb in ("unsubscribe", "delete"):
            if len(args) != 1:
                raise _BadArguments(verb)
            key = _parse_id(args[0])
            with client.state_lock:
                (client.rx_ops if verb == "unsubscribe" else client.tx_jobs).pop(key, None)
            return
        if verb == "subscribe":
            if len(args) != 3:
                raise _BadArguments(verb)
            interval, key = _interval(args[0], args[1]), _parse_id(args[2])
            with client.state_lock:
                client.rx_ops[key] = _RxOp(interval)
            return
        if verb == "filter":
            if len(args) < 4:
                raise _BadArguments(verb)
            interval = _interval(args[0], args[1])
            mask_frame = _parse_frame(args[2:])
            with client.state_lock:
                client.rx_ops[(mask_frame.arbitration_id, mask_frame.is_extended_id)] = _RxOp(
                    interval, mask=bytes(mask_frame.data))
            return
        if verb == "add":
            if len(args) < 4:
                raise _BadArguments(verb)
            interval, frame = _interval(args[0], args[1]), _parse_frame(args[2:])
            with client.state_lock:
                client.tx_jobs[(frame.arbitration_id, frame.is_extended_id)] = _TxJob(interval, frame, now + interval)
            return
        # update: new content for an existing job, its timer untouched
        frame = _parse_frame(args)
        with client.state_lock:
            job = client.tx_jobs.get((frame.arbitration_id, frame.is_extended_id))
            if job is not None:
                job.frame = frame

    # --- server to client --------------------------------------------------------------------------
    def _write_loop(self, client: _Client) -> None:
        try:
            while not client.closed.is_set() and not self._stopped.is_set():
                bus = client.bus
                if bus is None:
                    client.closed.wait(_POLL_S)
                    continue
                now = time.monotonic()
                if client.mode == "raw" and now < client.raw_hold_until:
                    client.closed.wait(client.raw_hold_until - now)  # frames wait in the bus's queue
                    continue
                out: list[str] = []
                try:
                    msg = bus.recv(timeout=self._next_due(client, now))
                    while msg is not None:
                        self._render(client, msg, out)
                        if len(out) >= _BATCH:
                            break
                        msg = bus.recv(timeout=0)
                except can.CanError:  # the bus was shut down under us (the client is closing)
                    break
                self._due(client, time.monotonic(), out)
                if out:
                    frames = sum(1 for line in out if not line.startswith("< stat "))
                    if not self._write(client, "".join(out)):
                        break
                    self._count("frames_to_clients", frames)
        except Exception:
            _log.exception("socketcand server: client %s", client.peer)
        finally:
            self._close(client)

    def _next_due(self, client: _Client, now: float) -> float:
        with client.state_lock:
            dues = [job.due for job in client.tx_jobs.values() if job.interval > 0]
            dues += [op.last_sent + op.interval for op in client.rx_ops.values() if op.pending is not None]
            if client.statistics_ms:
                dues.append(client.statistics_due)
        return min([_POLL_S, *(max(0.0, d - now) for d in dues)])

    def _render(self, client: _Client, msg: can.Message, out: list[str]) -> None:
        client.rx_frames += 1
        client.rx_bytes += len(msg.data)
        mode = client.mode
        if mode == "raw":
            if (msg.timestamp or 0.0) >= client.raw_since:  # frames from before `< rawmode >` are not its
                out.append(format_raw(msg))
            return
        if mode != "bcm" or msg.is_error_frame or msg.is_remote_frame or msg.is_fd:
            return
        with client.state_lock:
            op = client.rx_ops.get((msg.arbitration_id, msg.is_extended_id))
            if op is None:
                return
            if op.mask is not None:
                content = (msg.dlc, bytes(a & b for a, b in zip(msg.data, op.mask, strict=False)))
                if content == op.last_content:
                    return
                op.last_content = content
            now = time.monotonic()
            if now - op.last_sent >= op.interval:
                op.last_sent, op.pending = now, None
                out.append(format_bcm(msg))
            else:
                op.pending = msg

    def _due(self, client: _Client, now: float, out: list[str]) -> None:
        """Cyclic jobs, throttled subscriptions and statistics whose time has come."""
        sends: list[can.Message] = []
        with client.state_lock:
            for job in client.tx_jobs.values():
                if job.interval > 0 and now >= job.due:
                    sends.append(job.frame)
                    # on time: the next tick one interval on; late by a whole interval or more (a busy
                    # machine): resynchronise to now instead of sending the missed ticks in a burst
                    job.due = job.due + job.interval if now < job.due + job.interval else now + job.interval
            for op in client.rx_ops.values():
                if op.pending is not None and now - op.last_sent >= op.interval:
                    out.append(format_bcm(op.pending))
                    op.last_sent, op.pending = now, None
            if client.statistics_ms and now >= client.statistics_due:
                out.append(f"< stat {client.rx_bytes} {client.rx_frames} {client.tx_bytes} {client.tx_frames} >")
                client.statistics_due = max(client.statistics_due + client.statistics_ms / 1000.0, now)
        for frame in sends:
            self._to_bus(client, frame)
