"""The bench run: configuration, assembly, clocks, the period loop, plant, supervisor, cameras, telemetry, result.

`run_bench(bench, scenario, out)` assembles a bench from its files and runs the scenario on it;
nothing here names a device kind or a controller: they come by name from the bench and scenario
files through their registries. The names below load on first use, so that `hil --help` (which
only needs `hil.run.config_files`) does not import the whole run.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "BenchConfig": "hil.run.config", "ConfigFileError": "hil.run.config", "ScenarioConfig": "hil.run.config",
    "load_bench": "hil.run.config", "load_scenario": "hil.run.config",
    "RunResult": "hil.run.result", "run_bench": "hil.run.assembly",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'hil.run' has no attribute {name!r}")
