"""Orientation estimation (Tsai et al. 2015, Section III) on the protocol of Tables II-IV, and its convention."""

from __future__ import annotations

import math

import numpy as np
import pytest
from orientation_shapes import HEXAGON, OCTAGON, SQUARE, render, render_exact, render_uv, rotate, turned, wrap_deg

from control.vision.orientation import (
    boundary_points,
    estimate_orientation_minarearect,
    estimate_orientation_moments,
    estimate_orientation_projection,
    largest_object_mask,
    modification_rule,
    projection_width,
)
from sim_backends.pinhole import PinholeCamera, image_angle_of_square

# Tables II-IV: the ground-truth rotations [deg] of each pattern, its symmetry and the estimator arguments.
HEXAGON_ANGLES = [s * a for a in (5, 10, 15, 20, 25) for s in (1, -1)]
SQUARE_ANGLES = [s * a for a in (10, 20, 30, 40, 5, 15, 25, 35) for s in (1, -1)]
OCTAGON_ANGLES = [s * a for a in (5, 10, 15, 20) for s in (1, -1)]
PATTERNS = {
    "hexagon": (HEXAGON, HEXAGON_ANGLES, 180.0, {"shape": "polygon"}),
    "square": (SQUARE, SQUARE_ANGLES, 90.0, {"shape": "square"}),
    "octagon": (OCTAGON, OCTAGON_ANGLES, 45.0, {"shape": "polygon", "symmetry_deg": 45.0}),
}


@pytest.fixture(scope="module")
def rotated() -> dict[str, list[tuple[float, np.ndarray]]]:
    """Each pattern rendered once at rest (400x400, 200 px shapes) and rotated bilinearly to the tables' angles."""
    out = {}
    for name, (vertices, angles, _, _) in PATTERNS.items():
        base = render(vertices)
        out[name] = [(float(a), rotate(base, a)) for a in angles]
    return out


def _errors(images: list[tuple[float, np.ndarray]], estimator, period: float, offset: float = 0.0,
            **kwargs) -> list[float]:
    return [abs(wrap_deg(estimator(img, **kwargs).angle_deg - (truth + offset), period)) for truth, img in images]


@pytest.mark.parametrize("name", list(PATTERNS))
def test_projection_method_meets_tables_ii_to_iv(rotated, name: str) -> None:
    _, _, period, kwargs = PATTERNS[name]
    errors = _errors(rotated[name], estimate_orientation_projection, period, **kwargs)
    assert max(errors) < 0.35  # the paper's bound
    assert max(errors) < 0.05  # our target (measured: about 0.002 deg)


@pytest.mark.parametrize("name", list(PATTERNS))
def test_minarearect_on_the_same_boundary_agrees(rotated, name: str) -> None:
    _, _, period, kwargs = PATTERNS[name]
    assert max(_errors(rotated[name], estimate_orientation_minarearect, period, **kwargs)) < 0.05


def test_moments_succeed_on_the_nonregular_hexagon(rotated) -> None:
    # The moments baseline reports the minor axis: the hexagon's narrow direction, 0 deg at rest.
    assert max(_errors(rotated["hexagon"], estimate_orientation_moments, 180.0, shape="polygon")) < 0.1


def test_moments_fail_on_the_square_as_in_table_iii(rotated) -> None:
    errors = _errors(rotated["square"], estimate_orientation_moments, 90.0, shape="square")
    assert min(errors) > 5.0  # every angle wrong (Table III: 8-54 deg)


def test_moments_fail_on_the_octagon_as_in_table_iv(rotated) -> None:
    errors = _errors(rotated["octagon"], estimate_orientation_moments, 45.0, shape="polygon", symmetry_deg=45.0)
    # Modulo 45 deg no error exceeds 22.5; the estimate does not follow the rotation at all.
    assert max(errors) > 15.0 and sum(e > 5.0 for e in errors) >= len(errors) // 2
    # The reason (Section III): the second moments of a regular polygon are isotropic.
    mask = rotated["octagon"][0][1].astype(float) / 255
    v, u = np.nonzero(mask)
    w = mask[v, u]
    cov = np.cov(np.vstack([u, v]), aweights=w)
    eig = np.linalg.eigvalsh(cov)
    assert (eig[1] - eig[0]) / eig.sum() < 1e-3


def test_random_sub_pixel_poses_of_a_100px_square() -> None:
    rng = np.random.default_rng(7)
    half = [(x / 2, y / 2) for x, y in SQUARE]
    for _ in range(6):
        truth = float(rng.uniform(-45, 45))
        img = render_exact(turned(half, truth, tuple(rng.uniform(-0.5, 0.5, 2))), size=160, samples=16)
        est = estimate_orientation_projection(img, shape="square")
        assert abs(wrap_deg(est.angle_deg - truth, 90.0)) < 0.02


