"""Seeded mutations of a configuration file, at the level of its TOML values and of its text and bytes.

`TomlMutator.mutate(table, text)` returns the bytes of a damaged file: a key deleted, a value of
another type, a number out of range (negative, zero, huge, beyond 64 bits, NaN, inf), a huge array,
an array of tables cut or grown, a table where a value was (each written back by `dumps`, a plain
TOML writer: tomlkit's keeps layout and costs milliseconds a file); or the original text with a
line deleted or duplicated (a duplicate key), bits flipped, bytes that break UTF-8, or bytes of
the generic mutator.
"""

from __future__ import annotations

import copy
import json
import math
import random
import re
from typing import Any

from benchmarks.fuzzing.mutate import Mutator

_STRANGE: tuple[Any, ...] = (0, -1, 1, 2**63 - 1, -(2**63), 10**6, 0.0, -0.0, 1e-300, 1e300, math.nan, math.inf,
                             -math.inf, "", "x" * 5000, "\u00e9\u4e2d", True, False, [], [1, 2], {}, {"a": 1})


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key, ensure_ascii=False)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # JSON's escapes are TOML's basic-string escapes
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + "}"
    return "[" + ", ".join(_value(v) for v in value) + "]"


def _tables(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _write(lines: list[str], path: tuple[str, ...], table: dict[str, Any], header: str | None) -> None:
    if header is not None:
        lines.append(header)
    for key, value in table.items():
        if not isinstance(value, dict) and not _tables(value):
            lines.append(f"{_key(key)} = {_value(value)}")
    for key, value in table.items():
        dotted = ".".join(_key(k) for k in (*path, key))
        if isinstance(value, dict):
            _write(lines, (*path, key), value, f"[{dotted}]")
        elif _tables(value):
            for item in value:
                _write(lines, (*path, key), item, f"[[{dotted}]]")


def dumps(table: dict[str, Any]) -> str:
    """`table` as TOML text (numbers beyond 64 bits written as they are: a reader refuses or takes them)."""
    lines: list[str] = []
    _write(lines, (), table, None)
    return "\n".join(lines) + "\n"


def value_paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """The path (keys and indices) of every value in nested tables and arrays, tables and arrays too."""
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for key, value in node.items():
            out += value_paths(value, (*prefix, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            out += value_paths(value, (*prefix, i))
    return out


def at_path(node: Any, path: tuple[Any, ...]) -> Any:
    """The value at `path` (see value_paths)."""
    for key in path:
        node = node[key]
    return node


class TomlMutator:
    """One seeded stream of configuration-file mutations."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.bytes = Mutator(rng)

    def value(self, old: Any) -> Any:
        """A replacement for `old`: another type, or (a number) out of range, NaN, inf, beyond 64 bits."""
        r = self.rng
        roll = r.random()
        if isinstance(old, bool) or not isinstance(old, int | float) or roll < 0.4:
            return r.choice(_STRANGE) if roll < 0.9 else [r.random()] * r.choice((100, 10_000))
        if roll < 0.6:
            return -old if old else -1
        if roll < 0.75:
            return old * r.choice((1e6, 1e-6, 2**40)) if isinstance(old, float) else old * 2**40
        return r.choice((math.nan, math.inf, -math.inf, 0, 2**64, -(2**64)))

    def _tree(self, table: dict[str, Any]) -> bytes | None:
        """A value-level mutation written back; None when the table has nothing to mutate."""
        doc = copy.deepcopy(table)
        paths = value_paths(doc)
        if not paths:
            return None
        path = self.rng.choice(paths)
        parent, key = at_path(doc, path[:-1]), path[-1]
        old = parent[key]
        roll = self.rng.random()
        if roll < 0.25:
            del parent[key]
        elif roll < 0.35 and isinstance(old, list) and old and isinstance(old[0], dict):
            old[:] = [] if self.rng.random() < 0.3 else [*old, copy.deepcopy(self.rng.choice(old))]
        elif roll < 0.4:
            parent[key if isinstance(parent, list) else f"{key}_extra"] = copy.deepcopy(old)
        else:
            parent[key] = self.value(old)
        return dumps(doc).encode()

    def _text(self, text: str) -> bytes:
        r = self.rng
        lines = text.splitlines(keepends=True)
        roll = r.random()
        if roll < 0.25 and lines:
            i = r.randrange(len(lines))
            lines[i:i + 1] = [] if r.random() < 0.5 else [lines[i], lines[i]]
            return "".join(lines).encode()
        data = text.encode()
        if roll < 0.45:
            at = r.randint(0, len(data))
            return data[:at] + r.choice((b"\xff", b"\xc3", b"\xe2\x82", b"\xed\xa0\x80", b"\x00")) + data[at:]
        if roll < 0.7:
            return self.bytes.flip(data)
        return self.bytes.mutate(data)

    def mutate(self, table: dict[str, Any], text: str) -> bytes:
        """The bytes of one damaged copy of a file whose text is `text` and whose parsed TOML is `table`."""
        if self.rng.random() < 0.6:
            damaged = self._tree(table)
            if damaged is not None:
                return damaged
        return self._text(text)
