"""Bench files for the calibration tests: one under calibration and the truth its twin is built from."""

from __future__ import annotations

from pathlib import Path

from hil.run.config_files import builtin_config

#: the twin's gripper camera mount [m] (the bench file under calibration says 50 mm above, no mount_behind)
TRUE_ABOVE, TRUE_BEHIND = 0.055, 0.030
#: the gripper camera's distortion in both files (the twin renders it, the procedure undistorts with it)
DISTORTION = "distortion = [-0.04, 0.01, 0.0, 0.0, 0.0]\nlatency_s"


def bench_pair(tmp: Path, name: str = "pulse_card_5dof.toml") -> tuple[Path, Path]:
    """A bench file under calibration (the built-in `name` with a distorted gripper camera) and its truth twin
    (the same, its camera mounted at TRUE_ABOVE, TRUE_BEHIND)."""
    text = builtin_config(name).read_text()
    gripper = text.index("[bench.cameras.gripper]")
    text = text[:gripper] + text[gripper:].replace("distortion = [0.0, 0.0, 0.0, 0.0, 0.0]\nlatency_s", DISTORTION, 1)
    bench, twin = tmp / f"{Path(name).stem}.toml", tmp / f"{Path(name).stem}.truth.toml"
    bench.write_text(text)
    twin.write_text(text.replace("mount_above = 0.05 ", f"mount_above = {TRUE_ABOVE}").replace(
        "# mount_behind = 0.0233 ", f"mount_behind = {TRUE_BEHIND}"))
    return bench, twin
