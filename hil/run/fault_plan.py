"""Fault plans as data: what goes wrong, where and when, from a scenario's [faults] table or `--faults PLAN.toml`.

    [faults]
    seed = 7          # seeds the random wire faults (default: the run's seed)
    corrupt = 0.01    # wire: each frame or packet, either way, has a bit flipped with this probability
    drop = 0.01       # wire: ... is lost
    delay = 0.0       # wire: each reply is held back `delay_s` [s] with this probability
    delay_s = 0.0

    [[faults.at]]     # one fault at a period of the run (as many tables as faults)
    period = 300
    fault = "stall"   # a device fault of the bench's emulated arm, "unplug", or a camera fault
    joint = "elbow"   # where a device fault has a place: a joint name or "gripper" (else the device)
    camera = "gripper"  # a camera fault's camera
    periods = 1       # a camera fault's length [periods] (0: to the end of the run)
    count = 1         # a wire fault's frames (drop_rx, drop_tx, corrupt_rx, corrupt_tx: the next frames the
                      # device receives / sends, lost or with a bit flipped)

The wire faults are applied by whichever emulated arm the bench uses (`WireFaults`; at a period,
`EmulatedArm.wire_fault`); a device fault by the arm's `inject` (its `FAULTS`; `unplug` pulls its
cable); a camera fault by the plant's cameras (`CAMERA_FAULTS`). A fault the bench's arm cannot
produce is refused with one line, before the arm moves (`check`). A physical bench takes no fault
plan.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import Field, ValidationError, model_validator

from drivers.config_schema import Schema, bad_value, error_line
from hil.run.config_files import BenchConfigError, load_toml
from sim_backends.emulated_arm import WIRE_FAULTS as ARM_WIRE_FAULTS
from sim_backends.emulated_arm import WireFaults

UNPLUG = "unplug"
"""The wire fault at a period that is not the arm's own: the cable pulled (`EmulatedArm.unplug`)."""

CAMERA_FAULTS = ("camera_frozen", "camera_black", "camera_lost", "camera_late")
"""Camera faults: the same frame again (its old stamp), an all-black frame, no frame at all (a read
error), and a frame one period older than it should be (`hil.emulated.camera_faults`)."""

CAMERAS = ("gripper", "overhead")

WIRE_FAULTS = ARM_WIRE_FAULTS
"""Wire faults at a period, `count` frames each: every emulated arm's (`EmulatedArm.wire_fault`)."""


class FaultAt(Schema):
    """[[faults.at]]: one fault at one period."""

    period: int = Field(ge=0)
    fault: str = Field(min_length=1)
    joint: str | None = None
    camera: str | None = None
    periods: int = Field(1, ge=0)
    count: int = Field(1, ge=1, le=100_000)

    @model_validator(mode="after")
    def _where(self) -> FaultAt:
        if self.fault in CAMERA_FAULTS:
            if self.camera not in CAMERAS:
                raise bad_value(f'{" or ".join(CAMERAS)} (a camera fault names its camera)', self.camera, "camera")
            if self.joint is not None:
                raise bad_value("no joint for a camera fault", self.joint, "joint")
        elif self.camera is not None:
            raise bad_value("a camera only for a camera fault (" + ", ".join(CAMERA_FAULTS) + ")", self.camera,
                            "camera")
        return self


class FaultsTable(Schema):
    """[faults]: seeded wire faults and faults at given periods."""

    seed: int | None = Field(None, ge=0)
    corrupt: float = Field(0.0, ge=0.0, le=1.0)
    drop: float = Field(0.0, ge=0.0, le=1.0)
    delay: float = Field(0.0, ge=0.0, le=1.0)
    delay_s: float = Field(0.0, ge=0.0, le=10.0)
    at: list[FaultAt] = Field(default_factory=list)


class _PlanFile(Schema):
    """A fault-plan file: one [faults] table."""

    faults: FaultsTable


@dataclass(frozen=True)
class FaultPlan:
    """A run's faults: wire probabilities (seeded) and faults at given periods, in period order."""

    corrupt: float = 0.0
    drop: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.0
    seed: int | None = None
    at: tuple[FaultAt, ...] = field(default_factory=tuple)
    source: str = "[faults]"

    @classmethod
    def from_table(cls, table: FaultsTable, source: str = "[faults]") -> FaultPlan:
        """The plan of a validated [faults] table (`source`: the file it came from, for messages)."""
        return cls(corrupt=table.corrupt, drop=table.drop, delay=table.delay, delay_s=table.delay_s,
                   seed=table.seed, at=tuple(sorted(table.at, key=lambda f: f.period)), source=source)

    @property
    def has_wire_faults(self) -> bool:
        """Whether any random wire fault is asked for."""
        return bool(self.corrupt or self.drop or (self.delay and self.delay_s))

    def wire(self, run_seed: int) -> WireFaults | None:
        """The arm's `WireFaults` (None without random wire faults), seeded by the plan or the run."""
        if not self.has_wire_faults:
            return None
        seed = run_seed if self.seed is None else self.seed
        return WireFaults(corrupt=self.corrupt, drop=self.drop, seed=seed, delay=self.delay, delay_s=self.delay_s)

    def check(self, arm_faults: Sequence[str], joints: Sequence[str]) -> None:
        """Refuse (one line, `BenchConfigError`) a fault the arm cannot produce or a joint it does not have."""
        where = self.source
        for i, f in enumerate(self.at):
            if f.fault in CAMERA_FAULTS or f.fault in WIRE_FAULTS or f.fault == UNPLUG:
                continue
            if f.fault not in arm_faults:
                can = ", ".join((*arm_faults, UNPLUG, *WIRE_FAULTS, *CAMERA_FAULTS))
                raise BenchConfigError(f"{where}: faults.at[{i}].fault: this bench's emulated arm cannot produce "
                                      f"{f.fault!r}; it can: {can}")
            if f.joint is not None and f.joint not in (*joints, "gripper"):
                raise BenchConfigError(f"{where}: faults.at[{i}].joint: no joint {f.joint!r} on this arm "
                                      f"(joints: {', '.join((*joints, 'gripper'))})")


def load_fault_plan(path: str | Path) -> FaultPlan:
    """Read and validate a fault-plan file (one [faults] table); a bad file is one `BenchConfigError` line."""
    p = Path(path)
    try:
        return FaultPlan.from_table(_PlanFile.model_validate(load_toml(p)).faults, str(p))
    except ValidationError as exc:
        raise BenchConfigError(error_line(exc, str(p), model=_PlanFile)) from None