def test_square_convention_matches_the_bench_image_angle() -> None:
    """A world square seen by a pinhole camera: the estimate equals `image_angle_of_square` (Tsai Fig. 5)."""
    camera = PinholeCamera()
    side = 0.16
    for object_yaw, camera_yaw in [(0.3, 0.1), (-0.5, 0.7), (1.2, -0.4), (0.05, 2.5)]:
        s, c = math.sin(camera_yaw), math.cos(camera_yaw)
        pose = np.eye(4)
        pose[:3, :3] = np.column_stack([(-s, c, 0.0), (c, s, 0.0), (0.0, 0.0, -1.0)])
        pose[:3, 3] = (0.0, 0.0, 0.5)
        centre = np.array([0.01, -0.02, 0.0])
        edge = np.array([math.cos(object_yaw), math.sin(object_yaw), 0.0])
        normal = np.array([-edge[1], edge[0], 0.0])
        corners = [centre + side / 2 * (a * edge + b * normal) for a, b in [(1, 1), (-1, 1), (-1, -1), (1, -1)]]
        pixels = np.array([camera.project(pose, p) for p in corners])
        image = render_uv(pixels, camera.height, camera.width)
        expected = math.degrees(image_angle_of_square(object_yaw, pose))
        got = estimate_orientation_projection(image, shape="square").angle_deg
        assert abs(wrap_deg(got - expected, 90.0)) < 0.1, (object_yaw, camera_yaw, got, expected)
        assert -45.0 <= got <= 45.0


def test_rectangle_reports_its_short_side_direction_in_minus_90_to_90() -> None:
    rectangle = [(80.0, 40.0), (-80.0, 40.0), (-80.0, -40.0), (80.0, -40.0)]  # short side along y at rest
    for rotation in (-89.0, -60.0, -30.0, -5.0, 0.0, 30.0, 60.0, 89.0, 90.0):
        img = render(turned(rectangle, rotation, (0.3, -0.2)))
        truth = rotation + 90.0
        for estimator in (estimate_orientation_projection, estimate_orientation_minarearect,
                          estimate_orientation_moments):
            got = estimator(img, shape="rectangle").angle_deg
            assert -90.0 < got <= 90.0
            assert abs(wrap_deg(got - truth, 180.0)) < 0.05, (estimator.__name__, rotation, got)
    # Without eq. 5 a rectangle at 60 deg is not folded into [-45, 45].
    got = estimate_orientation_projection(render(turned(rectangle, -30.0)), shape="rectangle").angle_deg
    assert got == pytest.approx(60.0, abs=0.05)


def test_modification_rule_eq5_boundaries() -> None:
    d = math.radians
    assert modification_rule(d(45.0)) == pytest.approx(d(45.0))
    assert modification_rule(d(-45.0)) == pytest.approx(d(-45.0))
    assert modification_rule(d(45.001)) == pytest.approx(d(-44.999))
    assert modification_rule(d(-45.001)) == pytest.approx(d(44.999))
    assert modification_rule(d(90.0)) == pytest.approx(0.0)
    assert modification_rule(d(-90.0)) == pytest.approx(0.0)
    assert modification_rule(d(12.0)) == pytest.approx(d(12.0))
    assert modification_rule(d(70.0)) == pytest.approx(d(-20.0))
    assert modification_rule(d(-70.0)) == pytest.approx(d(20.0))


def test_square_at_the_eq5_boundary_stays_in_range() -> None:
    for truth in (44.9, 45.0, -45.0, -44.9):
        got = estimate_orientation_projection(render(turned(SQUARE, truth)), shape="square").angle_deg
        assert -45.0 <= got <= 45.0
        assert abs(wrap_deg(got - truth, 90.0)) < 0.05


def test_projection_width_eq3() -> None:
    corners = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    assert projection_width(corners, 0.0) == pytest.approx(10.0)
    assert projection_width(corners, math.pi / 4) == pytest.approx(10.0 * math.sqrt(2))
    assert projection_width(corners, -math.pi / 2) == pytest.approx(10.0)
    with pytest.raises(ValueError):
        projection_width(np.zeros((0, 2)), 0.0)


def test_boundary_points_use_the_tsai_origin() -> None:
    mask = np.zeros((10, 8), bool)
    mask[3, 2] = True  # pixel (u, v) = (2, 3); p = [u, (h-1) - v] = [2, 6]
    pts = {tuple(p) for p in boundary_points(mask, smooth_sigma=0.0).tolist()}
    assert pts == {(1.5, 6.0), (2.5, 6.0), (2.0, 6.5), (2.0, 5.5)}
    grey = np.zeros((10, 8))
    grey[3, 2], grey[3, 3] = 1.0, 0.25  # the 0.5 level is 2/3 of the way from u=2 to u=3
    pts = boundary_points(grey, smooth_sigma=0.0)
    assert np.min(np.hypot(pts[:, 0] - (2.0 + 2 / 3), pts[:, 1] - 6.0)) < 1e-12


