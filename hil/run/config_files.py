"""Bench configuration files: TOML in, plain dicts out, one clear line on any problem."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any


class BenchConfigError(Exception):
    """A configuration file is missing, unreadable, or lacks what the bench needs."""


def builtin_config(name: str) -> Path:
    """Path of a configuration file shipped with the bench (hil/configs/NAME)."""
    return Path(str(resources.files("hil") / "configs" / name))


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


def driver_entry(config: dict[str, Any], path: str | Path) -> dict[str, Any]:
    """The [driver] table of a bench file."""
    entry = config.get("driver")
    if not isinstance(entry, dict):
        raise BenchConfigError(f"{path}: missing [driver] table")
    return entry
