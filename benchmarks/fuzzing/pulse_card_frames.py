"""Pulse-card frames for fuzzing: valid requests built with the host's encoders, and frame-level lies.

Requests are built with drivers/pulse_card/wire.py (the host's codec), so the emulator's receiver
is fed by an encoder that is not its own. `lie` makes the mutations a byte mutator cannot: a LEN
that is not the frame's (CRC left as it was, or made right over the lie), another SEQ or CMD with
a good CRC, a payload cut or grown with a good CRC.
"""

from __future__ import annotations

import random

from drivers.pulse_card.wire import (
    SOF,
    AxisConfig,
    Command,
    crc16,
    encode_enable,
    encode_frame,
    encode_move,
    encode_zero,
)

N_AXES = 6
"""Axes of the emulated card the fuzzers talk to (the built-in bench: 5 joints and a gripper)."""


def axis_config(rng: random.Random, axis: int) -> AxisConfig:
    """A plausible CONFIG_AXIS (sometimes with values the card must refuse)."""
    bad = rng.random() < 0.2
    return AxisConfig(axis=axis if not bad else rng.randrange(256), invert_dir=rng.random() < 0.5,
                      steps_per_rev=200 if not bad else rng.randrange(0x10000), microsteps=rng.choice((1, 16, 256, 3)),
                      gear_num=rng.randint(0 if bad else 1, 50), gear_den=rng.randint(0 if bad else 1, 5),
                      max_rate=rng.randint(0 if bad else 1, 200_000), max_accel=rng.randrange(2**32),
                      min_rate=rng.randint(0, 1000), stall_threshold=rng.randrange(2**32),
                      limit_min=rng.randint(-2**31, 0), limit_max=rng.randint(0, 2**31 - 1))


def request(rng: random.Random, n_axes: int = N_AXES) -> tuple[int, int, bytes]:
    """(seq, cmd, payload) of one valid request frame."""
    seq = rng.randrange(256)
    cmd = rng.choice(list(Command))
    if cmd is Command.CONFIG_AXIS:
        payload = axis_config(rng, rng.randrange(n_axes)).encode()
    elif cmd is Command.ENABLE:
        payload = encode_enable(rng.random() < 0.8, rng.randrange(0x10000))
    elif cmd in (Command.MOVE, Command.MOVE_TO):
        counts = [rng.choice((0, rng.randint(-50, 50), rng.randint(-2**31, 2**31 - 1))) for _ in range(n_axes)]
        payload = encode_move(rng.choice((1, 20_000, rng.randrange(2**32))), counts)
    elif cmd is Command.ZERO:
        payload = encode_zero(rng.randrange(256))
    else:
        payload = b""
    return seq, int(cmd), payload


def lie(rng: random.Random, frame: bytes) -> bytes:
    """`frame` with one frame-level lie (see the module docstring)."""
    kind = rng.randrange(5)
    out = bytearray(frame)
    body = frame[1:-2]
    if kind == 0:  # LEN that is not the frame's, CRC as it was
        out[1] = rng.choice([v for v in (0, 1, 2, 3, out[1] - 1, out[1] + 1, 255) if 0 <= v <= 255 and v != out[1]])
        return bytes(out)
    if kind == 1:  # LEN that is not the frame's, CRC made right over what the LEN covers
        length = rng.randrange(256)
        fake = bytes((length,)) + (body[1:] + bytes(256))[:length]
        return bytes((SOF,)) + fake + crc16(fake).to_bytes(2, "big")
    if kind == 2:  # another SEQ or CMD, good CRC
        return encode_frame(rng.randrange(256) if rng.random() < 0.5 else body[1],
                            rng.randrange(256) if body[1:2] else 0, body[3:])
    if kind == 3:  # payload cut short or grown, good CRC
        payload = body[3:]
        payload = payload[: rng.randrange(len(payload))] if payload and rng.random() < 0.5 \
            else payload + rng.randbytes(rng.randint(1, 20))
        return encode_frame(body[1], body[2], payload[:253])
    return bytes(out) + frame  # the frame twice
