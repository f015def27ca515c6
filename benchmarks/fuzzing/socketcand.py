"""Fuzz target: the socketcand server's command parser (sim_backends/socketcand_server.py), fed client bytes in memory.

One client of a `SocketcandServer` (not listening: its socket is a stand-in that keeps what the
server writes) gets each input appended to its buffer, and every element found is executed (the
server's `_elements` and `_command`), as its reader thread does (which drops the client on any other
exception; here that is a crash). The client persists across inputs, so its mode wanders (no bus,
BCM, RAW, CONTROL); one that the server closed is replaced. Inputs: sequences of valid commands,
with bytes mutated, tokens replaced (huge or non-ASCII numbers, too many hex digits, missing or
extra brackets, an element over socketcand's MAXLEN) or random bytes. "Rejected": no element of the
input ran as a command. Oracle: every frame the server puts on the bus (a second bus object hears
them) is a valid CAN or CAN FD frame, and everything it writes back is whole `< ... >` ASCII
elements.
"""

from __future__ import annotations

import random

import can

from benchmarks.fuzzing.mutate import Mutator
from benchmarks.fuzzing.tally import GarbageAccepted, Tally, Watchdog
from sim_backends.can_drive.bus import unique_channel
from sim_backends.socketcand_server import FD_LENGTHS, SocketcandServer, _BadArguments, _Client

BUS = "fuzz"


class _Socket:
    """What the server's client code needs of a socket: sendall, shutdown, close."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def sendall(self, data: bytes) -> None:
        self.sent.append(bytes(data))

    def shutdown(self, how: int) -> None:
        """Nothing to shut."""

    def close(self) -> None:
        """Nothing to close."""


def _frame_args(rng: random.Random) -> str:
    extended = rng.random() < 0.3
    can_id = f"{rng.randrange(0x20000000):08X}" if extended else f"{rng.randrange(0x800):03X}"
    dlc = rng.randint(0, 8)
    return f"{can_id} {dlc} " + " ".join(f"{rng.randrange(256):02X}" for _ in range(dlc))


def command(rng: random.Random) -> str:
    """One valid command element (of some mode)."""
    roll = rng.randrange(14)
    if roll == 0:
        return f"< open {BUS} >"
    if roll == 1:
        return rng.choice(("< rawmode >", "< bcmmode >", "< controlmode >", "< echo >"))
    if roll == 2:
        return f"< {BUS} B 1000000 0 0 0 0 0 >"
    if roll in (3, 4):
        return f"< send {_frame_args(rng)} >"
    if roll == 5:
        return f"< sendrtr {rng.randrange(0x800):03X} {rng.randint(0, 8)} >"
    if roll == 6:
        n = rng.choice(sorted(FD_LENGTHS))
        return f"< fdsend {rng.randrange(0x800):03X} {rng.randrange(4):02X} {n} " + " ".join(
            f"{rng.randrange(256):02X}" for _ in range(n)) + " >"
    if roll == 7:
        return f"< subscribe {rng.randint(0, 2)} {rng.randrange(1000000)} {rng.randrange(0x800):03X} >"
    if roll == 8:
        return f"< filter 0 {rng.randrange(1000000)} {_frame_args(rng)} >"
    if roll == 9:
        return f"< add {rng.randint(0, 2)} {rng.randrange(1000000)} {_frame_args(rng)} >"
    if roll == 10:
        return f"< update {_frame_args(rng)} >"
    if roll == 11:
        return f"< {rng.choice(('unsubscribe', 'delete'))} {rng.randrange(0x800):03X} >"
    if roll == 12:
        return f"< statistics {rng.randrange(2000)} >"
    return rng.choice(("< isotpmode >", "< muxfilter 0 >", "<>", "< open other >"))


_ODD_TOKENS = ("9" * 5000, "-1", "123456789", "FFFFFFFFF", "\u0663", "0x10", "", "<", ">", "1e3", "\x1c")


def _token_lie(rng: random.Random, text: str) -> str:
    words = text.split(" ")
    if len(words) > 2:
        words[rng.randrange(1, len(words) - 1)] = rng.choice(_ODD_TOKENS)
    return " ".join(words)


def _input(rng: random.Random, mutator: Mutator) -> bytes:
    text = "".join(command(rng) for _ in range(rng.randint(1, 4)))
    roll = rng.random()
    if roll < 0.35:
        return text.encode()
    if roll < 0.6:
        return _token_lie(rng, text).encode("utf-8")
    if roll < 0.85:
        return mutator.mutate(text.encode())
    if roll < 0.9:
        return b"< send " + b"1 " * 5000 + b">"  # longer than socketcand's MAXLEN
    return mutator.random(80)


def _check_frames(sniffer: can.BusABC) -> None:
    while (msg := sniffer.recv(timeout=0)) is not None:
        limit = 0x1FFFFFFF if msg.is_extended_id else 0x7FF
        lengths = FD_LENGTHS if msg.is_fd else range(9)
        if msg.arbitration_id > limit or len(msg.data) not in lengths or (not msg.is_remote_frame and (
                msg.dlc != len(msg.data))):
            raise GarbageAccepted(f"the server put an invalid frame on the bus: {msg!r}")


def _check_replies(sock: _Socket) -> None:
    for data in sock.sent:
        text = data.decode("ascii")  # a UnicodeDecodeError is a crash too
        if not (text.startswith("< ") and text.endswith(" >")):
            raise GarbageAccepted(f"the server wrote {text!r}")
    sock.sent.clear()


class ParserClient:
    """One client of a server that is not listening, fed bytes as its reader thread would be (a context manager).

    `feed(data)` runs every element found and checks what the server did (GarbageAccepted); True when at
    least one element ran as a command. A client the server closed is replaced by a new one.
    """

    def __init__(self) -> None:
        self.channel = unique_channel()
        self.server = SocketcandServer({BUS: self.channel})
        self.client = _Client(_Socket(), "fuzz")  # type: ignore[arg-type]
        self.sniffer = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)

    def __enter__(self) -> ParserClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.server._close(self.client)
        self.sniffer.shutdown()

    def feed(self, data: bytes) -> bool:
        """Run the elements of `data`; see the class docstring."""
        server = self.server
        if self.client.closed.is_set():
            self.client = _Client(_Socket(), "fuzz")  # type: ignore[arg-type]
        client, stats = self.client, server.stats
        before = stats.commands - stats.unknown_commands - stats.malformed
        client.buffer += data
        for element in server._elements(client):
            server._count("commands")
            try:
                server._command(client, element)
            except _BadArguments:
                server._count("malformed")
            if client.closed.is_set():
                break
        _check_frames(self.sniffer)
        _check_replies(client.sock)  # type: ignore[arg-type]
        return stats.commands - stats.unknown_commands - stats.malformed > before


def fuzz(count: int, seed: int = 0, watchdog: Watchdog | None = None) -> Tally:
    """`count` inputs into one client of the server; see the module docstring."""
    rng = random.Random(seed)
    mutator = Mutator(rng)
    tally = Tally("socketcand_server", watchdog)
    with ParserClient() as parser:
        for _ in range(count):
            data = _input(rng, mutator)
            tally.feed(lambda data=data: parser.feed(data), (), data)
    return tally
