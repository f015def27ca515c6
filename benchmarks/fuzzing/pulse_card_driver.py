"""Fuzz target: the pulse-card driver's reply path, from the bytes on the wire to `read()` and `write()`.

The driver (the built-in bench's entry, 1 ms reply deadline, no resends) talks to an in-memory
emulated card over a `fuzz://` port (protocol_fuzz.py): the card's real receiver and logic answer,
and each reply is, at random, passed intact or mutated (byte mutations, frame-level lies, a NAK,
a stale or a missing reply). Each input is one public call chosen by the driver's state: `write`
or `read` when active, `enable` when inactive, `recover` after an error. Documented: DriverError.
Oracle: after a call that returned, the driver's STATUS is one the card sent or a lie made with a
good CRC, never one decoded from a damaged frame, and the joint state is finite.
"""

from __future__ import annotations

import contextlib
import copy
import random
from collections.abc import Iterator

import numpy as np

from benchmarks.fuzzing.bring_up import brought_up
from benchmarks.fuzzing.mutate import Mutator
from benchmarks.fuzzing.protocol_fuzz import register, unregister
from benchmarks.fuzzing.pulse_card_frames import N_AXES, lie
from benchmarks.fuzzing.tally import GarbageAccepted, Tally, Watchdog
from drivers import DriverError, Lifecycle, make_driver
from drivers.pulse_card.driver import PulseCardDriver
from drivers.pulse_card.wire import NAK, FrameParser, Status, encode_frame
from hil.run.config_files import builtin_config, driver_entry, load_toml
from sim_backends.pulse_card.card import PulseCard
from sim_backends.pulse_card.receiver import Receiver
from sim_backends.pulse_card.receiver import encode_frame as card_encode

_RECOVERY_CALLS = 10
"""Calls the driver gets, back on a healthy line, to be active again."""


class FuzzedCard:
    """An emulated card behind a `fuzz://` port whose replies a mutator may damage (`mutate` in 0..1)."""

    def __init__(self, rng: random.Random, mutate: float = 0.0) -> None:
        self.rng = rng
        self.mutator = Mutator(rng)
        self.mutate = mutate
        self.card = PulseCard(N_AXES, mode="lockstep")
        self.receiver = Receiver()
        self.clock = 0.0
        self.sent: list[bytes] = []
        self.statuses: set[Status] = set()  # every STATUS a correct host may decode from what was sent

    def __call__(self, data: bytes) -> bytes:
        self.clock += 0.001
        out = b""
        for frame in self.receiver.feed(data, self.clock) + self.receiver.poll(self.clock + 1.0):
            reply = self.card.handle(frame.seq, frame.cmd, frame.payload, self.clock)
            wire = card_encode(reply.seq, reply.code, reply.payload)
            if self.rng.random() < self.mutate:
                wire = self._damage(wire)
            self._remember(wire)
            out += wire
        return out

    def _damage(self, wire: bytes) -> bytes:
        r = self.rng.random()
        if r < 0.45:
            return self.mutator.mutate(wire, self.sent[-8:])
        if r < 0.8:
            return lie(self.rng, wire)
        if r < 0.87:
            reason = self.rng.choice((self.rng.randrange(256), 7, 8))
            payload = bytes((wire[3], reason)) if self.rng.random() < 0.8 else self.mutator.random(4)
            return encode_frame(wire[2], NAK, payload)
        if r < 0.94:
            return self.rng.choice(self.sent[-8:] or [b""]) + wire  # a stale reply first
        return b""  # no reply

    def _remember(self, wire: bytes) -> None:
        self.sent = [*self.sent[-15:], wire]
        for frame in FrameParser().feed(wire):  # frames that check out, lies with a good CRC included
            with contextlib.suppress(ValueError):
                self.statuses.add(Status.decode(frame.payload))


def fuzzed_driver(card: FuzzedCard, name: str) -> PulseCardDriver:
    """The built-in 5-DOF entry with a 1 ms reply deadline and no resends, enabled on `fuzz://NAME`."""
    path = builtin_config("pulse_card_5dof.toml")
    entry = copy.deepcopy(driver_entry(load_toml(path), path))
    entry.update(reply_timeout=0.001, retries=0)
    driver = make_driver(entry, register(name, card))
    assert isinstance(driver, PulseCardDriver)
    try:
        driver.configure()
        driver.enable()
    except DriverError:
        driver.close()
        raise
    return driver


@contextlib.contextmanager
def _on_card(card: FuzzedCard, name: str) -> Iterator[PulseCardDriver]:
    driver = fuzzed_driver(card, name)
    try:
        yield driver
    finally:
        driver.close()


def _works(driver: PulseCardDriver) -> bool:
    """On a healthy line: active again (a lie's leftovers in the parser may cost the first calls), then
    five write/read cycles in a row that work (a 1 ms deadline may pass while the machine is busy)."""
    good = 0
    for _ in range(_RECOVERY_CALLS + 5):
        try:
            if driver.state is Lifecycle.ERROR:
                driver.recover()
            if driver.state is Lifecycle.INACTIVE:
                driver.enable()
            driver.write(np.full(len(driver.joints), 0.1), 0.02)
            driver.read()
            good += 1
        except DriverError:
            good = 0
        if good == 5:
            return True
    return False


def fuzz(count: int, seed: int = 0, watchdog: Watchdog | None = None) -> Tally:
    """`count` driver calls with replies mutated at random; see the module docstring."""
    rng = random.Random(seed)
    tally = Tally("pulse_card_driver", watchdog)
    card = FuzzedCard(rng)
    name = f"pulse-card-{seed}-{id(card)}"
    try:
        with brought_up(lambda: _on_card(card, name)) as driver:
            card.mutate = 0.3
            targets = np.zeros(len(driver.joints))
            for k in range(count):
                def call(k: int = k) -> bool:
                    state = driver.state
                    if state is Lifecycle.ERROR:
                        driver.recover()
                    elif state is Lifecycle.INACTIVE:
                        driver.enable()
                    elif k % 2:
                        targets[:] = 0.3 * np.sin(0.01 * k)
                        driver.write(targets, 0.02, gripper=0.5 + 0.5 * np.sin(0.003 * k))
                    else:
                        joint = driver.read()
                        if not (np.all(np.isfinite(joint.positions)) and np.all(np.isfinite(joint.velocities))):
                            raise GarbageAccepted(f"non-finite joint state {joint}")
                    if driver.status is not None and driver.status not in card.statuses:
                        raise GarbageAccepted(f"the driver took a STATUS no good frame carried: {driver.status}")
                    return True

                tally.feed(call, (DriverError,), f"call {k} in {driver.state.name}, last reply {card.sent[-1:]}")
            card.mutate = 0.0  # and afterwards, on a healthy line, the same driver recovers and moves
            if not _works(driver):
                tally.crash("no recovery on a healthy line", card.sent[-1:])
    finally:
        unregister(name)
    return tally
