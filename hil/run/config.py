"""Bench and scenario files of `hil run`: TOML in, validated frozen dataclasses out.

Each file is read against its pydantic schema (hil/run/file_schemas.py); the [driver] table is the
driver's to validate (`make_driver`), the [arm] table the kinematic family's (`arm_model`). Every
problem is one line naming the file, the key and what was expected (`ConfigFileError`, a
`ValueError` and a `BenchConfigError`, so the CLI turns it into exit code 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from control.controllers import ControllerOptionError, UnknownController, available_controllers, controller_class
from drivers import ConfigError, make_driver
from drivers.config_schema import error_line
from hil.run.arm_model import ArmModel, ArmModelError, arm_model
from hil.run.builtin_files import DEFAULT_BENCH_FILE, DEFAULT_SCENARIO_FILE
from hil.run.config_files import BenchConfigError, builtin_config, config_path, load_toml
from hil.run.fault_plan import FaultPlan
from hil.run.file_schemas import BUILTIN_WORKCELLS, BenchFile, Camera, ScenarioFile, Servo
from sim_backends.workcell import WorkCellError, load_workcell


class ConfigFileError(BenchConfigError, ValueError):
    """A bench or scenario file has a missing, mistyped or out-of-range key."""


def _known_controllers() -> tuple[str, ...]:
    """The controllers a scenario may name: every one the registry (and its entry points) can build."""
    return tuple(available_controllers())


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


def _camera(name: str, table: Camera) -> CameraConfig:
    cx, cy = table.principal_point
    return CameraConfig(name, table.source, table.width, table.height, table.fx, table.fy, cx, cy,
                        table.coefficients, table.latency_s)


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
    gripper_twin_tilt: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """A twin's gripper camera turned from the straight-down mount: a rotation vector [rad] (emulated_tilt_deg)."""
    hold_cpu_wakeup: bool = True
    """Hold the CPUs' wake-up latency at 0 while the bench runs (hil/run/cpu_wakeup.py)."""
    pin_control_cpu: bool = True
    """The control thread and the kernel's unbound work on one CPU, the workers on the rest (hil/run/control_cpu.py)."""

    @property
    def emulated(self) -> bool:
        """True when the bench starts the emulated card and renders the cameras."""
        return self.kind == "emulated"


@dataclass(frozen=True)
class ScenarioConfig:
    """The scenario file: job, work cell, seed, task list, controller and its options, success criteria,
    and a servo job's [servo] table."""

    path: Path
    workcell: str
    seed: int
    tasks: tuple[str, ...]
    controller: str
    state_timeout_periods: int
    max_periods: int
    min_placed: int
    job: str = "pick_place"
    servo: Servo = field(default_factory=Servo)
    controller_options: Any = None
    faults: FaultPlan | None = None


def load_bench(path: str | Path | None = None) -> BenchConfig:
    """Read and validate a bench file (None: the built-in default, `builtin_files.DEFAULT_BENCH_FILE`)."""
    p = config_path(path) if path is not None else builtin_config(DEFAULT_BENCH_FILE)
    try:
        file = BenchFile.model_validate(load_toml(p))
    except ValidationError as exc:
        raise ConfigFileError(error_line(exc, str(p), model=BenchFile)) from None
    try:  # building a driver validates its entry and touches no device
        joints = make_driver(file.driver, "[driver]").joints
    except ConfigError as exc:
        raise ConfigFileError(f"{p}: {exc}") from None
    try:
        arm = arm_model(file.arm, joints)
    except ArmModelError as exc:
        raise ConfigFileError(f"{p}: {exc}") from None
    bench, cams = file.bench, file.bench.cameras
    tx, ty, tz = cams.gripper.emulated_tilt_deg
    return BenchConfig(
        path=p, driver=file.driver, arm=arm, kind=bench.kind, device=bench.device, clock=bench.clock,
        period_s=bench.period_s, overhead=_camera("overhead", cams.overhead), gripper=_camera("gripper", cams.gripper),
        overhead_height=cams.overhead.emulated_height, overhead_above=cams.overhead.emulated_above,
        gripper_above=cams.gripper.mount_above, gripper_behind=cams.gripper.mount_behind,
        reference_pixel=cams.gripper.reference_pixel, record_every=cams.record_every,
        stale_after_s=cams.stale_after_s, max_joint_step=bench.limits.max_joint_step,
        table_margin=bench.limits.table_margin,
        model=Path(bench.vision.model).expanduser() if bench.vision.model else None,
        gripper_twin_tilt=(math.radians(tx), math.radians(ty), math.radians(tz)),
        hold_cpu_wakeup=bench.hold_cpu_wakeup,
        pin_control_cpu=bench.pin_control_cpu,
    )


def load_scenario(path: str | Path | None = None) -> ScenarioConfig:
    """Read and validate a scenario file (None: the built-in pick-and-place of the 8 objects)."""
    p = config_path(path) if path is not None else builtin_config(DEFAULT_SCENARIO_FILE)
    context = {"controllers": _known_controllers(), "directory": p.parent}
    try:
        file = ScenarioFile.model_validate(load_toml(p), context=context)
    except ValidationError as exc:
        raise ConfigFileError(error_line(exc, str(p), model=ScenarioFile)) from None
    sc = file.scenario
    try:
        cls = controller_class(sc.controller)
        options = cls.parse_options(file.controller)
    except (UnknownController, ControllerOptionError) as exc:
        raise ConfigFileError(f"{p}: {exc}") from None
    if cls.task_kind != sc.job:
        raise ConfigFileError(f"{p}: scenario.controller: {sc.controller!r} does {cls.task_kind} tasks, but "
                              f"scenario.job is {sc.job!r}")
    if sc.workcell not in BUILTIN_WORKCELLS:
        try:  # a bad work-cell file is refused now, before anything starts
            load_workcell(sc.workcell)
        except WorkCellError as exc:
            raise ConfigFileError(str(exc)) from None
    return ScenarioConfig(path=p, workcell=sc.workcell, seed=sc.seed, tasks=tuple(sc.tasks), controller=sc.controller,
                          state_timeout_periods=sc.state_timeout_periods, max_periods=sc.max_periods,
                          min_placed=file.success.min_placed, job=sc.job, servo=file.servo,
                          controller_options=options,
                          faults=None if file.faults is None else FaultPlan.from_table(file.faults, f"{p} [faults]"))
