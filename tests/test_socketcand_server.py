"""The socketcand server (sim_backends/socketcand_server.py): python-can's own `socketcand` client, in
this process and in another one, on a `virtual` channel of this process; raw TCP clients that
misbehave; the protocol's answers, byte for byte."""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import re
import socket
import struct
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from sim_backends.socketcand_server import SocketcandError, SocketcandServer, format_bcm, format_raw

ROOT = Path(__file__).resolve().parents[1]
N = 1000


@pytest.fixture
def channel(request: pytest.FixtureRequest) -> str:
    """A virtual channel of this test's own (virtual channels are process-wide)."""
    return f"t{abs(hash(request.node.nodeid)) % 10**8}"


@pytest.fixture
def server(channel: str) -> Iterator[SocketcandServer]:
    with SocketcandServer({"can0": channel}) as srv:
        yield srv


@pytest.fixture
def local(channel: str) -> Iterator[can.BusABC]:
    bus = can.Bus(interface="virtual", channel=channel)
    yield bus
    bus.shutdown()


def _client(server: SocketcandServer) -> can.BusABC:
    return can.Bus(interface="socketcand", host="127.0.0.1", port=server.port, channel="can0")


def _frames(i: int) -> can.Message:
    """Frame i of a test stream: standard and extended IDs, every DLC 0..8, the index in the data."""
    extended = i % 3 == 0
    data = ((i % 65536).to_bytes(2, "little") + bytes([i % 251, 0xFF, 0x00, 0x5A, 0xA5, i % 7]))[: i % 9]
    can_id = (0x1ABC0000 + i) if extended else (0x100 + i % 0x600)
    return can.Message(arbitration_id=can_id, is_extended_id=extended, data=data)


def _same(a: can.Message, b: can.Message) -> bool:
    return (a.arbitration_id, a.is_extended_id, bytes(a.data), a.dlc) == (
        b.arbitration_id, b.is_extended_id, bytes(b.data), b.dlc)


def _receive(bus: can.BusABC, n: int, timeout: float = 10.0) -> list[can.Message]:
    got: list[can.Message] = []
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        msg = bus.recv(0.2)
        if msg is not None:
            got.append(msg)
    return got


