"""The work cell as data: default scene, TOML round trip and errors, seeded random layouts, the judge."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from control.kinematics import TSAI_GEOMETRY, ToolPose, solve_tsai
from sim_backends.point_world import PointHole, PointObject, PointWorld
from sim_backends.workcell import (
    COLOURS,
    WorkCellError,
    default_workcell,
    dump_workcell,
    layout_problems,
    load_workcell,
    pan_workcell,
    random_workcell,
)

Z_MOVE, Z_PICK = 0.30, 0.0


def test_default_cell_is_tsais_scene() -> None:
    cell = default_workcell()
    assert len(cell.objects) == 8 and len(cell.boxes) == 4
    assert {(o.colour, o.kind) for o in cell.objects} == {(c, k) for c in COLOURS for k in ("sphere", "cube")}
    assert sorted(b.colour for b in cell.boxes) == sorted(COLOURS)
    assert layout_problems(cell, clearance=0.01) == []
    for box in cell.boxes:
        assert box.round_hole_centre()[2] == pytest.approx(0.27)
        assert box.square_hole_centre()[2] == pytest.approx(0.35)
    assert len(cell.markers) == 4


@pytest.mark.parametrize("cell", [default_workcell(), pan_workcell(True),
                                  random_workcell(3, targets=True, cables=2, clutter=3)])
def test_toml_round_trip(cell, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "cell.toml"
    path.write_text(dump_workcell(cell))
    assert load_workcell(path) == cell


@pytest.mark.parametrize(("text", "message"), [
    ("[[objects]]\nname = 'a'\nkind = 'pyramid'\ncolour = 'red'\nposition = [0.3, 0.0]\n",
     "objects[0].kind: expected 'sphere' or 'cube', got 'pyramid'"),
    ("[[objects]]\nname = 'a'\nkind = 'cube'\ncolour = 'mauve'\nposition = [0.3, 0.0]\n",
     "objects[0].colour: expected a colour of the palette (red, green, "),
    ("[[objects]]\nname = 'a'\nkind = 'cube'\ncolour = 'red'\n",
     "objects[0].position: expected a value (the key is required), got nothing"),
    ("[[objects]]\nname = 'a'\nkind = 'cube'\ncolour = 'red'\nposition = [0.3]\n",
     "objects[0].position: expected a list of at least 2 items, got [0.3]"),
    ("[[boxes]]\nname = 'b'\ncolour = 'red'\nposition = [0.3, 0.0]\nhieght = 0.3\n",
     "boxes[0].hieght: expected a known key, got unknown key 'hieght'"),
    ("[[boxes]]\nname = 'b'\ncolour = 'red'\nposition = [0.3, 0.0]\nheight = 0.2\n",
     "boxes[0].height: expected a box top at or above the inclined face (0.240..0.300 m), got 0.2"),
    ("[[objects]]\nname = 'a'\nkind = 'cube'\ncolour = 'red'\nposition = [0.3, 0]\nsize = -1\n",
     "objects[0].size: expected a value > 0.0, got -1"),
    ("[[markers]]\nid = 60\nposition = [0.0, 0.4]\n", "markers[0].id: expected a value <= 49, got 60"),
    ("[shelf]\n", "shelf: expected a known key, got unknown key 'shelf'"),
    ("[table\n", "not valid TOML"),
])
def test_load_errors_name_file_key_and_problem(text: str, message: str, tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(WorkCellError) as info:
        load_workcell(path)
    assert str(info.value).startswith(str(path)) and message in str(info.value)
    assert isinstance(info.value, ValueError)


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(WorkCellError, match=r"nope\.toml: cannot read"):
        load_workcell(tmp_path / "nope.toml")


def test_random_cells_are_deterministic_and_differ_by_seed() -> None:
    assert random_workcell(7, clutter=2, cables=1) == random_workcell(7, clutter=2, cables=1)
    assert random_workcell(7) != random_workcell(8)


@pytest.mark.parametrize("seed", range(6))
def test_random_cells_do_not_overlap_and_are_reachable(seed: int) -> None:
    cell = random_workcell(seed, targets=True, clutter=2)
    assert layout_problems(cell, clearance=0.01) == []
    for o in cell.objects:
        assert o.position[0] > 0.1 and 0.18 <= math.hypot(*o.position[:2]) <= 0.35
        assert 0.03 <= o.size <= 0.04
        for z in (Z_MOVE, Z_PICK):
            assert solve_tsai(TSAI_GEOMETRY, ToolPose(o.position[0], o.position[1], z, 0.0)).ok
    for b in cell.boxes:
        for c in (b.round_hole_centre(), b.square_hole_centre()):
            assert solve_tsai(TSAI_GEOMETRY, ToolPose(c[0], c[1], float(c[2]), b.yaw)).ok


def _place(world, obj_name: str, hole_name: str):  # type: ignore[no-untyped-def]
    obj = next(o for o in world.objects if o.name == obj_name)
    hole = next(h for h in world.holes if h.name == hole_name)
    for closure in (0.5, 1.0):
        world.step(obj.position.copy(), obj.yaw, closure)
    for closure in (0.5, 0.0):
        world.step(hole.position.copy(), hole.yaw, closure)
    return world.placements[-1]


def test_point_world_judges_colour_and_shape() -> None:
    cell = default_workcell()
    right = _place(cell.to_point_world(), "red_cube", "red_box_square")
    assert right.correct, right.reason
    wrong_colour = _place(cell.to_point_world(), "red_cube", "blue_box_square")
    assert not wrong_colour.correct and "red cube does not belong in the blue hole" in wrong_colour.reason
    wrong_shape = _place(cell.to_point_world(), "green_sphere", "green_box_square")
    assert not wrong_shape.correct and "does not fit" in wrong_shape.reason


def test_moved_objects_come_back_from_the_point_world() -> None:
    cell = default_workcell()
    world = cell.to_point_world()
    world.objects[0].position = np.array([0.3, 0.1, 0.2])
    moved = cell.with_point_world(world)
    assert moved.objects[0].position == (0.3, 0.1, 0.2) and moved.objects[1] == cell.objects[1]


def test_an_object_released_over_the_table_drops_onto_it() -> None:
    world = default_workcell().to_point_world()
    obj = next(o for o in world.objects if o.name == "red_cube")
    world.step(obj.position.copy(), obj.yaw, 1.0)
    assert world.held is obj
    lifted = np.array([0.2, 0.05, 0.30])
    world.step(lifted, 0.0, 0.0)
    assert world.held is None and world.placements[-1].hole is None
    assert np.allclose(obj.position, [0.2, 0.05, 0.0])


def test_world_attaches_on_the_true_closure_and_drops_when_it_opens() -> None:
    obj = PointObject("ball", "sphere", np.array([0.3, 0.0, 0.0]))
    world = PointWorld([obj], [])
    at = obj.position.copy()
    for closure in (0.0, 0.4, 0.98):
        world.step(at, 0.0, closure)
        assert world.held is None and not world.gripper_closed
    assert not world.gripper_open  # 0.98: neither end of travel
    world.step(at, 0.0, 0.99)  # the transition to closed grasps
    assert world.held is obj and world.gripper_closed
    lifted = np.array([0.3, 0.0, 0.2])
    world.step(lifted, 0.0, 1.0)
    assert np.array_equal(obj.position, lifted)
    world.step(lifted, 0.0, 0.9)  # leaving closed releases: it drops onto the table
    assert world.held is None and world.placements[-1].hole is None
    assert np.allclose(obj.position, [0.3, 0.0, 0.0])
    world.step(lifted, 0.0, 0.01)
    assert world.gripper_open
    # Jaws already closed when they arrive at the object do not grasp it: only closing does.
    world.step(np.array([0.0, 0.3, 0.1]), 0.0, 1.0)
    world.step(obj.position.copy(), 0.0, 1.0)
    assert world.held is None
    with pytest.raises(ValueError, match="closure must be a finite number"):
        world.step(at, 0.0, math.nan)


@pytest.mark.parametrize(("skew_deg", "squared"), [(1.5, True), (-19.0, True), (89.0, True), (30.0, False)])
def test_jaws_square_a_cube_they_squeeze(skew_deg: float, squared: bool) -> None:
    """A cube grasped a little off square to the jaws is turned square (modulo 90 deg) by them; one
    grasped beyond the capture range is held as it is, and misses a square hole by that much."""
    cube = PointObject("cube", "cube", np.array([0.3, 0.0, 0.0]), yaw=math.radians(10.0 + skew_deg))
    hole = PointHole("hole", "square", np.array([0.3, 0.2, 0.05]), math.radians(-5.0), 0.01)
    world = PointWorld([cube], [hole])
    world.step(cube.position.copy(), math.radians(10.0), 1.0)  # the tool at 10 deg closes on it
    assert world.held is cube
    expected = 10.0 if squared else 10.0 + skew_deg
    assert (math.degrees(cube.yaw) - expected + 45.0) % 90.0 - 45.0 == pytest.approx(0.0, abs=1e-9)
    world.step(hole.position.copy(), math.radians(-5.0), 1.0)  # turned to the hole's angle...
    world.step(hole.position.copy(), math.radians(-5.0), 0.0)  # ...and released
    assert world.placements[-1].correct is squared, world.placements[-1].reason


def test_a_random_task_cell_is_the_seeds_own_layout_of_tsais_scene() -> None:
    """`workcell = "random"`: the same seed the same layout, another seed another; the boxes and spots of the
    default scene, each object within 5 mm of its spot and each cube within 30 deg of square."""
    import math

    from hil.run.config import load_scenario
    from hil.run.tasks import make_workcell
    from sim_backends.workcell import default_workcell, random_task_cell

    base = {o.name: o for o in default_workcell().objects}
    a, again, b = random_task_cell(3), random_task_cell(3), random_task_cell(4)
    assert a == again and a != b and a.boxes == default_workcell().boxes
    for o in a.objects:
        ref = base[o.name]
        assert max(abs(o.position[0] - ref.position[0]), abs(o.position[1] - ref.position[1])) <= 0.005 + 1e-9
        assert abs(o.yaw) <= math.radians(30) + 1e-9 and (o.yaw != 0.0) == (o.kind == "cube")
    import dataclasses

    scenario = dataclasses.replace(load_scenario(), workcell="random")
    assert make_workcell(scenario, 3) == a and make_workcell(scenario, 4) == b
