"""control.servo: classical IBVS of point features (Pan et al. 2018, eqs. 1-6), pure maths.

interaction: normalised coordinates and the interaction matrix (eq. 3); ibvs: the law
v = -lambda L^+ e (eqs. 1, 4); arm_velocity: camera twist to joint velocities (eqs. 5-6);
fast_jacobian: the arm's geometric Jacobian in preallocated buffers for the servo loop.
"""

from control.servo.arm_velocity import JointVelocity, velocity_twist
from control.servo.fast_jacobian import FastJacobian
from control.servo.ibvs import AdaptiveGain, IbvsLaw, IbvsOptions, IbvsStep, Interaction, SingularInteraction
from control.servo.interaction import InteractionWorkspace, normalised, point_interaction

__all__ = [
    "AdaptiveGain",
    "FastJacobian",
    "IbvsLaw",
    "IbvsOptions",
    "IbvsStep",
    "Interaction",
    "InteractionWorkspace",
    "JointVelocity",
    "SingularInteraction",
    "normalised",
    "point_interaction",
    "velocity_twist",
]
