"""Bench and scenario files of `hil run`: TOML in, validated frozen dataclasses out.

Every problem is one line naming the file, the key and what is wrong (`ConfigFileError`, a
`ValueError` and a `BenchConfigError`, so the CLI turns it into exit code 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from control.reactive_laws import TABLE_V_X_REF
from drivers import ConfigError, make_driver
from hil.run.arm_model import ArmModel, ArmModelError, arm_model
from hil.run.config_files import BenchConfigError, builtin_config, driver_entry, load_toml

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
class CameraConfig:
    """One camera of the bench: where its frames come from and its intrinsics (pixels).

    `source` is what `cv2.VideoCapture` opens on a physical bench: a device index (0), a device
    path ("/dev/video0"), a video file or a stream URL; "" on an emulated bench, which renders
    the camera instead. `distortion` is OpenCV's (k1, k2, p1, p2, k3). `latency_s` is how long
    before the grab a physical camera's frame was exposed (its pipeline's delay): frames are
    stamped that much earlier, which the stale check and the latency compensation both use.
    """

    name: str
    source: int | str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float]
    latency_s: float = 0.0

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 intrinsic matrix K [px]."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """OpenCV distortion coefficients (k1, k2, p1, p2, k3)."""
        return np.array(self.distortion, dtype=float)


_CAMERA_KEYS = {"source", "width", "height", "fx", "fy", "cx", "cy", "distortion", "latency_s"}


def _camera(cams: dict[str, Any], name: str, extra: set[str], emulated: bool, path: Path,
            ) -> tuple[CameraConfig, dict[str, Any]]:
    """Parse [bench.cameras.<name>]; the table too, for the camera's own extra keys."""
    where = f"bench.cameras.{name}"
    table = _table(cams, name, path)
    _unknown(table, _CAMERA_KEYS | extra, path, where)
    source = table.get("source", "")
    if isinstance(source, bool) or not isinstance(source, (int, str)):
        raise ConfigFileError(f"{path}: {where}.source: expected a device index, path or URL, got {source!r}")
    if isinstance(source, int) and source < 0:
        raise ConfigFileError(f"{path}: {where}.source: a device index is >= 0, got {source}")
    if isinstance(source, str) and source.strip().isdigit():
        source = int(source)
    if emulated and source != "":
        raise ConfigFileError(f"{path}: {where}.source: an emulated bench renders its cameras; "
                              f"leave source empty (got {source!r})")
    if not emulated and source == "":
        raise ConfigFileError(f"{path}: {where}.source: a physical bench needs the camera's device index, "
                              "path or URL, e.g. 0 or \"/dev/video0\"")
    num = (int, float)
    width = _get(table, "width", int, 640, path, where)
    height = _get(table, "height", int, 480, path, where)
    for key, value in (("width", width), ("height", height)):
        if not 16 <= value <= 16384:
            raise ConfigFileError(f"{path}: {where}.{key}: must be 16..16384 pixels, got {value}")
    fx = _positive(_get(table, "fx", num, 600.0, path, where), path, f"{where}.fx")
    fy = _positive(_get(table, "fy", num, 600.0, path, where), path, f"{where}.fy")
    cx = float(_get(table, "cx", num, width / 2.0, path, where))
    cy = float(_get(table, "cy", num, height / 2.0, path, where))
    if not (0 <= cx < width and 0 <= cy < height):
        raise ConfigFileError(f"{path}: {where}: principal point ({cx}, {cy}) lies outside the "
                              f"{width}x{height} image")
    dist = _get(table, "distortion", list, [0.0] * 5, path, where)
    if not (1 <= len(dist) <= 5 and all(isinstance(v, num) and not isinstance(v, bool) and math.isfinite(v)
                                        for v in dist)):
        raise ConfigFileError(f"{path}: {where}.distortion: expected up to 5 numbers (k1, k2, p1, p2, k3), "
                              f"got {dist!r}")
    d = tuple(float(v) for v in dist) + (0.0,) * (5 - len(dist))
    if emulated and any(d[2:]):
        raise ConfigFileError(f"{path}: {where}.distortion: the emulated cameras model k1 and k2 only; "
                              f"p1, p2 and k3 must be 0, got {list(d)}")
    latency = float(_get(table, "latency_s", num, 0.0, path, where))
    if not 0.0 <= latency <= 1.0:
        raise ConfigFileError(f"{path}: {where}.latency_s: must be 0..1 s, got {latency}")
    cam = CameraConfig(name, source, width, height, float(fx), float(fy), cx, cy,
                       (d[0], d[1], d[2], d[3], d[4]), latency)
    return cam, table


