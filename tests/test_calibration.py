"""Overhead calibration from the rendered ArUco markers: table points and raised hole centres in mm."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from control.vision.calibration import CalibrationError, calibrate_table, detect_markers, fit_table_calibration
from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell import default_workcell
from sim_backends.workcell.render import RenderParams, overhead_camera_pose, project_centroids, render

CELL = default_workcell()
POSE = overhead_camera_pose()
CAMERAS = {"plain": PinholeCamera(), "distorted": PinholeCamera(k1=-0.12, k2=0.03)}
NOISY = RenderParams(noise_sigma=2.0, blur_ksize=3, gain=0.95, offset=5.0, seed=3)


@pytest.mark.parametrize("name", CAMERAS)
@pytest.mark.parametrize("params", [RenderParams(), NOISY], ids=["clean", "noisy"])
def test_hole_centres_map_to_world_within_2_mm(name: str, params: RenderParams) -> None:
    camera = CAMERAS[name]
    image = render(CELL, POSE, camera, params=params, rng=np.random.default_rng(0))
    calibration = calibrate_table(image, CELL.marker_corners(), camera.matrix, camera.dist_coeffs)
    assert calibration.marker_ids == (0, 1, 2, 3) and calibration.rms_px < 1.5
    assert np.allclose(calibration.world_from_camera[:3, 3], POSE[:3, 3], atol=5e-3)
    seen = project_centroids(CELL, POSE, camera)
    for box in CELL.boxes:
        for kind, centre in (("round", box.round_hole_centre()), ("square", box.square_hole_centre())):
            world = calibration.pixel_to_world(np.array(seen[f"{box.name}_{kind}"]), float(centre[2]))
            assert np.linalg.norm(world - centre) < 2e-3, f"{box.name}_{kind}"


def test_table_points_round_trip_and_the_homography_is_wrong_above_the_table() -> None:
    camera = CAMERAS["plain"]
    calibration = calibrate_table(render(CELL, POSE, camera), CELL.marker_corners(), camera.matrix)
    table = np.array([[0.1, 0.2], [0.3, -0.25], [0.45, 0.0], [0.2, 0.1]])
    pixels = camera.project_points(POSE, np.column_stack([table, np.zeros(4)]))
    assert np.abs(calibration.pixel_to_table(pixels) - table).max() < 1e-3
    assert np.abs(calibration.table_to_pixel(table) - pixels).max() < 0.5
    assert calibration.pixel_to_table(pixels[0]).shape == (2,)
    box = CELL.boxes[0]
    hole = box.square_hole_centre()
    pixel = camera.project_points(POSE, hole)[0]
    assert np.linalg.norm(calibration.pixel_to_table(pixel) - hole[:2]) > 0.02
    assert np.linalg.norm(calibration.pixel_to_world(pixel, float(hole[2])) - hole) < 1e-3
    assert np.abs(calibration.world_to_pixel(hole) - pixel).max() < 0.5


def test_too_few_markers_is_a_clear_error() -> None:
    three = replace(CELL, markers=CELL.markers[:3])
    camera = CAMERAS["plain"]
    image = render(three, POSE, camera)
    assert sorted(detect_markers(image)) == [0, 1, 2]
    with pytest.raises(CalibrationError, match=r"found 3 of the calibration markers \[0, 1, 2, 3\].*need at least 4"):
        calibrate_table(image, CELL.marker_corners(), camera.matrix)
    with pytest.raises(CalibrationError, match="need at least 4"):
        fit_table_calibration({}, CELL.marker_corners(), camera.matrix, min_markers=0)