def _wait(predicate: object, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():  # type: ignore[operator]
            return True
        time.sleep(0.01)
    return False


class _Raw:
    """A bare TCP client that reads the server's elements one by one."""

    def __init__(self, server: SocketcandServer) -> None:
        self.sock = socket.create_connection(server.address, timeout=5.0)
        self.buf = b""

    def send(self, data: bytes | str) -> None:
        self.sock.sendall(data.encode() if isinstance(data, str) else data)

    def element(self, timeout: float = 5.0) -> str:
        self.sock.settimeout(timeout)
        while b">" not in self.buf:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise EOFError(self.buf)
            self.buf += chunk
        end = self.buf.index(b">") + 1
        element, self.buf = self.buf[:end], self.buf[end:]
        return element.decode()

    def quiet(self, wait: float = 0.2) -> bool:
        """Nothing more arrives within `wait` seconds."""
        self.sock.settimeout(wait)
        try:
            chunk = self.sock.recv(4096)
        except TimeoutError:
            return not self.buf
        self.buf += chunk
        return False

    def drain(self) -> None:
        """Forget whatever has arrived."""
        self.sock.settimeout(0.05)
        with contextlib.suppress(TimeoutError):
            while self.sock.recv(4096):
                pass
        self.buf = b""

    def closed_by_server(self, timeout: float = 5.0) -> bool:
        self.sock.settimeout(timeout)
        try:
            while chunk := self.sock.recv(4096):
                self.buf += chunk
        except ConnectionResetError:
            return True
        return True

    def raw(self, bus: str = "can0") -> None:
        assert self.element() == "< hi >"
        self.send(f"< open {bus} >")
        assert self.element() == "< ok >"
        self.send("< rawmode >")
        assert self.element() == "< ok >"

    def close(self, reset: bool = False) -> None:
        if reset:  # an RST, as a killed process or a pulled cable leaves
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        self.sock.close()


# --- python-can's client, this process -------------------------------------------------------------
def test_python_can_client_both_directions_no_loss_with_timestamps(server: SocketcandServer,
                                                                   local: can.BusABC) -> None:
    client = _client(server)
    try:
        sent = [_frames(i) for i in range(N)]
        before = time.time()
        for msg in sent:
            local.send(msg)
        got = _receive(client, N)
        assert len(got) == N
        assert all(_same(a, b) for a, b in zip(sent, got, strict=True))
        assert all(before - 1 <= m.timestamp <= time.time() + 1 for m in got)
        assert [m.timestamp for m in got] == sorted(m.timestamp for m in got)

        for msg in sent:
            client.send(msg)
        back = _receive(local, N)
        assert len(back) == N
        assert all(_same(a, b) for a, b in zip(sent, back, strict=True))
        assert all(m.timestamp > 0 for m in back)
        assert local.recv(0.2) is None and client.recv(0.2) is None  # nobody hears their own frames
    finally:
        client.shutdown()
    assert _wait(lambda: server.client_count == 0)
    assert server.stats.frames_to_bus == N and server.stats.frames_to_clients == N
    assert server.stats.malformed == server.stats.unknown_commands == server.stats.garbage_bytes == 0


def test_several_clients_hear_each_other_and_the_bus(server: SocketcandServer, local: can.BusABC) -> None:
    a, b = _client(server), _client(server)
    try:
        a.send(can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False))
        for bus in (b, local):
            msg = bus.recv(2.0)
            assert msg is not None and msg.arbitration_id == 0x181 and bytes(msg.data) == b"\x01\x02"
        local.send(can.Message(arbitration_id=0x701, data=b"\x05", is_extended_id=False))
        for bus in (a, b):
            msg = bus.recv(2.0)
            assert msg is not None and msg.arbitration_id == 0x701 and bytes(msg.data) == b"\x05"
        assert a.recv(0.2) is None  # a does not hear its own frame
    finally:
        a.shutdown()
        b.shutdown()


# --- python-can's client, another process ----------------------------------------------------------
_PEER = textwrap.dedent("""
    import json, sys, time
    import can
    host, port, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    bus = can.Bus(interface="socketcand", host=host, port=port, channel="can0")
    print("ready", flush=True)
    for i in range(n):
        bus.send(can.Message(arbitration_id=0x200 + i % 0x100, data=i.to_bytes(4, "little"), is_extended_id=False))
    got, deadline = [], time.monotonic() + 20
    while len(got) < n and time.monotonic() < deadline:
        m = bus.recv(0.5)
        if m is not None:
            got.append(m)
    print(json.dumps({"count": len(got),
                      "ids": [m.arbitration_id for m in got], "ext": [m.is_extended_id for m in got],
                      "data": [bytes(m.data).hex() for m in got], "stamps": [m.timestamp for m in got]}), flush=True)
    bus.shutdown()
""")


