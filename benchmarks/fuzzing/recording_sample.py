"""A small real recording for fuzzing the MCAP reader: every kind of message the recorder writes.

`sample_recording(path)` records 4 control periods with the project's `Recorder` (joint states,
controller internals, a variable-length group, transforms, events, a 32x24 camera frame every
other period, two TOML attachments) in chunks of two periods, so a truncated or damaged copy has
complete chunks before the damage. A few kilobytes: one read costs about a millisecond.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from recordings import ARM_FRAMES, Recorder

PERIODS = 4
RATE = 50.0
JOINTS = ("base", "shoulder", "elbow", "wrist_pitch", "wrist_roll")


def sample_recording(path: Path) -> Path:
    """Write the sample to `path` (see the module docstring); returns `path`."""
    image = np.zeros((24, 32, 3), np.uint8)
    image[6:18, 8:24] = (0, 0, 255)
    attachments = {"bench.toml": '[driver]\ndriver = "pulse_card"\n', "scenario.toml": 'objects = ["cube"]\n'}
    with Recorder(path, run_info={"bench": "fuzz", "seed": 1, "clock": "lockstep"}, attachments=attachments,
                  chunk_seconds=2 / RATE, chunk_bytes=4096) as rec:
        for p in range(PERIODS):
            t = p / RATE
            q = np.linspace(-0.5, 0.5, len(JOINTS)) + 0.01 * p
            rec.joint_state("commanded", p, t, JOINTS, q, np.zeros(len(JOINTS)))
            rec.joint_state("measured", p, t, JOINTS, q - 0.001)
            rec.internals("image_error", p, t, ["e_u", "e_v", "norm"], [1.0 * p, -2.0, 3.0])
            rec.internals("ibvs_singular_values", p, t, None, np.arange(p % 4 + 1, dtype=float))
            rec.transforms(p, t, [(ARM_FRAMES[i], ARM_FRAMES[i + 1], np.eye(4)) for i in range(2)])
            if p % 2 == 0:
                rec.image("overhead", p, t, image)
                rec.log(p, t, "INFO", "task", f"period {p}")
    return path
