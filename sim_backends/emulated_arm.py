"""One contract for an emulated arm: the far end of a driver, behind that driver's real transport.

An emulated arm is to `sim_backends/` what an `ArmDriver` is to `drivers/`: the bench starts one
by the bench file's driver name (`make_emulated_arm(entry)`, as `drivers.make_driver(entry,
device)` builds the driver), hands its `device` string to the driver, and reads the arm's ground
truth from it: the true joint angles [rad] and jaw closure (0 open .. 1 closed) that the
simulated world and the rendered cameras use. The driver never learns that the far end is
emulated; the world never reads the driver.

Built-in arms register in `BUILTIN_EMULATORS`; third-party packages add theirs under the
`hil.emulators` entry-point group (name = driver name, value = `module:factory(entry, options)`).
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import import_module
from importlib.metadata import entry_points
from typing import Any, ClassVar, Self

import numpy as np

MODES = ("lockstep", "realtime")
WIRE_FAULTS = ("drop_rx", "drop_tx", "corrupt_rx", "corrupt_tx")
"""One-shot wire faults every arm with a link plan takes: the next frames it receives (rx) or sends (tx)
lost or with a bit flipped."""


class EmulatedArmError(ValueError):
    """An emulated arm cannot be built or cannot do what was asked (one line, names the arm)."""


@dataclass(frozen=True)
class WireFaults:
    """Seeded faults on the link, the same for every arm: each frame or packet, either way, is
    corrupted with probability `corrupt` and lost with probability `drop`; each reply is held back
    `delay_s` with probability `delay`."""

    corrupt: float = 0.0
    drop: float = 0.0
    seed: int = 0
    delay: float = 0.0
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("corrupt", "drop", "delay"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise EmulatedArmError(f"wire faults: {name} must be a probability in [0, 1], got {p}")
        if not 0.0 <= self.delay_s <= 10.0:
            raise EmulatedArmError(f"wire faults: delay_s must be in [0, 10] s, got {self.delay_s}")

    def link_fields(self) -> dict[str, Any]:
        """The same faults as `sim_backends.link_faults.LinkFaults` fields (both ways), for an arm's own plan."""
        return {"seed": self.seed, "corrupt_rx": self.corrupt, "corrupt_tx": self.corrupt, "drop_rx": self.drop,
                "drop_tx": self.drop, "delay_tx": self.delay, "delay_s": self.delay_s}