def test_python_can_client_in_another_process(server: SocketcandServer, local: can.BusABC) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    peer = subprocess.Popen([sys.executable, "-c", _PEER, "127.0.0.1", str(server.port), str(N)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        assert peer.stdout is not None
        assert peer.stdout.readline().strip() == "ready"
        got = _receive(local, N, timeout=20)
        assert len(got) == N
        assert [m.arbitration_id for m in got] == [0x200 + i % 0x100 for i in range(N)]
        assert [int.from_bytes(m.data, "little") for m in got] == list(range(N))
        sent = [_frames(i) for i in range(N)]
        before = time.time()
        for msg in sent:
            local.send(msg)
        report = json.loads(peer.stdout.readline())
        assert peer.wait(timeout=20) == 0
    finally:
        if peer.poll() is None:
            peer.kill()
            peer.wait()
    assert report["count"] == N
    assert report["ids"] == [m.arbitration_id for m in sent] and report["ext"] == [m.is_extended_id for m in sent]
    assert report["data"] == [bytes(m.data).hex() for m in sent]
    assert all(before - 1 <= t <= time.time() + 1 for t in report["stamps"])
    assert _wait(lambda: server.client_count == 0)


# --- misbehaving clients ---------------------------------------------------------------------------
def test_garbage_never_crashes_the_server(server: SocketcandServer, local: can.BusABC) -> None:
    raw = _Raw(server)
    assert raw.element() == "< hi >"
    raw.send(b"\x00\xff\xfe no brackets at all \r\n")
    raw.send("< >")
    assert raw.element() == "< error unknown command >"
    raw.send("< frobnicate 1 2 3 >")
    assert raw.element() == "< error unknown command >"
    raw.send("< send 123 1 11 >")  # no bus opened yet
    assert raw.element() == "< error unknown command >"
    raw.send("< open can0 >")
    assert raw.element() == "< ok >"
    raw.send("< rawmode >")
    assert raw.element() == "< ok >"
    for bad in ("< send >", "< send 123 >", "< send 123 9 1 2 3 4 5 6 7 8 9 >", "< send 123 2 11 >",
                "< send 123 1 111 >", "< send XYZ 1 11 >", "< send 800 0 >", "< send 20000000 0 >",
                "< send 123 -1 >", "< send 123 1 zz >", "< sendrtr 123 2 11 >", "< fdsend 123 0 9 1 >"):
        raw.send(bad)
    raw.send("<" + "A" * 100_000)  # a huge unterminated element
    raw.send(">")  # ... and the rest of it
    raw.send(b"< \xc3\xa9\xff >")
    assert raw.element() == "< error unknown command >"
    raw.send("< send 123 2 a BC >< send 1ABCDEF0 0 >")  # two good ones in one segment, after all that
    got = _receive(local, 2, timeout=5)
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got] == [
        (0x123, False, b"\x0a\xbc"), (0x1ABCDEF0, True, b"")]
    assert raw.quiet()  # bad arguments are ignored without an answer, as socketcand does
    st = server.stats
    assert st.malformed == 12 and st.unknown_commands == 4 and st.oversize >= 1 and st.garbage_bytes > 0
    assert st.frames_to_bus == 2
    raw.close()
    client = _client(server)  # and it still serves a well-behaved client
    try:
        local.send(can.Message(arbitration_id=0x321, data=b"\x07", is_extended_id=False))
        msg = client.recv(2.0)
        assert msg is not None and msg.arbitration_id == 0x321
    finally:
        client.shutdown()


@pytest.mark.parametrize("reset", [False, True], ids=["fin", "rst"])
def test_a_client_that_disconnects_mid_stream_is_dropped_cleanly(server: SocketcandServer, local: can.BusABC,
                                                                 reset: bool) -> None:
    raw = _Raw(server)
    raw.raw()
    stop = threading.Event()

    def flood() -> None:
        i = 0
        while not stop.is_set():
            local.send(_frames(i))
            i += 1
            if i % 50 == 0:
                time.sleep(0.001)

    flooder = threading.Thread(target=flood, daemon=True)
    flooder.start()
    try:
        assert raw.element().startswith("< frame ")
        raw.send("< send 12")  # half a command, then gone
        raw.close(reset=reset)
        assert _wait(lambda: server.client_count == 0)
        assert server.stats.disconnects == 1
        client = _client(server)  # the server goes on
        try:
            assert client.recv(2.0) is not None
        finally:
            client.shutdown()
    finally:
        stop.set()
        flooder.join()
    assert _wait(lambda: server.client_count == 0)


def test_a_client_that_stops_reading_is_dropped(channel: str, local: can.BusABC) -> None:
    with SocketcandServer({"can0": channel}, send_timeout=0.3) as server:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect(server.address)
        sock.sendall(b"< open can0 >< rawmode >")
        time.sleep(0.2)  # then never reads again
        deadline = time.monotonic() + 30
        i = 0
        while server.stats.slow_clients == 0 and time.monotonic() < deadline:
            for _ in range(500):
                local.send(_frames(i))
                i += 1
            time.sleep(0.01)
        assert server.stats.slow_clients == 1
        assert _wait(lambda: server.client_count == 0)
        sock.close()


# --- the protocol, byte for byte -------------------------------------------------------------------
def test_handshake_open_refused_and_echo(server: SocketcandServer) -> None:
    raw = _Raw(server)
    assert raw.element() == "< hi >"
    raw.send("< open vcan9 >")
    assert raw.element() == "< error could not open bus >"
    assert raw.closed_by_server()
    raw.close()
    raw = _Raw(server)
    assert raw.element() == "< hi >"
    raw.send("< can0 B 1000000 0 0 0 0 0 0 0 >")  # bit timing: accepted, nothing to set
    assert raw.element() == "< ok >"
    raw.send("< open can0 >")
    assert raw.element() == "< ok >"
    raw.send("< echo >")
    assert raw.element() == "< echo >"
    raw.send("< rawmode >")
    assert raw.element() == "< ok >"
    raw.send("< echo >")
    assert raw.element() == "< echo >"
    raw.send("< subscribe 0 0 123 >")  # a BCM command: not in RAW mode
    assert raw.element() == "< error unknown command >"
    raw.send("< isotpmode >")
    assert raw.element() == "< error unknown command >"
    raw.close()
    assert server.stats.refused_opens == 1 and server.stats.opens == 1


def test_raw_mode_frame_formats(server: SocketcandServer, local: can.BusABC) -> None:
    raw = _Raw(server)
    raw.raw()
    local.send(can.Message(arbitration_id=0x12, data=b"\x01\xab", is_extended_id=False))
    local.send(can.Message(arbitration_id=0x1F, data=b"", is_extended_id=True))
    local.send(can.Message(arbitration_id=0x40, is_error_frame=True, dlc=8, data=bytes(8)))  # bus-off
    local.send(can.Message(arbitration_id=0x7FF, is_remote_frame=True, dlc=4, is_extended_id=False))
    local.send(can.Message(arbitration_id=0x5, data=bytes(range(12)), is_fd=True, bitrate_switch=True,
                           is_extended_id=False))
    stamp = r"\d+\.\d{6}"
    expected = [rf"< frame 012 {stamp} 01AB >", rf"< frame 0000001F {stamp}  >", rf"< error 040 {stamp} >",
                rf"< rtr 7FF {stamp} 4 >", rf"< fdframe 005 01 {stamp} 000102030405060708090A0B >"]
    for pattern in expected:
        element = raw.element()
        assert re.fullmatch(pattern, element), (pattern, element)
    raw.close()


def test_python_can_client_sees_a_bus_off_error_frame(server: SocketcandServer, local: can.BusABC) -> None:
    client = _client(server)
    try:
        local.send(can.Message(arbitration_id=0x40, is_error_frame=True, dlc=8, data=bytes(8)))
        msg = client.recv(2.0)
        assert msg is not None and msg.is_error_frame and msg.arbitration_id & 0x40
    finally:
        client.shutdown()


def test_bcm_mode_subscribe_filter_and_cyclic_jobs(server: SocketcandServer, local: can.BusABC) -> None:
    raw = _Raw(server)
    assert raw.element() == "< hi >"
    raw.send("< open can0 >")
    assert raw.element() == "< ok >"
    local.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))  # not subscribed
    assert raw.quiet()
    raw.send("< subscribe 0 0 123 >< filter 0 0 456 2 FF 00 >")
    time.sleep(0.1)
    local.send(can.Message(arbitration_id=0x123, data=b"\x11\x22", is_extended_id=False))
    assert raw.element().endswith(" 11 22  >")  # BCM mode writes each byte as "%02X "
    for data in (b"\x01\x00", b"\x01\x99", b"\x02\x00"):  # the second changes only masked-out bits
        local.send(can.Message(arbitration_id=0x456, data=data, is_extended_id=False))
    assert raw.element().endswith(" 01 00  >") and raw.element().endswith(" 02 00  >")
    assert raw.quiet()
    raw.send("< unsubscribe 123 >")
    time.sleep(0.1)
    local.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
    assert raw.quiet()

    raw.send("< add 0 20000 321 2 AA 55 >")  # every 20 ms
    got = _receive(local, 5, timeout=2)
    assert len(got) == 5 and all(m.arbitration_id == 0x321 and bytes(m.data) == b"\xaa\x55" for m in got)
    gaps = [b.timestamp - a.timestamp for a, b in itertools.pairwise(got)]
    assert all(0.005 < g < 0.2 for g in gaps), gaps
    raw.send("< update 321 1 77 >")
    time.sleep(0.1)
    assert bytes(_receive(local, 8, timeout=1)[-1].data) == b"\x77"
    raw.send("< delete 321 >")
    time.sleep(0.1)
    while local.recv(0.05) is not None:
        pass
    assert local.recv(0.2) is None
    raw.close()


