"""Emulated FPGA pulse card (docs/pulse_card_protocol.md), served on a pseudo-terminal."""

from sim_backends.pulse_card.card import PulseCard
from sim_backends.pulse_card.emulator import EmulatorStats, PulseCardEmulator
from sim_backends.pulse_card.faults import FaultPlan

__all__ = ["EmulatorStats", "FaultPlan", "PulseCard", "PulseCardEmulator"]
