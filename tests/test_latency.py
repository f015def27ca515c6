"""Latency compensation: a gripper-camera pixel and cube angle moved to the pose the command starts from."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.vision.latency import reproject_on_plane, rotate_image_angle
from sim_backends.pinhole import PinholeCamera
from sim_backends.workcell.render import overhead_camera_pose

CAMERA = PinholeCamera(k1=-0.1, k2=0.02)


def test_the_pixel_follows_the_camera_and_matches_a_fresh_projection() -> None:
    point = np.array([0.26, 0.03, 0.035])  # a cube's top-face centre
    then = overhead_camera_pose(0.30, (0.25, 0.0))
    now = overhead_camera_pose(0.30, (0.262, -0.004))  # the camera moved 12.6 mm since the exposure
    seen = CAMERA.project_points(then, point)[0]
    moved = reproject_on_plane(seen, CAMERA.matrix, CAMERA.dist_coeffs, then, now, plane_z=0.035)
    assert moved is not None
    assert np.allclose(moved, CAMERA.project_points(now, point)[0], atol=1e-6)
    assert np.hypot(*(moved - seen)) > 20.0  # a real shift: 12.6 mm at 0.265 m is ~28 px
    same = reproject_on_plane(seen, CAMERA.matrix, CAMERA.dist_coeffs, then, then, plane_z=0.035)
    assert same is not None and np.allclose(same, seen, atol=1e-9)


def test_a_ray_that_misses_the_plane_gives_none() -> None:
    camera_below = overhead_camera_pose(0.02, (0.25, 0.0))
    assert reproject_on_plane(np.array([320.0, 240.0]), CAMERA.matrix, CAMERA.dist_coeffs, camera_below,
                              camera_below, plane_z=0.035) is None  # the plane is behind the camera


@pytest.mark.parametrize(("angle", "then", "now", "expected"), [
    (10.0, 0.0, 4.0, 6.0), (-44.0, 0.0, 3.0, 43.0), (0.0, 30.0, 30.0, 0.0), (1.5, 89.0, 135.0, -44.5),
    (1.5, 89.0, -1.0, 1.5)])
def test_the_cube_angle_turns_against_the_tool(angle: float, then: float, now: float, expected: float) -> None:
    got = rotate_image_angle(math.radians(angle), math.radians(then), math.radians(now))
    assert math.degrees(got) == pytest.approx(expected)