def test_control_mode_statistics(server: SocketcandServer, local: can.BusABC) -> None:
    raw = _Raw(server)
    assert raw.element() == "< hi >"
    raw.send("< open can0 >< send 123 2 1 2 >")
    assert raw.element() == "< ok >"
    local.send(can.Message(arbitration_id=0x10, data=b"\x01\x02\x03", is_extended_id=False))
    time.sleep(0.1)
    raw.send("< controlmode >")
    assert raw.element() == "< ok >"
    raw.send("< statistics 50 >")
    assert raw.element() == "< stat 3 1 2 1 >"
    assert raw.element() == "< stat 3 1 2 1 >"
    raw.send("< statistics 0 >")
    time.sleep(0.15)
    raw.drain()
    assert raw.quiet()
    raw.close()


def test_format_helpers_match_socketcand() -> None:
    msg = can.Message(timestamp=23.424242, arbitration_id=0x123, data=b"\x11\x22\x33\x44", is_extended_id=False)
    assert format_raw(msg) == "< frame 123 23.424242 11223344 >"
    assert format_bcm(msg) == "< frame 123 23.424242 11 22 33 44  >"
    msg = can.Message(timestamp=1.9999999, arbitration_id=0x1AAAAAAA, data=b"\x01\xf1", is_extended_id=True)
    assert format_raw(msg) == "< frame 1AAAAAAA 2.000000 01F1 >"


