"""Argument types the commands share: each parses one value or refuses it in one line."""

from __future__ import annotations

import argparse
from collections.abc import Callable


def bounded(kind: type[int] | type[float], accept: Callable[[float], bool], what: str) -> Callable[[str], float]:
    """An argparse type: `kind(text)` if `accept` takes it, else the one line "TEXT is not WHAT"."""
    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        if not accept(value):
            raise argparse.ArgumentTypeError(f"{text} is not {what}")
        return value

    return parse


probability = bounded(float, lambda v: 0.0 <= v <= 1.0, "a probability in [0, 1]")
seed = bounded(int, lambda v: v >= 0, "a seed (an integer >= 0)")
fps = bounded(float, lambda v: 1.0 <= v <= 240.0, "a frame rate in 1-240 fps")
tcp_port = bounded(int, lambda v: 0 <= v <= 65535, "a TCP port 0-65535")
reply_timeout = bounded(float, lambda v: 0.0 < v <= 10.0, "a reply timeout in (0, 10] s")
#: the pulse card's serial rates
PULSE_CARD_BAUDRATES = (115_200, 230_400, 460_800, 921_600, 1_000_000, 2_000_000)
#: the baud rates a Dynamixel X-series servo's Baud Rate item selects (e-manual, address 8)
DYNAMIXEL_BAUDRATES = (9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000)


def servo_ids(text: str) -> tuple[int, ...]:
    """An argparse type: Dynamixel IDs 0-252 as ``1-6``, ``1,3,5`` or both (``1-3,7``), no repeats."""
    ids: list[int] = []
    try:
        for part in text.split(","):
            low, _, high = part.partition("-")
            first, last = int(low), int(high or low)
            if last < first:
                raise ValueError(part)
            ids += range(first, last + 1)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of servo IDs such as 1-6 or 1,3,5") from None
    if not ids or len(set(ids)) != len(ids) or not all(0 <= i <= 252 for i in ids):
        raise argparse.ArgumentTypeError(f"{text} is not a list of distinct servo IDs 0-252 such as 1-6 or 1,3,5")
    return tuple(ids)


def node_ids(text: str) -> tuple[int, ...]:
    """An argparse type: CANopen node IDs 1-126 as ``1-6``, ``1,3,5`` or both (``1-3,7``), no repeats
    (127 is the host's own heartbeat, docs/can_arm_profile.md section 1)."""
    ids: list[int] = []
    try:
        for part in text.split(","):
            low, dash, high = part.partition("-")
            first, last = int(low), int(high if dash else low)
            if last < first:
                raise ValueError(part)
            ids += range(first, last + 1)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of node IDs such as 1-6 or 1,3,5") from None
    if not ids or len(set(ids)) != len(ids) or not all(1 <= i <= 126 for i in ids):
        raise argparse.ArgumentTypeError(f"{text} is not a list of distinct CANopen node IDs 1-126 such as 1-6 or "
                                         "1,3,5")
    return tuple(ids)
