"""The FPGA pulse card: wire protocol (wire), configuration (config), driver (driver)."""

from drivers.pulse_card.config import PulseCardConfig, StepperJoint
from drivers.pulse_card.driver import ProtocolCounters, PulseCardDriver

__all__ = ["ProtocolCounters", "PulseCardConfig", "PulseCardDriver", "StepperJoint"]