def test_port_zero_reports_the_bound_port_and_stop_joins_everything(channel: str) -> None:
    server = SocketcandServer({"can0": channel}).start()
    assert server.port > 0 and server.device() == f"socketcand:127.0.0.1:{server.port}/can0"
    clients = [_client(server) for _ in range(3)]
    assert _wait(lambda: server.client_count == 3)
    server.stop()
    server.stop()  # idempotent
    assert not [t for t in threading.enumerate() if t.name.startswith(f"socketcand:{server.port}")]
    assert not [t for t in threading.enumerate() if t.name.startswith("socketcand:127.0.0.1")]
    for c in clients:
        c.shutdown()
    with pytest.raises(OSError):
        socket.create_connection(server.address, timeout=1.0)


def test_bad_set_up_is_one_line() -> None:
    with pytest.raises(SocketcandError, match="bus name"):
        SocketcandServer("a name with spaces")
    with pytest.raises(SocketcandError, match="bus name"):
        SocketcandServer("x" * 17)
    with SocketcandServer("busy") as first, pytest.raises(SocketcandError, match="cannot listen"):
        SocketcandServer("busy", port=first.port).start()


# --- `hil emulate can` in another process, a canopen master in a third ----------------------------
_MASTER = textwrap.dedent("""
    import json, struct, sys, threading, time
    import canopen
    from canopen.objectdictionary import ObjectDictionary
    host, port, channel = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    nodes = [int(n) for n in sys.argv[4].split(",")]
    network = canopen.Network()
    network.connect(interface="socketcand", host=host, port=port, channel=channel)
    beats, lock = {}, threading.Lock()
    def on_heartbeat(can_id, data, timestamp):
        with lock:
            beats.setdefault(can_id - 0x700, []).append((time.monotonic(), bytes(data).hex()))
    for n in nodes:
        network.subscribe(0x700 + n, on_heartbeat)
    report = {"device_type": {}, "statusword": {}, "producer_ms": {}}
    for n in nodes:
        node = network.add_node(canopen.RemoteNode(n, ObjectDictionary()))
        report["device_type"][n] = struct.unpack("<I", node.sdo.upload(0x1000, 0))[0]
        report["statusword"][n] = struct.unpack("<H", node.sdo.upload(0x6041, 0))[0]
        period = struct.unpack("<H", node.sdo.upload(0x1017, 0))[0]
        report["producer_ms"][n] = period
        if period == 0:  # no heartbeat until a master asks for one (CiA 301's default)
            node.sdo.download(0x1017, 0, struct.pack("<H", 100))
    start = time.monotonic()
    while time.monotonic() < start + 3 and not all(any(t > start for t, _ in beats.get(n, [])) for n in nodes):
        time.sleep(0.02)
    with lock:
        report["heartbeats"] = {n: [d for t, d in beats.get(n, []) if t > start] for n in nodes}
    network.disconnect()
    print(json.dumps(report), flush=True)
""")


