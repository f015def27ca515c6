"""Emulated FPGA pulse card."""
