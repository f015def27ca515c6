"""Bringing a driver up on an emulated device for a fuzz run, tried again if it times out.

An emulated device in this process answers within the driver's own deadlines (a CAN drive's TPDO
within 50 ms of the SYNC) only if the machine runs its thread in time: on a loaded machine the
bring-up itself may time out. That is no finding of the fuzz, which starts after it, so a
bring-up that ends in a DriverError is tried again, up to ATTEMPTS times.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import TypeVar

from drivers import DriverError

ATTEMPTS = 3
_T = TypeVar("_T")


@contextlib.contextmanager
def brought_up(make: Callable[[], contextlib.AbstractContextManager[_T]]) -> Iterator[_T]:
    """Enter `make()` (a fresh one per try) and yield what it gives; the last try's DriverError propagates."""
    for attempt in range(1, ATTEMPTS + 1):
        stack = contextlib.ExitStack()
        try:
            value = stack.enter_context(make())
        except DriverError:
            stack.close()
            if attempt == ATTEMPTS:
                raise
            continue
        with stack:
            yield value
        return
