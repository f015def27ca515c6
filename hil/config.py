"""Bench and scenario files of `hil run`: TOML in, validated frozen dataclasses out.

Every problem is one line naming the file, the key and what is wrong (`ConfigFileError`, a
`ValueError` and a `BenchConfigError`, so the CLI turns it into exit code 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.config_files import BenchConfigError, builtin_config, driver_entry, load_toml

DEFAULT_BENCH_FILE = "pulse_card_5dof.toml"
DEFAULT_SCENARIO_FILE = "pick_place_default.toml"
CONTROLLERS = ("hardware_aware", "ideal")
CLOCKS = ("lockstep", "realtime")


class ConfigFileError(BenchConfigError, ValueError):
    """A bench or scenario file has a missing, mistyped or out-of-range key."""


def _get(table: dict[str, Any], key: str, kind: type | tuple[type, ...], default: Any, path: Path,
         where: str) -> Any:
    value = table.get(key, default)
    if isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
        raise ConfigFileError(f"{path}: {where}.{key}: expected {_kind_name(kind)}, got {value!r}")
    if not isinstance(value, kind):
        raise ConfigFileError(f"{path}: {where}.{key}: expected {_kind_name(kind)}, got {value!r}")
    return value


def _kind_name(kind: type | tuple[type, ...]) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join({int: "an integer", float: "a number", str: "a string", list: "a list", bool: "true/false"}
                       .get(k, k.__name__) for k in kinds)


def _positive(value: float, path: Path, key: str) -> float:
    if not value > 0:
        raise ConfigFileError(f"{path}: {key}: must be positive, got {value!r}")
    return float(value)


def _table(data: dict[str, Any], key: str, path: Path) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise ConfigFileError(f"{path}: [{key}] must be a table, got {value!r}")
    return value


def _unknown(table: dict[str, Any], known: set[str], path: Path, where: str) -> None:
    extra = sorted(set(table) - known)
    if extra:
        raise ConfigFileError(f"{path}: {where}.{extra[0]}: unknown key (known: {', '.join(sorted(known))})")


@dataclass(frozen=True)
class BenchConfig:
    """The bench file: the driver entry and the [bench] sections (SI units)."""

    path: Path
    driver: dict[str, Any]
    kind: str
    device: str
    clock: str
    period_s: float
    overhead_height: float
    overhead_above: tuple[float, float]
    gripper_above: float
    record_every: int
    stale_after_s: float
    max_joint_step: float
    table_margin: float
    model: Path | None

    @property
    def emulated(self) -> bool:
        """True when the bench starts the emulated card and renders the cameras."""
        return self.kind == "emulated"


@dataclass(frozen=True)
class ScenarioConfig:
    """The scenario file: work cell, seed, task list, controller, success criteria."""

    path: Path
    workcell: str
    seed: int
    tasks: tuple[str, ...]
    controller: str
    state_timeout_periods: int
    max_periods: int
    min_placed: int


def load_bench(path: str | Path | None = None) -> BenchConfig:
    """Read and validate a bench file (None: the built-in 5-DOF pulse-card bench)."""
    p = Path(path) if path is not None else builtin_config(DEFAULT_BENCH_FILE)
    data = load_toml(p)
    entry = driver_entry(data, p)
    bench = _table(data, "bench", p)
    _unknown(bench, {"kind", "device", "clock", "period_s", "cameras", "limits", "vision"}, p, "bench")
    cams = _table(bench, "cameras", p)
    _unknown(cams, {"overhead_height", "overhead_above", "gripper_above", "record_every", "stale_after_s"}, p,
             "bench.cameras")
    limits = _table(bench, "limits", p)
    _unknown(limits, {"max_joint_step", "table_margin"}, p, "bench.limits")
    vision = _table(bench, "vision", p)
    _unknown(vision, {"model"}, p, "bench.vision")
    num = (int, float)
    kind = _get(bench, "kind", str, "emulated", p, "bench")
    if kind not in ("emulated", "physical"):
        raise ConfigFileError(f"{p}: bench.kind: must be \"emulated\" or \"physical\", got {kind!r}")
    device = _get(bench, "device", str, "", p, "bench")
    if kind == "physical" and not device:
        raise ConfigFileError(f"{p}: bench.device: a physical bench needs a device string, e.g. \"/dev/ttyUSB0\"")
    clock = _get(bench, "clock", str, "lockstep", p, "bench")
    if clock not in CLOCKS:
        raise ConfigFileError(f"{p}: bench.clock: must be one of {', '.join(CLOCKS)}, got {clock!r}")
    above = _get(cams, "overhead_above", list, [0.25, 0.0], p, "bench.cameras")
    if len(above) != 2 or not all(isinstance(v, num) and not isinstance(v, bool) for v in above):
        raise ConfigFileError(f"{p}: bench.cameras.overhead_above: expected [x, y] in metres, got {above!r}")
    record_every = _get(cams, "record_every", int, 3, p, "bench.cameras")
    if record_every < 1:
        raise ConfigFileError(f"{p}: bench.cameras.record_every: must be at least 1, got {record_every}")
    margin = float(_get(limits, "table_margin", num, 0.01, p, "bench.limits"))
    if margin < 0:
        raise ConfigFileError(f"{p}: bench.limits.table_margin: must be >= 0, got {margin}")
    model = _get(vision, "model", str, "", p, "bench.vision")
    return BenchConfig(
        path=p, driver=entry, kind=kind, device=device, clock=clock,
        period_s=_positive(_get(bench, "period_s", num, 0.02, p, "bench"), p, "bench.period_s"),
        overhead_height=_positive(_get(cams, "overhead_height", num, 1.0, p, "bench.cameras"), p,
                                  "bench.cameras.overhead_height"),
        overhead_above=(float(above[0]), float(above[1])),
        gripper_above=_positive(_get(cams, "gripper_above", num, 0.05, p, "bench.cameras"), p,
                                "bench.cameras.gripper_above"),
        record_every=record_every,
        stale_after_s=_positive(_get(cams, "stale_after_s", num, 0.2, p, "bench.cameras"), p,
                                "bench.cameras.stale_after_s"),
        max_joint_step=_positive(_get(limits, "max_joint_step", num, 0.05, p, "bench.limits"), p,
                                 "bench.limits.max_joint_step"),
        table_margin=margin,
        model=Path(model).expanduser() if model else None,
    )


def load_scenario(path: str | Path | None = None) -> ScenarioConfig:
    """Read and validate a scenario file (None: the built-in pick-and-place of the 8 objects)."""
    p = Path(path) if path is not None else builtin_config(DEFAULT_SCENARIO_FILE)
    data = load_toml(p)
    _unknown(data, {"scenario", "success"}, p, "file")
    sc = _table(data, "scenario", p)
    _unknown(sc, {"workcell", "seed", "tasks", "controller", "state_timeout_periods", "max_periods"}, p, "scenario")
    success = _table(data, "success", p)
    _unknown(success, {"min_placed"}, p, "success")
    tasks = _get(sc, "tasks", list, [], p, "scenario")
    if not all(isinstance(t, str) for t in tasks):
        raise ConfigFileError(f"{p}: scenario.tasks: expected a list of object names, got {tasks!r}")
    controller = _get(sc, "controller", str, "hardware_aware", p, "scenario")
    if controller not in CONTROLLERS:
        raise ConfigFileError(f"{p}: scenario.controller: must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    timeout = _get(sc, "state_timeout_periods", int, 1500, p, "scenario")
    max_periods = _get(sc, "max_periods", int, 40000, p, "scenario")
    for key, value in (("state_timeout_periods", timeout), ("max_periods", max_periods)):
        if value < 1:
            raise ConfigFileError(f"{p}: scenario.{key}: must be at least 1, got {value}")
    workcell = _get(sc, "workcell", str, "default", p, "scenario")
    if workcell not in ("default", "random"):
        cell_path = Path(workcell) if Path(workcell).is_absolute() else p.parent / workcell
        if not cell_path.is_file():
            raise ConfigFileError(f"{p}: scenario.workcell: no such work-cell file {cell_path}")
        workcell = str(cell_path)
    return ScenarioConfig(path=p, workcell=workcell, seed=_get(sc, "seed", int, 0, p, "scenario"),
                          tasks=tuple(tasks), controller=controller, state_timeout_periods=timeout,
                          max_periods=max_periods, min_placed=_get(success, "min_placed", int, -1, p, "success"))