def _pair(table: dict[str, Any], key: str, default: list[float], path: Path, where: str, what: str,
          ) -> tuple[float, float]:
    value = _get(table, key, list, default, path, where)
    if len(value) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ConfigFileError(f"{path}: {where}.{key}: expected {what}, got {value!r}")
    return float(value[0]), float(value[1])


@dataclass(frozen=True)
class BenchConfig:
    """The bench file: the driver entry, the arm's kinematic model and the [bench] sections (SI units)."""

    path: Path
    driver: dict[str, Any]
    arm: ArmModel
    kind: str
    device: str
    clock: str
    period_s: float
    overhead: CameraConfig
    gripper: CameraConfig
    overhead_height: float
    overhead_above: tuple[float, float]
    gripper_above: float
    gripper_behind: float | None
    reference_pixel: tuple[float, float]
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
    _unknown(data, {"driver", "arm", "bench"}, p, "file")
    entry = driver_entry(data, p)
    try:  # building a driver validates its entry and touches no device
        joints = make_driver(entry, "[driver]").joints
    except ConfigError as exc:
        raise ConfigFileError(f"{p}: {exc}") from None
    try:
        arm = arm_model(_table(data, "arm", p), joints)
    except ArmModelError as exc:
        raise ConfigFileError(f"{p}: {exc}") from None
    bench = _table(data, "bench", p)
    _unknown(bench, {"kind", "device", "clock", "period_s", "cameras", "limits", "vision"}, p, "bench")
    cams = _table(bench, "cameras", p)
    _unknown(cams, {"overhead", "gripper", "record_every", "stale_after_s"}, p, "bench.cameras")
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
    if kind == "physical" and clock != "realtime":
        raise ConfigFileError(f"{p}: bench.clock: a physical bench runs on the wall clock; set clock = \"realtime\"")
    emulated = kind == "emulated"
    overhead, over_t = _camera(cams, "overhead", {"emulated_height", "emulated_above"}, emulated, p)
    gripper, grip_t = _camera(cams, "gripper", {"mount_above", "mount_behind", "reference_pixel"}, emulated, p)
    above = _pair(over_t, "emulated_above", [0.25, 0.0], p, "bench.cameras.overhead", "[x, y] in metres")
    ref = _pair(grip_t, "reference_pixel", list(TABLE_V_X_REF), p, "bench.cameras.gripper", "[u, v] in pixels")
    if not (0 <= ref[0] < gripper.width and 0 <= ref[1] < gripper.height):
        raise ConfigFileError(f"{p}: bench.cameras.gripper.reference_pixel: {list(ref)} lies outside the "
                              f"{gripper.width}x{gripper.height} image")
    behind = grip_t.get("mount_behind")
    if behind is not None:
        behind = float(_get(grip_t, "mount_behind", num, 0.0, p, "bench.cameras.gripper"))
    record_every = _get(cams, "record_every", int, 3, p, "bench.cameras")
    if record_every < 1:
        raise ConfigFileError(f"{p}: bench.cameras.record_every: must be at least 1, got {record_every}")
    margin = float(_get(limits, "table_margin", num, 0.01, p, "bench.limits"))
    if margin < 0:
        raise ConfigFileError(f"{p}: bench.limits.table_margin: must be >= 0, got {margin}")
    model = _get(vision, "model", str, "", p, "bench.vision")
    return BenchConfig(
        path=p, driver=entry, arm=arm, kind=kind, device=device, clock=clock,
        period_s=_positive(_get(bench, "period_s", num, 0.02, p, "bench"), p, "bench.period_s"),
        overhead=overhead, gripper=gripper,
        overhead_height=_positive(_get(over_t, "emulated_height", num, 1.0, p, "bench.cameras.overhead"), p,
                                  "bench.cameras.overhead.emulated_height"),
        overhead_above=above,
        gripper_above=_positive(_get(grip_t, "mount_above", num, 0.05, p, "bench.cameras.gripper"), p,
                                "bench.cameras.gripper.mount_above"),
        gripper_behind=behind, reference_pixel=ref,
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
