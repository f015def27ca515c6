"""Bench configuration files: TOML in, plain dicts out, one clear line on any problem; TOML edited in place."""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import tomlkit


class BenchConfigError(Exception):
    """A configuration file is missing, unreadable, or lacks what the bench needs."""


def builtin_config(name: str) -> Path:
    """Path of a configuration file shipped with the bench (hil/configs/NAME)."""
    return Path(str(resources.files("hil") / "configs" / name))


def config_path(path: str | Path) -> Path:
    """`path` as given, or, when no such file exists and it is a bare file name, the built-in file of that
    name (`--bench NAME.toml` from any directory)."""
    p = Path(path)
    if not p.exists() and p.name == str(path) and builtin_config(p.name).is_file():
        return builtin_config(p.name)
    return p


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; errors name the file and, for syntax errors, the line."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise BenchConfigError(f"{p}: no such file") from None
    except OSError as exc:
        raise BenchConfigError(f"{p}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise BenchConfigError(f"{p}: invalid TOML: {exc}") from None
    except UnicodeDecodeError as exc:  # tomllib decodes before it parses: not a TOMLDecodeError
        raise BenchConfigError(f"{p}: invalid TOML: not UTF-8 text (byte {exc.start}: {exc.reason})") from None


def driver_entry(config: dict[str, Any], path: str | Path) -> dict[str, Any]:
    """The [driver] table of a bench file."""
    entry = config.get("driver")
    if not isinstance(entry, dict):
        raise BenchConfigError(f"{path}: missing [driver] table")
    return entry


def set_toml_values(text: str, updates: Mapping[str, Mapping[str, object]]) -> str:
    """`text` with `key = value` set in each table: `updates` maps a table's dotted name ("bench.cameras.gripper")
    to its keys and python values.

    Edited with tomlkit, so comments and layout survive: a value replaces the old one where it is, a new
    key goes at the end of its table, a missing table is added. A name that is a value, not a table, is a
    ValueError naming it.
    """
    doc = tomlkit.parse(text)
    for section, values in updates.items():
        table: Any = doc
        for name in section.split("."):
            if name not in table:
                table[name] = tomlkit.table()
            table = table[name]
            if not isinstance(table, Mapping):
                raise ValueError(f"[{section}]: {name} is a value, not a table")
        for key, value in values.items():
            table[key] = value
    return tomlkit.dumps(doc)
