"""Which of the built-in files in hil/configs/ a command uses when none is given.

The one place that names the default arm: `hil run`, `hil emulate bench`, the demo and the tests
read their default bench and scenario files from here.
"""

DEFAULT_BENCH_FILE = "pulse_card_5dof.toml"
"""The built-in 5-DOF arm on the FPGA pulse-train card (Tsai et al.'s bench)."""
DEFAULT_SCENARIO_FILE = "pick_place_default.toml"
"""The pick-and-place of the default work cell's 8 objects."""