def test_emulate_can_serves_the_drives_to_a_canopen_master_in_another_process() -> None:
    pytest.importorskip("sim_backends.can_drive", reason="the emulated CiA 402 drives (branch h-canemu)")
    from emulated_can import emulate_can

    with emulate_can("--nodes", "1-6", "--mode", "realtime") as emu:
        assert emu.device == f"socketcand:127.0.0.1:{emu.port}/{emu.channel}"
        assert "6 CiA 402 drives" in emu.banner and "realtime mode" in emu.banner
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        master = subprocess.run([sys.executable, "-c", _MASTER, emu.host, str(emu.port), emu.channel, "1,2,3,4,5,6"],
                                capture_output=True, text=True, env=env, timeout=60)
        assert master.returncode == 0, master.stderr
        report = json.loads(master.stdout)
        code, rest = emu.interrupt()
    nodes = [str(n) for n in range(1, 7)]
    assert all(report["device_type"][n] & 0xFFFF == 0x0192 for n in nodes), report["device_type"]
    assert all(report["statusword"][n] & 0x4F == 0x40 for n in nodes), report["statusword"]  # Switch On Disabled
    assert all(report["heartbeats"][n] for n in nodes), report["heartbeats"]
    assert all(d in ("7f", "05", "04") for n in nodes for d in report["heartbeats"][n])
    assert code == 0, rest
    assert rest.strip().splitlines()[-1].startswith("can emulator stopped: socketcand 1 connections"), rest


class _FakeCanArm:
    """Stands in for the emulated CAN arm: one virtual channel that echoes every frame with ID + 1."""

    def __init__(self, entry: dict[str, object], options: object) -> None:
        self.entry, self.options = entry, options
        self.device = f"virtual:fake-arm-{id(self)}"
        self.echoed = 0
        self._stop = threading.Event()

    def start(self) -> _FakeCanArm:
        self.bus = can.Bus(interface="virtual", channel=self.device.partition(":")[2])

        def echo() -> None:
            while not self._stop.is_set():
                msg = self.bus.recv(0.05)
                if msg is not None:
                    self.bus.send(can.Message(arbitration_id=msg.arbitration_id + 1, data=msg.data,
                                              is_extended_id=False))
                    self.echoed += 1

        self.thread = threading.Thread(target=echo, daemon=True)
        self.thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.thread.join()
        self.bus.shutdown()

    def stats(self) -> dict[str, float]:
        return {"echoed": self.echoed}


