"""The bench run: configuration, assembly, clocks, the period loop, supervisor, cameras, telemetry, result.

`run_bench(bench, scenario, out)` assembles a bench from its files and runs the scenario on it;
nothing here names a device kind or a controller: they come by name from the bench and scenario
files through their registries.
"""

from hil.run.bench_run import RunResult, run_bench
from hil.run.config import BenchConfig, ConfigFileError, ScenarioConfig, load_bench, load_scenario

__all__ = ["BenchConfig", "ConfigFileError", "RunResult", "ScenarioConfig", "load_bench", "load_scenario",
           "run_bench"]
