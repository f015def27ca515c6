"""`hil orient` as a user runs it: PNG files in, one line (or JSON object) per image out, exit codes."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
from orientation_shapes import HEXAGON, OCTAGON, SQUARE, render, rotate, turned, wrap_deg

from hil.tools.orient import run_orient

HIL = [sys.executable, "-m", "hil"]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, "orient", *args], capture_output=True, text=True, timeout=60)


def _paint(coverage: np.ndarray, fg: tuple[int, int, int], bg: tuple[int, int, int]) -> np.ndarray:
    a = coverage.astype(float)[..., None] / 255
    return (a * np.array(fg) + (1 - a) * np.array(bg)).round().astype(np.uint8)


def test_text_and_json_output(tmp_path: Path) -> None:
    light = tmp_path / "light_square.png"
    dark = tmp_path / "dark_square.png"
    cv2.imwrite(str(light), _paint(rotate(render(SQUARE), 12.5), (250, 250, 250), (10, 10, 10)))
    cv2.imwrite(str(dark), _paint(rotate(render(SQUARE), -31.0), (30, 30, 160), (200, 200, 200)))
    result = _run(str(light), str(dark))
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 2 and result.stderr == ""
    parsed = [re.fullmatch(r"(.+): (-?\d+\.\d{3}) deg", line) for line in lines]
    assert all(parsed), lines
    assert [m.group(1) for m in parsed] == [str(light), str(dark)]
    assert abs(float(parsed[0].group(2)) - 12.5) < 0.01 and abs(float(parsed[1].group(2)) + 31.0) < 0.01

    result = _run(str(light), "--method", "minarearect", "--json")
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    assert set(record) == {"image", "method", "angle_deg"}
    assert record["image"] == str(light) and record["method"] == "minarearect"
    assert abs(record["angle_deg"] - 12.5) < 0.01


def test_unreadable_and_empty_images_fail_but_the_others_run(tmp_path: Path) -> None:
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), rotate(render(SQUARE), 7.0))
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"this is not a PNG")
    empty = tmp_path / "empty.png"
    cv2.imwrite(str(empty), np.full((100, 100, 3), 90, np.uint8))
    missing = tmp_path / "missing.png"
    result = _run(str(broken), str(good), str(empty), str(missing), "--json")
    assert result.returncode == 1
    records = [json.loads(line) for line in result.stdout.splitlines()]
    assert [r["image"] for r in records] == [str(good)]
    errors = result.stderr.splitlines()
    assert len(errors) == 3
    assert str(broken) in errors[0] and "cannot read" in errors[0]
    assert str(empty) in errors[1] and "no object" in errors[1]
    assert str(missing) in errors[2] and "no such file" in errors[2]


def test_bad_cli_input_exits_2(tmp_path: Path) -> None:
    result = _run("x.png", "--method", "hough")
    assert result.returncode == 2 and "invalid choice" in result.stderr
    assert _run().returncode == 2  # no image
    err = io.StringIO()
    assert run_orient(["x.png"], shape="square", symmetry_deg=45.0, out=io.StringIO(), err=err) == 2
    assert "--symmetry-deg" in err.getvalue()


def test_polygons_in_process(tmp_path: Path) -> None:
    octagon = tmp_path / "octagon.png"
    hexagon = tmp_path / "hexagon.png"
    cv2.imwrite(str(octagon), _paint(rotate(render(OCTAGON), 15.0), (0, 200, 0), (0, 0, 0)))
    cv2.imwrite(str(hexagon), _paint(render(turned(HEXAGON, -20.0)), (20, 20, 20), (240, 240, 240)))
    out = io.StringIO()
    assert run_orient([str(octagon)], shape="polygon", symmetry_deg=45.0, as_json=True, out=out) == 0
    assert abs(json.loads(out.getvalue())["angle_deg"] - 15.0) < 0.01
    for method, tolerance in [("projection", 0.05), ("minarearect", 0.05), ("moments", 0.2)]:
        out = io.StringIO()
        assert run_orient([str(hexagon)], method, "polygon", as_json=True, out=out) == 0
        assert abs(wrap_deg(json.loads(out.getvalue())["angle_deg"] + 20.0, 180.0)) < tolerance, method
