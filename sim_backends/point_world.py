"""The simple work cell: objects and holes as points with a yaw, a two-jaw gripper, a judge.

Enough world for closed-loop tests of the controller before the rendered work cell exists:
the gripper camera sees an object's centre as a projected point; the jaws closing (the arm's
true jaw closure reaching CLOSED_AT) at the object's grasp point attach it to the tool (parallel
jaws squeezing a cube turn it square to the jaws, as a real squeeze grasp does); opening
releases it, and the judge decides whether it went into the hole of its kind (a cube only
within an orientation tolerance); an object released outside every hole drops onto the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

ObjectKind = Literal["sphere", "cube"]
HoleKind = Literal["round", "square"]
_HOLE_FOR: dict[str, str] = {"sphere": "round", "cube": "square"}


@dataclass
class PointObject:
    """An object by its grasp point [m] and yaw [rad] (a cube's edge direction)."""

    name: str
    kind: ObjectKind
    position: np.ndarray
    yaw: float = 0.0
    colour: str | None = None
    """Optional colour name; when both an object and a hole have one, the judge requires them equal."""


@dataclass(frozen=True)
class PointHole:
    """A hole by its centre [m] at the placing depth, yaw [rad] of a square hole, and size [m]."""

    name: str
    kind: HoleKind
    position: np.ndarray
    yaw: float = 0.0
    radius: float = 0.012
    colour: str | None = None


@dataclass(frozen=True)
class Placement:
    """What the judge saw on release."""

    object: str
    hole: str | None
    correct: bool
    reason: str


CLOSED_AT = 0.99
"""Closure from which the jaws hold an object (0 open .. 1 closed)."""
OPEN_AT = 0.01
"""Closure up to which the jaws count as fully open."""


@dataclass
class PointWorld:
    """Objects, holes and the gripper; `step()` once per period with the true tool pose and jaw closure."""

    objects: list[PointObject]
    holes: list[PointHole]
    grasp_tolerance: float = 0.01
    yaw_tolerance: float = math.radians(3.0)
    squeeze_capture: float = math.radians(20.0)
    """A cube grasped within this of square to the jaws is turned square by them (a squeeze
    grasp: the closing pads rotate it until a face lies on each); beyond it, it is held as it is."""
    held: PointObject | None = None
    placements: list[Placement] = field(default_factory=list)
    closure: float = 0.0
    """The jaws' true closure at the last `step()`: 0.0 fully open .. 1.0 fully closed."""
    _held_yaw_offset: float = 0.0

    @property
    def gripper_closed(self) -> bool:
        """True while the jaws are (all but) fully closed."""
        return self.closure >= CLOSED_AT

    @property
    def gripper_open(self) -> bool:
        """True while the jaws are (all but) fully open."""
        return self.closure <= OPEN_AT

    def step(self, tool_point: np.ndarray, tool_yaw: float, closure: float) -> None:
        """One period with the true tool pose and the jaws' true `closure` (0 open .. 1 closed).

        Closing onto an object's grasp point picks it up; what is held follows the tool; leaving
        closed releases it, and the judge decides where it went.
        """
        if not math.isfinite(closure):
            raise ValueError(f"closure must be a finite number, got {closure}")
        was_closed = self.gripper_closed
        self.closure = float(closure)
        if self.gripper_closed and not was_closed and self.held is None:
            self.held = self._object_at(tool_point)
            if self.held is not None:
                offset = self.held.yaw - tool_yaw
                if self.held.kind == "cube":
                    skew = (offset + math.pi / 4) % (math.pi / 2) - math.pi / 4
                    if abs(skew) <= self.squeeze_capture:
                        offset -= skew
                self._held_yaw_offset = offset
        if self.held is not None:
            self.held.position = np.array(tool_point, dtype=float)
            self.held.yaw = tool_yaw + self._held_yaw_offset
            if not self.gripper_closed:
                placement = self._judge(self.held)
                self.placements.append(placement)
                if placement.hole is None:  # released over the table: it drops onto it (z = 0)
                    self.held.position = np.array([*self.held.position[:2], 0.0])
                self.held = None

    def _object_at(self, point: np.ndarray) -> PointObject | None:
        for obj in self.objects:
            if np.linalg.norm(obj.position - point) <= self.grasp_tolerance:
                return obj
        return None

    def _judge(self, obj: PointObject) -> Placement:
        for hole in self.holes:
            offset = float(np.linalg.norm(obj.position[:2] - hole.position[:2]))
            if offset > hole.radius or abs(obj.position[2] - hole.position[2]) > self.grasp_tolerance:
                continue
            if hole.kind != _HOLE_FOR[obj.kind]:
                return Placement(obj.name, hole.name, False, f"a {obj.kind} does not fit the {hole.kind} hole")
            if obj.colour is not None and hole.colour is not None and obj.colour != hole.colour:
                return Placement(obj.name, hole.name, False,
                                 f"a {obj.colour} {obj.kind} does not belong in the {hole.colour} hole")
            if obj.kind == "cube":
                error = (obj.yaw - hole.yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4
                if abs(error) > self.yaw_tolerance:
                    return Placement(obj.name, hole.name, False,
                                     f"cube {math.degrees(error):.1f} deg off the square hole")
            return Placement(obj.name, hole.name, True, f"in {hole.name}, {offset * 1e3:.1f} mm off centre")
        return Placement(obj.name, None, False, "released outside every hole")