def test_smoothing_keeps_the_boundary_in_place() -> None:
    mask = np.zeros((40, 50))
    mask[10:30, 5:25] = 1.0  # u 5..24, v 10..29: edges at u = 4.5, 24.5 and y = (h-1) - v = 29.5, 9.5
    pts = boundary_points(mask, smooth_sigma=1.0)
    assert pts[:, 0].min() == pytest.approx(4.5, abs=0.02) and pts[:, 0].max() == pytest.approx(24.5, abs=0.02)
    assert pts[:, 1].min() == pytest.approx(9.5, abs=0.02) and pts[:, 1].max() == pytest.approx(29.5, abs=0.02)
    edge = np.zeros((20, 20))
    edge[:, :8] = 1.0  # touches the image border: the boundary still closes
    assert boundary_points(edge)[:, 0].min() == pytest.approx(-0.5, abs=0.02)


def test_mask_forms_and_point_input_agree() -> None:
    img = rotate(render(SQUARE, size=300), 17.0)
    reference = estimate_orientation_projection(img).angle_rad
    for form in (img.astype(float) / 255, (img >= 128).astype(np.uint8), img >= 128):
        assert estimate_orientation_projection(form).angle_rad == pytest.approx(reference, abs=math.radians(0.5))
    points = boundary_points(img)
    assert estimate_orientation_projection(points).angle_rad == pytest.approx(reference, abs=1e-9)
    est = estimate_orientation_projection(img)
    assert est.method == "projection" and est.iterations > 10 and est.d_min == pytest.approx(200.0, abs=0.5)
    assert estimate_orientation_minarearect(img).d_min == pytest.approx(200.0, abs=0.5)
    assert estimate_orientation_moments(img).d_min is None


def test_binary_masks_still_reach_a_fraction_of_a_degree() -> None:
    for truth in (-33.0, -8.0, 3.0, 27.0):
        binary = rotate(render(SQUARE), truth) >= 128
        assert abs(wrap_deg(estimate_orientation_projection(binary).angle_deg - truth, 90.0)) < 0.35


def test_polygon_symmetry_reduction() -> None:
    img = rotate(render(OCTAGON), 30.0)  # 30 deg is -15 deg modulo the octagon's 45
    got = estimate_orientation_projection(img, "polygon", symmetry_deg=45.0).angle_deg
    assert got == pytest.approx(-15.0, abs=0.05)
    hexagon = rotate(render(HEXAGON), 70.0)
    assert estimate_orientation_projection(hexagon, "polygon").angle_deg == pytest.approx(70.0, abs=0.05)


def test_bad_inputs_raise_value_error() -> None:
    with pytest.raises(ValueError, match="no object"):
        estimate_orientation_projection(np.zeros((20, 20)))
    with pytest.raises(ValueError, match="no object"):
        estimate_orientation_moments(np.zeros((20, 20)))
    img = render(SQUARE)
    with pytest.raises(ValueError, match="shape"):
        estimate_orientation_projection(img, "circle")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="polygon"):
        estimate_orientation_projection(img, "square", symmetry_deg=90.0)
    with pytest.raises(ValueError, match="180/k"):
        estimate_orientation_projection(img, "polygon", symmetry_deg=50.0)
    with pytest.raises(ValueError, match="2-D"):
        estimate_orientation_projection(np.zeros((4, 4, 3)))


def test_largest_object_mask_either_polarity_and_colour() -> None:
    shape = rotate(render(SQUARE), 21.0).astype(float) / 255
    for fg, bg in [((255, 255, 255), (0, 0, 0)), ((20, 20, 20), (230, 230, 230)),
                   ((40, 40, 210), (60, 150, 90))]:  # the last: red on green, similar grey levels
        image = (shape[..., None] * np.array(fg) + (1 - shape[..., None]) * np.array(bg)).round().astype(np.uint8)
        mask = largest_object_mask(image)
        assert mask.min() >= 0.0 and mask.max() <= 1.0
        got = estimate_orientation_projection(mask).angle_deg
        assert abs(wrap_deg(got - 21.0, 90.0)) < 0.05


def test_largest_object_mask_ignores_border_blobs_and_smaller_objects() -> None:
    image = np.full((300, 300), 30, np.uint8)
    image[0:300, 0:20] = 200  # touches the border
    image[50:90, 50:90] = 200  # small
    image[150:250, 150:250] = 200  # largest clear of the border
    mask = largest_object_mask(image)
    assert mask[200, 200] == 1.0 and mask[70, 70] == 0.0 and mask[150, 10] == 0.0
    with pytest.raises(ValueError, match="no object"):
        largest_object_mask(np.full((50, 50, 3), 128, np.uint8))