@dataclass(frozen=True)
class EmulatorOptions:
    """How to run an emulated arm: `mode` lockstep (one control period per command, the same run on
    every machine) or realtime (the wall clock), the control period [s], and the link's faults
    (`WireFaults`, or the arm's own fault-plan object, which it then takes as it is)."""

    mode: str = "lockstep"
    period_s: float = 0.02
    faults: Any = None
    seed: int = 0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise EmulatedArmError(f"emulated arm mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if not self.period_s > 0:
            raise EmulatedArmError(f"emulated arm period must be positive, got {self.period_s!r}")


class EmulatedArm(ABC):
    """The emulated device an arm driver talks to, and the arm's ground truth.

    `start()` serves it behind its real transport (a pty, a CAN bus) and `stop()` hangs it up;
    `device` is the string the driver opens. `true_joint_angles()` and `true_gripper_closure()` are
    what the motors really did, in the driver's joint order, SI units. `inject(fault, joint)`
    produces one of `FAULTS` (named device faults such as "stall" or "overload") on the named
    joint (or the whole device), and refuses any other with one line.
    """

    #: the driver name (the bench file's `[driver] driver`) this arm is the far end of
    driver_name: ClassVar[str] = ""
    #: the device faults `inject` can produce
    FAULTS: ClassVar[tuple[str, ...]] = ()
    #: those of FAULTS that belong to the whole device, so its report can name no joint (a card-wide
    #: motor-driver fault, a device that falls silent); every other fault is reported on its joint
    DEVICE_WIDE_FAULTS: ClassVar[frozenset[str]] = frozenset()
    #: those of FAULTS a driver rides out: a lost frame costs it a late period (drivers/link_health.py), not
    #: the run; every other fault is reported (latched) or ends in a named DriverError
    SURVIVABLE_FAULTS: ClassVar[frozenset[str]] = frozenset()
    #: those of `stats()` that change while the driver is asked for nothing: frames a driver produces
    #: on its own clock (a CANopen master's heartbeat), not in answer to an operation
    BACKGROUND_STATS: ClassVar[frozenset[str]] = frozenset()

    def __init__(self, options: EmulatorOptions) -> None:
        self.options = options

    @property
    def mode(self) -> str:
        """"lockstep" or "realtime"."""
        return self.options.mode

    @property
    @abstractmethod
    def device(self) -> str:
        """The device string the driver opens (a pty path, a CAN channel)."""

    @property
    @abstractmethod
    def lock(self) -> threading.RLock:
        """Held while the emulated device changes state; hold it to read several things at once."""

    @property
    @abstractmethod
    def joint_names(self) -> tuple[str, ...]:
        """The joints, in the driver's order."""

    @abstractmethod
    def start(self) -> Self:
        """Serve the device behind its transport; returns self."""

    @abstractmethod
    def stop(self) -> None:
        """Stop serving and release the transport (idempotent)."""

    @abstractmethod
    def unplug(self) -> None:
        """Take the device away as a pulled cable does: the driver's next exchange fails."""

    @abstractmethod
    def true_joint_angles(self) -> np.ndarray:
        """The motors' real joint angles [rad], not what the device reports."""

    @abstractmethod
    def true_gripper_closure(self) -> float | None:
        """The jaws' real closure (0 open .. 1 closed); None on an arm without a gripper."""

    @abstractmethod
    def _inject(self, fault: str, joint: int | None) -> None:
        """Produce `fault` (one of FAULTS) on joint index `joint` (None: the device)."""

    @abstractmethod
    def stats(self) -> dict[str, float]:
        """The emulator's counters by name (frames, replies, injected faults)."""

    def link_faults(self) -> Any:
        """The link's fault plan (a `sim_backends.link_faults.LinkFaults`), changed under `lock`; an arm
        without one refuses wire faults at a period."""
        raise EmulatedArmError(f"emulated {self.driver_name} arm takes no wire faults at a period")

    def wire_fault(self, kind: str, count: int = 1) -> None:
        """The next `count` frames lost or corrupted: `kind` is one of WIRE_FAULTS (rx: frames the device
        receives; tx: frames it sends)."""
        if kind not in WIRE_FAULTS:
            raise EmulatedArmError(f"no wire fault {kind!r}; one of {', '.join(WIRE_FAULTS)}")
        action, direction = kind.split("_")
        plan = self.link_faults()
        with self.lock:
            getattr(plan, f"{action}_next_{direction}")(count)

    def inject(self, fault: str, joint: str | None = None) -> None:
        """Produce the device fault `fault` on `joint` (a joint name, "gripper", or None for the device)."""
        if fault not in self.FAULTS:
            raise EmulatedArmError(f"emulated {self.driver_name} arm cannot produce fault {fault!r}; "
                                   f"it can: {', '.join(self.FAULTS)}")
        index: int | None = None
        if joint is not None:
            names = (*self.joint_names, "gripper")
            if joint not in names:
                raise EmulatedArmError(f"emulated {self.driver_name} arm has no joint {joint!r} "
                                       f"(joints: {', '.join(names)})")
            index = names.index(joint)
        self._inject(fault, index)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()


EmulatorFactory = Callable[[Mapping[str, Any], EmulatorOptions], EmulatedArm]

#: Built-in emulated arms: driver name -> "module:callable(entry, options) -> EmulatedArm".
BUILTIN_EMULATORS: dict[str, str] = {
    "pulse_card": "sim_backends.pulse_card.arm:EmulatedPulseCardArm.from_entry",
    "dynamixel": "sim_backends.dynamixel.arm:EmulatedDynamixelArm.from_entry",
    "can_arm": "sim_backends.can_drive.arm:EmulatedCanArm.from_entry",
}


def available_emulators() -> list[str]:
    """Driver names that `make_emulated_arm` can emulate."""
    return sorted(set(BUILTIN_EMULATORS) | {ep.name for ep in entry_points(group="hil.emulators")})


def _load(target: str) -> EmulatorFactory:
    module, _, attr = target.partition(":")
    obj: Any = import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def make_emulated_arm(entry: Mapping[str, Any], options: EmulatorOptions | None = None) -> EmulatedArm:
    """The emulated arm for the driver named by `entry["driver"]` (a bench file's [driver] table),
    built but not started."""
    name = entry.get("driver")
    if not isinstance(name, str):
        raise EmulatedArmError("driver entry has no 'driver' name")
    if name in BUILTIN_EMULATORS:
        factory = _load(BUILTIN_EMULATORS[name])
    else:
        found = [ep for ep in entry_points(group="hil.emulators") if ep.name == name]
        if not found:
            raise EmulatedArmError(f"no emulated arm for driver {name!r}; available: "
                                   f"{', '.join(available_emulators())}")
        factory = found[0].load()
    return factory(entry, options or EmulatorOptions())
