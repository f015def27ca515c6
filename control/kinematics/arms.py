"""Arm models as data: the 5-DOF arm of Tsai et al. (2015) and the HIWIN RA605 of Pan et al. (2018).

Tsai 5-DOF (Table I of the paper; the lengths are ours, the paper gives none)::

    joint  name         a    alpha   d    theta offset   limits (rad, = hil/configs/pulse_card_5dof.toml)
    1      base         0    +90deg  d1   0              +-2.967 (+-170 deg)
    2      shoulder     a1   0       0    0              +-1.571 (+-90 deg)
    3      elbow        a2   0       0    0              +-2.356 (+-135 deg)
    4      wrist_pitch  0    +90deg  0    +90deg         +-2.094 (+-120 deg)
    5      wrist_roll   0    0       d2   0              +-3.1416

    At q = 0 the arm is stretched out horizontally along base +x at shoulder height d1, the
    tool axis (tool z) continuing the forearm. q2 is the upper arm's elevation above the
    horizontal, q3 the forearm's relative to the upper arm (q3 < 0 bends the forearm down:
    elbow up), q2 + q3 + q4 the tool axis' elevation (the pitch; -90 deg points straight
    down). The +90 deg offset of joint 4 is what makes q4 = 0 mean "tool axis along the
    forearm", so that pitch = q2 + q3 + q4 (the paper's eq. 17).

    Default lengths d1 = 0.30, a1 = 0.24, a2 = 0.18, d2 = 0.12 m (shoulder height, upper
    arm, forearm, wrist-pitch axis to tool point). Base on the table, tool straight down: the
    wrist centre sits d2 above the tool point, (r, z - d1 + d2) from the shoulder in the
    arm's plane. The first candidate (d1 = 0.20, a1 = a2 = 0.22 m) fails: the
    cube-placing depth 0.35 m at r = 0.35 m puts the wrist centre 0.442 m from the shoulder
    (reach 0.44 m), and near the base at placing heights the shoulder would need ~109 deg
    (limit 90). Over the box r in [0.18, 0.35] m, z in [0, 0.35] m (every Remark-2 depth
    and the vertical moves between them) the defaults keep the elbow-up solution inside
    the bench limits by >= 3 deg (shoulder -9.6..86.7 deg, elbow -131.8..-41.3 deg, wrist
    pitch -90.2..19.5 deg) and the wrist centre at 43-94 % of the reach (away from the
    stretched-arm singularity); the tests check this. A grid search over d1, a1, a2 in 1 cm
    steps found no lengths that also reach r = 0.15 m at every height inside these limits:
    the shoulder cannot pass vertical (+-90 deg) and the elbow cannot fold past 135 deg.
    These lengths reach r = 0.15 m with the shoulder up to +94 deg and the elbow down to
    -141.4 deg.

HIWIN RA605 (Pan et al., Table 1, whose columns the PDF extraction lost). Values kept: d1 =
0.375, a1 = 0.03, a2 = 0.340, a3 = 0.04, d4 = 0.338, d6 = 0.0865 m, twists alternating
+-90 deg. Reconstructed standard D-H table (our numbering: link i carries joint i)::

    joint  a       alpha   d       theta offset   limits (deg, see below)
    1      0.030   -90deg  0.375   0              -165 .. 165
    2      0.340   0       0       -90deg         -85 .. 125
    3      0.040   -90deg  0       0              -185 .. 55
    4      0       +90deg  0.338   0              -190 .. 190
    5      0       -90deg  0       0              -115 .. 115
    6      0       0       0.0865  0              -360 .. 360

    At q = 0: upper arm vertical, the 0.04 m elbow offset vertical above the elbow axis,
    forearm (d4) horizontal along base +x, tool axis along +x; the flange is at
    (0.03 + 0.338 + 0.0865, 0, 0.375 + 0.340 + 0.04) = (0.4545, 0, 0.755) m. The paper's
    printed matrices use alpha1 = +90 deg with a +90 deg offset on theta2 (its 1T2 has
    translation (-a2 sin th2, a2 cos th2)); we flip that first twist to -90 deg (and the
    offset to -90 deg) so that, with alpha3 = -90 deg as printed, the forearm points forward
    at q = 0 without a 180 deg offset on joint 3 and a negative a3.
    Limits: the data sheet's ranges (J2 -125..+85, J3 -55..+185 deg) with the signs of J2
    and J3 flipped, since in these frames q2 > 0 leans the upper arm forward and q3 > 0
    tilts the forearm down; the wide ranges then go to the forward lean and to the forearm
    folding up and over. A plausible reading, not checked against a real controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from control.kinematics.dh import DHArm, DHLink

DEG = math.pi / 180.0

TSAI_JOINT_NAMES: tuple[str, ...] = ("base", "shoulder", "elbow", "wrist_pitch", "wrist_roll")
TSAI_LOWER: tuple[float, ...] = (-2.967, -1.571, -2.356, -2.094, -3.1416)
TSAI_UPPER: tuple[float, ...] = (2.967, 1.571, 2.356, 2.094, 3.1416)


@dataclass(frozen=True)
class TsaiGeometry:
    """Link lengths (m) of the Tsai 5-DOF arm and its joint limits (rad, bench joint order)."""

    d1: float = 0.30
    a1: float = 0.24
    a2: float = 0.18
    d2: float = 0.12
    lower: tuple[float, ...] = TSAI_LOWER
    upper: tuple[float, ...] = TSAI_UPPER
    joint_names: tuple[str, ...] = TSAI_JOINT_NAMES

    def __post_init__(self) -> None:
        for key in ("lower", "upper"):  # tuples of floats keep the geometry hashable
            object.__setattr__(self, key, tuple(float(v) for v in getattr(self, key)))
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        if min(self.d1, self.a1, self.a2, self.d2) <= 0.0:
            raise ValueError(f"Tsai link lengths must be positive: {self}")
        if not len(self.lower) == len(self.upper) == len(self.joint_names) == 5:
            raise ValueError("Tsai arm needs 5 lower limits, 5 upper limits and 5 joint names")
        for name, lo, hi in zip(self.joint_names, self.lower, self.upper, strict=True):
            if not lo < hi:
                raise ValueError(f"joint {name!r}: lower limit {lo} is not below upper limit {hi}")

    @property
    def reach(self) -> float:
        """Largest shoulder-to-wrist-centre distance (m)."""
        return self.a1 + self.a2

    @property
    def min_reach(self) -> float:
        """Smallest shoulder-to-wrist-centre distance (m), ignoring joint limits."""
        return abs(self.a1 - self.a2)


def tsai_arm(geometry: TsaiGeometry, name: str = "tsai_5dof") -> DHArm:
    """The DHArm of Tsai's Table I for the given lengths and limits."""
    g = geometry
    rows = (
        (0.0, 90 * DEG, g.d1, 0.0),
        (g.a1, 0.0, 0.0, 0.0),
        (g.a2, 0.0, 0.0, 0.0),
        (0.0, 90 * DEG, 0.0, 90 * DEG),
        (0.0, 0.0, g.d2, 0.0),
    )
    links = tuple(
        DHLink(a=a, alpha=alpha, d=d, theta_offset=off, lower=lo, upper=hi, name=nm)
        for (a, alpha, d, off), lo, hi, nm in zip(rows, g.lower, g.upper, g.joint_names, strict=True)
    )
    return DHArm(name=name, links=links)


TSAI_GEOMETRY = TsaiGeometry()
TSAI_5DOF = tsai_arm(TSAI_GEOMETRY)

HIWIN_RA605 = DHArm(
    name="hiwin_ra605",
    links=(
        DHLink(a=0.030, alpha=-90 * DEG, d=0.375, lower=-165 * DEG, upper=165 * DEG, name="j1"),
        DHLink(a=0.340, alpha=0.0, d=0.0, theta_offset=-90 * DEG, lower=-85 * DEG, upper=125 * DEG, name="j2"),
        DHLink(a=0.040, alpha=-90 * DEG, d=0.0, lower=-185 * DEG, upper=55 * DEG, name="j3"),
        DHLink(a=0.0, alpha=90 * DEG, d=0.338, lower=-190 * DEG, upper=190 * DEG, name="j4"),
        DHLink(a=0.0, alpha=-90 * DEG, d=0.0, lower=-115 * DEG, upper=115 * DEG, name="j5"),
        DHLink(a=0.0, alpha=0.0, d=0.0865, lower=-360 * DEG, upper=360 * DEG, name="j6"),
    ),
    tool=np.eye(4),
)
