"""control.servo.interaction: normalised coordinates and the point interaction matrix (Pan et al. eq. 3)
against a hand-computed point and central differences of the projection under a camera twist."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.servo import InteractionWorkspace, normalised, point_interaction

K = np.array([[600.0, 0.0, 320.0], [0.0, 580.0, 240.0], [0.0, 0.0, 1.0]])


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def se3_exp(twist: np.ndarray) -> np.ndarray:
    """exp of the twist (v, w) as a 4x4 pose: the motion of a frame moving with it (its own axes) for 1 s."""
    v, w = twist[:3], twist[3:]
    angle = float(np.linalg.norm(w))
    ws = _skew(w)
    if angle < 1e-9:
        r, left = np.eye(3) + ws, np.eye(3) + 0.5 * ws
    else:
        a, b = math.sin(angle) / angle, (1.0 - math.cos(angle)) / angle**2
        r = np.eye(3) + a * ws + b * ws @ ws
        left = np.eye(3) + b * ws + (angle - math.sin(angle)) / angle**3 * ws @ ws
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = r, left @ v
    return t


def _project(world_from_camera: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Normalised coordinates (N, 2) of world points seen from a camera pose."""
    p = (points - world_from_camera[:3, 3]) @ world_from_camera[:3, :3]
    return p[:, :2] / p[:, 2:3]


def test_hand_computed_point() -> None:
    x, y, z = 0.1, -0.2, 0.5
    expected = np.array([
        [-1 / z, 0.0, x / z, x * y, -(1 + x * x), y],
        [0.0, -1 / z, y / z, 1 + y * y, -x * y, -x],
    ])
    np.testing.assert_array_equal(point_interaction([[x, y]], z), expected)
    np.testing.assert_allclose(expected, [[-2.0, 0.0, 0.2, -0.02, -1.01, -0.2], [0.0, -2.0, -0.4, 1.04, 0.02, -0.1]],
                               atol=1e-15)


def test_rows_interleave_points_and_depths_broadcast() -> None:
    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.5, 0.5, size=(5, 2))
    depth = rng.uniform(0.2, 2.0, size=5)
    matrix = point_interaction(xy, depth)
    assert matrix.shape == (10, 6)
    for i in range(5):
        np.testing.assert_array_equal(matrix[2 * i:2 * i + 2], point_interaction(xy[i:i + 1], depth[i]))
    np.testing.assert_array_equal(point_interaction(xy, 0.7), point_interaction(xy, np.full(5, 0.7)))


def test_writes_into_out() -> None:
    xy = np.array([[0.1, 0.2], [-0.3, 0.05]])
    out = np.full((4, 6), np.nan)
    assert point_interaction(xy, [0.4, 0.6], out=out) is out
    np.testing.assert_array_equal(out, point_interaction(xy, [0.4, 0.6]))
    with pytest.raises(ValueError, match=r"out: expected a C-contiguous float64 array of shape \(4, 6\)"):
        point_interaction(xy, 0.4, out=np.empty((6, 4)).T)


def test_workspace_fills_without_allocating_and_halves() -> None:
    xy = np.array([[0.1, 0.2], [-0.3, 0.05], [0.2, -0.1]])
    ws = InteractionWorkspace(3)
    ws.xy[:] = xy
    ws.inverse_depth[:] = 1.0 / np.array([0.5, 0.8, 1.1])
    full = ws.fill().copy()
    assert ws.fill() is ws.matrix
    np.testing.assert_array_equal(full, point_interaction(xy, [0.5, 0.8, 1.1]))
    np.testing.assert_array_equal(ws.fill(half=True), 0.5 * full)


def test_matches_central_differences_of_the_projection() -> None:
    """Move the camera by exp(h twist) in its own frame, reproject: d(xy)/dt = L twist."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        camera = se3_exp(rng.normal(scale=[0.2, 0.2, 0.2, 0.3, 0.3, 0.3]))
        local = np.column_stack([rng.uniform(-0.4, 0.4, (6, 2)), rng.uniform(0.3, 3.0, 6)])  # in front of it
        points = local @ camera[:3, :3].T + camera[:3, 3]
        twist = rng.normal(scale=[0.1, 0.1, 0.1, 0.5, 0.5, 0.5])
        h = 1e-6
        ahead, behind = _project(camera @ se3_exp(h * twist), points), _project(camera @ se3_exp(-h * twist), points)
        rate = (ahead - behind) / (2 * h)
        xy = _project(camera, points)
        np.testing.assert_allclose(point_interaction(xy, local[:, 2]) @ twist, rate.reshape(-1), rtol=1e-6, atol=1e-8)


def test_normalised() -> None:
    pixels = np.array([[320.0, 240.0], [920.0, 820.0], [20.0, 95.0]])
    np.testing.assert_array_equal(normalised(pixels, K), [[0.0, 0.0], [1.0, 1.0], [-0.5, -0.25]])
    out = np.empty((3, 2))
    assert normalised(pixels, K, out=out) is out
    with pytest.raises(ValueError, match="camera_matrix: expected a 3x3 matrix"):
        normalised(pixels, np.eye(4))
    with pytest.raises(ValueError, match=r"pixels: expected an \(N, 2\) array"):
        normalised(pixels.reshape(-1), K)


@pytest.mark.parametrize(("xy", "depth", "message"), [
    ([[0.1, math.nan]], 0.5, "xy: expected finite values"),
    ([0.1, 0.2], 0.5, r"xy: expected an \(N, 2\) array"),
    (np.empty((0, 2)), 0.5, "N >= 1"),
    ([[0.1, 0.2]], 0.0, r"depth: expected finite depths > 0 \[m\]"),
    ([[0.1, 0.2]], math.inf, r"depth: expected finite depths > 0 \[m\]"),
    ([[0.1, 0.2], [0.0, 0.0]], [0.5, 0.5, 0.5], r"depth: expected a scalar or shape \(2,\)"),
])
def test_bad_inputs_raise_one_line(xy: object, depth: object, message: str) -> None:
    with pytest.raises(ValueError, match=message) as info:
        point_interaction(xy, depth)  # type: ignore[arg-type]
    assert "\n" not in str(info.value)