def test_serve_can_prints_the_device_first_and_stops_on_sigint(monkeypatch: pytest.MonkeyPatch) -> None:
    import io
    import signal

    import sim_backends.emulated_arm as emulated_arm
    from hil.emulated.serve import serve_can
    from hil.run.config_files import driver_entry, load_toml

    made: list[_FakeCanArm] = []
    monkeypatch.setattr(emulated_arm, "make_emulated_arm", lambda entry, options: made.append(
        _FakeCanArm(entry, options)) or made[-1])
    bench = ROOT / "tests" / "data" / "can_arm_6.toml"
    out = io.StringIO()
    failures: list[BaseException] = []

    def talk() -> None:
        try:
            deadline = time.monotonic() + 10
            while "\n" not in out.getvalue() and time.monotonic() < deadline:
                time.sleep(0.01)
            device = out.getvalue().splitlines()[0].removeprefix("device: ")
            host_port, _, bus_name = device.removeprefix("socketcand:").partition("/")
            host, _, port = host_port.rpartition(":")
            client = can.Bus(interface="socketcand", host=host, port=int(port), channel=bus_name)
            client.send(can.Message(arbitration_id=0x600 + 3, data=b"\x40\x00\x10\x00", is_extended_id=False))
            reply = client.recv(2.0)
            assert reply is not None and reply.arbitration_id == 0x604 and bytes(reply.data) == b"\x40\x00\x10\x00"
            client.shutdown()
        except BaseException as exc:
            failures.append(exc)
        finally:
            os.kill(os.getpid(), signal.SIGINT)

    helper = threading.Thread(target=talk)
    helper.start()
    code = serve_can(driver_entry(load_toml(bench), bench), (11, 12, 13), "lockstep", 7, out=out)
    helper.join()
    assert not failures, failures
    lines = out.getvalue().splitlines()
    assert code == 0
    assert re.fullmatch(r"device: socketcand:127\.0\.0\.1:\d+/can0", lines[0]), lines
    assert lines[1].startswith("emulated can arm: 3 CiA 402 drives (node IDs: base 11, shoulder 12, elbow 13) on "
                               f"virtual channel {made[0].device.partition(':')[2]}"), lines
    assert "lockstep mode" in lines[1]
    assert lines[-1].startswith("can emulator stopped: socketcand 1 connections, 1 frames to the bus, 1 frames to "
                                "clients") and lines[-1].endswith("drives: echoed 1"), lines
    assert [j["node_id"] for j in made[0].entry["joints"]] == [11, 12, 13] and "gripper" not in made[0].entry
    assert made[0].options.mode == "lockstep" and made[0].options.seed == 7


def test_the_can_arm_driver_runs_the_emulated_arm_through_socketcand() -> None:
    """The bench's own CAN driver, in this process, on `hil emulate can` in another, real time."""
    pytest.importorskip("sim_backends.can_drive", reason="the emulated CiA 402 drives (branch h-canemu)")
    import numpy as np
    from emulated_can import emulate_can

    from drivers import make_driver
    from hil.run.config_files import builtin_config, driver_entry, load_toml

    path = builtin_config("can_5dof.toml")
    if not path.exists():
        path = ROOT / "tests" / "data" / "can_arm_6.toml"
    entry = driver_entry(load_toml(path), path)
    periods, goal = 50, 0.05
    with emulate_can("--mode", "realtime") as emu, make_driver(entry, emu.device) as driver:
        driver.configure()
        driver.enable()
        start = time.monotonic()
        for k in range(periods):
            driver.write(np.full(len(driver.joints), goal * (k + 1) / periods), 0.02, gripper=1.0)
            state = driver.read()
            time.sleep(max(0.0, start + (k + 1) * 0.02 - time.monotonic()))
        driver.disable()
        counters = driver.counters
    assert not state.faults
    assert np.allclose(state.positions, goal, atol=0.01), state.positions
    assert counters.missed_tpdos == 0 and counters.syncs >= periods, counters
