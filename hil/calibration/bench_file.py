"""Writing a calibration's result into the bench file: comments and keys kept (tomlkit), re-validated.

The result goes to a copy (`--out PATH`, default `<bench stem>.calibrated.toml` next to the bench
file, in the working directory for a built-in one) or into the bench file itself (`--write`). The
text written is read back through the bench file's schema before it replaces anything, so a
calibration never leaves a file `hil run` refuses. The command-line options the procedures share
are in hil/cli/calibrate.py.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hil.run.config import BenchConfig, load_bench
from hil.run.config_files import BenchConfigError, set_toml_values

#: the table of the gripper camera in a bench file
GRIPPER_TABLE = "bench.cameras.gripper"


def is_builtin(bench: Path) -> bool:
    """True for a bench file shipped with the bench (hil/configs/): never written in place."""
    from hil.run.builtin_files import DEFAULT_BENCH_FILE
    from hil.run.config_files import builtin_config

    return bench.resolve().parent == builtin_config(DEFAULT_BENCH_FILE).resolve().parent


def output_path(bench: Path, out: Path | None, write: bool) -> Path:
    """Where the result goes: `out`, the bench file itself (`write`; refused for a built-in one) or
    `<stem>.calibrated.toml` next to it (in the working directory for a built-in bench file)."""
    if write:
        if is_builtin(bench):
            raise BenchConfigError(f"--write: {bench} is a built-in bench file; write a copy with --out")
        return bench
    if out is not None:
        if not out.parent.is_dir():
            raise BenchConfigError(f"--out {out}: no such directory {out.parent}")
        return out
    name = f"{bench.stem}.calibrated.toml"
    return Path.cwd() / name if is_builtin(bench) else bench.with_name(name)


def load_twin(bench: BenchConfig, twin: Path | None) -> BenchConfig | None:
    """The twin's bench file (None without one); refused on a bench that does not render its world."""
    if twin is None:
        return None
    if not bench.emulated:
        raise BenchConfigError(f"--twin {twin}: only an emulated bench has a twin ({bench.path} is {bench.kind}; "
                               "serve one with `hil emulate bench` and calibrate its physical bench file instead)")
    return load_bench(twin)


def travel_height(name: str | None) -> tuple[str, float]:
    """The controller (`name`, default the built-in scenario's) and its travel height Z_move [m]."""
    from control.controllers import UnknownController, controller_class
    from hil.run.config import load_scenario

    name = name or load_scenario(None).controller
    try:
        return name, float(controller_class(name).travel_height)
    except UnknownController as exc:
        raise BenchConfigError(f"--controller: {exc}") from None


def confirm(lines: list[str], yes: bool) -> None:
    """Print the operator's instructions and wait for Enter (not with `yes`)."""
    for line in lines:
        print(line, file=sys.stderr)
    if not yes:
        print("Press Enter when ready (Ctrl-C aborts) ", end="", file=sys.stderr, flush=True)
        input()


def write_values(bench: Path, target: Path, updates: Mapping[str, Mapping[str, Any]]) -> None:
    """`bench`'s text with `updates` set (comments and keys kept), validated as a bench file, then written
    to `target` (atomically: a temporary file next to it, renamed)."""
    text = set_toml_values(bench.read_text(), updates)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".toml", dir=target.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        load_bench(tmp)  # the written file must be one `hil run` takes
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
