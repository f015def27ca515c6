"""Sets of integers written as ranges, the way people type them: 1, 2, 3, 5 -> "1-3, 5"."""

from __future__ import annotations

from collections.abc import Iterable


def format_ranges(numbers: Iterable[int], separator: str = ", ") -> str:
    """The distinct `numbers`, sorted, runs of consecutive ones as "first-last", joined by `separator`."""
    ordered = sorted(set(numbers))
    parts: list[str] = []
    k = 0
    while k < len(ordered):
        j = k
        while j + 1 < len(ordered) and ordered[j + 1] == ordered[j] + 1:
            j += 1
        parts.append(str(ordered[k]) if j == k else f"{ordered[k]}-{ordered[j]}")
        k = j + 1
    return separator.join(parts)
