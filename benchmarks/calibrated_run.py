"""Benchmark: the whole calibration rehearsed on the twin, then `hil run` on the calibrated bench file.

A bench file under calibration (the built-in pulse-card bench as shipped: a nominal 600 px pinhole
gripper camera without distortion, mounted 50 mm above the tool point with no mount_behind) and the
truth the twin is built from (the gripper camera's `TRUE_CAMERA` intrinsics and distortion, 55 mm
above and 30 mm behind). `hil calibrate camera --camera gripper`, `hil calibrate hand-eye` on its
output, then `hil calibrate reference-pixel` on that, all against the twin, then the default
scenario's 8 objects (or `tasks`) on the twin with the calibrated bench file, and, for comparison,
with the uncalibrated one. Reports the intrinsics' error [%, and k1, k2], the mount's [mm], the
reference pixel's [px], the objects each run placed correctly (the twin's world judges), and the wall
time of each step [s].
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from hil.cli import main
from hil.run import run_bench
from hil.run.config import load_bench, load_scenario
from hil.run.config_files import builtin_config, set_toml_values

TRUE_ABOVE, TRUE_BEHIND = 0.055, 0.030
TRUE_CAMERA = {"fx": 610.0, "fy": 598.0, "cx": 331.0, "cy": 236.0, "distortion": [-0.04, 0.01, 0.0, 0.0, 0.0]}


def _benches(root: Path) -> tuple[Path, Path]:
    """The bench file under calibration and the twin's truth, written into `root`."""
    text = builtin_config("pulse_card_5dof.toml").read_text()
    bench, truth = root / "bench.toml", root / "truth.toml"
    bench.write_text(text)
    truth.write_text(set_toml_values(text, {"bench.cameras.gripper": {
        **TRUE_CAMERA, "mount_above": TRUE_ABOVE, "mount_behind": TRUE_BEHIND}}))
    return bench, truth


def _cli(args: list[str]) -> tuple[int, str, float]:
    """Run `hil ARGS` quietly: exit code, its stdout, wall time [s]."""
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(args)
    if code != 0:
        print(err.getvalue(), file=sys.stderr)
    return code, out.getvalue(), time.perf_counter() - t0


def run(tasks: tuple[str, ...] = ()) -> dict[str, float]:
    """One rehearsal: calibrate on the twin, then run `tasks` (empty: all 8 objects); figures as described above."""
    with tempfile.TemporaryDirectory(prefix="hil-bench-calibrated-") as tmp:
        root = Path(tmp)
        bench, truth = _benches(root)
        camera, eye, calibrated = root / "camera.toml", root / "hand_eye.toml", root / "calibrated.toml"
        code, _, camera_s = _cli(["calibrate", "camera", "--camera", "gripper", "--bench", str(bench), "--twin",
                                  str(truth), "--out", str(camera)])
        assert code == 0, "camera calibration failed"
        code, _, eye_s = _cli(["calibrate", "hand-eye", "--bench", str(camera), "--twin", str(truth), "--out",
                               str(eye)])
        assert code == 0, "hand-eye failed"
        code, printed, ref_s = _cli(["calibrate", "reference-pixel", "--bench", str(eye), "--twin", str(truth),
                                     "--out", str(calibrated)])
        assert code == 0, "reference-pixel failed"
        gripper = tomllib.loads(calibrated.read_text())["bench"]["cameras"]["gripper"]
        ref_error = float(printed.split("error ")[1].split(" px")[0])
        scenario = root / "scenario.toml"
        names = ", ".join(f'"{t}"' for t in tasks)
        scenario.write_text(f'[scenario]\nworkcell = "default"\nseed = 0\ntasks = [{names}]\n')
        twin = load_bench(truth)
        t0 = time.perf_counter()
        result = run_bench(load_bench(calibrated), load_scenario(scenario), root / "calibrated.mcap", twin=twin)
        run_s = time.perf_counter() - t0
        nominal = run_bench(load_bench(bench), load_scenario(scenario), root / "nominal.mcap", twin=twin)
    correct = sum(bool(p["correct"]) for p in result.placements)
    k1, k2 = gripper["distortion"][:2]
    return {
        "intrinsics_error_max_percent": 100 * max(abs(gripper[k] / TRUE_CAMERA[k] - 1)
                                                  for k in ("fx", "fy", "cx", "cy")),
        "k1_error": abs(k1 - TRUE_CAMERA["distortion"][0]),
        "k2_error": abs(k2 - TRUE_CAMERA["distortion"][1]),
        "mount_above_error_mm": abs(gripper["mount_above"] - TRUE_ABOVE) * 1e3,
        "mount_behind_error_mm": abs(gripper["mount_behind"] - TRUE_BEHIND) * 1e3,
        "mount_residual_mm": float(gripper["mount_residual_mm"]),
        "reference_pixel_error_px": ref_error,
        "objects": float(result.objects_total),
        "placed_calibrated": float(correct),
        "placed_uncalibrated": float(sum(bool(p["correct"]) for p in nominal.placements)),
        "camera_wall_s": camera_s,
        "hand_eye_wall_s": eye_s,
        "reference_pixel_wall_s": ref_s,
        "run_wall_s": run_s,
        "run_sim_s": result.sim_time_s,
        "faults": float(len(result.faults)),
        "sim_per_wall": result.sim_time_s / run_s if run_s > 0 else float(np.nan),
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
