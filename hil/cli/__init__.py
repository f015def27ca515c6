"""The `hil` command: one entry point, one sub-command module per job (each registers its parser and
dispatches through `set_defaults(func=...)`)."""

from __future__ import annotations

import argparse
import sys
from importlib import metadata
from typing import NoReturn

from drivers.errors import ConfigError, DriverError
from hil.run.config_files import BenchConfigError

#: sub-command modules, in the order `hil --help` lists them
COMMANDS = ("demo", "run", "devices", "emulate", "benchmarks", "conformance", "shapes", "train", "recordings",
            "experiment", "faults", "campaign", "calibrate")


def _version() -> str:
    try:
        return metadata.version("visual-servo-hil")
    except metadata.PackageNotFoundError:
        return "unknown"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: `hil: error: ...` and exit code 2, no usage dump."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _build_parser() -> argparse.ArgumentParser:
    from importlib import import_module

    parser = _Parser(prog="hil", description="Visual-servo hardware-in-the-loop bench.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=_Parser)
    for name in COMMANDS:
        import_module(f"hil.cli.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code (2 for bad input, 1 for a device failure)."""
    args = _build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except BenchConfigError as exc:
        print(f"hil {args.command}: {exc}", file=sys.stderr)
        return 2
    except DriverError as exc:
        print(f"hil {args.command}: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ConfigError) else 1
    except KeyboardInterrupt:
        print(f"hil {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
