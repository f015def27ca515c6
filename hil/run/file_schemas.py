"""The schemas of the bench file's [bench] sections and of the scenario file (pydantic, SI units).

Defaults here are the bench's defaults. The [driver] table is the driver's to validate and the
[arm] table the kinematic family's, so the bench file's schema takes them as plain tables.
`ScenarioFile` needs the validation context {"controllers": names, "directory": the scenario
file's directory} (see hil/run/config.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, Strict, ValidationInfo, field_validator

from control.reactive_laws import TABLE_V_X_REF
from drivers.config_schema import Pair, Schema, bad_value
from hil.run.fault_plan import FaultsTable


class Camera(Schema):
    """[bench.cameras.<name>]: where the frames come from, the image size and intrinsics [px], the latency [s]."""

    source: int | str = ""
    width: int = Field(640, ge=16, le=16384)
    height: int = Field(480, ge=16, le=16384)
    fx: float = Field(600.0, gt=0)
    fy: float = Field(600.0, gt=0)
    cx: float | None = None
    """Principal point [px]; None: the image centre."""
    cy: float | None = None
    distortion: list[float] = Field([0.0] * 5, min_length=1, max_length=5)
    """OpenCV's (k1, k2, p1, p2, k3); missing trailing terms are 0."""
    latency_s: float = Field(0.0, ge=0.0, le=1.0)

    @field_validator("source", mode="plain")
    @classmethod
    def _device(cls, value: Any) -> int | str:
        if isinstance(value, bool) or not isinstance(value, int | str):
            raise ValueError("a device index, path or URL")
        if isinstance(value, int) and value < 0:
            raise ValueError("a device index >= 0")
        return int(value) if isinstance(value, str) and value.strip().isdigit() else value

    @field_validator("cx", "cy")
    @classmethod
    def _principal_point_inside(cls, value: float | None, info: ValidationInfo) -> float | None:
        width, height = info.data.get("width"), info.data.get("height")
        if value is None or width is None or height is None:
            return value  # the centre, or the size is wrong (and reported)
        size = width if info.field_name == "cx" else height
        if not 0 <= value < size:
            raise ValueError(f"a principal point inside the {width}x{height} image, 0 <= {info.field_name} < {size}")
        return value

    @property
    def principal_point(self) -> tuple[float, float]:
        """(cx, cy) [px], the image centre where unset."""
        return (self.width / 2.0 if self.cx is None else self.cx, self.height / 2.0 if self.cy is None else self.cy)

    @property
    def coefficients(self) -> tuple[float, float, float, float, float]:
        """The five distortion coefficients."""
        d = (*self.distortion, *([0.0] * (5 - len(self.distortion))))
        return d[0], d[1], d[2], d[3], d[4]


class OverheadCamera(Camera):
    """[bench.cameras.overhead]: a camera, and where the emulated bench puts it [m]."""

    emulated_height: float = Field(1.0, gt=0)
    emulated_above: Pair = (0.25, 0.0)


class GripperCamera(Camera):
    """[bench.cameras.gripper]: a camera, its mount on the tool [m] and the reference pixel [px]."""

    mount_above: float = Field(0.05, gt=0)
    mount_behind: float | None = None
    """None: the offset that puts a point under the jaws at Z_move on reference_pixel's row."""
    emulated_tilt_deg: Annotated[tuple[float, float, float], Strict(False)] = (0.0, 0.0, 0.0)
    """A twin only (`--twin TRUTH.toml`): its camera turned by this rotation vector [deg] (the camera's own
    frame) from looking straight down the tool axis, the mount error a calibration rehearses finding."""
    mount_residual_mm: float | None = Field(None, ge=0)
    """What `hil calibrate hand-eye` left: the board's rms scatter over its views [mm] (informational)."""
    mount_residual_deg: float | None = Field(None, ge=0)
    """... and of the board's rotation [deg]."""
    reference_pixel: Pair = (float(TABLE_V_X_REF[0]), float(TABLE_V_X_REF[1]))

    @field_validator("reference_pixel")
    @classmethod
    def _reference_pixel_inside(cls, value: tuple[float, float], info: ValidationInfo) -> tuple[float, float]:
        width, height = info.data.get("width"), info.data.get("height")
        if width is not None and height is not None and not (0 <= value[0] < width and 0 <= value[1] < height):
            raise ValueError(f"a pixel [u, v] inside the {width}x{height} image")
        return value


class Cameras(Schema):
    """[bench.cameras]: the two cameras, how often frames are recorded, when a frame is stale [s]."""

    record_every: int = Field(3, ge=1)
    stale_after_s: float = Field(0.2, gt=0)
    overhead: OverheadCamera = Field(default_factory=OverheadCamera)
    gripper: GripperCamera = Field(default_factory=GripperCamera)


class Limits(Schema):
    """[bench.limits]: the largest joint step per period [rad] and the margin below the table plane [m]."""

    max_joint_step: float = Field(0.05, gt=0)
    table_margin: float = Field(0.01, ge=0)


class Vision(Schema):
    """[bench.vision]: the shape model file ("": the default path of `hil train-shapes`)."""

    model: str = ""


