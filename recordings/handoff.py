"""The recorder's bounded hand-off from the control thread to the writer thread.

`Handoff.offer` is what the control thread pays per message: a length check and a deque append
(both atomic under the GIL, no lock, no wake-up call). The writer thread is not woken per
message: it polls every `poll_s` and drains what has accumulated, so its Python work (which
holds the GIL) comes in batches rather than interleaved with every control-thread call. Only a
queue past its high-water mark (a quarter of the capacity) wakes it early, so a burst does not
fill the queue while it sleeps. A full queue refuses the item (the caller counts it lost), or, for a
producer with no deadline to miss (a lockstep run), `offer_waiting` wakes the consumer and waits for room.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from typing import Any

_ROOM_POLL_S = 0.0005
"""How often [s] a waiting producer looks for room (the consumer drains a whole backlog once woken)."""


class Handoff:
    """A bounded FIFO of tuples: many producers offer, one consumer takes."""

    def __init__(self, capacity: int, poll_s: float) -> None:
        if capacity < 1:
            raise ValueError(f"queue capacity {capacity} must be at least 1")
        self._items: collections.deque[tuple[Any, ...]] = collections.deque()
        self._capacity = capacity
        self._high_water = max(1, capacity // 4)
        self._poll_s = poll_s
        self._event = threading.Event()
        self._woken = False

    def __len__(self) -> int:
        return len(self._items)

    def offer(self, item: tuple[Any, ...]) -> bool:
        """Append `item` unless the queue holds `capacity` items already; False if refused."""
        items = self._items
        if len(items) >= self._capacity:
            return False
        items.append(item)
        if len(items) >= self._high_water and not self._woken:
            self._woken = True
            self._event.set()
        return True

    def offer_waiting(self, item: tuple[Any, ...], timeout_s: float, alive: Callable[[], bool]) -> bool:
        """Append `item`, waiting up to `timeout_s` for room while `alive()` (the consumer still takes); False
        if refused. The consumer is woken at once: a full queue is a backlog it should drain now."""
        items = self._items
        deadline = None
        while len(items) >= self._capacity:
            if not alive():
                return False
            now = time.monotonic()
            deadline = now + timeout_s if deadline is None else deadline
            if now >= deadline:
                return False
            self._woken = True
            self._event.set()
            time.sleep(_ROOM_POLL_S)
        items.append(item)
        return True

    def force(self, item: tuple[Any, ...]) -> None:
        """Append `item` whatever the queue holds (close, pause) and wake the consumer now."""
        self._items.append(item)
        self._woken = True
        self._event.set()

    def take(self) -> tuple[Any, ...] | None:
        """The oldest item, or None if the queue is empty (consumer only)."""
        try:
            return self._items.popleft()
        except IndexError:
            return None

    def wait(self) -> None:
        """Sleep until woken or `poll_s` passed, unless items are waiting (consumer only)."""
        self._event.clear()
        self._woken = False
        if not self._items:
            self._event.wait(self._poll_s)


__all__ = ["Handoff"]