class Bench(Schema):
    """[bench]: emulated or physical, the device, the clock, the control period [s], and the sections."""

    kind: Literal["emulated", "physical"] = "emulated"
    device: str = Field("", validate_default=True)
    clock: Literal["lockstep", "realtime"] = Field("lockstep", validate_default=True)
    period_s: float = Field(0.02, gt=0)
    hold_cpu_wakeup: bool = True
    pin_control_cpu: bool = True
    cameras: Cameras = Field(default_factory=Cameras, validate_default=True)
    limits: Limits = Field(default_factory=Limits)
    vision: Vision = Field(default_factory=Vision)

    @field_validator("device")
    @classmethod
    def _physical_device(cls, device: str, info: ValidationInfo) -> str:
        if info.data.get("kind") == "physical" and not device:
            raise ValueError('a device string on a physical bench, e.g. "/dev/ttyUSB0"')
        return device

    @field_validator("clock")
    @classmethod
    def _physical_clock(cls, clock: str, info: ValidationInfo) -> str:
        if info.data.get("kind") == "physical" and clock != "realtime":
            raise ValueError('"realtime" on a physical bench (it runs on the wall clock)')
        return clock

    @field_validator("cameras")
    @classmethod
    def _sources_follow_kind(cls, cameras: Cameras, info: ValidationInfo) -> Cameras:
        kind = info.data.get("kind")
        for name in ("overhead", "gripper"):
            camera: Camera = getattr(cameras, name)
            if kind == "emulated" and camera.source != "":
                raise bad_value("an empty source (an emulated bench renders its cameras)", camera.source,
                                name, "source")
            if kind == "physical" and camera.source == "":
                raise bad_value('the camera\'s device index, path or URL on a physical bench, e.g. 0 or "/dev/video0"',
                                camera.source, name, "source")
            if kind == "emulated" and any(camera.coefficients[2:]):
                raise bad_value("k1 and k2 only, p1, p2 and k3 = 0 (what the emulated cameras model)",
                                camera.distortion, name, "distortion")
        return cameras


class BenchFile(Schema):
    """A bench file: the [driver] table (the driver's schema), the [arm] table (the family's), [bench]."""

    driver: dict[str, Any]
    arm: dict[str, Any] = Field(default_factory=dict)
    bench: Bench = Field(default_factory=Bench)


#: the built-in work cells a scenario may name (any other name is a work-cell file)
BUILTIN_WORKCELLS: tuple[str, ...] = ("default", "random", "pan", "pan_interference")

Pose = Annotated[tuple[float, float, float, float], Strict(False)]
"""A tool pose [x, y, z] m and yaw rad, tool pointing down."""


class Scenario(Schema):
    """[scenario]: the job, the work cell, the seed, the task list, the controller, the time limits [periods]."""

    job: Literal["pick_place", "servo"] = "pick_place"
    """"pick_place": objects into their holes (Sec. IV of the first seed paper); "servo": a visual servo to
    a desired image (the second paper's Sec. V)."""
    workcell: str = "default"
    """"default", "random", "pan", "pan_interference" or a work-cell file (relative to the scenario file),
    which becomes its path."""
    seed: int = Field(0, ge=0)  # numpy's generators take no negative seed
    tasks: list[str] = Field(default_factory=list)
    """Object names in pick order; empty: every object of the cell."""
    controller: str = "hardware_aware"
    state_timeout_periods: int = Field(1500, ge=1)
    max_periods: int = Field(40000, ge=1)

    @field_validator("workcell")
    @classmethod
    def _cell_file(cls, workcell: str, info: ValidationInfo) -> str:
        if workcell in BUILTIN_WORKCELLS:
            return workcell
        path = Path(workcell) if Path(workcell).is_absolute() else info.context["directory"] / workcell
        try:
            found = path.is_file()
        except OSError:  # a name the file system refuses (too long): there is no such file either
            found = False
        if not found:
            raise ValueError(f'{", ".join(f"{chr(34)}{w}{chr(34)}" for w in BUILTIN_WORKCELLS)} or a work-cell file '
                             f'(there is no {path})')
        return str(path)

    @field_validator("controller")
    @classmethod
    def _known_controller(cls, controller: str, info: ValidationInfo) -> str:
        known = info.context["controllers"]
        if controller not in known:
            raise ValueError(f"one of {', '.join(known)}")
        return controller


class Success(Schema):
    """[success]: objects that must be placed correctly (-1: every task)."""

    min_placed: int = -1


class Servo(Schema):
    """[servo] of a servo job (Pan Sec. V): the goal pose, the start poses, when a start has converged.

    `starts`: "training" (Sec. V.E: `lines` points, 8 by default, on a circle of `radius` [m] around
    the goal in its plane, one training line each), "near_training" (`count` seeded points near
    those lines, as Fig. 17's new starts) or a list of poses.
    """

    goal: Pose = (0.30, 0.0, 0.30, 0.0)
    starts: Literal["training", "near_training"] | list[Pose] = "training"
    radius: float = Field(0.04, gt=0.0, le=0.5)
    lines: int = Field(8, ge=1, le=64)
    count: int = Field(3, ge=1, le=64)
    tolerance_px: float = Field(1.0, gt=0.0)
    """Converged when the mean feature error is under this [px]."""
    max_steps: int = Field(600, ge=1)
    """Servo steps (periods) a start may take before it is given up as not converged."""
    plane_z: float = 0.0
    """The world height of the targets' plane [m] (the table)."""


class ScenarioFile(Schema):
    """A scenario file: [scenario], [success], [servo] (a servo job) and [controller] (its options)."""

    scenario: Scenario = Field(default_factory=Scenario)
    success: Success = Field(default_factory=Success)
    servo: Servo = Field(default_factory=Servo)
    controller: dict[str, Any] = Field(default_factory=dict)
    """The controller's own options, checked by its `parse_options`."""
    faults: FaultsTable | None = None
    """What goes wrong in the run (hil/run/fault_plan.py); `hil run --faults PLAN.toml` replaces it."""
